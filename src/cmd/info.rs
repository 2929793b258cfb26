use super::BodyArgs;

#[derive(clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub body: BodyArgs,
    /// A model config (configs/*.toml): print each network's parameter count and output shapes.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
}

pub fn run(a: InfoArgs) -> anyhow::Result<()> {
    if let Some(path) = &a.config {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let cfg = models::config::ModelConfig::from_toml_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        print!("{}", models::describe::describe(&cfg));
        return Ok(());
    }
    let body = a.body.load()?;
    println!("body model");
    println!("  vertices        {}", body.mesh.num_vertices());
    println!("  faces           {} triangles", body.mesh.faces.len());
    println!("  uv coordinates  {}", body.uv.uvs.len());
    println!("  joints          {} (root {})", body.rig.len(), body.rig.names[0]);
    println!("  pose dimension  {} (local rotations of the non-root joints)", body.pose_dim());
    println!("  height          {:.1} mm", body.height_mm());
    Ok(())
}

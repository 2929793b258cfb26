use super::BodyArgs;

#[derive(clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub body: BodyArgs,
    /// A training config (configs/*.toml, or a run's config.json or folder): print each network's
    /// parameter count and output shapes.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
}

pub fn run(a: InfoArgs) -> anyhow::Result<()> {
    if let Some(path) = &a.config {
        let cfg = super::training_config(path)?.model;
        let description = models::describe::describe(&cfg);
        crate::say!("{}", description.trim_end());
        super::report(&serde_json::json!({"config": path, "description": description}))?;
        return Ok(());
    }
    let body = a.body.load()?;
    crate::say!("body model");
    crate::say!("  vertices        {}", body.mesh.num_vertices());
    crate::say!("  faces           {} triangles", body.mesh.faces.len());
    crate::say!("  uv coordinates  {}", body.uv.uvs.len());
    crate::say!("  joints          {} (root {})", body.rig.len(), body.rig.names[0]);
    crate::say!("  pose dimension  {} (local rotations of the non-root joints)", body.pose_dim());
    crate::say!("  height          {:.1} mm", body.height_mm());
    super::report(&serde_json::json!({
        "vertices": body.mesh.num_vertices(), "faces": body.mesh.faces.len(), "uv_coordinates": body.uv.uvs.len(),
        "joints": body.rig.len(), "root": body.rig.names[0], "pose_dim": body.pose_dim(), "height_mm": body.height_mm(),
    }))?;
    Ok(())
}

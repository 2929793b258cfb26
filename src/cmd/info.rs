use super::BodyArgs;

#[derive(clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub body: BodyArgs,
}

pub fn run(a: InfoArgs) -> anyhow::Result<()> {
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

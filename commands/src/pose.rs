use super::BodyArgs;
use anyhow::Context;
use data::frames::FrameRange;
use geometry::bvh::Bvh;
use geometry::lbs::pose_vertices;
use geometry::obj::write_obj;
use geometry::retarget::{JointMap, RestAlignment, Retarget};
use geometry::skeleton::forward_kinematics;
use rayon::prelude::*;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct PoseArgs {
    /// BVH clip (default: the committed CMU 01_01).
    #[arg(long)]
    pub bvh: Option<PathBuf>,
    /// Frames `A..B[:STEP]` (half-open; `A..` runs to the end).
    #[arg(long, default_value = "0..2752:250")]
    pub frames: FrameRange,
    /// Output folder (one OBJ per frame, mm; joints.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Align the rest poses by minimal rotations only (the reference retargeting), not rolling
    /// the upper arms onto the BVH's elbow hinge.
    #[arg(long)]
    pub minimal_alignment: bool,
    #[command(flatten)]
    pub body: BodyArgs,
    /// Write into --out even when it holds files that are not an earlier output of this command.
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: PoseArgs) -> anyhow::Result<()> {
    let body = a.body.load()?;
    let bvh_path = a.bvh.clone().unwrap_or(data::AssetPaths::default().bvh);
    let bvh = Bvh::read(&bvh_path)?;
    let frames = a
        .frames
        .frames(bvh.num_frames())
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("{}", bvh_path.display()))?;
    let alignment = if a.minimal_alignment { RestAlignment::Minimal } else { RestAlignment::Hinged };
    let retarget = Retarget::with_alignment(&body.rig, &bvh, &JointMap::cmu_mb(), &bvh_path, alignment)?;
    let poses = retarget.poses(&body.rig, &bvh, &frames);
    data::staging::claim_folder(&data::staging::OutputPath::new(&a.out, a.force), "pose", &[&bvh_path])?;
    let uv = Some((body.uv.uvs.as_slice(), body.uv.face_uvs.as_slice()));
    let joints: Vec<Vec<[f64; 3]>> = frames
        .par_iter()
        .zip(&poses)
        .map(|(f, pose)| -> anyhow::Result<Vec<[f64; 3]>> {
            let v = pose_vertices(&body.rig, &body.weights, &body.mesh.positions, pose);
            write_obj(&a.out.join(format!("frame_{f:05}.obj")), &v, &body.mesh.faces, uv)?;
            // Joint positions to the micrometre (mm with 3 decimals).
            let round = |x: f32| (x as f64 * 1000.0).round() / 1000.0;
            Ok(forward_kinematics(&body.rig, pose).positions.iter().map(|p| p.to_array().map(round)).collect())
        })
        .collect::<anyhow::Result<_>>()?;
    let json = serde_json::json!({
        "units": "mm",
        "bvh": bvh_path.display().to_string(),
        "frame_indices": frames,
        "names": body.rig.names,
        "frames": joints,
    });
    geometry::io::write_atomic(&a.out.join("joints.json"), serde_json::to_string(&json)?.as_bytes())?;
    crate::say!(
        "posed {} frames of {} into {} (OBJ in mm, joints.json)",
        frames.len(),
        bvh_path.display(),
        a.out.display()
    );
    super::report(&serde_json::json!({"frames": frames.len(), "bvh": bvh_path, "out": a.out}))?;
    Ok(())
}

use super::BodyArgs;
use anyhow::{Context, bail};
use geometry::bvh::Bvh;
use geometry::lbs::pose_vertices;
use geometry::obj::write_obj;
use geometry::retarget::{JointMap, Retarget};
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
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub body: BodyArgs,
}

/// `A..B[:STEP]`, half-open.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRange {
    pub start: usize,
    pub end: Option<usize>,
    pub step: usize,
}

impl std::str::FromStr for FrameRange {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("frames must look like A..B or A..B:STEP, got '{s}'");
        let (range, step) = match s.split_once(':') {
            Some((r, st)) => (r, st.parse::<usize>().map_err(|_| bad())?),
            None => (s, 1),
        };
        let (a, b) = range.split_once("..").ok_or_else(bad)?;
        let start = if a.is_empty() { 0 } else { a.parse().map_err(|_| bad())? };
        let end = if b.is_empty() { None } else { Some(b.parse().map_err(|_| bad())?) };
        if step == 0 || end.is_some_and(|e| e <= start) {
            return Err(bad());
        }
        Ok(FrameRange { start, end, step })
    }
}

impl FrameRange {
    /// The frames of a clip of `n` frames, or an error if the range lies outside it.
    pub fn frames(&self, n: usize) -> anyhow::Result<Vec<usize>> {
        let end = self.end.unwrap_or(n);
        if end > n {
            bail!("frames {}..{end} run past the clip's {n} frames", self.start);
        }
        Ok((self.start..end).step_by(self.step).collect())
    }
}

pub fn run(a: PoseArgs) -> anyhow::Result<()> {
    let body = a.body.load()?;
    let bvh_path = a.bvh.clone().unwrap_or(data::AssetPaths::default().bvh);
    let bvh = Bvh::read(&bvh_path)?;
    let frames = a.frames.frames(bvh.num_frames()).with_context(|| format!("{}", bvh_path.display()))?;
    let retarget = Retarget::new(&body.rig, &bvh, &JointMap::cmu_mb(), &bvh_path)?;
    let poses = retarget.poses(&body.rig, &bvh, &frames);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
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
    geometry::error::write_atomic(&a.out.join("joints.json"), serde_json::to_string(&json)?.as_bytes())?;
    println!("posed {} frames of {} into {} (OBJ in mm, joints.json)", frames.len(), bvh_path.display(), a.out.display());
    Ok(())
}

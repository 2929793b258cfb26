//! The stages in order over a capture folder ([`register`]): this crate's stage solvers run over
//! a capture's scans, 3-D keypoints, cameras and part-label images — one function per stage,
//! each reading the common [`Inputs`] and returning a named output, in `stage_body.rs` (loading,
//! stages 0–1, the body-pose refit after stage 2), `stage_clothing.rs` (2–5) and
//! `stage_inner.rs` (6–7) — written as a [`RegisteredSequence`] (the layout the dataset builder
//! reads) with per-frame labels, the tracked single-layer surfaces and a report. Lengths in
//! millimetres throughout.
//!
//! ```text
//! REGISTERED/
//!   (the registered-sequence layout of `data::registered`, plus)
//!   register.json          the resolved RegisterConfig
//!   tracked/<frame>.ply    stage 1: tracked single-layer surface (body topology), mm
//!   labels/<frame>.json    stage 2: per body vertex, vote (1 outer, 0 inner, -1 undetermined), MRF
//!                          label and the clothing registration's region (the MRF's trimmed at the rim)
//!   inner_template.obj     stage 6: V^t, rest pose, mm
//!   report.json, report.md timings, penetration and, for synthetic captures, accuracy vs gt/
//! ```

mod stage_body;
mod stage_clothing;
mod stage_inner;

pub use stage_body::{Observations, TrackedBody, body_shape, observe, refit_body_poses, shape_space, track_body};
pub use stage_clothing::{Segmented, cut_clothing_template, garment_regions, register_clothing, segment_frames};
pub use stage_inner::{InnerFrames, inner_frames, inner_layer_template};

use crate::clothing::ClothingTemplate;
use crate::config::RegisterConfig;
use crate::inner::{SolveReport, penetrating_vertices};
use crate::segmentation::VoteResult;
use crate::shape_prior::{ShapeFit, ShapeSpace};
use crate::shared::{self, SharedTemplates};
use crate::skeleton_fit::BoneEstimate;
use crate::tracking::TrackingResult;
use data::capture::{Capture, frame_name, write_json};
use data::error::{DataError, Result};
use data::registered::{RegisteredSequence, Template};
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::lbs::skinning_transforms;
use geometry::mesh::TriMesh;
use geometry::obj::write_obj;
use geometry::ply::write_ply;
use geometry::rig::Rig;
use geometry::skeleton::forward_kinematics;
use rayon::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// `progress(stage, done, total)`.
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// What every stage reads: the capture, the whole-body template (and its shape space, needed
/// with `WholeBody::ShapeSpace`), the settings, the capture frames registered and the progress.
#[derive(Clone, Copy)]
pub struct Inputs<'a> {
    pub capture: &'a Capture,
    pub body: &'a BodyModel,
    pub shape: Option<&'a ShapeSpace>,
    pub cfg: &'a RegisterConfig,
    pub frames: &'a [usize],
    pub progress: Progress<'a>,
}

/// Everything the stages produce, in memory (the registered frames in `frames` order).
pub struct Registration {
    /// Capture frame of each registered frame.
    pub frames: Vec<usize>,
    /// The body rig with the bone lengths measured from the keypoints (the template's when
    /// `skeleton.enabled` is off): every pose below is of this rig.
    pub rig: Rig,
    /// Stage 0's shape-target weights (empty when it did not run).
    pub body_shape: Vec<(String, f32)>,
    /// Bones measured from the keypoints (those `applied` changed `rig`).
    pub bones: Vec<BoneEstimate>,
    pub tracking: TrackingResult,
    pub votes: Vec<VoteResult>,
    pub labels: Vec<Vec<bool>>,
    /// Per frame: the clothing registration's region, the labels trimmed at the garment's rim.
    pub regions: Vec<Vec<bool>>,
    /// The rings peeled per boundary loop for the whole sequence (`rims.json`; the shared
    /// templates' with `--templates`).
    pub rim_depths: crate::clothing::RimDepths,
    /// Registered frame the clothing template was cut from (`None`: the templates were shared).
    pub template_frame: Option<usize>,
    /// Where the shared templates came from (`--templates`).
    pub templates_from: Option<std::path::PathBuf>,
    pub clothing_template: ClothingTemplate,
    /// Posed clothing layer per frame (template topology).
    pub clothing: Vec<Vec<Vec3>>,
    /// Per frame: how far the clothing layer's boundary moved outward on average after the ICP
    /// (mm; `clothing.extend_max_mm`).
    pub rim_extension_mm: Vec<f32>,
    /// Per frame: the clothing layer's mean residual against the views' outlines before the
    /// silhouette fit moved it (mm, positive: inside; `clothing.silhouette_passes`).
    pub silhouette_residual_mm: Vec<f32>,
    /// Per frame: how the clothing layer was kept ε from the inner layer.
    pub clearance: Vec<ClearanceCounts>,
    /// The shape-space fit of the whole-body template (with `WholeBody::ShapeSpace`).
    pub shape_fit: Option<ShapeFit>,
    /// `V^t`, rest pose (body topology).
    pub inner_template: Vec<Vec3>,
    /// How the template solve went.
    pub inner_template_solve: SolveReport,
    /// Posed inner layer per frame (body topology).
    pub inner: Vec<Vec<Vec3>>,
    /// How each frame's inner-layer solve went.
    pub inner_solves: Vec<SolveReport>,
    /// Seconds per stage, in order.
    pub seconds: Vec<(String, f64)>,
}

/// One frame's clothing vertices: unobserved ones (`inner.unobserved_mm`), those closer than ε
/// to the inner layer as the solve left it (all; those that pushed: observed, off the boundary
/// rings), and those then moved out to keep ε.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClearanceCounts {
    pub unobserved: usize,
    pub solved_penetrating: usize,
    pub observed_penetrating: usize,
    pub cleared: usize,
}

/// Runs every stage on the capture frames `frames` with `body` as the whole-body template
/// (`shape` its shape space, needed with `WholeBody::ShapeSpace`). With `shared`, the skeleton,
/// rest shape, clothing template and `V^t` are another part's (see [`shared`]) and only the
/// per-frame stages run.
///
/// The stages in order (~115 lines), each one call with its named output and its timing.
pub fn register(
    capture: &Capture,
    body: &BodyModel,
    shape: Option<&ShapeSpace>,
    cfg: &RegisterConfig,
    frames: &[usize],
    shared: Option<&SharedTemplates>,
    progress: Progress,
) -> Result<Registration> {
    if frames.is_empty() {
        return Err(DataError::invalid(&capture.root, "no frames to register"));
    }
    if let Some(&f) = frames.iter().find(|&&f| f >= capture.meta.num_frames) {
        return Err(DataError::invalid(
            &capture.root.join("capture.json"),
            format!("frame {f} is past the capture's {} frames", capture.meta.num_frames),
        ));
    }
    let mut seg_cfg = cfg.segmentation.clone();
    if let Some((&label, _)) = capture.meta.labels.iter().find(|(_, n)| n.as_str() == "upper_clothing") {
        seg_cfg.outer_label = label;
    }
    let mut seconds = Vec::new();
    let mut clock = Instant::now();
    let mut lap = |name: &str, seconds: &mut Vec<(String, f64)>| {
        seconds.push((name.to_string(), clock.elapsed().as_secs_f64()));
        clock = Instant::now();
    };

    let inputs = Inputs { capture, body, shape, cfg, frames, progress };
    let observed = stage_body::observe(&inputs)?;
    lap("load", &mut seconds);
    // Stages 0–1.
    let mut tracked = stage_body::track_body(&inputs, &observed, shared);
    lap("tracking", &mut seconds);

    let seg = stage_clothing::segment_frames(&inputs, &seg_cfg, &tracked.tracking)?;
    lap("segmentation", &mut seconds);

    // The body's pose refitted with the garment free to slide over it; every later stage
    // poses its layer with it.
    let mut garment_lag: Option<Vec<f32>> = None;
    if cfg.tracking.garment_refit {
        let (poses, lag) = stage_body::refit_body_poses(&inputs, &observed, &tracked, &seg.labels).into_iter().unzip();
        tracked.tracking.poses = poses;
        garment_lag = Some(lag);
        lap("body pose", &mut seconds);
    }
    // The clothing region trimmed at a loose garment's rim (the inner layer keeps the labels).
    let shared_rims = shared.and_then(|t| t.rim_depths.as_ref());
    let (regions, rim_depths) =
        stage_clothing::garment_regions(&inputs, &seg_cfg, &tracked.tracking, &observed, &seg.labels, shared_rims)?;
    lap("rim", &mut seconds);
    let (rig, tracking) = (&tracked.rig, &tracked.tracking);
    let transforms: Vec<_> =
        tracking.poses.iter().map(|p| skinning_transforms(rig, &forward_kinematics(rig, p))).collect();

    // Stage 3: the clothing template from one frame, unposed (or the shared one).
    let (template, template_frame) = match shared {
        Some(t) => (t.clothing.clone(), None),
        None => {
            let (template, frame) = stage_clothing::cut_clothing_template(
                &inputs,
                tracking,
                &transforms,
                &regions,
                garment_lag.as_deref(),
                &seg_cfg,
            )?;
            (template, Some(frame))
        }
    };
    lap("clothing template", &mut seconds);

    let registered =
        stage_clothing::register_clothing(&inputs, &seg_cfg, rig, &template, tracking, &observed, &regions)?;
    let rim_extension_mm = registered.iter().map(|c| c.rim_extension_mm).collect();
    let silhouette_residual_mm = if cfg.clothing.silhouette_passes > 0 {
        registered.iter().map(|c| c.silhouette_residual_mm).collect()
    } else {
        Vec::new()
    };
    let clothing = registered.into_iter().map(|c| c.positions).collect();
    drop(observed);
    lap("clothing registration", &mut seconds);

    // Stage 6: inner-layer template from the fused rest-pose surfaces of evenly spaced frames,
    // coupled to the whole-body template: stage 1's personalised rest shape, or the body
    // template refitted in its shape space (about the template carried with the skeleton) to
    // the fused surface where it is not clothing. Or the shared one.
    progress("inner template", 0, 1);
    let (shape_fit, inner_template, inner_template_solve) = match (shared, &tracked.carried) {
        (Some(t), _) => (None, t.inner_template.clone(), SolveReport::default()),
        (None, carried) => {
            let mean = carried.clone().expect("estimated with the skeleton");
            stage_inner::inner_layer_template(&inputs, tracking, &transforms, &seg.labels, mean)?
        }
    };
    progress("inner template", 1, 1);
    lap("inner template", &mut seconds);

    let frames_out =
        stage_inner::inner_frames(&inputs, rig, tracking, &seg.labels, &template, clothing, &inner_template)?;
    lap("inner layer", &mut seconds);

    Ok(Registration {
        frames: frames.to_vec(),
        rig: tracked.rig,
        body_shape: tracked.body_shape,
        bones: tracked.bones,
        tracking: tracked.tracking,
        votes: seg.votes,
        labels: seg.labels,
        regions,
        rim_depths,
        template_frame,
        templates_from: shared.map(|t| t.source.clone()),
        clothing_template: template,
        clothing: frames_out.clothing,
        rim_extension_mm,
        silhouette_residual_mm,
        clearance: frames_out.clearance,
        shape_fit,
        inner_template,
        inner_template_solve,
        inner: frames_out.inner,
        inner_solves: frames_out.solves,
        seconds,
    })
}

/// `f(i)` for every registered frame `i < n` in parallel, reporting `progress(stage, done, n)`.
fn per_frame<T: Send>(stage: &str, n: usize, progress: Progress, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let done = AtomicUsize::new(0);
    progress(stage, 0, n);
    (0..n)
        .into_par_iter()
        .map(|i| {
            let x = f(i);
            progress(stage, done.fetch_add(1, Ordering::Relaxed) + 1, n);
            x
        })
        .collect()
}

impl Registration {
    /// Writes the registered sequence (the dataset builder's input), labels, tracked surfaces,
    /// `V^t` and the config under `out`; every file atomically.
    pub fn write(&self, body: &BodyModel, cfg: &RegisterConfig, out: &Path, progress: Progress) -> Result<()> {
        write_json(&out.join("register.json"), cfg)?;
        write_ply(&out.join(shared::TRACKED_REST), &self.tracking.rest, None, &body.mesh.faces)?;
        shared::write_rims(out, &self.rig, cfg.clothing.rim_rings, &self.rim_depths)?;
        let t = &self.clothing_template;
        let seq = RegisteredSequence {
            root: out.to_path_buf(),
            rig: self.rig.clone(),
            body: Template {
                mesh: TriMesh::new(self.inner_template.clone(), body.mesh.faces.clone()),
                uv: body.uv.clone(),
            },
            body_weights: body.weights.clone(),
            garment: Template { mesh: t.mesh.clone(), uv: t.uv.clone() },
            garment_weights: t.weights.clone(),
            garment_to_body: t.to_body.clone(),
            poses: self.tracking.poses.clone(),
            capture_frames: self.frames.clone(),
        };
        seq.write_header(out)?;
        write_obj(
            &out.join("inner_template.obj"),
            &self.inner_template,
            &body.mesh.faces,
            Some((&body.uv.uvs, &body.uv.face_uvs)),
        )?;
        per_frame("write", self.frames.len(), progress, |i| -> Result<()> {
            let inner = TriMesh::new(self.inner[i].clone(), body.mesh.faces.clone());
            let clothing = TriMesh::new(self.clothing[i].clone(), t.mesh.faces.clone());
            RegisteredSequence::write_frame(out, i, &inner, &clothing)?;
            write_ply(
                &out.join("tracked").join(format!("{}.ply", frame_name(i))),
                &self.tracking.tracked[i],
                None,
                &body.mesh.faces,
            )?;
            let vote: Vec<i8> = self.votes[i].labels.iter().map(|l| l.map_or(-1, i8::from)).collect();
            let mrf: Vec<u8> = self.labels[i].iter().map(|&l| u8::from(l)).collect();
            let garment: Vec<u8> = self.regions[i].iter().map(|&l| u8::from(l)).collect();
            write_json(
                &out.join("labels").join(format!("{}.json", frame_name(i))),
                &serde_json::json!({ "capture_frame": self.frames[i], "vote": vote, "mrf": mrf, "garment": garment }),
            )?;
            Ok(())
        })
        .into_iter()
        .collect()
    }

    /// Per frame, the clothing vertices closer than `epsilon_mm` to the posed inner layer, or
    /// inside it.
    pub fn penetrating_vertices(&self, faces: &[[u32; 3]], epsilon_mm: f32) -> Vec<usize> {
        (0..self.frames.len())
            .into_par_iter()
            .map(|i| {
                penetrating_vertices(
                    &TriMesh::new(self.inner[i].clone(), faces.to_vec()),
                    &self.clothing[i],
                    epsilon_mm,
                )
            })
            .collect()
    }
}

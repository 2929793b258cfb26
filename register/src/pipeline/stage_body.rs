//! Loading the observations, stage 0 (the body shape from the bone lengths) and stage 1 (the
//! skeleton personalised from the keypoints, then single-layer tracking).

use super::{Inputs, per_frame};
use crate::body_shape::{BoneLength, fit_bone_lengths};
use crate::config::RegisterConfig;
use crate::shape_prior::ShapeSpace;
use crate::shared::SharedTemplates;
use crate::skeleton_fit::{BoneEstimate, follow_rig, personalise_rig};
use crate::tracking::{
    FrameObservation, TrackingResult, chain_starts, refit_body_pose, track_sequence, track_sequence_with_rest,
};
use data::error::{DataError, Result};
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::mesh::TriMesh;
use geometry::ply::PlyData;
use geometry::rig::Rig;
use geometry::skeleton::Pose;
use geometry::targets::Target;
use std::path::Path;

/// Per registered frame: the fused scan and the 3-D keypoints of the rig's joints (matched by
/// name; `None` where the capture has none or it is not finite).
pub struct Observations {
    pub scans: Vec<PlyData>,
    pub keypoints: Vec<Vec<Option<Vec3>>>,
}

impl Observations {
    /// Each frame's observation, borrowed.
    pub fn frames(&self) -> Vec<FrameObservation<'_>> {
        self.scans
            .iter()
            .zip(&self.keypoints)
            .map(|(s, kp)| FrameObservation {
                scan_points: &s.positions,
                scan_normals: s.normals.as_deref(),
                joint_keypoints: kp,
            })
            .collect()
    }
}

/// Reads the observations of the capture frames `frames`.
pub fn observe(inputs: &Inputs) -> Result<Observations> {
    let Inputs { capture, body, frames, progress, .. } = *inputs;
    let joint_of_keypoint: Vec<Option<usize>> =
        body.rig.names.iter().map(|n| capture.meta.keypoint_names.iter().position(|k| k == n)).collect();
    if joint_of_keypoint.iter().all(Option::is_none) {
        return Err(DataError::invalid(
            &capture.root.join("capture.json"),
            format!("no keypoint is named like a joint of the body rig ({}, …)", body.rig.names[0]),
        ));
    }
    let loaded = per_frame("load", frames.len(), progress, |i| -> Result<(PlyData, Vec<Option<Vec3>>)> {
        let scan = capture.read_scan(frames[i])?;
        let k3 = capture.read_keypoints3d(frames[i])?;
        let kp = joint_of_keypoint.iter().map(|k| k.map(|k| k3[k]).filter(|p| p.is_finite())).collect();
        Ok((scan, kp))
    });
    let (scans, keypoints) = loaded.into_iter().collect::<Result<Vec<_>>>()?.into_iter().unzip();
    Ok(Observations { scans, keypoints })
}

/// The shape space of `cfg.shape_targets` on `body`'s vertices, from the targets in `dir`, with
/// each target's displacement of the rig's joints (the rig `rig` re-read on the shaped mesh).
pub fn shape_space(body: &BodyModel, dir: &Path, rig: &Path, cfg: &RegisterConfig) -> Result<ShapeSpace> {
    let (mut basis, mut joints) = (Vec::new(), Vec::new());
    for name in &cfg.shape_targets {
        let path = dir.join(format!("{name}.target.gz"));
        let t = Target::read(&path)?;
        let mut shaped = body.source.clone();
        t.apply(&mut shaped.positions, 1.0).map_err(|m| DataError::invalid(&path, m))?;
        let moved = Rig::load(rig, &shaped, 1.0)?;
        joints.push(moved.rest.iter().zip(&body.rig.rest).map(|(a, b)| *a - *b).collect());
        basis.push(
            body.vertex_to_source
                .iter()
                .map(|&s| shaped.positions[s as usize] - body.source.positions[s as usize])
                .collect(),
        );
    }
    Ok(ShapeSpace { mean: body.mesh.positions.clone(), basis, names: cfg.shape_targets.clone(), joints })
}

/// Stage 0 (`crate::body_shape`): the target weights that fit the bone lengths the
/// keypoints measure, and the template's rig and rest shape with them; the template itself
/// without a shape space (or with `body_shape.enabled` off). Returns the shaped rig, the shaped
/// rest shape (mm) and the weights by target name. `keypoints[frame][joint]` as in
/// `personalise_rig` (bones need `skeleton.min_frames` frames).
pub fn body_shape(
    body: &BodyModel,
    shape: Option<&ShapeSpace>,
    keypoints: &[&[Option<Vec3>]],
    cfg: &RegisterConfig,
) -> (Rig, Vec<Vec3>, Vec<(String, f32)>) {
    let Some(space) = shape.filter(|s| cfg.body_shape.enabled && !s.joints.is_empty()) else {
        return (body.rig.clone(), body.mesh.positions.clone(), Vec::new());
    };
    let measure = crate::skeleton_fit::SkeletonConfig { enabled: true, ..cfg.skeleton.clone() };
    let (_, measured) = personalise_rig(&body.rig, keypoints, &measure);
    let bones: Vec<BoneLength> = measured
        .iter()
        .filter_map(|b| {
            Some(BoneLength {
                joint: body.rig.index(&b.joint)?,
                parent: body.rig.index(&b.parent)?,
                length_mm: b.measured_mm,
                stderr_mm: b.stderr_mm,
            })
        })
        .collect();
    let w = fit_bone_lengths(&body.rig.rest, &space.joints, &bones, &cfg.body_shape);
    let rig = Rig { rest: space.shaped_joints(&body.rig.rest, &w), ..body.rig.clone() };
    (rig, space.shaped(&w), space.names.iter().cloned().zip(w).collect())
}

/// What stages 0–1 produce.
pub struct TrackedBody {
    /// The personalised rig (the shared one with `--templates`).
    pub rig: Rig,
    /// Bones measured from the keypoints.
    pub bones: Vec<BoneEstimate>,
    /// Stage 0's shape-target weights (empty when it did not run).
    pub body_shape: Vec<(String, f32)>,
    /// The body template (shaped by stage 0) carried with the personalised skeleton (`None`
    /// with shared templates).
    pub carried: Option<Vec<Vec3>>,
    pub tracking: TrackingResult,
}

/// Stages 0–1: the body shape and the skeleton from the keypoints, the template carried with
/// them, then single-layer tracking of every frame. With `shared`, its rig and rest shape.
pub fn track_body(inputs: &Inputs, observed: &Observations, shared: Option<&SharedTemplates>) -> TrackedBody {
    let Inputs { body, shape, cfg, progress, .. } = *inputs;
    let faces = &body.mesh.faces;
    let observations = observed.frames();
    let starts = chain_starts(inputs.frames, cfg.tracking.chain_frames);
    match shared {
        Some(t) => {
            let rest = TriMesh::new(t.rest.clone(), faces.clone());
            let tracking =
                track_sequence_with_rest(&t.rig, &body.weights, &rest, &observations, &starts, &cfg.tracking, progress);
            TrackedBody { rig: t.rig.clone(), bones: Vec::new(), body_shape: Vec::new(), carried: None, tracking }
        }
        None => {
            let keypoints: Vec<&[Option<Vec3>]> = observed.keypoints.iter().map(Vec::as_slice).collect();
            let (shaped_rig, shaped, body_shape) = self::body_shape(body, shape, &keypoints, cfg);
            let (rig, bones) = personalise_rig(&shaped_rig, &keypoints, &cfg.skeleton);
            let carried = TriMesh::new(follow_rig(&shaped, &body.weights, &shaped_rig, &rig), faces.clone());
            let tracking =
                track_sequence(&rig, &body.weights, &carried, &observations, &starts, &cfg.tracking, progress);
            TrackedBody { rig, bones, body_shape, carried: Some(carried.positions), tracking }
        }
    }
}

/// Every frame's pose refitted with the personalised rest shape and a translation of the
/// vertices its segmentation `labels` clothing (per body vertex, true: clothing) over the body
/// ([`crate::tracking::refit_body_pose`]; frames in parallel), with the length of the largest
/// garment translation (mm): how far the frame's garment sits from its rest place on the body.
pub fn refit_body_poses(
    inputs: &Inputs,
    observed: &Observations,
    tracked: &TrackedBody,
    labels: &[Vec<bool>],
) -> Vec<(Pose, f32)> {
    let Inputs { body, cfg, progress, .. } = *inputs;
    let rest = TriMesh::new(tracked.tracking.rest.clone(), body.mesh.faces.clone());
    let observations = observed.frames();
    per_frame("body pose", observations.len(), progress, |i| {
        refit_body_pose(
            &tracked.rig,
            &body.weights,
            &rest,
            &observations[i],
            &tracked.tracking.poses[i],
            &labels[i],
            &cfg.tracking,
        )
    })
    .into_iter()
    .map(|(pose, g)| (pose, g.iter().map(|t| t.length()).fold(0.0, f32::max)))
    .collect()
}

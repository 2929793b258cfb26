//! Retargeting CMU BVH motion onto a rig: BVH **rotations only** (the mesh's own joint positions
//! give the bone offsets), the rest poses aligned on the limb bones, and the root translation
//! scaled by the ratio of leg lengths (BVH units → mm).
//!
//! `R_j(t) = G_b(t) · A_j` where `G_b` is the BVH global rotation of the joint mapped to `j` and
//! `A_j` the minimal rotation taking the mesh bone direction onto the BVH offset direction (limb
//! joints only; identity elsewhere). Root: `x_root(t) = p_root + s (T(t) − T(0))`.

use crate::bvh::Bvh;
use crate::error::{GeometryError, Result};
use crate::rig::Rig;
use crate::skeleton::{Pose, pose_from_world};
use glam::{Mat3, Quat, Vec3};
use rayon::prelude::*;
use std::path::Path;

/// Joints whose names end like these get their rest pose aligned to the BVH's.
const LIMB_SUFFIXES: [&str; 7] = ["UpLeg", "Leg", "Foot", "Shoulder", "Arm", "ForeArm", "Hand"];

/// Rig joint name → BVH joint name, for the names that differ.
#[derive(Clone, Debug, Default)]
pub struct JointMap(pub Vec<(String, String)>);

impl JointMap {
    /// CMU BVH onto MakeHuman `cmu_mb`: same names except the finger tips.
    pub fn cmu_mb() -> Self {
        JointMap(vec![("LeftHandFinger1".into(), "LFingers".into()), ("RightHandFinger1".into(), "RFingers".into())])
    }

    fn bvh_name<'a>(&'a self, rig_name: &'a str) -> &'a str {
        self.0.iter().find(|(r, _)| r == rig_name).map_or(rig_name, |(_, b)| b.as_str())
    }
}

#[derive(Clone, Debug)]
pub struct Retarget {
    /// For every rig joint, its BVH joint (None: follows its parent rigidly).
    pub bvh_joint: Vec<Option<usize>>,
    /// Rest-pose alignment `A_j`.
    pub align: Vec<Mat3>,
    /// Millimetres per BVH unit.
    pub scale: f32,
    /// BVH root translation at frame 0.
    pub t0: Vec3,
}

impl Retarget {
    /// `source` names the BVH file in errors.
    pub fn new(rig: &Rig, bvh: &Bvh, map: &JointMap, source: &Path) -> Result<Retarget> {
        let bvh_joint: Vec<Option<usize>> = rig.names.iter().map(|n| bvh.joint_index(map.bvh_name(n))).collect();
        if bvh_joint[0].is_none() {
            return Err(GeometryError::invalid(
                source,
                format!("BVH has no joint for the rig's root '{}'", rig.names[0]),
            ));
        }
        let missing: Vec<&str> =
            rig.names.iter().zip(&bvh_joint).filter(|(_, b)| b.is_none()).map(|(n, _)| map.bvh_name(n)).collect();
        if !missing.is_empty() {
            return Err(GeometryError::invalid(
                source,
                format!(
                    "the BVH skeleton does not map onto the rig: no joint named {} ({} of the rig's {})",
                    missing.join(", "),
                    missing.len(),
                    rig.len()
                ),
            ));
        }
        let rig_of_bvh = |b: usize| bvh_joint.iter().position(|&x| x == Some(b));
        let mut align = vec![Mat3::IDENTITY; rig.len()];
        for j in 0..rig.len() {
            if !LIMB_SUFFIXES.iter().any(|s| rig.names[j].ends_with(s)) {
                continue;
            }
            let parent_align = rig.parents[j].map_or(Mat3::IDENTITY, |p| align[p]);
            align[j] = parent_align;
            let Some(mut b) = bvh_joint[j] else { continue };
            // Follow first children, summing offsets, until the sum is non-zero.
            let mut sum = Vec3::ZERO;
            let mut reached = None;
            while let Some(&c) = bvh.joints[b].children.first() {
                sum += bvh.joints[c].offset;
                b = c;
                if sum.length() > 1e-6 {
                    reached = Some(c);
                    break;
                }
            }
            let Some(c) = reached.and_then(rig_of_bvh) else { continue };
            let mesh_dir = rig.rest[c] - rig.rest[j];
            if mesh_dir.length() > 1e-6 {
                align[j] = Mat3::from_quat(Quat::from_rotation_arc(mesh_dir.normalize(), sum.normalize()));
            }
        }
        let leg = |names: [&str; 3]| -> Option<(f32, f32)> {
            let r: Vec<usize> = names.iter().map(|n| rig.index(n)).collect::<Option<_>>()?;
            let b: Vec<usize> = names.iter().map(|n| bvh.joint_index(map.bvh_name(n))).collect::<Option<_>>()?;
            let mesh = (rig.rest[r[1]] - rig.rest[r[0]]).length() + (rig.rest[r[2]] - rig.rest[r[1]]).length();
            let bvh_len = bvh.joints[b[1]].offset.length() + bvh.joints[b[2]].offset.length();
            Some((mesh, bvh_len))
        };
        let (mesh_leg, bvh_leg) = leg(["LeftUpLeg", "LeftLeg", "LeftFoot"]).ok_or_else(|| {
            GeometryError::invalid(
                source,
                "rig or BVH lacks LeftUpLeg/LeftLeg/LeftFoot (needed for the leg-length scale)",
            )
        })?;
        if bvh_leg <= 0.0 {
            return Err(GeometryError::invalid(source, "BVH leg has zero length"));
        }
        if bvh.num_frames() == 0 {
            return Err(GeometryError::invalid(source, "BVH has no frames"));
        }
        Ok(Retarget { bvh_joint, align, scale: mesh_leg / bvh_leg, t0: bvh.root_translation(0) })
    }

    /// The rig pose at one BVH frame.
    pub fn pose(&self, rig: &Rig, bvh: &Bvh, frame: usize) -> Pose {
        let g = bvh.global_rotations(frame);
        let mut world = vec![Mat3::IDENTITY; rig.len()];
        for j in 0..rig.len() {
            world[j] = match self.bvh_joint[j] {
                Some(b) => g[b] * self.align[j],
                None => rig.parents[j].map_or(Mat3::IDENTITY, |p| world[p]),
            };
        }
        let root = rig.rest[0] + self.scale * (bvh.root_translation(frame) - self.t0);
        pose_from_world(rig, &world, root)
    }

    /// Poses of the listed frames, in parallel.
    pub fn poses(&self, rig: &Rig, bvh: &Bvh, frames: &[usize]) -> Vec<Pose> {
        frames.par_iter().map(|&f| self.pose(rig, bvh, f)).collect()
    }
}

/// Resamples a clip to `fps`: the nearest source frame for each output time.
pub fn resample_frames(num_frames: usize, source_fps: f32, fps: f32) -> Vec<usize> {
    let duration = num_frames as f64 / source_fps as f64;
    let n = (duration * fps as f64).floor() as usize;
    (0..n)
        .map(|i| ((i as f64 * source_fps as f64 / fps as f64).round() as usize).min(num_frames.saturating_sub(1)))
        .collect()
}

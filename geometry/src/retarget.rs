//! Retargeting CMU BVH motion onto a rig: BVH **rotations only** (the mesh's own joint positions
//! give the bone offsets), the rest poses aligned on the limb bones, and the root translation
//! scaled by the ratio of leg lengths (BVH units → mm).
//!
//! `R_j(t) = G_b(t) · A_j` where `G_b` is the BVH global rotation of the joint mapped to `j` and
//! `A_j` the rest alignment (limb joints only; identity elsewhere). Root:
//! `x_root(t) = p_root + s (T(t) − T(0))`.
//!
//! [`RestAlignment::Minimal`] (the notes' reference): `A_j` is the minimal rotation taking the
//! mesh bone direction onto the BVH offset direction. It fixes the bone's direction but not its
//! roll, and the roll decides where a hinge bends: on CMU 01_01 onto the MakeHuman rig, the BVH's
//! elbow (whose forearm stays in one plane through the upper arm, a hinge) bends in a plane
//! rolled 21.6° about the upper arm from the mesh's own rest elbow plane, so the retargeted
//! forearm never returns to the rest bend (15.6° out of its plane) and the elbow bends sideways
//! against the mesh's anatomy.
//!
//! [`RestAlignment::Hinged`] (the default) rolls such a joint's `A_j` about its BVH bone
//! direction until the mesh's rest bend of the child bone lies on the side to which the BVH's
//! child bends — its hinge plane onto the mesh's — and aligns the limb joints below it by the
//! minimal rotation from the parent-aligned direction (`A_c = arc(A_p d_c → s_c) A_p`), so the
//! chain keeps the mesh's relative rest frames. A joint is a hinge's parent when its child bone
//! bends at rest by at least 10° and, over the clip, the child's BVH bone direction in the joint's
//! BVH frame stays within 1° rms of a plane through the joint's bone while flexing by at least
//! 5° rms. Bone directions, and so the joints at the limb bones' ends, are the same as
//! `Minimal`'s; the joints a hand carries besides its bone (thumb, fingers) follow its roll.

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

/// How the rest poses are aligned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RestAlignment {
    /// Every limb bone by the minimal rotation from the mesh's bone direction to the BVH's.
    Minimal,
    /// As `Minimal`, then each limb joint whose child bends at a hinge is rolled about its bone
    /// so that the BVH's hinge plane falls on the mesh's rest bend (module doc).
    Hinged,
}

#[derive(Clone, Debug)]
pub struct Retarget {
    /// For every rig joint, its BVH joint (None: follows its parent rigidly).
    pub bvh_joint: Vec<Option<usize>>,
    /// Rest-pose alignment `A_j`.
    pub align: Vec<Mat3>,
    /// Joints whose alignment was rolled onto their child's hinge ([`RestAlignment::Hinged`]).
    pub hinges: Vec<usize>,
    /// Millimetres per BVH unit.
    pub scale: f32,
    /// BVH root translation at frame 0.
    pub t0: Vec3,
}

impl Retarget {
    /// The retargeting with [`RestAlignment::Hinged`]; `source` names the BVH file in errors.
    pub fn new(rig: &Rig, bvh: &Bvh, map: &JointMap, source: &Path) -> Result<Retarget> {
        Self::with_alignment(rig, bvh, map, source, RestAlignment::Hinged)
    }

    /// The retargeting with the given rest alignment.
    pub fn with_alignment(
        rig: &Rig,
        bvh: &Bvh,
        map: &JointMap,
        source: &Path,
        alignment: RestAlignment,
    ) -> Result<Retarget> {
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
        // Per limb joint: the rig child its bone reaches and the BVH bone direction.
        let mut bone: Vec<Option<(usize, Vec3)>> = vec![None; rig.len()];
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
                bone[j] = Some((c, sum.normalize()));
            }
        }
        let mut hinges = Vec::new();
        if alignment == RestAlignment::Hinged && bvh.num_frames() > 0 {
            let mut composed = vec![false; rig.len()];
            for j in 0..rig.len() {
                if let (Some(p), Some((c, s))) = (rig.parents[j], bone[j])
                    && composed[p]
                {
                    // Below a rolled joint the chain keeps the mesh's relative rest frames.
                    let d = align[p] * (rig.rest[c] - rig.rest[j]).normalize();
                    align[j] = Mat3::from_quat(Quat::from_rotation_arc(d, s)) * align[p];
                    composed[j] = true;
                } else if let Some(roll) = hinge_roll(rig, bvh, &bvh_joint, &bone, &align, j) {
                    align[j] = roll * align[j];
                    composed[j] = true;
                    hinges.push(j);
                }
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
        Ok(Retarget { bvh_joint, align, hinges, scale: mesh_leg / bvh_leg, t0: bvh.root_translation(0) })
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

/// Smallest rest bend (degrees) of a child bone for its hinge plane to be defined.
const HINGE_MIN_BEND_DEG: f32 = 10.0;
/// Largest spread (rms, degrees) of the child bone out of its best plane for a hinge.
const HINGE_MAX_OFF_PLANE_DEG: f32 = 1.0;
/// Smallest flexion spread (rms, degrees) along the plane for the hinge to be measured.
const HINGE_MIN_FLEX_DEG: f32 = 5.0;

/// The roll about limb joint `j`'s BVH bone direction that puts the mesh's rest bend of its child
/// bone onto the side to which the BVH's child bone bends, when that child bends at a hinge:
/// over the clip, the child's BVH bone direction seen in `j`'s BVH frame stays in one plane
/// through `j`'s bone.
fn hinge_roll(
    rig: &Rig,
    bvh: &Bvh,
    bvh_joint: &[Option<usize>],
    bone: &[Option<(usize, Vec3)>],
    align: &[Mat3],
    j: usize,
) -> Option<Mat3> {
    let (c, s) = bone[j]?;
    let (gc, sc) = bone[c]?;
    let (bj, bc) = (bvh_joint[j]?, bvh_joint[c]?);
    let u = (rig.rest[c] - rig.rest[j]).normalize();
    let b = (rig.rest[gc] - rig.rest[c]).normalize();
    if u.dot(b).clamp(-1.0, 1.0).acos().to_degrees() < HINGE_MIN_BEND_DEG {
        return None;
    }
    // The child's direction in j's BVH frame, projected off j's bone: a hinge keeps it on a line.
    let (p, q) = s.any_orthonormal_pair();
    let (mut sxx, mut sxy, mut syy, mut mean) = (0.0f64, 0.0f64, 0.0f64, Vec3::ZERO);
    let n = bvh.num_frames();
    for f in 0..n {
        let g = bvh.global_rotations(f);
        let d = g[bj].transpose() * g[bc] * sc;
        let e = d - d.dot(s) * s;
        let (x, y) = (e.dot(p) as f64, e.dot(q) as f64);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
        mean += e;
    }
    let (sxx, sxy, syy) = (sxx / n as f64, sxy / n as f64, syy / n as f64);
    let half_trace = 0.5 * (sxx + syy);
    let root = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let (major, minor) = ((half_trace + root).max(0.0).sqrt(), (half_trace - root).max(0.0).sqrt());
    if minor.asin().to_degrees() > HINGE_MAX_OFF_PLANE_DEG as f64
        || major.asin().to_degrees() < HINGE_MIN_FLEX_DEG as f64
    {
        return None;
    }
    // The major axis of the 2×2 second moment, signed toward the mean bend.
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let mut flex = (p * angle.cos() as f32 + q * angle.sin() as f32).normalize();
    if flex.dot(mean) < 0.0 {
        flex = -flex;
    }
    let bend = align[j] * (b - b.dot(u) * u);
    let bend = (bend - bend.dot(s) * s).normalize();
    let roll = bend.cross(flex).dot(s).atan2(bend.dot(flex));
    Some(Mat3::from_axis_angle(s, roll))
}

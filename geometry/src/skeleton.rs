//! Pose parameterisation and forward kinematics.
//!
//! A [`Pose`] is the root joint's translation from its rest position (mm) plus one local
//! axis-angle rotation per joint (radians). Forward kinematics chains the local rotations from
//! the root, `R_j = R_parent · L_j`, and moves joints rigidly with their parent,
//! `x_j = x_parent + R_parent (p_j − p_parent)`. The networks' *pose vector* is the local
//! rotations of every non-root joint — the global 6 DoF (root translation and rotation) dropped.

use crate::rig::Rig;
use glam::{DMat3, DQuat, DVec3, Mat3, Vec3};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Root displacement from its rest position, mm.
    pub translation: Vec3,
    /// Local rotation of every joint (axis × angle, radians), in rig order.
    pub rotations: Vec<Vec3>,
}

/// World rotation and position of every joint.
#[derive(Clone, Debug)]
pub struct JointTransforms {
    pub rotations: Vec<Mat3>,
    /// Millimetres.
    pub positions: Vec<Vec3>,
}

impl Pose {
    /// The rest pose: no translation, identity rotations.
    pub fn rest(num_joints: usize) -> Self {
        Pose { translation: Vec3::ZERO, rotations: vec![Vec3::ZERO; num_joints] }
    }

    /// Local rotations of joints 1.. (the root is joint 0), flattened: `3 × (J − 1)` values.
    pub fn pose_vector(&self) -> Vec<f32> {
        self.rotations[1..].iter().flat_map(|r| r.to_array()).collect()
    }

    /// The global 6 DoF: root translation (mm) and root rotation (axis-angle).
    pub fn global(&self) -> (Vec3, Vec3) {
        (self.translation, self.rotations[0])
    }
}

/// Length of the pose vector for a rig.
pub fn pose_dim(rig: &Rig) -> usize {
    3 * (rig.len() - 1)
}

/// Rotation matrix of an axis-angle vector (Rodrigues), computed in f64.
pub fn axis_angle_to_mat3(r: Vec3) -> Mat3 {
    let r = r.as_dvec3();
    let angle = r.length();
    if angle < 1e-12 {
        return Mat3::IDENTITY;
    }
    DMat3::from_axis_angle(r / angle, angle).as_mat3()
}

/// Axis-angle vector of a rotation matrix (angle in [0, π]).
pub fn mat3_to_axis_angle(m: Mat3) -> Vec3 {
    let q = DQuat::from_mat3(&m.as_dmat3()).normalize();
    // Take the short way round so the angle stays in [0, π].
    let q = if q.w < 0.0 { -q } else { q };
    let s = DVec3::new(q.x, q.y, q.z);
    let sin_half = s.length();
    if sin_half < 1e-12 {
        return Vec3::ZERO;
    }
    let angle = 2.0 * sin_half.atan2(q.w);
    (s / sin_half * angle).as_vec3()
}

/// Forward kinematics of one pose.
pub fn forward_kinematics(rig: &Rig, pose: &Pose) -> JointTransforms {
    assert_eq!(pose.rotations.len(), rig.len(), "pose has {} joints, rig {}", pose.rotations.len(), rig.len());
    let n = rig.len();
    let mut rotations = vec![Mat3::IDENTITY; n];
    // Joint displacements d_j = x_j − p_j, so that the rest pose gives exactly x_j = p_j.
    let mut disp = vec![Vec3::ZERO; n];
    for j in 0..n {
        let local = axis_angle_to_mat3(pose.rotations[j]);
        match rig.parents[j] {
            None => {
                rotations[j] = local;
                disp[j] = pose.translation;
            }
            Some(p) => {
                rotations[j] = rotations[p] * local;
                disp[j] = disp[p] + (rotations[p] - Mat3::IDENTITY) * (rig.rest[j] - rig.rest[p]);
            }
        }
    }
    let positions = rig.rest.iter().zip(&disp).map(|(p, d)| *p + *d).collect();
    JointTransforms { rotations, positions }
}

/// The pose whose forward kinematics gives these world rotations (and root position, mm).
pub fn pose_from_world(rig: &Rig, world: &[Mat3], root_position: Vec3) -> Pose {
    let rotations = (0..rig.len())
        .map(|j| {
            let local = match rig.parents[j] {
                None => world[j],
                Some(p) => world[p].transpose() * world[j],
            };
            mat3_to_axis_angle(local)
        })
        .collect();
    Pose { translation: root_position - rig.rest[0], rotations }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::FRAC_PI_2;

    /// A 3-joint chain along +x: root at the origin, joints at 100 mm and 250 mm.
    pub fn chain() -> Rig {
        Rig {
            names: vec!["a".into(), "b".into(), "c".into()],
            parents: vec![None, Some(0), Some(1)],
            rest: vec![Vec3::ZERO, Vec3::new(100.0, 0.0, 0.0), Vec3::new(250.0, 0.0, 0.0)],
        }
    }

    #[test]
    fn three_joint_chain_matches_hand_computed_transforms() {
        let rig = chain();
        // Root +90° about z, joint b −90° about z, translation (0, 0, 10).
        let pose = Pose {
            translation: Vec3::new(0.0, 0.0, 10.0),
            rotations: vec![Vec3::new(0.0, 0.0, FRAC_PI_2), Vec3::new(0.0, 0.0, -FRAC_PI_2), Vec3::new(1.0, 0.0, 0.0)],
        };
        let fk = forward_kinematics(&rig, &pose);
        // Root turns the chain to +y: b sits at (0, 100, 10); b's −90° turns it back to +x: c at (150, 100, 10).
        assert!((fk.positions[1] - Vec3::new(0.0, 100.0, 10.0)).length() < 1e-4);
        assert!((fk.positions[2] - Vec3::new(150.0, 100.0, 10.0)).length() < 1e-4);
        // World rotation of b is the identity (the two z rotations cancel); c's is Rx(1 rad).
        assert!(fk.rotations[1].abs_diff_eq(Mat3::IDENTITY, 1e-6));
        let (s, c) = 1f32.sin_cos();
        let rx = Mat3::from_cols(Vec3::X, Vec3::new(0.0, c, s), Vec3::new(0.0, -s, c));
        assert!(fk.rotations[2].abs_diff_eq(rx, 1e-6));
        assert_eq!(pose.pose_vector().len(), pose_dim(&rig));
    }

    #[test]
    fn world_rotations_round_trip_through_a_pose() {
        let rig = chain();
        let pose = Pose {
            translation: Vec3::new(5.0, -3.0, 2.0),
            rotations: vec![Vec3::new(0.3, -1.2, 0.5), Vec3::new(2.9, 0.4, -0.1), Vec3::new(0.0, 0.0, -3.1)],
        };
        let fk = forward_kinematics(&rig, &pose);
        let back = pose_from_world(&rig, &fk.rotations, fk.positions[0]);
        for (a, b) in pose.rotations.iter().zip(&back.rotations) {
            assert!((*a - *b).length() < 1e-5, "{a} vs {b}");
        }
        assert!((back.translation - pose.translation).length() < 1e-5);
    }
}

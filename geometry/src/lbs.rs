//! Linear blend skinning `W(V, θ)`: `v' = Σ_j w_j (R_j (v − p_j) + x_j)`, and its inverse (the
//! per-vertex blended transform inverted), for one pose or a batch of frames in parallel.

use crate::rig::{Rig, SkinWeights};
use crate::skeleton::{JointTransforms, Pose, forward_kinematics};
use glam::{Affine3A, DMat3, Mat3, Mat3A, Vec3, Vec3A};
use rayon::prelude::*;

/// Per-joint skinning transforms `v ↦ R_j (v − p_j) + x_j` of a posed skeleton.
pub fn skinning_transforms(rig: &Rig, fk: &JointTransforms) -> Vec<Affine3A> {
    (0..rig.len())
        .map(|j| {
            // x_j − R_j p_j, written so that the rest pose gives exactly zero.
            let r = fk.rotations[j];
            let t = (fk.positions[j] - rig.rest[j]) - (r - Mat3::IDENTITY) * rig.rest[j];
            Affine3A::from_mat3_translation(r, t)
        })
        .collect()
}

/// Skinning transforms as `[J, 3, 4]` row-major `[R | t]` (the layout of the datasets' and the
/// networks' `joint_transforms`).
pub fn transforms_3x4(transforms: &[Affine3A]) -> Vec<f32> {
    transforms
        .iter()
        .flat_map(|a| {
            let m = Mat3::from(a.matrix3);
            let t = a.translation;
            (0..3).flat_map(move |r| [m.row(r).x, m.row(r).y, m.row(r).z, t[r]])
        })
        .collect()
}

/// The blended transform of one vertex, accumulated as `I + Σ w_j (A_j − I)` (equal to
/// `Σ w_j A_j` since the weights sum to one) so that the rest pose is reproduced bit for bit.
#[inline]
fn blend(weights: &SkinWeights, v: usize, transforms: &[Affine3A]) -> Affine3A {
    let mut m = Mat3A::ZERO;
    let mut t = Vec3A::ZERO;
    for (j, w) in weights.of(v) {
        let a = &transforms[j];
        m += (a.matrix3 - Mat3A::IDENTITY) * w;
        t += a.translation * w;
    }
    let m = m + Mat3A::IDENTITY;
    Affine3A { matrix3: m, translation: t }
}

/// Skins rest-pose vertices (mm) with the given joint transforms.
pub fn lbs(rest: &[Vec3], weights: &SkinWeights, transforms: &[Affine3A]) -> Vec<Vec3> {
    assert_eq!(rest.len(), weights.num_vertices());
    rest.iter().enumerate().map(|(v, p)| blend(weights, v, transforms).transform_point3(*p)).collect()
}

/// Unposes posed vertices: inverts each vertex's blended transform (in f64).
pub fn inverse_lbs(posed: &[Vec3], weights: &SkinWeights, transforms: &[Affine3A]) -> Vec<Vec3> {
    assert_eq!(posed.len(), weights.num_vertices());
    posed
        .iter()
        .enumerate()
        .map(|(v, p)| {
            let a = blend(weights, v, transforms);
            let m =
                DMat3::from_cols(a.matrix3.x_axis.as_dvec3(), a.matrix3.y_axis.as_dvec3(), a.matrix3.z_axis.as_dvec3());
            (m.inverse() * (p.as_dvec3() - a.translation.as_dvec3())).as_vec3()
        })
        .collect()
}

/// `W(V, θ)` for one pose.
pub fn pose_vertices(rig: &Rig, weights: &SkinWeights, rest: &[Vec3], pose: &Pose) -> Vec<Vec3> {
    lbs(rest, weights, &skinning_transforms(rig, &forward_kinematics(rig, pose)))
}

/// `W(V, θ_t)` for every frame, frames in parallel.
pub fn pose_vertices_batch(rig: &Rig, weights: &SkinWeights, rest: &[Vec3], poses: &[Pose]) -> Vec<Vec<Vec3>> {
    poses.par_iter().map(|p| pose_vertices(rig, weights, rest, p)).collect()
}

/// Inverse LBS of every frame's posed vertices with that frame's pose, frames in parallel.
pub fn unpose_vertices_batch(rig: &Rig, weights: &SkinWeights, posed: &[Vec<Vec3>], poses: &[Pose]) -> Vec<Vec<Vec3>> {
    assert_eq!(posed.len(), poses.len());
    posed
        .par_iter()
        .zip(poses)
        .map(|(v, p)| inverse_lbs(v, weights, &skinning_transforms(rig, &forward_kinematics(rig, p))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> (Rig, SkinWeights, Vec<Vec3>) {
        let rig = Rig {
            names: vec!["a".into(), "b".into()],
            parents: vec![None, Some(0)],
            rest: vec![Vec3::ZERO, Vec3::new(100.0, 0.0, 0.0)],
        };
        // Vertex 0 on a, vertex 1 on b, vertex 2 half and half.
        let w = SkinWeights { offsets: vec![0, 1, 2, 4], joints: vec![0, 1, 0, 1], weights: vec![1.0, 1.0, 0.5, 0.5] };
        (rig, w, vec![Vec3::new(50.0, 10.0, 0.0), Vec3::new(200.0, 0.0, 0.0), Vec3::new(100.0, 0.0, 5.0)])
    }

    #[test]
    fn blended_vertices_match_hand_computation() {
        let (rig, w, rest) = chain();
        let pose = Pose {
            translation: Vec3::new(0.0, 0.0, 0.0),
            rotations: vec![Vec3::ZERO, Vec3::new(0.0, 0.0, std::f32::consts::FRAC_PI_2)],
        };
        let out = pose_vertices(&rig, &w, &rest, &pose);
        assert!((out[0] - rest[0]).length() < 1e-4);
        // b turns 90° about z around (100, 0, 0): (200, 0, 0) → (100, 100, 0).
        assert!((out[1] - Vec3::new(100.0, 100.0, 0.0)).length() < 1e-4);
        // On the joint, both transforms agree: it does not move.
        assert!((out[2] - rest[2]).length() < 1e-4);
    }
}

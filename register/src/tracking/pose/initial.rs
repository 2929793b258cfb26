//! The rigid initial pose of a frame's pose fit: the rest pose aligned to the detected keypoints.

use crate::tracking::FrameObservation;
use geometry::rig::Rig;
use geometry::skeleton::{Pose, mat3_to_axis_angle};
use glam::{DMat3, DQuat, DVec3};

/// The rest pose rigidly aligned to the detected keypoints (Horn's closed-form absolute
/// orientation on the rig's rest joints); only a translation with fewer than three keypoints,
/// the rest pose with none.
pub fn initial_pose(rig: &Rig, obs: &FrameObservation) -> Pose {
    let kp = obs.keypoints(rig.len());
    let mut pose = Pose::rest(rig.len());
    if kp.is_empty() {
        return pose;
    }
    let a_mean = kp.iter().map(|(j, _)| rig.rest[*j].as_dvec3()).sum::<DVec3>() / kp.len() as f64;
    let b_mean = kp.iter().map(|(_, k)| *k).sum::<DVec3>() / kp.len() as f64;
    let mut r = DMat3::IDENTITY;
    if kp.len() >= 3 {
        // S_ab = Σ a_a b_b over the centred pairs.
        let mut s = [[0.0f64; 3]; 3];
        for (j, k) in &kp {
            let a = (rig.rest[*j].as_dvec3() - a_mean).to_array();
            let b = (*k - b_mean).to_array();
            for (x, row) in s.iter_mut().enumerate() {
                for (y, v) in row.iter_mut().enumerate() {
                    *v += a[x] * b[y];
                }
            }
        }
        let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
        let n = [
            [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
            [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
            [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
            [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
        ];
        // Largest eigenvector: repeated squaring of the shifted matrix (the shift makes the
        // spectrum positive), whose columns all converge to it; take the longest column.
        let shift: f64 = n.iter().flatten().map(|v| v.abs()).sum::<f64>() + 1e-9;
        let mut m = n;
        (0..4).for_each(|i| m[i][i] += shift);
        for _ in 0..60 {
            let mut sq = [[0.0f64; 4]; 4];
            for i in 0..4 {
                for j in 0..4 {
                    sq[i][j] = (0..4).map(|k| m[i][k] * m[k][j]).sum();
                }
            }
            let norm = sq.iter().flatten().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
            m = sq.map(|row| row.map(|v| v / norm));
        }
        let col = (0..4)
            .max_by(|&a, &b| {
                (0..4)
                    .map(|i| m[i][a] * m[i][a])
                    .sum::<f64>()
                    .total_cmp(&(0..4).map(|i| m[i][b] * m[i][b]).sum::<f64>())
            })
            .unwrap();
        let q: [f64; 4] = std::array::from_fn(|i| m[i][col]);
        r = DMat3::from_quat(DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
    }
    let root = rig.rest[0].as_dvec3();
    let x0 = r * (root - a_mean) + b_mean;
    pose.translation = (x0 - root).as_vec3();
    pose.rotations[0] = mat3_to_axis_angle(r.as_mat3());
    pose
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::skeleton::forward_kinematics;
    use glam::{Mat3, Vec3};

    #[test]
    fn initial_pose_aligns_the_rest_joints_to_rigidly_moved_keypoints() {
        let rig = Rig {
            names: vec!["a".into(), "b".into(), "c".into(), "d".into()],
            parents: vec![None, Some(0), Some(1), Some(0)],
            rest: vec![
                Vec3::new(10.0, 900.0, 0.0),
                Vec3::new(10.0, 1200.0, 20.0),
                Vec3::new(200.0, 1300.0, 0.0),
                Vec3::new(-100.0, 850.0, 30.0),
            ],
        };
        let r = Mat3::from_axis_angle(Vec3::new(0.3, 1.0, -0.2).normalize(), 2.5);
        let t = Vec3::new(100.0, -50.0, 300.0);
        let kp: Vec<Option<Vec3>> = rig.rest.iter().map(|p| Some(r * *p + t)).collect();
        let obs = FrameObservation { scan_points: &[], scan_normals: None, joint_keypoints: &kp };
        let fk = forward_kinematics(&rig, &initial_pose(&rig, &obs));
        for (x, k) in fk.positions.iter().zip(&kp) {
            assert!((*x - k.unwrap()).length() < 1e-2, "{x} vs {k:?}");
        }
    }
}

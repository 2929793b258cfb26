//! The pose fit of stage 1 (see the parent module's notes): Levenberg–Marquardt over the joint
//! angles and root translation (`problem`: the energy, its Jacobians and the LM loop) and the
//! rigid initial pose (`initial`).

mod initial;
mod problem;

pub use initial::initial_pose;

use super::{FrameObservation, TrackingConfig};
use geometry::rig::{Rig, SkinWeights};
use geometry::skeleton::Pose;
use geometry::spatial::PointKdTree;
use glam::{DVec3, Vec3};
use problem::{PoseProblem, PoseState};

/// Translations of the garment's parts over the body, fitted with the pose (the body-pose refit
/// after the segmentation, `super::refit_body_pose`): vertex v moves with part `part[v]`'s
/// (0: none; parts 1, 2, …).
pub(super) struct GarmentTranslation<'a> {
    pub part: &'a [u8],
    /// Weight of each translation's prior toward zero, per mm².
    pub prior: f32,
}

/// Joint angles (+ root translation) fitting the scan and keypoints, starting from `init` (the
/// previous frame's pose, or [`initial_pose`]). See the module notes for the energy and the
/// analytic Jacobians; `rest` and `faces` are the body model's rest shape (mm) and topology.
pub fn fit_pose(
    rig: &Rig,
    weights: &SkinWeights,
    rest: &[Vec3],
    faces: &[[u32; 3]],
    obs: &FrameObservation,
    init: &Pose,
    cfg: &TrackingConfig,
) -> Pose {
    let tree = PointKdTree::new(obs.scan_points);
    fit_pose_with_tree(rig, weights, rest, faces, obs, &tree, init, None, cfg).0
}

/// [`fit_pose`] with the scan's k-d tree and, optionally, garment translations (returned, one per
/// part, mm).
#[allow(clippy::too_many_arguments)]
pub(super) fn fit_pose_with_tree(
    rig: &Rig,
    weights: &SkinWeights,
    rest: &[Vec3],
    faces: &[[u32; 3]],
    obs: &FrameObservation,
    tree: &PointKdTree,
    init: &Pose,
    garment: Option<&GarmentTranslation>,
    cfg: &TrackingConfig,
) -> (Pose, Vec<Vec3>) {
    assert_eq!(rest.len(), weights.num_vertices(), "rest shape and skinning weights differ in vertex count");
    assert!(garment.is_none_or(|g| g.part.len() == rest.len()), "one garment part per vertex");
    assert_eq!(init.rotations.len(), rig.len(), "initial pose and rig differ in joint count");
    let mut problem = PoseProblem::new(rig, weights, rest, faces, init, obs, cfg);
    let mut garment_parts = 0;
    if let Some(g) = garment {
        garment_parts = g.part.iter().copied().max().unwrap_or(0) as usize;
        problem.garment = Some(g.part);
        problem.w_garment = g.prior as f64;
        problem.num_params += 3 * garment_parts;
    }
    // `pose_fixed_joints` keep their start rotation throughout.
    let fixed: Vec<bool> = rig.names.iter().map(|n| cfg.pose_fixed_joints.iter().any(|f| f == n)).collect();
    problem.frozen = fixed.clone();
    let mut st = PoseState::new(rig, init.clone());
    st.garment = vec![DVec3::ZERO; garment_parts];
    let mut lambda = cfg.lm_initial_damping as f64;
    let per_joint = 1.0 / rig.len().max(1) as f64;
    let (w_start, w_end) = (cfg.keypoint_weight_start as f64 * per_joint, cfg.keypoint_weight as f64 * per_joint);
    problem.w_kp = w_start;
    if !problem.keypoints.is_empty() {
        // Keypoints only: no trust region (the keypoints are never wrong by much), and with no
        // scan to follow, as many steps as the whole fit would take.
        let steps = if tree.is_empty() {
            cfg.pose_keypoint_steps + cfg.pose_iterations * cfg.pose_lm_steps
        } else {
            cfg.pose_keypoint_steps
        };
        let max_step = std::mem::replace(&mut problem.max_step, f64::INFINITY);
        st = problem.levenberg_marquardt(st, steps, &mut lambda);
        problem.max_step = max_step;
    }
    if !tree.is_empty() {
        // Joints whose rotation no keypoint below them observes (hand and foot ends, the head,
        // joints whose children were not detected) wait for the first `pose_frozen_iterations`
        // ICP iterations: their early correspondences are wrong while their parents move.
        let mut observed = vec![false; rig.len()];
        for &(j, _) in &problem.keypoints {
            for &k in &problem.chains[j][1..] {
                observed[k] = true;
            }
        }
        for it in 0..cfg.pose_iterations {
            for (k, frozen) in problem.frozen.iter_mut().enumerate() {
                *frozen = (fixed[k] || !observed[k] && it < cfg.pose_frozen_iterations) && rig.parents[k].is_some();
            }
            let t = if cfg.pose_iterations > 1 { it as f64 / (cfg.pose_iterations - 1) as f64 } else { 1.0 };
            problem.w_kp = if w_start > 0.0 && w_end > 0.0 {
                w_start * (w_end / w_start).powf(t)
            } else {
                w_start + (w_end - w_start) * t
            };
            problem.correspond(&st, tree, obs, cfg);
            lambda = lambda.max(cfg.lm_initial_damping as f64);
            st = problem.levenberg_marquardt(st, cfg.pose_lm_steps, &mut lambda);
        }
    }
    (st.pose, st.garment.iter().map(|g| g.as_vec3()).collect())
}

//! Stage 1 of the registration (supplementary §1.2): single-layer surface tracking of the body
//! model to per-frame fused scans and 3-D keypoints. All lengths are millimetres.
//!
//! Three solvers, combined by [`track_sequence`]:
//!
//! * [`fit_pose`]: joint angles θ (local axis-angle per joint) and the root translation of the
//!   skinned mesh `W(V, θ)`, by Levenberg–Marquardt over
//!   `E(θ) = w_icp/N Σ ω_i (n_i·(p_i − c_i))² + w_scan/M Σ ω_k (n_k·(p_k − s_k))²
//!         + w_kp/J Σ_j |x_j − k_j|² + w_prior Σ_j |log(L_j L⁰_jᵀ)|² + w_tw Σ_j (a_j · log L_j)²
//!         + w_h Σ_j (h_j · L_j b_j)²`:
//!   point-to-plane ICP both ways — every `pose_vertex_stride`-th posed vertex `p_i` to its
//!   nearest scan point `c_i`, and up to `pose_scan_points` scan points `s_k` to their nearest
//!   used vertex — with the scan point's normal (the vertex's when the scan has none); pairs
//!   farther than `pose_max_distance_mm` or with normals more than `acos(normal_min_cos)` apart
//!   are dropped, the rest weighted by Cauchy weights `1/(1 + (d/σ)²)` times
//!   `pose_inside_weight` where the vertex lies inside the scan (a garment makes the scan an
//!   outer bound of the body); keypoint residuals on the forward-kinematics joints `x_j`; a
//!   prior towards the initial pose's local rotations `L⁰_j`; a twist prior on the rotation of
//!   each single-child joint about its rest bone direction `a_j`; a hinge prior
//!   `w_h Σ_j (h_j · L_j b_j)²` keeping each elbow's bone `b_j` in its rest bend plane (normal
//!   `h_j`), so that the elbow bends as a hinge and the upper arm takes the twist a sleeve hides. `N`, `M` and `J` (vertices used,
//!   scan points used, rig joints) normalise the terms, so the weights do not depend on the
//!   sampling or on how many keypoints were detected.
//!
//!   Jacobians are analytic. The update is a world-frame rotation `δ_k` of every joint about its
//!   own position (carrying its subtree) plus a root translation `δ_t`, so for a vertex
//!   `∂p/∂δ_k · δ = δ × (Σ_{j ∈ subtree(k)} w_j G_j(v) − W_k x_k)` (`G_j(v)`: the vertex moved
//!   by joint j's skinning transform, `W_k`: its weight on k's subtree), for a joint
//!   `∂x_j/∂δ_k · δ = δ × (x_j − x_k)` (k a strict ancestor), and `∂/∂δ_t = I`. A step is
//!   applied as `L_k ← exp(R_parentᵀ δ_k) L_k`. The 3 + 3J normal equations are dense, solved by
//!   Cholesky with Marquardt damping; a step is kept only if it lowers the energy (pairs fixed),
//!   else the damping grows. A unit test checks the gradient against finite differences.
//!
//!   Convergence from a distant start (frame 0: the rest pose aligned to the keypoints by
//!   [`initial_pose`]) rests on a schedule: `pose_keypoint_steps` keypoint-only steps; then
//!   `pose_iterations` ICP iterations (pairs recomputed each, `pose_lm_steps` LM steps each) in
//!   which the keypoint weight decays geometrically from `keypoint_weight_start` to
//!   `keypoint_weight`; every joint rotates at most `pose_max_step_deg` per step (a trust
//!   region); and joints that no keypoint below them observes (thumbs, toes, the head, joints
//!   whose children were missed) stay fixed for the first `pose_frozen_iterations` (by default
//!   all of them: left free, fingers curl into the palm and hands flip within a few frames of a
//!   sequence, and the sequence carries the error on), since their
//!   early correspondences are wrong while their parents still move. The `pose_fixed_joints`
//!   (the CMU rig's zero-length hip joints) keep their start rotation always: turning them about
//!   the pelvis undoes a turn of the root at the hip keypoints, so the pelvis's turn was left to
//!   the surface, and under a 30 mm-loose garment it turned 30° (the inner layer slid 30–48 mm
//!   over the lower torso).
//! * [`fit_offsets`]: per-vertex offsets `d` on top of the skinned mesh `s` by non-rigid ICP.
//!   Each outer iteration matches every vertex of `s + d` to its nearest scan point — dropped if
//!   farther than `offset_max_distance_mm`, with incompatible normals, or more than
//!   `offset_max_tangential_mm` off along the scan point's tangent plane (a vertex at a hole's
//!   rim reaching across the hole), then optionally the worst `offset_trim_fraction` — and
//!   solves `min ∫ m |s + d − t|² dA + ℓ⁴ ∫ (Δd)² dA + ε ∫ |d|² dA` (`m` = 1 on matched
//!   vertices, 0 on the rest, which the regulariser carries: a biharmonic fill of the holes).
//!   `t` is the vertex projected onto the scan point's tangent plane (point-to-plane, linearised
//!   as a projected point target so that x, y and z share one matrix). `Δ` is the cotangent
//!   Laplace–Beltrami operator of the skinned surface with barycentric areas, so the smoothing
//!   length `ℓ = offset_smoothing_mm` means the same everywhere on the irregular body mesh; the
//!   sparse SPD system is factorised by faer's Cholesky (one symbolic analysis per topology).
//! * [`refit_body_pose`] (after the segmentation, the project's addition): the pose refitted
//!   with more unknowns, a translation `g_p` per part of the garment over the body (by default
//!   one part, the whole garment; `garment_parts` splits off sleeves) — a vertex the frame's
//!   segmentation labels clothing is posed at `W(V, θ)_v + g_p(v)` — each with a prior
//!   `w_g |g_p|²`: the garment's lag is explained by the `g_p` instead of a bent spine.
//! * [`personalise_rest_shape`]: each frame's tracked surface unposed by inverse LBS, a robust
//!   per-vertex mean (coordinate-wise median, then Cauchy-weighted IRLS, frames down-weighted
//!   where the blended skinning matrix collapses), and the displacement from the template
//!   smoothed by the same solve (`rest_smoothing_mm`), then made left-right symmetric
//!   (`rest_symmetric`, the project's addition: averaged with its mirror across the template's
//!   x = 0 plane, so that a chest the peak frames tracked turned does not twist the rest shape).

use geometry::lbs::{lbs, skinning_transforms};
use geometry::mesh::TriMesh;
use geometry::rig::{Rig, SkinWeights};
use geometry::skeleton::{Pose, axis_angle_to_mat3, forward_kinematics, mat3_to_axis_angle};
use geometry::spatial::PointKdTree;
use glam::{DVec3, Mat3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

mod dense;
mod offsets;
mod pose;
mod rest_shape;

pub use offsets::fit_offsets;
use offsets::{LaplacianSolver, fit_offsets_with};
use pose::{GarmentTranslation, fit_pose_with_tree};

pub use pose::{fit_pose, initial_pose};
pub use rest_shape::personalise_rest_shape;
use rest_shape::personalise_with;

/// Weights and iteration counts of the tracking stage (see the module notes for the energies).
/// Distances in mm; energy weights multiply mean squared mm (or squared radians for the prior).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TrackingConfig {
    // --- pose fit ---
    /// Keypoint-only Levenberg–Marquardt steps at the start of each pose fit.
    pub pose_keypoint_steps: usize,
    /// Outer ICP iterations of the pose fit (pairs recomputed each time).
    pub pose_iterations: usize,
    /// LM steps per outer iteration, pairs fixed.
    pub pose_lm_steps: usize,
    /// Every k-th body vertex makes a mesh → scan pair (1 = all).
    pub pose_vertex_stride: usize,
    /// At most about this many scan points (evenly strided) make scan → mesh pairs.
    pub pose_scan_points: usize,
    /// Weight of the mean squared point-to-plane residual of the mesh → scan pairs (per mm²).
    pub pose_icp_weight: f32,
    /// Weight of the mean squared point-to-plane residual of the scan → mesh pairs (per mm²).
    pub pose_scan_weight: f32,
    /// Weight of the mean (over the rig's joints) squared keypoint error at the last ICP
    /// iteration (per mm²).
    pub keypoint_weight: f32,
    /// Keypoint weight of the keypoint-only steps and the first ICP iteration, from which it
    /// decays geometrically to `keypoint_weight` (keypoints lead the coarse alignment, the scan
    /// the fine one).
    pub keypoint_weight_start: f32,
    /// Weight of the prior towards the initial pose (per rad² of each joint's local rotation).
    pub pose_prior_weight: f32,
    /// Weight of the twist prior (per rad²): the rotation about its bone of each joint of
    /// `pose_twist_joints` that has one child — spine segments, neck and clavicles, which twist
    /// little and whose twist neither keypoints nor a loose garment's scan observe — is held near
    /// zero (otherwise it drifts, and the body under the clothing turns with it).
    pub pose_twist_weight: f32,
    /// Joint names of the twist prior (the arms' and legs' twist is real motion and stays free).
    pub pose_twist_joints: Vec<String>,
    /// Weight of the hinge prior (per squared sine): each joint of `pose_hinge_joints` — the
    /// elbows — keeps its bone in the plane of its rest bend (the rig's rest upper arm and forearm),
    /// so the elbow bends as a hinge and the upper arm's twist, which a sleeve hides, follows the
    /// forearm's direction (the project's addition; module doc, BENCHMARKS.md). 0: off.
    pub pose_hinge_weight: f32,
    /// Joint names of the hinge prior (each needs a parent, one child and a rest bend of ≥ 10°).
    pub pose_hinge_joints: Vec<String>,
    /// Factor on the pairs whose vertex lies inside (behind) the scan surface: a garment makes
    /// the scan an outer bound of the body, so the body inside it is expected, outside it wrong
    /// (as in Zhang et al. 2017). 1 makes the term symmetric.
    pub pose_inside_weight: f32,
    /// Pose ICP pairs farther apart than this are dropped (mm).
    pub pose_max_distance_mm: f32,
    /// Scale σ of the Cauchy weights `1/(1 + (d/σ)²)` of the pose ICP pairs (mm).
    pub pose_robust_scale_mm: f32,
    /// ICP iterations during which joints that no keypoint observes stay fixed (≥
    /// `pose_iterations`: always).
    pub pose_frozen_iterations: usize,
    /// Joints whose local rotation always keeps its start (the rest pose's on the first frame):
    /// the CMU rig's zero-length hip joints, whose rotation about the pelvis would otherwise undo
    /// a turn of the pelvis (`Hips`) at the hip keypoints, leaving the pelvis's turn to the
    /// surface alone — under a loose garment it turned 30°.
    pub pose_fixed_joints: Vec<String>,
    /// Largest rotation of one joint in one LM step (degrees; keypoint-only steps are free).
    pub pose_max_step_deg: f32,
    /// Initial Marquardt damping (relative to the normal equations' diagonal).
    pub lm_initial_damping: f32,
    /// ICP pairs whose unit normals have a smaller dot product are dropped (pose and offsets).
    pub normal_min_cos: f32,
    // --- offsets ---
    /// Outer non-rigid ICP iterations of the offset fit.
    pub offset_iterations: usize,
    /// Offset ICP pairs farther apart than this are dropped (mm).
    pub offset_max_distance_mm: f32,
    /// Offset ICP pairs whose gap along the scan point's tangent plane exceeds this are dropped
    /// (mm): vertices at a hole's rim would otherwise match across the hole.
    pub offset_max_tangential_mm: f32,
    /// Fraction of the remaining pairs with the largest point-to-plane residuals dropped on
    /// iterations after the first (0 = none).
    pub offset_trim_fraction: f32,
    /// Smoothing length ℓ of the offsets (mm): regulariser `ℓ⁴ ∫ (Δd)² dA` against the data term
    /// `∫ |s + d − t|² dA`, so offset patterns much wider than ℓ are followed and much narrower
    /// ones (noise) smoothed away.
    pub offset_smoothing_mm: f32,
    /// Fraction of the in-plane gap to the matched scan point added to the point-to-plane
    /// target (0 = pure point-to-plane).
    pub offset_tangential_weight: f32,
    /// Weight ε of `∫ |d|² dA`, which keeps the system definite (relative to the data term).
    pub offset_damping: f32,
    // --- sequence ---
    /// `keypoint_weight` of [`track_sequence`]'s first pass, which fits the template rather
    /// than the subject's shape (so the scan pulls the joints off): keypoints lead there.
    pub template_keypoint_weight: f32,
    /// `pose_iterations` of the second pass's refit (from the first pass's pose, with the
    /// personalised rest shape), and of the pose fit of a part with shared templates.
    pub refit_pose_iterations: usize,
    /// `pose_prior_weight` of that refit: its prior pulls toward the first pass's pose, which
    /// the sequential first pass needed (frame to frame) but the refit does not.
    pub refit_prior_weight: f32,
    /// Capture frames per chain of the sequential pose tracking (0: one chain over the
    /// registered frames). Each frame's pose fit starts from the previous frame's pose, except
    /// the first of a chain, which starts from its keypoints ([`initial_pose`]); a chain starts at
    /// every multiple of this capture frame. With it set, a registration split at chain starts
    /// (`twolayer register --shard`, whose shards are whole chains) equals the unsplit one
    /// (the project's, for array jobs; docs/scale.md).
    pub chain_frames: usize,
    /// Peak-pose frames used for the personalised rest shape.
    pub peak_frames: usize,
    /// Smoothing length (mm) of the rest shape's displacement from the template (as
    /// `offset_smoothing_mm`).
    pub rest_smoothing_mm: f32,
    /// Scale of the Cauchy weights of the per-vertex robust mean over frames (mm).
    pub rest_robust_scale_mm: f32,
    /// IRLS iterations of that robust mean.
    pub rest_robust_iterations: usize,
    /// Make the rest shape's displacement from the template left-right symmetric (each vertex
    /// averaged with its mirror's, mirrored across the template's x = 0 plane), so that a turn
    /// of the tracked chest in the peak frames does not become a twist of the rest shape, which
    /// then biases every frame's chest (not in the paper; measured in BENCHMARKS.md). Turn it
    /// off for a garment or subject that is not left-right symmetric.
    pub rest_symmetric: bool,
    /// Refit the body's pose after the segmentation with translations of the garment's parts
    /// over the body ([`refit_body_pose`]); every layer then takes that pose. Off: the tracked
    /// poses.
    pub garment_refit: bool,
    /// The prior weight of that translation toward zero, per mm² (the ICP term is a mean of
    /// squared mm, so 1e-4 lets 25 mm of lag cost what 0.25 mm of misfit on every vertex does).
    pub garment_translation_prior: f32,
    /// Joints whose subtree's part of the garment (a sleeve: "LeftArm") slides with its own
    /// translation in that refit; the rest of the garment has one (by default, all of it: the
    /// sleeves apart measured worse, BENCHMARKS.md).
    pub garment_parts: Vec<String>,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        TrackingConfig {
            pose_keypoint_steps: 6,
            pose_iterations: 16,
            pose_lm_steps: 2,
            pose_vertex_stride: 2,
            pose_scan_points: 8000,
            pose_icp_weight: 1.0,
            pose_scan_weight: 1.0,
            keypoint_weight: 0.02,
            keypoint_weight_start: 0.2,
            pose_prior_weight: 1.0,
            pose_twist_weight: 10.0,
            pose_twist_joints: ["LowerBack", "Spine", "Neck", "Neck1", "LeftShoulder", "RightShoulder"]
                .map(String::from)
                .to_vec(),
            pose_hinge_weight: 10.0,
            pose_hinge_joints: ["LeftForeArm", "RightForeArm"].map(String::from).to_vec(),
            pose_inside_weight: 0.2,
            pose_max_distance_mm: 50.0,
            pose_robust_scale_mm: 10.0,
            pose_frozen_iterations: 16,
            pose_fixed_joints: ["LHipJoint", "RHipJoint"].map(String::from).to_vec(),
            pose_max_step_deg: 5.0,
            lm_initial_damping: 1e-3,
            normal_min_cos: 0.5,
            offset_iterations: 4,
            offset_max_distance_mm: 40.0,
            offset_max_tangential_mm: 12.0,
            offset_trim_fraction: 0.0,
            offset_smoothing_mm: 15.0,
            offset_tangential_weight: 0.0,
            offset_damping: 1e-4,
            template_keypoint_weight: 0.2,
            refit_pose_iterations: 20,
            refit_prior_weight: 0.1,
            chain_frames: 0,
            peak_frames: 5,
            rest_smoothing_mm: 15.0,
            rest_robust_scale_mm: 5.0,
            rest_robust_iterations: 3,
            rest_symmetric: true,
            garment_refit: true,
            garment_translation_prior: 1e-4,
            garment_parts: Vec::new(),
        }
    }
}

impl TrackingConfig {
    /// The settings of the second pass's refit.
    pub fn refit(&self) -> TrackingConfig {
        TrackingConfig {
            pose_iterations: self.refit_pose_iterations,
            pose_prior_weight: self.refit_prior_weight,
            ..self.clone()
        }
    }
}

/// One frame's observations.
#[derive(Clone, Copy, Debug)]
pub struct FrameObservation<'a> {
    /// Fused scan points (mm); not the body topology.
    pub scan_points: &'a [Vec3],
    /// Their unit normals (outward), if the scan has them.
    pub scan_normals: Option<&'a [Vec3]>,
    /// Per rig joint, its 3-D keypoint if detected (mm). Shorter than the rig: the rest missing.
    pub joint_keypoints: &'a [Option<Vec3>],
}

impl FrameObservation<'_> {
    fn normal(&self, i: usize) -> Option<Vec3> {
        self.scan_normals.and_then(|n| n.get(i)).map(|n| n.normalize_or_zero()).filter(|n| *n != Vec3::ZERO)
    }

    fn keypoints(&self, num_joints: usize) -> Vec<(usize, DVec3)> {
        (0..num_joints)
            .filter_map(|j| {
                self.joint_keypoints.get(j).copied().flatten().filter(|k| k.is_finite()).map(|k| (j, k.as_dvec3()))
            })
            .collect()
    }
}

/// The output of [`track_sequence`].
#[derive(Clone, Debug)]
pub struct TrackingResult {
    /// Personalised rest shape (body topology, mm).
    pub rest: Vec<Vec3>,
    /// Per-frame pose fitted with the personalised rest shape (in a registration, then refitted
    /// with the garment's translation: `refit_body_pose`, which every layer is posed with).
    pub poses: Vec<Pose>,
    /// Tracked posed surfaces (body topology, mm): `W(rest, θ_i)` plus the frame's offsets (θ_i
    /// of the tracking, before any refit).
    pub tracked: Vec<Vec<Vec3>>,
}

// ---------------------------------------------------------------------------------------------
// Peak frames and the whole stage
// ---------------------------------------------------------------------------------------------

/// Distance between two poses' non-root joint rotations: `sqrt Σ_{j ≥ 1} angle(L_aᵀ L_b)²`
/// (radians; the global 6 DoF ignored).
fn pose_distance(a: &[Mat3], b: &[Mat3]) -> f64 {
    a.iter()
        .zip(b)
        .skip(1)
        .map(|(x, y)| (mat3_to_axis_angle(x.transpose() * *y).length() as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Picks `count` "peak pose" frames (at most `poses.len()`, all distinct) by greedy farthest-point
/// sampling on the joint rotations. The distance of two poses is
/// `sqrt Σ_{j ≥ 1} angle(L_aⱼᵀ L_bⱼ)²` over the non-root joints' local rotations (radians; the
/// global 6 DoF ignored). The rest pose seeds the chosen set, so the first pick is the frame
/// farthest from rest, and each next pick maximises its distance to the nearest pose chosen so
/// far (rest included). Ties go to the earlier frame.
pub fn select_peak_frames(poses: &[Pose], count: usize) -> Vec<usize> {
    let mats: Vec<Vec<Mat3>> =
        poses.iter().map(|p| p.rotations.iter().map(|r| axis_angle_to_mat3(*r)).collect()).collect();
    let mut nearest: Vec<f64> = mats.iter().map(|m| pose_distance(m, &vec![Mat3::IDENTITY; m.len()])).collect();
    let mut picked: Vec<usize> = Vec::new();
    for _ in 0..count.min(poses.len()) {
        let best = (0..poses.len()).filter(|i| !picked.contains(i)).fold(None, |best: Option<usize>, i| match best {
            Some(b) if nearest[b] >= nearest[i] => Some(b),
            _ => Some(i),
        });
        let Some(best) = best else { break };
        picked.push(best);
        for i in 0..poses.len() {
            nearest[i] = nearest[i].min(pose_distance(&mats[i], &mats[best]));
        }
    }
    picked
}

/// The whole stage over a sequence: poses fitted frame by frame with the template (frame 0, and
/// every frame `chain_starts` marks, from [`initial_pose`], later frames from the previous one), the `peak_frames` peak poses' surfaces
/// tracked with offsets and combined into the personalised rest shape, then every frame's pose
/// refitted with that shape (from its first-pass pose, with [`TrackingConfig::refit`]'s
/// iterations and prior; frames in parallel) and its offsets
/// fitted (frames in parallel). `progress(stage, done, total)` reports each stage.
pub fn track_sequence(
    rig: &Rig,
    weights: &SkinWeights,
    template: &TriMesh,
    observations: &[FrameObservation],
    chain_starts: &[bool],
    cfg: &TrackingConfig,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> TrackingResult {
    let trees: Vec<PointKdTree> = observations.par_iter().map(|o| PointKdTree::new(o.scan_points)).collect();
    let solver = LaplacianSolver::new(template);
    // Pass 1: sequential pose tracking with the template.
    // The template is not the subject's shape, so the scan's pull is biased: keypoints weigh more.
    let first_cfg = TrackingConfig { keypoint_weight: cfg.template_keypoint_weight, ..cfg.clone() };
    let first = sequential_poses(rig, weights, template, observations, chain_starts, &trees, &first_cfg, progress);
    // Peak frames → tracked surfaces → personalised rest shape.
    let peaks = select_peak_frames(&first, cfg.peak_frames);
    let done = std::sync::atomic::AtomicUsize::new(0);
    progress("rest shape", 0, peaks.len());
    let frames: Vec<(Pose, Vec<Vec3>)> = peaks
        .par_iter()
        .map(|&i| {
            let skinned = TriMesh::new(
                lbs(&template.positions, weights, &skinning_transforms(rig, &forward_kinematics(rig, &first[i]))),
                template.faces.clone(),
            );
            let d = fit_offsets_with(&solver, &trees[i], &skinned, &observations[i], cfg);
            let surface = skinned.positions.iter().zip(&d).map(|(s, d)| *s + *d).collect();
            progress("rest shape", done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, peaks.len());
            (first[i].clone(), surface)
        })
        .collect();
    let rest = personalise_with(&solver, rig, weights, template, &frames, cfg);
    // Pass 2: refit poses with the personalised shape, then the offsets.
    let refit_cfg = cfg.refit();
    let rest_mesh = TriMesh::new(rest.clone(), template.faces.clone());
    let (poses, tracked) =
        refit_and_offsets(&solver, rig, weights, &rest_mesh, observations, &trees, &first, &refit_cfg, progress);
    TrackingResult { rest, poses, tracked }
}

/// [`track_sequence`] with the personalised rest shape already known (another part of the same
/// capture, registered before): poses fitted frame by frame with `rest`, then, frames in
/// parallel, refitted with the second pass's settings ([`TrackingConfig::refit`]) and their
/// offsets fitted (`chain_starts` as in [`track_sequence`]).
pub fn track_sequence_with_rest(
    rig: &Rig,
    weights: &SkinWeights,
    rest: &TriMesh,
    observations: &[FrameObservation],
    chain_starts: &[bool],
    cfg: &TrackingConfig,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> TrackingResult {
    let trees: Vec<PointKdTree> = observations.par_iter().map(|o| PointKdTree::new(o.scan_points)).collect();
    let poses = sequential_poses(rig, weights, rest, observations, chain_starts, &trees, cfg, progress);
    let solver = LaplacianSolver::new(rest);
    let (poses, tracked) =
        refit_and_offsets(&solver, rig, weights, rest, observations, &trees, &poses, &cfg.refit(), progress);
    TrackingResult { rest: rest.positions.clone(), poses, tracked }
}

/// The body-pose refit after the segmentation (the project's; not in the paper): each frame's
/// pose refitted from its tracked pose with the personalised `rest` shape, as the second pass
/// refits it ([`TrackingConfig::refit`]), but with the vertices `clothing[v]` that the frame's
/// segmentation labels clothing moved by more unknowns, a translation per part of the garment
/// over the body (the whole garment, or the rest of it and each `garment_parts` subtree: an
/// unknown joint name there splits nothing off; prior `garment_translation_prior` toward zero). The garment lags the body (its hem by 25 mm after a jump, its sleeves more), and
/// a pose fitted to the clothed surface follows it: the spine bends forward when the garment
/// hangs low. Joints no keypoint observes keep their tracked rotation (refitted again, the
/// fingers drift). Returns the pose and each part's translation (mm; the torso's first).
pub fn refit_body_pose(
    rig: &Rig,
    weights: &SkinWeights,
    rest: &TriMesh,
    obs: &FrameObservation,
    pose: &Pose,
    clothing: &[bool],
    cfg: &TrackingConfig,
) -> (Pose, Vec<Vec3>) {
    let tree = PointKdTree::new(obs.scan_points);
    let part = garment_parts(rig, weights, clothing, &cfg.garment_parts);
    let garment = GarmentTranslation { part: &part, prior: cfg.garment_translation_prior };
    let cfg = TrackingConfig { pose_frozen_iterations: usize::MAX, ..cfg.refit() };
    fit_pose_with_tree(rig, weights, &rest.positions, &rest.faces, obs, &tree, pose, Some(&garment), &cfg)
}

/// Per body vertex, its garment part for [`refit_body_pose`]: 0 off the clothing, else 2 + k
/// where the joint carrying most of its skinning weight lies in the subtree of `parts[k]` (a
/// sleeve), 1 elsewhere (the torso).
fn garment_parts(rig: &Rig, weights: &SkinWeights, clothing: &[bool], parts: &[String]) -> Vec<u8> {
    let roots: Vec<Option<usize>> = parts.iter().map(|n| rig.index(n)).collect();
    let part_of_joint: Vec<u8> = (0..rig.len())
        .map(|j| {
            let mut k = Some(j);
            while let Some(a) = k {
                if let Some(i) = roots.iter().position(|r| *r == Some(a)) {
                    return 2 + i as u8;
                }
                k = rig.parents[a];
            }
            1
        })
        .collect();
    (0..clothing.len())
        .map(|v| match clothing[v] {
            true => weights.of(v).max_by(|a, b| a.1.total_cmp(&b.1)).map_or(1, |(j, _)| part_of_joint[j]),
            false => 0,
        })
        .collect()
}

/// Per registered capture frame, whether the sequential pose tracking starts a chain there
/// ([`TrackingConfig::chain_frames`]): at the first frame, and at the first frame past every
/// multiple of `chain_frames` capture frames (never again when it is 0).
pub fn chain_starts(frames: &[usize], chain_frames: usize) -> Vec<bool> {
    (0..frames.len())
        .map(|i| i == 0 || (chain_frames > 0 && frames[i] / chain_frames != frames[i - 1] / chain_frames))
        .collect()
}

/// Poses frame by frame, each from the previous one (the first, and every one `starts` marks,
/// from [`initial_pose`]; `starts` may be empty).
#[allow(clippy::too_many_arguments)]
fn sequential_poses(
    rig: &Rig,
    weights: &SkinWeights,
    shape: &TriMesh,
    observations: &[FrameObservation],
    starts: &[bool],
    trees: &[PointKdTree],
    cfg: &TrackingConfig,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Vec<Pose> {
    let n = observations.len();
    let mut poses: Vec<Pose> = Vec::with_capacity(n);
    progress("pose", 0, n);
    for (i, obs) in observations.iter().enumerate() {
        let chained = if starts.get(i).copied().unwrap_or(false) { None } else { poses.last().cloned() };
        let init = chained.unwrap_or_else(|| initial_pose(rig, obs));
        poses
            .push(fit_pose_with_tree(rig, weights, &shape.positions, &shape.faces, obs, &trees[i], &init, None, cfg).0);
        progress("pose", i + 1, n);
    }
    poses
}

/// Per frame (in parallel): the pose refitted from `poses[i]` with `rest`, then the offsets on
/// the skinned rest shape; returns the poses and tracked surfaces.
#[allow(clippy::too_many_arguments)]
fn refit_and_offsets(
    solver: &LaplacianSolver,
    rig: &Rig,
    weights: &SkinWeights,
    rest: &TriMesh,
    observations: &[FrameObservation],
    trees: &[PointKdTree],
    poses: &[Pose],
    cfg: &TrackingConfig,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> (Vec<Pose>, Vec<Vec<Vec3>>) {
    let n = observations.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    progress("refit + offsets", 0, n);
    (0..n)
        .into_par_iter()
        .map(|i| {
            let obs = &observations[i];
            let pose =
                fit_pose_with_tree(rig, weights, &rest.positions, &rest.faces, obs, &trees[i], &poses[i], None, cfg).0;
            let skinned = TriMesh::new(
                lbs(&rest.positions, weights, &skinning_transforms(rig, &forward_kinematics(rig, &pose))),
                rest.faces.clone(),
            );
            let d = fit_offsets_with(solver, &trees[i], &skinned, obs, cfg);
            let tracked = skinned.positions.iter().zip(&d).map(|(s, d)| *s + *d).collect();
            progress("refit + offsets", done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, n);
            (pose, tracked)
        })
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::chain_starts;

    #[test]
    fn chains_start_at_the_first_frame_and_past_every_multiple_of_chain_frames() {
        let t = |frames: &[usize], k| -> Vec<usize> {
            chain_starts(frames, k).iter().enumerate().filter(|(_, s)| **s).map(|(i, _)| i).collect()
        };
        assert_eq!(t(&[0, 1, 2, 3, 4], 0), vec![0]);
        assert_eq!(t(&[0, 1, 2, 3, 4], 2), vec![0, 2, 4]);
        // A part that begins mid-chain starts one there too; a stride over the boundary.
        assert_eq!(t(&[3, 4, 5, 6], 4), vec![0, 1]);
        assert_eq!(t(&[1, 4, 7, 10, 13], 6), vec![0, 2, 4]);
        // A split at chain starts gives each part the chains of the whole.
        let whole: Vec<usize> = (10..30).collect();
        let all = chain_starts(&whole, 5);
        let (a, b) = whole.split_at(10);
        assert_eq!([chain_starts(a, 5), chain_starts(b, 5)].concat(), all);
    }
}

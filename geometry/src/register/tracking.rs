//! Stage 1 of the registration (supplementary §1.2): single-layer surface tracking of the body
//! model to per-frame fused scans and 3-D keypoints. All lengths are millimetres.
//!
//! Three solvers, combined by [`track_sequence`]:
//!
//! * [`fit_pose`]: joint angles θ (local axis-angle per joint) and the root translation of the
//!   skinned mesh `W(V, θ)`, by Levenberg–Marquardt over
//!   `E(θ) = w_icp/N Σ ω_i (n_i·(p_i − c_i))² + w_scan/M Σ ω_k (n_k·(p_k − s_k))²
//!         + w_kp/J Σ_j |x_j − k_j|² + w_prior Σ_j |log(L_j L⁰_jᵀ)|² + w_tw Σ_j (a_j · log L_j)²`:
//!   point-to-plane ICP both ways — every `pose_vertex_stride`-th posed vertex `p_i` to its
//!   nearest scan point `c_i`, and up to `pose_scan_points` scan points `s_k` to their nearest
//!   used vertex — with the scan point's normal (the vertex's when the scan has none); pairs
//!   farther than `pose_max_distance_mm` or with normals more than `acos(normal_min_cos)` apart
//!   are dropped, the rest weighted by Cauchy weights `1/(1 + (d/σ)²)` times
//!   `pose_inside_weight` where the vertex lies inside the scan (a garment makes the scan an
//!   outer bound of the body); keypoint residuals on the forward-kinematics joints `x_j`; a
//!   prior towards the initial pose's local rotations `L⁰_j`; a twist prior on the rotation of
//!   each single-child joint about its rest bone direction `a_j`. `N`, `M` and `J` (vertices used,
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
//!   early correspondences are wrong while their parents still move.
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
//! * [`personalise_rest_shape`]: each frame's tracked surface unposed by inverse LBS, a robust
//!   per-vertex mean (coordinate-wise median, then Cauchy-weighted IRLS, frames down-weighted
//!   where the blended skinning matrix collapses), and the displacement from the template
//!   smoothed by the same solve (`rest_smoothing_mm`).

use crate::lbs::{inverse_lbs, lbs, skinning_transforms};
use crate::mesh::TriMesh;
use crate::rig::{Rig, SkinWeights};
use crate::skeleton::{JointTransforms, Pose, axis_angle_to_mat3, forward_kinematics, mat3_to_axis_angle};
use crate::sparse::CsrMatrix;
use crate::spatial::PointKdTree;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Mat, Side};
use glam::{DMat3, DQuat, DVec3, Mat3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Weights and iteration counts of the tracking stage (see the module notes for the energies).
/// Distances in mm; energy weights multiply mean squared mm (or squared radians for the prior).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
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
    /// Peak-pose frames used for the personalised rest shape.
    pub peak_frames: usize,
    /// Smoothing length (mm) of the rest shape's displacement from the template (as
    /// `offset_smoothing_mm`).
    pub rest_smoothing_mm: f32,
    /// Scale of the Cauchy weights of the per-vertex robust mean over frames (mm).
    pub rest_robust_scale_mm: f32,
    /// IRLS iterations of that robust mean.
    pub rest_robust_iterations: usize,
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
            pose_inside_weight: 0.2,
            pose_max_distance_mm: 50.0,
            pose_robust_scale_mm: 10.0,
            pose_frozen_iterations: 16,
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
            refit_pose_iterations: 32,
            refit_prior_weight: 0.1,
            peak_frames: 5,
            rest_smoothing_mm: 15.0,
            rest_robust_scale_mm: 5.0,
            rest_robust_iterations: 3,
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
    /// Per-frame pose fitted with the personalised rest shape.
    pub poses: Vec<Pose>,
    /// Tracked posed surfaces (body topology, mm): `W(rest, θ_i)` plus the frame's offsets.
    pub tracked: Vec<Vec<Vec3>>,
}

// ---------------------------------------------------------------------------------------------
// Pose fit
// ---------------------------------------------------------------------------------------------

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

/// One ICP pair of the pose fit.
#[derive(Clone, Copy, Debug)]
struct PosePair {
    vertex: u32,
    target: DVec3,
    normal: DVec3,
    /// Robust weight × the energy weight.
    weight: f64,
}

/// Skinning transforms and joint positions of one pose, in f64.
struct PoseState {
    pose: Pose,
    fk: JointTransforms,
    transforms: Vec<(DMat3, DVec3)>,
    joints: Vec<DVec3>,
}

impl PoseState {
    fn new(rig: &Rig, pose: Pose) -> Self {
        let fk = forward_kinematics(rig, &pose);
        let transforms = skinning_transforms(rig, &fk)
            .iter()
            .map(|a| {
                let m = DMat3::from_cols(
                    a.matrix3.x_axis.as_dvec3(),
                    a.matrix3.y_axis.as_dvec3(),
                    a.matrix3.z_axis.as_dvec3(),
                );
                (m, a.translation.as_dvec3())
            })
            .collect();
        let joints = fk.positions.iter().map(|p| p.as_dvec3()).collect();
        PoseState { pose, fk, transforms, joints }
    }
}

struct PoseProblem<'a> {
    rig: &'a Rig,
    weights: &'a SkinWeights,
    rest: Vec<DVec3>,
    rest_normals: Vec<DVec3>,
    /// Per joint: itself, its parent, …, the root.
    chains: Vec<Vec<usize>>,
    init: Vec<Mat3>,
    keypoints: Vec<(usize, DVec3)>,
    pairs: Vec<PosePair>,
    w_kp: f64,
    w_prior: f64,
    /// Per joint with exactly one child, its rest bone direction (unit).
    twist_axes: Vec<Option<DVec3>>,
    w_twist: f64,
    max_step: f64,
    /// Joints held fixed (their rotation updates zeroed).
    frozen: Vec<bool>,
    num_params: usize,
}

/// Normal equations `H δ = −g` (H row-major, full) and the energy at the linearisation point.
struct NormalEquations {
    h: Vec<f64>,
    g: Vec<f64>,
    energy: f64,
}

impl NormalEquations {
    fn zero(n: usize) -> Self {
        NormalEquations { h: vec![0.0; n * n], g: vec![0.0; n], energy: 0.0 }
    }

    fn merge(mut self, o: NormalEquations) -> Self {
        self.h.iter_mut().zip(&o.h).for_each(|(a, b)| *a += b);
        self.g.iter_mut().zip(&o.g).for_each(|(a, b)| *a += b);
        self.energy += o.energy;
        self
    }

    /// Adds `w (jᵀ δ + r)²` for a sparse row `j` given as (column, value).
    fn add_row(&mut self, cols: &[(usize, f64)], r: f64, w: f64) {
        let n = self.g.len();
        for &(a, va) in cols {
            self.g[a] += w * va * r;
            let row = &mut self.h[a * n..(a + 1) * n];
            for &(b, vb) in cols {
                row[b] += w * va * vb;
            }
        }
        self.energy += w * r * r;
    }
}

impl<'a> PoseProblem<'a> {
    fn new(
        rig: &'a Rig,
        weights: &'a SkinWeights,
        rest: &[Vec3],
        faces: &[[u32; 3]],
        init: &Pose,
        obs: &FrameObservation,
        cfg: &TrackingConfig,
    ) -> Self {
        let chains = (0..rig.len())
            .map(|j| {
                let mut c = vec![j];
                while let Some(p) = rig.parents[*c.last().unwrap()] {
                    c.push(p);
                }
                c
            })
            .collect();
        let mesh = TriMesh::new(rest.to_vec(), faces.to_vec());
        PoseProblem {
            rig,
            weights,
            rest: rest.iter().map(|p| p.as_dvec3()).collect(),
            rest_normals: mesh.vertex_normals().iter().map(|n| n.as_dvec3()).collect(),
            chains,
            init: init.rotations.iter().map(|r| axis_angle_to_mat3(*r)).collect(),
            keypoints: obs.keypoints(rig.len()),
            pairs: Vec::new(),
            w_kp: cfg.keypoint_weight as f64 / rig.len().max(1) as f64,
            w_prior: cfg.pose_prior_weight as f64,
            twist_axes: (0..rig.len())
                .map(|j| {
                    let mut children = (0..rig.len()).filter(|&c| rig.parents[c] == Some(j));
                    match (children.next(), children.next()) {
                        (Some(c), None) if cfg.pose_twist_joints.contains(&rig.names[j]) => {
                            (rig.rest[c] - rig.rest[j]).as_dvec3().try_normalize()
                        }
                        _ => None,
                    }
                })
                .collect(),
            w_twist: cfg.pose_twist_weight as f64,
            max_step: (cfg.pose_max_step_deg as f64).to_radians().max(1e-6),
            frozen: vec![false; rig.len()],
            num_params: 3 + 3 * rig.len(),
        }
    }

    /// Posed position and (unit) normal of a vertex.
    fn vertex(&self, st: &PoseState, v: usize) -> (DVec3, DVec3) {
        let mut m = DMat3::ZERO;
        let mut t = DVec3::ZERO;
        for (j, w) in self.weights.of(v) {
            let (mj, tj) = &st.transforms[j];
            m += (*mj - DMat3::IDENTITY) * w as f64;
            t += *tj * w as f64;
        }
        let m = m + DMat3::IDENTITY;
        (m * self.rest[v] + t, (m * self.rest_normals[v]).normalize_or_zero())
    }

    /// Posed position of a vertex, and in `out` its derivative directions `(k, a_k, ·)` such
    /// that `∂p/∂δ_k · δ = δ × a_k`, one per joint whose subtree holds one of its influences
    /// (the third field is scratch: the vertex's weight on that subtree).
    fn vertex_jacobian(&self, st: &PoseState, v: usize, out: &mut Vec<(usize, DVec3, f64)>) -> DVec3 {
        out.clear();
        let mut p = DVec3::ZERO;
        for (j, w) in self.weights.of(v) {
            let (mj, tj) = &st.transforms[j];
            let g = *mj * self.rest[v] + *tj;
            let w = w as f64;
            p += g * w;
            for &k in &self.chains[j] {
                let slot = out.iter().position(|e| e.0 == k).unwrap_or_else(|| {
                    out.push((k, DVec3::ZERO, 0.0));
                    out.len() - 1
                });
                out[slot].1 += g * w;
                out[slot].2 += w;
            }
        }
        // a_k = Σ_{j ∈ subtree(k)} w_j G_j(v) − W_k x_k.
        for (k, a, w) in out.iter_mut() {
            *a -= st.joints[*k] * *w;
        }
        p
    }

    /// Point-to-plane ICP pairs at the current pose, both ways: used mesh vertex → nearest scan
    /// point, and (sub-sampled) scan point → nearest used mesh vertex.
    fn correspond(&mut self, st: &PoseState, tree: &PointKdTree, obs: &FrameObservation, cfg: &TrackingConfig) {
        let n = self.rest.len();
        let used: Vec<usize> = (0..n).step_by(cfg.pose_vertex_stride.max(1)).collect();
        let posed: Vec<(DVec3, DVec3)> = used.par_iter().map(|&v| self.vertex(st, v)).collect();
        let sigma2 = (cfg.pose_robust_scale_mm as f64).powi(2).max(1e-12);
        let max_d = cfg.pose_max_distance_mm;
        let min_cos = cfg.normal_min_cos as f64;
        let inside = cfg.pose_inside_weight.clamp(0.0, 1.0) as f64;
        // The plane of a pair: the scan point's normal if compatible with the vertex's, else none.
        let plane = |i: usize, nv: DVec3| -> Option<DVec3> {
            let normal = match obs.normal(i) {
                Some(ns) if ns.as_dvec3().dot(nv) < min_cos => return None,
                Some(ns) => ns.as_dvec3(),
                None => nv,
            };
            (normal != DVec3::ZERO).then_some(normal)
        };
        let w_icp = cfg.pose_icp_weight as f64 / used.len().max(1) as f64;
        let mut pairs: Vec<PosePair> = used
            .par_iter()
            .zip(&posed)
            .filter_map(|(&v, &(p, nv))| {
                let (i, d) = tree.nearest(p.as_vec3())?;
                if d > max_d {
                    return None;
                }
                let normal = plane(i as usize, nv)?;
                let d = d as f64;
                let target = obs.scan_points[i as usize].as_dvec3();
                let side = if normal.dot(p - target) < 0.0 { inside } else { 1.0 };
                Some(PosePair { vertex: v as u32, target, normal, weight: side * w_icp / (1.0 + d * d / sigma2) })
            })
            .collect();
        let scan_stride = obs.scan_points.len().div_ceil(cfg.pose_scan_points.max(1)).max(1);
        if cfg.pose_scan_weight > 0.0 && !used.is_empty() {
            let vtree = PointKdTree::new(&posed.iter().map(|(p, _)| p.as_vec3()).collect::<Vec<_>>());
            let samples: Vec<usize> = (0..obs.scan_points.len()).step_by(scan_stride).collect();
            let w_scan = cfg.pose_scan_weight as f64 / samples.len().max(1) as f64;
            pairs.par_extend(samples.par_iter().filter_map(|&i| {
                let s = obs.scan_points[i];
                let (k, d) = vtree.nearest(s)?;
                if d > max_d {
                    return None;
                }
                let (p, nv) = posed[k as usize];
                let normal = plane(i, nv)?;
                let d = d as f64;
                let side = if normal.dot(p - s.as_dvec3()) < 0.0 { inside } else { 1.0 };
                Some(PosePair {
                    vertex: used[k as usize] as u32,
                    target: s.as_dvec3(),
                    normal,
                    weight: side * w_scan / (1.0 + d * d / sigma2),
                })
            }));
        }
        self.pairs = pairs;
    }

    /// World-frame prior residual of joint k: `R_parent log(L_k L⁰_kᵀ)`.
    fn prior_residual(&self, st: &PoseState, k: usize) -> DVec3 {
        let local = axis_angle_to_mat3(st.pose.rotations[k]);
        let diff = mat3_to_axis_angle(local * self.init[k].transpose()).as_dvec3();
        match self.rig.parents[k] {
            Some(p) => st.fk.rotations[p].as_dmat3() * diff,
            None => diff,
        }
    }

    /// Twist residual of joint k (radians): its local rotation vector along its rest bone axis.
    fn twist_residual(&self, st: &PoseState, k: usize) -> Option<(f64, DVec3)> {
        let a = self.twist_axes[k]?;
        // Left-multiplied world update δ changes the local rotation vector by ≈ R_parentᵀ δ.
        let world_axis = self.rig.parents[k].map_or(a, |p| st.fk.rotations[p].as_dmat3() * a);
        Some((st.pose.rotations[k].as_dvec3().dot(a), world_axis))
    }

    fn energy(&self, st: &PoseState) -> f64 {
        let icp: f64 = self
            .pairs
            .par_iter()
            .map(|q| {
                let (p, _) = self.vertex(st, q.vertex as usize);
                let r = q.normal.dot(p - q.target);
                q.weight * r * r
            })
            .sum();
        let kp: f64 = self.keypoints.iter().map(|(j, k)| self.w_kp * (st.joints[*j] - *k).length_squared()).sum();
        let prior: f64 = (0..self.rig.len()).map(|k| self.w_prior * self.prior_residual(st, k).length_squared()).sum();
        let twist: f64 =
            (0..self.rig.len()).filter_map(|k| self.twist_residual(st, k)).map(|(r, _)| self.w_twist * r * r).sum();
        icp + kp + prior + twist
    }

    fn normal_equations(&self, st: &PoseState) -> NormalEquations {
        let np = self.num_params;
        let mut ne = self
            .pairs
            .par_chunks(256)
            .fold(
                || NormalEquations::zero(np),
                |mut ne, chunk| {
                    let mut aff: Vec<(usize, DVec3, f64)> = Vec::with_capacity(self.rig.len());
                    let mut cols: Vec<(usize, f64)> = Vec::with_capacity(3 + 3 * self.rig.len());
                    for q in chunk {
                        let p = self.vertex_jacobian(st, q.vertex as usize, &mut aff);
                        let r = q.normal.dot(p - q.target);
                        cols.clear();
                        cols.extend([(0, q.normal.x), (1, q.normal.y), (2, q.normal.z)]);
                        for &(k, a, _) in &aff {
                            let c = a.cross(q.normal);
                            cols.extend([(3 + 3 * k, c.x), (4 + 3 * k, c.y), (5 + 3 * k, c.z)]);
                        }
                        ne.add_row(&cols, r, q.weight);
                    }
                    ne
                },
            )
            .reduce(|| NormalEquations::zero(np), NormalEquations::merge);
        let mut cols: Vec<(usize, f64)> = Vec::with_capacity(3 + 3 * self.rig.len());
        for &(j, k) in &self.keypoints {
            let r = st.joints[j] - k;
            for axis in 0..3 {
                let e = DVec3::AXES[axis];
                cols.clear();
                cols.push((axis, 1.0));
                // ∂x_j/∂δ_k · δ = δ × (x_j − x_k) for strict ancestors k: row `axis` is (x_j − x_k) × e.
                for &k in &self.chains[j][1..] {
                    let c = (st.joints[j] - st.joints[k]).cross(e);
                    cols.extend([(3 + 3 * k, c.x), (4 + 3 * k, c.y), (5 + 3 * k, c.z)]);
                }
                ne.add_row(&cols, r[axis], self.w_kp);
            }
        }
        for k in 0..self.rig.len() {
            let r = self.prior_residual(st, k);
            for axis in 0..3 {
                ne.add_row(&[(3 + 3 * k + axis, 1.0)], r[axis], self.w_prior);
            }
        }
        for k in 0..self.rig.len() {
            if let Some((r, a)) = self.twist_residual(st, k) {
                ne.add_row(&[(3 + 3 * k, a.x), (4 + 3 * k, a.y), (5 + 3 * k, a.z)], r, self.w_twist);
            }
        }
        for k in (0..self.rig.len()).filter(|&k| self.frozen[k]) {
            for a in 3 + 3 * k..6 + 3 * k {
                for b in 0..np {
                    ne.h[a * np + b] = 0.0;
                    ne.h[b * np + a] = 0.0;
                }
                ne.h[a * np + a] = 1.0;
                ne.g[a] = 0.0;
            }
        }
        ne
    }

    /// The pose after the update δ = (δ_t, δ_0, …, δ_{J−1}).
    fn apply(&self, st: &PoseState, delta: &[f64]) -> Pose {
        let mut pose = st.pose.clone();
        pose.translation += DVec3::new(delta[0], delta[1], delta[2]).as_vec3();
        for k in 0..self.rig.len() {
            let d = DVec3::new(delta[3 + 3 * k], delta[4 + 3 * k], delta[5 + 3 * k]);
            if d == DVec3::ZERO {
                continue;
            }
            let local_d = match self.rig.parents[k] {
                Some(p) => st.fk.rotations[p].as_dmat3().transpose() * d,
                None => d,
            };
            let l = axis_angle_to_mat3(local_d.as_vec3()) * axis_angle_to_mat3(pose.rotations[k]);
            pose.rotations[k] = mat3_to_axis_angle(l);
        }
        pose
    }

    /// Up to `steps` accepted LM steps from `st` with the current pairs; `lambda` is carried over.
    fn levenberg_marquardt(&self, mut st: PoseState, steps: usize, lambda: &mut f64) -> PoseState {
        let np = self.num_params;
        for _ in 0..steps {
            let ne = self.normal_equations(&st);
            let mut accepted = false;
            for _ in 0..8 {
                let mut a = ne.h.clone();
                for i in 0..np {
                    a[i * np + i] += *lambda * ne.h[i * np + i] + 1e-9;
                }
                let mut delta: Vec<f64> = ne.g.iter().map(|g| -g).collect();
                if !cholesky_solve(&mut a, np, &mut delta) || delta.iter().any(|d| !d.is_finite()) {
                    *lambda *= 10.0;
                    continue;
                }
                // Trust region per joint: no rotation step beyond `max_step` radians.
                for k in 0..self.rig.len() {
                    let d = &mut delta[3 + 3 * k..6 + 3 * k];
                    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    if len > self.max_step {
                        d.iter_mut().for_each(|x| *x *= self.max_step / len);
                    }
                }
                let cand = PoseState::new(self.rig, self.apply(&st, &delta));
                if self.energy(&cand) < ne.energy {
                    st = cand;
                    *lambda = (*lambda / 3.0).max(1e-9);
                    accepted = true;
                    break;
                }
                *lambda *= 4.0;
            }
            if !accepted {
                break;
            }
        }
        st
    }
}

/// In-place Cholesky solve of the dense SPD system `a x = b` (row-major n×n); false if `a` is
/// not positive definite.
fn cholesky_solve(a: &mut [f64], n: usize, b: &mut [f64]) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    true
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
    fit_pose_with_tree(rig, weights, rest, faces, obs, &tree, init, cfg)
}

#[allow(clippy::too_many_arguments)]
fn fit_pose_with_tree(
    rig: &Rig,
    weights: &SkinWeights,
    rest: &[Vec3],
    faces: &[[u32; 3]],
    obs: &FrameObservation,
    tree: &PointKdTree,
    init: &Pose,
    cfg: &TrackingConfig,
) -> Pose {
    assert_eq!(rest.len(), weights.num_vertices(), "rest shape and skinning weights differ in vertex count");
    assert_eq!(init.rotations.len(), rig.len(), "initial pose and rig differ in joint count");
    let mut problem = PoseProblem::new(rig, weights, rest, faces, init, obs, cfg);
    let mut st = PoseState::new(rig, init.clone());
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
                *frozen = !observed[k] && it < cfg.pose_frozen_iterations && rig.parents[k].is_some();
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
    st.pose
}

// ---------------------------------------------------------------------------------------------
// Laplacian-regularised per-vertex solves
// ---------------------------------------------------------------------------------------------

/// Smoothness-regularised per-vertex least squares on a fixed topology, the discretisation of
/// `∫ m |x − b|² dA + ℓ⁴ ∫ (Δx)² dA + ε ∫ |x|² dA`: with the cotangent Laplacian `C` of the
/// current surface and its barycentric vertex areas `A`, the matrix is
/// `diag(A m) + ℓ⁴ Cᵀ A⁻¹ C + ε diag(A)` (the same for x, y and z). `ℓ` is a length (mm):
/// deformations much wider than ℓ pass, much narrower ones are smoothed out. The cotangent
/// Laplacian is exact (zero) on linear fields, so smooth offsets cost nothing on an irregular
/// mesh, and area weighting makes the result independent of the tessellation density. The
/// sparsity pattern (edges + diagonal, squared) is the topology's, so one symbolic Cholesky
/// analysis serves every surface and frame.
struct LaplacianSolver {
    n: usize,
    /// The Laplacian's pattern (CSR: `offsets`, `indices`), diagonal included.
    l_offsets: Vec<usize>,
    l_indices: Vec<u32>,
    /// `CᵀA⁻¹C`'s pattern (symmetric: its CSR is its CSC) and where each diagonal sits.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    diag: Vec<usize>,
    /// For Laplacian row r and entries (a, b) of it, in order: the position of (a, b) in the
    /// product's values.
    scatter: Vec<u32>,
    faces: Vec<[u32; 3]>,
    symbolic: Option<SymbolicLlt<usize>>,
}

/// The surface-dependent part of a [`LaplacianSolver`] system.
struct SurfaceOperator {
    /// `CᵀA⁻¹C` values (in the solver's pattern), scaled by the mean vertex area.
    ctc: Vec<f64>,
    /// Vertex areas over their mean.
    area: Vec<f64>,
}

impl LaplacianSolver {
    fn new(mesh: &TriMesh) -> Self {
        let n = mesh.num_vertices();
        // The Laplacian's pattern: the edges plus every diagonal (isolated vertices have none).
        let l = mesh.cotangent_laplacian();
        let mut tl: Vec<(u32, u32, f64)> = (0..n as u32).map(|i| (i, i, 0.0)).collect();
        for r in 0..n {
            tl.extend(l.row(r).map(|(c, v)| (r as u32, c as u32, v)));
        }
        let pattern = CsrMatrix::from_triplets(n, n, tl);
        let (l_offsets, l_indices) = (pattern.offsets, pattern.indices);
        let mut t: Vec<(u32, u32, f64)> = Vec::new();
        for r in 0..n {
            let row = &l_indices[l_offsets[r]..l_offsets[r + 1]];
            for &a in row {
                for &b in row {
                    t.push((a, b, 0.0));
                }
            }
        }
        let ctc = CsrMatrix::from_triplets(n, n, t);
        let find = |a: usize, b: u32| {
            ctc.offsets[a]
                + ctc.indices[ctc.offsets[a]..ctc.offsets[a + 1]].binary_search(&b).expect("entry of the pattern")
        };
        let mut scatter = Vec::new();
        for r in 0..n {
            let row = &l_indices[l_offsets[r]..l_offsets[r + 1]];
            for &a in row {
                for &b in row {
                    scatter.push(find(a as usize, b) as u32);
                }
            }
        }
        let diag = (0..n).map(|r| find(r, r as u32)).collect();
        let col_ptr = ctc.offsets.clone();
        let row_idx: Vec<usize> = ctc.indices.iter().map(|&c| c as usize).collect();
        let symbolic = if n == 0 {
            None
        } else {
            let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
            SymbolicLlt::try_new(sym, Side::Lower).ok()
        };
        LaplacianSolver {
            n,
            l_offsets,
            l_indices,
            col_ptr,
            row_idx,
            diag,
            scatter,
            faces: mesh.faces.clone(),
            symbolic,
        }
    }

    /// The operator of the surface with these vertex positions (the solver's topology).
    fn operator(&self, positions: &[Vec3]) -> SurfaceOperator {
        assert_eq!(positions.len(), self.n);
        let mesh = TriMesh::new(positions.to_vec(), self.faces.clone());
        let mut area = vec![0.0f64; self.n];
        for (f, fnrm) in self.faces.iter().zip(mesh.face_normals()) {
            for &i in f {
                area[i as usize] += fnrm.length() as f64 / 6.0;
            }
        }
        let mean_area = (area.iter().sum::<f64>() / self.n.max(1) as f64).max(1e-12);
        area.iter_mut().for_each(|a| *a = (*a / mean_area).max(1e-3));
        let l = mesh.cotangent_laplacian();
        let mut ctc = vec![0.0; self.row_idx.len()];
        let mut k = 0;
        for (r, a) in area.iter().enumerate() {
            let cols = &self.l_indices[self.l_offsets[r]..self.l_offsets[r + 1]];
            // Row r of C in the solver's pattern (absent entries are zero).
            let vals: Vec<f64> = cols.iter().map(|&c| l.get(r, c as usize)).collect();
            // (C x)_r ≈ A_r Δx, so ∫ (Δx)² dA ≈ Σ (C x)_r² / A_r; over the whole energy's
            // normalisation by Ā that is Σ (C x)_r² / (a_r Ā²) with a_r = A_r / Ā.
            let w = 1.0 / (a * mean_area * mean_area);
            for &va in &vals {
                for &vb in &vals {
                    ctc[self.scatter[k] as usize] += w * va * vb;
                    k += 1;
                }
            }
        }
        SurfaceOperator { ctc, area }
    }

    /// The minimiser for data weights `m`, targets `b` (per vertex), smoothing length `ell`
    /// (mm) and damping `eps`.
    fn solve(&self, op: &SurfaceOperator, m: &[f64], b: &[DVec3], ell: f64, eps: f64) -> Vec<DVec3> {
        assert_eq!(m.len(), self.n);
        let Some(symbolic) = &self.symbolic else { return Vec::new() };
        let lambda = ell.powi(4);
        let mut values: Vec<f64> = op.ctc.iter().map(|v| v * lambda).collect();
        for (i, &d) in self.diag.iter().enumerate() {
            values[d] += op.area[i] * (m[i] + eps.max(1e-9));
        }
        let mat = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx),
            &values,
        );
        let llt = Llt::try_new_with_symbolic(symbolic.clone(), mat, Side::Lower)
            .expect("the regularised system is positive definite");
        let mut rhs = Mat::<f64>::from_fn(self.n, 3, |i, c| op.area[i] * m[i] * b[i][c]);
        llt.solve_in_place(rhs.as_mut());
        (0..self.n).map(|i| DVec3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)])).collect()
    }
}

/// Per-frame vertex offsets (mm) on top of the skinned mesh, by non-rigid ICP to the scan with
/// Laplacian regularisation (see the module notes). Zero offsets for an empty scan.
pub fn fit_offsets(skinned: &TriMesh, obs: &FrameObservation, cfg: &TrackingConfig) -> Vec<Vec3> {
    let solver = LaplacianSolver::new(skinned);
    let tree = PointKdTree::new(obs.scan_points);
    fit_offsets_with(&solver, &tree, skinned, obs, cfg)
}

fn fit_offsets_with(
    solver: &LaplacianSolver,
    tree: &PointKdTree,
    skinned: &TriMesh,
    obs: &FrameObservation,
    cfg: &TrackingConfig,
) -> Vec<Vec3> {
    let n = skinned.num_vertices();
    let mut d = vec![DVec3::ZERO; n];
    if tree.is_empty() || n == 0 {
        return vec![Vec3::ZERO; n];
    }
    let beta = cfg.offset_tangential_weight as f64;
    let min_cos = cfg.normal_min_cos;
    let max_tangential = cfg.offset_max_tangential_mm as f64;
    // The regulariser's operator is that of the skinned surface, fixed over the iterations.
    let op = solver.operator(&skinned.positions);
    for it in 0..cfg.offset_iterations {
        let cur: Vec<Vec3> = skinned.positions.iter().zip(&d).map(|(s, d)| *s + d.as_vec3()).collect();
        let normals = TriMesh::new(cur.clone(), skinned.faces.clone()).vertex_normals();
        let nn = tree.nearest_many(&cur);
        // (vertex, |point-to-plane residual|, displacement to the target)
        let mut pairs: Vec<(usize, f64, DVec3)> = nn
            .par_iter()
            .enumerate()
            .filter_map(|(v, hit)| {
                let (i, dist) = (*hit)?;
                if dist > cfg.offset_max_distance_mm {
                    return None;
                }
                let nv = normals[v];
                let normal = match obs.normal(i as usize) {
                    Some(ns) if ns.dot(nv) < min_cos => return None,
                    Some(ns) => ns,
                    None if nv == Vec3::ZERO => return None,
                    None => nv,
                }
                .as_dvec3();
                let gap = (obs.scan_points[i as usize] - cur[v]).as_dvec3();
                let along = normal.dot(gap);
                // A match far along the surface is a vertex at a hole's rim reaching across it.
                if (gap - normal * along).length() > max_tangential {
                    return None;
                }
                Some((v, along.abs(), normal * along + (gap - normal * along) * beta))
            })
            .collect();
        // Trimming starts on the second iteration, once the first solve has explained the real
        // deformation: what is left far off then is a wrong match, not a bulge.
        let trim = cfg.offset_trim_fraction.clamp(0.0, 1.0) as f64;
        if it > 0 && trim > 0.0 && pairs.len() > 1 {
            let keep = ((pairs.len() as f64) * (1.0 - trim)).ceil() as usize;
            let nth = keep.min(pairs.len() - 1);
            pairs.select_nth_unstable_by(nth, |a, b| a.1.total_cmp(&b.1));
            pairs.truncate(keep);
        }
        let mut m = vec![0.0; n];
        let mut b = vec![DVec3::ZERO; n];
        for (v, _, step) in pairs {
            m[v] = 1.0;
            b[v] = d[v] + step;
        }
        d = solver.solve(&op, &m, &b, cfg.offset_smoothing_mm as f64, cfg.offset_damping as f64);
    }
    d.iter().map(|v| v.as_vec3()).collect()
}

// ---------------------------------------------------------------------------------------------
// Personalised rest shape
// ---------------------------------------------------------------------------------------------

/// The personalised rest shape (mm) from tracked frames `(pose, posed surface)`: each surface
/// unposed by inverse LBS, a robust per-vertex mean over the frames, and the displacement from
/// the template regularised (see `rest_smoothing_mm`). The template for no frames.
pub fn personalise_rest_shape(
    rig: &Rig,
    weights: &SkinWeights,
    template_rest: &TriMesh,
    frames: &[(Pose, Vec<Vec3>)],
    cfg: &TrackingConfig,
) -> Vec<Vec3> {
    personalise_with(&LaplacianSolver::new(template_rest), rig, weights, template_rest, frames, cfg)
}

fn personalise_with(
    solver: &LaplacianSolver,
    rig: &Rig,
    weights: &SkinWeights,
    template: &TriMesh,
    frames: &[(Pose, Vec<Vec3>)],
    cfg: &TrackingConfig,
) -> Vec<Vec3> {
    let n = template.num_vertices();
    if frames.is_empty() || n == 0 {
        return template.positions.clone();
    }
    // Per frame: unposed surface and a per-vertex confidence (the blended matrix's determinant,
    // small where LBS collapses the surface, so its inverse is unreliable).
    let unposed: Vec<(Vec<Vec3>, Vec<f64>)> = frames
        .par_iter()
        .map(|(pose, posed)| {
            assert_eq!(posed.len(), n, "tracked frame and template differ in vertex count");
            let tf = skinning_transforms(rig, &forward_kinematics(rig, pose));
            let conf = (0..n)
                .map(|v| {
                    let mut m = Mat3::ZERO;
                    for (j, w) in weights.of(v) {
                        m += (Mat3::from(tf[j].matrix3) - Mat3::IDENTITY) * w;
                    }
                    ((m + Mat3::IDENTITY).determinant() as f64).clamp(0.0, 1.0).powi(2).max(1e-6)
                })
                .collect();
            (inverse_lbs(posed, weights, &tf), conf)
        })
        .collect();
    let sigma2 = (cfg.rest_robust_scale_mm as f64).powi(2).max(1e-12);
    let f = unposed.len();
    let (mean, conf): (Vec<DVec3>, Vec<f64>) = (0..n)
        .into_par_iter()
        .map(|v| {
            let xs: Vec<DVec3> = unposed.iter().map(|u| u.0[v].as_dvec3()).collect();
            let cs: Vec<f64> = unposed.iter().map(|u| u.1[v]).collect();
            // Coordinate-wise median, then Cauchy-weighted means around it.
            let mut m = DVec3::ZERO;
            for axis in 0..3 {
                m[axis] = super::median(xs.iter().map(|x| x[axis]).collect());
            }
            let mut wsum = cs.iter().sum::<f64>();
            for _ in 0..cfg.rest_robust_iterations {
                let w: Vec<f64> =
                    xs.iter().zip(&cs).map(|(x, c)| c / (1.0 + (*x - m).length_squared() / sigma2)).collect();
                wsum = w.iter().sum::<f64>();
                if wsum <= 0.0 {
                    break;
                }
                m = xs.iter().zip(&w).map(|(x, w)| *x * *w).sum::<DVec3>() / wsum;
            }
            (m, (wsum / f as f64).clamp(1e-3, 1.0))
        })
        .unzip();
    let t: Vec<DVec3> = template.positions.iter().map(|p| p.as_dvec3()).collect();
    let b: Vec<DVec3> = mean.iter().zip(&t).map(|(m, t)| *m - *t).collect();
    let x = solver.solve(&solver.operator(&template.positions), &conf, &b, cfg.rest_smoothing_mm as f64, 1e-6);
    t.iter().zip(&x).map(|(t, x)| (*t + *x).as_vec3()).collect()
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

/// The whole stage over a sequence: poses fitted frame by frame with the template (frame 0 from
/// [`initial_pose`], later frames from the previous one), the `peak_frames` peak poses' surfaces
/// tracked with offsets and combined into the personalised rest shape, then every frame's pose
/// refitted with that shape (from its first-pass pose, with [`TrackingConfig::refit`]'s
/// iterations and prior; frames in parallel) and its offsets
/// fitted (frames in parallel). `progress(stage, done, total)` reports each stage.
pub fn track_sequence(
    rig: &Rig,
    weights: &SkinWeights,
    template: &TriMesh,
    observations: &[FrameObservation],
    cfg: &TrackingConfig,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> TrackingResult {
    let trees: Vec<PointKdTree> = observations.par_iter().map(|o| PointKdTree::new(o.scan_points)).collect();
    let solver = LaplacianSolver::new(template);
    // Pass 1: sequential pose tracking with the template.
    // The template is not the subject's shape, so the scan's pull is biased: keypoints weigh more.
    let first_cfg = TrackingConfig { keypoint_weight: cfg.template_keypoint_weight, ..cfg.clone() };
    let first = sequential_poses(rig, weights, template, observations, &trees, &first_cfg, progress);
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
/// offsets fitted.
pub fn track_sequence_with_rest(
    rig: &Rig,
    weights: &SkinWeights,
    rest: &TriMesh,
    observations: &[FrameObservation],
    cfg: &TrackingConfig,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> TrackingResult {
    let trees: Vec<PointKdTree> = observations.par_iter().map(|o| PointKdTree::new(o.scan_points)).collect();
    let poses = sequential_poses(rig, weights, rest, observations, &trees, cfg, progress);
    let solver = LaplacianSolver::new(rest);
    let (poses, tracked) =
        refit_and_offsets(&solver, rig, weights, rest, observations, &trees, &poses, &cfg.refit(), progress);
    TrackingResult { rest: rest.positions.clone(), poses, tracked }
}

/// Poses frame by frame, each from the previous one (the first from [`initial_pose`]).
fn sequential_poses(
    rig: &Rig,
    weights: &SkinWeights,
    shape: &TriMesh,
    observations: &[FrameObservation],
    trees: &[PointKdTree],
    cfg: &TrackingConfig,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Vec<Pose> {
    let n = observations.len();
    let mut poses: Vec<Pose> = Vec::with_capacity(n);
    progress("pose", 0, n);
    for (i, obs) in observations.iter().enumerate() {
        let init = poses.last().cloned().unwrap_or_else(|| initial_pose(rig, obs));
        poses.push(fit_pose_with_tree(rig, weights, &shape.positions, &shape.faces, obs, &trees[i], &init, cfg));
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
            let pose = fit_pose_with_tree(rig, weights, &rest.positions, &rest.faces, obs, &trees[i], &poses[i], cfg);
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
    use super::*;

    /// Two-bone chain with a small cylinder-ish point set; checks the analytic gradient.
    #[test]
    fn analytic_gradient_matches_finite_differences() {
        let rig = Rig {
            names: vec!["a".into(), "b".into(), "c".into()],
            parents: vec![None, Some(0), Some(1)],
            rest: vec![Vec3::ZERO, Vec3::new(100.0, 0.0, 0.0), Vec3::new(200.0, 0.0, 0.0)],
        };
        let mut rest = Vec::new();
        let mut w = SkinWeights { offsets: vec![0], joints: vec![], weights: vec![] };
        for i in 0..30 {
            let x = i as f32 * 8.0;
            let ang = i as f32 * 1.3;
            rest.push(Vec3::new(x, 10.0 * ang.cos(), 10.0 * ang.sin()));
            let t = (x / 200.0).clamp(0.0, 1.0);
            let (j0, j1) = if x < 100.0 { (0u16, 1u16) } else { (1, 2) };
            let f = if x < 100.0 { t * 2.0 } else { t * 2.0 - 1.0 };
            w.joints.extend([j0, j1]);
            w.weights.extend([1.0 - f, f]);
            w.offsets.push(w.joints.len());
        }
        let pose = Pose {
            translation: Vec3::new(3.0, -2.0, 1.0),
            rotations: vec![Vec3::new(0.1, 0.2, -0.1), Vec3::new(0.0, 0.3, 0.2), Vec3::new(-0.2, 0.1, 0.0)],
        };
        let init = Pose::rest(3);
        let kp: Vec<Option<Vec3>> = vec![Some(Vec3::new(1.0, 2.0, 3.0)), None, Some(Vec3::new(190.0, 20.0, -10.0))];
        let scan: Vec<Vec3> = rest.iter().map(|p| *p + Vec3::new(1.0, 2.0, -1.0)).collect();
        let obs = FrameObservation { scan_points: &scan, scan_normals: None, joint_keypoints: &kp };
        let cfg = TrackingConfig { pose_vertex_stride: 1, ..TrackingConfig::default() };
        let mut problem = PoseProblem::new(&rig, &w, &rest, &[], &init, &obs, &cfg);
        problem.rest_normals = rest.iter().map(|p| DVec3::new(0.0, p.y as f64, p.z as f64).normalize()).collect();
        problem.pairs = (0..rest.len())
            .map(|v| PosePair {
                vertex: v as u32,
                target: scan[v].as_dvec3(),
                normal: problem.rest_normals[v],
                weight: 0.1,
            })
            .collect();
        let st = PoseState::new(&rig, pose.clone());
        let ne = problem.normal_equations(&st);
        assert!((ne.energy - problem.energy(&st)).abs() < 1e-9 * ne.energy.max(1.0));
        let np = problem.num_params;
        for i in 0..np {
            let h = 1e-3;
            let mut d = vec![0.0; np];
            d[i] = h;
            let ep = problem.energy(&PoseState::new(&rig, problem.apply(&st, &d)));
            d[i] = -h;
            let em = problem.energy(&PoseState::new(&rig, problem.apply(&st, &d)));
            let fd = (ep - em) / (2.0 * h);
            let an = 2.0 * ne.g[i];
            assert!((fd - an).abs() < 1e-3 * (1.0 + an.abs()), "param {i}: finite difference {fd}, analytic {an}");
        }
    }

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

//! The pose fit's energy (see the tracking module's notes): ICP pairs to the scan, keypoints,
//! the pose prior, twist and hinge terms and the garment parts' translations; its analytic
//! Jacobians, the normal equations and the Levenberg–Marquardt loop.

use crate::tracking::dense::{NormalEquations, cholesky_solve};
use crate::tracking::{FrameObservation, TrackingConfig};
use geometry::lbs::skinning_transforms;
use geometry::mesh::TriMesh;
use geometry::rig::{Rig, SkinWeights};
use geometry::skeleton::{JointTransforms, Pose, axis_angle_to_mat3, forward_kinematics, mat3_to_axis_angle};
use geometry::spatial::PointKdTree;
use glam::{DMat3, DVec3, Mat3, Vec3};
use rayon::prelude::*;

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
pub(super) struct PoseState {
    pub(super) pose: Pose,
    /// The garment parts' translations over the body (mm; empty unless the fit has garment parts).
    pub(super) garment: Vec<DVec3>,
    fk: JointTransforms,
    transforms: Vec<(DMat3, DVec3)>,
    joints: Vec<DVec3>,
}

impl PoseState {
    pub(super) fn new(rig: &Rig, pose: Pose) -> Self {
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
        PoseState { pose, garment: Vec::new(), fk, transforms, joints }
    }
}

/// A hinge joint's rest bend plane normal and rest bone direction: `j` in `pose_hinge_joints`,
/// with a parent and one child, and a rest bend of at least 10° (below it the plane is not
/// defined).
fn hinge_frame(rig: &Rig, j: usize, cfg: &TrackingConfig) -> Option<(DVec3, DVec3)> {
    if !cfg.pose_hinge_joints.contains(&rig.names[j]) {
        return None;
    }
    let p = rig.parents[j]?;
    let u = (rig.rest[j] - rig.rest[p]).as_dvec3().try_normalize()?;
    let b = single_child_bone(rig, j)?;
    let h = u.cross(b);
    (h.length() >= 10f64.to_radians().sin()).then(|| (h.normalize(), b))
}

/// The rest bone direction (unit) of a joint with exactly one child.
fn single_child_bone(rig: &Rig, j: usize) -> Option<DVec3> {
    let mut children = (0..rig.len()).filter(|&c| rig.parents[c] == Some(j));
    let (Some(c), None) = (children.next(), children.next()) else { return None };
    (rig.rest[c] - rig.rest[j]).as_dvec3().try_normalize()
}

pub(super) struct PoseProblem<'a> {
    rig: &'a Rig,
    weights: &'a SkinWeights,
    rest: Vec<DVec3>,
    rest_normals: Vec<DVec3>,
    /// Per joint: itself, its parent, …, the root.
    pub(super) chains: Vec<Vec<usize>>,
    init: Vec<Mat3>,
    pub(super) keypoints: Vec<(usize, DVec3)>,
    pairs: Vec<PosePair>,
    pub(super) w_kp: f64,
    w_prior: f64,
    /// Per joint with exactly one child, its rest bone direction (unit).
    twist_axes: Vec<Option<DVec3>>,
    w_twist: f64,
    /// Per hinge joint (an elbow), the normal of its rest bend plane and its rest bone direction
    /// (unit, in the parent's rest frame).
    hinges: Vec<Option<(DVec3, DVec3)>>,
    w_hinge: f64,
    pub(super) max_step: f64,
    /// Joints held fixed (their rotation updates zeroed).
    pub(super) frozen: Vec<bool>,
    /// Per vertex, the garment part whose translation moves it (0: none; part p's three
    /// parameters come after the joints', in part order); `None`: no garment translation.
    pub(super) garment: Option<&'a [u8]>,
    /// Weight of the garment translation's prior toward zero, per mm².
    pub(super) w_garment: f64,
    pub(super) num_params: usize,
}

impl<'a> PoseProblem<'a> {
    pub(super) fn new(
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
                .map(|j| cfg.pose_twist_joints.contains(&rig.names[j]).then(|| single_child_bone(rig, j)).flatten())
                .collect(),
            w_twist: cfg.pose_twist_weight as f64,
            hinges: (0..rig.len()).map(|j| hinge_frame(rig, j, cfg)).collect(),
            w_hinge: cfg.pose_hinge_weight as f64,
            max_step: (cfg.pose_max_step_deg as f64).to_radians().max(1e-6),
            frozen: vec![false; rig.len()],
            garment: None,
            w_garment: 0.0,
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
        (m * self.rest[v] + t + self.garment_offset(st, v), (m * self.rest_normals[v]).normalize_or_zero())
    }

    /// The garment part moving the vertex (0-based), if any.
    fn garment_part(&self, v: usize) -> Option<usize> {
        self.garment.and_then(|g| (g[v] > 0).then(|| g[v] as usize - 1))
    }

    fn garment_offset(&self, st: &PoseState, v: usize) -> DVec3 {
        self.garment_part(v).map_or(DVec3::ZERO, |p| st.garment[p])
    }

    /// The first of part p's three parameters.
    fn garment_param(&self, p: usize) -> usize {
        3 + 3 * self.rig.len() + 3 * p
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
        p + self.garment_offset(st, v)
    }

    /// Point-to-plane ICP pairs at the current pose, both ways: used mesh vertex → nearest scan
    /// point, and (sub-sampled) scan point → nearest used mesh vertex.
    pub(super) fn correspond(
        &mut self,
        st: &PoseState,
        tree: &PointKdTree,
        obs: &FrameObservation,
        cfg: &TrackingConfig,
    ) {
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

    /// Hinge residual of joint k: the sine of its bone's angle out of its rest bend plane, with its
    /// gradient for the world update of k (`h·(δ' × L b) = δ · R_parent (L b × h)`).
    fn hinge_residual(&self, st: &PoseState, k: usize) -> Option<(f64, DVec3)> {
        let (h, b) = self.hinges[k]?;
        let lb = axis_angle_to_mat3(st.pose.rotations[k]).as_dmat3() * b;
        let g = lb.cross(h);
        let world = self.rig.parents[k].map_or(g, |p| st.fk.rotations[p].as_dmat3() * g);
        Some((h.dot(lb), world))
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
        let hinge: f64 =
            (0..self.rig.len()).filter_map(|k| self.hinge_residual(st, k)).map(|(r, _)| self.w_hinge * r * r).sum();
        let garment: f64 = st.garment.iter().map(|g| self.w_garment * g.length_squared()).sum();
        icp + kp + prior + twist + hinge + garment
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
                    let mut blocks: Vec<(usize, [f64; 3])> = Vec::with_capacity(2 + self.rig.len());
                    for q in chunk {
                        let p = self.vertex_jacobian(st, q.vertex as usize, &mut aff);
                        aff.sort_unstable_by_key(|e| e.0);
                        let r = q.normal.dot(p - q.target);
                        let normal = q.normal.to_array();
                        blocks.clear();
                        blocks.push((0, normal));
                        blocks.extend(aff.iter().map(|&(k, a, _)| (3 + 3 * k, a.cross(q.normal).to_array())));
                        if let Some(part) = self.garment_part(q.vertex as usize) {
                            blocks.push((self.garment_param(part), normal));
                        }
                        ne.add_block_row(&blocks, r, q.weight);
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
            if let Some((r, a)) = self.hinge_residual(st, k) {
                ne.add_row(&[(3 + 3 * k, a.x), (4 + 3 * k, a.y), (5 + 3 * k, a.z)], r, self.w_hinge);
            }
        }
        for (part, g) in st.garment.iter().enumerate() {
            for axis in 0..3 {
                ne.add_row(&[(self.garment_param(part) + axis, 1.0)], g[axis], self.w_garment);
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

    /// The state after the update δ = (δ_t, δ_0, …, δ_{J−1}, δ_garment parts…).
    fn step(&self, st: &PoseState, delta: &[f64]) -> PoseState {
        let mut next = PoseState::new(self.rig, self.apply(st, delta));
        next.garment = (0..st.garment.len())
            .map(|p| {
                let g = self.garment_param(p);
                st.garment[p] + DVec3::new(delta[g], delta[g + 1], delta[g + 2])
            })
            .collect();
        next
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
    pub(super) fn levenberg_marquardt(&self, mut st: PoseState, steps: usize, lambda: &mut f64) -> PoseState {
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
                let cand = self.step(&st, &delta);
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
        // Two garment parts' translations (every third vertex, every fifth), with their prior.
        let part: Vec<u8> = (0..rest.len())
            .map(|v| {
                if v % 3 == 0 {
                    1
                } else if v % 5 == 0 {
                    2
                } else {
                    0
                }
            })
            .collect();
        problem.garment = Some(&part);
        problem.w_garment = 0.01;
        // A hinge on joint b (any plane: the gradient does not care whether the rest bends).
        problem.hinges[1] = Some((DVec3::new(0.0, 0.6, 0.8), DVec3::new(1.0, 0.0, 0.0)));
        problem.w_hinge = 0.5;
        problem.num_params += 6;
        let mut st = PoseState::new(&rig, pose.clone());
        st.garment = vec![DVec3::new(1.0, -2.0, 0.5), DVec3::new(-0.5, 0.3, 2.0)];
        let ne = problem.normal_equations(&st);
        assert!((ne.energy - problem.energy(&st)).abs() < 1e-9 * ne.energy.max(1.0));
        let np = problem.num_params;
        for i in 0..np {
            let h = 1e-3;
            let mut d = vec![0.0; np];
            d[i] = h;
            let ep = problem.energy(&problem.step(&st, &d));
            d[i] = -h;
            let em = problem.energy(&problem.step(&st, &d));
            let fd = (ep - em) / (2.0 * h);
            let an = 2.0 * ne.g[i];
            assert!((fd - an).abs() < 1e-3 * (1.0 + an.abs()), "param {i}: finite difference {fd}, analytic {an}");
        }
    }
}

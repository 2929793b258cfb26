//! A body-shape prior for the inner layer (supplementary §1.4): the whole-body template of the
//! coupling term refitted, in a linear shape space, to the parts of the subject that the clothing
//! does not hide.
//!
//! The seed couples `V^t` to "the whole-body template used in Section 1.2" because its topology
//! has no cross-identity shape space (Zhang et al. 2017 use SMPL's). The MakeHuman body has one:
//! its morph targets are displacement fields on the body topology. [`ShapeSpace::fit`] finds the
//! target weights `w` and a translation `t` minimising
//! `Σ_{v visible} ρ(|m_v + Σ_k w_k B_kv + t − s_v|) + λ N Σ_k w_k²`
//! (`m` the template, `B_k` the targets, `s` the fused rest-pose surface, `ρ` Cauchy with scale
//! `robust_mm`, solved by iteratively reweighted least squares, `λ` a small ridge so that a
//! target acting only under the clothing — a belly — stays at zero instead of being guessed).
//! The fitted shape `m + Σ w B + t` is the whole body under the clothing as far as the shape
//! space can tell it from the rest. Lengths in mm.

use faer::Mat;
use faer::prelude::Solve;
use geometry::mesh::TriMesh;
use glam::{DVec3, Vec3};

/// A linear body-shape space on a fixed topology.
#[derive(Clone, Debug)]
pub struct ShapeSpace {
    /// Template vertices (mm).
    pub mean: Vec<Vec3>,
    /// Per target, its displacement at every vertex for weight 1 (mm).
    pub basis: Vec<Vec<Vec3>>,
    pub names: Vec<String>,
    /// Per target, its displacement of every rig joint at weight 1 (mm; empty when not known):
    /// what stage 0 fits the bone lengths with (`super::body_shape`).
    pub joints: Vec<Vec<Vec3>>,
}

/// The result of [`ShapeSpace::fit`].
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeFit {
    pub weights: Vec<f32>,
    pub translation: Vec3,
    /// `mean + Σ w B + t`.
    pub shape: Vec<Vec3>,
    /// Mean distance over the visible vertices at the fit (mm).
    pub visible_mean_mm: f32,
}

/// Settings of the fit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShapeFitConfig {
    /// Cauchy scale of the robust residual (mm).
    pub robust_mm: f32,
    /// IRLS rounds.
    pub iterations: usize,
    /// Ridge weight per visible vertex on each target weight (mm² per unit weight²).
    pub ridge: f32,
}

impl Default for ShapeFitConfig {
    fn default() -> Self {
        ShapeFitConfig { robust_mm: 10.0, iterations: 5, ridge: 0.1 }
    }
}

impl ShapeSpace {
    /// Fits the weights and a translation to `surface` on the vertices where `visible` holds.
    ///
    /// # Panics
    /// When `surface` or `visible` do not match the template.
    pub fn fit(&self, surface: &[Vec3], visible: &[bool], cfg: &ShapeFitConfig) -> ShapeFit {
        let n = self.mean.len();
        assert_eq!(surface.len(), n, "ShapeSpace::fit: surface has {} vertices, template {n}", surface.len());
        assert_eq!(visible.len(), n, "ShapeSpace::fit: {} flags for {n} vertices", visible.len());
        let k = self.basis.len();
        let m = k + 3;
        let used: Vec<usize> = (0..n).filter(|&v| visible[v]).collect();
        let mut robust = vec![1.0f64; n];
        let mut x = vec![0.0f64; m];
        for _ in 0..cfg.iterations.max(1) {
            // Normal equations of the weighted linear least squares in (w, t).
            let mut a = Mat::<f64>::zeros(m, m);
            let mut b = Mat::<f64>::zeros(m, 1);
            for &v in &used {
                let r = robust[v];
                let d = (surface[v] - self.mean[v]).as_dvec3();
                let cols: Vec<DVec3> =
                    (0..m).map(|j| if j < k { self.basis[j][v].as_dvec3() } else { DVec3::AXES[j - k] }).collect();
                for i in 0..m {
                    b[(i, 0)] += r * cols[i].dot(d);
                    for j in 0..m {
                        a[(i, j)] += r * cols[i].dot(cols[j]);
                    }
                }
            }
            let ridge = cfg.ridge as f64 * used.len().max(1) as f64;
            for i in 0..k {
                a[(i, i)] += ridge;
            }
            let sol = a.as_ref().llt(faer::Side::Lower).map(|l| l.solve(&b));
            let Ok(sol) = sol else { break };
            x = (0..m).map(|i| sol[(i, 0)]).collect();
            let shape = self.shape(&x);
            let s = cfg.robust_mm.max(1e-3) as f64;
            for &v in &used {
                let e = (shape[v] - surface[v]).length() as f64 / s;
                robust[v] = 1.0 / (1.0 + e * e);
            }
        }
        let shape = self.shape(&x);
        let visible_mean_mm =
            used.iter().map(|&v| (shape[v] - surface[v]).length()).sum::<f32>() / used.len().max(1) as f32;
        ShapeFit {
            weights: x[..k].iter().map(|&w| w as f32).collect(),
            translation: Vec3::new(x[k] as f32, x[k + 1] as f32, x[k + 2] as f32),
            shape,
            visible_mean_mm,
        }
    }

    /// `mean + Σ_k w_k B_k`.
    pub fn shaped(&self, w: &[f32]) -> Vec<Vec3> {
        let x: Vec<f64> = w.iter().map(|&w| w as f64).chain([0.0; 3]).collect();
        self.shape(&x)
    }

    /// `rest + Σ_k w_k D_k`: the rig joints of the shaped template (`rest` the template's joints).
    pub fn shaped_joints(&self, rest: &[Vec3], w: &[f32]) -> Vec<Vec3> {
        (0..rest.len()).map(|j| rest[j] + self.joints.iter().zip(w).map(|(d, &w)| d[j] * w).sum::<Vec3>()).collect()
    }

    fn shape(&self, x: &[f64]) -> Vec<Vec3> {
        let k = self.basis.len();
        let t = Vec3::new(x[k] as f32, x[k + 1] as f32, x[k + 2] as f32);
        (0..self.mean.len())
            .map(|v| self.mean[v] + self.basis.iter().zip(x).map(|(b, &w)| b[v] * w as f32).sum::<Vec3>() + t)
            .collect()
    }

    /// The template mesh with the fitted shape.
    pub fn mesh(&self, fit: &ShapeFit, faces: &[[u32; 3]]) -> TriMesh {
        TriMesh::new(fit.shape.clone(), faces.to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-target space on a sphere: the weights of a visible-region-observable target are
    /// recovered, a target acting only where nothing is visible stays at zero (the ridge).
    #[test]
    fn fit_recovers_observable_weights_and_leaves_hidden_ones_at_zero() {
        let sphere = TriMesh::icosphere(Vec3::ZERO, 100.0, 3);
        let n = sphere.num_vertices();
        let grow: Vec<Vec3> = sphere.positions.iter().map(|p| *p * 0.1).collect();
        let belly: Vec<Vec3> =
            sphere.positions.iter().map(|p| if p.z > 60.0 { Vec3::Z * 20.0 } else { Vec3::ZERO }).collect();
        let space =
            ShapeSpace { mean: sphere.positions.clone(), basis: vec![grow, belly], names: vec![], joints: vec![] };
        // The subject: grown by 0.7, a belly of 0.5, moved, with an outlier region.
        let t = Vec3::new(3.0, -2.0, 5.0);
        let mut subject: Vec<Vec3> =
            (0..n).map(|v| space.mean[v] + space.basis[0][v] * 0.7 + space.basis[1][v] * 0.5 + t).collect();
        subject[0] += Vec3::X * 80.0;
        let visible: Vec<bool> = sphere.positions.iter().map(|p| p.z < 40.0).collect();
        let cfg = ShapeFitConfig { ridge: 1e-4, ..ShapeFitConfig::default() };
        let fit = space.fit(&subject, &visible, &cfg);
        assert!((fit.weights[0] - 0.7).abs() < 1e-3, "{:?}", fit.weights);
        assert!(fit.weights[1].abs() < 1e-3, "{:?}", fit.weights);
        assert!((fit.translation - t).length() < 0.05, "{}", fit.translation);
        assert!(fit.visible_mean_mm < 0.2, "{}", fit.visible_mean_mm);
    }
}

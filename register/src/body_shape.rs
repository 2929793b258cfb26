//! Stage 0 of the registration (the project's addition to §1.2's "personalised body model"): the
//! subject's proportions in the body's shape space, from the bone lengths the keypoints measure.
//!
//! The skeleton personalisation ([`super::skeleton_fit`]) scales bones to the measured lengths
//! and carries the template along by its skinning weights. That moves a limb, but a subject of
//! other proportions (taller: every segment longer, the torso too) keeps the template's
//! distribution of vertices along the body; tracking matches the surface along its normals, so
//! the vertices lie tens of millimetres along the surface from the subject's same points, and
//! the inner layer under the clothing, which has only those vertices to go on, inherits it
//! (BENCHMARKS.md, "measurements behind the design").
//!
//! The MakeHuman shape targets move the joints as well as the surface (a rig joint is the mean
//! of some source vertices, so it is linear in the target weights): weight 1 of target `k` moves
//! joint `j` by `D_kj`. With weights `w`, bone `b` from joint `p` to joint `c` is
//! `ℓ_b(w) = |J_c − J_p + Σ_k w_k (D_kc − D_kp)|` long, and stage 0 finds
//!
//! `w = argmin Σ_b ((ℓ_b(w) − L_b) / s_b)² + λ Σ_k w_k²`, `0 ≤ w_k ≤ 1`,
//!
//! with `L_b` the measured length, `s_b` its standard error floored at `min_stderr_mm`, by
//! projected Gauss–Newton (each step's weights clamped to the targets' range). A target that
//! changes no bone (a belly) stays at zero by the ridge `λ`. The template shaped by `w` — its
//! vertices and its joints — is where the skeleton personalisation then starts. Lengths in mm.

use faer::Mat;
use faer::prelude::Solve;
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// Settings of stage 0 (the `body_shape` section of the registration config).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct BodyShapeConfig {
    /// Fit the shape targets to the measured bone lengths before the skeleton personalisation
    /// (off: the template's proportions).
    pub enabled: bool,
    /// `λ`, on squared target weights (the data term is in squared standard errors).
    pub ridge: f32,
    /// Floor of a bone's standard error (mm): a few frames of one bone can look exact.
    pub min_stderr_mm: f32,
    /// Gauss–Newton steps.
    pub iterations: usize,
}

impl Default for BodyShapeConfig {
    fn default() -> Self {
        BodyShapeConfig { enabled: true, ridge: 30.0, min_stderr_mm: 2.0, iterations: 20 }
    }
}

/// A measured bone: joint `joint` from its parent `parent` (rig indices).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoneLength {
    pub joint: usize,
    pub parent: usize,
    pub length_mm: f32,
    pub stderr_mm: f32,
}

/// The target weights of the module doc. `joints` are the template's rest joints, `basis[k][j]`
/// target `k`'s displacement of joint `j` at weight 1. No bones or no targets: all zero.
///
/// # Panics
/// When a basis row or a bone's joint does not match `joints`.
pub fn fit_bone_lengths(joints: &[Vec3], basis: &[Vec<Vec3>], bones: &[BoneLength], cfg: &BodyShapeConfig) -> Vec<f32> {
    let k = basis.len();
    assert!(basis.iter().all(|b| b.len() == joints.len()), "fit_bone_lengths: a basis row is not one per joint");
    let mut w = vec![0.0f64; k];
    if k == 0 || bones.is_empty() {
        return vec![0.0; k];
    }
    let bone_vector = |b: &BoneLength, w: &[f64]| -> (DVec3, Vec<DVec3>) {
        let d: Vec<DVec3> = basis.iter().map(|row| (row[b.joint] - row[b.parent]).as_dvec3()).collect();
        let v = (joints[b.joint] - joints[b.parent]).as_dvec3() + d.iter().zip(w).map(|(d, &w)| *d * w).sum::<DVec3>();
        (v, d)
    };
    let lambda = cfg.ridge.max(0.0) as f64;
    for _ in 0..cfg.iterations {
        let mut a = Mat::<f64>::zeros(k, k);
        let mut g = Mat::<f64>::zeros(k, 1);
        for b in bones {
            let (v, d) = bone_vector(b, &w);
            let len = v.length();
            if len < 1e-9 {
                continue;
            }
            let s = (b.stderr_mm.max(cfg.min_stderr_mm).max(1e-3)) as f64;
            let r = (len - b.length_mm as f64) / s;
            let u = v / len;
            let jac: Vec<f64> = d.iter().map(|d| u.dot(*d) / s).collect();
            for i in 0..k {
                g[(i, 0)] += jac[i] * r;
                for j in 0..k {
                    a[(i, j)] += jac[i] * jac[j];
                }
            }
        }
        for i in 0..k {
            a[(i, i)] += lambda + 1e-9;
            g[(i, 0)] += lambda * w[i];
        }
        let Ok(llt) = a.as_ref().llt(faer::Side::Lower) else { break };
        let step = llt.solve(&g);
        let mut moved = 0.0f64;
        for i in 0..k {
            let next = (w[i] - step[(i, 0)]).clamp(0.0, 1.0);
            moved = moved.max((next - w[i]).abs());
            w[i] = next;
        }
        if moved < 1e-6 {
            break;
        }
    }
    w.into_iter().map(|w| w as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A three-joint chain and two targets: one lengthens the first bone, one the second; a third
    /// moves every joint alike (changes no bone). Lengths measured from weights (0.6, 0.25) give
    /// those weights back and the third stays at zero.
    #[test]
    fn recovers_the_weights_that_made_the_bone_lengths() {
        let joints = vec![Vec3::ZERO, Vec3::new(0.0, 100.0, 0.0), Vec3::new(0.0, 100.0, 80.0)];
        let basis = vec![
            vec![Vec3::ZERO, Vec3::new(0.0, 50.0, 0.0), Vec3::new(0.0, 50.0, 0.0)],
            vec![Vec3::ZERO, Vec3::ZERO, Vec3::new(10.0, 0.0, 40.0)],
            vec![Vec3::splat(30.0); 3],
        ];
        let truth = [0.6f32, 0.25, 0.0];
        let at = |j: usize| joints[j] + basis.iter().zip(truth).map(|(b, w)| b[j] * w).sum::<Vec3>();
        let bones: Vec<BoneLength> = [(1, 0), (2, 1)]
            .iter()
            .map(|&(c, p)| BoneLength { joint: c, parent: p, length_mm: (at(c) - at(p)).length(), stderr_mm: 1.0 })
            .collect();
        let cfg = BodyShapeConfig { ridge: 1e-6, ..BodyShapeConfig::default() };
        let w = fit_bone_lengths(&joints, &basis, &bones, &cfg);
        assert!((w[0] - 0.6).abs() < 1e-3 && (w[1] - 0.25).abs() < 1e-3, "{w:?}");
        assert!(w[2].abs() < 1e-6, "{w:?}");
        // Bones shorter than the template: the weights stay at the bound 0 instead of going negative.
        let short: Vec<BoneLength> = bones.iter().map(|b| BoneLength { length_mm: 50.0, ..*b }).collect();
        assert!(fit_bone_lengths(&joints, &basis, &short, &cfg).iter().all(|&w| w == 0.0));
    }
}

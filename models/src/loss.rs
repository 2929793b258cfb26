//! The training losses of the seed §2.1 as pure tensor functions (used by the trainer):
//!
//! * Eq. (1), body: `λ_g · L_geo + λ_lap · L_lap + λ_t · L_tex`;
//! * Eq. (2), clothing: the same `+ λ_kl · L_kl`.
//!
//! Definitions (lengths in millimetres, so the weights apply as the seed gives them):
//! * `L_geo`: mean squared vertex error, the mean over every coordinate of every vertex of every
//!   sample (mm²) — the lineage's `((pred − target)²).mean()`;
//! * `L_lap`: the same mean of the squared difference of the uniform mesh Laplacians of
//!   prediction and target ([`UniformLaplacian`]);
//! * `L_tex`: L1 between the final view-dependent texture and the texture unwrapped from the
//!   same camera, on that camera's visible texels only, **normalised by the visible count**:
//!   `Σ vis · |pred − target| / (C · Σ vis)` — the mean absolute error per visible texel and
//!   channel (0 when nothing is visible), so the term does not shrink with occlusion;
//! * `L_kl = −½ · mean(1 + log σ² − μ² − σ²)` over every latent element.
//!
//! Vertices may be passed posed or unposed; the trainer decides (the lineage compares posed
//! geometry; LBS is rigid per vertex up to blending, so both give nearly the same numbers).

use crate::encoder::LatentCode;
use crate::laplacian::UniformLaplacian;
use burn::tensor::Tensor;

/// Loss weights (seed §2.1: λ_g 0.5, λ_lap 50, λ_t 5, λ_kl 1).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// λ_g: weight of the mean squared vertex error (mm²).
    pub lambda_geometry: f64,
    /// λ_lap: weight of the mean squared Laplacian difference (mm²).
    pub lambda_laplacian: f64,
    /// λ_t: weight of the texture L1 on visible texels.
    pub lambda_texture: f64,
    /// λ_kl: weight of the KL term (Eq. (2); the body's with `use_latent`).
    pub lambda_kl: f64,
}

/// Each weighted term's raw value and the weighted total, all `[1]`.
#[derive(Clone, Debug)]
pub struct LossTerms {
    /// `L_geo`: mean squared vertex error (mm²).
    pub geometry: Tensor<1>,
    /// `L_lap`: mean squared difference of the uniform Laplacians (mm²).
    pub laplacian: Tensor<1>,
    /// `L_tex`: L1 of the final texture on visible texels, per visible texel and channel.
    pub texture: Tensor<1>,
    /// Present for VAEs (Eq. 2; the body only with `use_latent`).
    pub kl: Option<Tensor<1>>,
    /// The weighted sum of the terms.
    pub total: Tensor<1>,
}

/// Mean squared error over all elements of `[B, V, 3]` vertices (mm²).
pub fn geometry_mse(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    (pred - target).square().mean()
}

/// Mean squared difference of the uniform Laplacians of prediction and target (mm²).
pub fn laplacian_mse(laplacian: &UniformLaplacian, pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    // L is linear: L(pred) − L(target) = L(pred − target).
    laplacian.forward(pred - target).square().mean()
}

/// L1 on visible texels: `pred`, `target: [B, C, S, S]`, `visible: [B, 1, S, S]` in {0, 1}.
pub fn texture_l1(pred: Tensor<4>, target: Tensor<4>, visible: Tensor<4>) -> Tensor<1> {
    let c = pred.dims()[1] as f64;
    let num = ((pred - target).abs() * visible.clone()).sum();
    let den = visible.sum().clamp_min(1.0) * c;
    num / den
}

/// `−½ · mean(1 + log σ² − μ² − exp(log σ²))`.
pub fn kl_divergence(code: &LatentCode) -> Tensor<1> {
    let lv = code.logvar.clone();
    ((lv.clone() + 1.0 - code.mu.clone().square() - lv.exp()).mean()) * (-0.5)
}

/// Eq. (1) (`code = None`) or Eq. (2) for one layer.
#[allow(clippy::too_many_arguments)]
pub fn layer_loss(
    weights: &LossConfig,
    laplacian: &UniformLaplacian,
    pred_vertices: Tensor<3>,
    target_vertices: Tensor<3>,
    final_texture: Tensor<4>,
    target_texture: Tensor<4>,
    visible: Tensor<4>,
    code: Option<&LatentCode>,
) -> LossTerms {
    let geometry = geometry_mse(pred_vertices.clone(), target_vertices.clone());
    let lap = laplacian_mse(laplacian, pred_vertices, target_vertices);
    let texture = texture_l1(final_texture, target_texture, visible);
    let kl = code.map(kl_divergence);
    let mut total = geometry.clone() * weights.lambda_geometry
        + lap.clone() * weights.lambda_laplacian
        + texture.clone() * weights.lambda_texture;
    if let Some(k) = &kl {
        total = total + k.clone() * weights.lambda_kl;
    }
    LossTerms { geometry, laplacian: lap, texture, kl, total }
}

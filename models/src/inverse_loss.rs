//! The inverse-rendering loss (the main paper's Eq. 3; its weights from the seed §2.1: λ_i 10,
//! λ_m 1000, λ_v 0.001, λ_lap 100) as a pure tensor function. The main paper's text is not in our
//! documents; this is the project's reading:
//!
//! ```text
//! L = λ_i · L_image + λ_m · (L_mask,clothing + L_mask,subject) + λ_v · L_vertex + λ_lap · L_lap + λ_kl · L_kl
//! ```
//!
//! * `L_image`: L1 of the two-layer composite (Eq. 4) against the photo inside the subject mask,
//!   `Σ m · |image − photo| / (C · Σ m)` — the mean absolute error per masked pixel and channel,
//!   in the images' units (0–255), so the term does not shrink with the subject's size;
//! * `L_mask,clothing`: the mean over pixels of `|coverage_clothing − mask_clothing|` (the
//!   clothing layer's antialiased coverage against the segmentation's clothing label), and
//!   `L_mask,subject` the same for the composite coverage against any non-background label
//!   (the lineage's L1 of the rendered mask against the segmentation);
//! * `L_vertex`: per layer the mean squared distance (mm²) of the decoded vertices to the
//!   registration, summed over the layers — a weak tie (λ_v = 0.001) that lets the images move
//!   the surface but keeps it from wandering where no camera constrains it;
//! * `L_lap`: per layer the mean squared difference (mm²) of the uniform Laplacians of decoded
//!   and registered vertices, summed — the registration's local shape is kept while the layer
//!   slides (what alignment corrects is tangential, which the Laplacian barely sees);
//! * `L_kl`: the clothing VAE's KL (Eq. 2's term), so the latent space stays a VAE's.
//!
//! Masks may be fractional (a downsampled segmentation is the covered fraction of each pixel).

use crate::laplacian::UniformLaplacian;
use crate::loss::{geometry_mse, laplacian_mse};
use crate::render::Rendered;
use burn::config::Config;
use burn::tensor::Tensor;

/// Eq. 3's weights.
#[derive(Config, Debug, PartialEq)]
pub struct InverseRenderingWeights {
    /// λ_i: weight of the L1 of the composite against the photo in the subject mask (0–255 units).
    pub lambda_image: f64,
    /// λ_m: weight of the clothing and subject coverage L1s against the segmentation.
    pub lambda_mask: f64,
    /// λ_v: weight of the mean squared distance to the registration (mm²).
    pub lambda_vertex: f64,
    /// λ_lap: weight of the mean squared Laplacian difference to the registration (mm²).
    pub lambda_laplacian: f64,
    /// λ_kl: weight of the clothing VAE's KL (Eq. 2's λ_kl).
    pub lambda_kl: f64,
}

/// What the photos say, per (frame, camera) sample.
#[derive(Clone, Debug)]
pub struct PhotoTargets {
    /// `[B, C, H, W]` in the textures' units (0–255).
    pub photo: Tensor<4>,
    /// `[B, 1, H, W]` in [0, 1]: any label but background.
    pub subject: Tensor<4>,
    /// `[B, 1, H, W]` in [0, 1]: the clothing label.
    pub clothing: Tensor<4>,
}

/// One layer's decoded and registered vertices `[B, V, 3]` (mm) and its Laplacian.
pub struct LayerVertices<'a> {
    /// The layer's uniform Laplacian.
    pub laplacian: &'a UniformLaplacian,
    /// Decoded vertices `[B, V, 3]`, mm.
    pub decoded: Tensor<3>,
    /// Registered vertices `[B, V, 3]`, mm.
    pub registered: Tensor<3>,
}

/// Each term's raw value and the weighted total, all `[1]`.
#[derive(Clone, Debug)]
pub struct InverseRenderingTerms {
    /// `L_image`: mean absolute error per masked pixel and channel (0–255 units).
    pub image: Tensor<1>,
    /// `L_mask,clothing`: mean L1 of the clothing coverage against the clothing label.
    pub clothing_mask: Tensor<1>,
    /// `L_mask,subject`: mean L1 of the composite coverage against the subject mask.
    pub subject_mask: Tensor<1>,
    /// `L_vertex`: mean squared distance to the registration, summed over the layers (mm²).
    pub vertex: Tensor<1>,
    /// `L_lap`: mean squared Laplacian difference to the registration, summed over layers (mm²).
    pub laplacian: Tensor<1>,
    /// `L_kl`: the clothing VAE's KL, when given.
    pub kl: Option<Tensor<1>>,
    /// The weighted sum of the terms.
    pub total: Tensor<1>,
}

/// Eq. 3 for a two-layer render (`rendered.layers` = body, clothing).
pub fn inverse_rendering_loss(
    rendered: &Rendered,
    targets: &PhotoTargets,
    layers: &[LayerVertices],
    kl: Option<Tensor<1>>,
    w: &InverseRenderingWeights,
) -> InverseRenderingTerms {
    let c = rendered.image.dims()[1] as f64;
    let m = targets.subject.clone();
    let image =
        ((rendered.image.clone() - targets.photo.clone()).abs() * m.clone()).sum() / (m.sum().clamp_min(1.0) * c);
    let clothing_cov = rendered.layers.get(1).map(|l| l.coverage.clone()).expect("a two-layer render");
    let clothing_mask = (clothing_cov - targets.clothing.clone()).abs().mean();
    let subject_mask = (rendered.coverage.clone() - targets.subject.clone()).abs().mean();
    let (mut vertex, mut laplacian) = (None::<Tensor<1>>, None::<Tensor<1>>);
    for l in layers {
        let v = geometry_mse(l.decoded.clone(), l.registered.clone());
        let lap = laplacian_mse(l.laplacian, l.decoded.clone(), l.registered.clone());
        vertex = Some(vertex.map_or(v.clone(), |x| x + v));
        laplacian = Some(laplacian.map_or(lap.clone(), |x| x + lap));
    }
    let device = rendered.image.device();
    let zero = || Tensor::<1>::zeros([1], &device);
    let (vertex, laplacian) = (vertex.unwrap_or_else(zero), laplacian.unwrap_or_else(zero));
    let mut total = image.clone() * w.lambda_image
        + (clothing_mask.clone() + subject_mask.clone()) * w.lambda_mask
        + vertex.clone() * w.lambda_vertex
        + laplacian.clone() * w.lambda_laplacian;
    if let Some(k) = &kl {
        total = total + k.clone() * w.lambda_kl;
    }
    InverseRenderingTerms { image, clothing_mask, subject_mask, vertex, laplacian, kl, total }
}

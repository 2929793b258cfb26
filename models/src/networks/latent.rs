//! Sampling the latent code (reparameterisation): `z = μ + exp(½ log σ²) · ε · noise_std` in
//! training, `z = μ` at evaluation (lineage notes, "VAEs").
//!
//! The noise `ε ~ N(0, 1)` is an input, not drawn inside the network, so a trainer owns the random
//! stream (and can checkpoint it for exact resume); [`standard_normal`] draws it from this crate's
//! [`Rng`]. `noise_std` is 1.0 in this project's configs: the KL term of Eq. (2)
//! is that of the posterior `N(μ, σ²)`, and only sampling at `noise_std = 1` draws from that
//! posterior. Xiang et al.'s code samples with 0.05 (a nearly deterministic auto-encoder whose
//! KL no longer matches what is sampled); set `noise_std` in the config to reproduce that.

use crate::encoder::LatentCode;
use crate::rng::Rng;
use burn::tensor::{Device, Tensor, TensorData};

/// `μ + exp(½ logvar) · ε · noise_std`, or `μ` when `noise` is `None`.
pub fn sample(code: &LatentCode, noise: Option<Tensor<4>>, noise_std: f64) -> Tensor<4> {
    match noise {
        Some(eps) => code.mu.clone() + (code.logvar.clone() * 0.5).exp() * eps * noise_std,
        None => code.mu.clone(),
    }
}

/// `ε ~ N(0, 1)` of the given shape from `rng`.
pub fn standard_normal(shape: [usize; 4], rng: &mut Rng, device: &Device) -> Tensor<4> {
    let n = shape.iter().product();
    Tensor::from_data(TensorData::new(rng.normal_vec(n), shape), device)
}

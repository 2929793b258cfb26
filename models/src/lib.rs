//! `models`: every network of the supplementary's §2.2 ("Modeling Clothing as a Separate Layer
//! for an Animatable Human Avatar", Xiang et al. 2021) as Burn 0.22 modules, configured from the
//! `[model]` table of `configs/*.toml` ([`config::ModelConfig::from_toml_str`]). Depends on
//! `geometry` only (plus burn / serde / toml); knows no files. Lengths are millimetres.
//!
//! # The networks (seed Fig. 2–4)
//! * Building blocks: weight-normalised [`wn_conv2d::WnConv2d`], [`wn_conv1d::WnConv1d`],
//!   [`wn_conv_transpose2d::WnConvTranspose2d`] with untied biases; [`conv_block::ConvBlock`],
//!   [`conv_down_block::ConvDownBlock`], [`conv_up_block::ConvUpBlock`] (with `groups`) and
//!   [`conv_down_block1d::ConvDownBlock1d`]; LeakyReLU(0.2); Glorot-uniform init with gain
//!   `sqrt(2 / 1.04)`, heads and skips gain 1 ([`init`]).
//! * [`encoder::Encoder`]: geometry + mean-view texture UV maps → spatial latent (μ, log σ²).
//! * [`body_decoder::BodyDecoder`] (pose + face through per-parameter UV masks, optional latent,
//!   view) and [`clothing_decoder::ClothingDecoder`] (latent, view) on a shared
//!   [`decoder_trunk::DecoderTrunk`]: geometry UV map, view-independent texture, residual texture.
//! * [`body_network::BodyNetwork`], [`clothing_vae::ClothingVae`]: encoder + decoder.
//! * [`shadow::ShadowUNet`]: ambient occlusion → shadow in (0, 1), one per layer.
//! * [`two_layer::TwoLayerDecoder`]: both decoders in group convolution (seed §2.1).
//! * [`avatar::TwoLayerAvatar`]: everything trained together; final texture
//!   `(texture + residual) × shadow`; [`avatar::TwoLayerAvatar::loss`] = Eq. (1) + Eq. (2).
//! * [`single_layer::SingleLayerAvatar`]: the baseline the paper compares with (one mesh, one
//!   pose-conditioned VAE, Bagautdinov et al. 2021), `[model] layers = "single"`.
//! * [`tcn::TemporalCnn`]: a window of poses → the clothing latent (seed §2.2.2).
//! * Back to vertices: [`from_uv::UvToVertices`], [`lbs::Lbs`], [`layer_geometry::LayerGeometry`];
//!   [`laplacian::UniformLaplacian`] and the pure loss functions in [`loss`].
//! * [`describe::describe`]: parameter counts and shapes for `twolayer info --config FILE`.
//!
//! # Tensor layout of the inputs (per sample; `B` leading)
//! geometry UV map `[3, S, S]` (unposed, mean subtracted, mm), mean-view texture `[3, S, S]`,
//! view ray directions `[3, S, S]` (global orientation factored out), ambient occlusion
//! `[1, A, A]`, pose vector `[P]` (local axis-angles of the non-root joints), face keypoints `[F]`
//! (supply them normalised, e.g. relative to the head joint; the network does not rescale them),
//! pose windows `[L, P]` oldest first. UV maps are row-major with row 0 at the top (v = 1), as
//! `geometry::uv` rasterises them.
//!
//! # Decisions (where the seed is silent; each is also documented at its module)
//! * **Units**: the network's geometry unit is `geometry_unit_mm` (10 mm): decoder geometry heads
//!   are multiplied by it, encoder geometry inputs divided by it, so outputs are mm and initial
//!   offsets are a few mm (the lineage's ×0.01 assumes normalised geometry). Textures in
//!   `texture_unit`; the view residual is scaled by `residual_scale` = 0.1 (lineage).
//! * **View conditioning** enters the view-dependent branch at `view_size` (area-resized ray map,
//!   1×1 conv to `view_features` = 64 in the paper, LeakyReLU), concatenated with the trunk's
//!   features at that level.
//! * **Masks** ([`masks`]): a joint's skinning region in UV space, dilated by a fraction of the UV
//!   square, area-resized to the grid and thresholded at half a cell; face keypoints share the
//!   head's mask. Constants rebuilt at init, never saved.
//! * **Latent sampling**: ε is an input (the trainer owns the random stream); `noise_std` = 1 so
//!   that what is sampled is the posterior the KL term measures ([`latent`]).
//! * **Resizing** is half-pixel (`align_corners = false`) everywhere ([`resize`]).
//! * **Group convolution**: per-group weight norms make a grouped layer exactly independent
//!   layers; the conditioning parts (different inputs) run separately ([`two_layer`]).
//! * **Temporal CNN**: windows are left-padded to `2^blocks` (64) by repeating the oldest pose, so
//!   every L ≤ 64 works with one frame per time step ([`tcn`]).
//! * **Losses**: means over elements; the texture L1 is normalised by the visible-texel count.
//! * **Convolution on Flex**: im2col + matmul when training ([`wn_conv2d`]).
#![warn(missing_docs)]
pub mod blocks;
pub mod config;
pub mod describe;
pub mod error;
pub mod inverse_loss;
pub mod loss;
pub mod networks;
pub mod ops;
pub use geometry::rng;
pub mod synthetic;

// The grouped modules under their short paths (`models::avatar`, `models::conv_block`, …).
pub use blocks::{
    conditioning, conv_block, conv_down_block, conv_down_block1d, conv_up_block, init, wn_conv_transpose2d, wn_conv1d,
    wn_conv2d,
};
pub use networks::{
    avatar, body_decoder, body_network, clothing_decoder, clothing_vae, decoder_trunk, encoder, latent, shadow,
    single_layer, tcn, two_layer,
};
pub use ops::{
    cpu_adamw, cpu_conv, cpu_gather, cpu_resize, from_uv, laplacian, layer_geometry, lbs, masks, render, resize,
};

use burn::module::Param;
use burn::tensor::Tensor;

/// A fresh trainable parameter holding a copy of `t`'s values, on `t`'s device (built from host
/// data, so `t` may come from a tracked computation).
pub(crate) fn param_from<const D: usize>(t: Tensor<D>) -> Param<Tensor<D>> {
    let device = t.device();
    Param::from_data(t.into_data(), &device)
}

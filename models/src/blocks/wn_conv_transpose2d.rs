//! Weight-normalised transposed 2-D convolution with an untied bias (the transposed form of
//! [`WnConv2d`](crate::wn_conv2d::WnConv2d), lineage notes: "one gain per output channel (dim 1
//! for transposed convs)"). Weight `V: [in, out / groups, k, k]`, `W = g · V / ‖V‖_F` with one
//! norm per group and the gain of output channel `o` applied to `V[:, o]`; `g = ‖V‖_F` at init.
//!
//! Geometry: stride `s`, kernel `k`, padding `p` and output padding `s − 1` give
//! `out = (in − 1)·s − 2p + k + s − 1`; with `k = 2p + 1` that is `in · s` (an exact up-sampling).
//! The networks of the seed use bilinear up-sampling instead (ConvUpBlock); this layer is provided
//! as the lineage's alternative.

use crate::init::weight_norm_init;
use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::module::conv_transpose2d;
use burn::tensor::ops::ConvTransposeOptions;
use burn::tensor::{Device, Tensor, TensorData};

/// Configuration of a [`WnConvTranspose2d`].
#[derive(Config, Debug)]
pub struct WnConvTranspose2dConfig {
    /// `[in, out]` channels.
    pub channels: [usize; 2],
    /// Kernel size (odd, square).
    pub kernel_size: usize,
    /// Output size (square): the untied bias is `[out, size, size]`.
    pub size: usize,
    /// Stride (the up-sampling factor).
    #[config(default = 2)]
    pub stride: usize,
    /// Channel groups (the weight norm is taken per group).
    #[config(default = 1)]
    pub groups: usize,
    /// Glorot gain (LeakyReLU gain by default; 1 for heads).
    #[config(default = "crate::init::LRELU_GAIN")]
    pub gain: f64,
    /// Seed of the Glorot initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// Weight-normalised transposed 2-D convolution with an untied `[out, size, size]` bias.
#[derive(Module, Debug)]
pub struct WnConvTranspose2d {
    /// `[in, out / groups, k, k]`.
    pub v: Param<Tensor<4>>,
    /// `[out]`.
    pub g: Param<Tensor<1>>,
    /// `[out, size, size]`.
    pub bias: Param<Tensor<3>>,
    /// Stride (the up-sampling factor).
    pub stride: usize,
    /// Channel groups (one weight norm per group).
    pub groups: usize,
    /// Padding `(k − 1) / 2` (output padding `stride − 1`).
    pub padding: usize,
}

impl WnConvTranspose2dConfig {
    /// Trainable parameters: `V`, `g` and the untied bias.
    pub fn num_params(&self) -> usize {
        let [ci, co] = self.channels;
        ci * (co / self.groups) * self.kernel_size * self.kernel_size + co + co * self.size * self.size
    }

    /// A freshly initialised layer (`W = V`, bias zero).
    pub fn init(&self, device: &Device) -> WnConvTranspose2d {
        let [ci, co] = self.channels;
        let (g, k) = (self.groups, self.kernel_size);
        // Each output texel sees (k/s)² taps of each input channel: Glorot fans as for the
        // equivalent forward convolution.
        let (v, gains) = weight_norm_init("WnConvTranspose2d", self.channels, g, k, k * k, self.gain, self.seed);
        WnConvTranspose2d {
            v: Param::from_data(TensorData::new(v, [ci, co / g, k, k]), device),
            g: Param::from_data(TensorData::new(gains, [co]), device),
            bias: Param::from_data(
                TensorData::new(vec![0.0f32; co * self.size * self.size], [co, self.size, self.size]),
                device,
            ),
            stride: self.stride,
            groups: g,
            padding: (k - 1) / 2,
        }
    }
}

impl WnConvTranspose2d {
    /// `W[i, o] = g[group(i) · out_per_group + o] · V[i, o] / ‖V_group(i)‖_F`.
    pub fn weight(&self) -> Tensor<4> {
        let v = self.v.val();
        let [ci, cog, k, _] = v.dims();
        let groups = self.groups;
        let cig = ci / groups;
        let norm = v.clone().reshape([groups, cig * cog * k * k]).square().sum_dim(1).sqrt(); // [groups, 1]
        let scale = self.g.val().reshape([groups, cog]) / norm; // [groups, out/groups]
        let scale = scale.reshape([groups, 1, cog]).expand([groups, cig, cog]).reshape([ci, cog, 1, 1]);
        v * scale
    }

    /// `[B, in, H, W] → [B, out, H·s, W·s]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let (s, p) = (self.stride, self.padding);
        let options = ConvTransposeOptions::new([s, s], [p, p], [s - 1, s - 1], [1, 1], self.groups);
        conv_transpose2d(x, self.weight(), None, options) + self.bias.val().unsqueeze_dim(0)
    }
}

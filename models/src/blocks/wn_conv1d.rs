//! Weight-normalised 1-D convolution with an untied bias `[C_out, L]` (seed §2.2.2: the temporal
//! CNN's ConvDownBlocks with "Conv2D replaced by Conv1D along the temporal dimension"). Same
//! parameterisation as [`WnConv2d`](crate::wn_conv2d::WnConv2d): `W = g · V / ‖V‖_F` per group,
//! `g = ‖V‖_F` at init, padding `(k − 1) / 2`.

use crate::init::weight_norm_init;
use crate::wn_conv2d::normalise;
use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::module::conv1d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor, TensorData};

/// Configuration of a [`WnConv1d`].
#[derive(Config, Debug)]
pub struct WnConv1dConfig {
    /// `[in, out]` channels.
    pub channels: [usize; 2],
    /// Kernel size along time (odd).
    pub kernel_size: usize,
    /// Output length: the untied bias is `[out, length]`.
    pub length: usize,
    /// Stride along time.
    #[config(default = 1)]
    pub stride: usize,
    /// Channel groups (the weight norm is taken per group).
    #[config(default = 1)]
    pub groups: usize,
    /// Glorot gain (LeakyReLU gain by default; 1 for heads and skips).
    #[config(default = "crate::init::LRELU_GAIN")]
    pub gain: f64,
    /// Seed of the Glorot initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// Weight-normalised 1-D convolution with an untied `[out, length]` bias.
#[derive(Module, Debug)]
pub struct WnConv1d {
    /// `[out, in / groups, k]`.
    pub v: Param<Tensor<3>>,
    /// `[out]`.
    pub g: Param<Tensor<1>>,
    /// `[out, length]`.
    pub bias: Param<Tensor<2>>,
    /// Stride along time.
    pub stride: usize,
    /// Channel groups (one weight norm per group).
    pub groups: usize,
    /// Zero padding `(k − 1) / 2` on each side.
    pub padding: usize,
}

impl WnConv1dConfig {
    /// Trainable parameters: `V`, `g` and the untied bias.
    pub fn num_params(&self) -> usize {
        let [ci, co] = self.channels;
        co * (ci / self.groups) * self.kernel_size + co + co * self.length
    }

    /// A freshly initialised layer (`W = V`, bias zero).
    pub fn init(&self, device: &Device) -> WnConv1d {
        let [ci, co] = self.channels;
        let (g, k) = (self.groups, self.kernel_size);
        let (v, gains) = weight_norm_init("WnConv1d", self.channels, g, k, k, self.gain, self.seed);
        WnConv1d {
            v: Param::from_data(TensorData::new(v, [co, ci / g, k]), device),
            g: Param::from_data(TensorData::new(gains, [co]), device),
            bias: Param::from_data(TensorData::new(vec![0.0f32; co * self.length], [co, self.length]), device),
            stride: self.stride,
            groups: g,
            padding: (k - 1) / 2,
        }
    }
}

impl WnConv1d {
    /// The effective weight `W = g · V / ‖V‖_F` (per group): `[out, in / groups, k]`.
    pub fn weight(&self) -> Tensor<3> {
        let [co, ci, k] = self.v.dims();
        let w = normalise(self.v.val().reshape([co, ci, k, 1]), self.g.val(), self.groups, [co, 1, 1, 1]);
        w.reshape([co, ci, k])
    }

    /// `[B, in, L_in] → [B, out, length]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = conv1d(x, self.weight(), None, ConvOptions::new([self.stride], [self.padding], [1], self.groups));
        y + self.bias.val().unsqueeze_dim(0)
    }
}

//! ShadowUNet (seed §2.2.1 "Texture", Fig. 3): a U-Net (Ronneberger et al. 2015) from the
//! ambient-occlusion UV map (computed from both layers' geometry) to a multiplicative shadow map
//! in (0, 1); one per layer.
//!
//! Levels `i = 0…n−1` at `A / 2^i` (`A` = AO size, `channels[i]` wide): encoder 3×3 conv +
//! LeakyReLU per level with ×½ area down-sampling between levels; decoder from the bottom, each
//! step up-sampling ×2 (bilinear, half-pixel), concatenating the encoder's features of that level
//! and a 3×3 conv + LeakyReLU to `channels[i]`; a 3×3 head (gain 1) to one channel;
//! `shadow = sigmoid(x + 1)` (≈ 0.73 at init, per the lineage), finally resized (bilinear,
//! half-pixel, so texel centres line up across resolutions) to the texture size. The AO map is
//! used as given (no mean subtraction: the first conv's untied bias absorbs any offset).

use crate::init::{LINEAR_GAIN, LRELU_GAIN};
use crate::resize::{area, bilinear};
use crate::rng::derive_seed;
use crate::wn_conv2d::{WnConv2d, WnConv2dConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`ShadowUNet`].
#[derive(Config, Debug, PartialEq)]
pub struct ShadowUNetConfig {
    /// AO map size `A` (power of two, divisible by `2^(levels − 1)`).
    pub ao_size: usize,
    /// Size of the texture the shadow multiplies.
    pub texture_size: usize,
    /// Widths per level (`levels` entries, ≥ 1).
    pub channels: Vec<usize>,
    /// Seed of the Glorot initialisation; each convolution derives its own from it.
    #[config(default = 0)]
    pub seed: u64,
}

/// U-Net from the ambient-occlusion UV map to a multiplicative shadow map in (0, 1).
#[derive(Module, Debug)]
pub struct ShadowUNet {
    /// Encoder convolutions, `down[i]` at level `i` (3×3, LeakyReLU).
    pub down: Vec<WnConv2d>,
    /// `up[i]` produces level `i` (i = 0…n−2).
    pub up: Vec<WnConv2d>,
    /// 3×3 head (gain 1) to one channel, before the sigmoid.
    pub head: WnConv2d,
    /// Size the shadow map is resized to (the layer's texture size).
    pub texture_size: usize,
}

impl ShadowUNetConfig {
    fn parts(&self) -> (Vec<WnConv2dConfig>, Vec<WnConv2dConfig>, WnConv2dConfig) {
        let (a, c) = (self.ao_size, &self.channels);
        let n = c.len();
        assert!(n > 0 && a % (1 << (n - 1)) == 0, "ShadowUNet: ao_size {a} not divisible by 2^{}", n.saturating_sub(1));
        let seed = |i| derive_seed(self.seed, i);
        let down = (0..n)
            .map(|i| {
                let cin = if i == 0 { 1 } else { c[i - 1] };
                WnConv2dConfig::new([cin, c[i]], 3, a >> i).with_gain(LRELU_GAIN).with_seed(seed(i as u64))
            })
            .collect();
        let up = (0..n.saturating_sub(1))
            .map(|i| {
                WnConv2dConfig::new([c[i + 1] + c[i], c[i]], 3, a >> i)
                    .with_gain(LRELU_GAIN)
                    .with_seed(seed(100 + i as u64))
            })
            .collect();
        (down, up, WnConv2dConfig::new([c[0], 1], 3, a).with_gain(LINEAR_GAIN).with_seed(seed(200)))
    }

    /// Trainable parameters of the U-Net.
    pub fn num_params(&self) -> usize {
        let (d, u, h) = self.parts();
        d.iter().chain(&u).map(|c| c.num_params()).sum::<usize>() + h.num_params()
    }

    /// A freshly initialised U-Net.
    pub fn init(&self, device: &Device) -> ShadowUNet {
        let (d, u, h) = self.parts();
        ShadowUNet {
            down: d.iter().map(|c| c.init(device)).collect(),
            up: u.iter().map(|c| c.init(device)).collect(),
            head: h.init(device),
            texture_size: self.texture_size,
        }
    }
}

impl ShadowUNet {
    /// `ao: [B, 1, A, A]` → shadow `[B, 1, T, T]` in (0, 1), `T` = texture size.
    pub fn forward(&self, ao: Tensor<4>) -> Tensor<4> {
        let mut skips = Vec::with_capacity(self.down.len());
        let mut h = ao;
        for (i, conv) in self.down.iter().enumerate() {
            if i > 0 {
                let s = h.dims()[2] / 2;
                h = area(h, s);
            }
            h = conv.forward_lrelu(h);
            skips.push(h.clone());
        }
        for i in (0..self.up.len()).rev() {
            let s = skips[i].dims()[2];
            h = self.up[i].forward_lrelu(Tensor::cat(vec![bilinear(h, s), skips[i].clone()], 1));
        }
        let shadow = sigmoid(self.head.forward(h) + 1.0);
        bilinear(shadow, self.texture_size)
    }
}

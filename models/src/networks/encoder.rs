//! Encoder (seed §2.2.1, Fig. 3): the mean-view texture and the unposed, mean-subtracted
//! geometry UV maps → a spatial latent code (μ, log σ²). Inputs are divided by
//! `geometry_unit_mm` and `texture_unit` (the decoder's output units), concatenated to 6
//! channels and reduced by ConvDownBlocks from `S` to the latent grid `s` (`log2(S / s)` blocks,
//! widths `channels`); two 3×3 heads (gain 1) give μ and log σ² with `latent_channels` each.
//! `S` is the geometry's UV size: a texture decoded finer (`T > S`) enters area-averaged to `S`
//! (the latent summarises the frame's state; the texture's detail is the decoder's to add).

use crate::conv_down_block::{ConvDownBlock, ConvDownBlockConfig};
use crate::init::LINEAR_GAIN;
use crate::resize::area;
use crate::rng::derive_seed;
use crate::wn_conv2d::{WnConv2d, WnConv2dConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of an [`Encoder`].
#[derive(Config, Debug, PartialEq)]
pub struct EncoderConfig {
    /// Input UV size `S` (the geometry's; a finer texture is area-averaged to it).
    pub uv_size: usize,
    /// Output widths of the down blocks; `log2(uv_size / latent_size)` entries.
    pub channels: Vec<usize>,
    /// Latent channels `C` (of μ and of log σ² each).
    pub latent_channels: usize,
    /// Latent spatial size `s`.
    pub latent_size: usize,
    /// Divisor of the geometry input, mm (the decoder's geometry unit).
    pub geometry_unit_mm: f64,
    /// Divisor of the texture input (the decoder's texture unit).
    pub texture_unit: f64,
    /// Initial gain of the μ and log σ² heads (1: the lineage's output-head gain).
    #[config(default = 1.0)]
    pub head_gain: f64,
    /// Seed of the Glorot initialisation; each block and head derives its own from it.
    #[config(default = 0)]
    pub seed: u64,
}

/// Encoder: geometry and mean-view texture UV maps → spatial latent (μ, log σ²).
#[derive(Module, Debug)]
pub struct Encoder {
    /// ConvDownBlocks from `S` to `s`.
    pub blocks: Vec<ConvDownBlock>,
    /// 3×3 head (gain `head_gain`) giving μ.
    pub mu: WnConv2d,
    /// 3×3 head (gain `head_gain`) giving log σ².
    pub logvar: WnConv2d,
    /// Divisor of the geometry input, mm.
    pub geometry_unit_mm: f64,
    /// Divisor of the texture input.
    pub texture_unit: f64,
}

/// The encoder's two outputs, `[B, C, s, s]` each.
#[derive(Clone, Debug)]
pub struct LatentCode {
    /// Mean μ.
    pub mu: Tensor<4>,
    /// Log-variance log σ².
    pub logvar: Tensor<4>,
}

impl EncoderConfig {
    fn parts(&self) -> (Vec<ConvDownBlockConfig>, WnConv2dConfig, WnConv2dConfig) {
        let (s, l) = (self.uv_size, self.latent_size);
        assert!(s % l == 0 && (s / l).is_power_of_two(), "Encoder: uv_size {s} is not latent_size {l} · 2^k");
        let n = (s / l).trailing_zeros() as usize;
        assert_eq!(self.channels.len(), n, "Encoder: channels needs log2({s}/{l}) = {n} entries");
        let mut blocks = Vec::new();
        let mut c_in = 6;
        for (k, &c) in self.channels.iter().enumerate() {
            blocks.push(ConvDownBlockConfig::new(c_in, c, s >> k).with_seed(derive_seed(self.seed, k as u64)));
            c_in = c;
        }
        let head = |i| {
            WnConv2dConfig::new([c_in, self.latent_channels], 3, l)
                .with_gain(LINEAR_GAIN * self.head_gain)
                .with_seed(derive_seed(self.seed, i))
        };
        (blocks, head(100), head(101))
    }

    /// Trainable parameters of the encoder.
    pub fn num_params(&self) -> usize {
        let (b, m, v) = self.parts();
        b.iter().map(|b| b.num_params()).sum::<usize>() + m.num_params() + v.num_params()
    }

    /// A freshly initialised encoder.
    pub fn init(&self, device: &Device) -> Encoder {
        let (b, m, v) = self.parts();
        Encoder {
            blocks: b.iter().map(|b| b.init(device)).collect(),
            mu: m.init(device),
            logvar: v.init(device),
            geometry_unit_mm: self.geometry_unit_mm,
            texture_unit: self.texture_unit,
        }
    }
}

impl Encoder {
    /// `geometry: [B, 3, S, S]` (mm), `texture: [B, 3, T, T]` (`T ≥ S`) → μ, log σ² `[B, C, s, s]`.
    pub fn forward(&self, geometry: Tensor<4>, texture: Tensor<4>) -> LatentCode {
        let s = geometry.dims()[2];
        let texture = if texture.dims()[2] == s { texture } else { area(texture, s) };
        let mut h = Tensor::cat(vec![geometry / self.geometry_unit_mm, texture / self.texture_unit], 1);
        for b in &self.blocks {
            h = b.forward(h);
        }
        LatentCode { mu: self.mu.forward(h.clone()), logvar: self.logvar.forward(h) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, Tensor};

    /// `head_gain` scales the initial heads' weights, so μ and log σ² at initialisation are the
    /// gain-1 encoder's times the gain (the heads are linear, their untied biases start at zero).
    #[test]
    fn head_gain_scales_the_initial_mean_and_log_variance() {
        let device = Device::flex();
        let cfg = EncoderConfig::new(16, vec![8, 8], 4, 4, 10.0, 1.0).with_seed(3);
        let (a, b) = (cfg.init(&device), cfg.clone().with_head_gain(0.1).init(&device));
        let g = Tensor::<4>::random([2, 3, 16, 16], Distribution::Normal(0.0, 30.0), &device);
        let t = Tensor::<4>::random([2, 3, 16, 16], Distribution::Normal(0.0, 1.0), &device);
        let (ca, cb) = (a.forward(g.clone(), t.clone()), b.forward(g, t));
        for (x, y) in [(ca.mu, cb.mu), (ca.logvar, cb.logvar)] {
            let scale: f32 = x.clone().abs().max().into_scalar();
            let e: f32 = (x * 0.1 - y).abs().max().into_scalar();
            assert!(scale > 0.1 && e <= 1e-5 * scale, "{e} against {scale}");
        }
    }
}

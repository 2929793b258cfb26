//! TemporalCnn (seed §2.2.2): a window of pose vectors → the clothing latent code. Six (in the
//! paper) ConvDownBlocks with Conv1d along time; input channels = pose dimension; widths
//! 128, 128, 256, 512, 1024, 8192 in the paper config; the output reshaped to the clothing
//! latent's shape `[B, C, s, s]` (`widths.last() = C · s²`, validated by the config).
//!
//! Windows of any length `1 ≤ L ≤ T` work, `T = 2^blocks` (64 for six blocks, so every L of the
//! seed's ablation, 1…60, fits): the window is **left-padded to `T` by repeating its oldest pose**
//! (as if the body had held that pose before the window began), then each block halves the time
//! axis, `T → 1`. Padding rather than resampling keeps one time step = one frame for every `L`,
//! so the convolutions see true frame-to-frame motion and the untied biases `[C, T/2^k]` keep
//! their meaning of "k-th most recent frames". Input order is oldest first, the current frame last.

use crate::conv_down_block1d::{ConvDownBlock1d, ConvDownBlock1dConfig};
use crate::rng::derive_seed;
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`TemporalCnn`].
#[derive(Config, Debug, PartialEq)]
pub struct TemporalCnnConfig {
    /// Pose vector length `P` (input channels).
    pub pose_dim: usize,
    /// Output widths of the ConvDownBlocks (the last = latent_channels · latent_size²).
    pub widths: Vec<usize>,
    /// Kernel size along time (odd).
    #[config(default = 3)]
    pub kernel_size: usize,
    /// Channels `C` of the clothing latent.
    pub latent_channels: usize,
    /// Spatial size `s` of the clothing latent.
    pub latent_size: usize,
    /// Seed of the Glorot initialisation; each block derives its own from it.
    #[config(default = 0)]
    pub seed: u64,
}

/// Temporal CNN: a window of poses → the clothing latent code.
#[derive(Module, Debug)]
pub struct TemporalCnn {
    /// The Conv1d ConvDownBlocks, each halving the time axis.
    pub blocks: Vec<ConvDownBlock1d>,
    /// Internal window length `T = 2^blocks`.
    pub length: usize,
    /// Channels `C` of the output latent.
    pub latent_channels: usize,
    /// Spatial size `s` of the output latent.
    pub latent_size: usize,
}

impl TemporalCnnConfig {
    /// Internal window length `T = 2^blocks`: the longest window accepted.
    pub fn length(&self) -> usize {
        1 << self.widths.len()
    }

    fn blocks(&self) -> Vec<ConvDownBlock1dConfig> {
        let mut c_in = self.pose_dim;
        let mut t = self.length();
        self.widths
            .iter()
            .enumerate()
            .map(|(k, &w)| {
                let b = ConvDownBlock1dConfig::new(c_in, w, t)
                    .with_kernel_size(self.kernel_size)
                    .with_seed(derive_seed(self.seed, k as u64));
                c_in = w;
                t /= 2;
                b
            })
            .collect()
    }

    /// Trainable parameters of the blocks.
    pub fn num_params(&self) -> usize {
        self.blocks().iter().map(|b| b.num_params()).sum()
    }

    /// A freshly initialised temporal CNN.
    pub fn init(&self, device: &Device) -> TemporalCnn {
        assert!(!self.widths.is_empty(), "TemporalCnn: no blocks");
        assert_eq!(
            *self.widths.last().unwrap(),
            self.latent_channels * self.latent_size * self.latent_size,
            "TemporalCnn: last width must equal the latent size"
        );
        TemporalCnn {
            blocks: self.blocks().iter().map(|b| b.init(device)).collect(),
            length: self.length(),
            latent_channels: self.latent_channels,
            latent_size: self.latent_size,
        }
    }
}

impl TemporalCnn {
    /// `poses: [B, L, P]` (oldest first, `1 ≤ L ≤ T`) → latent `[B, C, s, s]`.
    pub fn forward(&self, poses: Tensor<3>) -> Tensor<4> {
        let [b, l, p] = poses.dims();
        assert!(l >= 1 && l <= self.length, "TemporalCnn: window of {l} frames, accepts 1..={}", self.length);
        let x = poses.swap_dims(1, 2); // [B, P, L]
        let mut h = if l < self.length {
            let oldest = x.clone().narrow(2, 0, 1).expand([b, p, self.length - l]);
            Tensor::cat(vec![oldest, x], 2)
        } else {
            x
        };
        for block in &self.blocks {
            h = block.forward(h);
        }
        h.reshape([b, self.latent_channels, self.latent_size, self.latent_size])
    }
}

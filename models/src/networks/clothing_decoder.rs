//! ClothingDecoder (seed §2.2.1, Fig. 3–4, clothing branch): conditioned on the clothing latent
//! code and the view only. The spatial latent `[B, C, s, s]` is "directly up-sampled" (bilinear,
//! half-pixel) to the `G × G` grid, passed through a 3×3 [`ConvBlock`] to the trunk's first width,
//! then the shared [`DecoderTrunk`].

use crate::conv_block::{ConvBlock, ConvBlockConfig};
use crate::decoder_trunk::{DecoderOutput, DecoderTrunk, DecoderTrunkConfig};
use crate::resize::bilinear;
use crate::rng::derive_seed;
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`ClothingDecoder`].
#[derive(Config, Debug, PartialEq)]
pub struct ClothingDecoderConfig {
    /// Channels `C` of the clothing latent.
    pub latent_channels: usize,
    /// The shared decoder trunk.
    pub trunk: DecoderTrunkConfig,
    /// Seed of the Glorot initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// The clothing's conditioning: the latent bilinearly up-sampled to `G × G`, then a 3×3 ConvBlock.
#[derive(Module, Debug)]
pub struct ClothingConditioning {
    /// 3×3 ConvBlock from the latent's channels to the trunk's first width at `G`.
    pub input: ConvBlock,
    /// Conditioning grid size `G`.
    pub grid: usize,
}

/// Clothing decoder: latent and view → the clothing's UV maps.
#[derive(Module, Debug)]
pub struct ClothingDecoder {
    /// The latent's conditioning at the grid.
    pub conditioning: ClothingConditioning,
    /// The shared decoder trunk.
    pub trunk: DecoderTrunk,
}

impl ClothingDecoderConfig {
    fn input(&self) -> ConvBlockConfig {
        ConvBlockConfig::new(self.latent_channels, self.trunk.channels[0], self.trunk.grid_size)
            .with_seed(derive_seed(self.seed, 0))
    }

    /// Trainable parameters of the conditioning part.
    pub fn conditioning_params(&self) -> usize {
        self.input().num_params()
    }

    /// Trainable parameters of the conditioning and the trunk.
    pub fn num_params(&self) -> usize {
        self.conditioning_params() + self.trunk.num_params()
    }

    /// The conditioning part alone.
    pub fn init_conditioning(&self, device: &Device) -> ClothingConditioning {
        ClothingConditioning { input: self.input().init(device), grid: self.trunk.grid_size }
    }

    /// A freshly initialised decoder.
    pub fn init(&self, device: &Device) -> ClothingDecoder {
        ClothingDecoder { conditioning: self.init_conditioning(device), trunk: self.trunk.init(device) }
    }
}

impl ClothingConditioning {
    /// `[B, C, s, s] → [B, c₀, G, G]`.
    pub fn forward(&self, latent: Tensor<4>) -> Tensor<4> {
        self.input.forward(bilinear(latent, self.grid))
    }
}

impl ClothingDecoder {
    /// `latent: [B, C, s, s]`, `rays: [B, 3, S, S]`.
    pub fn forward(&self, latent: Tensor<4>, rays: Tensor<4>) -> DecoderOutput {
        self.trunk.forward(self.conditioning.forward(latent), rays)
    }
}

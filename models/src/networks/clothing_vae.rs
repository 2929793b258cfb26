//! The clothing network (seed Fig. 4, outer layer): a VAE of [`Encoder`] and [`ClothingDecoder`]
//! with a spatial latent whose size matches the temporal CNN's output (128 × 8 × 8 = 8192 in the
//! paper config). At animation time the temporal CNN's output replaces the encoder ([`decode`]).
//!
//! [`decode`]: ClothingVae::decode

use crate::body_network::NetworkOutput;
use crate::clothing_decoder::{ClothingDecoder, ClothingDecoderConfig};
use crate::decoder_trunk::DecoderOutput;
use crate::encoder::{Encoder, EncoderConfig};
use crate::latent::sample;
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`ClothingVae`].
#[derive(Config, Debug, PartialEq)]
pub struct ClothingVaeConfig {
    /// The clothing encoder.
    pub encoder: EncoderConfig,
    /// The clothing decoder.
    pub decoder: ClothingDecoderConfig,
    /// Noise scale when the latent is sampled.
    #[config(default = 1.0)]
    pub noise_std: f64,
}

/// The clothing VAE: encoder and decoder.
#[derive(Module, Debug)]
pub struct ClothingVae {
    /// The clothing encoder.
    pub encoder: Encoder,
    /// The clothing decoder.
    pub decoder: ClothingDecoder,
    /// Noise scale when the latent is sampled.
    pub noise_std: f64,
}

impl ClothingVaeConfig {
    /// Trainable parameters of the encoder and the decoder.
    pub fn num_params(&self) -> usize {
        self.encoder.num_params() + self.decoder.num_params()
    }

    /// A freshly initialised VAE.
    pub fn init(&self, device: &Device) -> ClothingVae {
        assert_eq!(self.encoder.latent_channels, self.decoder.latent_channels, "ClothingVae: latent channels differ");
        ClothingVae {
            encoder: self.encoder.init(device),
            decoder: self.decoder.init(device),
            noise_std: self.noise_std,
        }
    }
}

impl ClothingVae {
    /// `geometry`, `texture`: `[B, 3, S, S]` encoder inputs; `rays: [B, 3, S, S]`; `noise`: ε or
    /// `None` (z = μ).
    pub fn forward(
        &self,
        geometry: Tensor<4>,
        texture: Tensor<4>,
        rays: Tensor<4>,
        noise: Option<Tensor<4>>,
    ) -> NetworkOutput {
        let code = self.encoder.forward(geometry, texture);
        let z = sample(&code, noise, self.noise_std);
        NetworkOutput { decoded: self.decoder.forward(z, rays), code: Some(code) }
    }

    /// Decodes a given latent `[B, C, s, s]` (e.g. the temporal CNN's prediction).
    pub fn decode(&self, latent: Tensor<4>, rays: Tensor<4>) -> DecoderOutput {
        self.decoder.forward(latent, rays)
    }
}

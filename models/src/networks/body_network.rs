//! The body network (the user calls it the body VAE; seed Fig. 4, inner layer): an optional
//! [`Encoder`] (present iff the config's `use_latent`) and the [`BodyDecoder`].

use crate::body_decoder::{BodyDecoder, BodyDecoderConfig};
use crate::decoder_trunk::DecoderOutput;
use crate::encoder::{Encoder, EncoderConfig, LatentCode};
use crate::latent::sample;
use crate::masks::ConditioningMasks;
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`BodyNetwork`].
#[derive(Config, Debug, PartialEq)]
pub struct BodyNetworkConfig {
    /// `Some` iff the body decoder takes a latent code (`use_latent`).
    pub encoder: Option<EncoderConfig>,
    /// The body decoder.
    pub decoder: BodyDecoderConfig,
    /// Noise scale when the latent is sampled.
    #[config(default = 1.0)]
    pub noise_std: f64,
}

/// The body network: optional encoder and the body decoder.
#[derive(Module, Debug)]
pub struct BodyNetwork {
    /// The encoder, present iff the decoder takes a latent.
    pub encoder: Option<Encoder>,
    /// The body decoder.
    pub decoder: BodyDecoder,
    /// Noise scale when the latent is sampled.
    pub noise_std: f64,
}

/// A network's decoded maps and, for VAEs, its latent code.
#[derive(Clone, Debug)]
pub struct NetworkOutput {
    /// Geometry, texture and residual maps.
    pub decoded: DecoderOutput,
    /// The encoder's μ and log σ² (none without an encoder).
    pub code: Option<LatentCode>,
}

impl BodyNetworkConfig {
    /// Trainable parameters of the encoder (if any) and the decoder.
    pub fn num_params(&self) -> usize {
        self.encoder.as_ref().map_or(0, |e| e.num_params()) + self.decoder.num_params()
    }

    /// A freshly initialised network with the body conditioning's `masks`.
    pub fn init(&self, masks: &ConditioningMasks, device: &Device) -> BodyNetwork {
        assert_eq!(
            self.encoder.as_ref().map_or(0, |e| e.latent_channels),
            self.decoder.latent_channels,
            "BodyNetwork: encoder and decoder disagree on the latent"
        );
        BodyNetwork {
            encoder: self.encoder.as_ref().map(|e| e.init(device)),
            decoder: self.decoder.init(masks, device),
            noise_std: self.noise_std,
        }
    }
}

impl BodyNetwork {
    /// `pose: [B, P]`, `face: [B, F]`, `geometry`, `texture`: the encoder's inputs `[B, 3, S, S]`
    /// (read only with a latent), `rays: [B, 3, S, S]`, `noise`: ε for training or `None`.
    pub fn forward(
        &self,
        pose: Tensor<2>,
        face: Tensor<2>,
        geometry: Tensor<4>,
        texture: Tensor<4>,
        rays: Tensor<4>,
        noise: Option<Tensor<4>>,
    ) -> NetworkOutput {
        let code = self.encoder.as_ref().map(|e| e.forward(geometry, texture));
        let z = code.as_ref().map(|c| sample(c, noise, self.noise_std));
        NetworkOutput { decoded: self.decoder.forward(pose, face, z, rays), code }
    }
}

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

#[derive(Config, Debug, PartialEq)]
pub struct BodyNetworkConfig {
    /// `Some` iff the body decoder takes a latent code (`use_latent`).
    pub encoder: Option<EncoderConfig>,
    pub decoder: BodyDecoderConfig,
    #[config(default = 1.0)]
    pub noise_std: f64,
}

#[derive(Module, Debug)]
pub struct BodyNetwork {
    pub encoder: Option<Encoder>,
    pub decoder: BodyDecoder,
    pub noise_std: f64,
}

/// A network's decoded maps and, for VAEs, its latent code.
#[derive(Clone, Debug)]
pub struct NetworkOutput {
    pub decoded: DecoderOutput,
    pub code: Option<LatentCode>,
}

impl BodyNetworkConfig {
    pub fn num_params(&self) -> usize {
        self.encoder.as_ref().map_or(0, |e| e.num_params()) + self.decoder.num_params()
    }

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

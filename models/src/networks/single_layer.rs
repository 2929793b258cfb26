//! The single-layer avatar the paper compares with (Bagautdinov et al. 2021, "Driving-signal aware
//! full-body avatars"): one mesh — the tracked clothed surface in body topology — and one
//! pose-conditioned VAE, the body network of seed Fig. 4 with `use_latent` (encoder → spatial
//! latent; decoder conditioned on pose, face, latent and view), with its own [`ShadowUNet`] and
//! the final texture `denorm(texture + residual) × shadow` as each layer of the two-layer avatar
//! has it. Its loss is Eq. (2)'s form on the one layer (geometry, Laplacian, texture, KL). Driven
//! by pose, its latent comes from a temporal CNN over the same pose window as the clothing's.

use crate::avatar::{LayerInput, LayerOutput, LayerTargets, TextureNormalisation, finish, output_loss};
use crate::body_network::{BodyNetwork, BodyNetworkConfig};
use crate::latent::sample;
use crate::layer_geometry::LayerGeometry;
use crate::loss::{LossConfig, LossTerms};
use crate::masks::ConditioningMasks;
use crate::shadow::{ShadowUNet, ShadowUNetConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`SingleLayerAvatar`].
#[derive(Config, Debug, PartialEq)]
pub struct SingleLayerAvatarConfig {
    /// With an encoder (the latent is what a temporal CNN predicts from pose).
    pub network: BodyNetworkConfig,
    /// The layer's shadow U-Net.
    pub shadow: ShadowUNetConfig,
}

/// The single-layer baseline: one pose-conditioned VAE with its own shadow U-Net.
#[derive(Module, Debug)]
pub struct SingleLayerAvatar {
    /// The body network (encoder and decoder) of the one layer.
    pub network: BodyNetwork,
    /// The layer's shadow U-Net.
    pub shadow: ShadowUNet,
    /// The dataset's texture statistics (identity until [`SingleLayerAvatar::with_texture_statistics`]).
    pub texture: TextureNormalisation,
}

impl SingleLayerAvatarConfig {
    /// Trainable parameters of the network and the shadow U-Net.
    pub fn num_params(&self) -> usize {
        self.network.num_params() + self.shadow.num_params()
    }

    /// Panics without an encoder (the config's validation requires `use_latent`).
    pub fn init(&self, masks: &ConditioningMasks, device: &Device) -> SingleLayerAvatar {
        assert!(self.network.encoder.is_some(), "SingleLayerAvatar: the body network needs its encoder (use_latent)");
        SingleLayerAvatar {
            network: self.network.init(masks, device),
            shadow: self.shadow.init(device),
            texture: TextureNormalisation::IDENTITY,
        }
    }
}

impl SingleLayerAvatar {
    /// Sets the dataset's texture statistics.
    pub fn with_texture_statistics(mut self, statistics: TextureNormalisation) -> Self {
        self.texture = statistics;
        self
    }

    /// Encodes the layer's geometry and mean-view texture, samples `z` (ε = `noise`, or μ), decodes.
    pub fn forward(
        &self,
        pose: Tensor<2>,
        face: Tensor<2>,
        layer: LayerInput,
        noise: Option<Tensor<4>>,
    ) -> LayerOutput {
        let code = self.encode(&layer);
        let z = sample(&code, noise, self.network.noise_std);
        let mut out = self.decode(pose, face, z, layer.rays, layer.ao);
        out.code = Some(code);
        out
    }

    /// The encoder's latent code of a layer input.
    pub fn encode(&self, layer: &LayerInput) -> crate::encoder::LatentCode {
        let encoder = self.network.encoder.as_ref().expect("a single-layer avatar has an encoder");
        encoder.forward(layer.geometry.clone(), layer.texture.clone())
    }

    /// The decoder and shadow from a given latent (a temporal CNN's, or an encoder's μ).
    pub fn decode(
        &self,
        pose: Tensor<2>,
        face: Tensor<2>,
        z: Tensor<4>,
        rays: Tensor<4>,
        ao: Tensor<4>,
    ) -> LayerOutput {
        let decoded = self.network.decoder.forward(pose, face, Some(z), rays);
        finish(decoded, self.shadow.forward(ao), None, self.texture)
    }

    /// Eq. (2)'s terms on the one layer; vertices compared unposed (`transforms` `None`) or posed.
    pub fn loss(
        &self,
        output: &LayerOutput,
        geometry: &LayerGeometry,
        transforms: Option<Tensor<4>>,
        targets: &LayerTargets,
        weights: &LossConfig,
    ) -> LossTerms {
        output_loss(weights, output, geometry, transforms, targets)
    }
}

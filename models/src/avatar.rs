//! The whole two-layer avatar of seed Fig. 4 as one module, for training both networks together
//! (seed §2.1): the clothing encoder (and the body encoder when the body uses a latent), the
//! [`TwoLayerDecoder`] (grouped trunks), and one [`ShadowUNet`] per layer. Per layer the final
//! view-dependent texture is `(view-independent + residual) × shadow` (seed §2.2.1 "Texture").
//! [`TwoLayerAvatar::loss`] is Eq. (1) for the body plus Eq. (2) for the clothing.

use crate::decoder_trunk::DecoderOutput;
use crate::encoder::{Encoder, EncoderConfig, LatentCode};
use crate::error::GroupError;
use crate::latent::sample;
use crate::layer_geometry::LayerGeometry;
use crate::loss::{LossConfig, LossTerms, layer_loss};
use crate::masks::ConditioningMasks;
use crate::shadow::{ShadowUNet, ShadowUNetConfig};
use crate::two_layer::{TwoLayerDecoder, TwoLayerDecoderConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

#[derive(Config, Debug, PartialEq)]
pub struct TwoLayerAvatarConfig {
    /// `Some` iff the body decoder takes a latent.
    pub body_encoder: Option<EncoderConfig>,
    pub clothing_encoder: EncoderConfig,
    pub decoder: TwoLayerDecoderConfig,
    pub body_shadow: ShadowUNetConfig,
    pub clothing_shadow: ShadowUNetConfig,
    #[config(default = 1.0)]
    pub body_noise_std: f64,
    #[config(default = 1.0)]
    pub clothing_noise_std: f64,
}

#[derive(Module, Debug)]
pub struct TwoLayerAvatar {
    pub body_encoder: Option<Encoder>,
    pub clothing_encoder: Encoder,
    pub decoder: TwoLayerDecoder,
    pub body_shadow: ShadowUNet,
    pub clothing_shadow: ShadowUNet,
    pub body_noise_std: f64,
    pub clothing_noise_std: f64,
}

/// One layer's per-sample maps.
#[derive(Clone, Debug)]
pub struct LayerInput {
    /// Unposed, mean-subtracted geometry UV map `[B, 3, S, S]`, mm (encoder input).
    pub geometry: Tensor<4>,
    /// Mean-view texture `[B, 3, S, S]` (encoder input).
    pub texture: Tensor<4>,
    /// Per-texel view ray directions, global orientation factored out, `[B, 3, S, S]`.
    pub rays: Tensor<4>,
    /// Ambient occlusion `[B, 1, A, A]`.
    pub ao: Tensor<4>,
}

#[derive(Clone, Debug)]
pub struct AvatarInput {
    /// `[B, P]` local joint rotations.
    pub pose: Tensor<2>,
    /// `[B, F]` face keypoints.
    pub face: Tensor<2>,
    pub body: LayerInput,
    pub clothing: LayerInput,
}

/// ε for the reparameterisation (training); `None` fields or no noise at all decode `z = μ`.
#[derive(Clone, Debug, Default)]
pub struct LatentNoise {
    pub body: Option<Tensor<4>>,
    pub clothing: Option<Tensor<4>>,
}

#[derive(Clone, Debug)]
pub struct LayerOutput {
    pub decoded: DecoderOutput,
    /// `[B, 1, S, S]` in (0, 1).
    pub shadow: Tensor<4>,
    /// `(texture + residual) × shadow`, `[B, 3, S, S]`.
    pub final_texture: Tensor<4>,
    pub code: Option<LatentCode>,
}

#[derive(Clone, Debug)]
pub struct AvatarOutput {
    pub body: LayerOutput,
    pub clothing: LayerOutput,
}

/// One layer's supervision.
#[derive(Clone, Debug)]
pub struct LayerTargets {
    /// `[B, V, 3]` target vertices (mm), posed when the loss is given transforms, else unposed.
    pub vertices: Tensor<3>,
    /// `[B, 3, S, S]` texture unwrapped from the sample's camera.
    pub texture: Tensor<4>,
    /// `[B, 1, S, S]` that camera's visibility (1 visible, 0 not).
    pub visible: Tensor<4>,
}

#[derive(Clone, Debug)]
pub struct AvatarLoss {
    pub body: LossTerms,
    pub clothing: LossTerms,
    /// Eq. (1) + Eq. (2).
    pub total: Tensor<1>,
}

impl TwoLayerAvatarConfig {
    pub fn num_params(&self) -> usize {
        self.body_encoder.as_ref().map_or(0, |e| e.num_params())
            + self.clothing_encoder.num_params()
            + self.decoder.num_params()
            + self.body_shadow.num_params()
            + self.clothing_shadow.num_params()
    }

    pub fn init(&self, masks: &ConditioningMasks, device: &Device) -> Result<TwoLayerAvatar, GroupError> {
        Ok(TwoLayerAvatar {
            body_encoder: self.body_encoder.as_ref().map(|e| e.init(device)),
            clothing_encoder: self.clothing_encoder.init(device),
            decoder: self.decoder.init(masks, device)?,
            body_shadow: self.body_shadow.init(device),
            clothing_shadow: self.clothing_shadow.init(device),
            body_noise_std: self.body_noise_std,
            clothing_noise_std: self.clothing_noise_std,
        })
    }
}

fn finish(decoded: DecoderOutput, shadow: Tensor<4>, code: Option<LatentCode>) -> LayerOutput {
    let final_texture = (decoded.texture.clone() + decoded.residual.clone()) * shadow.clone();
    LayerOutput { decoded, shadow, final_texture, code }
}

impl TwoLayerAvatar {
    pub fn forward(&self, input: AvatarInput, noise: Option<LatentNoise>) -> AvatarOutput {
        let noise = noise.unwrap_or_default();
        let AvatarInput { pose, face, body, clothing } = input;
        let body_code = self.body_encoder.as_ref().map(|e| e.forward(body.geometry.clone(), body.texture.clone()));
        let body_z = body_code.as_ref().map(|c| sample(c, noise.body.clone(), self.body_noise_std));
        let clothing_code = self.clothing_encoder.forward(clothing.geometry.clone(), clothing.texture.clone());
        let clothing_z = sample(&clothing_code, noise.clothing.clone(), self.clothing_noise_std);
        let out = self.decoder.forward(pose, face, body_z, clothing_z, body.rays, clothing.rays);
        AvatarOutput {
            body: finish(out.body, self.body_shadow.forward(body.ao), body_code),
            clothing: finish(out.clothing, self.clothing_shadow.forward(clothing.ao), Some(clothing_code)),
        }
    }

    /// Eq. (1) + Eq. (2). With `transforms` (`[B, J, 3, 4]`) the vertices are compared posed,
    /// without them unposed.
    pub fn loss(
        &self,
        output: &AvatarOutput,
        geometry: [&LayerGeometry; 2],
        transforms: Option<Tensor<4>>,
        targets: [&LayerTargets; 2],
        weights: &LossConfig,
    ) -> AvatarLoss {
        let layer = |out: &LayerOutput, geo: &LayerGeometry, t: &LayerTargets| {
            let vertices = match &transforms {
                Some(tr) => geo.posed(out.decoded.geometry.clone(), tr.clone()),
                None => geo.unposed(out.decoded.geometry.clone()),
            };
            layer_loss(
                weights,
                &geo.laplacian,
                vertices,
                t.vertices.clone(),
                out.final_texture.clone(),
                t.texture.clone(),
                t.visible.clone(),
                out.code.as_ref(),
            )
        };
        let body = layer(&output.body, geometry[0], targets[0]);
        let clothing = layer(&output.clothing, geometry[1], targets[1]);
        let total = body.total.clone() + clothing.total.clone();
        AvatarLoss { body, clothing, total }
    }
}

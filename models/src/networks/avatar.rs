//! The whole two-layer avatar of seed Fig. 4 as one module, for training both networks together
//! (seed §2.1): the clothing encoder (and the body encoder when the body uses a latent), the
//! [`TwoLayerDecoder`] (grouped trunks), and one [`ShadowUNet`] per layer. Per layer the final
//! view-dependent texture is `denorm(view-independent + residual) × shadow` (seed §2.2.1
//! "Texture"): the decoders predict textures z-scored per channel with the dataset's statistics
//! ([`TextureNormalisation`]); as in the lineage, they are de-normalised *before* the shadow
//! multiplies them (a shadow applied to z-scores pulls colours toward the mean). The z-scoring
//! is for the loss only ([`LayerOutput::normalised_texture`]).
//! [`TwoLayerAvatar::loss`] is Eq. (1) for the body plus Eq. (2) for the clothing.

use crate::decoder_trunk::{DecoderOutput, TrunkFeatures};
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

/// Configuration of a [`TwoLayerAvatar`].
#[derive(Config, Debug, PartialEq)]
pub struct TwoLayerAvatarConfig {
    /// `Some` iff the body decoder takes a latent.
    pub body_encoder: Option<EncoderConfig>,
    /// The clothing encoder.
    pub clothing_encoder: EncoderConfig,
    /// Both decoders.
    pub decoder: TwoLayerDecoderConfig,
    /// The body's shadow U-Net.
    pub body_shadow: ShadowUNetConfig,
    /// The clothing's shadow U-Net.
    pub clothing_shadow: ShadowUNetConfig,
    /// Noise scale when the body latent is sampled.
    #[config(default = 1.0)]
    pub body_noise_std: f64,
    /// Noise scale when the clothing latent is sampled.
    #[config(default = 1.0)]
    pub clothing_noise_std: f64,
}

/// The whole two-layer avatar (seed Fig. 4): encoders, both decoders, one shadow U-Net per layer.
#[derive(Module, Debug)]
pub struct TwoLayerAvatar {
    /// The body encoder, present iff the body decoder takes a latent.
    pub body_encoder: Option<Encoder>,
    /// The clothing encoder.
    pub clothing_encoder: Encoder,
    /// Both decoders (grouped trunks when configured).
    pub decoder: TwoLayerDecoder,
    /// The body's shadow U-Net.
    pub body_shadow: ShadowUNet,
    /// The clothing's shadow U-Net.
    pub clothing_shadow: ShadowUNet,
    /// Noise scale when the body latent is sampled.
    pub body_noise_std: f64,
    /// Noise scale when the clothing latent is sampled.
    pub clothing_noise_std: f64,
    /// The dataset's texture statistics per layer (constants; identity until
    /// [`TwoLayerAvatar::with_texture_statistics`]).
    pub body_texture: TextureNormalisation,
    /// The clothing layer's texture statistics.
    pub clothing_texture: TextureNormalisation,
}

/// Per-channel texture statistics (the dataset's, 0–255 units): `normalised = (x − mean) / std`.
#[derive(Module, Copy, Debug, PartialEq)]
pub struct TextureNormalisation {
    /// Per-channel mean (0–255 units).
    pub mean: [f32; 3],
    /// Per-channel standard deviation (0–255 units).
    pub std: [f32; 3],
}

impl TextureNormalisation {
    /// No normalisation: mean 0, standard deviation 1.
    pub const IDENTITY: TextureNormalisation = TextureNormalisation { mean: [0.0; 3], std: [1.0; 3] };

    /// From a dataset's statistics; the standard deviation floored at 1e-3 as the batcher does.
    pub fn new(mean: [f32; 3], std: [f32; 3]) -> TextureNormalisation {
        TextureNormalisation { mean, std: std.map(|s| s.max(1e-3)) }
    }

    fn channels(v: [f32; 3], device: &Device) -> Tensor<4> {
        Tensor::<1>::from_floats(v, device).reshape([1, 3, 1, 1])
    }

    /// `x · std + mean` of a `[B, 3, S, S]` map.
    pub fn denormalise(&self, x: Tensor<4>) -> Tensor<4> {
        let d = x.device();
        x * Self::channels(self.std, &d) + Self::channels(self.mean, &d)
    }

    /// `(x − mean) / std` of a `[B, 3, S, S]` map.
    pub fn normalise(&self, x: Tensor<4>) -> Tensor<4> {
        let d = x.device();
        (x - Self::channels(self.mean, &d)) / Self::channels(self.std, &d)
    }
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

/// The avatar's inputs for a batch of `B` samples.
#[derive(Clone, Debug)]
pub struct AvatarInput {
    /// `[B, P]` local joint rotations.
    pub pose: Tensor<2>,
    /// `[B, F]` face keypoints.
    pub face: Tensor<2>,
    /// The body layer's maps.
    pub body: LayerInput,
    /// The clothing layer's maps.
    pub clothing: LayerInput,
}

/// ε for the reparameterisation (training); `None` fields or no noise at all decode `z = μ`.
#[derive(Clone, Debug, Default)]
pub struct LatentNoise {
    /// ε of the body latent, `[B, C, s, s]`.
    pub body: Option<Tensor<4>>,
    /// ε of the clothing latent, `[B, C, s, s]`.
    pub clothing: Option<Tensor<4>>,
}

/// One layer's outputs.
#[derive(Clone, Debug)]
pub struct LayerOutput {
    /// The decoder's geometry, texture and residual maps.
    pub decoded: DecoderOutput,
    /// `[B, 1, S, S]` in (0, 1).
    pub shadow: Tensor<4>,
    /// `denorm(texture + residual) × shadow`, `[B, 3, S, S]`, in the dataset's texture units
    /// (0–255).
    pub final_texture: Tensor<4>,
    /// The encoder's μ and log σ² (none when decoded from a given latent or without an encoder).
    pub code: Option<LatentCode>,
    /// The texture statistics the decoded textures were de-normalised with.
    pub normalisation: TextureNormalisation,
}

impl LayerOutput {
    /// The final texture z-scored like the dataset's targets (what the texture loss compares).
    pub fn normalised_texture(&self) -> Tensor<4> {
        self.normalisation.normalise(self.final_texture.clone())
    }
}

/// The avatar's outputs, one per layer.
#[derive(Clone, Debug)]
pub struct AvatarOutput {
    /// The body layer's outputs.
    pub body: LayerOutput,
    /// The clothing layer's outputs.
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

/// The loss terms of both layers and their sum.
#[derive(Clone, Debug)]
pub struct AvatarLoss {
    /// Eq. (1), the body's terms.
    pub body: LossTerms,
    /// Eq. (2), the clothing's terms.
    pub clothing: LossTerms,
    /// Eq. (1) + Eq. (2).
    pub total: Tensor<1>,
}

impl TwoLayerAvatarConfig {
    /// Trainable parameters of all its networks.
    pub fn num_params(&self) -> usize {
        self.body_encoder.as_ref().map_or(0, |e| e.num_params())
            + self.clothing_encoder.num_params()
            + self.decoder.num_params()
            + self.body_shadow.num_params()
            + self.clothing_shadow.num_params()
    }

    /// A freshly initialised avatar with the body conditioning's `masks` (identity statistics).
    pub fn init(&self, masks: &ConditioningMasks, device: &Device) -> Result<TwoLayerAvatar, GroupError> {
        Ok(TwoLayerAvatar {
            body_encoder: self.body_encoder.as_ref().map(|e| e.init(device)),
            clothing_encoder: self.clothing_encoder.init(device),
            decoder: self.decoder.init(masks, device)?,
            body_shadow: self.body_shadow.init(device),
            clothing_shadow: self.clothing_shadow.init(device),
            body_noise_std: self.body_noise_std,
            clothing_noise_std: self.clothing_noise_std,
            body_texture: TextureNormalisation::IDENTITY,
            clothing_texture: TextureNormalisation::IDENTITY,
        })
    }
}

/// A layer's output from its decoded maps: the final texture `denorm(texture + residual) × shadow`
/// (the chain's last step; `twolayer render`'s forced row drives it with a dataset's targets).
pub fn finish(
    decoded: DecoderOutput,
    shadow: Tensor<4>,
    code: Option<LatentCode>,
    normalisation: TextureNormalisation,
) -> LayerOutput {
    let final_texture = normalisation.denormalise(decoded.texture.clone() + decoded.residual.clone()) * shadow.clone();
    LayerOutput { decoded, shadow, final_texture, code, normalisation }
}

impl TwoLayerAvatar {
    /// Sets the dataset's per-layer texture statistics (body, clothing).
    pub fn with_texture_statistics(mut self, statistics: [TextureNormalisation; 2]) -> Self {
        [self.body_texture, self.clothing_texture] = statistics;
        self
    }

    /// Encodes, samples the latents with `noise` (`None`: `z = μ`), then decodes both layers.
    pub fn forward(&self, input: AvatarInput, noise: Option<LatentNoise>) -> AvatarOutput {
        let noise = noise.unwrap_or_default();
        let AvatarInput { pose, face, body, clothing } = input;
        let body_code = self.body_encoder.as_ref().map(|e| e.forward(body.geometry.clone(), body.texture.clone()));
        let body_z = body_code.as_ref().map(|c| sample(c, noise.body.clone(), self.body_noise_std));
        let clothing_code = self.clothing_encoder.forward(clothing.geometry.clone(), clothing.texture.clone());
        let clothing_z = sample(&clothing_code, noise.clothing.clone(), self.clothing_noise_std);
        let mut out = self.decode(pose, face, body_z, clothing_z, [body.rays, clothing.rays], [body.ao, clothing.ao]);
        out.body.code = body_code;
        out.clothing.code = Some(clothing_code);
        out
    }

    /// The decoders and shadows alone, from given latents (the clothing's from a temporal CNN,
    /// or an encoder's μ): `rays` and `ao` per layer (body, clothing). No latent codes in the
    /// output.
    pub fn decode(
        &self,
        pose: Tensor<2>,
        face: Tensor<2>,
        body_latent: Option<Tensor<4>>,
        clothing_latent: Tensor<4>,
        rays: [Tensor<4>; 2],
        ao: [Tensor<4>; 2],
    ) -> AvatarOutput {
        self.decode_features(self.decoder.view_independent(pose, face, body_latent, clothing_latent), rays, ao)
    }

    /// [`decode`](Self::decode) from the decoders' view-independent features (a frame's,
    /// [`TrunkFeatures::repeat`]ed for its views): the view-dependent part and the shadows.
    pub fn decode_features(
        &self,
        features: Vec<TrunkFeatures>,
        rays: [Tensor<4>; 2],
        ao: [Tensor<4>; 2],
    ) -> AvatarOutput {
        let [body_rays, clothing_rays] = rays;
        let [body_ao, clothing_ao] = ao;
        let out = self.decoder.with_views(features, body_rays, clothing_rays);
        AvatarOutput {
            body: finish(out.body, self.body_shadow.forward(body_ao), None, self.body_texture),
            clothing: finish(out.clothing, self.clothing_shadow.forward(clothing_ao), None, self.clothing_texture),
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
        let body = output_loss(weights, &output.body, geometry[0], transforms.clone(), targets[0]);
        let clothing = output_loss(weights, &output.clothing, geometry[1], transforms, targets[1]);
        let total = body.total.clone() + clothing.total.clone();
        AvatarLoss { body, clothing, total }
    }
}

/// One layer's Eq. (1) or (2) (with its latent code): vertices compared posed with `transforms`,
/// unposed without.
pub(crate) fn output_loss(
    weights: &LossConfig,
    out: &LayerOutput,
    geo: &LayerGeometry,
    transforms: Option<Tensor<4>>,
    t: &LayerTargets,
) -> LossTerms {
    let vertices = match transforms {
        Some(tr) => geo.posed(out.decoded.geometry.clone(), tr),
        None => geo.unposed(out.decoded.geometry.clone()),
    };
    layer_loss(
        weights,
        &geo.laplacian,
        vertices,
        t.vertices.clone(),
        out.normalised_texture(),
        t.texture.clone(),
        t.visible.clone(),
        out.code.as_ref(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn the_shadow_darkens_the_denormalised_texture() {
        // A decoded texture at the dataset's mean colour (z-score 0) under a 50 % shadow must come
        // out at half the mean colour; a shadow applied to z-scores would leave it at the mean.
        let device = Device::flex();
        let zeros = Tensor::<4>::zeros([1, 3, 2, 2], &device);
        let decoded = DecoderOutput { geometry: zeros.clone(), texture: zeros.clone(), residual: zeros };
        let shadow = Tensor::<4>::full([1, 1, 2, 2], 0.5, &device);
        let norm = TextureNormalisation::new([100.0, 120.0, 140.0], [50.0, 40.0, 0.0]);
        let out = finish(decoded, shadow, None, norm);
        let v: Vec<f32> = out.final_texture.clone().into_data().try_into_vec().unwrap();
        for (k, want) in [50.0, 60.0, 70.0].into_iter().enumerate() {
            assert!(v[k * 4..k * 4 + 4].iter().all(|&x| (x - want).abs() < 1e-4), "channel {k}: {v:?}");
        }
        let n: Vec<f32> = out.normalised_texture().into_data().try_into_vec().unwrap();
        assert!((n[0] + 1.0).abs() < 1e-6 && (n[4] + 1.5).abs() < 1e-6, "{n:?}");
        // A zero standard deviation is floored as the batcher floors it.
        assert!((n[8] + 70.0 / 1e-3).abs() < 1.0, "{}", n[8]);
    }
}

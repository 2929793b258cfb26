//! The two decoders together in group convolution (seed §2.1: the body and clothing networks are
//! "implemented together in group convolution for computation efficiency").
//!
//! The parts that differ in input conditioning cannot share convolutions and run separately: the
//! body's pose/face/latent conditioning and the clothing's latent up-sampling, each with its
//! input ConvBlock at the grid. Everything after that — the trunk's ConvUpBlocks, the three heads,
//! the view conditioning and the whole view-dependent branch — runs as `groups = 2` convolutions
//! over the channel-concatenated features `[body | clothing]` (per-group weight norms make a
//! grouped layer exactly two independent layers). This needs both decoders to have the same trunk
//! architecture (UV size, widths, view branch, output scales); [`TwoLayerDecoder::from_decoders`]
//! checks it. With `grouped = false` the same module keeps two separate trunks (the benchmark's
//! baseline, and the fallback for layers of different architectures).

use crate::body_decoder::{BodyConditioning, BodyDecoder, BodyDecoderConfig};
use crate::clothing_decoder::{ClothingConditioning, ClothingDecoder, ClothingDecoderConfig};
use crate::decoder_trunk::{DecoderOutput, DecoderTrunk, TrunkFeatures};
use crate::error::GroupError;
use crate::masks::ConditioningMasks;
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`TwoLayerDecoder`].
#[derive(Config, Debug, PartialEq)]
pub struct TwoLayerDecoderConfig {
    /// The body decoder.
    pub body: BodyDecoderConfig,
    /// The clothing decoder.
    pub clothing: ClothingDecoderConfig,
    /// Run the two trunks as one grouped trunk (`groups = 2`).
    #[config(default = true)]
    pub grouped: bool,
}

/// Both decoders: separate conditioning parts, trunks grouped or separate.
#[derive(Module, Debug)]
pub struct TwoLayerDecoder {
    /// The body's pose, face and latent conditioning.
    pub body: BodyConditioning,
    /// The clothing's latent conditioning.
    pub clothing: ClothingConditioning,
    /// One grouped trunk (`groups = 2`, body first) or two separate ones `[body, clothing]`.
    pub trunks: Vec<DecoderTrunk>,
}

/// Both layers' decoded maps.
#[derive(Clone, Debug)]
pub struct TwoLayerOutput {
    /// The body's maps.
    pub body: DecoderOutput,
    /// The clothing's maps.
    pub clothing: DecoderOutput,
}

impl TwoLayerDecoderConfig {
    /// Trainable parameters of both decoders.
    pub fn num_params(&self) -> usize {
        self.body.num_params() + self.clothing.num_params()
    }

    /// Initialises the two decoders (as [`BodyDecoderConfig::init`] and
    /// [`ClothingDecoderConfig::init`] would) and groups them. Errors when `grouped` and the
    /// architectures differ.
    pub fn init(&self, masks: &ConditioningMasks, device: &Device) -> Result<TwoLayerDecoder, GroupError> {
        TwoLayerDecoder::from_decoders(self.body.init(masks, device), self.clothing.init(device), self.grouped)
    }
}

fn split_channels(x: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
    let c = x.dims()[1] / 2;
    (x.clone().narrow(1, 0, c), x.narrow(1, c, c))
}

impl TwoLayerDecoder {
    /// Builds the module from two separate decoders, copying their trunk weights into the grouped
    /// layout when `grouped` (outputs are then equal to the separate decoders' up to float
    /// summation order).
    pub fn from_decoders(
        body: BodyDecoder,
        clothing: ClothingDecoder,
        grouped: bool,
    ) -> Result<TwoLayerDecoder, GroupError> {
        let trunks = if grouped {
            if body.trunk.groups != 1 || clothing.trunk.groups != 1 {
                return Err(GroupError("the decoders are already grouped".into()));
            }
            vec![DecoderTrunk::concat(&[&body.trunk, &clothing.trunk])?]
        } else {
            vec![body.trunk, clothing.trunk]
        };
        Ok(TwoLayerDecoder { body: body.conditioning, clothing: clothing.conditioning, trunks })
    }

    /// Whether the trunks run as one grouped trunk.
    pub fn is_grouped(&self) -> bool {
        self.trunks.len() == 1
    }

    /// Back to two separate decoders (weights copied out of the grouped layout).
    pub fn into_decoders(self) -> (BodyDecoder, ClothingDecoder) {
        let mut trunks = if self.trunks.len() == 1 { self.trunks[0].split(2) } else { self.trunks };
        let clothing_trunk = trunks.pop().unwrap();
        let body_trunk = trunks.pop().unwrap();
        (
            BodyDecoder { conditioning: self.body, trunk: body_trunk },
            ClothingDecoder { conditioning: self.clothing, trunk: clothing_trunk },
        )
    }

    /// `pose: [B, P]`, `face: [B, F]`, `body_latent: [B, C, s, s]` (iff the body uses one),
    /// `clothing_latent: [B, C, s, s]`, `*_rays: [B, 3, S, S]`.
    pub fn forward(
        &self,
        pose: Tensor<2>,
        face: Tensor<2>,
        body_latent: Option<Tensor<4>>,
        clothing_latent: Tensor<4>,
        body_rays: Tensor<4>,
        clothing_rays: Tensor<4>,
    ) -> TwoLayerOutput {
        let features = self.view_independent(pose, face, body_latent, clothing_latent);
        self.with_views(features, body_rays, clothing_rays)
    }

    /// The view-independent part of both decoders, one [`TrunkFeatures`] per trunk (the grouped
    /// one, or body and clothing): what a frame needs once however many views see it.
    pub fn view_independent(
        &self,
        pose: Tensor<2>,
        face: Tensor<2>,
        body_latent: Option<Tensor<4>>,
        clothing_latent: Tensor<4>,
    ) -> Vec<TrunkFeatures> {
        let xb = self.body.forward(pose, face, body_latent);
        let xc = self.clothing.forward(clothing_latent);
        match self.trunks.as_slice() {
            [trunk] => vec![trunk.view_independent(Tensor::cat(vec![xb, xc], 1))],
            trunks => vec![trunks[0].view_independent(xb), trunks[1].view_independent(xc)],
        }
    }

    /// Both layers' geometry (mm) from [`view_independent`](Self::view_independent)'s features.
    pub fn geometry(features: &[TrunkFeatures]) -> [Tensor<4>; 2] {
        match features {
            [f] => split_channels(f.geometry.clone()).into(),
            fs => [fs[0].geometry.clone(), fs[1].geometry.clone()],
        }
    }

    /// The decoders' outputs from the view-independent features and each layer's view rays.
    pub fn with_views(
        &self,
        features: Vec<TrunkFeatures>,
        body_rays: Tensor<4>,
        clothing_rays: Tensor<4>,
    ) -> TwoLayerOutput {
        let mut features = features.into_iter();
        if let [trunk] = self.trunks.as_slice() {
            let f = features.next().expect("the grouped trunk's features");
            let residual = trunk.residual(f.at_view, Tensor::cat(vec![body_rays, clothing_rays], 1));
            let (gb, gc) = split_channels(f.geometry);
            let (tb, tc) = split_channels(f.texture);
            let (rb, rc) = split_channels(residual);
            TwoLayerOutput {
                body: DecoderOutput { geometry: gb, texture: tb, residual: rb },
                clothing: DecoderOutput { geometry: gc, texture: tc, residual: rc },
            }
        } else {
            let mut layer = |trunk: &DecoderTrunk, rays: Tensor<4>| {
                let f = features.next().expect("one trunk's features per layer");
                DecoderOutput { residual: trunk.residual(f.at_view, rays), geometry: f.geometry, texture: f.texture }
            };
            TwoLayerOutput { body: layer(&self.trunks[0], body_rays), clothing: layer(&self.trunks[1], clothing_rays) }
        }
    }
}

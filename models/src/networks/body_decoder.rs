//! BodyDecoder (seed §2.2.1, Fig. 3–4, body branch): driven by the pose vector, the face keypoint
//! vector and the view; optionally by a latent code (config switch `use_latent`; the paper's
//! body loss, Eq. (1), has no KL term, so the paper config drives the body by pose, face and view
//! only). Conditioning: pose and face each through [`MaskedConditioning`], the latent (if any)
//! bilinearly up-sampled from its `s × s` grid to `G × G`, concatenated and passed through a 3×3
//! [`ConvBlock`] to the trunk's first width; then the shared [`DecoderTrunk`].

use crate::conditioning::{MaskedConditioning, MaskedConditioningConfig};
use crate::conv_block::{ConvBlock, ConvBlockConfig};
use crate::decoder_trunk::{DecoderOutput, DecoderTrunk, DecoderTrunkConfig};
use crate::masks::ConditioningMasks;
use crate::resize::bilinear;
use crate::rng::derive_seed;
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`BodyDecoder`].
#[derive(Config, Debug, PartialEq)]
pub struct BodyDecoderConfig {
    /// Pose vector length `P`.
    pub pose_dim: usize,
    /// Face keypoint vector length `F`.
    pub face_dim: usize,
    /// Channels per texel of the pose encoding.
    pub pose_channels: usize,
    /// Channels per texel of the face encoding.
    pub face_channels: usize,
    /// Latent channels (0: no latent input).
    #[config(default = 0)]
    pub latent_channels: usize,
    /// The shared decoder trunk.
    pub trunk: DecoderTrunkConfig,
    /// Seed of the Glorot initialisation; each conditioning part derives its own from it.
    #[config(default = 0)]
    pub seed: u64,
}

/// The body's conditioning features at the grid: pose, face and optional latent.
#[derive(Module, Debug)]
pub struct BodyConditioning {
    /// Masked pose conditioning.
    pub pose: MaskedConditioning,
    /// Masked face-keypoint conditioning.
    pub face: MaskedConditioning,
    /// 3×3 ConvBlock from the concatenated conditioning to the trunk's first width at `G`.
    pub input: ConvBlock,
    /// Latent channels (0: no latent input).
    pub latent_channels: usize,
    /// Conditioning grid size `G`.
    pub grid: usize,
}

/// Body decoder: pose, face keypoints, optional latent and view → the body's UV maps.
#[derive(Module, Debug)]
pub struct BodyDecoder {
    /// Pose, face and latent conditioning at the grid.
    pub conditioning: BodyConditioning,
    /// The shared decoder trunk.
    pub trunk: DecoderTrunk,
}

impl BodyDecoderConfig {
    fn parts(&self) -> (MaskedConditioningConfig, MaskedConditioningConfig, ConvBlockConfig) {
        let g = self.trunk.grid_size;
        let cond = self.pose_channels + self.face_channels + self.latent_channels;
        (
            MaskedConditioningConfig::new(self.pose_dim, self.pose_channels, g).with_seed(derive_seed(self.seed, 0)),
            MaskedConditioningConfig::new(self.face_dim, self.face_channels, g).with_seed(derive_seed(self.seed, 1)),
            ConvBlockConfig::new(cond, self.trunk.channels[0], g).with_seed(derive_seed(self.seed, 2)),
        )
    }

    /// Parameters of the conditioning part (masks are constants, not parameters).
    pub fn conditioning_params(&self) -> usize {
        let (p, f, i) = self.parts();
        p.num_params() + f.num_params() + i.num_params()
    }

    /// Trainable parameters of the conditioning and the trunk.
    pub fn num_params(&self) -> usize {
        self.conditioning_params() + self.trunk.num_params()
    }

    /// The conditioning part alone, with the pose and face `masks`.
    pub fn init_conditioning(&self, masks: &ConditioningMasks, device: &Device) -> BodyConditioning {
        let g = self.trunk.grid_size;
        assert_eq!(
            (masks.grid, masks.pose_dim, masks.face_dim),
            (g, self.pose_dim, self.face_dim),
            "BodyDecoder: masks are for grid {}, pose {}, face {}",
            masks.grid,
            masks.pose_dim,
            masks.face_dim
        );
        let (p, f, i) = self.parts();
        BodyConditioning {
            pose: p.init(&masks.pose, device),
            face: f.init(&masks.face, device),
            input: i.init(device),
            latent_channels: self.latent_channels,
            grid: g,
        }
    }

    /// The masks come from [`ConditioningMasks::from_skinning`] (rebuilt at every init).
    pub fn init(&self, masks: &ConditioningMasks, device: &Device) -> BodyDecoder {
        BodyDecoder { conditioning: self.init_conditioning(masks, device), trunk: self.trunk.init(device) }
    }
}

impl BodyConditioning {
    /// `pose: [B, P]`, `face: [B, F]`, `latent: [B, C, s, s]` (required iff `latent_channels > 0`)
    /// → `[B, c₀, G, G]`.
    pub fn forward(&self, pose: Tensor<2>, face: Tensor<2>, latent: Option<Tensor<4>>) -> Tensor<4> {
        let mut parts = vec![self.pose.forward(pose), self.face.forward(face)];
        match (latent, self.latent_channels) {
            (Some(z), c) if c > 0 => parts.push(bilinear(z, self.grid)),
            (None, 0) => {}
            (z, c) => panic!("BodyDecoder: latent given: {}, latent channels: {c}", z.is_some()),
        }
        self.input.forward(Tensor::cat(parts, 1))
    }
}

impl BodyDecoder {
    /// `pose: [B, P]`, `face: [B, F]`, `latent: [B, C, s, s]` or `None`, `rays: [B, 3, S, S]`.
    pub fn forward(
        &self,
        pose: Tensor<2>,
        face: Tensor<2>,
        latent: Option<Tensor<4>>,
        rays: Tensor<4>,
    ) -> DecoderOutput {
        self.trunk.forward(self.conditioning.forward(pose, face, latent), rays)
    }
}

//! Input conditioning of the decoders (seed §2.2.1 "Input conditioning").
//!
//! * [`MaskedConditioning`]: a vector `[B, P]` tiled over the `G × G` grid, multiplied by a
//!   per-parameter binary UV mask ([`ConditioningMasks`](crate::masks::ConditioningMasks), a
//!   constant tensor rebuilt at init, not saved in records), then a 1×1 [`ConvBlock`] compressing
//!   `P` channels to a few per texel (the lineage's pose encoder). Used for pose and face.
//! * [`ViewConditioning`]: the per-texel ray direction map, area-resized to the resolution where
//!   it enters the view-dependent branch, through a 1×1 weight-normalised conv (a fully connected
//!   layer per texel) to 64 channels and LeakyReLU(0.2).

use crate::conv_block::{ConvBlock, ConvBlockConfig};
use crate::init::LRELU_GAIN;
use crate::resize::resize;
use crate::wn_conv2d::{WnConv2d, WnConv2dConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

/// Configuration of a [`MaskedConditioning`] (pose or face vector through per-parameter UV masks).
#[derive(Config, Debug)]
pub struct MaskedConditioningConfig {
    /// Length `P` of the conditioning vector.
    pub params: usize,
    /// Channels per texel after the 1×1 block.
    pub out_channels: usize,
    /// Grid size `G`.
    pub grid: usize,
    /// Seed of the 1×1 block's Glorot initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// A conditioning vector tiled over the `G × G` grid, masked per parameter, then a 1×1 ConvBlock.
#[derive(Module, Debug)]
pub struct MaskedConditioning {
    /// Constant `[P, G, G]` mask.
    pub mask: Tensor<3>,
    /// The 1×1 block compressing `P` masked channels to `out_channels` per texel.
    pub block: ConvBlock,
}

impl MaskedConditioningConfig {
    fn block(&self) -> ConvBlockConfig {
        ConvBlockConfig::new(self.params, self.out_channels, self.grid).with_kernel_size(1).with_seed(self.seed)
    }

    /// Trainable parameters of the block (the mask is a constant, not counted).
    pub fn num_params(&self) -> usize {
        self.block().num_params()
    }

    /// `mask`: `P · G · G` values, row-major `[P, G, G]`.
    pub fn init(&self, mask: &[f32], device: &Device) -> MaskedConditioning {
        let (p, g) = (self.params, self.grid);
        assert_eq!(mask.len(), p * g * g, "MaskedConditioning: mask of {} values for [{p}, {g}, {g}]", mask.len());
        MaskedConditioning {
            mask: Tensor::from_data(TensorData::new(mask.to_vec(), [p, g, g]), device),
            block: self.block().init(device),
        }
    }
}

impl MaskedConditioning {
    /// `[B, P] → [B, out, G, G]`: tile, mask, 1×1 ConvBlock.
    pub fn forward(&self, v: Tensor<2>) -> Tensor<4> {
        let [b, p] = v.dims();
        let tiled = v.reshape([b, p, 1, 1]) * self.mask.clone().unsqueeze_dim(0);
        self.block.forward(tiled)
    }
}

/// Configuration of a [`ViewConditioning`] (ray direction map → view features).
#[derive(Config, Debug)]
pub struct ViewConditioningConfig {
    /// Resolution where the view enters the view-dependent branch.
    pub size: usize,
    /// Output channels per group (the paper's 64 view features).
    #[config(default = 64)]
    pub features: usize,
    /// Independent conditionings side by side (one per layer in the two-layer group convolution).
    #[config(default = 1)]
    pub groups: usize,
    /// Seed of the 1×1 convolution's Glorot initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// The view ray direction map, area-resized to `size`, through a 1×1 conv and LeakyReLU(0.2).
#[derive(Module, Debug)]
pub struct ViewConditioning {
    /// The 1×1 convolution `3·groups → features·groups` at `size`, followed by LeakyReLU.
    pub fc: WnConv2d,
    /// Resolution the ray map is resized to before the convolution.
    pub size: usize,
}

impl ViewConditioningConfig {
    fn fc(&self) -> WnConv2dConfig {
        let g = self.groups;
        WnConv2dConfig::new([3 * g, self.features * g], 1, self.size)
            .with_groups(g)
            .with_gain(LRELU_GAIN)
            .with_seed(self.seed)
    }

    /// Trainable parameters of the 1×1 convolution.
    pub fn num_params(&self) -> usize {
        self.fc().num_params()
    }

    /// A freshly initialised conditioning.
    pub fn init(&self, device: &Device) -> ViewConditioning {
        ViewConditioning { fc: self.fc().init(device), size: self.size }
    }
}

impl ViewConditioning {
    /// `[B, 3·groups, S, S] → [B, features·groups, size, size]`.
    pub fn forward(&self, rays: Tensor<4>) -> Tensor<4> {
        self.fc.forward_lrelu(resize(rays, self.size))
    }

    /// Several conditionings side by side as one grouped conditioning (see [`WnConv2d::concat`]).
    pub fn concat(parts: &[&ViewConditioning]) -> ViewConditioning {
        ViewConditioning { fc: WnConv2d::concat(&parts.iter().map(|v| &v.fc).collect::<Vec<_>>()), size: parts[0].size }
    }

    /// Inverse of [`concat`](Self::concat): `n` conditionings of `groups / n` groups each.
    pub fn split(&self, n: usize) -> Vec<ViewConditioning> {
        self.fc.split(n).into_iter().map(|fc| ViewConditioning { fc, size: self.size }).collect()
    }
}

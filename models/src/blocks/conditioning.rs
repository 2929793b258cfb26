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

#[derive(Config, Debug)]
pub struct MaskedConditioningConfig {
    /// Length `P` of the conditioning vector.
    pub params: usize,
    /// Channels per texel after the 1×1 block.
    pub out_channels: usize,
    /// Grid size `G`.
    pub grid: usize,
    #[config(default = 0)]
    pub seed: u64,
}

#[derive(Module, Debug)]
pub struct MaskedConditioning {
    /// Constant `[P, G, G]` mask.
    pub mask: Tensor<3>,
    pub block: ConvBlock,
}

impl MaskedConditioningConfig {
    fn block(&self) -> ConvBlockConfig {
        ConvBlockConfig::new(self.params, self.out_channels, self.grid).with_kernel_size(1).with_seed(self.seed)
    }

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

#[derive(Config, Debug)]
pub struct ViewConditioningConfig {
    /// Resolution where the view enters the view-dependent branch.
    pub size: usize,
    #[config(default = 64)]
    pub features: usize,
    #[config(default = 1)]
    pub groups: usize,
    #[config(default = 0)]
    pub seed: u64,
}

#[derive(Module, Debug)]
pub struct ViewConditioning {
    pub fc: WnConv2d,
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

    pub fn num_params(&self) -> usize {
        self.fc().num_params()
    }

    pub fn init(&self, device: &Device) -> ViewConditioning {
        ViewConditioning { fc: self.fc().init(device), size: self.size }
    }
}

impl ViewConditioning {
    /// `[B, 3·groups, S, S] → [B, features·groups, size, size]`.
    pub fn forward(&self, rays: Tensor<4>) -> Tensor<4> {
        self.fc.forward_lrelu(resize(rays, self.size))
    }

    pub fn concat(parts: &[&ViewConditioning]) -> ViewConditioning {
        ViewConditioning { fc: WnConv2d::concat(&parts.iter().map(|v| &v.fc).collect::<Vec<_>>()), size: parts[0].size }
    }

    pub fn split(&self, n: usize) -> Vec<ViewConditioning> {
        self.fc.split(n).into_iter().map(|fc| ViewConditioning { fc, size: self.size }).collect()
    }
}

//! ConvUpBlock (seed Fig. 2, up-sampling residual block; the lineage's "UpConvBlockDeep"):
//! bilinear ×2 up-sampling (half-pixel, see [`resize`](crate::resize)) to `size`, then the
//! [`ConvBlock`] pattern at `size`; `groups` runs several branches side by side.

use crate::conv_block::{ConvBlock, ConvBlockConfig};
use crate::resize::bilinear;
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`ConvUpBlock`].
#[derive(Config, Debug)]
pub struct ConvUpBlockConfig {
    /// Input channels (total over all groups).
    pub in_channels: usize,
    /// Output channels (total over all groups).
    pub out_channels: usize,
    /// Output size (square); the input is `size / 2`.
    pub size: usize,
    /// Kernel size of the block's `conv_a` and `conv_b` (odd).
    #[config(default = 3)]
    pub kernel_size: usize,
    /// Blocks run side by side as one grouped block.
    #[config(default = 1)]
    pub groups: usize,
    /// Seed of the Glorot initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// Up-sampling residual block: bilinear ×2 up-sampling, then a [`ConvBlock`] at `size`.
#[derive(Module, Debug)]
pub struct ConvUpBlock {
    /// The residual block applied after up-sampling.
    pub block: ConvBlock,
}

impl ConvUpBlockConfig {
    fn block(&self) -> ConvBlockConfig {
        ConvBlockConfig::new(self.in_channels, self.out_channels, self.size)
            .with_kernel_size(self.kernel_size)
            .with_groups(self.groups)
            .with_seed(self.seed)
    }

    /// Trainable parameters of the block.
    pub fn num_params(&self) -> usize {
        self.block().num_params()
    }

    /// A freshly initialised block.
    pub fn init(&self, device: &Device) -> ConvUpBlock {
        ConvUpBlock { block: self.block().init(device) }
    }
}

impl ConvUpBlock {
    /// `[B, in, size/2, size/2] → [B, out, size, size]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let size = 2 * x.dims()[2];
        self.block.forward(bilinear(x, size))
    }

    /// Output channels (total over all groups).
    pub fn out_channels(&self) -> usize {
        self.block.out_channels()
    }

    /// Several blocks side by side as one grouped block (see [`ConvBlock::concat`]).
    pub fn concat(parts: &[&ConvUpBlock]) -> ConvUpBlock {
        ConvUpBlock { block: ConvBlock::concat(&parts.iter().map(|b| &b.block).collect::<Vec<_>>()) }
    }

    /// Inverse of [`concat`](Self::concat): `n` blocks of `groups / n` groups each.
    pub fn split(&self, n: usize) -> Vec<ConvUpBlock> {
        self.block.split(n).into_iter().map(|block| ConvUpBlock { block }).collect()
    }
}

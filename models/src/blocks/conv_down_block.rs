//! ConvDownBlock (seed Fig. 2, down-sampling residual block): `conv_a` 3×3 `in → in` at `size`,
//! `conv_b` 3×3 stride 2 `in → out` at `size / 2`, `skip` 1×1 stride 2 `in → out`;
//! `y = lrelu(conv_b(lrelu(conv_a(x)))) + skip(x)`.

use crate::init::{LINEAR_GAIN, LRELU_GAIN};
use crate::rng::derive_seed;
use crate::wn_conv2d::{WnConv2d, WnConv2dConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`ConvDownBlock`].
#[derive(Config, Debug)]
pub struct ConvDownBlockConfig {
    /// Input channels (total over all groups).
    pub in_channels: usize,
    /// Output channels (total over all groups).
    pub out_channels: usize,
    /// Input size (square, even); the output is `size / 2`.
    pub size: usize,
    /// Kernel size of `conv_a` and `conv_b` (odd).
    #[config(default = 3)]
    pub kernel_size: usize,
    /// Blocks run side by side as one grouped block.
    #[config(default = 1)]
    pub groups: usize,
    /// Seed of the Glorot initialisation (each convolution derives its own from it).
    #[config(default = 0)]
    pub seed: u64,
}

/// Down-sampling residual block `lrelu(conv_b(lrelu(conv_a(x)))) + skip(x)`, halving the size.
#[derive(Module, Debug)]
pub struct ConvDownBlock {
    /// First convolution, `in → in` at `size`, followed by LeakyReLU.
    pub conv_a: WnConv2d,
    /// Second convolution, stride 2, `in → out` at `size / 2`, followed by LeakyReLU.
    pub conv_b: WnConv2d,
    /// 1×1 stride-2 linear skip, `in → out` (gain 1).
    pub skip: WnConv2d,
}

impl ConvDownBlockConfig {
    fn convs(&self) -> [WnConv2dConfig; 3] {
        let (i, o, k, s, g) = (self.in_channels, self.out_channels, self.kernel_size, self.size, self.groups);
        assert!(s % 2 == 0, "ConvDownBlock: size {s} is odd");
        [
            WnConv2dConfig::new([i, i], k, s).with_groups(g).with_gain(LRELU_GAIN).with_seed(derive_seed(self.seed, 0)),
            WnConv2dConfig::new([i, o], k, s / 2)
                .with_stride(2)
                .with_groups(g)
                .with_gain(LRELU_GAIN)
                .with_seed(derive_seed(self.seed, 1)),
            WnConv2dConfig::new([i, o], 1, s / 2)
                .with_stride(2)
                .with_groups(g)
                .with_gain(LINEAR_GAIN)
                .with_seed(derive_seed(self.seed, 2)),
        ]
    }

    /// Trainable parameters of the three convolutions.
    pub fn num_params(&self) -> usize {
        self.convs().iter().map(|c| c.num_params()).sum()
    }

    /// A freshly initialised block.
    pub fn init(&self, device: &Device) -> ConvDownBlock {
        let [a, b, skip] = self.convs();
        ConvDownBlock { conv_a: a.init(device), conv_b: b.init(device), skip: skip.init(device) }
    }
}

impl ConvDownBlock {
    /// `[B, in, size, size] → [B, out, size/2, size/2]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv_b.forward_lrelu(self.conv_a.forward_lrelu(x.clone()));
        y + self.skip.forward(x)
    }
}

//! ConvDownBlock with Conv1d along time (seed §2.2.2): `conv_a` `in → in` at `length`, `conv_b`
//! stride 2 `in → out` at `length / 2`, `skip` 1×1 stride 2; `y = lrelu(conv_b(lrelu(conv_a(x))))
//! + skip(x)`. Untied biases `[C, L]`.

use crate::init::{LINEAR_GAIN, LRELU_GAIN, lrelu};
use crate::rng::derive_seed;
use crate::wn_conv1d::{WnConv1d, WnConv1dConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`ConvDownBlock1d`].
#[derive(Config, Debug)]
pub struct ConvDownBlock1dConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Input length (even); the output is `length / 2`.
    pub length: usize,
    /// Kernel size of `conv_a` and `conv_b` along time (odd).
    #[config(default = 3)]
    pub kernel_size: usize,
    /// Seed of the Glorot initialisation (each convolution derives its own from it).
    #[config(default = 0)]
    pub seed: u64,
}

/// Residual block along time, `lrelu(conv_b(lrelu(conv_a(x)))) + skip(x)`, halving the length.
#[derive(Module, Debug)]
pub struct ConvDownBlock1d {
    /// First convolution, `in → in` at `length`, followed by LeakyReLU.
    pub conv_a: WnConv1d,
    /// Second convolution, stride 2, `in → out` at `length / 2`, followed by LeakyReLU.
    pub conv_b: WnConv1d,
    /// 1×1 stride-2 linear skip, `in → out` (gain 1).
    pub skip: WnConv1d,
}

impl ConvDownBlock1dConfig {
    fn convs(&self) -> [WnConv1dConfig; 3] {
        let (i, o, k, l) = (self.in_channels, self.out_channels, self.kernel_size, self.length);
        assert!(l % 2 == 0, "ConvDownBlock1d: length {l} is odd");
        [
            WnConv1dConfig::new([i, i], k, l).with_gain(LRELU_GAIN).with_seed(derive_seed(self.seed, 0)),
            WnConv1dConfig::new([i, o], k, l / 2)
                .with_stride(2)
                .with_gain(LRELU_GAIN)
                .with_seed(derive_seed(self.seed, 1)),
            WnConv1dConfig::new([i, o], 1, l / 2)
                .with_stride(2)
                .with_gain(LINEAR_GAIN)
                .with_seed(derive_seed(self.seed, 2)),
        ]
    }

    /// Trainable parameters of the three convolutions.
    pub fn num_params(&self) -> usize {
        self.convs().iter().map(|c| c.num_params()).sum()
    }

    /// A freshly initialised block.
    pub fn init(&self, device: &Device) -> ConvDownBlock1d {
        let [a, b, skip] = self.convs();
        ConvDownBlock1d { conv_a: a.init(device), conv_b: b.init(device), skip: skip.init(device) }
    }
}

impl ConvDownBlock1d {
    /// `[B, in, length] → [B, out, length / 2]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = lrelu(self.conv_b.forward(lrelu(self.conv_a.forward(x.clone()))));
        y + self.skip.forward(x)
    }
}

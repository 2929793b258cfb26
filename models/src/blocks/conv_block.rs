//! ConvBlock (seed Fig. 2, same-size residual block):
//! `y = lrelu(conv_b(lrelu(conv_a(x)))) + skip(x)`, `conv_a: in → in`, `conv_b: in → out`
//! (3×3, or 1×1 for per-texel encoders such as the pose conditioning), `skip: in → out` 1×1
//! (gain 1). All weight-normalised with untied biases at `size`; `groups` runs several blocks
//! side by side.

use crate::init::{LINEAR_GAIN, LRELU_GAIN};
use crate::rng::derive_seed;
use crate::wn_conv2d::{WnConv2d, WnConv2dConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`ConvBlock`].
#[derive(Config, Debug)]
pub struct ConvBlockConfig {
    /// Input channels (total over all groups).
    pub in_channels: usize,
    /// Output channels (total over all groups).
    pub out_channels: usize,
    /// Spatial size (square) of input and output.
    pub size: usize,
    /// Kernel size of `conv_a` and `conv_b` (odd; 1 for per-texel blocks).
    #[config(default = 3)]
    pub kernel_size: usize,
    /// Blocks run side by side as one grouped block.
    #[config(default = 1)]
    pub groups: usize,
    /// Seed of the Glorot initialisation (each convolution derives its own from it).
    #[config(default = 0)]
    pub seed: u64,
}

/// Same-size residual block `lrelu(conv_b(lrelu(conv_a(x)))) + skip(x)`.
#[derive(Module, Debug)]
pub struct ConvBlock {
    /// First convolution, `in → in`, followed by LeakyReLU.
    pub conv_a: WnConv2d,
    /// Second convolution, `in → out`, followed by LeakyReLU.
    pub conv_b: WnConv2d,
    /// 1×1 linear skip, `in → out` (gain 1).
    pub skip: WnConv2d,
}

impl ConvBlockConfig {
    fn convs(&self) -> [WnConv2dConfig; 3] {
        let (i, o, k, s, g) = (self.in_channels, self.out_channels, self.kernel_size, self.size, self.groups);
        [
            WnConv2dConfig::new([i, i], k, s).with_groups(g).with_gain(LRELU_GAIN).with_seed(derive_seed(self.seed, 0)),
            WnConv2dConfig::new([i, o], k, s).with_groups(g).with_gain(LRELU_GAIN).with_seed(derive_seed(self.seed, 1)),
            WnConv2dConfig::new([i, o], 1, s)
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
    pub fn init(&self, device: &Device) -> ConvBlock {
        let [a, b, skip] = self.convs();
        ConvBlock { conv_a: a.init(device), conv_b: b.init(device), skip: skip.init(device) }
    }
}

impl ConvBlock {
    /// `[B, in, size, size] → [B, out, size, size]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv_b.forward_lrelu(self.conv_a.forward_lrelu(x.clone()));
        y + self.skip.forward(x)
    }

    /// Output channels (total over all groups).
    pub fn out_channels(&self) -> usize {
        self.conv_b.out_channels()
    }

    /// Several blocks side by side as one grouped block (see [`WnConv2d::concat`]).
    pub fn concat(parts: &[&ConvBlock]) -> ConvBlock {
        let pick = |f: fn(&ConvBlock) -> &WnConv2d| WnConv2d::concat(&parts.iter().map(|b| f(b)).collect::<Vec<_>>());
        ConvBlock { conv_a: pick(|b| &b.conv_a), conv_b: pick(|b| &b.conv_b), skip: pick(|b| &b.skip) }
    }

    /// Inverse of [`concat`](Self::concat): `n` blocks of `groups / n` groups each.
    pub fn split(&self, n: usize) -> Vec<ConvBlock> {
        let (a, b, s) = (self.conv_a.split(n), self.conv_b.split(n), self.skip.split(n));
        a.into_iter().zip(b).zip(s).map(|((conv_a, conv_b), skip)| ConvBlock { conv_a, conv_b, skip }).collect()
    }
}

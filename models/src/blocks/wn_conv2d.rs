//! Weight-normalised 2-D convolution with an untied bias (seed Fig. 2, "Conv2D"; lineage notes):
//! `W = g[c_out] · V / ‖V‖_F`, one Frobenius norm over the weight of each group (the whole
//! tensor when `groups = 1`, as in the lineage), one gain per output channel, `g` initialised to
//! `‖V‖_F` so that `W = V` at init; the bias is a learned `[C_out, H, W]` map added after a
//! bias-free convolution, so the layer is tied to one output size.
//!
//! With `groups > 1` the norm is taken per group: a grouped layer is then exactly `groups`
//! independent layers side by side, which is what the two-layer module's group convolution needs
//! ([`WnConv2d::concat`] / [`WnConv2d::split`]). Padding is `(k − 1) / 2` on every side ("same"
//! for odd kernels; stride 2 halves an even size). Maps are square.
//!
//! # How the convolution is computed
//! On Flex (CPU), with or without autodiff, [`ConvMethod::Auto`] runs the layer — weight norm,
//! convolution, untied bias and the following LeakyReLU ([`WnConv2d::forward_lrelu`]) — as one
//! fused operation with its own backward ([`crate::cpu_conv`]). Other backends (wgpu) use Burn's
//! native `conv2d`. [`ConvMethod::Im2col`] is the same layer composed of Burn ops (`k²` shifted,
//! strided slices of the zero-padded input and one matmul batched over the groups), kept as the
//! reference the fused operation is tested against. Burn's generic conv2d backward computes the
//! weight gradient as a convolution whose kernel is the whole `H × W` output gradient, several
//! times slower than the forward at 64×64 (BENCHMARKS.md). All give the same values up to float
//! summation order (tests bound the difference); a grouped layer and its separate halves take
//! the same path, so they agree to the last bit or nearly.

use crate::init::{LRELU_SLOPE, weight_norm_init};
use crate::param_from;
use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::activation::leaky_relu;
use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::ops::PadMode;
use burn::tensor::{Device, Slice, Tensor, TensorData};
use std::sync::atomic::{AtomicU8, Ordering};

/// Which implementation computes a [`WnConv2d`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvMethod {
    /// Fused on Flex devices, native otherwise (see the module doc).
    Auto,
    /// The fused CPU operation of [`crate::cpu_conv`] (Flex only).
    Fused,
    /// Burn's `conv2d`.
    Native,
    /// Im2col + batched matmul.
    Im2col,
}

/// What [`ConvMethod::Auto`] means on Flex, process-wide: fused (0), Burn's im2col (1) or
/// native (2) — for benchmarks that compare them in one process ([`set_flex_method`]).
static FLEX_METHOD: AtomicU8 = AtomicU8::new(0);

/// Makes [`ConvMethod::Auto`] use `method` on Flex devices from now on (benchmarks).
pub fn set_flex_method(method: ConvMethod) {
    let code = match method {
        ConvMethod::Auto | ConvMethod::Fused => 0,
        ConvMethod::Im2col => 1,
        ConvMethod::Native => 2,
    };
    FLEX_METHOD.store(code, Ordering::Relaxed);
}

/// The method [`ConvMethod::Auto`] picks on `device`.
pub fn auto_method(device: &Device) -> ConvMethod {
    if !crate::cpu_conv::available(device) {
        return ConvMethod::Native;
    }
    match FLEX_METHOD.load(Ordering::Relaxed) {
        0 => ConvMethod::Fused,
        1 => ConvMethod::Im2col,
        _ => ConvMethod::Native,
    }
}

/// Strided slice `start, start + s, …` of `n` elements.
fn strided(start: usize, n: usize, s: usize) -> Slice {
    Slice::new(start as isize, Some((start + s * (n - 1) + 1) as isize), s as isize)
}

/// Convolution of `x: [B, C, H, W]` with `w: [Co, C / groups, k, k]` as im2col + matmul.
pub fn conv2d_im2col(x: Tensor<4>, w: Tensor<4>, stride: usize, padding: usize, groups: usize) -> Tensor<4> {
    let [b, c, h, wd] = x.dims();
    let [co, cig, k, _] = w.dims();
    let (s, p, g) = (stride, padding, groups);
    let (ho, wo) = ((h + 2 * p - k) / s + 1, (wd + 2 * p - k) / s + 1);
    let xp = if p > 0 { x.pad([(p, p), (p, p)], PadMode::Constant(0.0)) } else { x };
    let cols = if k == 1 {
        if s == 1 { xp } else { xp.slice([Slice::from(0..b), Slice::from(0..c), strided(0, ho, s), strided(0, wo, s)]) }
            .reshape([b, g, cig, ho * wo])
    } else {
        let mut taps = Vec::with_capacity(k * k);
        for dy in 0..k {
            for dx in 0..k {
                taps.push(xp.clone().slice([
                    Slice::from(0..b),
                    Slice::from(0..c),
                    strided(dy, ho, s),
                    strided(dx, wo, s),
                ]));
            }
        }
        // [B, C, k², Ho, Wo]: per group the rows are (c_in, dy, dx), the layout of w's rows.
        Tensor::stack::<5>(taps, 2).reshape([b, g, cig * k * k, ho * wo])
    };
    let wm = w.reshape([1, g, co / g, cig * k * k]);
    wm.matmul(cols).reshape([b, co, ho, wo])
}

/// Configuration of a [`WnConv2d`].
#[derive(Config, Debug)]
pub struct WnConv2dConfig {
    /// `[in, out]` channels (totals over all groups).
    pub channels: [usize; 2],
    /// Kernel size (odd, square).
    pub kernel_size: usize,
    /// Output spatial size (square): the untied bias is `[out, size, size]`.
    pub size: usize,
    /// Stride (2 halves an even size).
    #[config(default = 1)]
    pub stride: usize,
    /// Channel groups (the weight norm is taken per group).
    #[config(default = 1)]
    pub groups: usize,
    /// Glorot gain (LeakyReLU gain by default; 1 for heads and skips).
    #[config(default = "crate::init::LRELU_GAIN")]
    pub gain: f64,
    /// Seed of the Glorot initialisation.
    #[config(default = 0)]
    pub seed: u64,
}

/// Weight-normalised 2-D convolution with an untied `[out, size, size]` bias.
#[derive(Module, Debug)]
pub struct WnConv2d {
    /// Direction `V`: `[out, in / groups, k, k]`.
    pub v: Param<Tensor<4>>,
    /// Gain per output channel: `[out]`.
    pub g: Param<Tensor<1>>,
    /// Untied bias `[out, size, size]`.
    pub bias: Param<Tensor<3>>,
    /// Stride.
    pub stride: usize,
    /// Channel groups (one weight norm per group).
    pub groups: usize,
    /// Zero padding `(k − 1) / 2` on every side.
    pub padding: usize,
}

impl WnConv2dConfig {
    /// Parameters: `V`, `g` and the untied bias.
    pub fn num_params(&self) -> usize {
        let [ci, co] = self.channels;
        co * (ci / self.groups) * self.kernel_size * self.kernel_size + co + co * self.size * self.size
    }

    /// A freshly initialised layer (`W = V`, bias zero).
    pub fn init(&self, device: &Device) -> WnConv2d {
        let [ci, co] = self.channels;
        let (g, k) = (self.groups, self.kernel_size);
        let (v, gains) = weight_norm_init("WnConv2d", self.channels, g, k, k * k, self.gain, self.seed);
        WnConv2d {
            v: Param::from_data(TensorData::new(v, [co, ci / g, k, k]), device),
            g: Param::from_data(TensorData::new(gains, [co]), device),
            bias: Param::from_data(
                TensorData::new(vec![0.0f32; co * self.size * self.size], [co, self.size, self.size]),
                device,
            ),
            stride: self.stride,
            groups: g,
            padding: (k - 1) / 2,
        }
    }
}

/// `g · V / ‖V‖` with one norm per group of output channels (dim 0 of `v`).
pub(crate) fn normalise(v: Tensor<4>, g: Tensor<1>, groups: usize, gain_dims: [usize; 4]) -> Tensor<4> {
    let [a, b, c, d] = v.dims();
    let per = a * b * c * d / groups;
    let norm = v.clone().reshape([groups, per]).square().sum_dim(1).sqrt(); // [groups, 1]
    let n = gain_dims.iter().product::<usize>();
    let scale = g.reshape([groups, n / groups]) / norm;
    v * scale.reshape(gain_dims)
}

impl WnConv2d {
    /// The effective weight `W = g · V / ‖V‖_F` (per group).
    pub fn weight(&self) -> Tensor<4> {
        let co = self.v.dims()[0];
        normalise(self.v.val(), self.g.val(), self.groups, [co, 1, 1, 1])
    }

    /// Output channels (total over all groups).
    pub fn out_channels(&self) -> usize {
        self.v.dims()[0]
    }

    /// Input channels (total over all groups).
    pub fn in_channels(&self) -> usize {
        self.v.dims()[1] * self.groups
    }

    /// Output size of the untied bias.
    pub fn size(&self) -> usize {
        self.bias.dims()[1]
    }

    /// `[B, in, H, W] → [B, out, size, size]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.forward_with(x, ConvMethod::Auto)
    }

    /// `lrelu(forward(x))`, the activation fused into the layer where it can be.
    pub fn forward_lrelu(&self, x: Tensor<4>) -> Tensor<4> {
        self.forward_act(x, Some(LRELU_SLOPE), ConvMethod::Auto)
    }

    /// [`forward`](Self::forward) with a chosen implementation.
    pub fn forward_with(&self, x: Tensor<4>, method: ConvMethod) -> Tensor<4> {
        self.forward_act(x, None, method)
    }

    /// The layer followed by a LeakyReLU of `slope` (none if `None`).
    pub fn forward_act(&self, x: Tensor<4>, slope: Option<f64>, method: ConvMethod) -> Tensor<4> {
        let (s, p) = (self.stride, self.padding);
        let method = if method == ConvMethod::Auto { auto_method(&x.device()) } else { method };
        let y = match method {
            ConvMethod::Fused => {
                let a = slope.unwrap_or(1.0) as f32;
                let (v, g, bias) = (self.v.val(), self.g.val(), self.bias.val());
                return crate::cpu_conv::wn_conv_act(x, v, g, bias, s, p, self.groups, a);
            }
            ConvMethod::Im2col => conv2d_im2col(x, self.weight(), s, p, self.groups),
            _ => conv2d(x, self.weight(), None, ConvOptions::new([s, s], [p, p], [1, 1], self.groups)),
        };
        let y = y + self.bias.val().unsqueeze_dim(0);
        match slope {
            Some(a) => leaky_relu(y, a),
            None => y,
        }
    }

    /// Stacks layers of identical per-group shape into one grouped layer (groups add up; output
    /// channels and biases are concatenated in order). Inputs must then be concatenated along
    /// channels in the same order.
    pub fn concat(parts: &[&WnConv2d]) -> WnConv2d {
        let first = parts[0];
        let per_group = |c: &WnConv2d| (c.out_channels() / c.groups, c.v.dims()[1..].to_vec(), c.size());
        for c in parts {
            assert_eq!(per_group(c), per_group(first), "WnConv2d::concat: per-group shapes differ");
            assert_eq!((c.stride, c.padding), (first.stride, first.padding), "WnConv2d::concat: strides differ");
        }
        WnConv2d {
            v: param_from(Tensor::cat(parts.iter().map(|c| c.v.val()).collect(), 0)),
            g: param_from(Tensor::cat(parts.iter().map(|c| c.g.val()).collect(), 0)),
            bias: param_from(Tensor::cat(parts.iter().map(|c| c.bias.val()).collect(), 0)),
            stride: first.stride,
            groups: parts.iter().map(|c| c.groups).sum(),
            padding: first.padding,
        }
    }

    /// Inverse of [`concat`](Self::concat): `n` layers of `groups / n` groups each.
    pub fn split(&self, n: usize) -> Vec<WnConv2d> {
        assert!(self.groups.is_multiple_of(n), "WnConv2d::split: {} groups into {n}", self.groups);
        let co = self.out_channels() / n;
        (0..n)
            .map(|i| WnConv2d {
                v: param_from(self.v.val().narrow(0, i * co, co)),
                g: param_from(self.g.val().narrow(0, i * co, co)),
                bias: param_from(self.bias.val().narrow(0, i * co, co)),
                stride: self.stride,
                groups: self.groups / n,
                padding: self.padding,
            })
            .collect()
    }
}

//! The sizes of one convolution, shared by the GEMM path (`kernel`) and the direct one.

/// Sizes of one convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvShape {
    /// Samples `B`.
    pub batch: usize,
    /// Input channels `C` (total over all groups).
    pub channels: usize,
    /// Input height `H`.
    pub height: usize,
    /// Input width `W`.
    pub width: usize,
    /// Output channels `Co` (total over all groups).
    pub out_channels: usize,
    /// Kernel size `k` (square).
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on every side.
    pub padding: usize,
    /// Channel groups.
    pub groups: usize,
}

impl ConvShape {
    /// `x: [B, C, H, W]`, `w: [Co, C / groups, k, k]`.
    pub fn new(x: [usize; 4], w: [usize; 4], stride: usize, padding: usize, groups: usize) -> ConvShape {
        let [batch, channels, height, width] = x;
        let [out_channels, cig, kernel, kw] = w;
        assert!(kernel == kw, "cpu_conv: square kernels only, got {kernel}×{kw}");
        assert!(
            groups > 0 && channels == cig * groups && out_channels % groups == 0,
            "cpu_conv: {channels} input / {out_channels} output channels in {groups} groups, weight {w:?}"
        );
        assert!(
            stride > 0 && height + 2 * padding >= kernel && width + 2 * padding >= kernel,
            "cpu_conv: {x:?} too small"
        );
        ConvShape { batch, channels, height, width, out_channels, kernel, stride, padding, groups }
    }

    /// Output height `Ho`.
    pub fn out_height(&self) -> usize {
        (self.height + 2 * self.padding - self.kernel) / self.stride + 1
    }

    /// Output width `Wo`.
    pub fn out_width(&self) -> usize {
        (self.width + 2 * self.padding - self.kernel) / self.stride + 1
    }

    /// Output pixels per channel.
    pub(super) fn n(&self) -> usize {
        self.out_height() * self.out_width()
    }

    /// Input channels per group.
    pub(super) fn cig(&self) -> usize {
        self.channels / self.groups
    }

    /// Output channels per group.
    pub(super) fn cog(&self) -> usize {
        self.out_channels / self.groups
    }

    /// Rows of one group's columns: `C/g · k²`.
    pub(super) fn rows(&self) -> usize {
        self.cig() * self.kernel * self.kernel
    }

    /// Whether the input is its own im2col (1×1, stride 1, no padding).
    pub(super) fn identity_cols(&self) -> bool {
        self.kernel == 1 && self.stride == 1 && self.padding == 0
    }

    /// `[B, Co, Ho, Wo]`.
    pub fn output_dims(&self) -> [usize; 4] {
        [self.batch, self.out_channels, self.out_height(), self.out_width()]
    }

    /// Multiply-adds of the forward convolution: `B · Co · (C/g · k²) · output pixels`.
    pub fn macs(&self) -> u64 {
        (self.batch * self.out_channels * self.rows() * self.n()) as u64
    }
}

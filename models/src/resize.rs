//! Resizing of UV-space maps. Every map of this crate samples the UV square at texel centres
//! (`u = (x + 0.5) / W`, as geometry's rasteriser does), so resizes use **half-pixel** mapping,
//! `align_corners = false` (Burn's `InterpolateOptions::new` defaults to `true`): a texel centre
//! of one resolution lands on the same UV point at every other, and the shadow map lines up with
//! the texture it multiplies. Borders clamp (PyTorch's `align_corners=False` convention).
//! Down-sampling by an integer factor is an area average (for ×½ that equals half-pixel bilinear).

use burn::tensor::Tensor;
use burn::tensor::module::{avg_pool2d, interpolate};
use burn::tensor::ops::{AvgPoolOptions, InterpolateMode, InterpolateOptions};

/// Whether resizes align corners (documented above).
pub const ALIGN_CORNERS: bool = false;

/// Bilinear resize of `[B, C, H, W]` to `[B, C, size, size]` with half-pixel mapping.
pub fn bilinear(x: Tensor<4>, size: usize) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    if h == size && w == size {
        return x;
    }
    let options = InterpolateOptions::new(InterpolateMode::Bilinear)
        .with_align_corners(ALIGN_CORNERS)
        .with_output_size([size, size]);
    interpolate(x, options)
}

/// Area average down to `[B, C, size, size]`; `H` and `W` must be multiples of `size`.
pub fn area(x: Tensor<4>, size: usize) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    assert!(h % size == 0 && w % size == 0, "area resize: {h}×{w} is not a multiple of {size}");
    if h == size && w == size {
        return x;
    }
    avg_pool2d(x, AvgPoolOptions::new([h / size, w / size]))
}

/// Resize to `size`: area average when shrinking by an integer factor, bilinear otherwise.
pub fn resize(x: Tensor<4>, size: usize) -> Tensor<4> {
    let h = x.dims()[2];
    if size < h && h % size == 0 { area(x, size) } else { bilinear(x, size) }
}

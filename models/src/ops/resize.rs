//! Resizing of UV-space maps. Every map of this crate samples the UV square at texel centres
//! (`u = (x + 0.5) / W`, as geometry's rasteriser does), so resizes use **half-pixel** mapping,
//! `align_corners = false` (Burn's `InterpolateOptions::new` defaults to `true`): a texel centre
//! of one resolution lands on the same UV point at every other, and the shadow map lines up with
//! the texture it multiplies. Borders clamp (PyTorch's `align_corners=False` convention).
//! Down-sampling by an integer factor is an area average (for ×½ that equals half-pixel bilinear).

use burn::tensor::module::{avg_pool2d, interpolate};
use burn::tensor::ops::{AvgPoolOptions, InterpolateMode, InterpolateOptions};
use burn::tensor::{Tensor, TensorData};

/// Whether resizes align corners (documented above).
pub const ALIGN_CORNERS: bool = false;

/// Bilinear resize of `[B, C, H, W]` to `[B, C, size, size]` with half-pixel mapping.
///
/// A bilinear resize is separable and linear: on Flex it runs as one operation of two-tap passes
/// ([`crate::cpu_resize`]); elsewhere as two constant matrices, `Y = R_h · X · R_wᵀ`, built on
/// the host: plain matmuls, whose backward every backend has (Burn 0.22.1's CubeCL backends have
/// no backward for `interpolate`'s bilinear mode, so this keeps `--device wgpu` trainable). Both
/// equal Burn's `interpolate` with `align_corners = false` (a test in `models/tests/blocks.rs`).
pub fn bilinear(x: Tensor<4>, size: usize) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    if h == size && w == size {
        return x;
    }
    let device = x.device();
    if crate::cpu_conv::available(&device) {
        // On Flex: the same taps, separable, as one operation split over the cores by plane.
        return crate::cpu_resize::bilinear(x, size);
    }
    bilinear_matmul(x, size)
}

/// [`bilinear`] as its two matmuls (every backend; what other backends than Flex run).
pub fn bilinear_matmul(x: Tensor<4>, size: usize) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let device = x.device();
    // Along W: [B·C·H, W] · R_wᵀ [W, size].
    let rw = Tensor::<2>::from_data(TensorData::new(bilinear_matrix(w, size), [size, w]), &device);
    let x = x.reshape([b * c * h, w]).matmul(rw.transpose()).reshape([b, c, h, size]);
    // Along H, on the transposed map: [B·C·size, H] · R_hᵀ [H, size].
    let rh = Tensor::<2>::from_data(TensorData::new(bilinear_matrix(h, size), [size, h]), &device);
    x.swap_dims(2, 3).reshape([b * c * size, h]).matmul(rh.transpose()).reshape([b, c, size, size]).swap_dims(2, 3)
}

/// The `[n_out, n_in]` row-major matrix of a 1-D half-pixel linear resize (the taps of
/// [`crate::cpu_resize::taps`]).
pub fn bilinear_matrix(n_in: usize, n_out: usize) -> Vec<f32> {
    let mut m = vec![0.0f32; n_out * n_in];
    for (i, t) in crate::cpu_resize::taps(n_in, n_out).iter().enumerate() {
        for &(j, w) in t {
            m[i * n_in + j] += w;
        }
    }
    m
}

/// Burn's own bilinear `interpolate` (half-pixel); forward only on CubeCL backends. Kept as the
/// independent reference for [`bilinear`].
pub fn bilinear_interpolate(x: Tensor<4>, size: usize) -> Tensor<4> {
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
    if size < h && h.is_multiple_of(size) { area(x, size) } else { bilinear(x, size) }
}

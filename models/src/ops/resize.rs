//! Resizing of UV-space maps. Every map of this crate samples the UV square at texel centres
//! (`u = (x + 0.5) / W`, as geometry's rasteriser does), so resizes use **half-pixel** mapping,
//! `align_corners = false` (Burn's `InterpolateOptions::new` defaults to `true`): a texel centre
//! of one resolution lands on the same UV point at every other, and the shadow map lines up with
//! the texture it multiplies. Borders clamp (PyTorch's `align_corners=False` convention).
//! Down-sampling by an integer factor is an area average (for ×½ that equals half-pixel bilinear).

use crate::cpu_gather::{GatherTable, weighted_gather};
use burn::tensor::module::{avg_pool2d, interpolate};
use burn::tensor::ops::{AvgPoolOptions, InterpolateMode, InterpolateOptions};
use burn::tensor::{Tensor, TensorData};

/// Whether resizes align corners (documented above).
pub const ALIGN_CORNERS: bool = false;

/// Bilinear resize of `[B, C, H, W]` to `[B, C, size, size]` with half-pixel mapping.
///
/// A bilinear resize is separable and linear, so it is applied as two constant matrices,
/// `Y = R_h · X · R_wᵀ`, built on the host: plain matmuls, whose backward every backend has
/// (Burn 0.22.1's CubeCL backends have no backward for `interpolate`'s bilinear mode, so this
/// keeps `--device wgpu` trainable). It equals Burn's `interpolate` with
/// `align_corners = false` (a test in `models/tests/blocks.rs`).
pub fn bilinear(x: Tensor<4>, size: usize) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    if h == size && w == size {
        return x;
    }
    let device = x.device();
    if crate::cpu_conv::available(&device) {
        // On Flex: the same taps as one weighted gather, split over the cores by plane.
        let table = std::sync::Arc::new(bilinear_table(h, w, size));
        return weighted_gather(x.reshape([b * c, h * w, 1]), &table).reshape([b, c, size, size]);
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

/// The `[n_out, n_in]` row-major matrix of a 1-D half-pixel linear resize: output sample `i`
/// reads the input at `(i + ½)·n_in/n_out − ½`, clamped to `[0, n_in − 1]`, between its two
/// neighbouring texels.
pub fn bilinear_matrix(n_in: usize, n_out: usize) -> Vec<f32> {
    let mut m = vec![0.0f32; n_out * n_in];
    let scale = n_in as f64 / n_out as f64;
    for i in 0..n_out {
        let src = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, (n_in - 1) as f64);
        let i0 = src.floor() as usize;
        let i1 = (i0 + 1).min(n_in - 1);
        let t = (src - i0 as f64) as f32;
        m[i * n_in + i0] += 1.0 - t;
        m[i * n_in + i1] += t;
    }
    m
}

/// The non-zero entries of each row of a [`bilinear_matrix`], two per row (a zero weight pads).
fn taps(n_in: usize, n_out: usize) -> Vec<[(u32, f32); 2]> {
    let m = bilinear_matrix(n_in, n_out);
    (0..n_out)
        .map(|i| {
            let mut t = [(0u32, 0.0f32); 2];
            let nz = (0..n_in).filter(|&j| m[i * n_in + j] != 0.0);
            for (slot, j) in t.iter_mut().zip(nz) {
                *slot = (j as u32, m[i * n_in + j]);
            }
            t
        })
        .collect()
}

/// [`bilinear`]'s `[H·W] → [size²]` resize as a gather table: four taps per output texel, the
/// products of the row's and the column's two.
pub fn bilinear_table(h: usize, w: usize, size: usize) -> GatherTable {
    let (rows, cols) = (taps(h, size), taps(w, size));
    let (mut index, mut weight) = (Vec::with_capacity(size * size * 4), Vec::with_capacity(size * size * 4));
    for r in &rows {
        for c in &cols {
            for &(i, wi) in r {
                for &(j, wj) in c {
                    index.push(i * w as u32 + j);
                    weight.push(wi * wj);
                }
            }
        }
    }
    GatherTable::new(size * size, 4, h * w, index, weight)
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

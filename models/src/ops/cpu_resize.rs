//! The half-pixel bilinear resize of [`crate::resize::bilinear`] on Flex as one backend operation
//! with its own backward. It is separable: along W each output texel blends two input texels of
//! its row, then along H each output row blends two of those rows — whole rows at a time, so
//! the blends vectorise — and the backward runs the two passes' adjoints in reverse (row axpys,
//! then two-tap accumulations within a row). Each `[H, W]` plane is one task on the rayon pool.
//! Other backends run the resize as two matmuls (`resize::bilinear_matmul`).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;
use std::sync::Arc;

/// The two taps `(input index, weight)` of each output sample of a 1-D half-pixel linear resize
/// from `n_in` to `n_out` samples: output `i` reads the input at `(i + ½)·n_in/n_out − ½`,
/// clamped to `[0, n_in − 1]`, between its two neighbouring samples (both taps the same sample
/// at a clamped border).
pub fn taps(n_in: usize, n_out: usize) -> Vec<[(usize, f32); 2]> {
    let scale = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|i| {
            let src = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, (n_in - 1) as f64);
            let i0 = src.floor() as usize;
            let t = (src - i0 as f64) as f32;
            [(i0, 1.0 - t), ((i0 + 1).min(n_in - 1), t)]
        })
        .collect()
}

/// One resize `[H, W] → [size, size]`: the taps along each axis.
#[derive(Debug)]
pub struct BilinearResize {
    h: usize,
    w: usize,
    size: usize,
    /// Per output row: two rows of the W-resized plane.
    rows: Vec<[(usize, f32); 2]>,
    /// Per output column: two input columns.
    cols: Vec<[(usize, f32); 2]>,
}

impl BilinearResize {
    /// The resize of an `[h, w]` plane to `[size, size]`.
    pub fn new(h: usize, w: usize, size: usize) -> BilinearResize {
        assert!(h > 0 && w > 0 && size > 0, "bilinear resize of {h}×{w} to {size}²");
        BilinearResize { h, w, size, rows: taps(h, size), cols: taps(w, size) }
    }

    /// One plane `x [H, W] → y [size, size]`, through `tmp [H, size]`.
    fn forward_plane(&self, x: &[f32], tmp: &mut [f32], y: &mut [f32]) {
        let s = self.size;
        for (src, dst) in x.chunks_exact(self.w).zip(tmp.chunks_exact_mut(s)) {
            for (d, &[(a, wa), (b, wb)]) in dst.iter_mut().zip(&self.cols) {
                *d = wa * src[a] + wb * src[b];
            }
        }
        for (dst, &[(a, wa), (b, wb)]) in y.chunks_exact_mut(s).zip(&self.rows) {
            let (ra, rb) = (&tmp[a * s..][..s], &tmp[b * s..][..s]);
            for ((d, &p), &q) in dst.iter_mut().zip(ra).zip(rb) {
                *d = wa * p + wb * q;
            }
        }
    }

    /// Adjoint of [`forward_plane`](Self::forward_plane): `gy [size, size] → gx [H, W]`.
    fn backward_plane(&self, gy: &[f32], tmp: &mut [f32], gx: &mut [f32]) {
        let s = self.size;
        tmp.fill(0.0);
        for (g, &[(a, wa), (b, wb)]) in gy.chunks_exact(s).zip(&self.rows) {
            for (d, &v) in tmp[a * s..][..s].iter_mut().zip(g) {
                *d += wa * v;
            }
            for (d, &v) in tmp[b * s..][..s].iter_mut().zip(g) {
                *d += wb * v;
            }
        }
        gx.fill(0.0);
        for (src, dst) in tmp.chunks_exact(s).zip(gx.chunks_exact_mut(self.w)) {
            for (&v, &[(a, wa), (b, wb)]) in src.iter().zip(&self.cols) {
                dst[a] += wa * v;
                dst[b] += wb * v;
            }
        }
    }

    /// Every plane of `x [B, C, H, W]` (forward) or of its gradient `[B, C, size, size]`
    /// (`adjoint`).
    fn apply(&self, x: &FlexTensor, adjoint: bool) -> FlexTensor {
        let shape = x.layout().shape();
        assert_eq!(shape.num_dims(), 4, "bilinear resize: expected a 4-D tensor, got {shape:?}");
        let (b, c) = (shape[0], shape[1]);
        let (input, output) = ([self.h, self.w], [self.size, self.size]);
        let (from, to) = if adjoint { (output, input) } else { (input, output) };
        assert_eq!([shape[2], shape[3]], from, "bilinear resize: the plane's size");
        let values = crate::cpu_conv::values(x);
        let mut out = crate::cpu_conv::kernel::zeroed(b * c * to[0] * to[1]);
        out.par_chunks_mut(to[0] * to[1]).zip(values.par_chunks(from[0] * from[1])).for_each_init(
            || vec![0.0f32; self.h * self.size],
            |tmp, (dst, src)| match adjoint {
                false => self.forward_plane(src, tmp, dst),
                true => self.backward_plane(src, tmp, dst),
            },
        );
        FlexTensor::from_data(TensorData::new(out, vec![b, c, to[0], to[1]]))
    }
}

/// The resize as a backend operation (Flex, and Autodiff over Flex).
#[backend_extension(Flex, Autodiff)]
pub trait BilinearResizeOps: Backend {
    /// `x [B, C, H, W] → [B, C, size, size]`.
    fn bilinear_resize(x: FloatTensor<Self>, resize: Arc<BilinearResize>) -> FloatTensor<Self>;
}

impl BilinearResizeOps for Flex {
    fn bilinear_resize(x: FlexTensor, resize: Arc<BilinearResize>) -> FlexTensor {
        resize.apply(&x, false)
    }
}

#[derive(Debug)]
struct ResizeBackward;

impl Backward<Flex, 1> for ResizeBackward {
    type State = Arc<BilinearResize>;

    fn backward(self, ops: Ops<Arc<BilinearResize>, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        if let Some(node) = node {
            grads.register::<Flex>(node.id, ops.state.apply(&grad, true));
        }
    }
}

impl<C: CheckpointStrategy> BilinearResizeOps for Autodiff<Flex, C> {
    fn bilinear_resize(x: FloatTensor<Self>, resize: Arc<BilinearResize>) -> FloatTensor<Self> {
        let prep = ResizeBackward.prepare::<C>([x.node()]).compute_bound().stateful();
        let out = resize.apply(&x.into_primitive(), false);
        match prep {
            OpsKind::Tracked(prep) => prep.finish(resize, out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

/// Half-pixel bilinear resize of `x [B, C, H, W]` to `[B, C, size, size]` on a Flex device (see
/// [`crate::cpu_conv::available`]).
pub fn bilinear(x: Tensor<4>, size: usize) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    let resize = Arc::new(BilinearResize::new(h, w, size));
    Tensor::from_dispatch(<Dispatch as BilinearResizeOps>::bilinear_resize(x.into_dispatch(), resize))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vals(n: usize, seed: u64) -> Vec<f32> {
        let mut r = crate::rng::Rng::new(seed);
        (0..n).map(|_| r.uniform() as f32 * 2.0 - 1.0).collect()
    }

    /// A rectangular plane up and down against the dense product `R_h · X · R_wᵀ` of the 1-D
    /// resize matrices, and the backward against the adjoint identity `⟨R x, g⟩ = ⟨x, Rᵀ g⟩`.
    #[test]
    fn planes_equal_the_matrix_product_and_its_adjoint() {
        for (h, w, size) in [(3, 5, 8), (16, 8, 32), (12, 7, 4), (1, 1, 3)] {
            let r = BilinearResize::new(h, w, size);
            let x = vals(h * w, 1);
            let (mut tmp, mut y) = (vec![0.0; h * size], vec![0.0; size * size]);
            r.forward_plane(&x, &mut tmp, &mut y);
            let (mh, mw) = (crate::resize::bilinear_matrix(h, size), crate::resize::bilinear_matrix(w, size));
            let mut worst = 0.0f32;
            for i in 0..size {
                for j in 0..size {
                    let mut want = 0.0f64;
                    for a in 0..h {
                        for b in 0..w {
                            want += (mh[i * h + a] * x[a * w + b] * mw[j * w + b]) as f64;
                        }
                    }
                    worst = worst.max((y[i * size + j] - want as f32).abs());
                }
            }
            assert!(worst <= 1e-6, "{h}×{w} → {size}²: {worst}");
            let g = vals(size * size, 2);
            let mut gx = vec![0.0; h * w];
            r.backward_plane(&g, &mut tmp, &mut gx);
            let dot = |p: &[f32], q: &[f32]| p.iter().zip(q).map(|(a, b)| (a * b) as f64).sum::<f64>();
            let (lhs, rhs) = (dot(&y, &g), dot(&x, &gx));
            assert!((lhs - rhs).abs() <= 1e-5 * (1.0 + lhs.abs()), "{h}×{w} → {size}²: {lhs} vs {rhs}");
        }
    }
}

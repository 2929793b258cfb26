//! A weighted gather with a fixed, padded table as one Flex backend operation with its own
//! backward: `y[p, v, q] = Σ_k w[v, k] · x[p, idx[v, k], q]`. It is the shape of both
//! `from_uv` (each vertex a weighted sum of texel samples, seed §2.1) and the uniform Laplacian's
//! neighbour mean: Burn composes it of a `select`, a broadcast product and a sum, whose backward
//! (`select_add`, a scatter) runs on one core; here the rows `p` (batch × channels) are split
//! over the cores, forward and backward. Other backends keep the Burn composition (the callers
//! test [`crate::cpu_conv::available`]).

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

/// The gather's table: `k` (source index, weight) pairs per output row, padded with weight 0.
#[derive(Debug)]
pub struct GatherTable {
    /// Output rows (e.g. vertices).
    pub rows: usize,
    /// Pairs per output row.
    pub k: usize,
    /// Rows of the source the indices point into.
    pub source_rows: usize,
    /// Source row of each pair, `[rows × k]` row-major.
    pub index: Vec<u32>,
    /// Weight of each pair, `[rows × k]` row-major (0 for padding).
    pub weight: Vec<f32>,
}

impl GatherTable {
    /// A table from its `rows × k` indices and weights; panics on wrong lengths or an index out
    /// of range.
    pub fn new(rows: usize, k: usize, source_rows: usize, index: Vec<u32>, weight: Vec<f32>) -> GatherTable {
        assert!(index.len() == rows * k && weight.len() == rows * k, "GatherTable: {rows} × {k} entries expected");
        assert!(index.iter().all(|&i| (i as usize) < source_rows), "GatherTable: index out of range");
        GatherTable { rows, k, source_rows, index, weight }
    }

    /// `y [rows, q] = Σ_k w · x[idx, q]` for one slice `x [source_rows, q]`.
    fn gather(&self, x: &[f32], q: usize, y: &mut [f32]) {
        if q == 1 {
            let x = &x[..self.source_rows];
            for (v, out) in y[..self.rows].iter_mut().enumerate() {
                let (idx, w) = (&self.index[v * self.k..][..self.k], &self.weight[v * self.k..][..self.k]);
                *out = idx.iter().zip(w).map(|(&i, &w)| w * x[i as usize]).sum();
            }
            return;
        }
        for v in 0..self.rows {
            let out = &mut y[v * q..(v + 1) * q];
            out.fill(0.0);
            for j in v * self.k..(v + 1) * self.k {
                let (i, w) = (self.index[j] as usize, self.weight[j]);
                for (o, &s) in out.iter_mut().zip(&x[i * q..(i + 1) * q]) {
                    *o += w * s;
                }
            }
        }
    }

    /// Adjoint of [`gather`](Self::gather): `gx [source_rows, q] = Σ w · gy` scattered (`gx`
    /// zeroed first).
    fn scatter(&self, gy: &[f32], q: usize, gx: &mut [f32]) {
        gx.fill(0.0);
        if q == 1 {
            let gx = &mut gx[..self.source_rows];
            for (v, &g) in gy[..self.rows].iter().enumerate() {
                let (idx, w) = (&self.index[v * self.k..][..self.k], &self.weight[v * self.k..][..self.k]);
                for (&i, &w) in idx.iter().zip(w) {
                    gx[i as usize] += w * g;
                }
            }
            return;
        }
        for v in 0..self.rows {
            let g = &gy[v * q..(v + 1) * q];
            for j in v * self.k..(v + 1) * self.k {
                let (i, w) = (self.index[j] as usize, self.weight[j]);
                for (o, &s) in gx[i * q..(i + 1) * q].iter_mut().zip(g) {
                    *o += w * s;
                }
            }
        }
    }
}

/// The gather as a backend operation (Flex, and Autodiff over Flex).
#[backend_extension(Flex, Autodiff)]
pub trait WeightedGatherOps: Backend {
    /// `x [P, N, Q] → [P, rows, Q]`.
    fn weighted_gather(x: FloatTensor<Self>, table: Arc<GatherTable>) -> FloatTensor<Self>;
}

fn dims3(t: &FlexTensor) -> [usize; 3] {
    let s = t.layout().shape();
    assert_eq!(s.num_dims(), 3, "weighted_gather: expected a 3-D tensor, got {s:?}");
    [s[0], s[1], s[2]]
}

/// `[P, N, Q]` → `[P, rows, Q]` (forward) or back (backward, `adjoint`).
fn apply(x: &FlexTensor, table: &GatherTable, adjoint: bool) -> FlexTensor {
    let [p, n, q] = dims3(x);
    let (from, to) = if adjoint { (table.rows, table.source_rows) } else { (table.source_rows, table.rows) };
    assert_eq!(n, from, "weighted_gather: {n} rows, the table expects {from}");
    let values = crate::cpu_conv::values(x);
    let mut out = crate::cpu_conv::kernel::zeroed(p * to * q);
    out.par_chunks_mut(to * q)
        .zip(values.par_chunks(from * q))
        .for_each(|(dst, src)| if adjoint { table.scatter(src, q, dst) } else { table.gather(src, q, dst) });
    FlexTensor::from_data(TensorData::new(out, vec![p, to, q]))
}

impl WeightedGatherOps for Flex {
    fn weighted_gather(x: FlexTensor, table: Arc<GatherTable>) -> FlexTensor {
        apply(&x, &table, false)
    }
}

#[derive(Debug)]
struct GatherBackward;

impl Backward<Flex, 1> for GatherBackward {
    type State = Arc<GatherTable>;

    fn backward(self, ops: Ops<Arc<GatherTable>, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        if let Some(node) = node {
            grads.register::<Flex>(node.id, apply(&grad, &ops.state, true));
        }
    }
}

impl<C: CheckpointStrategy> WeightedGatherOps for Autodiff<Flex, C> {
    fn weighted_gather(x: FloatTensor<Self>, table: Arc<GatherTable>) -> FloatTensor<Self> {
        let prep = GatherBackward.prepare::<C>([x.node()]).compute_bound().stateful();
        let out = apply(&x.into_primitive(), &table, false);
        match prep {
            OpsKind::Tracked(prep) => prep.finish(table, out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

/// `y[p, v, q] = Σ_k w[v, k] · x[p, idx[v, k], q]` on a Flex device.
pub fn weighted_gather(x: Tensor<3>, table: &Arc<GatherTable>) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as WeightedGatherOps>::weighted_gather(x.into_dispatch(), table.clone()))
}

//! The fused CPU convolution of the weight-normalised layers: `act(conv(x, W) + bias)` with
//! `W = g · V / ‖V‖` (one norm per group) as one Burn backend extension operation on Flex, with
//! its own backward on `Autodiff<Flex>` ([`kernel`]; the weight norm's backward is analytic).
//!
//! Burn's composition of the same layer (the im2col of `wn_conv2d`, or its native conv2d) runs
//! a dozen elementwise passes, slices and allocations per layer, each on one core; this
//! operation reads the input once per pass and keeps both cores in the GEMMs. Other backends
//! (wgpu) never reach this module: [`available`] says where it applies, and `WnConv2d` falls back
//! to Burn's ops elsewhere.

mod direct;
mod gemm;
pub mod kernel;
mod shape;

pub use direct::set_enabled as set_direct;
pub use gemm::sgemm_peak_gflops;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::tensor::{Device, Tensor, TensorData};
use kernel::ConvShape;

/// Whether [`wn_conv_act`] (and [`crate::cpu_gather`]) run on `device` (Flex, with or without autodiff).
pub fn available(device: &Device) -> bool {
    device.clone().without_autodiff() == Device::flex()
}

/// The fused layer as a backend operation (Flex, and Autodiff over Flex).
#[backend_extension(Flex, Autodiff)]
pub trait ConvActOps: Backend {
    /// `act(conv(x, W) + bias)` with `W = g · V / ‖V‖` (one norm per group), LeakyReLU of
    /// `slope` (1: none); padding on every side.
    #[allow(clippy::too_many_arguments)]
    fn wn_conv_act(
        x: FloatTensor<Self>,
        v: FloatTensor<Self>,
        g: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        groups: usize,
        slope: f32,
    ) -> FloatTensor<Self>;
}

/// A tensor's values as a contiguous `f32` slice (copied only if strided).
pub(crate) fn values(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().expect("contiguous f32").to_vec()),
    }
}

fn dims4(t: &FlexTensor) -> [usize; 4] {
    let s = t.layout().shape();
    assert_eq!(s.num_dims(), 4, "cpu_conv: expected a 4-D tensor, got {s:?}");
    [s[0], s[1], s[2], s[3]]
}

fn tensor(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// The weight norm of the layer: `W = g · V / ‖V‖` per group of output channels, and the norms.
fn normalise(v: &[f32], g: &[f32], groups: usize) -> (Vec<f32>, Vec<f32>) {
    let (co, per) = (g.len(), v.len() / g.len());
    let group = v.len() / groups;
    let norms: Vec<f32> =
        v.chunks(group).map(|c| c.iter().map(|x| (*x as f64) * (*x as f64)).sum::<f64>().sqrt() as f32).collect();
    let mut w = vec![0.0f32; v.len()];
    for o in 0..co {
        let scale = g[o] / norms[o * per / group];
        for (d, s) in w[o * per..(o + 1) * per].iter_mut().zip(&v[o * per..(o + 1) * per]) {
            *d = s * scale;
        }
    }
    (w, norms)
}

/// Backward of [`normalise`]: with `n` the group's norm,
/// `∂g_o = Σ_i ∂W_oi V_oi / n` and `∂V_oi = g_o ∂W_oi / n − (Σ_{o' ∈ group, i} ∂W_o'i g_o' V_o'i) V_oi / n³`.
fn normalise_backward(v: &[f32], g: &[f32], norms: &[f32], gw: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (co, per) = (g.len(), v.len() / g.len());
    let group = v.len() / norms.len();
    let mut s = vec![0.0f64; norms.len()];
    let mut gg = vec![0.0f32; co];
    for o in 0..co {
        let dot: f64 =
            gw[o * per..(o + 1) * per].iter().zip(&v[o * per..(o + 1) * per]).map(|(a, b)| (a * b) as f64).sum();
        let n = norms[o * per / group] as f64;
        gg[o] = (dot / n) as f32;
        s[o * per / group] += dot * g[o] as f64;
    }
    let mut gv = vec![0.0f32; v.len()];
    for o in 0..co {
        let gi = o * per / group;
        let n = norms[gi] as f64;
        let (a, b) = (g[o] as f64 / n, s[gi] / (n * n * n));
        for ((d, &w), &x) in
            gv[o * per..(o + 1) * per].iter_mut().zip(&gw[o * per..(o + 1) * per]).zip(&v[o * per..(o + 1) * per])
        {
            *d = (a * w as f64 - b * x as f64) as f32;
        }
    }
    (gv, gg)
}

/// The forward on Flex tensors: the output and the effective weight `W`, and the norms.
#[allow(clippy::too_many_arguments)]
fn forward(
    x: &FlexTensor,
    v: &FlexTensor,
    g: &FlexTensor,
    bias: &FlexTensor,
    stride: usize,
    padding: usize,
    groups: usize,
    slope: f32,
) -> (FlexTensor, Vec<f32>, Vec<f32>) {
    let s = ConvShape::new(dims4(x), dims4(v), stride, padding, groups);
    let (w, norms) = normalise(&values(v), &values(g), groups);
    let out = kernel::forward(&s, &values(x), &w, &values(bias), slope);
    (tensor(out, s.output_dims().to_vec()), w, norms)
}

impl ConvActOps for Flex {
    fn wn_conv_act(
        x: FlexTensor,
        v: FlexTensor,
        g: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        padding: usize,
        groups: usize,
        slope: f32,
    ) -> FlexTensor {
        forward(&x, &v, &g, &bias, stride, padding, groups, slope).0
    }
}

/// What the backward keeps: the input, `V`, `g`, the effective weight and its group norms, the
/// output (the activation's derivative is read off the output's sign), and the settings.
#[derive(Clone, Debug)]
struct ConvActState {
    x: FlexTensor,
    v: FlexTensor,
    g: FlexTensor,
    w: std::sync::Arc<Vec<f32>>,
    norms: std::sync::Arc<Vec<f32>>,
    out: FlexTensor,
    bias_shape: Vec<usize>,
    stride: usize,
    padding: usize,
    groups: usize,
    slope: f32,
}

#[derive(Debug)]
struct ConvActBackward;

impl Backward<Flex, 4> for ConvActBackward {
    type State = ConvActState;

    fn backward(self, ops: Ops<ConvActState, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_v, node_g, node_b] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let st = ops.state;
        let s = ConvShape::new(dims4(&st.x), dims4(&st.v), st.stride, st.padding, st.groups);
        let need_w = node_v.is_some() || node_g.is_some();
        let need = [node_x.is_some(), need_w, node_b.is_some()];
        let gr = kernel::backward(&s, &values(&st.x), &st.w, &values(&st.out), &values(&grad), st.slope, need);
        if let (Some(node), Some(gx)) = (node_x, gr.x) {
            grads.register::<Flex>(node.id, tensor(gx, dims4(&st.x).to_vec()));
        }
        if let Some(gw) = gr.weight {
            let (gv, gg) = normalise_backward(&values(&st.v), &values(&st.g), &st.norms, &gw);
            if let Some(node) = node_v {
                grads.register::<Flex>(node.id, tensor(gv, dims4(&st.v).to_vec()));
            }
            if let Some(node) = node_g {
                let n = gg.len();
                grads.register::<Flex>(node.id, tensor(gg, vec![n]));
            }
        }
        if let (Some(node), Some(gb)) = (node_b, gr.bias) {
            grads.register::<Flex>(node.id, tensor(gb, st.bias_shape));
        }
    }
}

impl<C: CheckpointStrategy> ConvActOps for Autodiff<Flex, C> {
    fn wn_conv_act(
        x: FloatTensor<Self>,
        v: FloatTensor<Self>,
        g: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        groups: usize,
        slope: f32,
    ) -> FloatTensor<Self> {
        let prep = ConvActBackward.prepare::<C>([x.node(), v.node(), g.node(), bias.node()]).compute_bound().stateful();
        let (x, v, g, bias) = (x.into_primitive(), v.into_primitive(), g.into_primitive(), bias.into_primitive());
        let bias_shape = bias.layout().shape().to_vec();
        let (out, w, norms) = forward(&x, &v, &g, &bias, stride, padding, groups, slope);
        match prep {
            OpsKind::Tracked(prep) => {
                let (w, norms) = (std::sync::Arc::new(w), std::sync::Arc::new(norms));
                let state =
                    ConvActState { x, v, g, w, norms, out: out.clone(), bias_shape, stride, padding, groups, slope };
                prep.finish(state, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

/// `act(conv(x, W) + bias)`, `W = g · V / ‖V‖` per group, on a Flex device (see
/// [`available`]): `x [B, C, H, W]`, `v [Co, C / groups, k, k]`, `g [Co]`, `bias [Co, Ho, Wo]`,
/// LeakyReLU of `slope` (1: none).
#[allow(clippy::too_many_arguments)]
pub fn wn_conv_act(
    x: Tensor<4>,
    v: Tensor<4>,
    g: Tensor<1>,
    bias: Tensor<3>,
    stride: usize,
    padding: usize,
    groups: usize,
    slope: f32,
) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as ConvActOps>::wn_conv_act(
        x.into_dispatch(),
        v.into_dispatch(),
        g.into_dispatch(),
        bias.into_dispatch(),
        stride,
        padding,
        groups,
        slope,
    ))
}

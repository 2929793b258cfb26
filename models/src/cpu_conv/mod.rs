//! The fused CPU convolution of the weight-normalised layers: `act(conv(x, W) + bias)` as one
//! Burn backend extension operation on Flex, with its own backward on `Autodiff<Flex>`
//! ([`kernel`]: im2col + GEMM per sample and group, rayon over both cores).
//!
//! Burn's composition of the same layer (the im2col of `wn_conv2d`, or its native conv2d) runs
//! a dozen elementwise passes, slices and allocations per layer, each on one core; this
//! operation reads the input once per pass and keeps both cores in the GEMMs. `W` (the weight
//! norm, `g · V / ‖V‖`) is computed by Burn outside the operation, so its gradient flows back to
//! `V` and `g` through Burn's autodiff. Other backends (wgpu) never reach this module:
//! [`available`] says where it applies, and `WnConv2d` falls back to Burn's ops elsewhere.

pub mod kernel;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension};
use burn::tensor::{Device, Tensor, TensorData};
use kernel::ConvShape;

/// Whether [`conv_act`] runs on `device` (Flex, with or without autodiff).
pub fn available(device: &Device) -> bool {
    device.clone().without_autodiff() == Device::flex()
}

/// The fused layer as a backend operation (Flex, and Autodiff over Flex).
#[backend_extension(Flex, Autodiff)]
pub trait ConvActOps: Backend {
    /// `act(conv(x, weight) + bias)`, LeakyReLU of `slope` (1: none); padding on every side.
    fn conv_act(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        groups: usize,
        slope: f32,
    ) -> FloatTensor<Self>;
}

/// A tensor's values as a contiguous `f32` vector view (copied only if strided).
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

fn shape_of(x: &FlexTensor, w: &FlexTensor, stride: usize, padding: usize, groups: usize) -> ConvShape {
    ConvShape::new(dims4(x), dims4(w), stride, padding, groups)
}

impl ConvActOps for Flex {
    fn conv_act(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: usize,
        padding: usize,
        groups: usize,
        slope: f32,
    ) -> FlexTensor {
        let s = shape_of(&x, &weight, stride, padding, groups);
        let out = kernel::forward(&s, &values(&x), &values(&weight), &values(&bias), slope);
        tensor(out, s.output_dims().to_vec())
    }
}

/// What the backward keeps: the input, the weight and the output (the activation's derivative
/// is read off the output's sign), plus the layer's settings.
#[derive(Clone, Debug)]
struct ConvActState {
    x: FlexTensor,
    weight: FlexTensor,
    out: FlexTensor,
    bias_shape: Vec<usize>,
    stride: usize,
    padding: usize,
    groups: usize,
    slope: f32,
}

#[derive(Debug)]
struct ConvActBackward;

impl Backward<Flex, 3> for ConvActBackward {
    type State = ConvActState;

    fn backward(self, ops: Ops<ConvActState, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let st = ops.state;
        let s = shape_of(&st.x, &st.weight, st.stride, st.padding, st.groups);
        let need = [node_x.is_some(), node_w.is_some(), node_b.is_some()];
        let g =
            kernel::backward(&s, &values(&st.x), &values(&st.weight), &values(&st.out), &values(&grad), st.slope, need);
        if let (Some(node), Some(v)) = (node_x, g.x) {
            grads.register::<Flex>(node.id, tensor(v, dims4(&st.x).to_vec()));
        }
        if let (Some(node), Some(v)) = (node_w, g.weight) {
            grads.register::<Flex>(node.id, tensor(v, dims4(&st.weight).to_vec()));
        }
        if let (Some(node), Some(v)) = (node_b, g.bias) {
            grads.register::<Flex>(node.id, tensor(v, st.bias_shape));
        }
    }
}

impl<C: CheckpointStrategy> ConvActOps for Autodiff<Flex, C> {
    fn conv_act(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: usize,
        padding: usize,
        groups: usize,
        slope: f32,
    ) -> FloatTensor<Self> {
        let prep = ConvActBackward.prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful();
        let (x, weight, bias) = (x.into_primitive(), weight.into_primitive(), bias.into_primitive());
        let bias_shape = bias.layout().shape().to_vec();
        let out = <Flex as ConvActOps>::conv_act(x.clone(), weight.clone(), bias, stride, padding, groups, slope);
        match prep {
            OpsKind::Tracked(prep) => {
                let state = ConvActState { x, weight, out: out.clone(), bias_shape, stride, padding, groups, slope };
                prep.finish(state, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

/// `act(conv(x, weight) + bias)` on a Flex device (see [`available`]): `x [B, C, H, W]`,
/// `weight [Co, C / groups, k, k]`, `bias [Co, Ho, Wo]`, LeakyReLU of `slope` (1: none).
pub fn conv_act(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Tensor<3>,
    stride: usize,
    padding: usize,
    groups: usize,
    slope: f32,
) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as ConvActOps>::conv_act(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        stride,
        padding,
        groups,
        slope,
    ))
}

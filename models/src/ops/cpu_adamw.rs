//! AdamW's update of one parameter tensor as one parallel pass on Flex ([`FusedAdamW`]), where
//! Burn's [`AdamW`] runs about fifteen elementwise operations, each a pass over the parameter,
//! its gradient and the moments. The arithmetic is Burn's, operation for operation in `f32` (the
//! same values to the bit: a test steps both), and the state is Burn's [`AdamWState`], so
//! checkpoints of either load in the other. Other devices (wgpu) take Burn's [`AdamW`] itself.

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Backend, Dispatch, Flex, backend_extension};
use burn::optim::{AdamW, AdamWConfig, AdamWState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

/// The update as a backend operation: `(param, m₁, m₂)` after one step.
#[backend_extension(Flex)]
pub trait AdamWOps: Backend {
    /// One AdamW step of `param` given `grad` and the moments `m1`, `m2` (ignored when `first`:
    /// the moments start from the gradient). `corrections`: `1 − βᵗ` of both betas; `keep`:
    /// `1 − lr · weight decay` (1: no decay).
    #[allow(clippy::too_many_arguments)]
    fn adamw_update(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        m1: FloatTensor<Self>,
        m2: FloatTensor<Self>,
        first: bool,
        betas: [f32; 2],
        corrections: [f32; 2],
        epsilon: f32,
        keep: f32,
        lr: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

/// `t`'s buffer to overwrite: itself when it is the only owner of a contiguous buffer from
/// offset 0, else a contiguous copy.
fn writable(t: FlexTensor) -> FlexTensor {
    let whole = t.layout().contiguous_offsets() == Some((0, t.layout().num_elements()));
    if t.is_unique() && whole && t.dtype() == burn::tensor::DType::F32 {
        t
    } else {
        let shape = t.layout().shape().to_vec();
        FlexTensor::from_data(TensorData::new(crate::cpu_conv::values(&t).into_owned(), shape))
    }
}

impl AdamWOps for Flex {
    fn adamw_update(
        param: FlexTensor,
        grad: FlexTensor,
        m1: FlexTensor,
        m2: FlexTensor,
        first: bool,
        [b1, b2]: [f32; 2],
        [c1, c2]: [f32; 2],
        epsilon: f32,
        keep: f32,
        lr: f32,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (f1, f2) = (1.0 - b1, 1.0 - b2);
        let g = crate::cpu_conv::values(&grad);
        let mut p = writable(param);
        // The first step's moments are written over a copy of the gradient.
        let (mut m1, mut m2) =
            if first { (writable(grad.clone()), writable(grad.clone())) } else { (writable(m1), writable(m2)) };
        let k = Coefficients { b1, b2, f1, f2, c1, c2, epsilon, keep, lr };
        const CHUNK: usize = 1 << 14;
        p.storage_mut::<f32>()
            .par_chunks_mut(CHUNK)
            .zip(m1.storage_mut::<f32>().par_chunks_mut(CHUNK))
            .zip(m2.storage_mut::<f32>().par_chunks_mut(CHUNK))
            .zip(g.par_chunks(CHUNK))
            .for_each(|(((p, m1), m2), g)| update(first, p, m1, m2, g, &k));
        (p, m1, m2)
    }
}

/// The scalars of one step: `f = 1 − β`, `c = 1 − βᵗ`, `keep = 1 − lr · wd`.
struct Coefficients {
    b1: f32,
    b2: f32,
    f1: f32,
    f2: f32,
    c1: f32,
    c2: f32,
    epsilon: f32,
    keep: f32,
    lr: f32,
}

/// One chunk of the update; with AVX-512 (or AVX2) where the CPU has it, the same loop compiled
/// for those registers (no fused multiply-adds: every rounding stays Burn's).
fn update(first: bool, p: &mut [f32], m1: &mut [f32], m2: &mut [f32], g: &[f32], k: &Coefficients) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above).
            return unsafe { update_avx512(first, p, m1, m2, g, k) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked above).
            return unsafe { update_avx2(first, p, m1, m2, g, k) };
        }
    }
    update_body(first, p, m1, m2, g, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn update_avx512(first: bool, p: &mut [f32], m1: &mut [f32], m2: &mut [f32], g: &[f32], k: &Coefficients) {
    update_body(first, p, m1, m2, g, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_avx2(first: bool, p: &mut [f32], m1: &mut [f32], m2: &mut [f32], g: &[f32], k: &Coefficients) {
    update_body(first, p, m1, m2, g, k)
}

/// Burn's `AdaptiveMomentumW::transform` and `AdamW::step` per value, one rounding per
/// operation in Burn's order (`keep = 1` multiplies exactly).
#[inline(always)]
fn update_body(first: bool, p: &mut [f32], m1: &mut [f32], m2: &mut [f32], g: &[f32], k: &Coefficients) {
    let n = g.len();
    let (p, m1, m2) = (&mut p[..n], &mut m1[..n], &mut m2[..n]);
    if first {
        for i in 0..n {
            let g = g[i];
            let (a, b) = (g * k.f1, (g * g) * k.f2);
            m1[i] = a;
            m2[i] = b;
            p[i] = p[i] * k.keep - ((a / k.c1) / ((b / k.c2).sqrt() + k.epsilon)) * k.lr;
        }
    } else {
        for i in 0..n {
            let g = g[i];
            let (a, b) = (m1[i] * k.b1 + g * k.f1, m2[i] * k.b2 + (g * g) * k.f2);
            m1[i] = a;
            m2[i] = b;
            p[i] = p[i] * k.keep - ((a / k.c1) / ((b / k.c2).sqrt() + k.epsilon)) * k.lr;
        }
    }
}

/// AdamW with Burn's arithmetic and state, one pass per parameter on Flex (see the module doc).
#[derive(Clone)]
pub struct FusedAdamW {
    betas: [f32; 2],
    epsilon: f32,
    weight_decay: f32,
    /// Burn's optimizer of the same settings, for other devices.
    fallback: AdamW,
}

impl FusedAdamW {
    /// AdamW of these settings (Burn's AMSGrad, cautious weight decay and gradient clipping are
    /// not offered: the project's optimizer configs have no keys for them).
    pub fn new(beta_1: f32, beta_2: f32, epsilon: f32, weight_decay: f32) -> FusedAdamW {
        let fallback = AdamWConfig::new()
            .with_beta_1(beta_1)
            .with_beta_2(beta_2)
            .with_epsilon(epsilon)
            .with_weight_decay(weight_decay)
            .build();
        FusedAdamW { betas: [beta_1, beta_2], epsilon, weight_decay, fallback }
    }

    /// The optimizer of a whole module.
    pub fn init(self) -> ModuleOptimizer {
        ModuleOptimizer::from(self)
    }
}

impl Optimizer for FusedAdamW {
    type State<const D: usize> = AdamWState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<AdamWState<D>>,
    ) -> (Tensor<D>, Option<AdamWState<D>>) {
        if !crate::cpu_conv::available(&tensor.device()) {
            return self.fallback.step(lr, tensor, grad, state);
        }
        let [b1, b2] = self.betas;
        let (time, first, m1, m2) = match state {
            Some(s) => (s.momentum.time + 1, false, s.momentum.moment_1, s.momentum.moment_2),
            None => (1, true, grad.clone(), grad.clone()),
        };
        let corrections = [1f32 - b1.powi(time as i32), 1f32 - b2.powi(time as i32)];
        // Burn decays by `1 − lr · wd` in f64, then multiplies in the tensor's f32.
        let decay = lr * self.weight_decay as f64;
        let keep = if decay == 0.0 { 1.0 } else { (1.0 - decay) as f32 };
        let (p, m1, m2) = <Dispatch as AdamWOps>::adamw_update(
            tensor.into_dispatch(),
            grad.into_dispatch(),
            m1.into_dispatch(),
            m2.into_dispatch(),
            first,
            self.betas,
            corrections,
            self.epsilon,
            keep,
            lr as f32,
        );
        let (moment_1, moment_2) = (Tensor::from_dispatch(m1), Tensor::from_dispatch(m2));
        let momentum = AdaptiveMomentumState::new(time, moment_1, moment_2);
        (Tensor::from_dispatch(p), Some(AdamWState::new(momentum)))
    }

    fn to_device<const D: usize>(state: AdamWState<D>, device: &Device) -> AdamWState<D> {
        AdamW::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu_conv::kernel::tests::vals;
    use burn::module::{Module, Param};
    use burn::optim::GradientsParams;

    #[derive(Module, Debug)]
    struct Two {
        a: Param<Tensor<2>>,
        b: Param<Tensor<1>>,
    }

    /// Every compiled variant of the per-chunk loop the CPU can run gives the plain loop's bits
    /// (no contraction into fused multiply-adds), over a length that is no multiple of 16.
    #[test]
    fn simd_variants_equal_the_plain_loop() {
        let n = 1003;
        let k = Coefficients {
            b1: 0.9,
            b2: 0.999,
            f1: 0.1,
            f2: 1e-3,
            c1: 0.271,
            c2: 3e-3,
            epsilon: 1e-8,
            keep: 0.99,
            lr: 1e-3,
        };
        let g = vals(n, 5);
        type Variant = unsafe fn(bool, &mut [f32], &mut [f32], &mut [f32], &[f32], &Coefficients);
        let mut variants: Vec<(&str, Variant)> = vec![("dispatch", |f, p, a, b, g, k| update(f, p, a, b, g, k))];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                variants.push(("avx512", update_avx512));
            }
            if std::is_x86_feature_detected!("avx2") {
                variants.push(("avx2", update_avx2));
            }
        }
        for first in [true, false] {
            let run = |f: &dyn Fn(&mut [f32], &mut [f32], &mut [f32])| {
                let (mut p, mut a, mut b) =
                    (vals(n, 1), vals(n, 2), vals(n, 3).iter().map(|v| v.abs()).collect::<Vec<f32>>());
                f(&mut p, &mut a, &mut b);
                [p, a, b].concat().iter().map(|v| v.to_bits()).collect::<Vec<u32>>()
            };
            let want = run(&|p, a, b| update_body(first, p, a, b, &g, &k));
            for (name, variant) in &variants {
                // SAFETY: only the variants this CPU has were listed.
                let got = run(&|p, a, b| unsafe { variant(first, p, a, b, &g, &k) });
                assert!(got == want, "{name}, first step {first}: differs from the plain loop");
            }
        }
    }

    /// The fused optimizer and Burn's `AdamW` of the same settings over five steps of the same
    /// gradients (a parameter larger than one parallel chunk, one smaller), with and without
    /// weight decay: the parameters equal to the bit, and each one's saved state loads in the other.
    #[test]
    fn steps_equal_burns_adamw_to_the_bit() {
        let device = Device::flex().autodiff();
        for weight_decay in [0.01, 0.0] {
            let init = || Two {
                a: Param::from_tensor(Tensor::from_data(TensorData::new(vals(40_000, 1), [200, 200]), &device)),
                b: Param::from_tensor(Tensor::from_data(TensorData::new(vals(7, 2), [7]), &device)),
            };
            let burn_cfg = AdamWConfig::new().with_beta_1(0.8).with_beta_2(0.99).with_epsilon(1e-8);
            let mut burn_optim = burn_cfg.with_weight_decay(weight_decay).init();
            let mut fused_optim = FusedAdamW::new(0.8, 0.99, 1e-8, weight_decay).init();
            let (mut x, mut y) = (init(), init());
            for step in 0..5u32 {
                // The loss Σ w ⊙ param: its gradient is the fixed tensor w of this step.
                let grads = |m: &Two| {
                    let wa = Tensor::<2>::from_data(TensorData::new(vals(40_000, 10 + step), [200, 200]), &device);
                    let wb = Tensor::<1>::from_data(TensorData::new(vals(7, 20 + step), [7]), &device);
                    let loss = (m.a.val() * wa).sum() + (m.b.val() * wb).sum();
                    GradientsParams::from_grads(loss.backward(), m)
                };
                let lr = 1e-2 / (step + 1) as f64;
                let (gx, gy) = (grads(&x), grads(&y));
                x = burn_optim.step(lr, x, gx);
                y = fused_optim.step(lr, y, gy);
                for (p, q) in
                    [(x.a.val().into_data(), y.a.val().into_data()), (x.b.val().into_data(), y.b.val().into_data())]
                {
                    let (p, q) = (p.try_into_vec::<f32>().unwrap(), q.try_into_vec::<f32>().unwrap());
                    let differ = p.iter().zip(&q).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
                    assert_eq!(differ, 0, "step {step}, weight decay {weight_decay}: {differ} values differ");
                }
            }
            // The state is Burn's: the fused optimizer's record loads into Burn's and steps alike.
            let bytes = fused_optim.into_bytes().unwrap();
            let mut reloaded = AdamWConfig::new()
                .with_beta_1(0.8)
                .with_beta_2(0.99)
                .with_epsilon(1e-8)
                .with_weight_decay(weight_decay)
                .init()
                .from_bytes(bytes)
                .unwrap();
            let g = |m: &Two| {
                let loss = m.a.val().sum() + m.b.val().sum();
                GradientsParams::from_grads(loss.backward(), m)
            };
            // Both step the same parameters (the record is keyed by their ids).
            let (g1, g2) = (g(&y), g(&y));
            let (x2, y2) = (reloaded.step(1e-3, y.clone(), g1), fused_optim.step(1e-3, y, g2));
            let bits = |m: &Two| {
                m.a.val().into_data().try_into_vec::<f32>().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            };
            assert!(bits(&x2) == bits(&y2), "weight decay {weight_decay}: the reloaded state steps otherwise");
            assert!(bits(&x2) != bits(&x), "the last step moved nothing");
        }
    }
}

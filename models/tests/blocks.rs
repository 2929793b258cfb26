//! The building blocks of seed Fig. 2 against hand-computed values: weight normalisation
//! (W = V at init, per-group norms), untied biases, the residual blocks, the im2col path, the
//! half-pixel resize.

mod common;

use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use common::{max_abs_diff, randn, values};
use models::conv_block::ConvBlockConfig;
use models::conv_down_block::ConvDownBlockConfig;
use models::conv_up_block::ConvUpBlockConfig;
use models::resize::{area, bilinear, bilinear_interpolate, bilinear_matmul};
use models::rng::Rng;
use models::wn_conv_transpose2d::WnConvTranspose2dConfig;
use models::wn_conv1d::WnConv1dConfig;
use models::wn_conv2d::{ConvMethod, WnConv2d, WnConv2dConfig};

fn dev() -> Device {
    Device::flex()
}

#[test]
fn weight_norm_gives_w_equal_v_at_init() {
    let d = dev();
    let mut worst = 0.0f32;
    for (ci, co, k, g) in [(3, 8, 3, 1), (16, 32, 3, 2), (6, 6, 1, 3), (64, 8, 3, 1)] {
        let c = WnConv2dConfig::new([ci, co], k, 8).with_groups(g).with_seed(ci as u64).init(&d);
        let diff = max_abs_diff(c.weight(), c.v.val());
        let scale = values(c.v.val()).iter().fold(0.0f32, |m, x| m.max(x.abs()));
        assert!(diff <= 1e-6 * scale.max(1.0), "conv2d {ci}→{co} k{k} g{g}: |W − V| = {diff}");
        worst = worst.max(diff);
        let c = WnConv1dConfig::new([ci, co], k, 4).with_groups(g).init(&d);
        worst = worst.max(max_abs_diff(c.weight(), c.v.val()));
        let c = WnConvTranspose2dConfig::new([ci, co], k, 8).with_groups(g).init(&d);
        worst = worst.max(max_abs_diff(c.weight(), c.v.val()));
    }
    println!("max |W − V| at init over 2-D, 1-D and transposed layers: {worst:e}");
    assert!(worst <= 1e-6, "{worst}");
}

/// A 1×1 layer with hand-set parameters: V = [3, 4], g = 10 → W = 10·[3, 4]/5 = [6, 8].
#[test]
fn weight_norm_and_untied_bias_by_hand() {
    let d = dev();
    let mut c = WnConv2dConfig::new([2, 1], 1, 2).init(&d);
    c.v = Param::from_data(TensorData::new(vec![3.0f32, 4.0], [1, 2, 1, 1]), &d);
    c.g = Param::from_data(TensorData::new(vec![10.0f32], [1]), &d);
    // Untied bias: a different value per texel.
    c.bias = Param::from_data(TensorData::new(vec![0.5f32, -1.0, 2.0, 0.0], [1, 2, 2]), &d);
    assert_eq!(values(c.weight()), vec![6.0, 8.0]);
    // x channel 0 = [1, 2, 3, 4], channel 1 = [1, 1, 1, 1] (row-major 2×2).
    let x = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0, 1.0, 1.0, 1.0, 1.0], [1, 2, 2, 2]), &d);
    let want = [6.0 + 8.0 + 0.5, 12.0 + 8.0 - 1.0, 18.0 + 8.0 + 2.0, 24.0 + 8.0];
    for m in [ConvMethod::Native, ConvMethod::Im2col] {
        assert_eq!(values(c.forward_with(x.clone(), m)), want, "{m:?}");
    }
}

/// Grouped layers normalise each group on its own: groups [3, 4] and [6, 8] with g = 1 both give
/// [0.6, 0.8]; a whole-tensor norm (√125) would give [0.268, 0.358] and [0.537, 0.716].
#[test]
fn grouped_weight_norm_is_per_group() {
    let d = dev();
    let mut c = WnConv2dConfig::new([4, 2], 1, 1).with_groups(2).init(&d);
    c.v = Param::from_data(TensorData::new(vec![3.0f32, 4.0, 6.0, 8.0], [2, 2, 1, 1]), &d);
    c.g = Param::from_data(TensorData::new(vec![1.0f32, 1.0], [2]), &d);
    let w = values(c.weight());
    for (a, b) in w.iter().zip([0.6, 0.8, 0.6, 0.8]) {
        assert!((a - b).abs() < 1e-6, "{w:?}");
    }
    // Concat / split: two single-group layers ↔ this grouped one.
    let parts = c.split(2);
    assert_eq!(parts.len(), 2);
    assert_eq!(values(parts[1].v.val()), vec![6.0, 8.0]);
    let back = WnConv2d::concat(&[&parts[0], &parts[1]]);
    assert_eq!(back.groups, 2);
    assert_eq!(values(back.weight()), w);
}

#[test]
fn conv1d_by_hand() {
    // V = [1, 0, −1] with g = ‖V‖ (W = V), zero padding 1: y[t] = x[t−1] − x[t+1].
    let d = dev();
    let c = WnConv1dConfig::new([1, 1], 3, 3).init(&d);
    let mut c = c;
    c.v = Param::from_data(TensorData::new(vec![1.0f32, 0.0, -1.0], [1, 1, 3]), &d);
    c.g = Param::from_data(TensorData::new(vec![2.0f32.sqrt()], [1]), &d);
    let x = Tensor::<3>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [1, 1, 3]), &d);
    let y = values(c.forward(x));
    for (a, b) in y.iter().zip([-2.0, -2.0, 2.0]) {
        assert!((a - b).abs() < 1e-6, "{y:?}");
    }
}

#[test]
fn conv_transpose_with_unit_kernel_interleaves_zeros() {
    // Kernel 1, stride 2: out[2i, 2j] = w·x[i, j], odd positions get only the bias.
    let d = dev();
    let mut c = WnConvTranspose2dConfig::new([1, 1], 1, 4).init(&d);
    c.v = Param::from_data(TensorData::new(vec![3.0f32], [1, 1, 1, 1]), &d);
    c.g = Param::from_data(TensorData::new(vec![3.0f32], [1]), &d);
    let x = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [1, 1, 2, 2]), &d);
    let y = values(c.forward(x));
    #[rustfmt::skip]
    let want = [3.0, 0.0, 6.0, 0.0,
                0.0, 0.0, 0.0, 0.0,
                9.0, 0.0, 12.0, 0.0,
                0.0, 0.0, 0.0, 0.0];
    assert_eq!(y, want);
}

/// ConvBlock with 1×1 kernels on one texel: y = lrelu(b · lrelu(a x)) + s x.
#[test]
fn conv_block_by_hand() {
    let d = dev();
    let mut blk = ConvBlockConfig::new(1, 1, 1).with_kernel_size(1).init(&d);
    let set = |c: &mut WnConv2d, w: f32| {
        c.v = Param::from_data(TensorData::new(vec![w], [1, 1, 1, 1]), &d);
        c.g = Param::from_data(TensorData::new(vec![w.abs()], [1]), &d);
    };
    set(&mut blk.conv_a, 2.0);
    set(&mut blk.conv_b, -1.0);
    set(&mut blk.skip, 0.5);
    let x = Tensor::<4>::from_data(TensorData::new(vec![1.0f32, -1.0], [2, 1, 1, 1]), &d);
    // x = 1: lrelu(2) = 2, −2, lrelu(−2) = −0.4, + 0.5 = 0.1.
    // x = −1: lrelu(−2) = −0.4, 0.4, lrelu(0.4) = 0.4, − 0.5 = −0.1.
    let y = values(blk.forward(x));
    assert!((y[0] - 0.1).abs() < 1e-6 && (y[1] + 0.1).abs() < 1e-6, "{y:?}");
}

#[test]
fn block_shapes_and_groups() {
    let d = dev();
    let mut rng = Rng::new(1);
    let x = randn([2, 6, 16, 16], 1.0, &mut rng, &d);
    let y = ConvDownBlockConfig::new(6, 10, 16).init(&d).forward(x.clone());
    assert_eq!(y.dims(), [2, 10, 8, 8]);
    let y = ConvUpBlockConfig::new(6, 4, 32).with_groups(2).init(&d).forward(x.clone());
    assert_eq!(y.dims(), [2, 4, 32, 32]);
    // A grouped block equals its two halves run separately.
    let blk = ConvBlockConfig::new(6, 4, 16).with_groups(2).with_seed(3).init(&d);
    let halves = blk.split(2);
    let y = blk.forward(x.clone());
    let y0 = halves[0].forward(x.clone().narrow(1, 0, 3));
    let y1 = halves[1].forward(x.narrow(1, 3, 3));
    let diff = max_abs_diff(y, Tensor::cat(vec![y0, y1], 1));
    assert!(diff <= 1e-5, "{diff}");
}

/// The im2col path equals Burn's conv2d (3×3 and 1×1, stride 1 and 2, groups), forward and
/// gradients.
#[test]
fn im2col_matches_native_conv() {
    let d = dev().autodiff();
    let mut rng = Rng::new(2);
    let mut worst = (0.0f32, 0.0f32);
    for (ci, co, k, s, g, size) in [(4, 6, 3, 1, 1, 8), (4, 6, 3, 2, 2, 8), (6, 4, 1, 2, 1, 8), (8, 8, 3, 1, 4, 6)] {
        let c = WnConv2dConfig::new([ci, co], k, size / s).with_stride(s).with_groups(g).with_seed(9).init(&d);
        let x = randn([2, ci, size, size], 1.0, &mut rng, &d).require_grad();
        let yn = c.forward_with(x.clone(), ConvMethod::Native);
        let yi = c.forward_with(x.clone(), ConvMethod::Im2col);
        worst.0 = worst.0.max(max_abs_diff(yn.clone(), yi.clone()));
        let gn = yn.square().sum().backward();
        let gi = yi.square().sum().backward();
        worst.1 = worst.1.max(max_abs_diff(x.grad(&gn).unwrap(), x.grad(&gi).unwrap()));
        worst.1 = worst.1.max(max_abs_diff(c.v.val().grad(&gn).unwrap(), c.v.val().grad(&gi).unwrap()));
    }
    println!("im2col vs native: max |Δy| {:e}, max |Δgrad| {:e}", worst.0, worst.1);
    assert!(worst.0 <= 1e-5 && worst.1 <= 1e-4, "{worst:?}");
}

/// Half-pixel bilinear 2×2 → 4×4: sample points (x + ½)/2 − ½ = −¼, ¼, ¾, 1¼ clamp to 0, ¼, ¾, 1.
#[test]
fn bilinear_resize_is_half_pixel() {
    let d = dev();
    let x = Tensor::<4>::from_data(TensorData::new(vec![0.0f32, 1.0, 2.0, 3.0], [1, 1, 2, 2]), &d);
    let y = values(bilinear(x.clone(), 4));
    let f = [0.0f32, 0.25, 0.75, 1.0];
    for r in 0..4 {
        for c in 0..4 {
            let want = f[c] + 2.0 * f[r];
            assert!((y[r * 4 + c] - want).abs() < 1e-6, "({r}, {c}): {} vs {want}", y[r * 4 + c]);
        }
    }
    // Area average down: the mean of the four.
    assert_eq!(values(area(x, 1)), vec![1.5]);
}

/// The matmul form of the resize equals Burn's `interpolate` (half-pixel), forward and backward,
/// up- and down-sampling, square and odd sizes.
#[test]
fn bilinear_matmul_equals_interpolate() {
    let d = dev().autodiff();
    let mut rng = Rng::new(5);
    for (from, to) in [(2usize, 4usize), (8, 32), (16, 8), (5, 7), (32, 12)] {
        let x = randn([2, 3, from, from], 1.0, &mut rng, &d).require_grad();
        let weights = randn([2, 3, to, to], 1.0, &mut rng, &d);
        // `bilinear` on Flex is `cpu_resize`'s operation; `bilinear_matmul` what other backends run.
        for (name, ours) in [("separable", bilinear(x.clone(), to)), ("matmul", bilinear_matmul(x.clone(), to))] {
            let reference = bilinear_interpolate(x.clone(), to);
            let forward = max_abs_diff(ours.clone(), reference.clone());
            let g_ours = (ours * weights.clone()).sum().backward();
            let g_ref = (reference * weights.clone()).sum().backward();
            let backward = max_abs_diff(x.grad(&g_ours).unwrap(), x.grad(&g_ref).unwrap());
            assert!(forward <= 1e-5 && backward <= 1e-4, "{name} {from}→{to}: forward {forward}, backward {backward}");
        }
    }
}

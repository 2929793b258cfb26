//! The fused CPU operations against Burn's own composition of the same layers (a separate
//! implementation): the convolution (`models::cpu_conv`) against conv2d + bias + LeakyReLU —
//! outputs and the gradients of the input, `V`, `g` and the untied bias, over 3×3 and 1×1
//! kernels, strides 1 and 2, groups, with and without the activation — and the weighted gather
//! (`models::cpu_gather`) of `from_uv` and the Laplacian on the real meshes.

mod common;

use burn::module::Param;
use burn::tensor::activation::leaky_relu;
use burn::tensor::{Device, Tensor};
use common::{SMALL, config, layer_geometry, max_abs_diff, normal, randn, values};
use models::rng::Rng;
use models::wn_conv2d::{ConvMethod, WnConv2dConfig};

/// Relative max difference: `max |a − b| / max |b|`.
fn rel(a: Tensor<4>, b: Tensor<4>) -> f32 {
    let scale = values(b.clone()).iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-12);
    max_abs_diff(a, b) / scale
}

#[test]
fn fused_conv_matches_burn_forward_and_gradients() {
    let d = Device::flex().autodiff();
    let mut rng = Rng::new(5);
    let mut worst = [0.0f32; 5];
    // (in, out, kernel, stride, groups, size, batch)
    for (ci, co, k, s, g, size, b) in [
        (4, 6, 3, 1, 1, 8, 2),
        (4, 6, 3, 2, 2, 8, 3),
        (6, 4, 1, 1, 1, 8, 2),
        (6, 4, 1, 2, 2, 8, 1),
        (8, 8, 3, 1, 4, 6, 2),
        (3, 16, 3, 2, 1, 16, 2),
        // Rows of 128 pixels and more at stride 1: the direct convolution (on AVX-512 CPUs).
        (8, 8, 3, 1, 1, 128, 2),
        (16, 4, 3, 1, 2, 130, 1),
    ] {
        for slope in [None, Some(0.2)] {
            let mut c = WnConv2dConfig::new([ci, co], k, size / s).with_stride(s).with_groups(g).with_seed(3).init(&d);
            // A non-zero bias, so that its gradient and the activation's mask are exercised.
            c.bias = Param::from_data(normal(vec![co, size / s, size / s], 0.5, &mut rng, &d), &d);
            let x = randn([b, ci, size, size], 1.0, &mut rng, &d).require_grad();
            let target = randn([b, co, size / s, size / s], 1.0, &mut rng, &d);
            let fused = c.forward_act(x.clone(), slope, ConvMethod::Fused);
            let plain = c.forward_with(x.clone(), ConvMethod::Native);
            let plain = match slope {
                Some(a) => leaky_relu(plain, a),
                None => plain,
            };
            let what = format!("{ci}→{co} k{k} s{s} g{g} {size}² batch {b} slope {slope:?}");
            let e = rel(fused.clone(), plain.clone());
            assert!(e <= 1e-5, "{what}: output differs by {e}");
            worst[0] = worst[0].max(e);
            let loss = |y: Tensor<4>| (y * target.clone()).sum();
            let (gf, gp) = (loss(fused).backward(), loss(plain).backward());
            let pairs = [
                ("x", x.grad(&gf).unwrap(), x.grad(&gp).unwrap()),
                ("V", c.v.val().grad(&gf).unwrap(), c.v.val().grad(&gp).unwrap()),
            ];
            for (i, (name, a, r)) in pairs.into_iter().enumerate() {
                let e = rel(a, r);
                assert!(e <= 1e-4, "{what}: gradient of {name} differs by {e}");
                worst[1 + i] = worst[1 + i].max(e);
            }
            let gg = max_abs_diff(c.g.val().grad(&gf).unwrap(), c.g.val().grad(&gp).unwrap());
            let gb = max_abs_diff(c.bias.val().grad(&gf).unwrap(), c.bias.val().grad(&gp).unwrap());
            assert!(gg <= 1e-3 && gb <= 1e-4, "{what}: gradient of g differs by {gg}, of the bias by {gb}");
            worst[3] = worst[3].max(gg);
            worst[4] = worst[4].max(gb);
        }
    }
    println!(
        "fused vs Burn: output {:.1e}, ∂x {:.1e}, ∂V {:.1e} (relative); ∂g {:.1e}, ∂bias {:.1e} (absolute)",
        worst[0], worst[1], worst[2], worst[3], worst[4]
    );
}

/// Without autodiff (inference) the fused path gives Burn's values too, and a tensor that does
/// not require a gradient still gets none.
#[test]
fn fused_conv_inference_and_untracked_inputs() {
    let plain = Device::flex();
    let mut rng = Rng::new(8);
    let c = WnConv2dConfig::new([5, 7], 3, 10).with_seed(4).init(&plain);
    let x = randn([2, 5, 10, 10], 1.0, &mut rng, &plain);
    let e = rel(
        c.forward_act(x.clone(), Some(0.2), ConvMethod::Fused),
        leaky_relu(c.forward_with(x, ConvMethod::Native), 0.2),
    );
    assert!(e <= 1e-5, "inference: {e}");
    let d = plain.autodiff();
    let c = WnConv2dConfig::new([5, 7], 3, 10).with_seed(4).init(&d);
    let x = randn([2, 5, 10, 10], 1.0, &mut rng, &d); // no require_grad
    let grads = c.forward_act(x.clone(), Some(0.2), ConvMethod::Fused).sum().backward();
    assert!(x.grad(&grads).is_none());
    assert!(c.v.val().grad(&grads).is_some() && c.bias.val().grad(&grads).is_some());
}

/// `from_uv` and the uniform Laplacian of both layers (real MakeHuman body, clothing stand-in) at
/// `small`'s UV sizes: the fused gather against the select / product / sum composition, values
/// and gradients.
#[test]
fn fused_gather_matches_burn_composition() {
    let d = Device::flex().autodiff();
    let c = config(SMALL);
    let mut rng = Rng::new(12);
    for (layer, g) in layer_geometry(&c, &d).iter().enumerate() {
        let s = g.from_uv.size;
        let map = randn([2, 3, s, s], 10.0, &mut rng, &d).require_grad();
        let w = randn([2, g.from_uv.num_vertices, 3], 1.0, &mut rng, &d);
        let fused = g.from_uv.forward(map.clone());
        let plain = g.from_uv.forward_composed(map.clone());
        let e = max_abs_diff(fused.clone(), plain.clone());
        assert!(e <= 1e-4, "layer {layer} from_uv: {e}");
        // The Laplacian on the sampled vertices, so both operators' backward are exercised.
        let (lf, lp) = (g.laplacian.forward(fused), g.laplacian.forward_composed(plain));
        let e = max_abs_diff(lf.clone(), lp.clone());
        assert!(e <= 1e-4, "layer {layer} Laplacian: {e}");
        let (gf, gp) = ((lf * w.clone()).sum().backward(), (lp * w).sum().backward());
        let e = max_abs_diff(map.grad(&gf).unwrap(), map.grad(&gp).unwrap());
        assert!(e <= 1e-5, "layer {layer} gradient: {e}");
        println!("layer {layer}: fused gathers agree with Burn's composition (gradient {e:.1e})");
    }
}

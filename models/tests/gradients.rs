//! Every parameter receives a non-zero gradient from the training loss (Eq. 1 + Eq. 2 of the
//! whole two-layer avatar, tiny config, autodiff on Flex), with and without the body latent; the
//! temporal CNN from a latent regression loss.

mod common;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Gradients, Tensor};
use common::{TINY, avatar_input, config, layer_geometry, masks, randn, targets};
use models::avatar::LatentNoise;
use models::latent::standard_normal;
use models::rng::Rng;

struct GradCheck<'a> {
    grads: &'a Gradients,
    path: Vec<String>,
    missing: Vec<String>,
    zero: Vec<String>,
    count: usize,
    smallest: f32,
}

impl ModuleVisitor for GradCheck<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.count += 1;
        let name = self.path.join(".");
        match param.val().grad(self.grads) {
            None => self.missing.push(name),
            Some(g) => {
                let m: f32 = g.abs().max().into_scalar();
                if !(m > 0.0 && m.is_finite()) {
                    self.zero.push(format!("{name} ({m})"));
                }
                self.smallest = self.smallest.min(m);
            }
        }
    }
}

fn check<M: Module>(m: &M, grads: &Gradients, what: &str) {
    let mut v =
        GradCheck { grads, path: Vec::new(), missing: Vec::new(), zero: Vec::new(), count: 0, smallest: f32::INFINITY };
    m.visit(&mut v);
    println!(
        "{what}: {} parameter tensors, all with non-zero gradients (smallest max |grad| {:.1e})",
        v.count, v.smallest
    );
    assert!(v.missing.is_empty(), "{what}: no gradient for {:?}", v.missing);
    assert!(v.zero.is_empty(), "{what}: zero gradient for {:?}", v.zero);
    assert!(v.count > 50, "{what}: only {} parameters visited", v.count);
}

#[test]
fn every_avatar_parameter_gets_a_gradient() {
    let device = Device::flex().autodiff();
    for use_latent in [false, true] {
        let mut c = config(TINY);
        c.body.use_latent = use_latent;
        let avatar = c.avatar().init(&masks(&c), &device).unwrap();
        let geo = layer_geometry(&c, &device);
        let b = 2;
        let input = avatar_input(&c, b, 21, &device);
        let t = targets(&c, &geo, b, 22, &device);
        let mut rng = Rng::new(23);
        let shape = [b, c.latent.channels, c.latent.size, c.latent.size];
        let noise = LatentNoise {
            body: use_latent.then(|| standard_normal(shape, &mut rng, &device)),
            clothing: Some(standard_normal(shape, &mut rng, &device)),
        };
        let out = avatar.forward(input, Some(noise));
        // Compare posed vertices: gradients flow through LBS and from_uv too.
        let transforms = randn([b, 31, 3, 4], 0.01, &mut rng, &device)
            + Tensor::<2>::eye(3, &device)
                .pad([(0, 0), (0, 1)], burn::tensor::ops::PadMode::Constant(0.0))
                .unsqueeze_dim::<3>(0)
                .unsqueeze_dim::<4>(0);
        let loss = avatar.loss(&out, [&geo[0], &geo[1]], Some(transforms), [&t[0], &t[1]], &c.loss);
        assert_eq!(loss.body.kl.is_some(), use_latent);
        let total: f32 = loss.total.clone().into_scalar();
        let parts: f32 =
            loss.body.total.clone().into_scalar::<f32>() + loss.clothing.total.clone().into_scalar::<f32>();
        assert!((total - parts).abs() <= 1e-4 * total.abs(), "total {total} vs Eq. 1 + Eq. 2 {parts}");
        let grads = loss.total.backward();
        check(&avatar, &grads, &format!("two-layer avatar (use_latent = {use_latent})"));
    }
}

/// The texture branch past the geometry's size (16² → 256²) is trained: every parameter of the
/// avatar gets a gradient from Eq. 1 + 2 when the textures are decoded at 256².
#[test]
fn every_parameter_gets_a_gradient_with_textures_at_256() {
    let device = Device::flex().autodiff();
    let c = config(&common::tiny_fine_texture());
    let avatar = c.avatar().init(&masks(&c), &device).unwrap();
    let geo = layer_geometry(&c, &device);
    let b = 1;
    let input = avatar_input(&c, b, 31, &device);
    let t = targets(&c, &geo, b, 32, &device);
    let shape = [b, c.latent.channels, c.latent.size, c.latent.size];
    let noise = LatentNoise { body: None, clothing: Some(standard_normal(shape, &mut Rng::new(33), &device)) };
    let out = avatar.forward(input, Some(noise));
    assert_eq!(out.clothing.final_texture.dims(), [1, 3, 256, 256]);
    assert_eq!(out.clothing.decoded.geometry.dims(), [1, 3, 16, 16]);
    let loss = avatar.loss(&out, [&geo[0], &geo[1]], None, [&t[0], &t[1]], &c.loss);
    check(&avatar, &loss.total.backward(), "two-layer avatar, textures at 256²");
}

#[test]
fn every_tcn_parameter_gets_a_gradient() {
    let device = Device::flex().autodiff();
    let c = config(TINY);
    let tcn = c.tcn().init(&device);
    let mut rng = Rng::new(31);
    let target = randn([2, c.latent.channels, c.latent.size, c.latent.size], 1.0, &mut rng, &device);
    let z = tcn.forward(randn([2, 15, c.pose_dim], 0.3, &mut rng, &device));
    let grads = (z - target).square().mean().backward();
    check(&tcn, &grads, "temporal CNN");
}

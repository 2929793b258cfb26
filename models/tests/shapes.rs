//! Output shapes and parameter counts of every network for every config, against the analytic
//! summary `describe` prints; the temporal CNN for every window L of the seed's ablation.
//!
//! `tiny` and `small` run every network. The paper config's decoders (≈ 10⁸ parameters, most of
//! them untied biases at 1024², ~10 GMAC per sample) are too big for a forward on 2 CPU cores in a
//! test: their shapes and counts come from the analytic summary; what runs at the paper's size
//! (batch 1) is the temporal CNN for every L, the shadow U-Net, the clothing encoder, the body
//! decoder's conditioning (pose + face masks at 32×32) and the clothing decoder's conditioning.

mod common;

use burn::module::Module;
use burn::tensor::Device;
use common::{PAPER, QUALITY, SMALL, TINY, avatar_input, config, masks, randn, tiny_fine_texture};
use models::config::{Layer, ModelConfig};
use models::describe::{NetworkSummary, describe, summaries};
use models::masks::ConditioningMasks;
use models::rng::Rng;

const WINDOWS: [usize; 6] = [1, 3, 8, 15, 30, 60];

fn with_batch(b: usize, s: &[usize]) -> Vec<usize> {
    std::iter::once(b).chain(s.iter().copied()).collect()
}

fn summary<'a>(all: &'a [NetworkSummary], name: &str) -> &'a NetworkSummary {
    all.iter().find(|s| s.name.starts_with(name)).unwrap()
}

fn out_shape(s: &NetworkSummary, output: &str, b: usize) -> Vec<usize> {
    with_batch(b, &s.outputs.iter().find(|(n, _)| n == output).unwrap().1)
}

fn check_config(text: &str, b: usize) {
    let device = Device::flex();
    let c = config(text);
    let all = summaries(&c);
    let m = masks(&c);
    let mut rng = Rng::new(3);
    let input = avatar_input(&c, b, 4, &device);

    let body = c.body_network().init(&m, &device);
    let s = summary(&all, "body network");
    assert_eq!(body.num_params(), s.params);
    let o = body.forward(
        input.pose.clone(),
        input.face.clone(),
        input.body.geometry.clone(),
        input.body.texture.clone(),
        input.body.rays.clone(),
        None,
    );
    for (name, t) in
        [("geometry", &o.decoded.geometry), ("texture", &o.decoded.texture), ("residual", &o.decoded.residual)]
    {
        assert_eq!(t.dims().to_vec(), out_shape(s, name, b), "body {name}");
    }

    let vae = c.clothing_vae().init(&device);
    let (se, sd) = (summary(&all, "clothing encoder"), summary(&all, "clothing decoder"));
    assert_eq!((vae.encoder.num_params(), vae.decoder.num_params()), (se.params, sd.params));
    let o =
        vae.forward(input.clothing.geometry.clone(), input.clothing.texture.clone(), input.clothing.rays.clone(), None);
    let code = o.code.unwrap();
    assert_eq!(code.mu.dims().to_vec(), out_shape(se, "mu", b));
    assert_eq!(code.logvar.dims().to_vec(), out_shape(se, "logvar", b));
    assert_eq!(o.decoded.geometry.dims().to_vec(), out_shape(sd, "geometry", b));
    assert_eq!(o.decoded.residual.dims().to_vec(), out_shape(sd, "residual", b));

    for (layer, name) in [(Layer::Body, "body shadow"), (Layer::Clothing, "clothing shadow")] {
        let net = c.shadow(layer).init(&device);
        let s = summary(&all, name);
        assert_eq!(net.num_params(), s.params);
        let ao = randn([b, 1, c.shadow.ao_size, c.shadow.ao_size], 1.0, &mut rng, &device);
        let y = net.forward(ao);
        assert_eq!(y.dims().to_vec(), out_shape(s, "shadow", b));
        let v = common::values(y);
        assert!(v.iter().all(|&x| x > 0.0 && x < 1.0), "shadow in (0, 1)");
    }

    check_tcn(&c, b);

    let avatar = c.avatar().init(&m, &device).unwrap();
    let s = summary(&all, "two-layer avatar");
    assert_eq!(avatar.num_params(), s.params);
    let o = avatar.forward(input, None);
    assert_eq!(o.body.final_texture.dims().to_vec(), out_shape(s, "body final texture", b));
    assert_eq!(o.clothing.final_texture.dims().to_vec(), out_shape(s, "clothing final texture", b));
    println!("{}", describe(&c));
}

fn check_tcn(c: &ModelConfig, b: usize) {
    let device = Device::flex();
    let net = c.tcn().init(&device);
    let all = summaries(c);
    let s = summary(&all, "temporal CNN");
    assert_eq!(net.num_params(), s.params);
    let mut rng = Rng::new(8);
    for l in WINDOWS {
        let z = net.forward(randn([b, l, c.pose_dim], 0.3, &mut rng, &device));
        assert_eq!(z.dims().to_vec(), out_shape(s, "latent", b), "window {l}");
    }
}

#[test]
fn tiny_shapes_and_params() {
    check_config(TINY, 2);
}

#[test]
fn small_shapes_and_params() {
    check_config(SMALL, 1);
}

/// Geometry at 16², textures (and residuals, shadows, final textures) at 256²: every network
/// runs and matches the analytic summary; the texture branch's extra levels are real parameters.
#[test]
fn textures_decoded_finer_than_the_geometry() {
    let text = tiny_fine_texture();
    check_config(&text, 2);
    let (fine, plain) = (config(&text), config(TINY));
    assert_eq!((fine.uv_size(Layer::Body), fine.texture_size(Layer::Clothing)), (16, 256));
    let trunk = |c: &ModelConfig| c.trunk(Layer::Clothing).num_params();
    // Four ConvUpBlocks 16 → 256 and the texture and residual heads' untied biases at 256²
    // instead of 16²: at least 3 × (256² − 16²) more for each head.
    assert!(trunk(&fine) > trunk(&plain) + 2 * 3 * (256 * 256 - 16 * 16), "{} vs {}", trunk(&fine), trunk(&plain));
}

#[test]
fn quality_preset_shapes_at_batch_one() {
    let c = config(QUALITY);
    assert_eq!((c.uv_size(Layer::Body), c.texture_size(Layer::Body), c.texture_size(Layer::Clothing)), (64, 256, 256));
    check_config(QUALITY, 1);
}

#[test]
fn paper_sub_networks_at_batch_one() {
    let device = Device::flex();
    let c = config(PAPER);
    let all = summaries(&c);
    println!("{}", describe(&c));
    check_tcn(&c, 1);
    let mut rng = Rng::new(5);
    let shadow = c.shadow(Layer::Body).init(&device);
    assert_eq!(shadow.num_params(), summary(&all, "body shadow").params);
    assert_eq!(shadow.forward(randn([1, 1, 256, 256], 1.0, &mut rng, &device)).dims(), [1, 1, 1024, 1024]);
    let enc = c.encoder(Layer::Clothing).init(&device);
    assert_eq!(enc.num_params(), summary(&all, "clothing encoder").params);
    let code = enc
        .forward(randn([1, 3, 1024, 1024], 10.0, &mut rng, &device), randn([1, 3, 1024, 1024], 1.0, &mut rng, &device));
    assert_eq!(code.mu.dims(), [1, 128, 8, 8]);
    // Unlocalised (all-ones) masks stand in for the rig's, for this shape check only.
    let (g, p) = (c.grid_size, c.pose_dim);
    let ones = ConditioningMasks {
        grid: g,
        pose_dim: p,
        face_dim: 60,
        pose: vec![1.0; p * g * g],
        face: vec![1.0; 60 * g * g],
    };
    let bd = c.body_decoder();
    let cond = bd.init_conditioning(&ones, &device);
    let x = cond.forward(randn([1, p], 0.3, &mut rng, &device), randn([1, 60], 1.0, &mut rng, &device), None);
    assert_eq!(x.dims(), [1, 256, 32, 32]);
    let cd = c.clothing_decoder().init_conditioning(&device);
    assert_eq!(cd.forward(code.mu).dims(), [1, 256, 32, 32]);
    // Analytic counts of the paper decoders, for the record.
    println!(
        "paper: body decoder {} parameters ({} in its trunk), clothing decoder {}",
        bd.num_params(),
        bd.trunk.num_params(),
        c.clothing_decoder().num_params()
    );
}

#[test]
#[should_panic(expected = "window of 65 frames, accepts 1..=64")]
fn tcn_rejects_windows_longer_than_its_length() {
    let c = config(TINY);
    let device = Device::flex();
    let net = c.tcn().init(&device);
    let mut rng = Rng::new(1);
    net.forward(randn([1, 65, c.pose_dim], 0.3, &mut rng, &device));
}

/// `configs/tiny.toml` as a single-layer model: `[model] layers = "single"`, a body latent, no
/// clothing table.
fn tiny_single_layer() -> ModelConfig {
    let (head, rest) = TINY.split_once("\n[model.clothing]").unwrap();
    let (_, tail) = rest.split_once("\n[model.shadow]").unwrap();
    let text = format!("{head}\n[model.shadow]{tail}")
        .replacen("[model]\n", "[model]\nlayers = \"single\"\n", 1)
        .replacen("use_latent = false", "use_latent = true", 1);
    config(&text)
}

#[test]
fn the_single_layer_avatar_is_the_body_vae_with_a_shadow_and_its_loss_is_eq_2() {
    let device = Device::flex();
    let c = tiny_single_layer();
    assert!(c.is_single_layer());
    let m = masks(&c);
    let avatar = c.single_layer_avatar().init(&m, &device);
    // Its parts are the body network with its encoder and the body's shadow U-Net.
    let all = summaries(&c);
    let body = summary(&all, "body network");
    assert!(c.body_network().encoder.is_some());
    assert_eq!(avatar.num_params(), body.params + summary(&all, "body shadow").params);
    assert_eq!(summary(&all, "single-layer avatar").params, avatar.num_params());
    assert!(all.iter().all(|s| !s.name.contains("clothing") && !s.name.contains("two-layer")), "{all:?}");
    let b = 2;
    let input = avatar_input(&c, b, 5, &device);
    let out = avatar.forward(input.pose.clone(), input.face.clone(), input.body.clone(), None);
    assert_eq!(out.final_texture.dims().to_vec(), out_shape(body, "texture", b));
    let code = out.code.clone().unwrap();
    // Without noise the latent is μ: decoding μ gives the same maps.
    let again = avatar.decode(
        input.pose.clone(),
        input.face.clone(),
        code.mu.clone(),
        input.body.rays.clone(),
        input.body.ao.clone(),
    );
    let diff = (again.decoded.geometry.clone() - out.decoded.geometry.clone()).abs().max().into_scalar::<f32>();
    assert!(diff < 1e-6, "{diff}");
    // The loss is Eq. 2's weighted sum, with the KL of the code.
    let [geo, _] = common::layer_geometry(&c, &device);
    let targets = models::avatar::LayerTargets {
        vertices: geo.unposed(out.decoded.geometry.clone()) + 1.0,
        texture: out.normalised_texture(),
        visible: burn::tensor::Tensor::ones([b, 1, c.body.layer.uv_size, c.body.layer.uv_size], &device),
    };
    let l = avatar.loss(&out, &geo, None, &targets, &c.loss);
    let v = |t: &burn::tensor::Tensor<1>| t.clone().into_scalar::<f32>() as f64;
    // Every vertex 1 mm off in x, y and z: the geometry MSE is 1 and the Laplacian of a constant 0.
    assert!((v(&l.geometry) - 1.0).abs() < 1e-4 && v(&l.laplacian) < 1e-6 && v(&l.texture) < 1e-4, "{l:?}");
    let kl = v(l.kl.as_ref().unwrap());
    let want = c.loss.lambda_geometry * v(&l.geometry)
        + c.loss.lambda_laplacian * v(&l.laplacian)
        + c.loss.lambda_texture * v(&l.texture)
        + c.loss.lambda_kl * kl;
    assert!(kl > 0.0 && (v(&l.total) - want).abs() < 1e-4 * want.max(1.0), "{} vs {want}", v(&l.total));
}

//! The PyTorch port (`python/twolayer`) against the Burn networks: the same weights (written by
//! `train::run::weights::save`, perturbed from their initialisation so that biases and gains are not
//! their start values) and the same random inputs, decoded by both; every output's relative
//! difference `max|torch − rust| / max|rust|` must be ≤ 1e-4. For `tiny` and `small`, the
//! single-layer baseline and the temporal CNN.
//!
//! Needs a Python with numpy, safetensors and torch (`TWOLAYER_PYTHON`, default `python3`); without
//! one the tests say they were skipped, unless `TWOLAYER_REQUIRE_PYTHON=1` (as `.ci/run` sets).

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Tensor, TensorData};
use data::tensors::{HostTensor, TensorMap, write_tensors};
use models::avatar::{AvatarInput, LayerInput, LayerOutput, TextureNormalisation};
use models::config::Layer;
use models::masks::ConditioningMasks;
use models::rng::Rng;
use std::path::{Path, PathBuf};
use std::process::Command;
use train::run::config::TrainingConfig;

const BATCH: usize = 2;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The interpreter, or `None` (skipped) when it lacks the packages.
fn python() -> Option<String> {
    let python = std::env::var("TWOLAYER_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import numpy, safetensors, torch"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(python);
    }
    let required = std::env::var("TWOLAYER_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    assert!(!required, "{python} cannot import numpy, safetensors and torch, and TWOLAYER_REQUIRE_PYTHON=1");
    eprintln!("skipped: {python} cannot import numpy, safetensors and torch (set TWOLAYER_PYTHON)");
    None
}

/// Adds `0.1 · ε` to every parameter (gains and untied biases leave their start values).
struct Perturb(Rng);

impl ModuleMapper for Perturb {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let rng = &mut self.0;
        param.map(|t| {
            let (shape, device) = (t.dims(), t.device());
            let n = shape.iter().product();
            let noise: Vec<f32> = rng.normal_vec(n).into_iter().map(|e| 0.1 * e).collect();
            t + Tensor::from_data(TensorData::new(noise, shape), &device)
        })
    }
}

/// Named tensors for the io file.
#[derive(Default)]
struct Io(TensorMap);

impl Io {
    fn add<const D: usize>(&mut self, name: &str, t: &Tensor<D>) {
        let values: Vec<f32> = t.clone().into_data().try_into_vec().unwrap();
        self.0.insert(name.into(), HostTensor::f32(&t.dims(), &values));
    }

    fn layer_out(&mut self, prefix: &str, out: &LayerOutput) {
        self.add(&format!("{prefix}.geometry"), &out.decoded.geometry);
        self.add(&format!("{prefix}.texture"), &out.decoded.texture);
        self.add(&format!("{prefix}.residual"), &out.decoded.residual);
        self.add(&format!("{prefix}.shadow"), &out.shadow);
        self.add(&format!("{prefix}.final_texture"), &out.final_texture);
    }

    fn layer_in(&mut self, prefix: &str, l: &LayerInput) {
        self.add(&format!("{prefix}geometry"), &l.geometry);
        self.add(&format!("{prefix}texture"), &l.texture);
        self.add(&format!("{prefix}rays"), &l.rays);
        self.add(&format!("{prefix}ao"), &l.ao);
    }

    fn write(&self, path: &Path) {
        write_tensors(path, &self.0).unwrap();
    }
}

fn random(rng: &mut Rng, shape: [usize; 4], scale: f32, device: &Device) -> Tensor<4> {
    let v = rng.normal_vec(shape.iter().product()).into_iter().map(|x| x * scale).collect::<Vec<_>>();
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn config(name: &str) -> TrainingConfig {
    TrainingConfig::load(&root().join("configs").join(name)).unwrap()
}

/// Masks with about a third of the texels on, per parameter.
fn masks(cfg: &TrainingConfig, rng: &mut Rng) -> ConditioningMasks {
    let m = &cfg.model;
    let g = m.grid_size;
    let mut on = |n: usize| (0..n).map(|_| if rng.uniform() < 0.33 { 1.0 } else { 0.0 }).collect();
    ConditioningMasks {
        grid: g,
        pose_dim: m.pose_dim,
        face_dim: m.face_dim,
        pose: on(m.pose_dim * g * g),
        face: on(m.face_dim * g * g),
    }
}

fn layer_input(rng: &mut Rng, s: usize, t: usize, a: usize, device: &Device) -> LayerInput {
    LayerInput {
        geometry: random(rng, [BATCH, 3, s, s], 5.0, device),
        texture: random(rng, [BATCH, 3, t, t], 1.0, device),
        rays: random(rng, [BATCH, 3, t, t], 0.5, device),
        ao: random(rng, [BATCH, 1, a, a], 0.3, device).abs(),
    }
}

/// Runs the port on the files; returns the largest relative difference it printed.
fn compare(python: &str, dir: &Path, outputs: usize) -> f64 {
    let out = Command::new(python)
        .args(["-m", "twolayer.parity", "weights"])
        .arg(dir.join(train::run::weights::FILE))
        .arg(dir.join("io.safetensors"))
        .env("PYTHONPATH", root().join("python"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let diffs: serde_json::Value =
        serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: stdout {stdout}, stderr {stderr}"));
    assert!(out.status.success(), "differences beyond 1e-4 or an error: {diffs}\n{stderr}");
    let diffs = diffs.as_object().unwrap();
    assert_eq!(diffs.len(), outputs, "{diffs:?}");
    diffs.values().map(|v| v.as_f64().unwrap()).fold(0.0, f64::max)
}

fn two_layer(name: &str) {
    let Some(python) = python() else { return };
    let device = Device::flex();
    let cfg = config(name);
    let mut rng = Rng::new(7);
    let masks = masks(&cfg, &mut rng);
    let avatar = cfg.model.avatar().init(&masks, &device).unwrap().with_texture_statistics([
        TextureNormalisation::new([110.0, 100.0, 95.0], [40.0, 35.0, 30.0]),
        TextureNormalisation::new([60.0, 80.0, 120.0], [20.0, 25.0, 45.0]),
    ]);
    let avatar = avatar.map(&mut Perturb(Rng::new(11)));
    let m = &cfg.model;
    let a = m.shadow.ao_size;
    let input = AvatarInput {
        pose: random(&mut rng, [BATCH, m.pose_dim, 1, 1], 0.5, &device).reshape([BATCH, m.pose_dim]),
        face: random(&mut rng, [BATCH, m.face_dim, 1, 1], 0.5, &device).reshape([BATCH, m.face_dim]),
        body: layer_input(&mut rng, m.body.layer.uv_size, m.texture_size(Layer::Body), a, &device),
        clothing: layer_input(&mut rng, m.clothing.uv_size, m.texture_size(Layer::Clothing), a, &device),
    };
    let mut io = Io::default();
    io.add("in.pose", &input.pose);
    io.add("in.face", &input.face);
    io.layer_in("in.body.", &input.body);
    io.layer_in("in.clothing.", &input.clothing);
    let out = avatar.forward(input, None);
    io.layer_out("out.body", &out.body);
    io.layer_out("out.clothing", &out.clothing);
    let code = out.clothing.code.as_ref().unwrap();
    io.add("out.clothing.mu", &code.mu);
    io.add("out.clothing.logvar", &code.logvar);
    let dir = tempfile::tempdir().unwrap();
    train::run::weights::save(
        &avatar,
        &train::run::weights::network_json(&cfg.model.avatar()),
        &dir.path().join(train::run::weights::FILE),
    )
    .unwrap();
    io.write(&dir.path().join("io.safetensors"));
    let worst = compare(&python, dir.path(), 12);
    eprintln!("{name}: largest relative difference {worst:.2e}");
}

#[test]
fn the_pytorch_port_decodes_tiny_as_burn_does() {
    two_layer("tiny.toml");
}

#[test]
fn the_pytorch_port_decodes_small_as_burn_does() {
    two_layer("small.toml");
}

/// 64² geometry, 256² textures: the texture branch.
#[test]
fn the_pytorch_port_decodes_quality_as_burn_does() {
    two_layer("quality.toml");
}

#[test]
fn the_pytorch_port_decodes_the_single_layer_baseline_and_the_temporal_cnn_as_burn_does() {
    let Some(python) = python() else { return };
    let device = Device::flex();
    let cfg = config("single-layer.toml");
    let mut rng = Rng::new(5);
    let masks = masks(&cfg, &mut rng);
    let single = cfg.model.single_layer_avatar();
    let avatar = single
        .init(&masks, &device)
        .with_texture_statistics(TextureNormalisation::new([90.0, 95.0, 100.0], [30.0, 31.0, 32.0]))
        .map(&mut Perturb(Rng::new(3)));
    let m = &cfg.model;
    let pose = random(&mut rng, [BATCH, m.pose_dim, 1, 1], 0.5, &device).reshape([BATCH, m.pose_dim]);
    let face = random(&mut rng, [BATCH, m.face_dim, 1, 1], 0.5, &device).reshape([BATCH, m.face_dim]);
    let layer = layer_input(&mut rng, m.body.layer.uv_size, m.texture_size(Layer::Body), m.shadow.ao_size, &device);
    let mut io = Io::default();
    io.add("in.pose", &pose);
    io.add("in.face", &face);
    io.layer_in("in.", &layer);
    let out = avatar.forward(pose, face, layer, None);
    io.layer_out("out", &out);
    let code = out.code.as_ref().unwrap();
    io.add("out.mu", &code.mu);
    io.add("out.logvar", &code.logvar);
    let dir = tempfile::tempdir().unwrap();
    train::run::weights::save(
        &avatar,
        &train::run::weights::network_json(&single),
        &dir.path().join(train::run::weights::FILE),
    )
    .unwrap();
    io.write(&dir.path().join("io.safetensors"));
    eprintln!("single layer: largest relative difference {:.2e}", compare(&python, dir.path(), 7));

    // The temporal CNN over a window shorter than its length (the oldest pose repeated).
    let tcn_cfg = cfg.model.tcn();
    let tcn = tcn_cfg.init(&device).map(&mut Perturb(Rng::new(9)));
    let window = tcn.length - 3;
    let poses = random(&mut rng, [BATCH, window, m.pose_dim, 1], 0.5, &device).reshape([BATCH, window, m.pose_dim]);
    let mut io = Io::default();
    io.add("in.poses", &poses);
    io.add("out.latent", &tcn.forward(poses));
    let dir = tempfile::tempdir().unwrap();
    train::run::weights::save(
        &tcn,
        &train::run::weights::network_json(&tcn_cfg),
        &dir.path().join(train::run::weights::FILE),
    )
    .unwrap();
    io.write(&dir.path().join("io.safetensors"));
    eprintln!("temporal CNN: relative difference {:.2e}", compare(&python, dir.path(), 1));
}

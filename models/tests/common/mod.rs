//! Shared by the integration tests: configs, the real MakeHuman body and its masks, a clothing
//! stand-in (a torso sub-mesh of the body topology with the body's UVs and weights) and
//! deterministic inputs.
#![allow(dead_code)]

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use geometry::body::BodyModel;
use geometry::uv::UvMapping;
use models::avatar::{AvatarInput, LayerInput, LayerTargets};
use models::config::{Layer, ModelConfig};
use models::layer_geometry::LayerGeometry;
use models::masks::ConditioningMasks;
use models::rng::Rng;
use models::synthetic::StandInClothing;
use std::path::PathBuf;
use std::sync::OnceLock;

pub const TINY: &str = include_str!("../../../configs/tiny.toml");
pub const SMALL: &str = include_str!("../../../configs/small.toml");
pub const PAPER: &str = include_str!("../../../configs/paper.toml");
pub const QUALITY: &str = include_str!("../../../configs/quality.toml");

/// `configs/tiny.toml` with each layer's texture branch going on to 256² (geometry stays 16²):
/// the quality preset's shape at the tiny widths.
pub fn tiny_fine_texture() -> String {
    let mut doc: toml::Table = TINY.parse().unwrap();
    let model = doc.get_mut("model").and_then(|m| m.as_table_mut()).unwrap();
    for layer in ["body", "clothing"] {
        let t = model.get_mut(layer).and_then(|l| l.as_table_mut()).unwrap();
        let ints = |v: &[i64]| toml::Value::Array(v.iter().map(|&x| toml::Value::Integer(x)).collect());
        t.insert("texture_size".into(), toml::Value::Integer(256));
        t.insert("texture_channels".into(), ints(&[4, 4, 4, 4]));
        t.insert("view_channels".into(), ints(&[8, 4, 4, 4, 4, 4]));
    }
    toml::to_string(&doc).unwrap()
}

pub fn config(text: &str) -> ModelConfig {
    ModelConfig::from_toml_str(text).expect("config parses")
}

pub fn asset(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/assets")).join(rel)
}

pub fn body() -> &'static BodyModel {
    static BODY: OnceLock<BodyModel> = OnceLock::new();
    BODY.get_or_init(|| {
        BodyModel::load(
            &asset("makehuman/base.obj"),
            &asset("makehuman/rigs/rig.cmu_mb.json"),
            &asset("makehuman/rigs/weights.cmu_mb.json"),
        )
        .expect("committed body assets load")
    })
}

pub fn body_mapping(size: usize) -> UvMapping {
    let b = body();
    UvMapping::new(&b.mesh.faces, b.mesh.num_vertices(), &b.uv, size, size).expect("body UV mapping")
}

/// Raster the tests compute masks at (a multiple of every config's grid).
pub const MASK_RASTER: usize = 128;

pub fn masks(config: &ModelConfig) -> ConditioningMasks {
    let b = body();
    ConditioningMasks::from_skinning(
        &body_mapping(MASK_RASTER),
        &b.weights,
        &b.rig,
        config.pose_dim,
        config.face_dim,
        config.grid_size,
        &config.masks,
    )
    .expect("masks of the real body")
}

/// Upper-clothing stand-in (`models::synthetic`): the vertices whose weight on the torso and arm
/// joints sums above ½.
pub fn clothing() -> &'static StandInClothing {
    static CLOTHING: OnceLock<StandInClothing> = OnceLock::new();
    CLOTHING.get_or_init(|| StandInClothing::new(body()).expect("clothing stand-in"))
}

pub fn clothing_mapping(size: usize) -> UvMapping {
    let c = clothing();
    UvMapping::new(&c.sub.mesh.faces, c.sub.mesh.num_vertices(), &c.layout, size, size).expect("clothing UV mapping")
}

/// Both layers' geometry operators at the config's UV sizes.
pub fn layer_geometry(config: &ModelConfig, device: &Device) -> [LayerGeometry; 2] {
    let b = body();
    let StandInClothing { sub, weights, .. } = clothing();
    let j = b.rig.len();
    [
        LayerGeometry::new(
            &b.mesh,
            &body_mapping(config.uv_size(Layer::Body)),
            &b.mesh.positions,
            &b.weights,
            j,
            device,
        ),
        LayerGeometry::new(
            &sub.mesh,
            &clothing_mapping(config.uv_size(Layer::Clothing)),
            &sub.mesh.positions,
            weights,
            j,
            device,
        ),
    ]
}

pub fn normal(shape: Vec<usize>, std: f64, rng: &mut Rng, device: &Device) -> TensorData {
    let n = shape.iter().product();
    let _ = device;
    TensorData::new(rng.normal_vec(n).into_iter().map(|x| x * std as f32).collect::<Vec<f32>>(), shape)
}

pub fn randn<const D: usize>(shape: [usize; D], std: f64, rng: &mut Rng, device: &Device) -> Tensor<D> {
    Tensor::from_data(normal(shape.to_vec(), std, rng, device), device)
}

pub fn rand01<const D: usize>(shape: [usize; D], rng: &mut Rng, device: &Device) -> Tensor<D> {
    let n = shape.iter().product();
    Tensor::from_data(TensorData::new((0..n).map(|_| rng.uniform() as f32).collect::<Vec<_>>(), shape), device)
}

/// Unit ray directions.
pub fn rays(b: usize, s: usize, rng: &mut Rng, device: &Device) -> Tensor<4> {
    let mut v = Vec::with_capacity(b * 3 * s * s);
    let raw = rng.normal_vec(b * 3 * s * s);
    for bi in 0..b {
        for t in 0..s * s {
            let d: Vec<f32> = (0..3).map(|c| raw[bi * 3 * s * s + c * s * s + t]).collect();
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-6);
            v.push(d.iter().map(|x| x / n).collect::<Vec<_>>());
        }
    }
    let mut data = vec![0.0f32; b * 3 * s * s];
    for bi in 0..b {
        for t in 0..s * s {
            for c in 0..3 {
                data[bi * 3 * s * s + c * s * s + t] = v[bi * s * s + t][c];
            }
        }
    }
    Tensor::from_data(TensorData::new(data, [b, 3, s, s]), device)
}

pub fn layer_input(config: &ModelConfig, layer: Layer, b: usize, rng: &mut Rng, device: &Device) -> LayerInput {
    let (s, t) = (config.uv_size(layer), config.texture_size(layer));
    let a = config.shadow.ao_size;
    LayerInput {
        geometry: randn([b, 3, s, s], 10.0, rng, device),
        texture: rand01([b, 3, t, t], rng, device),
        rays: rays(b, t, rng, device),
        ao: rand01([b, 1, a, a], rng, device),
    }
}

pub fn avatar_input(config: &ModelConfig, b: usize, seed: u64, device: &Device) -> AvatarInput {
    let mut rng = Rng::new(seed);
    AvatarInput {
        pose: randn([b, config.pose_dim], 0.3, &mut rng, device),
        face: randn([b, config.face_dim], 1.0, &mut rng, device),
        body: layer_input(config, Layer::Body, b, &mut rng, device),
        clothing: layer_input(config, Layer::Clothing, b, &mut rng, device),
    }
}

/// Targets: the layers' rest vertices plus noise, random textures, a random visibility mask.
pub fn targets(
    config: &ModelConfig,
    geo: &[LayerGeometry; 2],
    b: usize,
    seed: u64,
    device: &Device,
) -> [LayerTargets; 2] {
    let mut rng = Rng::new(seed);
    let mut t = |layer: Layer, g: &LayerGeometry| {
        let s = config.texture_size(layer);
        let v = g.from_uv.num_vertices;
        let vertices = g.mean.clone().unsqueeze_dim::<3>(0).expand([b, v, 3]) + randn([b, v, 3], 5.0, &mut rng, device);
        let visible = rand01::<4>([b, 1, s, s], &mut rng, device).greater_elem(0.3).float();
        LayerTargets { vertices, texture: rand01([b, 3, s, s], &mut rng, device), visible }
    };
    [t(Layer::Body, &geo[0]), t(Layer::Clothing, &geo[1])]
}

pub fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    let a: Vec<f32> = a.into_data().try_into_vec::<f32>().unwrap();
    let b: Vec<f32> = b.into_data().try_into_vec::<f32>().unwrap();
    assert_eq!(a.len(), b.len());
    a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

/// Every float parameter's path and values.
#[derive(Default)]
pub struct Collect {
    pub path: Vec<String>,
    pub params: Vec<(String, Vec<usize>)>,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.params.push((self.path.join("."), param.dims().to_vec()));
    }
}

pub fn param_paths<M: Module>(m: &M) -> Vec<(String, Vec<usize>)> {
    let mut c = Collect::default();
    m.visit(&mut c);
    c.params
}

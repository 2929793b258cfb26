//! A two-layer training step of a config's real sizes on random data, for benchmarks
//! (`twolayer bench-step`, `cargo bench -p twolayer-models`) and the PyTorch reference
//! (`../shared/bench/torch_small_step.py` builds the same sizes).
//!
//! The clothing layer is a stand-in of the registration's: the body's vertices skinned mostly
//! (> 0.5) to the torso and the upper arms, with the body's UVs and weights (1,904 vertices on
//! the MakeHuman body, against 1,904 in the demo's registered clothing template).

use crate::avatar::{AvatarInput, LayerInput, LayerTargets, TwoLayerAvatar, TwoLayerAvatarConfig};
use crate::config::{Layer, ModelConfig};
use crate::layer_geometry::LayerGeometry;
use crate::masks::ConditioningMasks;
use crate::rng::{Rng, derive_seed};
use burn::tensor::{Device, Tensor, TensorData};
use geometry::body::BodyModel;
use geometry::mesh::SubMesh;
use geometry::rig::SkinWeights;
use geometry::uv::{UvLayout, UvMapping};
use rayon::prelude::*;

/// The joints whose skin makes the clothing stand-in.
const UPPER_BODY: [&str; 7] = ["LowerBack", "Spine", "Spine1", "LeftShoulder", "RightShoulder", "LeftArm", "RightArm"];

/// The clothing stand-in: a sub-mesh of the body with its weights and UV layout.
pub struct StandInClothing {
    /// The part of the body mesh kept, with the maps between its and the body's indices.
    pub sub: SubMesh,
    /// The kept vertices' skinning weights.
    pub weights: SkinWeights,
    /// The body's UVs with the kept faces' UV indices.
    pub layout: UvLayout,
}

impl StandInClothing {
    /// The stand-in of `body`: its vertices skinned more than half to the upper-body joints;
    /// errors name a joint the rig lacks.
    pub fn new(body: &BodyModel) -> Result<StandInClothing, String> {
        let joints = UPPER_BODY
            .iter()
            .map(|n| body.rig.index(n).ok_or_else(|| format!("the rig has no joint '{n}'")))
            .collect::<Result<Vec<usize>, String>>()?;
        let keep: Vec<bool> = (0..body.mesh.num_vertices())
            .map(|v| body.weights.of(v).filter(|(j, _)| joints.contains(j)).map(|(_, w)| w).sum::<f32>() > 0.5)
            .collect();
        let sub = body.mesh.submesh_by_vertices(&keep);
        let weights = body.weights.subset(&sub.vertex_to_parent);
        let layout = UvLayout {
            uvs: body.uv.uvs.clone(),
            face_uvs: sub.face_to_parent.iter().map(|&f| body.uv.face_uvs[f as usize]).collect(),
        };
        Ok(StandInClothing { sub, weights, layout })
    }
}

/// Values per parallel chunk of [`randn`] and [`rand01`].
const CHUNK: usize = 1 << 14;

/// `n` values, chunk by chunk in parallel, each chunk from its own stream derived from one draw
/// of `rng` (benchmark data: a fresh batch every step costs little, as in the PyTorch reference).
fn parallel_values(n: usize, rng: &mut Rng, fill: impl Fn(&mut Rng, &mut [f32]) + Sync) -> Vec<f32> {
    let base = rng.next_u64();
    let mut out = vec![0.0f32; n];
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(i, chunk)| fill(&mut Rng::new(derive_seed(base, i as u64)), chunk));
    out
}

/// Normal samples `× std` (Box–Muller, both values of each pair).
pub fn randn<const D: usize>(shape: [usize; D], std: f32, rng: &mut Rng, device: &Device) -> Tensor<D> {
    let values = parallel_values(shape.iter().product(), rng, |r, chunk| {
        for pair in chunk.chunks_mut(2) {
            let radius = (-2.0 * (1.0 - r.uniform()).ln()).sqrt() * std as f64;
            let (sin, cos) = (std::f64::consts::TAU * r.uniform()).sin_cos();
            pair[0] = (radius * cos) as f32;
            if let Some(second) = pair.get_mut(1) {
                *second = (radius * sin) as f32;
            }
        }
    });
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Uniform samples in [0, 1).
pub fn rand01<const D: usize>(shape: [usize; D], rng: &mut Rng, device: &Device) -> Tensor<D> {
    let values = parallel_values(shape.iter().product(), rng, |r, chunk| {
        chunk.iter_mut().for_each(|v| *v = r.uniform() as f32);
    });
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// One layer's encoder inputs: geometry (σ 10 mm), texture, unit-ish rays, AO.
pub fn layer_input(c: &ModelConfig, layer: Layer, b: usize, rng: &mut Rng, d: &Device) -> LayerInput {
    let (s, t, a) = (c.uv_size(layer), c.texture_size(layer), c.shadow.ao_size);
    LayerInput {
        geometry: randn([b, 3, s, s], 10.0, rng, d),
        texture: rand01([b, 3, t, t], rng, d),
        rays: randn([b, 3, t, t], 0.577, rng, d),
        ao: rand01([b, 1, a, a], rng, d),
    }
}

/// A batch of both layers' inputs with pose and face vectors.
pub fn avatar_input(c: &ModelConfig, b: usize, rng: &mut Rng, d: &Device) -> AvatarInput {
    AvatarInput {
        pose: randn([b, c.pose_dim], 0.3, rng, d),
        face: randn([b, c.face_dim], 1.0, rng, d),
        body: layer_input(c, Layer::Body, b, rng, d),
        clothing: layer_input(c, Layer::Clothing, b, rng, d),
    }
}

/// The two-layer step's fixed parts: masks, both layers' geometry, the avatar.
pub struct SyntheticStep {
    /// The model config the step was built from.
    pub config: ModelConfig,
    /// The body conditioning's UV masks (from the body's skinning weights).
    pub masks: ConditioningMasks,
    /// Body and clothing stand-in geometry (UV → vertices, LBS, Laplacian).
    pub geometry: [LayerGeometry; 2],
    /// Samples per batch.
    pub batch: usize,
}

impl SyntheticStep {
    /// `config`'s avatar on the real body and the clothing stand-in, batches of `batch`.
    pub fn new(config: &ModelConfig, body: &BodyModel, batch: usize, device: &Device) -> Result<SyntheticStep, String> {
        let c = config;
        let mapping = |faces, n, layout, s| UvMapping::new(faces, n, layout, s, s).map_err(|e| e.to_string());
        let m = mapping(&body.mesh.faces, body.mesh.num_vertices(), &body.uv, 128)?;
        let masks = ConditioningMasks::from_skinning(
            &m,
            &body.weights,
            &body.rig,
            c.pose_dim,
            c.face_dim,
            c.grid_size,
            &c.masks,
        )
        .map_err(|e| e.to_string())?;
        let cl = StandInClothing::new(body)?;
        let (sb, sc) = (c.uv_size(Layer::Body), c.uv_size(Layer::Clothing));
        let mb = mapping(&body.mesh.faces, body.mesh.num_vertices(), &body.uv, sb)?;
        let mc = mapping(&cl.sub.mesh.faces, cl.sub.mesh.num_vertices(), &cl.layout, sc)?;
        let j = body.rig.len();
        let geometry = [
            LayerGeometry::new(&body.mesh, &mb, &body.mesh.positions, &body.weights, j, device),
            LayerGeometry::new(&cl.sub.mesh, &mc, &cl.sub.mesh.positions, &cl.weights, j, device),
        ];
        Ok(SyntheticStep { config: c.clone(), masks, geometry, batch })
    }

    /// The avatar's network config (grouped or not as `grouped` says).
    pub fn avatar_config(&self, grouped: bool) -> TwoLayerAvatarConfig {
        let mut cfg = self.config.avatar();
        cfg.decoder.grouped = grouped;
        cfg
    }

    /// The avatar of [`avatar_config`](Self::avatar_config).
    pub fn avatar(&self, grouped: bool, device: &Device) -> Result<TwoLayerAvatar, String> {
        self.avatar_config(grouped).init(&self.masks, device).map_err(|e| e.to_string())
    }

    /// Targets: the mean vertices + N(0, 5 mm), random textures, 70 % of texels visible.
    pub fn targets(&self, rng: &mut Rng, d: &Device) -> [LayerTargets; 2] {
        let b = self.batch;
        let mut t = |layer: Layer, g: &LayerGeometry| {
            let s = self.config.texture_size(layer);
            let v = g.from_uv.num_vertices;
            LayerTargets {
                vertices: g.mean.clone().unsqueeze_dim::<3>(0).expand([b, v, 3]) + randn([b, v, 3], 5.0, rng, d),
                texture: rand01([b, 3, s, s], rng, d),
                visible: rand01::<4>([b, 1, s, s], rng, d).greater_elem(0.3).float(),
            }
        };
        [t(Layer::Body, &self.geometry[0]), t(Layer::Clothing, &self.geometry[1])]
    }

    /// Eq. (1) + Eq. (2) of `net` on a fresh random batch (decoding `z = μ`).
    pub fn loss(&self, net: &TwoLayerAvatar, rng: &mut Rng, d: &Device) -> Tensor<1> {
        let i = avatar_input(&self.config, self.batch, rng, d);
        let t = self.targets(rng, d);
        let o = net.forward(i, None);
        let g = &self.geometry;
        net.loss(&o, [&g[0], &g[1]], None, [&t[0], &t[1]], &self.config.loss).total
    }
}

/// Peak resident set of this process (`VmHWM` of `/proc/self/status`), MB; NaN where unknown.
pub fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|k| k.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Process CPU time (user + system, all threads) in ms, from `/proc/self/stat` (10 ms ticks).
pub fn process_cpu_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i - 3).and_then(|x| x.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (ticks(14) + ticks(15)) * 10.0
}

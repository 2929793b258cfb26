//! `twolayer export-weights`: `model.safetensors` ([`crate::run::weights`]) for the checkpoints and
//! temporal CNNs of a run trained before checkpoints carried one, and `twolayer decode`: one
//! dataset sample decoded by a run's avatar, its maps written as safetensors (for comparing
//! another implementation, such as the Python package's, with the Rust one).

use crate::run::batcher::{AvatarBatcher, AvatarDataset, Split};
use crate::run::checkpoint;
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use crate::run::folder::{load_module, load_trained, run_config, run_dataset};
use crate::run::weights::{self, Exportable};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::tensor::{Device, Tensor};
use data::tensors::{HostTensor, TensorMap, write_tensors};
use models::rng::derive_seed;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What `twolayer export-weights` wrote.
#[derive(Debug, Serialize)]
pub struct ExportSummary {
    /// Files written.
    pub written: Vec<PathBuf>,
    /// Checkpoints and temporal CNNs that already had theirs.
    pub present: usize,
}

fn export_one<M: Exportable>(
    model: &dyn Fn() -> Result<M, TrainError>,
    network: &str,
    dir: &Path,
    manifest: bool,
    s: &mut ExportSummary,
) -> Result<(), TrainError> {
    let out = dir.join(weights::FILE);
    if out.is_file() {
        s.present += 1;
        return Ok(());
    }
    let m = load_module(model()?, &dir.join("model.bpk"))?;
    weights::save(&m, network, &out)?;
    if manifest {
        checkpoint::add_to_manifest(dir, weights::FILE)?;
    }
    s.written.push(out);
    Ok(())
}

/// Writes `model.safetensors` into every checkpoint of `run` (and of `run/inverse`) and every
/// temporal-CNN folder that lacks one; the checkpoints' manifests list the new files.
pub fn export_run(run: &Path, device: &Device) -> Result<ExportSummary, TrainError> {
    let mut s = ExportSummary { written: Vec::new(), present: 0 };
    export_checkpoints(run, device, &mut s)?;
    if checkpoint::latest(&run.join("inverse")).is_some() {
        export_checkpoints(&run.join("inverse"), device, &mut s)?;
    }
    let cfg = run_config(run)?;
    let tcns = std::fs::read_dir(run.join("tcn"))
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().join("model.bpk").is_file());
    for e in tcns {
        let name = e.file_name().to_string_lossy().into_owned();
        // `LNN` (seed 0) or `LNN-seedK` (tcn::seeded_dir).
        let mut tcn = cfg.model.tcn();
        if let Some(k) = name.split_once("-seed").and_then(|(_, k)| k.parse::<u64>().ok()) {
            tcn.seed = derive_seed(tcn.seed, k);
        }
        let init = || Ok(tcn.init(device));
        export_one(&init, &weights::network_json(&tcn), &e.path(), false, &mut s)?;
    }
    Ok(s)
}

fn export_checkpoints(run: &Path, device: &Device, s: &mut ExportSummary) -> Result<(), TrainError> {
    let cfg = run_config(run)?;
    let checkpoints = checkpoint::list(run);
    if checkpoints.is_empty() {
        return Err(TrainError::invalid(run, "no complete checkpoint to export"));
    }
    let (_, ctx) = run_dataset(run, &cfg, device)?;
    for (_, dir) in checkpoints {
        checkpoint::verify(&dir)?;
        if cfg.model.is_single_layer() {
            let init = || Ok(ctx.init_single_layer(&cfg, device));
            export_one(&init, &weights::network_json(&cfg.model.single_layer_avatar()), &dir, true, s)?;
        } else {
            let init = || Ok(ctx.init_avatar(&cfg, device)?);
            export_one(&init, &weights::network_json(&cfg.model.avatar()), &dir, true, s)?;
        }
    }
    Ok(())
}

/// What `twolayer decode` wrote.
#[derive(Debug, Serialize)]
pub struct DecodeSummary {
    /// The dataset frame decoded.
    pub frame: usize,
    /// The dataset camera's name.
    pub camera: String,
    /// The safetensors file written.
    pub out: PathBuf,
    /// The tensors written, by name.
    pub tensors: Vec<String>,
}

/// Decodes dataset frame `frame` seen from camera index `camera` with the last checkpoint of
/// `run` (encoder-driven, z = μ) and writes the network's inputs (`in.*`) and per layer the
/// maps (`out.body.geometry` mm, `texture`, `residual`, `shadow`, `final_texture` 0–255) to
/// `out` as safetensors.
pub fn decode_sample(
    run: &Path,
    frame: usize,
    camera: usize,
    out: &Path,
    device: &Device,
) -> Result<DecodeSummary, TrainError> {
    let (_, model, ds, ctx) = load_trained(run, device)?;
    let (m, root) = (ds.manifest.clone(), ds.root.clone());
    let frame_index = m.frames.iter().position(|&f| f == frame).ok_or_else(|| {
        TrainError::value(
            "--frame",
            format!(
                "{frame} is not a frame of {} ({} frames, {}…{})",
                root.display(),
                m.frames.len(),
                m.frames.first().unwrap_or(&0),
                m.frames.last().unwrap_or(&0)
            ),
        )
    })?;
    let camera_name = m.cameras.get(camera).cloned().ok_or_else(|| {
        TrainError::value(
            "--camera",
            format!("{camera} is not a camera index of {} (0..{})", root.display(), m.cameras.len()),
        )
    })?;
    let cameras = m.cameras.len();
    let all = AvatarDataset::new(std::sync::Arc::new(ds), Split::All);
    let item = all.get(frame_index * cameras + camera).map_err(TrainError::sample)?;
    let batch = AvatarBatcher { shapes: ctx.shapes.clone() }.batch(vec![item], device);
    let input = AvatarContext::input(&batch);
    let (mut names, mut tensors) = (Vec::new(), TensorMap::new());
    let mut add = |name: String, t: &Tensor<4>| {
        let (name, shape, values) = weights::tensor(&name, t);
        tensors.insert(name.clone(), HostTensor::f32(&shape, &values));
        names.push(name);
    };
    add("in.pose".into(), &input.pose.clone().unsqueeze_dims(&[2, 3]));
    add("in.face".into(), &input.face.clone().unsqueeze_dims(&[2, 3]));
    for (layer, l) in [("body", &input.body), ("clothing", &input.clothing)] {
        for (k, t) in [("geometry", &l.geometry), ("texture", &l.texture), ("rays", &l.rays), ("ao", &l.ao)] {
            add(format!("in.{layer}.{k}"), t);
        }
    }
    let decoded = model.forward(input, None);
    for (layer, o) in [("body", &decoded.body), ("clothing", &decoded.clothing)] {
        let d = &o.decoded;
        let maps = [("geometry", &d.geometry), ("texture", &d.texture), ("residual", &d.residual)];
        for (k, t) in maps.into_iter().chain([("shadow", &o.shadow), ("final_texture", &o.final_texture)]) {
            add(format!("out.{layer}.{k}"), t);
        }
    }
    write_tensors(out, &tensors)?;
    Ok(DecodeSummary { frame, camera: camera_name, out: out.to_path_buf(), tensors: names })
}

/// Whether `bytes` are a file [`decode_sample`] wrote (so `decode --out` may replace it).
pub fn is_decoded_sample(bytes: &[u8]) -> bool {
    safetensors::SafeTensors::deserialize(bytes).is_ok_and(|t| t.names().contains(&"out.body.final_texture"))
}

//! A run folder's files read and written: the resolved config as saved (`RUN/config.json`) and
//! the hashes its checkpoints carry, the trained networks of its last checkpoint, its dataset
//! (`RUN/dataset.txt`), and JSON written atomically.

use crate::run::checkpoint;
use crate::run::config::TrainingConfig;
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use burn::module::Module;
use burn::tensor::Device;
use data::dataset::UvDataset;
use models::avatar::TwoLayerAvatar;
use std::path::Path;

/// Writes JSON atomically, mapping errors into the trainer's.
pub(crate) fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| TrainError::invalid(path, e.to_string()))?;
    Ok(geometry::io::write_atomic(path, text.as_bytes())?)
}

/// The resolved config as saved in the run, and its hash (checkpoints refuse other configs).
/// The hash leaves out how long the run is and how often it checkpoints, so a run can be
/// extended with `--iterations` and resumed, and the `[inverse_rendering]` table, which the
/// training does not read.
pub fn config_json(cfg: &TrainingConfig) -> (String, String) {
    let json = serde_json::to_string_pretty(cfg).expect("config serialises");
    let mut essential = cfg.clone();
    essential.train.iterations = 0;
    essential.train.checkpoint_every = 0;
    essential.train.keep_checkpoints = 0;
    // `[model]` and `[train]` only (inverse rendering has its own hash), keys sorted (serde_json's
    // map), so that the hash does not depend on the structs' field order.
    #[derive(serde::Serialize)]
    struct Essential<'a> {
        model: &'a models::config::ModelConfig,
        train: &'a crate::run::config::TrainConfig,
    }
    let mut value = serde_json::to_value(Essential { model: &essential.model, train: &essential.train })
        .expect("config serialises");
    // A two-layer config hashes as it did before `model.layers` existed, so earlier runs load.
    if !cfg.model.is_single_layer() {
        value["model"].as_object_mut().expect("model is a table").remove("layers");
    }
    without_validation(&mut value);
    let text = value.to_string();
    (json, fnv1a(&text))
}

/// Removes the validation settings from a config's JSON before it is hashed: the held-out loss
/// reads the weights and changes nothing of the training, and runs from before the settings
/// existed load.
pub fn without_validation(config: &mut serde_json::Value) {
    if let Some(t) = config.get_mut("train").and_then(|t| t.as_object_mut()) {
        t.remove("validate_every");
        t.remove("validation_samples");
    }
}

/// FNV-1a over a text, as 16 hex digits: stable across runs and platforms.
pub fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

/// The hash inverse-rendering checkpoints carry: the whole config (with the
/// `[inverse_rendering]` table) less how long the run is and how often it checkpoints.
pub fn inverse_config_hash(cfg: &TrainingConfig) -> String {
    let mut c = cfg.clone();
    c.train.iterations = 0;
    c.train.checkpoint_every = 0;
    c.train.keep_checkpoints = 0;
    let ir = &mut c.inverse_rendering;
    ir.iterations = 0;
    ir.checkpoint_every = 0;
    ir.keep_checkpoints = 0;
    ir.align.iterations = 0;
    let mut value = serde_json::to_value(&c).expect("config serialises");
    without_validation(&mut value);
    fnv1a(&value.to_string())
}

/// Loads a model from a burnpack file, with a clear error for a missing, corrupt or mismatched one.
pub fn load_module<M: Module>(model: M, path: &Path) -> Result<M, TrainError> {
    if !path.is_file() {
        return Err(TrainError::invalid(path, "checkpoint file is missing".to_string()));
    }
    model
        .try_load_file(path)
        .map_err(|e| TrainError::invalid(path, format!("cannot load (corrupt, or from another config): {e}")))
}

/// The trained avatar of a run (its last checkpoint) on `device`: a training run, or an
/// inverse-rendering one (`RUN/inverse`, an alignment chunk).
pub fn load_trained(
    run: &Path,
    device: &Device,
) -> Result<(TrainingConfig, TwoLayerAvatar, UvDataset, AvatarContext), TrainError> {
    load_run(run, device, &|cfg, ctx| {
        if cfg.model.is_single_layer() {
            return Err(TrainError::invalid(
                &run.join("config.json"),
                "a single-layer run (the baseline): `compare`, `train-tcn` and `ablate-window` read it, this command needs a two-layer run",
            ));
        }
        Ok(ctx.init_avatar(cfg, device)?)
    })
}

/// The resolved config a run was trained with (`RUN/config.json`).
pub fn run_config(run: &Path) -> Result<TrainingConfig, TrainError> {
    config_from_json(&run.join("config.json"))
}

/// A resolved training config written as JSON (a run's `config.json`), migrated from older
/// layouts.
pub fn config_from_json(cfg_path: &Path) -> Result<TrainingConfig, TrainError> {
    let cfg_path = cfg_path.to_path_buf();
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| TrainError::io(&cfg_path, e))?;
    let mut value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| TrainError::invalid(&cfg_path, format!("invalid run config: {e}")))?;
    // Runs trained before `model.layers` existed are two-layer runs.
    if let Some(model) = value.get_mut("model").and_then(|m| m.as_object_mut()) {
        model.entry("layers").or_insert_with(|| "two".into());
    }
    serde_json::from_value(value).map_err(|e| {
        let hint = if e.to_string().contains("missing field `inverse_rendering`") {
            " (written before inverse rendering existed: add the \"inverse_rendering\" table of configs/small.toml, as JSON)"
        } else {
            ""
        };
        TrainError::invalid(&cfg_path, format!("invalid run config: {e}{hint}"))
    })
}

/// A run's config, its last checkpoint's model (as `init` builds it, then loaded), dataset and
/// context.
pub fn load_run<M: Module>(
    run: &Path,
    device: &Device,
    init: &dyn Fn(&TrainingConfig, &AvatarContext) -> Result<M, TrainError>,
) -> Result<(TrainingConfig, M, UvDataset, AvatarContext), TrainError> {
    let cfg = run_config(run)?;
    let (_, hash) = config_json(&cfg);
    let (_, dir) =
        checkpoint::latest(run).ok_or_else(|| TrainError::invalid(run, "no complete checkpoint".to_string()))?;
    checkpoint::verify(&dir)?;
    // A training checkpoint, or one of inverse rendering (`RUN/inverse`, an alignment chunk).
    if checkpoint::read_state(&dir, &hash).is_err() {
        checkpoint::read_state(&dir, &inverse_config_hash(&cfg))?;
    }
    let (ds, ctx) = run_dataset(run, &cfg, device)?;
    let model = load_module(init(&cfg, &ctx)?, &dir.join("model.bpk"))?;
    Ok((cfg, model, ds, ctx))
}

/// A run's dataset (`RUN/dataset.txt`) and the context built from it and the run's config.
pub fn run_dataset(
    run: &Path,
    cfg: &TrainingConfig,
    device: &Device,
) -> Result<(UvDataset, AvatarContext), TrainError> {
    let dataset_path = run.join("dataset.txt");
    let ds_root = std::fs::read_to_string(&dataset_path).map_err(|e| TrainError::io(&dataset_path, e))?;
    let ds = UvDataset::open(Path::new(ds_root.trim()))?;
    let ctx = AvatarContext::new(cfg, &ds, device)?;
    Ok((ds, ctx))
}

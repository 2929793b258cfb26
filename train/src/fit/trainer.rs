//! The two-layer trainer (seed §2.1): the body network and clothing VAE trained together (group
//! convolution) on (frame, camera) samples with Eq. (1) + Eq. (2), AdamW, checkpoints every N
//! iterations and exact resume. Geometry is compared in the unposed space (mm), where the
//! networks predict it. A single-layer config (`model.layers = "single"`) trains the baseline
//! on a single-layer dataset the same way ([`crate::single_layer`]).

use crate::backend::Backend;
use crate::batcher::{Split, TwoLayerBatcher, TwoLayerDataset};
use crate::checkpoint;
use crate::config::TrainingConfig;
use crate::context::AvatarContext;
use crate::metrics::COLUMNS;
use crate::optimise::{LoopSettings, StepLoss, Validation, optimise};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use data::dataset::UvDataset;
use models::avatar::{LatentNoise, TwoLayerAvatar};
use models::cpu_adamw::FusedAdamW;
use models::latent::standard_normal;
use models::rng::{Rng, derive_seed};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use crate::error::TrainError;

/// Command-line overrides and test hooks.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub backend: Backend,
    pub iterations: Option<usize>,
    pub checkpoint_every: Option<usize>,
    pub resume: bool,
    /// Iterations whose loss is replaced by NaN (exercises the roll-back path in tests).
    pub inject_nan_at: Vec<usize>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            backend: Backend::Flex,
            iterations: None,
            checkpoint_every: None,
            resume: false,
            inject_nan_at: Vec::new(),
        }
    }
}

/// Progress after each iteration: (iteration done, total, total loss, iterations per second).
pub type Progress<'a> = &'a (dyn Fn(usize, usize, f64, f64) + Sync);

#[derive(Clone, Debug, serde::Serialize)]
pub struct TrainSummary {
    pub iterations: usize,
    pub resumed_from: Option<usize>,
    pub final_loss: f64,
    pub seconds: f64,
    pub rolled_back: usize,
    pub run: PathBuf,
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
        train: &'a crate::config::TrainConfig,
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

/// The sample order: one seeded permutation per epoch; iteration i takes samples
/// `[i·B, (i+1)·B)` of the concatenated epochs. A function of (seed, i) only, so resume needs no
/// RNG state beyond the iteration count.
pub fn batch_indices(seed: u64, len: usize, batch: usize, iteration: usize) -> Vec<usize> {
    let mut out = Vec::with_capacity(batch);
    let mut epoch_cache: Option<(usize, Vec<usize>)> = None;
    for k in iteration * batch..(iteration + 1) * batch {
        let (epoch, pos) = (k / len, k % len);
        if epoch_cache.as_ref().is_none_or(|(e, _)| *e != epoch) {
            let mut perm: Vec<usize> = (0..len).collect();
            perm.shuffle(&mut ChaCha8Rng::seed_from_u64(derive_seed(seed, epoch as u64)));
            epoch_cache = Some((epoch, perm));
        }
        out.push(epoch_cache.as_ref().unwrap().1[pos]);
    }
    out
}

/// AdamW of the config's settings for a whole module: Burn's arithmetic and state, one fused
/// pass per parameter on Flex (`models::cpu_adamw`), Burn's own `AdamW` elsewhere.
pub fn adamw(o: &crate::config::OptimizerConfig) -> ModuleOptimizer {
    FusedAdamW::new(o.beta_1, o.beta_2, o.epsilon, o.weight_decay).init()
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

/// `n` indices spread evenly over `0..len` (all of them when `n ≥ len`).
pub fn spread(len: usize, n: usize) -> Vec<usize> {
    if n >= len {
        return (0..len).collect();
    }
    (0..n).map(|k| k * len / n).collect()
}

/// Trains (or resumes) a run. `RUN/config.json`, `RUN/metrics.csv`, `RUN/checkpoints/`.
pub fn train(
    cfg: &TrainingConfig,
    dataset: &Path,
    run: &Path,
    opts: &TrainOptions,
    progress: Progress,
) -> Result<TrainSummary, TrainError> {
    let mut cfg = cfg.clone();
    if let Some(n) = opts.iterations {
        cfg.train.iterations = n;
    }
    if let Some(n) = opts.checkpoint_every {
        cfg.train.checkpoint_every = n;
    }
    cfg.validate().map_err(TrainError::Config)?;
    let device = opts.backend.device().map_err(TrainError::Device)?;
    let ad = device.clone().autodiff();
    let ds = Arc::new(UvDataset::open(dataset)?);
    let ctx = AvatarContext::new(&cfg, &ds, &ad)?;
    let train_set = TwoLayerDataset::new(ds.clone(), Split::Train);
    if train_set.is_empty() {
        return Err(TrainError::invalid(dataset, "no training samples".to_string()));
    }
    let batcher = TwoLayerBatcher { shapes: ctx.shapes.clone() };
    let (json, hash) = config_json(&cfg);
    let t = &cfg.train;
    std::fs::create_dir_all(run).map_err(|e| TrainError::io(run, e))?;
    let ds_abs = std::fs::canonicalize(dataset).unwrap_or_else(|_| dataset.to_path_buf());
    geometry::io::write_atomic(&run.join("dataset.txt"), ds_abs.display().to_string().as_bytes())?;
    let (b, lc, ls) = (t.batch_size, cfg.model.latent.channels, cfg.model.latent.size);
    let network = match cfg.model.is_single_layer() {
        true => crate::weights::network_json(&cfg.model.single_layer_avatar()),
        false => crate::weights::network_json(&cfg.model.avatar()),
    };
    let settings = LoopSettings {
        run,
        config_json: &json,
        config_hash: &hash,
        network_json: &network,
        iterations: t.iterations,
        checkpoint_every: t.checkpoint_every,
        keep_checkpoints: t.keep_checkpoints,
        seed: t.seed,
        epoch_len: train_set.len(),
        explode_factor: t.explode_factor,
        max_bad_steps: t.max_bad_steps,
        optimizer: &t.optimizer,
        columns: &COLUMNS,
        resume: opts.resume,
        inject_nan_at: opts.inject_nan_at.clone(),
    };
    // Iteration `it`'s batch and latent-noise stream: functions of (seed, iteration) only.
    let batch_of = |it: usize| -> Result<crate::batcher::TwoLayerBatch, TrainError> {
        let items = batch_indices(t.seed, train_set.len(), b, it)
            .into_iter()
            .map(|i| train_set.get(i).map_err(TrainError::sample))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(batcher.batch(items, &ad))
    };
    let noise_rng = |it: usize| Rng::new(derive_seed(t.seed ^ 0x5EED, it as u64));
    // The held-out batches the validation loss is scored on: fixed samples, loaded once.
    let held_out = if t.validate_every > 0 {
        let set = TwoLayerDataset::new(ds.clone(), Split::Validation);
        let items = spread(set.len(), t.validation_samples)
            .into_iter()
            .map(|i| set.get(i).map_err(TrainError::sample))
            .collect::<Result<Vec<_>, _>>()?;
        let mut items = items.into_iter().peekable();
        let mut batches = Vec::new();
        while items.peek().is_some() {
            let chunk: Vec<_> = items.by_ref().take(b).collect();
            batches.push((chunk.len() as f64, batcher.batch(chunk, &ad)));
        }
        batches
    } else {
        Vec::new()
    };
    // The sample-weighted mean of a batch loss over the held-out batches.
    let mean_over_held_out = |loss: &dyn Fn(&crate::batcher::TwoLayerBatch) -> f64| {
        let n: f64 = held_out.iter().map(|(k, _)| k).sum();
        Ok(held_out.iter().map(|(k, batch)| k * loss(batch)).sum::<f64>() / n)
    };
    let scalar = |x: &burn::tensor::Tensor<1>| x.clone().into_scalar::<f32>() as f64;
    if cfg.model.is_single_layer() {
        let settings = LoopSettings { columns: &crate::single_layer::COLUMNS, ..settings };
        let init = || Ok(ctx.init_single_layer(&cfg, &ad));
        let mut step = |model: &models::single_layer::SingleLayerAvatar, it: usize| {
            let (batch, mut rng) = (batch_of(it)?, noise_rng(it));
            let noise = standard_normal([b, lc, ls, ls], &mut rng, &ad);
            Ok(crate::single_layer::step(model, &batch, &ctx, &cfg.model.loss, noise))
        };
        let score = |model: &models::single_layer::SingleLayerAvatar| {
            mean_over_held_out(&|batch| {
                let input = AvatarContext::layer_input(batch.body());
                let out = model.forward(batch.pose.clone(), batch.face.clone(), input, None);
                scalar(&model.loss(&out, &ctx.geometry[0], None, &ctx.targets(batch)[0], &cfg.model.loss).total)
            })
        };
        let validation = (!held_out.is_empty()).then_some(Validation { every: t.validate_every, score: &score });
        return Ok(optimise(settings, &init, &mut step, validation, progress)?.1);
    }
    let init = || Ok(ctx.init_avatar(&cfg, &ad)?);
    let mut step = |model: &TwoLayerAvatar, it: usize| -> Result<StepLoss, TrainError> {
        let (batch, mut rng) = (batch_of(it)?, noise_rng(it));
        let noise = LatentNoise {
            body: model.body_encoder.as_ref().map(|_| standard_normal([b, lc, ls, ls], &mut rng, &ad)),
            clothing: Some(standard_normal([b, lc, ls, ls], &mut rng, &ad)),
        };
        let out = model.forward(AvatarContext::input(&batch), Some(noise));
        let targets = ctx.targets(&batch);
        let loss =
            model.loss(&out, [&ctx.geometry[0], &ctx.geometry[1]], None, [&targets[0], &targets[1]], &cfg.model.loss);
        let terms = vec![
            ("body_geometry", scalar(&loss.body.geometry)),
            ("body_laplacian", scalar(&loss.body.laplacian)),
            ("body_texture", scalar(&loss.body.texture)),
            ("clothing_geometry", scalar(&loss.clothing.geometry)),
            ("clothing_laplacian", scalar(&loss.clothing.laplacian)),
            ("clothing_texture", scalar(&loss.clothing.texture)),
            ("clothing_kl", loss.clothing.kl.as_ref().map_or(0.0, scalar)),
            ("body_kl", loss.body.kl.as_ref().map_or(0.0, scalar)),
        ];
        Ok(StepLoss { total: loss.total, terms })
    };
    let score = |model: &TwoLayerAvatar| {
        mean_over_held_out(&|batch| {
            let out = model.forward(AvatarContext::input(batch), None);
            let t = ctx.targets(batch);
            let g = &ctx.geometry;
            scalar(&model.loss(&out, [&g[0], &g[1]], None, [&t[0], &t[1]], &cfg.model.loss).total)
        })
    };
    let validation = (!held_out.is_empty()).then_some(Validation { every: t.validate_every, score: &score });
    let (_, summary) = optimise(settings, &init, &mut step, validation, progress)?;
    Ok(summary)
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
        checkpoint::read_state(&dir, &crate::inverse::inverse_config_hash(&cfg))?;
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

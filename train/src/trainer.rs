//! The two-layer trainer (seed §2.1): the body network and clothing VAE trained together (group
//! convolution) on (frame, camera) samples with Eq. (1) + Eq. (2), AdamW, checkpoints every N
//! iterations and exact resume. Geometry is compared in the unposed space (mm), where the
//! networks predict it.

use crate::backend::Backend;
use crate::checkpoint::{self, TrainState};
use crate::config::TrainingConfig;
use crate::context::AvatarContext;
use crate::metrics::{COLUMNS, MetricsWriter};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::Device;
use data::dataset::UvDataset;
use data::dataset::batcher::{Split, TwoLayerBatcher, TwoLayerDataset};
use models::avatar::{LatentNoise, TwoLayerAvatar};
use models::latent::standard_normal;
use models::rng::{Rng, derive_seed};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Data(#[from] data::DataError),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error(transparent)]
    Geometry(#[from] geometry::GeometryError),
    #[error("{0}")]
    Other(String),
}

fn other(e: impl std::fmt::Display) -> TrainError {
    TrainError::Other(e.to_string())
}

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
/// extended with `--iterations` and resumed.
pub fn config_json(cfg: &TrainingConfig) -> (String, String) {
    let json = serde_json::to_string_pretty(cfg).expect("config serialises");
    let mut essential = cfg.clone();
    essential.train.iterations = 0;
    essential.train.checkpoint_every = 0;
    essential.train.keep_checkpoints = 0;
    let essential = serde_json::to_string(&essential).expect("config serialises");
    // FNV-1a over the JSON text: stable across runs and platforms.
    let mut h: u64 = 0xcbf29ce484222325;
    for b in essential.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    let hash = format!("{h:016x}");
    (json, hash)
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

pub fn adamw(o: &crate::config::OptimizerConfig) -> AdamWConfig {
    AdamWConfig::new()
        .with_beta_1(o.beta_1)
        .with_beta_2(o.beta_2)
        .with_epsilon(o.epsilon)
        .with_weight_decay(o.weight_decay)
}

/// Loads a model from a burnpack file, with a clear error for a missing, corrupt or mismatched one.
pub fn load_module<M: Module>(model: M, path: &Path) -> Result<M, TrainError> {
    if !path.is_file() {
        return Err(TrainError::Other(format!("{}: checkpoint file is missing", path.display())));
    }
    model.try_load_file(path).map_err(|e| {
        TrainError::Other(format!("{}: cannot load (corrupt, or from another config): {e}", path.display()))
    })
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
    cfg.validate().map_err(other)?;
    let device = opts.backend.device().map_err(other)?;
    let ad = device.clone().autodiff();
    let ds = Arc::new(UvDataset::open(dataset)?);
    let ctx = AvatarContext::new(&cfg, &ds, &ad).map_err(other)?;
    let train_set = TwoLayerDataset::new(ds.clone(), Split::Train);
    if train_set.is_empty() {
        return Err(TrainError::Other(format!("{}: no training samples", dataset.display())));
    }
    let batcher = TwoLayerBatcher { shapes: ctx.shapes.clone() };
    std::fs::create_dir_all(run).map_err(|e| TrainError::Other(format!("{}: {e}", run.display())))?;
    let (json, hash) = config_json(&cfg);
    let t = &cfg.train;
    let mut model: TwoLayerAvatar = ctx.init_avatar(&cfg, &ad).map_err(other)?;
    let mut optim = adamw(&t.optimizer).init();
    let mut start = 0;
    let mut recent: Vec<f64> = Vec::new();
    let mut resumed_from = None;
    if opts.resume {
        checkpoint::clean_partial(run);
        if let Some((it, dir)) = checkpoint::latest(run) {
            let state = checkpoint::read_state(&dir, &hash)?;
            model = load_module(model, &dir.join("model.bpk"))?;
            optim = optim
                .load(dir.join("optim.bpk"))
                .map_err(|e| TrainError::Other(format!("{}: cannot load optimizer state: {e}", dir.display())))?;
            start = it;
            recent = state.recent_losses;
            resumed_from = Some(it);
        }
    } else if checkpoint::latest(run).is_some() {
        return Err(TrainError::Other(format!(
            "{} already holds checkpoints: pass --resume to continue it, or choose a new run folder",
            run.display()
        )));
    }
    geometry::error::write_atomic(&run.join("config.json"), json.as_bytes()).map_err(other)?;
    let ds_abs = std::fs::canonicalize(dataset).unwrap_or_else(|_| dataset.to_path_buf());
    geometry::error::write_atomic(&run.join("dataset.txt"), ds_abs.display().to_string().as_bytes()).map_err(other)?;
    let mut metrics = MetricsWriter::open(run, Some(start)).map_err(other)?;
    let timer = std::time::Instant::now();
    let (b, lc, ls) = (t.batch_size, cfg.model.latent.channels, cfg.model.latent.size);
    let mut it = start;
    let mut bad_in_row = 0;
    let mut rolled_back = 0;
    let mut skip: Vec<usize> = Vec::new();
    let mut last = f64::NAN;
    let mut injected = opts.inject_nan_at.clone();
    while it < t.iterations {
        let step_timer = std::time::Instant::now();
        if skip.contains(&it) {
            it += 1;
            continue;
        }
        let items = batch_indices(t.seed, train_set.len(), b, it)
            .into_iter()
            .map(|i| train_set.get(i).map_err(other))
            .collect::<Result<Vec<_>, _>>()?;
        let batch = batcher.batch(items, &ad);
        let mut rng = Rng::new(derive_seed(t.seed ^ 0x5EED, it as u64));
        let noise = LatentNoise {
            body: model.body_encoder.as_ref().map(|_| standard_normal([b, lc, ls, ls], &mut rng, &ad)),
            clothing: Some(standard_normal([b, lc, ls, ls], &mut rng, &ad)),
        };
        let out = model.forward(AvatarContext::input(&batch), Some(noise));
        let targets = ctx.targets(&batch);
        let loss =
            model.loss(&out, [&ctx.geometry[0], &ctx.geometry[1]], None, [&targets[0], &targets[1]], &cfg.model.loss);
        let scalar = |x: &burn::tensor::Tensor<1>| x.clone().into_scalar::<f32>() as f64;
        let mut total = scalar(&loss.total);
        if let Some(p) = injected.iter().position(|&i| i == it) {
            injected.remove(p);
            total = f64::NAN;
        }
        let median = {
            let mut r = recent.clone();
            r.sort_by(f64::total_cmp);
            r.get(r.len() / 2).copied()
        };
        let exploded = median.is_some_and(|m| recent.len() >= 10 && total > t.explode_factor * m);
        if !total.is_finite() || exploded {
            bad_in_row += 1;
            rolled_back += 1;
            if bad_in_row > t.max_bad_steps {
                return Err(TrainError::Other(format!(
                    "giving up: {bad_in_row} bad losses in a row (last {total} at iteration {it}); lower train.optimizer.learning_rate"
                )));
            }
            eprintln!(
                "warning: iteration {it}: loss {total} is {}; rolling back to the last checkpoint and skipping this batch",
                if total.is_finite() { "exploding" } else { "not finite" }
            );
            skip.push(it);
            match checkpoint::latest(run) {
                Some((ci, dir)) => {
                    let m = ctx.init_avatar(&cfg, &ad).map_err(other)?;
                    model = load_module(m, &dir.join("model.bpk"))?;
                    optim = adamw(&t.optimizer).init().load(dir.join("optim.bpk")).map_err(other)?;
                    recent = checkpoint::read_state(&dir, &hash)?.recent_losses;
                    it = ci;
                }
                None => {
                    // No checkpoint yet: start again from the initial weights.
                    model = ctx.init_avatar(&cfg, &ad).map_err(other)?;
                    optim = adamw(&t.optimizer).init();
                    recent.clear();
                    it = 0;
                }
            }
            metrics = MetricsWriter::open(run, Some(it)).map_err(other)?;
            continue;
        }
        bad_in_row = 0;
        let row = [
            (it + 1) as f64,
            total,
            scalar(&loss.body.geometry),
            scalar(&loss.body.laplacian),
            scalar(&loss.body.texture),
            scalar(&loss.clothing.geometry),
            scalar(&loss.clothing.laplacian),
            scalar(&loss.clothing.texture),
            loss.clothing.kl.as_ref().map_or(0.0, scalar),
            loss.body.kl.as_ref().map_or(0.0, scalar),
            0.0,
        ];
        let grads = GradientsParams::from_grads(loss.total.backward(), &model);
        model = optim.step(t.optimizer.learning_rate, model, grads);
        it += 1;
        let mut row = row;
        row[COLUMNS.len() - 1] = step_timer.elapsed().as_secs_f64();
        metrics.row(&row).map_err(other)?;
        recent.push(total);
        if recent.len() > 50 {
            recent.remove(0);
        }
        last = total;
        if it % t.checkpoint_every == 0 || it == t.iterations {
            let state = TrainState {
                iteration: it,
                seed: t.seed,
                epoch_len: train_set.len(),
                recent_losses: recent.clone(),
                config_hash: hash.clone(),
            };
            let (m, o) = (&model, &optim);
            checkpoint::save(run, &state, &json, t.keep_checkpoints, |dir| {
                m.clone().save_file(dir.join("model.bpk")).map_err(|e| e.to_string())?;
                o.save(dir.join("optim.bpk")).map_err(|e| e.to_string())
            })?;
        }
        let done = it - start;
        progress(it, t.iterations, total, done as f64 / timer.elapsed().as_secs_f64().max(1e-9));
    }
    Ok(TrainSummary {
        iterations: it,
        resumed_from,
        final_loss: last,
        seconds: timer.elapsed().as_secs_f64(),
        rolled_back,
        run: run.to_path_buf(),
    })
}

/// The trained avatar of a run (its last checkpoint), on `device` (no autodiff).
pub fn load_trained(
    run: &Path,
    device: &Device,
) -> Result<(TrainingConfig, TwoLayerAvatar, UvDataset, AvatarContext), TrainError> {
    let cfg_path = run.join("config.json");
    let text =
        std::fs::read_to_string(&cfg_path).map_err(|e| TrainError::Other(format!("{}: {e}", cfg_path.display())))?;
    let cfg: TrainingConfig = serde_json::from_str(&text)
        .map_err(|e| TrainError::Other(format!("{}: invalid run config: {e}", cfg_path.display())))?;
    let (_, hash) = config_json(&cfg);
    let (_, dir) = checkpoint::latest(run)
        .ok_or_else(|| TrainError::Other(format!("{}: no complete checkpoint", run.display())))?;
    checkpoint::read_state(&dir, &hash)?;
    let dataset_path = run.join("dataset.txt");
    let ds_root = std::fs::read_to_string(&dataset_path)
        .map_err(|e| TrainError::Other(format!("{}: {e}", dataset_path.display())))?;
    let ds = UvDataset::open(Path::new(ds_root.trim()))?;
    let ctx = AvatarContext::new(&cfg, &ds, device).map_err(other)?;
    let model = ctx.init_avatar(&cfg, device).map_err(other)?;
    let model = load_module(model, &dir.join("model.bpk"))?;
    Ok((cfg, model, ds, ctx))
}

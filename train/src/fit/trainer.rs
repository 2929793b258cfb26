//! The two-layer trainer (seed §2.1): the body network and clothing VAE trained together (group
//! convolution) on (frame, camera) samples with Eq. (1) + Eq. (2), AdamW, checkpoints every N
//! iterations and exact resume. Geometry is compared in the unposed space (mm), where the
//! networks predict it. A single-layer config (`model.layers = "single"`) trains the baseline
//! on a single-layer dataset the same way ([`crate::fit::single_layer`]).

use crate::fit::optimise::{LoopSettings, Progress, StepLoss, TrainSummary, Validation, optimise};
use crate::run::backend::Backend;
use crate::run::batcher::{AvatarBatcher, AvatarDataset, Split};
use crate::run::config::TrainingConfig;
use crate::run::context::AvatarContext;
use crate::run::folder::config_json;
use crate::run::metrics::COLUMNS;
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use data::dataset::UvDataset;
use models::avatar::{LatentNoise, TwoLayerAvatar};
use models::latent::standard_normal;
use models::rng::{Rng, derive_seed};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::sync::Arc;

pub use crate::run::error::TrainError;

/// Command-line overrides and test hooks.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// The backend to train on.
    pub backend: Backend,
    /// Iterations in all (default: `train.iterations`).
    pub iterations: Option<usize>,
    /// A checkpoint every this many iterations (default: `train.checkpoint_every`).
    pub checkpoint_every: Option<usize>,
    /// Continue from the newest intact checkpoint.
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
    let train_set = AvatarDataset::new(ds.clone(), Split::Train);
    if train_set.is_empty() {
        return Err(TrainError::invalid(dataset, "no training samples".to_string()));
    }
    let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
    let (json, hash) = config_json(&cfg);
    let t = &cfg.train;
    std::fs::create_dir_all(run).map_err(|e| TrainError::io(run, e))?;
    let ds_abs = std::fs::canonicalize(dataset).unwrap_or_else(|_| dataset.to_path_buf());
    geometry::io::write_atomic(&run.join("dataset.txt"), ds_abs.display().to_string().as_bytes())?;
    let (b, lc, ls) = (t.batch_size, cfg.model.latent.channels, cfg.model.latent.size);
    let network = match cfg.model.is_single_layer() {
        true => crate::run::weights::network_json(&cfg.model.single_layer_avatar()),
        false => crate::run::weights::network_json(&cfg.model.avatar()),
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
    let batch_of = |it: usize| -> Result<crate::run::batcher::AvatarBatch, TrainError> {
        let items = batch_indices(t.seed, train_set.len(), b, it)
            .into_iter()
            .map(|i| train_set.get(i).map_err(TrainError::sample))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(batcher.batch(items, &ad))
    };
    let noise_rng = |it: usize| Rng::new(derive_seed(t.seed ^ 0x5EED, it as u64));
    // The held-out batches the validation loss is scored on: fixed samples, loaded once.
    let held_out = if t.validate_every > 0 {
        let set = AvatarDataset::new(ds.clone(), Split::Validation);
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
    let mean_over_held_out = |loss: &dyn Fn(&crate::run::batcher::AvatarBatch) -> f64| {
        let n: f64 = held_out.iter().map(|(k, _)| k).sum();
        Ok(held_out.iter().map(|(k, batch)| k * loss(batch)).sum::<f64>() / n)
    };
    let scalar = |x: &burn::tensor::Tensor<1>| x.clone().into_scalar::<f32>() as f64;
    if cfg.model.is_single_layer() {
        let settings = LoopSettings { columns: &crate::fit::single_layer::COLUMNS, ..settings };
        let init = || Ok(ctx.init_single_layer(&cfg, &ad));
        let mut step = |model: &models::single_layer::SingleLayerAvatar, it: usize| {
            let (batch, mut rng) = (batch_of(it)?, noise_rng(it));
            let noise = standard_normal([b, lc, ls, ls], &mut rng, &ad);
            Ok(crate::fit::single_layer::step(model, &batch, &ctx, &cfg.model.loss, noise))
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

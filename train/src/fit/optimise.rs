//! The optimisation loop shared by two-layer training, the single-layer baseline's and inverse
//! rendering: AdamW steps over a
//! seeded sample order, `RUN/metrics.csv`, atomic checkpoints every N iterations (model,
//! optimizer, [`TrainState`]), bit-exact resume, and roll-back of a non-finite or exploding loss
//! to the last checkpoint (skipping that batch).

use crate::run::checkpoint::{self, TrainState};
use crate::run::config::OptimizerConfig;
use crate::run::error::TrainError;
use crate::run::folder::load_module;
use crate::run::metrics::MetricsWriter;
use crate::run::weights::Exportable;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
use models::cpu_adamw::FusedAdamW;
use std::path::{Path, PathBuf};

/// What the loop needs besides the model and the step.
pub struct LoopSettings<'a> {
    /// The run folder.
    pub run: &'a Path,
    /// Saved as `RUN/config.json` and in every checkpoint; its hash must match on resume.
    pub config_json: &'a str,
    /// Hash of `config_json`, recorded in every checkpoint's state.
    pub config_hash: &'a str,
    /// The network config as JSON, recorded in every checkpoint's `model.safetensors`.
    pub network_json: &'a str,
    /// Iterations to run in all (a resumed run continues up to this).
    pub iterations: usize,
    /// A checkpoint every this many iterations (and at the last).
    pub checkpoint_every: usize,
    /// Complete checkpoints kept (the oldest are deleted).
    pub keep_checkpoints: usize,
    /// Recorded in the checkpoint state (the step derives its data order and noise from it).
    pub seed: u64,
    /// Samples per epoch (recorded in the checkpoint state).
    pub epoch_len: usize,
    /// A loss above `explode_factor ×` the median of the last 50 is rolled back like a non-finite
    /// one.
    pub explode_factor: f64,
    /// Give up after this many rolled-back batches in a row.
    pub max_bad_steps: usize,
    /// AdamW settings.
    pub optimizer: &'a OptimizerConfig,
    /// Metrics columns: `iteration`, `total`, the step's terms, `seconds`.
    pub columns: &'a [&'a str],
    /// Continue from the newest intact checkpoint instead of starting afresh.
    pub resume: bool,
    /// Iterations whose loss is replaced by NaN (exercises the roll-back path in tests).
    pub inject_nan_at: Vec<usize>,
}

/// The held-out loss logged beside the training loss: every `every` iterations, `score(model)`
/// in metrics.csv's `validation` column (NaN on other rows). It reads the model only and its
/// rows do not depend on the run's length, so a resumed run logs the same values.
pub struct Validation<'a, M> {
    /// Validate every this many iterations (0: never).
    pub every: usize,
    /// The held-out loss of a model.
    pub score: &'a dyn Fn(&M) -> Result<f64, TrainError>,
}

/// One step's loss: the total to differentiate and the logged terms, each with its metrics
/// column (the columns between `total` and `seconds`, in order).
pub struct StepLoss {
    /// The total loss to differentiate, `[1]`.
    pub total: Tensor<1>,
    /// The logged terms: (metrics column, value).
    pub terms: Vec<(&'static str, f64)>,
}

/// A resume refused for another config, with the keys that differ from the newest checkpoint's.
fn explain_config(e: checkpoint::CheckpointError, run: &Path, now: &str) -> TrainError {
    let saved = checkpoint::latest(run).and_then(|(_, dir)| std::fs::read_to_string(dir.join("config.json")).ok());
    match (&e, saved) {
        (checkpoint::CheckpointError::Invalid { path, msg }, Some(saved)) if msg.contains("another config") => {
            let diff = checkpoint::config_differences(&saved, now, 4);
            TrainError::invalid(path, format!("{msg}: {}", diff.join("; ")))
        }
        _ => e.into(),
    }
}

/// Runs (or resumes) the loop: `init()` gives the starting model (also the fallback of a
/// roll-back before the first checkpoint), `step(model, iteration)` the loss of one iteration,
/// a function of the iteration only so that a resumed run repeats the same steps.
///
/// One function on purpose (~145 lines): the iteration, its roll-back to the last checkpoint on a
/// non-finite or exploding loss, and the atomic checkpoints share the model and optimiser state.
pub fn optimise<M: Exportable>(
    s: LoopSettings,
    init: &dyn Fn() -> Result<M, TrainError>,
    step: &mut dyn FnMut(&M, usize) -> Result<StepLoss, TrainError>,
    validation: Option<Validation<M>>,
    progress: Progress,
) -> Result<(M, TrainSummary), TrainError> {
    let run = s.run;
    std::fs::create_dir_all(run).map_err(|e| TrainError::io(run, e))?;
    // One writer per run folder.
    let _lock = data::lock::FolderLock::acquire(&run.join(".lock"), run)?;
    let mut model = init()?;
    let mut optim = adamw(s.optimizer);
    let mut start = 0;
    let mut recent: Vec<f64> = Vec::new();
    let mut resumed_from = None;
    if s.resume {
        checkpoint::clean_partial(run);
        let latest =
            checkpoint::latest_intact(run, s.config_hash).map_err(|e| explain_config(e, run, s.config_json))?;
        if let Some((it, dir, state)) = latest {
            model = load_module(model, &dir.join("model.bpk"))?;
            optim = optim
                .load(dir.join("optim.bpk"))
                .map_err(|e| TrainError::invalid(&dir, format!("cannot load optimizer state: {e}")))?;
            start = it;
            recent = state.recent_losses;
            resumed_from = Some(it);
        }
    } else if checkpoint::latest(run).is_some() {
        return Err(TrainError::invalid(
            run,
            "already holds checkpoints: pass --resume to continue it, or choose a new run folder",
        ));
    }
    geometry::io::write_atomic(&run.join("config.json"), s.config_json.as_bytes())?;
    let save = |model: &M, optim: &burn::optim::ModuleOptimizer, it: usize, recent: &[f64]| -> Result<(), TrainError> {
        let state = TrainState {
            iteration: it,
            seed: s.seed,
            epoch_len: s.epoch_len,
            recent_losses: recent.to_vec(),
            config_hash: s.config_hash.to_string(),
        };
        checkpoint::save(run, &state, s.config_json, s.keep_checkpoints, |dir| {
            model.clone().save_file(dir.join("model.bpk")).map_err(|e| e.to_string())?;
            crate::run::weights::save(model, s.network_json, &dir.join(crate::run::weights::FILE))
                .map_err(|e| e.to_string())?;
            optim.save(dir.join("optim.bpk")).map_err(|e| e.to_string())
        })?;
        Ok(())
    };
    let mut metrics =
        MetricsWriter::open(run, s.columns, Some(start)).map_err(|e| TrainError::io(&run.join("metrics.csv"), e))?;
    let timer = std::time::Instant::now();
    let mut it = start;
    let mut bad_in_row = 0;
    let mut rolled_back = 0;
    let mut skip: Vec<usize> = Vec::new();
    let mut last = f64::NAN;
    let mut injected = s.inject_nan_at.clone();
    while it < s.iterations {
        let step_timer = std::time::Instant::now();
        if skip.contains(&it) {
            it += 1;
            if it == s.iterations {
                // The last batch was skipped: the run still ends with a checkpoint at its length.
                save(&model, &optim, it, &recent)?;
            }
            continue;
        }
        let loss = step(&model, it)?;
        let mut total = loss.total.clone().into_scalar::<f32>() as f64;
        if let Some(p) = injected.iter().position(|&i| i == it) {
            injected.remove(p);
            total = f64::NAN;
        }
        let median = {
            let mut r = recent.clone();
            r.sort_by(f64::total_cmp);
            r.get(r.len() / 2).copied()
        };
        let exploded = median.is_some_and(|m| recent.len() >= 10 && total > s.explode_factor * m);
        if !total.is_finite() || exploded {
            bad_in_row += 1;
            rolled_back += 1;
            if bad_in_row > s.max_bad_steps {
                return Err(TrainError::Diverged(format!(
                    "giving up: {bad_in_row} bad losses in a row (last {total} at iteration {it}); lower the learning rate"
                )));
            }
            eprintln!(
                "warning: iteration {it}: loss {total} is {}; rolling back to the last checkpoint and skipping this batch",
                if total.is_finite() { "exploding" } else { "not finite" }
            );
            skip.push(it);
            match checkpoint::latest_intact(run, s.config_hash)? {
                Some((ci, dir, state)) => {
                    model = load_module(init()?, &dir.join("model.bpk"))?;
                    optim = adamw(s.optimizer)
                        .load(dir.join("optim.bpk"))
                        .map_err(|e| TrainError::invalid(&dir.join("optim.bpk"), e.to_string()))?;
                    recent = state.recent_losses;
                    it = ci;
                }
                None => {
                    // No checkpoint yet: start again from the initial weights.
                    model = init()?;
                    optim = adamw(s.optimizer);
                    recent.clear();
                    it = 0;
                }
            }
            metrics = MetricsWriter::open(run, s.columns, Some(it))
                .map_err(|e| TrainError::io(&run.join("metrics.csv"), e))?;
            continue;
        }
        bad_in_row = 0;
        let grads = GradientsParams::from_grads(loss.total.backward(), &model);
        model = optim.step(s.optimizer.learning_rate, model, grads);
        it += 1;
        let mut row = vec![("iteration", it as f64), ("total", total)];
        row.extend(&loss.terms);
        if let Some(v) = &validation {
            let due = v.every > 0 && it % v.every == 0;
            row.push(("validation", if due { (v.score)(&model)? } else { f64::NAN }));
        }
        row.push(("seconds", step_timer.elapsed().as_secs_f64()));
        metrics.row(&row).map_err(|e| TrainError::io(&run.join("metrics.csv"), e))?;
        recent.push(total);
        if recent.len() > 50 {
            recent.remove(0);
        }
        last = total;
        if it % s.checkpoint_every == 0 || it == s.iterations {
            save(&model, &optim, it, &recent)?;
        }
        let done = it - start;
        progress(it, s.iterations, total, done as f64 / timer.elapsed().as_secs_f64().max(1e-9));
    }
    let summary = TrainSummary {
        iterations: it,
        resumed_from,
        final_loss: last,
        seconds: timer.elapsed().as_secs_f64(),
        rolled_back,
        run: run.to_path_buf(),
    };
    Ok((model, summary))
}

/// Progress after each iteration: (iteration done, total, total loss, iterations per second).
pub type Progress<'a> = &'a (dyn Fn(usize, usize, f64, f64) + Sync);

/// How a training loop went, returned by [`optimise`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrainSummary {
    /// Iterations completed at the end.
    pub iterations: usize,
    /// The iteration a resumed run continued from (`None`: started afresh or no checkpoint to
    /// resume).
    pub resumed_from: Option<usize>,
    /// The last iteration's total loss (NaN when no step ran).
    pub final_loss: f64,
    /// Wall-clock seconds of this call's loop.
    pub seconds: f64,
    /// Batches rolled back (non-finite or exploding loss) and skipped.
    pub rolled_back: usize,
    /// The run folder.
    pub run: PathBuf,
}

/// AdamW of the config's settings for a whole module: Burn's arithmetic and state, one fused
/// pass per parameter on Flex (`models::cpu_adamw`), Burn's own `AdamW` elsewhere.
pub fn adamw(o: &crate::run::config::OptimizerConfig) -> ModuleOptimizer {
    FusedAdamW::new(o.beta_1, o.beta_2, o.epsilon, o.weight_decay).init()
}

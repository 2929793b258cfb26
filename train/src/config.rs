//! The training run's configuration: `[model]` (the networks, parsed by `models`) and `[train]`
//! (optimisation, checkpoints, the temporal CNN) from one TOML file, saved resolved as
//! `RUN/config.json`.

use burn::config::Config;
use models::config::ModelConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ConfigLoadError {
    #[error("{}: {msg}", path.display())]
    Invalid { path: std::path::PathBuf, msg: String },
}

fn invalid(path: &Path, msg: impl Into<String>) -> ConfigLoadError {
    ConfigLoadError::Invalid { path: path.to_path_buf(), msg: msg.into() }
}

/// AdamW settings (seed §2.1: α = 1e-3, β = 0.9 / 0.999, ε = 1e-8). Every field is set
/// explicitly because Burn's defaults differ from PyTorch's.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    pub learning_rate: f64,
    pub beta_1: f32,
    pub beta_2: f32,
    pub epsilon: f32,
    /// Decoupled weight decay (the seed does not state it; PyTorch's AdamW default is 0.01).
    pub weight_decay: f32,
}

/// Temporal CNN training (seed §2.2.2): pose windows → clothing latent μ.
/// The temporal CNN's losses (see [`TcnTrainConfig::loss`]).
pub const TCN_LOSSES: [&str; 2] = ["latent", "geometry"];

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TcnTrainConfig {
    pub iterations: usize,
    pub batch_size: usize,
    /// Default window length L (15 or 30 in the paper).
    pub window: usize,
    /// `"latent"`: MSE to the clothing encoder's μ (the baseline); `"geometry"`: MSE (mm²) of the
    /// clothing vertices decoded from the predicted latent by the trained (frozen) decoder against
    /// the frame's registered clothing vertices (unposed).
    pub loss: String,
    pub optimizer: OptimizerConfig,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub iterations: usize,
    pub batch_size: usize,
    pub optimizer: OptimizerConfig,
    pub checkpoint_every: usize,
    /// Complete checkpoints kept (the oldest are deleted).
    pub keep_checkpoints: usize,
    /// Seed of the data order and the latent noise.
    pub seed: u64,
    /// A loss above `explode_factor ×` the median of the last 50 is treated like a non-finite one.
    pub explode_factor: f64,
    /// Give up after this many rolled-back batches in a row.
    pub max_bad_steps: usize,
    pub tcn: TcnTrainConfig,
}

/// Everything a run needs, saved as `RUN/config.json`.
#[derive(Config, Debug)]
pub struct TrainingConfig {
    pub model: ModelConfig,
    pub train: TrainConfig,
}

impl TrainingConfig {
    pub fn from_toml_str(text: &str, path: &Path) -> Result<TrainingConfig, ConfigLoadError> {
        let model = ModelConfig::from_toml_str(text).map_err(|e| invalid(path, e.to_string()))?;
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| invalid(path, e.to_string()))?;
        let t = doc.get("train").cloned().ok_or_else(|| invalid(path, "missing table [train]"))?;
        let train: TrainConfig =
            t.try_into().map_err(|e: toml::de::Error| invalid(path, format!("[train]: {}", e.message())))?;
        let c = TrainingConfig { model, train };
        c.validate().map_err(|m| invalid(path, m))?;
        Ok(c)
    }

    pub fn load(path: &Path) -> Result<TrainingConfig, ConfigLoadError> {
        let text = std::fs::read_to_string(path).map_err(|e| invalid(path, e.to_string()))?;
        Self::from_toml_str(&text, path)
    }

    pub fn validate(&self) -> Result<(), String> {
        let t = &self.train;
        let opt = |k: &str, o: &OptimizerConfig| -> Result<(), String> {
            if !(o.learning_rate > 0.0 && o.learning_rate.is_finite()) {
                return Err(format!("{k}.learning_rate must be > 0, got {}", o.learning_rate));
            }
            for (name, b) in [("beta_1", o.beta_1), ("beta_2", o.beta_2)] {
                if !(0.0..1.0).contains(&b) {
                    return Err(format!("{k}.{name} must be in [0, 1), got {b}"));
                }
            }
            if !(o.epsilon > 0.0) {
                return Err(format!("{k}.epsilon must be > 0, got {}", o.epsilon));
            }
            if !(o.weight_decay >= 0.0) {
                return Err(format!("{k}.weight_decay must be ≥ 0, got {}", o.weight_decay));
            }
            Ok(())
        };
        opt("train.optimizer", &t.optimizer)?;
        opt("train.tcn.optimizer", &t.tcn.optimizer)?;
        for (k, v) in [
            ("train.iterations", t.iterations),
            ("train.batch_size", t.batch_size),
            ("train.checkpoint_every", t.checkpoint_every),
            ("train.keep_checkpoints", t.keep_checkpoints),
            ("train.max_bad_steps", t.max_bad_steps),
            ("train.tcn.iterations", t.tcn.iterations),
            ("train.tcn.batch_size", t.tcn.batch_size),
            ("train.tcn.window", t.tcn.window),
        ] {
            if v == 0 {
                return Err(format!("{k} must be ≥ 1"));
            }
        }
        if !(t.explode_factor > 1.0) {
            return Err(format!("train.explode_factor must be > 1, got {}", t.explode_factor));
        }
        if !TCN_LOSSES.contains(&t.tcn.loss.as_str()) {
            return Err(format!("train.tcn.loss must be \"latent\" or \"geometry\", got \"{}\"", t.tcn.loss));
        }
        if t.tcn.window > self.model.max_window() {
            return Err(format!(
                "train.tcn.window {} exceeds the temporal CNN's maximum window {}",
                t.tcn.window,
                self.model.max_window()
            ));
        }
        Ok(())
    }
}

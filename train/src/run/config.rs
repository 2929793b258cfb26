//! The training run's configuration: `[model]` (the networks, parsed by `models`) and `[train]`
//! (optimisation, checkpoints, the temporal CNN) from one TOML file, saved resolved as
//! `RUN/config.json`.

use burn::config::Config;
use geometry::config::{ConfigError, non_negative, positive};
use models::config::ModelConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A training config that could not be read or parsed, or does not validate.
#[derive(Debug, thiserror::Error)]
pub enum ConfigLoadError {
    /// A config file that cannot be read, parsed or validated.
    #[error("{}: {msg}", path.display())]
    Invalid {
        /// The config file (or a base it extends).
        path: std::path::PathBuf,
        /// What is wrong with it (the key, where there is one).
        msg: String,
    },
}

fn invalid(path: &Path, msg: impl Into<String>) -> ConfigLoadError {
    ConfigLoadError::Invalid { path: path.to_path_buf(), msg: msg.into() }
}

/// AdamW settings (seed §2.1: α = 1e-3, β = 0.9 / 0.999, ε = 1e-8). Every field is set
/// explicitly because Burn's defaults differ from PyTorch's.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    /// Step size α (the seed's 1e-3).
    pub learning_rate: f64,
    /// First-moment decay β₁ (the seed's 0.9).
    pub beta_1: f32,
    /// Second-moment decay β₂ (the seed's 0.999).
    pub beta_2: f32,
    /// ε of the update's denominator (the seed's 1e-8).
    pub epsilon: f32,
    /// Decoupled weight decay (the seed does not state it; PyTorch's AdamW default is 0.01).
    pub weight_decay: f32,
}

/// The temporal CNN's loss: `latent`, MSE to the clothing encoder's μ (the baseline);
/// `geometry`, MSE (mm²) of the clothing vertices decoded from the predicted latent by the
/// trained (frozen) decoder against the frame's registered clothing vertices (unposed).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum TcnLoss {
    /// MSE to the clothing encoder's μ.
    Latent,
    /// MSE (mm²) of the clothing vertices decoded from the predicted latent against the registered
    /// ones, unposed.
    Geometry,
}

impl TcnLoss {
    /// The value as written in configs (`"latent"` or `"geometry"`).
    pub fn name(self) -> &'static str {
        match self {
            TcnLoss::Latent => "latent",
            TcnLoss::Geometry => "geometry",
        }
    }
}

impl std::str::FromStr for TcnLoss {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "latent" => Ok(TcnLoss::Latent),
            "geometry" => Ok(TcnLoss::Geometry),
            _ => Err(format!("temporal CNN loss must be \"latent\" or \"geometry\", got \"{s}\"")),
        }
    }
}

/// Temporal CNN training (seed §2.2.2): pose windows → clothing latent μ.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TcnTrainConfig {
    /// Optimisation iterations.
    pub iterations: usize,
    /// Pose windows per batch.
    pub batch_size: usize,
    /// Default window length L (15 or 30 in the paper).
    pub window: usize,
    /// The training loss.
    pub loss: TcnLoss,
    /// AdamW settings of the temporal CNN.
    pub optimizer: OptimizerConfig,
}

/// The `[train]` table: optimisation of the two-layer networks (Eq. 1 + 2), checkpoints, validation
/// and the temporal CNN.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Optimisation iterations.
    pub iterations: usize,
    /// (frame, camera) samples per batch.
    pub batch_size: usize,
    /// AdamW settings (`[train.optimizer]`).
    pub optimizer: OptimizerConfig,
    /// A checkpoint every this many iterations (and at the last).
    pub checkpoint_every: usize,
    /// Complete checkpoints kept (the oldest are deleted).
    pub keep_checkpoints: usize,
    /// Seed of the data order and the latent noise.
    pub seed: u64,
    /// A loss above `explode_factor ×` the median of the last 50 is treated like a non-finite one.
    pub explode_factor: f64,
    /// Give up after this many rolled-back batches in a row.
    pub max_bad_steps: usize,
    /// The held-out loss (Eq. 1 + 2 at z = μ) every N iterations in metrics.csv's `validation`
    /// column (0: never).
    #[serde(default)]
    pub validate_every: usize,
    /// Validation samples scored each time, evenly spaced over the held-out (frame, camera) pairs.
    #[serde(default = "default_validation_samples")]
    pub validation_samples: usize,
    /// The temporal CNN's training (`[train.tcn]`).
    pub tcn: TcnTrainConfig,
}

/// The clothing texture `align` draws while fitting a chunk ([`crate::fit::inverse::TextureMode`]),
/// `inverse_rendering.align.texture` / `--texture`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AlignTexture {
    /// The network's, fitted along.
    Decoded,
    /// The network's, held.
    Frozen,
    /// The anchor's view-independent texture averaged over every frame, held (with each view's
    /// residual and shadow): one printed pattern for the whole sequence, onto which the photos
    /// can only move the geometry.
    Shared,
    /// The photos themselves unwrapped onto the anchor's clothing of every frame and averaged (at
    /// `photo_texture_size`), held: one printed pattern too.
    Photo,
}

impl AlignTexture {
    /// The values, as written in configs and on the command line.
    pub const NAMES: [&'static str; 4] = ["decoded", "frozen", "shared", "photo"];
}

impl std::str::FromStr for AlignTexture {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "decoded" => Ok(AlignTexture::Decoded),
            "frozen" => Ok(AlignTexture::Frozen),
            "shared" => Ok(AlignTexture::Shared),
            "photo" => Ok(AlignTexture::Photo),
            _ => Err(format!("'{s}' is not one of {}", AlignTexture::NAMES.join(", "))),
        }
    }
}

/// Photometric texture alignment (Section 5.4, seed §2.1): the anchor avatar fine-tuned by
/// inverse rendering on each temporal chunk of the sequence.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AlignConfig {
    /// Frames per chunk.
    pub chunk: usize,
    /// Inverse-rendering iterations per chunk.
    pub iterations: usize,
    /// The seed's 1e-4 (the other AdamW settings are `inverse_rendering.optimizer`'s).
    pub learning_rate: f64,
    /// The clothing texture drawn while fitting a chunk (`"decoded"`, `"frozen"`, `"shared"` or
    /// `"photo"`: [`AlignTexture`]).
    #[serde(deserialize_with = "align_texture")]
    pub texture: AlignTexture,
    /// Texels per side of the `"photo"` texture: near the photos' resolution of the garment, so
    /// that the printed pattern survives (the network's maps are coarser).
    #[serde(default = "default_photo_texture_size")]
    pub photo_texture_size: usize,
}

/// `texture`, refused naming its key and the values (serde's own message names neither).
fn align_texture<'de, D: serde::Deserializer<'de>>(d: D) -> Result<AlignTexture, D::Error> {
    let s = String::deserialize(d)?;
    s.parse().map_err(|e| serde::de::Error::custom(format!("inverse_rendering.align.texture: {e}")))
}

fn default_validation_samples() -> usize {
    16
}

fn default_photo_texture_size() -> usize {
    256
}

/// Inverse rendering with the two-layer representation (Section 5.3, Eq. 3 and 4; seed §2.1).
/// The terms are the project's reading of Eq. 3, written in [`crate::fit::inverse`].
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InverseRenderingConfig {
    /// The seed's 100k.
    pub iterations: usize,
    /// (frame, camera) samples per iteration (the seed's 8).
    pub batch_size: usize,
    /// A checkpoint every this many iterations (and at the last).
    pub checkpoint_every: usize,
    /// Complete checkpoints kept (the oldest are deleted).
    pub keep_checkpoints: usize,
    /// Seed of the sample order and the latent noise.
    pub seed: u64,
    /// λ_i: L1 of the composite against the photo inside the subject mask (0–255 units).
    pub lambda_image: f64,
    /// λ_m: L1 of the rendered coverages against the segmentation masks.
    pub lambda_mask: f64,
    /// λ_v: mean squared distance (mm²) of the decoded vertices to the registration.
    pub lambda_vertex: f64,
    /// λ_lap: mean squared Laplacian difference (mm²) to the registration.
    pub lambda_laplacian: f64,
    /// Weight of the clothing VAE's KL term.
    pub lambda_kl: f64,
    /// Eq. 4's depth falloff c (mm).
    pub depth_falloff_mm: f64,
    /// Images and cameras are downsampled by this integer factor (box filter) before rendering.
    pub image_scale: usize,
    /// AdamW settings (`[inverse_rendering.optimizer]`); the step size of alignment is
    /// `align.learning_rate`.
    pub optimizer: OptimizerConfig,
    /// Photometric texture alignment (`[inverse_rendering.align]`).
    pub align: AlignConfig,
}

/// Everything a run needs, saved as `RUN/config.json`.
#[derive(Config, Debug)]
pub struct TrainingConfig {
    /// The networks (`[model]`, parsed by `models`).
    pub model: ModelConfig,
    /// Training of the two-layer networks and the temporal CNN (`[train]`).
    pub train: TrainConfig,
    /// Inverse rendering and photometric texture alignment (`[inverse_rendering]`).
    pub inverse_rendering: InverseRenderingConfig,
}

/// A config's TOML with `extends = "BASE.toml"` resolved ([`geometry::config::resolve_extends`];
/// the binary's `read` also finds the configs it carries).
pub fn resolve_extends(
    text: &str,
    path: &Path,
    read: &dyn Fn(&Path) -> Result<String, ConfigLoadError>,
) -> Result<String, ConfigLoadError> {
    geometry::config::resolve_extends(text, path, read, &|p, m| invalid(p, m))
}

/// Reads a config file (for [`resolve_extends`]).
pub fn read_config_file(path: &Path) -> Result<String, ConfigLoadError> {
    std::fs::read_to_string(path).map_err(|e| invalid(path, e.to_string()))
}

impl TrainingConfig {
    /// The config of a TOML text (`path` names it in errors; an `extends` is read from disk).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<TrainingConfig, ConfigLoadError> {
        Self::from_toml_str_with(text, path, &read_config_file)
    }

    /// [`Self::from_toml_str`], its `extends` read with `read` ([`resolve_extends`]).
    pub fn from_toml_str_with(
        text: &str,
        path: &Path,
        read: &dyn Fn(&Path) -> Result<String, ConfigLoadError>,
    ) -> Result<TrainingConfig, ConfigLoadError> {
        let text = &resolve_extends(text, path, read)?;
        let model = ModelConfig::from_toml_str(text).map_err(|e| invalid(path, e.to_string()))?;
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| invalid(path, e.to_string()))?;
        let t = doc.get("train").cloned().ok_or_else(|| invalid(path, "missing table [train]"))?;
        let train: TrainConfig =
            t.try_into().map_err(|e: toml::de::Error| invalid(path, format!("[train]: {}", e.message())))?;
        let ir =
            doc.get("inverse_rendering").cloned().ok_or_else(|| invalid(path, "missing table [inverse_rendering]"))?;
        let inverse_rendering: InverseRenderingConfig = ir
            .try_into()
            .map_err(|e: toml::de::Error| invalid(path, format!("[inverse_rendering]: {}", e.message())))?;
        let c = TrainingConfig { model, train, inverse_rendering };
        c.validate().map_err(|m| invalid(path, m.to_string()))?;
        Ok(c)
    }

    /// Reads, resolves and validates the config file at `path`.
    pub fn load(path: &Path) -> Result<TrainingConfig, ConfigLoadError> {
        Self::from_toml_str(&read_config_file(path)?, path)
    }

    /// Checks every value's range (optimiser settings, loss weights, counts ≥ 1, the window against
    /// the temporal CNN's maximum); the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = &self.train;
        let opt = |k: &str, o: &OptimizerConfig| -> Result<(), ConfigError> {
            positive(format!("{k}.learning_rate"), o.learning_rate)?;
            for (name, b) in [("beta_1", o.beta_1), ("beta_2", o.beta_2)] {
                if !(0.0..1.0).contains(&b) {
                    return Err(ConfigError::invalid(format!("{k}.{name}"), format!("must be in [0, 1), got {b}")));
                }
            }
            if !(o.epsilon > 0.0) {
                return Err(ConfigError::invalid(format!("{k}.epsilon"), format!("must be > 0, got {}", o.epsilon)));
            }
            if !(o.weight_decay >= 0.0) {
                return Err(ConfigError::invalid(
                    format!("{k}.weight_decay"),
                    format!("must be ≥ 0, got {}", o.weight_decay),
                ));
            }
            Ok(())
        };
        opt("train.optimizer", &t.optimizer)?;
        opt("train.tcn.optimizer", &t.tcn.optimizer)?;
        let ir = &self.inverse_rendering;
        opt("inverse_rendering.optimizer", &ir.optimizer)?;
        positive("inverse_rendering.align.learning_rate", ir.align.learning_rate)?;
        for (k, v) in [
            ("lambda_image", ir.lambda_image),
            ("lambda_mask", ir.lambda_mask),
            ("lambda_vertex", ir.lambda_vertex),
            ("lambda_laplacian", ir.lambda_laplacian),
            ("lambda_kl", ir.lambda_kl),
        ] {
            non_negative(format!("inverse_rendering.{k}"), v)?;
        }
        if !(ir.depth_falloff_mm > 0.0) {
            return Err(ConfigError::invalid(
                "inverse_rendering.depth_falloff_mm",
                format!("must be > 0, got {}", ir.depth_falloff_mm),
            ));
        }
        for (k, v) in [
            ("train.iterations", t.iterations),
            ("train.batch_size", t.batch_size),
            ("train.checkpoint_every", t.checkpoint_every),
            ("train.keep_checkpoints", t.keep_checkpoints),
            ("train.max_bad_steps", t.max_bad_steps),
            ("train.validation_samples", t.validation_samples),
            ("train.tcn.iterations", t.tcn.iterations),
            ("train.tcn.batch_size", t.tcn.batch_size),
            ("train.tcn.window", t.tcn.window),
            ("inverse_rendering.iterations", ir.iterations),
            ("inverse_rendering.batch_size", ir.batch_size),
            ("inverse_rendering.checkpoint_every", ir.checkpoint_every),
            ("inverse_rendering.keep_checkpoints", ir.keep_checkpoints),
            ("inverse_rendering.image_scale", ir.image_scale),
            ("inverse_rendering.align.chunk", ir.align.chunk),
            ("inverse_rendering.align.iterations", ir.align.iterations),
            ("inverse_rendering.align.photo_texture_size", ir.align.photo_texture_size),
        ] {
            if v == 0 {
                return Err(ConfigError::invalid(k, "must be ≥ 1"));
            }
        }
        if !(t.explode_factor > 1.0) {
            return Err(ConfigError::invalid("train.explode_factor", format!("must be > 1, got {}", t.explode_factor)));
        }
        if t.tcn.window > self.model.max_window() {
            return Err(ConfigError::invalid(
                "train.tcn.window",
                format!("{} exceeds the temporal CNN's maximum window {}", t.tcn.window, self.model.max_window()),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(name: &str) -> (std::path::PathBuf, String) {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs").join(name);
        let text = std::fs::read_to_string(&p).unwrap();
        (p, text)
    }

    #[test]
    fn every_config_loads_with_the_seeds_inverse_rendering_weights() {
        for name in ["paper.toml", "quality.toml", "small.toml", "tiny.toml"] {
            let (p, _) = config(name);
            let c = TrainingConfig::load(&p).unwrap_or_else(|e| panic!("{e}"));
            let ir = &c.inverse_rendering;
            // Seed §2.1: λ_i 10, λ_m 1000, λ_v 0.001, λ_lap 100, c = 10 mm, 1e-4 for alignment.
            assert_eq!(
                (ir.lambda_image, ir.lambda_mask, ir.lambda_vertex, ir.lambda_laplacian, ir.depth_falloff_mm),
                (10.0, 1000.0, 0.001, 100.0, 10.0),
                "{name}"
            );
            assert_eq!((ir.optimizer.learning_rate, ir.align.learning_rate), (1e-3, 1e-4), "{name}");
        }
        let paper = TrainingConfig::load(&config("paper.toml").0).unwrap();
        assert_eq!((paper.inverse_rendering.iterations, paper.inverse_rendering.batch_size), (100_000, 8));
    }

    #[test]
    fn the_single_layer_config_is_small_with_one_layer() {
        let small = TrainingConfig::load(&config("small.toml").0).unwrap();
        let single = TrainingConfig::load(&config("single-layer.toml").0).unwrap();
        let mut expected = small.clone();
        expected.model.layers = models::config::ModelLayers::Single;
        expected.model.body.use_latent = true;
        // The one layer's section stands in for the absent clothing table.
        expected.model.clothing = expected.model.body.layer.clone();
        assert_eq!(single.model, expected.model);
        assert_eq!(single.train, expected.train);
        assert_eq!(single.inverse_rendering, expected.inverse_rendering);
        assert!(single.model.is_single_layer() && !small.model.is_single_layer());
        // A clothing table, or no latent, is refused with the key named.
        let (_, text) = config("single-layer.toml");
        let with_clothing = format!("{text}\n[model.clothing]\nuv_size = 64\n");
        let e = TrainingConfig::from_toml_str(&with_clothing, Path::new("s.toml")).unwrap_err().to_string();
        assert!(e.contains("model.clothing"), "{e}");
        let no_latent = text.replace("use_latent = true", "use_latent = false");
        let e = TrainingConfig::from_toml_str(&no_latent, Path::new("s.toml")).unwrap_err().to_string();
        assert!(e.contains("model.body.use_latent"), "{e}");
    }

    #[test]
    fn the_alignment_config_is_small_with_its_four_measured_changes() {
        let small = TrainingConfig::load(&config("small.toml").0).unwrap();
        let align = TrainingConfig::load(&config("align.toml").0).unwrap();
        let mut expected = small.clone();
        expected.model.loss.lambda_laplacian = 0.5;
        expected.train.iterations = 2000;
        expected.inverse_rendering.lambda_laplacian = 1.0;
        expected.inverse_rendering.align.learning_rate = 1e-3;
        expected.inverse_rendering.align.iterations = 2400;
        assert_eq!(align.train, expected.train);
        assert_eq!(align.model, expected.model);
        assert_eq!(align.inverse_rendering, expected.inverse_rendering);
    }

    #[test]
    fn the_training_hash_ignores_inverse_rendering_and_the_inverse_hash_does_not() {
        let a = TrainingConfig::load(&config("tiny.toml").0).unwrap();
        let mut b = a.clone();
        b.inverse_rendering.lambda_mask = 10.0;
        let train_hash = |c: &TrainingConfig| crate::run::folder::config_json(c).1;
        assert_eq!(train_hash(&a), train_hash(&b));
        assert_ne!(crate::run::folder::inverse_config_hash(&a), crate::run::folder::inverse_config_hash(&b));
        // `model.layers` is left out of a two-layer config's hash (runs from before it load) and
        // counts for a single-layer one.
        let json = crate::run::folder::config_json(&a).0;
        assert!(json.contains("\"layers\": \"two\""), "{json}");
        let mut single = a.clone();
        single.model.layers = models::config::ModelLayers::Single;
        assert_ne!(train_hash(&a), train_hash(&single));
        // How long inverse rendering runs is not part of it (a run can be extended and resumed).
        let mut c = a.clone();
        c.inverse_rendering.iterations += 10;
        assert_eq!(crate::run::folder::inverse_config_hash(&a), crate::run::folder::inverse_config_hash(&c));
        let mut d = a.clone();
        d.model.loss.lambda_kl = 2.0;
        assert_ne!(train_hash(&a), train_hash(&d));
        // The validation settings change nothing of the training: runs from before they existed,
        // and runs validated more or less often, share the hash.
        let mut e = a.clone();
        (e.train.validate_every, e.train.validation_samples) = (0, 1);
        assert_eq!(train_hash(&a), train_hash(&e));
        assert_eq!(crate::run::folder::inverse_config_hash(&a), crate::run::folder::inverse_config_hash(&e));
        // A texture branch past the geometry counts; its absence hashes as before it existed.
        let json = crate::run::folder::config_json(&a).0;
        assert!(!json.contains("\"texture_size\"") && !json.contains("\"texture_channels\""), "{json}");
    }

    #[test]
    fn bad_inverse_rendering_keys_are_named() {
        let (p, text) = config("tiny.toml");
        for (from, to, says) in [
            ("texture = \"photo\"", "texture = \"blurred\"", "inverse_rendering.align.texture"),
            ("image_scale = 1", "image_scale = 0", "inverse_rendering.image_scale"),
            ("lambda_mask = 1000.0", "lambda_mask = -1.0", "inverse_rendering.lambda_mask"),
            ("depth_falloff_mm = 10.0", "depth_falloff_mm = 0.0", "inverse_rendering.depth_falloff_mm"),
        ] {
            assert!(text.contains(from), "{from}");
            let e = TrainingConfig::from_toml_str(&text.replacen(from, to, 1), &p).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("tiny.toml"), "{e}");
        }
        let e = TrainingConfig::from_toml_str(
            &text.replace("[inverse_rendering.align]", "[inverse_rendering.aligned]"),
            &p,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("[inverse_rendering]"), "{e}");
    }
}

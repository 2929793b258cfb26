//! twolayer's subcommands as library functions, one file per group: each command's arguments
//! (a `clap::Args` struct, so the binary parses them), its `run`, and what it prints for people
//! ([`say!`], progress displays, `--json` summaries: [`output`], [`progress`]). The work itself
//! is the library crates' (`data`, `register`, `train`, …); a command reads its config, calls
//! them and prints their summary. The binary (`src/main.rs`) is the table of subcommands.
//!
//! [`demo::run`] is the main job as one call: every stage of the pipeline on the embedded
//! defaults, driven by `configs/demo.toml`.

pub mod avatar;
pub mod bench;
pub mod dataset;
pub mod demo;
pub mod drive;
pub mod export;
pub mod fit;
pub mod fuzz;
pub mod info;
pub mod inverse;
pub mod output;
pub mod pose;
pub mod progress;
pub mod register;
pub mod render;
pub mod shard;
pub mod show;
pub mod synth;
pub mod weights;

pub use output::{backend, device, report};
pub use progress::Progress;

/// A clap parser for a `FromStr` type whose values `--help` lists.
pub fn choices<T>(names: &'static [&'static str]) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: std::str::FromStr<Err = String> + Clone + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(names).try_map(|s| s.parse::<T>())
}

/// A progress display in the project's style (see [`progress`]).
pub fn progress_bar(total: u64, what: &str) -> Progress {
    Progress::new(total, what)
}

/// One progress display per stage of a multi-stage command, replaced when the stage changes.
#[derive(Default)]
pub struct StageBars(std::sync::Mutex<Option<(String, Progress)>>);

impl StageBars {
    pub fn update(&self, stage: &str, done: usize, total: usize) {
        let mut b = self.0.lock().expect("progress lock");
        if b.as_ref().is_none_or(|(s, _)| s != stage) {
            if let Some((_, old)) = b.take() {
                old.finish();
            }
            *b = Some((stage.to_string(), progress_bar(total as u64, stage)));
        }
        let (_, pb) = b.as_ref().expect("set above");
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    }

    pub fn finish(&self) {
        if let Some((_, pb)) = self.0.lock().expect("progress lock").take() {
            pb.finish();
        }
    }
}

use std::path::{Path, PathBuf};

/// The default configs, carried by the binary so that `configs/NAME.toml` works from any folder.
const BUNDLED_CONFIGS: [(&str, &str); 10] = [
    ("configs/tiny.toml", include_str!("../../configs/tiny.toml")),
    ("configs/small.toml", include_str!("../../configs/small.toml")),
    ("configs/quality.toml", include_str!("../../configs/quality.toml")),
    ("configs/single-layer.toml", include_str!("../../configs/single-layer.toml")),
    ("configs/paper.toml", include_str!("../../configs/paper.toml")),
    ("configs/align.toml", include_str!("../../configs/align.toml")),
    ("configs/synth.toml", include_str!("../../configs/synth.toml")),
    ("configs/register.toml", include_str!("../../configs/register.toml")),
    ("configs/register-array.toml", include_str!("../../configs/register-array.toml")),
    ("configs/demo.toml", include_str!("../../configs/demo.toml")),
];

/// A config file's text: the file when it exists, otherwise — for one of the default names
/// `configs/NAME.toml` — the copy the binary carries.
pub fn config_text(path: &Path) -> anyhow::Result<String> {
    read_config(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

fn read_config(path: &Path) -> std::io::Result<String> {
    match std::fs::read_to_string(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            BUNDLED_CONFIGS.iter().find(|(name, _)| Path::new(name) == path).map(|(_, text)| text.to_string()).ok_or(e)
        }
        r => r,
    }
}

/// A training config: a TOML file (or one of the bundled `configs/NAME.toml`), or a run's
/// resolved `config.json`, or the run folder that holds it.
pub fn training_config(path: &Path) -> anyhow::Result<train::run::config::TrainingConfig> {
    match run_config_json(path) {
        Some(p) => Ok(train::run::folder::config_from_json(&p)?),
        None => {
            // A base config (`extends`) may be one the binary carries, as the config itself.
            let read = |p: &Path| {
                read_config(p).map_err(|e| train::run::config::ConfigLoadError::Invalid {
                    path: p.to_path_buf(),
                    msg: e.to_string(),
                })
            };
            Ok(train::run::config::TrainingConfig::from_toml_str_with(&config_text(path)?, path, &read)?)
        }
    }
}

/// The resolved `config.json` that `path` names (a run folder or the file itself), or `None`
/// for a TOML config.
pub fn run_config_json(path: &Path) -> Option<PathBuf> {
    match path.is_dir() {
        true => Some(path.join("config.json")),
        false => path.extension().is_some_and(|e| e == "json").then(|| path.to_path_buf()),
    }
}

/// The clip that drives an avatar by pose (`animate`, `export`, `drive`).
#[derive(clap::Args, Clone, Debug)]
pub struct ClipArgs {
    /// BVH clip (default: the committed CMU 01_01).
    #[arg(long)]
    pub bvh: Option<PathBuf>,
    /// Frames of the clip resampled to --fps (default: the first 60).
    #[arg(long)]
    pub frames: Option<data::frames::FrameRange>,
    /// Frame rate the clip is resampled to (frames per second).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f32,
    /// Temporal CNN window (default: the run config's).
    #[arg(long)]
    pub window: Option<usize>,
}

impl ClipArgs {
    /// The committed CMU 01_01 clip's first `frames` (`A..B`) at 30 fps, the run's window.
    pub fn frames(frames: &str) -> anyhow::Result<ClipArgs> {
        Ok(ClipArgs { bvh: None, frames: Some(frames.parse().map_err(anyhow::Error::msg)?), fps: 30.0, window: None })
    }

    pub fn drive(&self) -> train::drive::animate::PoseClip {
        let bvh = self.bvh.clone().unwrap_or(data::AssetPaths::default().bvh);
        train::drive::animate::PoseClip { bvh, frames: self.frames, fps: self.fps, window: self.window }
    }
}

/// Body asset overrides shared by the commands (defaults: the committed MakeHuman assets).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct BodyArgs {
    /// MakeHuman-format OBJ (decimetres; converted to mm at load).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// MakeHuman rig JSON.
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// MakeHuman weights JSON.
    #[arg(long)]
    pub weights: Option<PathBuf>,
}

impl BodyArgs {
    pub fn load(&self) -> anyhow::Result<geometry::body::BodyModel> {
        let d = data::AssetPaths::default();
        let mesh = self.mesh.clone().unwrap_or(d.base_obj);
        let rig = self.rig.clone().unwrap_or(d.rig);
        let weights = self.weights.clone().unwrap_or(d.weights);
        Ok(geometry::body::BodyModel::load(&mesh, &rig, &weights)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every file in `configs/` is carried by the binary, byte for byte.
    #[test]
    fn every_config_is_bundled() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let mut files: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".toml"))
            .collect();
        files.sort();
        let mut bundled: Vec<String> =
            BUNDLED_CONFIGS.iter().map(|(n, _)| n.trim_start_matches("configs/").to_string()).collect();
        bundled.sort();
        assert_eq!(files, bundled);
        for (name, text) in BUNDLED_CONFIGS {
            assert_eq!(std::fs::read_to_string(dir.join(name.trim_start_matches("configs/"))).unwrap(), text, "{name}");
        }
    }

    /// Every bundled config loads with its reader and validates: the bundled texts written to a
    /// folder of their own (the training configs' `extends` bases beside them), synth and
    /// registration configs by theirs, training configs as the commands read them.
    #[test]
    fn every_bundled_config_loads() {
        let elsewhere = tempfile::tempdir().unwrap();
        let file = |name: &str| elsewhere.path().join(Path::new(name).file_name().unwrap());
        for (name, text) in BUNDLED_CONFIGS {
            std::fs::write(file(name), text).unwrap();
        }
        for (name, _) in BUNDLED_CONFIGS {
            let path = file(name);
            let loaded = match path.file_name().unwrap().to_str().unwrap() {
                "synth.toml" => data::synth::config::SynthConfig::load(&path).map(drop).map_err(|e| e.to_string()),
                "demo.toml" => demo::config::DemoConfig::from_toml(&std::fs::read_to_string(&path).unwrap(), &path)
                    .map(drop)
                    .map_err(|e| e.to_string()),
                f if f.starts_with("register") => {
                    ::register::config::RegisterConfig::load(&path).map(drop).map_err(|e| e.to_string())
                }
                _ => training_config(&path).map(drop).map_err(|e| e.to_string()),
            };
            assert!(loaded.is_ok(), "{name}: {:?}", loaded.err());
        }
    }
}

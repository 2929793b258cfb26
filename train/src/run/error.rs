//! The training crate's errors: each says what failed and names the file, folder, option or
//! device it concerns.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Data(#[from] data::DataError),
    #[error(transparent)]
    Checkpoint(#[from] crate::run::checkpoint::CheckpointError),
    #[error(transparent)]
    Geometry(#[from] geometry::GeometryError),
    /// A dataset that does not fit the run's config (layers, sizes, vertex counts).
    #[error(transparent)]
    Context(#[from] crate::run::context::ContextError),
    /// A file or folder that could not be read, written, created or removed.
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    /// A file or folder whose content is wrong: a run, a dataset, a capture, weights, a config.
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    /// A command-line option or config value out of its range.
    #[error("{name} {message}")]
    Value { name: String, message: String },
    /// A config that does not validate (it names the key).
    #[error("{0}")]
    Config(#[from] geometry::config::ConfigError),
    /// A training loop whose loss went bad (NaN, or exploding) beyond what roll-back repairs.
    #[error("{0}")]
    Diverged(String),
    /// The compute device could not be set up or synchronised.
    #[error("device: {0}")]
    Device(String),
    /// A network that cannot be built as configured.
    #[error("model: {0}")]
    Model(String),
    /// A sample of the Burn dataset that could not be read.
    #[error("dataset sample: {0}")]
    Sample(String),
}

impl TrainError {
    pub fn io(path: &Path, source: std::io::Error) -> TrainError {
        TrainError::Io { path: path.to_path_buf(), error: source }
    }

    pub fn invalid(path: &Path, message: impl Into<String>) -> TrainError {
        TrainError::Invalid { path: path.to_path_buf(), message: message.into() }
    }

    /// `name` is the option or key (`--seeds`, `window`), `message` what it must be.
    pub fn value(name: &str, message: impl Into<String>) -> TrainError {
        TrainError::Value { name: name.to_string(), message: message.into() }
    }

    pub fn sample(e: burn::data::dataset::DatasetError) -> TrainError {
        TrainError::Sample(e.to_string())
    }
}

pub type Result<T> = std::result::Result<T, TrainError>;

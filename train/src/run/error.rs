//! The training crate's errors: each says what failed and names the file, folder, option or
//! device it concerns.

use std::path::{Path, PathBuf};

/// Every error of the training crate's commands.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A dataset that could not be read or is malformed.
    #[error(transparent)]
    Data(#[from] data::DataError),
    /// A checkpoint that could not be written, read or verified.
    #[error(transparent)]
    Checkpoint(#[from] crate::run::checkpoint::CheckpointError),
    /// An error of the `geometry` crate: a file it could not read, write or parse, or a UV mapping
    /// or glTF export that failed.
    #[error(transparent)]
    Geometry(#[from] geometry::GeometryError),
    /// A dataset that does not fit the run's config (layers, sizes, vertex counts).
    #[error(transparent)]
    Context(#[from] crate::run::context::ContextError),
    /// A file or folder that could not be read, written, created or removed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the operating system said.
        error: std::io::Error,
    },
    /// A file or folder whose content is wrong: a run, a dataset, a capture, weights, a config.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A command-line option or config value out of its range.
    #[error("{name} {message}")]
    Value {
        /// The option or key (`--seeds`, `window`).
        name: String,
        /// What it must be.
        message: String,
    },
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
    /// A [`TrainError::Io`] for `path`.
    pub fn io(path: &Path, source: std::io::Error) -> TrainError {
        TrainError::Io { path: path.to_path_buf(), error: source }
    }

    /// A [`TrainError::Invalid`] for `path`.
    pub fn invalid(path: &Path, message: impl Into<String>) -> TrainError {
        TrainError::Invalid { path: path.to_path_buf(), message: message.into() }
    }

    /// `name` is the option or key (`--seeds`, `window`), `message` what it must be.
    pub fn value(name: &str, message: impl Into<String>) -> TrainError {
        TrainError::Value { name: name.to_string(), message: message.into() }
    }

    /// A [`TrainError::Sample`] of a Burn dataset error.
    pub fn sample(e: burn::data::dataset::DatasetError) -> TrainError {
        TrainError::Sample(e.to_string())
    }
}

/// The training crate's result, its error a [`TrainError`].
pub type Result<T> = std::result::Result<T, TrainError>;

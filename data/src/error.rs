//! Errors of the data crate: each names the file or folder and the problem.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error(transparent)]
    Geometry(#[from] geometry::GeometryError),
    #[error("{}: {msg}", path.display())]
    Invalid { path: PathBuf, msg: String },
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
}

pub type Result<T> = std::result::Result<T, DataError>;

impl DataError {
    pub fn invalid(path: &Path, msg: impl Into<String>) -> Self {
        DataError::Invalid { path: path.to_path_buf(), msg: msg.into() }
    }
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        DataError::Io { path: path.to_path_buf(), error: source }
    }
}

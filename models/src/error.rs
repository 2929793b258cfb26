//! Errors of the models crate.

use thiserror::Error;

/// A model configuration that does not parse or does not validate; `key` names the offending
/// TOML key (e.g. `model.body.uv_size`).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    #[error("config does not parse as TOML: {0}")]
    Parse(String),
    #[error("config key `{key}`: {message}")]
    Invalid { key: String, message: String },
}

impl ConfigError {
    pub fn invalid(key: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError::Invalid { key: key.into(), message: message.into() }
    }

    /// The key an `Invalid` error names.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            ConfigError::Parse(_) => None,
        }
    }
}

/// Conditioning masks cannot be built from the given mapping, weights and rig.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("conditioning masks: {0}")]
pub struct MaskError(pub String);

/// Two networks cannot be combined into one grouped module (different architectures).
#[derive(Debug, Error, Clone, PartialEq)]
#[error("cannot group the decoders: {0}")]
pub struct GroupError(pub String);

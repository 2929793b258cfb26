//! Errors of the models crate.

use thiserror::Error;

/// A model configuration that does not parse or does not validate (the workspace's one config
/// error type; `key` names the offending TOML key, e.g. `model.body.uv_size`).
pub use geometry::config::ConfigError;

/// Conditioning masks cannot be built from the given mapping, weights and rig.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("conditioning masks: {0}")]
pub struct MaskError(pub String);

/// Two networks cannot be combined into one grouped module (different architectures).
#[derive(Debug, Error, Clone, PartialEq)]
#[error("cannot group the decoders: {0}")]
pub struct GroupError(pub String);

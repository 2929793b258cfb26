//! The error of a config's checks, one type for every crate's configs (synth, registration,
//! sliding, networks, training): the offending key as a dotted path from the file's root table
//! (`tracking.pose_max_distance_mm`, `model.body.uv_size`) and what is wrong with its value. The
//! loaders add the file's path.

use thiserror::Error;

/// A config that does not parse or whose value at `key` is refused.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_invalid_value_names_its_key() {
        let e = ConfigError::invalid("tracking.pose_iterations", "must be ≥ 1, got 0");
        assert_eq!(e.key(), Some("tracking.pose_iterations"));
        assert_eq!(e.to_string(), "config key `tracking.pose_iterations`: must be ≥ 1, got 0");
        assert_eq!(ConfigError::Parse("x".into()).key(), None);
    }
}

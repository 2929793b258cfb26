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

/// `Ok` when `v` is finite and > 0; else `key`'s error "must be > 0, got v" (`v` as written).
pub fn positive<T: Copy + Into<f64> + std::fmt::Display>(key: impl Into<String>, v: T) -> Result<(), ConfigError> {
    let x: f64 = v.into();
    if x > 0.0 && x.is_finite() { Ok(()) } else { Err(ConfigError::invalid(key, format!("must be > 0, got {v}"))) }
}

/// `Ok` when `v` is finite and ≥ 0; else `key`'s error "must be ≥ 0, got v".
pub fn non_negative<T: Copy + Into<f64> + std::fmt::Display>(key: impl Into<String>, v: T) -> Result<(), ConfigError> {
    let x: f64 = v.into();
    if x >= 0.0 && x.is_finite() { Ok(()) } else { Err(ConfigError::invalid(key, format!("must be ≥ 0, got {v}"))) }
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

    #[test]
    fn ranges_refuse_nan_infinity_and_the_wrong_side_of_zero() {
        assert!(positive("a", 0.5f32).is_ok() && non_negative("a", 0.0f64).is_ok());
        assert_eq!(positive("a.b", 0.0f32).unwrap_err().to_string(), "config key `a.b`: must be > 0, got 0");
        // An f32 is printed as written, not widened.
        assert!(positive("a", -0.1f32).unwrap_err().to_string().ends_with("got -0.1"));
        assert!(positive("a", f32::INFINITY).is_err() && positive("a", f64::NAN).is_err());
        assert_eq!(non_negative("c", -1.5f32).unwrap_err().to_string(), "config key `c`: must be ≥ 0, got -1.5");
        assert!(non_negative("c", f64::INFINITY).is_err() && non_negative("c", f32::NAN).is_err());
    }
}

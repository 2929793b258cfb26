//! What every crate's configs (synth, registration, networks, training, demo) share: the error
//! of a config's checks — the offending key as a dotted path from the file's root table
//! (`tracking.pose_max_distance_mm`, `model.body.uv_size`) and what is wrong with its value; the
//! loaders add the file's path —, range checks, and the project's one policy for config files:
//!
//! **Every key is written in the file or inherited from the base it names** (`extends =
//! "BASE.toml"`, [`resolve_extends`]); no key silently takes a value from the code
//! ([`missing_keys`]). A config file is the record of what ran: read later, it means the same even
//! when a default in the code has moved, and a misspelt key or section is caught when it is read
//! instead of falling back to a default. The bundled files (`configs/`) hold every key; a user's
//! file names one of them as its base and holds only what it changes. Keys whose absence means
//! "none" (an optional BVH, a template frame chosen by the registration) stay optional.

use std::path::Path;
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

/// `text` with `extends = "BASE.toml"` resolved: the base's tables (its own `extends` resolved
/// first) with this file's keys laid over them, table by table; the base's path is relative to
/// this file's folder, and `read` reads a config's text (a loader's may also find the configs the
/// project carries). A text without `extends` comes back unchanged. `invalid` makes the loader's
/// error for a file and a message.
pub fn resolve_extends<E>(
    text: &str,
    path: &Path,
    read: &dyn Fn(&Path) -> Result<String, E>,
    invalid: &dyn Fn(&Path, String) -> E,
) -> Result<String, E> {
    /// The table of `text` with its `extends` resolved, and whether it had one.
    fn resolve<E>(
        text: &str,
        path: &Path,
        read: &dyn Fn(&Path) -> Result<String, E>,
        invalid: &dyn Fn(&Path, String) -> E,
        depth: usize,
    ) -> Result<(toml::Table, bool), E> {
        let mut doc: toml::Table = text.parse().map_err(|e: toml::de::Error| invalid(path, e.to_string()))?;
        let Some(base) = doc.remove("extends") else { return Ok((doc, false)) };
        let base = base.as_str().ok_or_else(|| invalid(path, "extends: expected the path of a config".into()))?;
        if depth >= 8 {
            return Err(invalid(path, format!("extends = \"{base}\": more than 8 configs deep (a cycle?)")));
        }
        let base_path = path.parent().unwrap_or(Path::new("")).join(base);
        let (mut merged, _) = resolve(&read(&base_path)?, &base_path, read, invalid, depth + 1)?;
        overlay(&mut merged, doc);
        Ok((merged, true))
    }
    /// `over`'s keys into `base`, tables merged key by key.
    fn overlay(base: &mut toml::Table, over: toml::Table) {
        for (k, v) in over {
            match (base.get_mut(&k), v) {
                (Some(toml::Value::Table(b)), toml::Value::Table(o)) => overlay(b, o),
                (_, v) => {
                    base.insert(k, v);
                }
            }
        }
    }
    match resolve(text, path, read, invalid, 0)? {
        (_, false) => Ok(text.to_string()),
        (t, true) => toml::to_string(&t).map_err(|e| invalid(path, e.to_string())),
    }
}

/// The keys of `complete` (a whole config, serialised: every key it has) that `given` lacks, as
/// dotted paths in `complete`'s order; tables are compared key by key except those named in
/// `values` (dotted paths of tables that are one value, such as a map of shape weights).
pub fn missing_keys(given: &toml::Table, complete: &toml::Table, values: &[&str]) -> Vec<String> {
    fn walk(given: &toml::Table, complete: &toml::Table, values: &[&str], prefix: &str, out: &mut Vec<String>) {
        for (k, v) in complete {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match (given.get(k), v) {
                (None, _) => out.push(key),
                (Some(toml::Value::Table(g)), toml::Value::Table(c)) if !values.contains(&key.as_str()) => {
                    walk(g, c, values, &key, out)
                }
                _ => {}
            }
        }
    }
    let mut out = Vec::new();
    walk(given, complete, values, "", &mut out);
    out
}

/// Checks the policy ([`missing_keys`] of `given` against `complete`): the first missing key's
/// error says how to set it or inherit it from `base`, the bundled file of the kind.
pub fn require_every_key(
    given: &toml::Table,
    complete: &toml::Table,
    values: &[&str],
    base: &str,
) -> Result<(), ConfigError> {
    let missing = missing_keys(given, complete, values);
    match missing.first() {
        None => Ok(()),
        Some(k) => Err(ConfigError::invalid(
            k.clone(),
            format!(
                "missing{} (every key is written in the file or inherited: set it, or begin the file with `extends = \"{base}\"` to take the bundled values of the keys it does not set)",
                if missing.len() > 1 { format!(", and {} more", missing.len() - 1) } else { String::new() }
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_keys_are_named_tables_deep_and_value_tables_whole() {
        let complete: toml::Table = "a = 1\n[b]\nc = 2\nd = 3\n[b.e]\nf = 4\n[m]\nx = 1.0\n".parse().unwrap();
        let given: toml::Table = "a = 5\n[b]\nd = 3\n[m]\ny = 2.0\n".parse().unwrap();
        assert_eq!(missing_keys(&given, &complete, &["m"]), vec!["b.c", "b.e"]);
        // Without `m` named as one value, its keys are compared too.
        assert_eq!(missing_keys(&given, &complete, &[]), vec!["b.c", "b.e", "m.x"]);
        assert!(missing_keys(&complete, &complete, &[]).is_empty());
        let e = require_every_key(&"a = 1\n".parse().unwrap(), &complete, &["m"], "x.toml").unwrap_err();
        assert_eq!(e.key(), Some("b"));
        assert!(e.to_string().contains("missing, and 1 more") && e.to_string().contains("extends = \"x.toml\""), "{e}");
    }

    #[test]
    fn extends_lays_a_configs_keys_over_its_base_table_by_table() {
        let dir = tempfile::tempdir().unwrap();
        let w = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
        let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()));
        let invalid = |p: &Path, m: String| format!("{}: {m}", p.display());
        let resolve = |text: &str, name: &str| resolve_extends(text, &dir.path().join(name), &read, &invalid);
        w("base.toml", "top = 1\n[a]\nx = 1\ny = 2\n[a.b]\nz = 3\n");
        w("mid.toml", "extends = \"base.toml\"\n[a]\ny = 20\n");
        let out = resolve("extends = \"mid.toml\"\n[a.b]\nw = 4\n", "top.toml").unwrap();
        let t: toml::Table = out.parse().unwrap();
        assert_eq!(t["top"].as_integer(), Some(1));
        assert_eq!((t["a"]["x"].as_integer(), t["a"]["y"].as_integer()), (Some(1), Some(20)));
        assert_eq!((t["a"]["b"]["z"].as_integer(), t["a"]["b"]["w"].as_integer()), (Some(3), Some(4)));
        assert!(!t.contains_key("extends"));
        // Without `extends` the text is unchanged; a missing base and a cycle are named.
        assert_eq!(resolve("a = 1 # x\n", "c.toml").unwrap(), "a = 1 # x\n");
        let e = resolve("extends = \"nope.toml\"\n", "c.toml").unwrap_err();
        assert!(e.contains("nope.toml"), "{e}");
        w("loop.toml", "extends = \"loop.toml\"\n");
        let e = resolve("extends = \"loop.toml\"\n", "c.toml").unwrap_err();
        assert!(e.contains("a cycle"), "{e}");
    }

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

//! A stage's config file read under the project's policy (`geometry::config`): `extends`
//! resolved — a base with the file name of the stage's bundled config that is not on disk, or is
//! the file itself, is that bundled copy, so `extends = "register.toml"` works from any folder and
//! in a file of that name — and every key of the
//! stage's complete config written or inherited. The synth and registration configs read their
//! files through it.

use crate::error::{DataError, Result};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::Path;

/// The bundled config a stage's files may extend: its file name and its text (every key).
pub struct Bundled {
    /// File name (`synth.toml`).
    pub name: &'static str,
    /// The file's text.
    pub text: &'static str,
}

/// The config of `text` (the file at `path`): first the file's own keys alone, so that an unknown
/// key or a wrong type is named with the file's own line; then with its `extends` resolved,
/// checked to hold every key of `complete` (the stage's defaults; `values`: dotted paths of
/// tables that are one value). The caller checks the values.
pub fn read<T: Serialize + DeserializeOwned>(
    text: &str,
    path: &Path,
    bundled: &Bundled,
    complete: &T,
    values: &[&str],
) -> Result<T> {
    let invalid = |e: &dyn std::fmt::Display| DataError::invalid(path, e.to_string());
    toml::from_str::<T>(&without_extends(text)).map_err(|e| invalid(&e))?;
    let read = |p: &Path| {
        let named = p.file_name().is_some_and(|n| n == bundled.name);
        if named && p == path {
            return Ok(bundled.text.to_string());
        }
        match std::fs::read_to_string(p) {
            Err(e) if named && e.kind() == std::io::ErrorKind::NotFound => Ok(bundled.text.to_string()),
            r => r.map_err(|e| DataError::io(p, e)),
        }
    };
    let text = geometry::config::resolve_extends(text, path, &read, &|p, m| DataError::invalid(p, m))?;
    let given: toml::Table = text.parse().map_err(|e| invalid(&e))?;
    let complete = toml::Table::try_from(complete).map_err(|e| invalid(&e))?;
    geometry::config::require_every_key(&given, &complete, values, bundled.name).map_err(|e| invalid(&e))?;
    given.try_into().map_err(|e| invalid(&e))
}

/// `text` with its root-level `extends = …` line blanked (the other lines keep their numbers).
fn without_extends(text: &str) -> String {
    let mut root = true;
    let lines = text.lines().map(|l| {
        let t = l.trim_start();
        root &= !t.starts_with('[');
        if root && t.strip_prefix("extends").is_some_and(|r| r.trim_start().starts_with('=')) { "" } else { l }
    });
    lines.collect::<Vec<_>>().join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_root_extends_line_is_blanked() {
        let t = "# c\nextends = \"a.toml\"\nx = 1\n[t]\nextends = 2\n";
        assert_eq!(without_extends(t), "# c\n\nx = 1\n[t]\nextends = 2");
        assert_eq!(without_extends("extended = 1"), "extended = 1");
    }
}

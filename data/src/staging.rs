//! Output folders written whole or not at all: a command writes `OUT.partial` and renames it to
//! `OUT` when complete, so a process killed at any moment leaves no half-written `OUT` (the next
//! run removes the stale `OUT.partial` and starts again).

use crate::error::{DataError, Result};
use std::path::{Path, PathBuf};

/// `OUT.<suffix>` beside `OUT`.
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".");
    name.push(suffix);
    path.with_file_name(name)
}

/// Runs `write` on a fresh `OUT.partial` and renames it to `out` (replacing an older `out`) when
/// it succeeds; on failure the partial folder is removed.
pub fn write_folder<T>(out: &Path, write: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let tmp = sibling(out, "partial");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| DataError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| DataError::io(&tmp, e))?;
    let value = match write(&tmp) {
        Ok(v) => v,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| DataError::io(out, e))?;
    }
    std::fs::rename(&tmp, out).map_err(|e| DataError::io(out, e))?;
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_appears_only_when_complete_and_a_failure_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out.v1");
        assert_eq!(sibling(&out, "partial"), dir.path().join("out.v1.partial"));
        std::fs::create_dir_all(sibling(&out, "partial")).unwrap(); // a killed run's leftovers
        let n = write_folder(&out, |d| {
            assert!(!out.exists() && d.ends_with("out.v1.partial"));
            std::fs::write(d.join("a"), "1").unwrap();
            Ok(7)
        })
        .unwrap();
        assert_eq!(n, 7);
        assert_eq!(std::fs::read_to_string(out.join("a")).unwrap(), "1");
        assert!(!sibling(&out, "partial").exists());
        let e = write_folder(&out, |d| -> Result<()> { Err(DataError::invalid(d, "disk full")) });
        assert!(e.unwrap_err().to_string().contains("disk full"));
        assert_eq!(std::fs::read_to_string(out.join("a")).unwrap(), "1", "the old output stays");
        assert!(!sibling(&out, "partial").exists());
    }
}

//! File I/O shared by every reader and writer: text (gunzipped when the name ends in `.gz`),
//! atomic writes (temporary file + rename, so a killed process never leaves a half-written file)
//! and folder copies.

use crate::error::{GeometryError, Result};
use std::path::Path;

/// Reads a whole text file, gunzipping it when its name ends in `.gz`.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| GeometryError::io(path, e))?;
    if path.extension().is_some_and(|e| e == "gz") {
        use std::io::Read;
        let mut s = String::new();
        flate2::read::GzDecoder::new(&bytes[..]).read_to_string(&mut s).map_err(|e| GeometryError::io(path, e))?;
        Ok(s)
    } else {
        String::from_utf8(bytes).map_err(|e| GeometryError::invalid(path, format!("not UTF-8 text: {e}")))
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| GeometryError::io(dir, e))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|_| f.sync_all()))
        .map_err(|e| GeometryError::io(path, e))
        .and_then(|_| std::fs::rename(&tmp, path).map_err(|e| GeometryError::io(path, e)));
    if written.is_err() {
        // Nothing left behind: a full disk or a read-only folder leaves no temporary file.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Copies the folder `from` into `to` (created), sub-folders recursively; the error names the
/// file that failed.
pub fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| GeometryError::io(to, e))?;
    for e in std::fs::read_dir(from).map_err(|e| GeometryError::io(from, e))? {
        let e = e.map_err(|e| GeometryError::io(from, e))?;
        let (src, dst) = (e.path(), to.join(e.file_name()));
        if e.file_type().map_err(|e| GeometryError::io(&src, e))?.is_dir() {
            copy_dir(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst).map_err(|e| GeometryError::io(&src, e))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copy_dir_copies_nested_folders_and_names_what_is_missing() {
        let dir = tempfile::tempdir().unwrap();
        let from = dir.path().join("a");
        std::fs::create_dir_all(from.join("b/c")).unwrap();
        std::fs::write(from.join("x.txt"), "one").unwrap();
        std::fs::write(from.join("b/c/y.bin"), [0u8, 255, 7]).unwrap();
        let to = dir.path().join("copy");
        copy_dir(&from, &to).unwrap();
        assert_eq!(std::fs::read_to_string(to.join("x.txt")).unwrap(), "one");
        assert_eq!(std::fs::read(to.join("b/c/y.bin")).unwrap(), [0u8, 255, 7]);
        let missing = dir.path().join("nothing");
        let e = copy_dir(&missing, &dir.path().join("other")).unwrap_err().to_string();
        assert!(e.contains("nothing"), "{e}");
    }
}

//! File I/O shared by every reader and writer: text (gunzipped when the name ends in `.gz`) and
//! atomic writes (temporary file + rename, so a killed process never leaves a half-written file).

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

//! `RUN/metrics.csv`: one row per iteration, a header naming every loss term. Rows are appended
//! and flushed as training goes; on resume, rows past the checkpoint are dropped first. The
//! two-layer training writes [`COLUMNS`]; inverse rendering its own terms
//! ([`crate::fit::inverse::COLUMNS`]); every file starts with `iteration,total` and ends with `seconds`.
//! Training's `validation` column holds the held-out loss every `train.validate_every`
//! iterations ([`crate::fit::optimise::Validation`]) and `NaN` on the rows between.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The two-layer training's metrics columns: the total, Eq. 1's body terms, Eq. 2's clothing terms
/// with its KL, the body KL (0 without a body encoder), the held-out loss and the iteration's
/// seconds.
pub const COLUMNS: [&str; 12] = [
    "iteration",
    "total",
    "body_geometry",
    "body_laplacian",
    "body_texture",
    "clothing_geometry",
    "clothing_laplacian",
    "clothing_texture",
    "clothing_kl",
    "body_kl",
    "validation",
    "seconds",
];

/// Appends rows to `RUN/metrics.csv`.
pub struct MetricsWriter {
    path: PathBuf,
    file: std::fs::File,
    columns: Vec<String>,
}

impl MetricsWriter {
    /// Opens the run's metrics, keeping only rows with iteration ≤ `keep_until` (None: start afresh).
    pub fn open(run: &Path, columns: &[&str], keep_until: Option<usize>) -> std::io::Result<MetricsWriter> {
        let path = run.join("metrics.csv");
        let mut text = columns.join(",") + "\n";
        if let (Some(k), Ok(old)) = (keep_until, std::fs::read_to_string(&path)) {
            for line in old.lines().skip(1) {
                if line.split(',').next().and_then(|s| s.parse::<usize>().ok()).is_some_and(|i| i <= k) {
                    text.push_str(line);
                    text.push('\n');
                }
            }
        }
        geometry::io::write_atomic(&path, text.as_bytes()).map_err(|e| std::io::Error::other(e.to_string()))?;
        let file = std::fs::OpenOptions::new().append(true).open(&path)?;
        Ok(MetricsWriter { path, file, columns: columns.iter().map(|c| c.to_string()).collect() })
    }

    /// One row: a (column, value) per column, in the header's order (the first, the iteration, is
    /// written as an integer); a row whose names are not the header's is refused.
    pub fn row(&mut self, values: &[(&str, f64)]) -> std::io::Result<()> {
        if values.len() != self.columns.len() || values.iter().zip(&self.columns).any(|((n, _), c)| n != c) {
            let names: Vec<&str> = values.iter().map(|(n, _)| *n).collect();
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("metrics row {names:?} does not match the columns {:?}", self.columns),
            ));
        }
        let line: Vec<String> = values
            .iter()
            .enumerate()
            .map(|(i, (_, v))| if i == 0 { format!("{}", *v as usize) } else { format!("{v:.6e}") })
            .collect();
        writeln!(self.file, "{}", line.join(","))?;
        self.file.flush()
    }

    /// `RUN/metrics.csv`.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Reads a metrics file into columns (name → values).
pub fn read(path: &Path) -> std::io::Result<Vec<(String, Vec<f64>)>> {
    let text = std::fs::read_to_string(path)?;
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap_or("").split(',').map(String::from).collect();
    let mut cols: Vec<(String, Vec<f64>)> = header.into_iter().map(|h| (h, Vec::new())).collect();
    for line in lines {
        for (c, v) in cols.iter_mut().zip(line.split(',')) {
            c.1.push(v.parse().unwrap_or(f64::NAN));
        }
    }
    Ok(cols)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_is_written_under_its_names_and_a_misnamed_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cols = ["iteration", "total", "image", "seconds"];
        let mut w = MetricsWriter::open(dir.path(), &cols, None).unwrap();
        w.row(&[("iteration", 3.0), ("total", 1.5), ("image", 0.25), ("seconds", 2.0)]).unwrap();
        let e = w.row(&[("iteration", 4.0), ("total", 1.0), ("mask", 0.5), ("seconds", 2.0)]).unwrap_err();
        assert!(e.to_string().contains("mask"), "{e}");
        assert!(w.row(&[("iteration", 4.0), ("total", 1.0)]).is_err());
        let read = read(&dir.path().join("metrics.csv")).unwrap();
        let col = |n: &str| read.iter().find(|(c, _)| c == n).unwrap().1.clone();
        assert_eq!((col("iteration"), col("image")), (vec![3.0], vec![0.25]));
    }
}

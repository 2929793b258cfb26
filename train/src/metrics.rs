//! `RUN/metrics.csv`: one row per iteration, a header naming every loss term. Rows are appended
//! and flushed as training goes; on resume, rows past the checkpoint are dropped first. The
//! two-layer training writes [`COLUMNS`]; inverse rendering its own terms
//! ([`crate::inverse::COLUMNS`]); every file starts with `iteration,total` and ends with `seconds`.

use std::io::Write;
use std::path::{Path, PathBuf};

pub const COLUMNS: [&str; 11] = [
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
    "seconds",
];

pub struct MetricsWriter {
    path: PathBuf,
    file: std::fs::File,
    columns: usize,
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
        Ok(MetricsWriter { path, file, columns: columns.len() })
    }

    /// One row: a value per column (the first, the iteration, is written as an integer).
    pub fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        assert_eq!(values.len(), self.columns, "one value per metrics column");
        let line: Vec<String> = values
            .iter()
            .enumerate()
            .map(|(i, v)| if i == 0 { format!("{}", *v as usize) } else { format!("{v:.6e}") })
            .collect();
        writeln!(self.file, "{}", line.join(","))?;
        self.file.flush()
    }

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

//! MakeHuman morph targets (`*.target`, optionally gzipped): lines `index dx dy dz` with global
//! OBJ vertex indices and offsets in decimetres, converted to millimetres at load.

use crate::error::{GeometryError, Result};
use crate::io::read_text;
use crate::units::MM_PER_DM;
use glam::Vec3;
use std::path::Path;

/// Largest offset component accepted (decimetres, the file's unit: 10 m).
pub const MAX_OFFSET_DM: f32 = 100.0;

#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    pub name: String,
    /// (vertex index, offset in mm).
    pub offsets: Vec<(u32, Vec3)>,
}

impl Target {
    pub fn read(path: &Path) -> Result<Target> {
        let text = read_text(path)?;
        let mut offsets = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let f: Vec<&str> = line.split_whitespace().collect();
            let bad = || GeometryError::parse(path, i + 1, format!("expected 'index dx dy dz', got '{line}'"));
            if f.len() != 4 {
                return Err(bad());
            }
            let idx: u32 = f[0].parse().map_err(|_| bad())?;
            let d: Vec<f32> = f[1..].iter().map(|s| s.parse::<f32>().map_err(|_| bad())).collect::<Result<_>>()?;
            if let Some(v) = d.iter().find(|v| !(v.abs() <= MAX_OFFSET_DM)) {
                let msg = format!("vertex {idx}: offset {v} dm is not a finite number within ±{MAX_OFFSET_DM} dm");
                return Err(GeometryError::parse(path, i + 1, msg));
            }
            offsets.push((idx, Vec3::new(d[0], d[1], d[2]) * MM_PER_DM));
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().trim_end_matches(".gz").trim_end_matches(".target").to_string());
        Ok(Target { name: name.unwrap_or_default(), offsets })
    }

    /// Adds `weight ×` the target to `positions` (mm); an index past the end is an error.
    pub fn apply(&self, positions: &mut [Vec3], weight: f32) -> std::result::Result<(), String> {
        let n = positions.len();
        for &(i, d) in &self.offsets {
            let p = positions
                .get_mut(i as usize)
                .ok_or_else(|| format!("target '{}' moves vertex {i}, but the mesh has {n} vertices", self.name))?;
            *p += d * weight;
        }
        Ok(())
    }

    /// Largest displacement of any vertex (mm).
    pub fn max_offset(&self) -> f32 {
        self.offsets.iter().map(|(_, d)| d.length()).fold(0.0, f32::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_read_in_millimetres_and_apply_with_weight() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("smile.target");
        std::fs::write(&p, "# comment\n1 .01 0 -0.02\n").unwrap();
        let t = Target::read(&p).unwrap();
        assert_eq!(t.name, "smile");
        let mut v = vec![Vec3::ZERO; 2];
        t.apply(&mut v, 0.5).unwrap();
        assert!((v[1] - Vec3::new(0.5, 0.0, -1.0)).length() < 1e-6);
        assert!(t.apply(&mut v[..1], 1.0).unwrap_err().contains("vertex 1"));
        std::fs::write(&p, "1 0 0\n").unwrap();
        assert!(Target::read(&p).unwrap_err().to_string().contains("smile.target:1"));
        for bad in ["nan", "inf", "-1e9", "100.5"] {
            std::fs::write(&p, format!("0 0 0 0\n3 0 {bad} 0\n")).unwrap();
            let e = Target::read(&p).unwrap_err().to_string();
            assert!(e.contains("smile.target:2") && e.contains("vertex 3") && e.contains("±100 dm"), "{e}");
        }
        std::fs::write(&p, "3 0 -100 0\n").unwrap();
        assert_eq!(Target::read(&p).unwrap().offsets[0].1.y, -100.0 * MM_PER_DM);
    }
}

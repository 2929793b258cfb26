//! PLY writer (binary little-endian): meshes and point clouds, with optional normals.

use crate::error::{Result, write_atomic};
use glam::Vec3;
use std::path::Path;

/// Writes vertices (mm), optional per-vertex normals and optional triangles as binary PLY.
pub fn write_ply(path: &Path, positions: &[Vec3], normals: Option<&[Vec3]>, faces: &[[u32; 3]]) -> Result<()> {
    let mut h = format!(
        "ply\nformat binary_little_endian 1.0\ncomment twolayer, units: millimetres\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        positions.len()
    );
    if normals.is_some() {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if !faces.is_empty() {
        h.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\n", faces.len()));
    }
    h.push_str("end_header\n");
    let mut b = h.into_bytes();
    for (i, p) in positions.iter().enumerate() {
        for v in p.to_array() {
            b.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(n) = normals {
            for v in n[i].to_array() {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    for f in faces {
        b.push(3);
        for i in f {
            b.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    write_atomic(path, &b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_ply_has_the_declared_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.ply");
        let v = [Vec3::ZERO, Vec3::X, Vec3::Y];
        write_ply(&p, &v, Some(&[Vec3::Z; 3]), &[[0, 1, 2]]).unwrap();
        let b = std::fs::read(&p).unwrap();
        let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let header = std::str::from_utf8(&b[..end]).unwrap();
        assert!(header.contains("element vertex 3") && header.contains("property float nz") && header.contains("element face 1"));
        // 3 vertices × 6 floats × 4 bytes + 1 face × (1 + 3 × 4) bytes.
        assert_eq!(b.len() - end, 3 * 6 * 4 + 13);
        assert_eq!(f32::from_le_bytes(b[end + 12..end + 16].try_into().unwrap()), 0.0);
        assert_eq!(f32::from_le_bytes(b[end + 24..end + 28].try_into().unwrap()), 1.0);
    }
}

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

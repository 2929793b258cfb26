//! The per-frame 3-D scan, which is NOT the ground-truth topology: points back-projected from
//! every camera's depth map with noise along the ray, normals from the depth map's own
//! gradients, fused across cameras by averaging per voxel. Surfaces no camera sees are holes.

use super::config::ScanConfig;
use geometry::camera::Camera;
use geometry::raster::{Fragments, NO_HIT};
use geometry::{Vec2, Vec3};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use std::collections::HashMap;

/// Oriented points of one camera's depth map.
pub fn depth_points(camera: &Camera, frags: &Fragments, cfg: &ScanConfig, rng: &mut impl Rng) -> Vec<(Vec3, Vec3)> {
    let (w, h) = (frags.width, frags.height);
    let noise = Normal::new(0.0, cfg.noise_mm.max(1e-9)).expect("σ > 0");
    let eye = camera.centre();
    let point = |x: usize, y: usize| -> Option<Vec3> {
        let i = y * w + x;
        (frags.mesh[i] != NO_HIT).then(|| camera.unproject(Vec2::new(x as f32 + 0.5, y as f32 + 0.5), frags.depth[i]))
    };
    let s = cfg.pixel_stride;
    let mut out = Vec::new();
    for y in (1..h - 1).step_by(s) {
        for x in (1..w - 1).step_by(s) {
            let (Some(p), Some(l), Some(r), Some(u), Some(d)) =
                (point(x, y), point(x - 1, y), point(x + 1, y), point(x, y - 1), point(x, y + 1))
            else {
                continue;
            };
            // Depth discontinuities (silhouettes, layer overlaps) give no stereo match.
            let z = frags.depth[y * w + x];
            if [l, r, u, d].iter().any(|q| (camera.world_to_camera(*q).z - z).abs() > 15.0) {
                continue;
            }
            let mut n = (r - l).cross(d - u).normalize_or_zero();
            let view = (eye - p).normalize();
            if n.dot(view) < 0.0 {
                n = -n;
            }
            if n.dot(view) < cfg.min_view_cos {
                continue;
            }
            let ray = (p - eye).normalize();
            out.push((p + ray * noise.sample(rng), n));
        }
    }
    out
}

/// Fuses oriented points from all cameras: one averaged point and normal per voxel.
pub fn fuse(points: impl IntoIterator<Item = (Vec3, Vec3)>, voxel_mm: f32) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut cells: HashMap<[i32; 3], (Vec3, Vec3, u32)> = HashMap::new();
    for (p, n) in points {
        let key = (p / voxel_mm).floor().as_ivec3().to_array();
        let e = cells.entry(key).or_insert((Vec3::ZERO, Vec3::ZERO, 0));
        e.0 += p;
        e.1 += n;
        e.2 += 1;
    }
    let mut cells: Vec<_> = cells.into_iter().collect();
    cells.sort_unstable_by_key(|(k, _)| *k);
    cells.into_iter().map(|(_, (p, n, c))| (p / c as f32, n.normalize_or_zero())).unzip()
}

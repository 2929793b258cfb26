//! The clearance of the clothing from the inner layer: the ε test and `keep_clear` (see the
//! parent module's "Unobserved clothing").

use geometry::mesh::TriMesh;
use geometry::spatial::{TriangleBvh, push_outside};
use glam::Vec3;
use rayon::prelude::*;

/// Counts the clothing vertices closer than `epsilon_mm` to `inner_posed` or inside it (signed
/// distance `< epsilon_mm`): the "penetrating vertices" metric.
pub fn penetrating_vertices(inner_posed: &TriMesh, clothing_vertices: &[Vec3], epsilon_mm: f32) -> usize {
    within_epsilon(inner_posed, clothing_vertices, epsilon_mm).into_iter().filter(|p| *p).count()
}

/// Per clothing vertex: closer than `epsilon_mm` to `inner_posed` or inside it (the vertices
/// [`penetrating_vertices`] counts).
pub fn within_epsilon(inner_posed: &TriMesh, clothing_vertices: &[Vec3], epsilon_mm: f32) -> Vec<bool> {
    let bvh = TriangleBvh::new(inner_posed);
    clothing_vertices.par_iter().map(|p| bvh.signed_distance(*p).is_none_or(|(d, _)| d < epsilon_mm)).collect()
}

/// Moves every `movable` clothing vertex closer than `epsilon_mm` to the posed inner layer (or
/// inside it) out to `epsilon_mm + margin_mm` from it ([`push_outside`], up to 32 projections;
/// where the layer pinches it — an arm against the torso, closer than 2ε — and they do not clear
/// it, to the nearest point that keeps the clearance, searched on rings of 2 mm); returns how
/// many moved.
/// The per-frame counterpart of E_out for clothing vertices no scan observed
/// ([`InnerConfig::unobserved_mm`](super::InnerConfig::unobserved_mm)): there the inner layer stays and the clothing gives way.
pub fn keep_clear(
    inner_posed: &TriMesh,
    clothing: &mut [Vec3],
    movable: &[bool],
    epsilon_mm: f32,
    margin_mm: f32,
) -> usize {
    assert_eq!(clothing.len(), movable.len(), "keep_clear: {} vertices, {} flags", clothing.len(), movable.len());
    let bvh = TriangleBvh::new(inner_posed);
    let normals = inner_posed.face_normals();
    let clear = |q: Vec3| bvh.signed_distance(q).is_none_or(|(d, _)| d >= epsilon_mm);
    clothing
        .par_iter_mut()
        .zip(movable)
        .filter(|(p, m)| **m && !clear(**p))
        .map(|(p, _)| {
            let q = push_outside(&bvh, &normals, *p, epsilon_mm, margin_mm, KEEP_CLEAR_PUSHES, |_| {});
            // Pinched (an arm against the torso): the nearest point that keeps ε + margin.
            *p = if clear(q) { q } else { nearest_clear_point(&bvh, *p, epsilon_mm + margin_mm).unwrap_or(q) };
            1
        })
        .sum()
}

/// Pushes per vertex in [`keep_clear`] (folds need more than one).
const KEEP_CLEAR_PUSHES: usize = 32;

/// The point nearest `p` (on rings of 2 mm up to 100 mm, 64 directions each) at least
/// `clearance` outside the surface of `bvh`; `None` when there is none within reach.
fn nearest_clear_point(bvh: &TriangleBvh, p: Vec3, clearance: f32) -> Option<Vec3> {
    const DIRECTIONS: usize = 64;
    // Fibonacci sphere: nearly uniform unit directions.
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let dirs: Vec<Vec3> = (0..DIRECTIONS)
        .map(|k| {
            let y = 1.0 - 2.0 * (k as f32 + 0.5) / DIRECTIONS as f32;
            let r = (1.0 - y * y).sqrt();
            Vec3::new(r * (golden * k as f32).cos(), y, r * (golden * k as f32).sin())
        })
        .collect();
    (1..=50).map(|k| k as f32 * 2.0).find_map(|radius| {
        dirs.iter()
            .map(|d| p + *d * radius)
            .filter_map(|q| bvh.signed_distance(q).map(|(sd, _)| (sd, q)))
            .filter(|(sd, _)| *sd >= clearance)
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, q)| q)
    })
}

//! The template's boundary loops against a target's: loops matched one-to-one by their
//! centroids (stage 4's constraints and stage 5's boundary term), closest points on a loop.

use glam::{DVec3, Vec3};

/// Length-weighted centroid of a closed polyline.
fn loop_centroid(positions: &[Vec3], lp: &[u32]) -> Vec3 {
    let m = lp.len();
    let (mut acc, mut total) = (DVec3::ZERO, 0.0f64);
    for k in 0..m {
        let (a, b) = (positions[lp[k] as usize].as_dvec3(), positions[lp[(k + 1) % m] as usize].as_dvec3());
        let w = (b - a).length();
        acc += (a + b) * 0.5 * w;
        total += w;
    }
    if total > 0.0 {
        (acc / total).as_vec3()
    } else {
        lp.iter().map(|&i| positions[i as usize]).sum::<Vec3>() / m.max(1) as f32
    }
}

/// One-to-one matching of loops by ascending centroid distance (greedy). Per source loop the
/// matched destination loop, if any.
pub(super) fn match_loops(
    src: &[Vec3],
    src_loops: &[Vec<u32>],
    dst: &[Vec3],
    dst_loops: &[Vec<u32>],
) -> Vec<Option<usize>> {
    let cs: Vec<Vec3> = src_loops.iter().map(|l| loop_centroid(src, l)).collect();
    let cd: Vec<Vec3> = dst_loops.iter().map(|l| loop_centroid(dst, l)).collect();
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for (i, a) in cs.iter().enumerate() {
        for (j, b) in cd.iter().enumerate() {
            if !dst_loops[j].is_empty() && !src_loops[i].is_empty() {
                pairs.push((a.distance(*b), i, j));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let mut out = vec![None; src_loops.len()];
    let mut taken = vec![false; dst_loops.len()];
    for (_, i, j) in pairs {
        if out[i].is_none() && !taken[j] {
            out[i] = Some(j);
            taken[j] = true;
        }
    }
    out
}

/// Closest point to `p` on the closed polyline through `poly`.
pub(super) fn closest_on_polyline(p: Vec3, poly: &[Vec3]) -> Vec3 {
    let m = poly.len();
    if m == 1 {
        return poly[0];
    }
    let mut best = (f32::INFINITY, p);
    for k in 0..m {
        let (a, b) = (poly[k], poly[(k + 1) % m]);
        let ab = b - a;
        let len2 = ab.length_squared();
        let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let q = a + ab * t;
        let d = q.distance_squared(p);
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

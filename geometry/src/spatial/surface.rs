//! Points and closed surfaces: the outward direction, pushing points out to a clearance, ambient
//! occlusion by ray casting.

use super::*;
use rayon::prelude::*;

/// The unit direction of increasing distance from a closed surface at `p`, given its signed
/// distance `sd` and closest point `closest`: away from the closest point (towards it when
/// inside); `face_normal` (the closest face's) when `p` lies on the surface.
pub fn outward_direction(p: Vec3, sd: f32, closest: Vec3, face_normal: Vec3) -> Vec3 {
    let away = (p - closest) * sd.signum();
    if away.length() > 1e-3 { away.normalize() } else { face_normal.normalize_or_zero() }
}

/// Moves `p` to at least `clearance` outside the closed surface of `bvh` (`face_normals`: its
/// faces' unit normals): projected to `clearance + margin` along [`outward_direction`], repeated
/// (at most `max_pushes` times) because where the surface folds (an armpit, an arm against the
/// torso) one push can land too close to the other side; a push that bounced back goes along
/// the bisector of the two directions. `on_push` sees every push's direction.
pub fn push_outside(
    bvh: &TriangleBvh,
    face_normals: &[Vec3],
    mut p: Vec3,
    clearance: f32,
    margin: f32,
    max_pushes: usize,
    mut on_push: impl FnMut(Vec3),
) -> Vec3 {
    let mut previous: Option<Vec3> = None;
    for _ in 0..max_pushes {
        let Some((sd, hit)) = bvh.signed_distance(p) else { break };
        if sd >= clearance - 1e-3 {
            break;
        }
        let n = outward_direction(p, sd, hit.point, face_normals[hit.face as usize]);
        match previous {
            Some(q) if q.dot(n) < 0.5 => p += (q + n).normalize_or(n) * (clearance - sd).max(1.0),
            _ => p = hit.point + n * (clearance + margin),
        }
        on_push(n);
        previous = Some(n);
    }
    p
}

/// Ambient occlusion at surface points: the fraction of `rays` cosine-weighted hemisphere rays
/// around each normal that escape every occluder within `max_distance` (so 1 = fully open,
/// 0 = fully occluded). Deterministic: the directions are a Hammersley set mapped to the
/// cosine-weighted hemisphere (Malley's method), toroidally shifted per point by a hash of the
/// point's coordinates, so the same inputs give the same result on every run and thread count.
/// Rays start `bias` mm off the surface along the normal, rayon over points. Several occluder
/// meshes (e.g. body and clothing layers) are given as several BVHs.
///
/// A zero or non-finite normal, or `rays == 0`, gives 1 (no hemisphere to test).
pub fn ambient_occlusion(
    occluders: &[&TriangleBvh],
    points: &[Vec3],
    normals: &[Vec3],
    rays: usize,
    max_distance: f32,
    bias: f32,
) -> Vec<f32> {
    assert_eq!(points.len(), normals.len(), "one normal per point");
    points.par_iter().zip(normals).map(|(&p, &n)| ao_at(occluders, p, n, rays, max_distance, bias)).collect()
}

fn ao_at(occluders: &[&TriangleBvh], p: Vec3, n: Vec3, rays: usize, max_distance: f32, bias: f32) -> f32 {
    let n = n.normalize_or_zero();
    if rays == 0 || n == Vec3::ZERO {
        return 1.0;
    }
    let (t, b) = n.any_orthonormal_pair();
    let origin = p + n * bias;
    let h = crate::rng::Rng::new(
        (p.x.to_bits() as u64) ^ ((p.y.to_bits() as u64) << 21) ^ ((p.z.to_bits() as u64) << 42) ^ 0x5eed_a0a0,
    )
    .next_u64();
    let shift1 = (h >> 40) as f64 / (1u64 << 24) as f64;
    let shift2 = ((h >> 8) & 0xff_ffff) as f64 / (1u64 << 24) as f64;
    let mut open = 0usize;
    for i in 0..rays {
        let u1 = fract((i as f64 + 0.5) / rays as f64 + shift1);
        let u2 = fract(radical_inverse_2(i as u64) + shift2);
        let (r, z) = (u1.sqrt(), (1.0 - u1).max(0.0).sqrt());
        let phi = std::f64::consts::TAU * u2;
        let d = t * (r * phi.cos()) as f32 + b * (r * phi.sin()) as f32 + n * z as f32;
        if !occluders.iter().any(|o| o.occluded(origin, d, 0.0, max_distance)) {
            open += 1;
        }
    }
    open as f32 / rays as f32
}

fn fract(x: f64) -> f64 {
    x - x.floor()
}

/// Van der Corput radical inverse in base 2: the bits of `i` mirrored about the binary point.
fn radical_inverse_2(i: u64) -> f64 {
    i.reverse_bits() as f64 * (1.0 / 18446744073709551616.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radical_inverse_mirrors_bits() {
        assert_eq!(radical_inverse_2(0), 0.0);
        assert_eq!(radical_inverse_2(1), 0.5);
        assert_eq!(radical_inverse_2(2), 0.25);
        assert_eq!(radical_inverse_2(3), 0.75);
        assert_eq!(radical_inverse_2(5), 0.625);
    }
}

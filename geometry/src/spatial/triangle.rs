//! One triangle: its closest point to a query (in f64) and the watertight ray test.

use super::*;
use glam::DVec3;

/// The closest point of triangle `abc` to `p` and its barycentrics, by the Voronoi regions of the
/// corners, edges and interior (Ericson, Real-Time Collision Detection, §5.1.5). Written to stay
/// finite for collapsed triangles too: a zero denominator or an interior answer outside the
/// triangle (rounding on slivers) falls back to the nearest of the three edges.
pub(super) fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> (DVec3, [f64; 3]) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, [1.0, 0.0, 0.0]);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, [0.0, 1.0, 0.0]);
    }
    // Edge ab: p projects inside it and lies on its outer side. (d1 − d3 = |ab|².)
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 && d1 - d3 > 0.0 {
        let v = d1 / (d1 - d3);
        return (a + v * ab, [1.0 - v, v, 0.0]);
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, [0.0, 0.0, 1.0]);
    }
    // Edge ac. (d2 − d6 = |ac|².)
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 && d2 - d6 > 0.0 {
        let w = d2 / (d2 - d6);
        return (a + w * ac, [1.0 - w, 0.0, w]);
    }
    // Edge bc. (e + f = |bc|².)
    let va = d3 * d6 - d5 * d4;
    let (e, f) = (d4 - d3, d5 - d6);
    if va <= 0.0 && e >= 0.0 && f >= 0.0 && e + f > 0.0 {
        let w = e / (e + f);
        return (b + w * (c - b), [0.0, 1.0 - w, w]);
    }
    // Interior: va, vb, vc are proportional to the barycentrics (their sum is |ab × ac|²).
    let sum = va + vb + vc;
    if sum > 0.0 && sum.is_finite() {
        let v = vb / sum;
        let w = vc / sum;
        if v >= 0.0 && w >= 0.0 && v + w <= 1.0 {
            return (a + v * ab + w * ac, [1.0 - v - w, v, w]);
        }
    }
    closest_on_edges(p, a, b, c)
}

/// The nearest point to `p` on the three edges of `abc` (any of which may have zero length).
fn closest_on_edges(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> (DVec3, [f64; 3]) {
    let on = |s: DVec3, e: DVec3| {
        let d = e - s;
        let l2 = d.length_squared();
        let t = if l2 > 0.0 { ((p - s).dot(d) / l2).clamp(0.0, 1.0) } else { 0.0 };
        (s + t * d, t)
    };
    let (q0, t0) = on(a, b);
    let (q1, t1) = on(b, c);
    let (q2, t2) = on(c, a);
    let cands = [(q0, [1.0 - t0, t0, 0.0]), (q1, [0.0, 1.0 - t1, t1]), (q2, [t2, 0.0, 1.0 - t2])];
    let mut best = cands[0];
    for cand in &cands[1..] {
        if (p - cand.0).length_squared() < (p - best.0).length_squared() {
            best = *cand;
        }
    }
    best
}

/// A ray prepared for the slab test and the watertight triangle test.
pub(super) struct Ray {
    org: Vec3,
    inv: Vec3,
    /// Axis permutation: `kz` is the dominant axis of the direction.
    k: [usize; 3],
    /// Shear: sx, sy, sz.
    s: [f32; 3],
}

impl Ray {
    pub(super) fn new(org: Vec3, dir: Vec3) -> Option<Ray> {
        if !(org.is_finite() && dir.is_finite()) || dir == Vec3::ZERO {
            return None;
        }
        let a = dir.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // Keep the winding of the sheared triangle independent of the direction's sign.
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let s = [dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]];
        // A zero direction component would give 0 × ∞ = NaN for a slab through the origin; a huge
        // finite inverse keeps the slab test exact there.
        let inv = Vec3::from_array(dir.to_array().map(|d| {
            let i = 1.0 / d;
            if i.is_finite() { i } else { f32::MAX.copysign(d) }
        }));
        Some(Ray { org, inv, k: [kx, ky, kz], s })
    }

    /// Entry distance into the node's box clipped to `[t_min, t_max]`, or `None` when missed.
    #[inline]
    pub(super) fn enter(&self, node: &Node, t_min: f32, t_max: f32) -> Option<f32> {
        let t0 = (node.lo - self.org) * self.inv;
        let t1 = (node.hi - self.org) * self.inv;
        let (lo, hi) = (vmin(t0, t1), vmax(t0, t1));
        let near = fmax(fmax(fmax(lo.x, lo.y), lo.z), t_min);
        let far = fmin(fmin(fmin(hi.x, hi.y), hi.z) * SLAB_ROBUST, t_max);
        if near <= far { Some(near) } else { None }
    }

    /// Watertight ray–triangle test (Woop, Benthin & Wald 2013), both sides: `(t, barycentrics)`
    /// for a hit with `t_min <= t <= t_max`.
    #[inline]
    pub(super) fn triangle(&self, tri: &[Vec3; 3], t_min: f32, t_max: f32) -> Option<(f32, [f32; 3])> {
        let [kx, ky, kz] = self.k;
        let [sx, sy, sz] = self.s;
        let a = tri[0] - self.org;
        let b = tri[1] - self.org;
        let c = tri[2] - self.org;
        let (ax, ay) = (a[kx] - sx * a[kz], a[ky] - sy * a[kz]);
        let (bx, by) = (b[kx] - sx * b[kz], b[ky] - sy * b[kz]);
        let (cx, cy) = (c[kx] - sx * c[kz], c[ky] - sy * c[kz]);
        // Scaled barycentrics of corners a, b, c: 2-D edge functions of the opposite edges.
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let (ax, ay, bx, by, cx, cy) = (ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64);
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let t = (u * (sz * a[kz]) + v * (sz * b[kz]) + w * (sz * c[kz])) / det;
        if !(t >= t_min && t <= t_max) {
            return None;
        }
        Some((t, [u / det, v / det, w / det]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    #[test]
    fn closest_on_triangle_covers_all_seven_regions() {
        let (a, b, c) = (d(0.0, 0.0, 0.0), d(4.0, 0.0, 0.0), d(0.0, 4.0, 0.0));
        let cases = [
            (d(1.0, 1.0, 3.0), d(1.0, 1.0, 0.0), [0.5, 0.25, 0.25]), // interior
            (d(-1.0, -1.0, 2.0), a, [1.0, 0.0, 0.0]),                // corner a
            (d(6.0, -1.0, 0.0), b, [0.0, 1.0, 0.0]),                 // corner b
            (d(-1.0, 7.0, 0.0), c, [0.0, 0.0, 1.0]),                 // corner c
            (d(1.0, -2.0, 1.0), d(1.0, 0.0, 0.0), [0.75, 0.25, 0.0]), // edge ab
            (d(-3.0, 3.0, 0.0), d(0.0, 3.0, 0.0), [0.25, 0.0, 0.75]), // edge ac
            (d(3.0, 3.0, -1.0), d(2.0, 2.0, 0.0), [0.0, 0.5, 0.5]),  // edge bc
        ];
        for (p, q, bary) in cases {
            let (got, gb) = closest_on_triangle(p, a, b, c);
            assert!((got - q).length() < 1e-12, "{p}: {got} != {q}");
            for k in 0..3 {
                assert!((gb[k] - bary[k]).abs() < 1e-12, "{p}: bary {gb:?} != {bary:?}");
            }
            let back = a * gb[0] + b * gb[1] + c * gb[2];
            assert!((back - got).length() < 1e-12);
        }
    }

    #[test]
    fn closest_on_collapsed_triangles_stays_finite_and_exact() {
        let p = d(1.0, 2.0, 3.0);
        // A point, a segment with a repeated corner, and three collinear corners.
        let cases = [
            [d(0.0, 0.0, 0.0); 3],
            [d(0.0, 0.0, 0.0), d(0.0, 0.0, 0.0), d(4.0, 0.0, 0.0)],
            [d(0.0, 0.0, 0.0), d(2.0, 0.0, 0.0), d(4.0, 0.0, 0.0)],
        ];
        let expect = [d(0.0, 0.0, 0.0), d(1.0, 0.0, 0.0), d(1.0, 0.0, 0.0)];
        for ([a, b, c], e) in cases.into_iter().zip(expect) {
            let (q, bary) = closest_on_triangle(p, a, b, c);
            assert!((q - e).length() < 1e-12, "{q} != {e}");
            assert!(bary.iter().all(|x| x.is_finite()) && (bary.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!((a * bary[0] + b * bary[1] + c * bary[2] - q).length() < 1e-12);
        }
    }

    #[test]
    fn watertight_ray_triangle_hits_corners_and_edges_and_reports_barycentrics() {
        let tri = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];
        let dir = Vec3::new(0.0, 0.0, -1.0);
        let ray = Ray::new(Vec3::new(0.25, 0.5, 2.0), dir).unwrap();
        let (t, bary) = ray.triangle(&tri, 0.0, 10.0).unwrap();
        assert!((t - 2.0).abs() < 1e-6);
        let hit = tri[0] * bary[0] + tri[1] * bary[1] + tri[2] * bary[2];
        assert!((hit - Vec3::new(0.25, 0.5, 0.0)).length() < 1e-6, "{hit}");
        // From below (the back side) too.
        let ray = Ray::new(Vec3::new(0.25, 0.5, -2.0), -dir).unwrap();
        assert!(ray.triangle(&tri, 0.0, 10.0).is_some());
        // Exactly on a corner and on an edge.
        for o in [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.5, 0.5, 1.0), Vec3::new(0.5, 0.0, 1.0)] {
            assert!(Ray::new(o, dir).unwrap().triangle(&tri, 0.0, 10.0).is_some(), "{o}");
        }
        // Outside, and outside the t range.
        assert!(Ray::new(Vec3::new(0.6, 0.6, 1.0), dir).unwrap().triangle(&tri, 0.0, 10.0).is_none());
        assert!(Ray::new(Vec3::new(0.2, 0.2, 1.0), dir).unwrap().triangle(&tri, 0.0, 0.5).is_none());
        assert!(Ray::new(Vec3::ZERO, Vec3::ZERO).is_none());
    }
}

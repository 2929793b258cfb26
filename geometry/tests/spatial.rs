//! Spatial queries against analytic references and independent brute force: closest points and
//! distances on icospheres, signed-distance signs against the generalized winding number on convex
//! and non-convex meshes (sharp edges, concave edges, near vertices and edges), ray hits on a
//! sphere and a hand-made cube, k-d tree against brute force, ambient occlusion against closed-form
//! values, degenerate faces, and timings (`--nocapture`).

mod common;

use geometry::rng::Rng;

use geometry::mesh::{NONE, TriMesh};
use geometry::spatial::{PointKdTree, TriangleBvh, ambient_occlusion};
use glam::{DVec3, Vec3};
use std::f64::consts::PI;
use std::time::Instant;

// ---------------------------------------------------------------------------------------------
// Test scaffolding: a seeded generator, brute-force references, test meshes.

/// The draws these tests make from the project's generator.
trait Draws {
    fn in_box(&mut self, c: Vec3, half: f32) -> Vec3;
    fn unit(&mut self) -> DVec3;
}

impl Draws for Rng {
    fn in_box(&mut self, c: Vec3, half: f32) -> Vec3 {
        let h = half as f64;
        c + DVec3::new(self.range(-h, h), self.range(-h, h), self.range(-h, h)).as_vec3()
    }
    fn unit(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            let l = v.length();
            if l > 1e-3 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

fn corners(m: &TriMesh, f: usize) -> [DVec3; 3] {
    m.faces[f].map(|i| m.positions[i as usize].as_dvec3())
}

/// Closest point on a triangle by a different route than the library's Voronoi-region walk:
/// project onto the plane, keep the projection if it is inside, else the best of the three edges.
fn brute_closest_on_triangle(p: DVec3, [a, b, c]: [DVec3; 3]) -> DVec3 {
    let n = (b - a).cross(c - a);
    let q = p - n * ((p - a).dot(n) / n.length_squared());
    let inside =
        n.dot((b - a).cross(q - a)) >= 0.0 && n.dot((c - b).cross(q - b)) >= 0.0 && n.dot((a - c).cross(q - c)) >= 0.0;
    if inside {
        return q;
    }
    let seg = |a: DVec3, b: DVec3| {
        let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
        a + t * (b - a)
    };
    [seg(a, b), seg(b, c), seg(c, a)]
        .into_iter()
        .min_by(|x, y| (p - *x).length_squared().total_cmp(&(p - *y).length_squared()))
        .unwrap()
}

fn is_degenerate(t: [DVec3; 3]) -> bool {
    (t[1] - t[0]).cross(t[2] - t[0]).length_squared() == 0.0 || t.iter().any(|v| !v.is_finite())
}

/// Distance from `p` to the mesh over all (non-degenerate) faces: (distance, face).
fn brute_distance(m: &TriMesh, p: Vec3) -> (f64, usize) {
    let p = p.as_dvec3();
    let mut best = (f64::INFINITY, usize::MAX);
    for f in 0..m.faces.len() {
        let t = corners(m, f);
        if is_degenerate(t) {
            continue;
        }
        let d = (p - brute_closest_on_triangle(p, t)).length();
        if d < best.0 {
            best = (d, f);
        }
    }
    best
}

/// Generalized winding number (Van Oosterom–Strackee solid angles): ≈ 1 inside a closed
/// outward mesh, ≈ 0 outside.
fn winding_number(m: &TriMesh, p: Vec3) -> f64 {
    let p = p.as_dvec3();
    let mut sum = 0.0;
    for f in 0..m.faces.len() {
        let [a, b, c] = corners(m, f).map(|v| v - p);
        let (la, lb, lc) = (a.length(), b.length(), c.length());
        let num = a.dot(b.cross(c));
        let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
        sum += 2.0 * num.atan2(den);
    }
    sum / (4.0 * PI)
}

fn inside(m: &TriMesh, p: Vec3) -> bool {
    winding_number(m, p) > 0.5
}

/// Upper bound on how far an icosphere (vertices on the sphere) dips below its sphere: a face
/// whose corners lie on the sphere has them on a circle of its circumradius ρ, so its plane is
/// √(r² − ρ²) from the centre and the face lies at least that far out; the dip is r − √(r² − ρ²).
/// 1e-4 mm more covers the f32 rounding of the corners.
fn chord_error(m: &TriMesh, r: f64) -> f64 {
    (0..m.faces.len())
        .map(|f| {
            let [a, b, c] = corners(m, f);
            let (la, lb, lc) = ((b - c).length(), (c - a).length(), (a - b).length());
            let rho = la * lb * lc / (2.0 * (b - a).cross(c - a).length());
            r - (r * r - rho * rho).max(0.0).sqrt()
        })
        .fold(0.0, f64::max)
        + 1e-4
}

/// The unit cube [0, 1]³, 12 triangles, outward counter-clockwise (vertex i = x + 2y + 4z).
fn unit_cube() -> TriMesh {
    let p = (0..8).map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32)).collect();
    let f = vec![
        [0, 2, 3],
        [0, 3, 1], // z = 0
        [4, 5, 7],
        [4, 7, 6], // z = 1
        [0, 1, 5],
        [0, 5, 4], // y = 0
        [2, 6, 7],
        [2, 7, 3], // y = 1
        [0, 4, 6],
        [0, 6, 2], // x = 0
        [1, 3, 7],
        [1, 7, 5], // x = 1
    ];
    TriMesh::new(p, f)
}

/// A closed prism over a counter-clockwise simple polygon that is star-shaped from its first
/// vertex (caps are fans from it), `z ∈ [0, h]`, outward faces.
fn prism(poly: &[[f32; 2]], h: f32) -> TriMesh {
    let n = poly.len() as u32;
    let mut p: Vec<Vec3> = poly.iter().map(|q| Vec3::new(q[0], q[1], 0.0)).collect();
    p.extend(poly.iter().map(|q| Vec3::new(q[0], q[1], h)));
    let mut f = Vec::new();
    for i in 1..n - 1 {
        f.push([0, i + 1, i]);
        f.push([n, n + i, n + i + 1]);
    }
    for i in 0..n {
        let j = (i + 1) % n;
        f.push([i, j, n + j]);
        f.push([i, n + j, n + i]);
    }
    TriMesh::new(p, f)
}

/// An L-shaped prism (non-convex: one concave edge along z), 100 × 100 × 40 mm.
fn l_prism() -> TriMesh {
    let s = 50.0;
    prism(&[[0.0, 0.0], [2.0 * s, 0.0], [2.0 * s, s], [s, s], [s, 2.0 * s], [0.0, 2.0 * s]], 40.0)
}

/// A sharp tetrahedron (dihedral angles down to ~9°), outward faces.
fn sharp_tetrahedron() -> TriMesh {
    let p = vec![
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(100.0, 0.0, 0.0),
        Vec3::new(0.0, 100.0, 0.0),
        Vec3::new(0.0, 0.0, 12.0),
    ];
    TriMesh::new(p, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
}

/// An icosphere of radius ≈ 100 with radial bumps of ±20 mm: star-shaped, closed, non-convex.
fn bumpy_sphere(subdivisions: usize) -> TriMesh {
    let mut m = TriMesh::icosphere(Vec3::ZERO, 1.0, subdivisions);
    for v in &mut m.positions {
        let u = *v;
        let r = 100.0 * (1.0 + 0.12 * (7.0 * u.x).sin() * (5.0 * u.y).sin() + 0.08 * (6.0 * u.z).cos());
        *v = u * r;
    }
    m
}

/// A square of half-size `half` centred at `c` spanned by unit vectors `u`, `v` (normal u × v).
fn quad(c: Vec3, u: Vec3, v: Vec3, half: f32) -> TriMesh {
    let p = vec![c - (u + v) * half, c + (u - v) * half, c + (u + v) * half, c + (v - u) * half];
    TriMesh::new(p, vec![[0, 1, 2], [0, 2, 3]])
}

/// Edge midpoints with the normalised sum of their faces' unit normals.
fn edge_midpoints(m: &TriMesh) -> Vec<(Vec3, Vec3)> {
    let fnrm: Vec<Vec3> = m.face_normals().iter().map(|n| n.normalize()).collect();
    let mut map = std::collections::HashMap::<[u32; 2], Vec3>::new();
    for (f, n) in m.faces.iter().zip(&fnrm) {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *map.entry([a.min(b), a.max(b)]).or_default() += *n;
        }
    }
    let mut out: Vec<_> = map
        .into_iter()
        .map(|([a, b], n)| ((m.positions[a as usize] + m.positions[b as usize]) * 0.5, n.normalize()))
        .collect();
    out.sort_by(|x, y| x.0.to_array().partial_cmp(&y.0.to_array()).unwrap());
    out
}

// ---------------------------------------------------------------------------------------------
// Closest points.

#[test]
fn closest_points_match_brute_force_and_the_sphere() {
    let c = Vec3::new(10.0, -20.0, 5.0);
    let r = 100.0;
    let mesh = TriMesh::icosphere(c, r, 4);
    let bvh = TriangleBvh::new(&mesh);
    let delta = chord_error(&mesh, r as f64);
    let mut rng = Rng::new(1);
    let points: Vec<Vec3> = (0..2000).map(|_| c + (rng.unit() * rng.range(0.0, 250.0)).as_vec3()).collect();
    let hits = bvh.closest_points(&points);
    let (mut worst_brute, mut worst_sphere, mut worst_point, mut inside_n) = (0f64, 0f64, 0f64, 0);
    for (p, h) in points.iter().zip(&hits) {
        let (bd, _) = brute_distance(&mesh, *p);
        let e = (h.distance as f64 - bd).abs();
        worst_brute = worst_brute.max(e);
        assert!(e <= 1e-3, "{p}: bvh {} vs brute {bd}", h.distance);
        // The hit lies on its face, at the reported distance, at its barycentrics.
        let t = corners(&mesh, h.face as usize);
        let on = (h.point.as_dvec3() - brute_closest_on_triangle(h.point.as_dvec3(), t)).length();
        let from_bary = t[0] * h.bary[0] as f64 + t[1] * h.bary[1] as f64 + t[2] * h.bary[2] as f64;
        worst_point = worst_point.max(on).max((from_bary - h.point.as_dvec3()).length());
        assert!(on <= 1e-3 && (from_bary - h.point.as_dvec3()).length() <= 1e-3);
        assert!(((h.point - *p).length() - h.distance).abs() <= 1e-3);
        assert!(h.bary.iter().all(|b| *b >= -1e-6) && (h.bary.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        // Against the analytic sphere: within the icosphere's chord error.
        let radial = ((*p - c).length() as f64 - r as f64).abs();
        let es = (h.distance as f64 - radial).abs();
        worst_sphere = worst_sphere.max(es);
        assert!(es <= delta, "{p}: {} vs sphere {radial} (chord error {delta})", h.distance);
        inside_n += ((*p - c).length() < r) as usize;
        // The bounded query agrees, and excludes what lies beyond its bound.
        let w = bvh.closest_point_within(*p, h.distance + 1e-3).expect("within its own distance");
        assert_eq!(w.distance, h.distance);
        if h.distance > 1e-2 {
            assert!(bvh.closest_point_within(*p, h.distance * 0.999 - 1e-3).is_none());
        }
    }
    assert!(inside_n > 300 && inside_n < 1700, "{inside_n} inside");
    println!(
        "closest: 2000 points ({inside_n} inside), max |bvh − brute| = {worst_brute:.2e} mm, max point-on-face error \
         {worst_point:.2e} mm, max |d − |‖p−c‖ − r|| = {worst_sphere:.4} mm ≤ chord error {delta:.4} mm"
    );
}

// ---------------------------------------------------------------------------------------------
// Signed distances.

/// Checks the sign of `points` against the winding number, and the magnitude against brute force;
/// points closer than `min_distance` to the surface are left out. Returns (checked, worst error).
fn check_signs(name: &str, mesh: &TriMesh, bvh: &TriangleBvh, points: &[Vec3], min_distance: f64) -> (usize, f64) {
    let sd = bvh.signed_distances(points);
    let (mut checked, mut worst) = (0, 0f64);
    for (p, &s) in points.iter().zip(&sd) {
        let (bd, _) = brute_distance(mesh, *p);
        worst = worst.max((s.abs() as f64 - bd).abs());
        assert!((s.abs() as f64 - bd).abs() <= 1e-3, "{name} {p}: |{s}| vs brute {bd}");
        if bd < min_distance {
            continue;
        }
        let w = winding_number(mesh, *p);
        assert!((w - 0.0).abs() < 1e-6 || (w - 1.0).abs() < 1e-6, "{name} {p}: winding number {w}");
        assert_eq!(s < 0.0, w > 0.5, "{name} {p}: signed distance {s}, winding number {w}, distance {bd}");
        checked += 1;
    }
    (checked, worst)
}

/// Points `±eps` along vertex normals and edge-midpoint normals, and `eps` from random vertices
/// and edge points in random directions.
fn near_feature_points(mesh: &TriMesh, eps: f32, rng: &mut Rng) -> Vec<Vec3> {
    let mut pts = Vec::new();
    for (v, n) in mesh.positions.iter().zip(mesh.vertex_normals()) {
        pts.extend([*v + n * eps, *v - n * eps]);
    }
    for (m, n) in edge_midpoints(mesh) {
        pts.extend([m + n * eps, m - n * eps]);
    }
    let edges = mesh.edges();
    for _ in 0..400 {
        let [a, b] = edges[rng.below(edges.len())].map(|i| mesh.positions[i as usize]);
        let on = if rng.uniform() < 0.3 { a } else { a + (b - a) * rng.uniform() as f32 };
        pts.push(on + (rng.unit() * eps as f64).as_vec3());
    }
    pts
}

#[test]
fn signed_distance_signs_are_right_inside_outside_and_near_edges_and_vertices() {
    let meshes = [
        ("icosphere", TriMesh::icosphere(Vec3::new(1.0, 2.0, 3.0), 100.0, 3)),
        ("bumpy sphere", bumpy_sphere(3)),
        ("cube", {
            let mut m = unit_cube();
            m.positions.iter_mut().for_each(|p| *p = *p * 80.0 - Vec3::splat(40.0));
            m
        }),
        ("L prism", l_prism()),
        ("sharp tetrahedron", sharp_tetrahedron()),
    ];
    let mut rng = Rng::new(2);
    for (name, mesh) in &meshes {
        assert!(mesh.boundary_loops().is_empty(), "{name} is closed");
        let bvh = TriangleBvh::new(mesh);
        let (lo, hi) = mesh.bounds();
        let (c, half) = ((lo + hi) * 0.5, (hi - lo) * 0.625);
        // Random points inside and outside (in the bounds grown by a quarter), checked where
        // ≥ 0.5 mm from the surface.
        let pts: Vec<Vec3> = (0..1500)
            .map(|_| c + DVec3::from_array(half.to_array().map(|h| rng.range(-h as f64, h as f64))).as_vec3())
            .collect();
        let (n_rand, e_rand) = check_signs(name, mesh, &bvh, &pts, 0.5);
        let n_in = pts.iter().filter(|p| inside(mesh, **p)).count();
        assert!(n_in > 50, "{name}: only {n_in} random points inside");
        // Near vertices and edges, 1 mm and 0.01 mm off, checked unless within 1 µm.
        let mut n_near = 0;
        for eps in [1.0, 0.01] {
            let pts = near_feature_points(mesh, eps, &mut rng);
            n_near += check_signs(name, mesh, &bvh, &pts, 1e-3).0;
        }
        println!(
            "signed distance, {name}: {n_rand} random points ({n_in} inside) and {n_near} near-feature points signed right; \
             max |‖sd‖ − brute| = {e_rand:.2e} mm"
        );
    }
}

#[test]
fn signed_distances_between_nested_spheres_are_ten_mm() {
    let c = Vec3::new(-3.0, 4.0, 7.0);
    let inner = TriMesh::icosphere(c, 90.0, 4);
    // Turned, so that the two tessellations do not line up radially.
    let mut outer = TriMesh::icosphere(c, 100.0, 4);
    let turn = glam::Quat::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.3);
    outer.positions.iter_mut().for_each(|p| *p = c + turn * (*p - c));
    let (d_in, d_out) = (chord_error(&inner, 90.0), chord_error(&outer, 100.0));
    let to_outer = TriangleBvh::new(&outer).signed_distances(&inner.positions);
    let to_inner = TriangleBvh::new(&inner).signed_distances(&outer.positions);
    // Inner vertices lie at radius 90; the outer surface lies between 100 − chord error and 100.
    let worst_a = to_outer.iter().map(|&s| (s as f64 + 10.0).abs()).fold(0.0, f64::max);
    assert!(to_outer.iter().all(|&s| (s as f64) <= -10.0 + d_out + 1e-3 && (s as f64) >= -10.0 - 1e-3), "{worst_a}");
    let worst_b = to_inner.iter().map(|&s| (s as f64 - 10.0).abs()).fold(0.0, f64::max);
    assert!(to_inner.iter().all(|&s| (s as f64) >= 10.0 - 1e-3 && (s as f64) <= 10.0 + d_in + 1e-3), "{worst_b}");
    println!(
        "nested spheres: inner→outer max |sd + 10| = {worst_a:.4} mm (chord error {d_out:.4}), outer→inner max |sd − 10| \
         = {worst_b:.4} mm (chord error {d_in:.4})"
    );
}

#[test]
fn refit_follows_a_deformed_mesh_like_a_rebuild() {
    let mesh = bumpy_sphere(3);
    let mut bvh = TriangleBvh::new(&mesh);
    // Stretch, twist and shift the mesh, and collapse one face onto a point.
    let mut moved = mesh.clone();
    for p in &mut moved.positions {
        let a = 0.004 * p.z;
        let (s, c) = a.sin_cos();
        *p = Vec3::new(1.2 * (c * p.x - s * p.y), 0.9 * (s * p.x + c * p.y), p.z) + Vec3::new(5.0, -3.0, 2.0);
    }
    let [i, j, k] = moved.faces[17];
    let centre = (moved.positions[i as usize] + moved.positions[j as usize] + moved.positions[k as usize]) / 3.0;
    // Collapsing a face drags its neighbours along; the moved mesh stays closed.
    for v in [i, j, k] {
        moved.positions[v as usize] = centre;
    }
    let mut boxes_only = bvh.clone();
    bvh.refit(&moved.positions);
    boxes_only.refit_boxes(&moved.positions);
    let fresh = TriangleBvh::new(&moved);
    let mut rng = Rng::new(9);
    let pts: Vec<Vec3> = (0..1000).map(|_| rng.in_box(Vec3::new(5.0, -3.0, 2.0), 150.0)).collect();
    let (a, b) = (bvh.closest_points(&pts), fresh.closest_points(&pts));
    let (sa, sb) = (bvh.signed_distances(&pts), fresh.signed_distances(&pts));
    for (q, ((ha, hb), (xa, xb))) in pts.iter().zip(a.iter().zip(&b).zip(sa.iter().zip(&sb))) {
        assert!((ha.distance - hb.distance).abs() <= 1e-5, "{q}: refit {} vs rebuild {}", ha.distance, hb.distance);
        assert!(xa.is_finite());
        if hb.distance > 0.5 {
            assert_eq!(xa.signum(), xb.signum(), "{q}");
            assert_eq!(*xa < 0.0, inside(&moved, *q), "{q}");
        }
    }
    for _ in 0..300 {
        let o = rng.in_box(Vec3::ZERO, 200.0);
        let d = rng.unit().as_vec3();
        let (ra, rb) = (bvh.intersect_ray(o, d, 0.0, 1e3), fresh.intersect_ray(o, d, 0.0, 1e3));
        assert_eq!(ra.is_some(), rb.is_some());
        // A refit of the boxes alone answers rays as the rebuild does.
        for t_max in [20.0, 80.0, 1e3] {
            assert_eq!(boxes_only.occluded(o, d, 0.0, t_max), fresh.occluded(o, d, 0.0, t_max), "{o} {d} {t_max}");
        }
        if let (Some(ra), Some(rb)) = (ra, rb) {
            assert!((ra.t - rb.t).abs() <= 1e-4);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Rays.

/// The nearest hit of a ray over all faces, f64 Möller–Trumbore, both sides.
fn brute_ray(m: &TriMesh, o: Vec3, d: Vec3, t_min: f32, t_max: f32) -> Option<f64> {
    let (o, d) = (o.as_dvec3(), d.as_dvec3());
    let mut best: Option<f64> = None;
    for f in 0..m.faces.len() {
        let [a, b, c] = corners(m, f);
        let (e1, e2) = (b - a, c - a);
        let pv = d.cross(e2);
        let det = e1.dot(pv);
        if det.abs() < 1e-14 {
            continue;
        }
        let tv = o - a;
        let u = tv.dot(pv) / det;
        let qv = tv.cross(e1);
        let v = d.dot(qv) / det;
        let t = e2.dot(qv) / det;
        if u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t >= t_min as f64 && t <= t_max as f64 && best.is_none_or(|b| t < b)
        {
            best = Some(t);
        }
    }
    best
}

#[test]
fn rays_hit_a_sphere_at_distance_minus_radius() {
    let c = Vec3::new(3.0, -2.0, 5.0);
    let r = 100.0;
    let mesh = TriMesh::icosphere(c, r, 4);
    let bvh = TriangleBvh::new(&mesh);
    let delta = chord_error(&mesh, r as f64);
    let mut rng = Rng::new(3);
    let mut worst = 0f64;
    for _ in 0..500 {
        let u = rng.unit().as_vec3();
        let dist = rng.range(150.0, 400.0) as f32;
        let o = c + u * dist;
        let h = bvh.intersect_ray(o, -u, 0.0, f32::INFINITY).expect("a ray through the centre hits");
        // The near surface lies between r − chord error and r from the centre.
        let expect = (dist - r) as f64;
        assert!(h.t as f64 >= expect - 1e-3 && h.t as f64 <= expect + delta, "t {} vs {expect}", h.t);
        worst = worst.max((h.t as f64 - expect).abs());
        let hit = (o - u * h.t).as_dvec3();
        let t = corners(&mesh, h.face as usize);
        let from_bary = t[0] * h.bary[0] as f64 + t[1] * h.bary[1] as f64 + t[2] * h.bary[2] as f64;
        assert!((from_bary - hit).length() < 1e-3);
        // Pointing away: a miss. Stopping short: a miss. From the centre (back faces): r.
        assert!(bvh.intersect_ray(o, u, 0.0, f32::INFINITY).is_none());
        assert!(!bvh.occluded(o, u, 0.0, f32::INFINITY));
        assert!(bvh.intersect_ray(o, -u, 0.0, dist - r - 1.0).is_none());
        let back = bvh.intersect_ray(c, u, 0.0, f32::INFINITY).expect("from the centre");
        assert!(back.t as f64 >= r as f64 - delta && back.t as f64 <= r as f64 + 1e-3);
        // An unnormalised direction scales t.
        let h2 = bvh.intersect_ray(o, -u * 2.0, 0.0, f32::INFINITY).unwrap();
        assert!((h2.t * 2.0 - h.t).abs() < 1e-3);
    }
    println!("rays, sphere: 500 rays, max |t − (dist − r)| = {worst:.4} mm ≤ chord error {delta:.4} mm");
}

/// Entry distance of a ray into [0, 1]³ (f64 slabs), if it enters.
fn cube_entry(o: Vec3, d: Vec3) -> Option<f64> {
    let (o, d) = (o.as_dvec3(), d.as_dvec3());
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k] < 0.0 || o[k] > 1.0 {
                return None;
            }
            continue;
        }
        let (a, b) = ((0.0 - o[k]) / d[k], (1.0 - o[k]) / d[k]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}

#[test]
fn rays_hit_a_hand_made_cube_exactly_and_watertight() {
    let cube = unit_cube();
    let centre = Vec3::splat(0.5);
    for (f, n) in cube.faces.iter().zip(cube.face_normals()) {
        let mid = f.iter().map(|&i| cube.positions[i as usize]).sum::<Vec3>() / 3.0;
        assert!(n.dot(mid - centre) > 0.0, "face {f:?} faces outward");
    }
    let bvh = TriangleBvh::new(&cube);
    let mut rng = Rng::new(4);
    let mut worst = 0f64;
    // Through the centre from random outside points.
    for _ in 0..1000 {
        let u = rng.unit().as_vec3();
        let o = centre + u * rng.range(1.0, 5.0) as f32;
        let d = (centre - o).normalize();
        let h = bvh.intersect_ray(o, d, 0.0, f32::INFINITY).expect("hits");
        let e = (h.t as f64 - cube_entry(o, d).unwrap()).abs();
        worst = worst.max(e);
        assert!(e <= 1e-5, "t {} vs {:?}", h.t, cube_entry(o, d));
        assert!(bvh.intersect_ray(o, -d, 0.0, f32::INFINITY).is_none());
    }
    // Along the axes through the face centres — which lie on the faces' diagonals, shared by the
    // two triangles of each face — and exactly at an edge and a corner.
    for axis in 0..3 {
        for s in [-1.0f32, 1.0] {
            let mut o = centre;
            o[axis] = 0.5 - 2.5 * s;
            let mut d = Vec3::ZERO;
            d[axis] = s;
            let h = bvh.intersect_ray(o, d, 0.0, f32::INFINITY).expect("face centre");
            assert!((h.t - 2.0).abs() <= 1e-5, "{o} {d}: {}", h.t);
        }
    }
    let h = bvh.intersect_ray(Vec3::new(0.5, -1.0, -1.0), Vec3::new(0.0, 1.0, 1.0), 0.0, 10.0).expect("edge");
    assert!((h.t - 1.0).abs() <= 1e-5);
    let h = bvh.intersect_ray(Vec3::splat(-1.0), Vec3::ONE, 0.0, 10.0).expect("corner");
    assert!((h.t - 1.0).abs() <= 1e-5);
    // No leaks through the face diagonals: rays aimed at random diagonal points from outside.
    let mut leaks = 0;
    for _ in 0..3000 {
        let s = rng.uniform() as f32;
        let axis = rng.below(3);
        let side = rng.below(2) as f32;
        let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
        let mut target = Vec3::ZERO;
        target[i] = s;
        target[j] = if rng.uniform() < 0.5 { s } else { 1.0 - s };
        target[axis] = side;
        let mut d = rng.unit().as_vec3();
        // From the outside of that face.
        d[axis] = d[axis].abs().max(0.05) * if side == 0.0 { 1.0 } else { -1.0 };
        let o = target - d * 3.0;
        match bvh.intersect_ray(o, d, 0.0, 10.0) {
            Some(h) => {
                let e = (h.t as f64 - cube_entry(o, d).unwrap()).abs();
                worst = worst.max(e);
                assert!(e <= 1e-5);
            }
            None => leaks += 1,
        }
    }
    assert_eq!(leaks, 0, "rays slipped through shared edges");
    println!("rays, cube: max |t − analytic| = {worst:.2e} over 1000 centre rays and 3000 diagonal rays, 0 leaks");
}

#[test]
fn occluded_agrees_with_intersect_ray_and_brute_force() {
    let mut rng = Rng::new(5);
    for (name, mesh) in [("bumpy sphere", bumpy_sphere(3)), ("L prism", l_prism())] {
        let bvh = TriangleBvh::new(&mesh);
        let (lo, hi) = mesh.bounds();
        let (c, half) = ((lo + hi) * 0.5, (hi - lo).max_element());
        let (mut hits, mut worst) = (0, 0f64);
        for _ in 0..1000 {
            let o = rng.in_box(c, half);
            // Half aimed near a random vertex, half anywhere.
            let d = if rng.uniform() < 0.5 {
                let v = mesh.positions[rng.below(mesh.positions.len())];
                (v + (rng.unit() * 2.0).as_vec3() - o) * rng.range(0.005, 0.02) as f32
            } else {
                (rng.unit() * rng.range(0.5, 2.0)).as_vec3()
            };
            let t_min = rng.range(0.0, 20.0) as f32;
            let t_max = t_min + rng.range(0.0, 300.0) as f32;
            let h = bvh.intersect_ray(o, d, t_min, t_max);
            assert_eq!(bvh.occluded(o, d, t_min, t_max), h.is_some(), "{name} {o} {d}");
            let b = brute_ray(&mesh, o, d, t_min, t_max);
            assert_eq!(h.is_some(), b.is_some(), "{name} {o} {d}: {h:?} vs {b:?}");
            if let (Some(h), Some(b)) = (h, b) {
                worst = worst.max((h.t as f64 - b).abs());
                assert!((h.t as f64 - b).abs() <= 1e-3 * b.max(1.0));
                assert!(h.t >= t_min && h.t <= t_max);
                hits += 1;
            }
        }
        println!(
            "rays, {name}: 1000 random rays ({hits} hits) agree with occluded() and brute force, max |Δt| = {worst:.2e}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// k-d tree.

#[test]
fn kd_tree_nearest_and_within_match_brute_force() {
    let mut rng = Rng::new(6);
    let mut pts: Vec<Vec3> = (0..5000).map(|_| rng.in_box(Vec3::ZERO, 100.0)).collect();
    // Duplicates and a flat cluster.
    for i in 0..50 {
        pts[4000 + i] = pts[i];
        pts[4500 + i] = Vec3::new(i as f32, 0.0, 0.0);
    }
    let tree = PointKdTree::new(&pts);
    assert_eq!(tree.len(), 5000);
    let queries: Vec<Vec3> = (0..1000).map(|_| rng.in_box(Vec3::ZERO, 150.0)).collect();
    let many = tree.nearest_many(&queries);
    let mut total_within = 0;
    for (q, m) in queries.iter().zip(&many) {
        let d2: Vec<f32> = pts.iter().map(|p| (*p - *q).length_squared()).collect();
        let best = d2.iter().copied().fold(f32::INFINITY, f32::min);
        let (i, d) = tree.nearest(*q).unwrap();
        assert_eq!(Some((i, d)), *m);
        assert_eq!(d2[i as usize], best, "{q}: index {i} is not a nearest point");
        assert_eq!(d, best.sqrt());
        let radius = rng.range(0.0, 40.0) as f32;
        let r2 = radius * radius;
        let brute: Vec<u32> = (0..pts.len() as u32).filter(|&i| d2[i as usize] <= r2).collect();
        assert_eq!(tree.within(*q, radius), brute, "{q} r {radius}");
        total_within += brute.len();
    }
    println!("kd tree: 1000 queries over 5000 points agree with brute force ({total_within} radius hits in all)");
    let empty = PointKdTree::new(&[]);
    assert!(empty.nearest(Vec3::ZERO).is_none() && empty.within(Vec3::ZERO, 10.0).is_empty() && empty.is_empty());
}

// ---------------------------------------------------------------------------------------------
// Ambient occlusion.

// Closed forms for cosine-weighted sampling, pdf cos θ / π over the hemisphere:
//
// * Ceiling: a parallel plane at height h above the ray origin blocks a ray iff it reaches it
//   within max distance M, i.e. iff cos θ ≥ c = h / M. P(cos θ < c) = (1/π)∫₀^{2π}∫_{acos c}^{π/2}
//   cos θ sin θ dθ dφ = [sin² θ]_{acos c}^{π/2} = 1 − (1 − c²) = c². So AO = c² (0 for c → 0).
// * Wall: project the direction onto the tangent plane, (dx, dy) = sin θ (cos φ, sin φ). The area
//   element of the unit disc is sin θ cos θ dθ dφ, so cosine-weighted directions project to
//   *uniform* points on the unit disc (Malley's method). A wall perpendicular to the floor at
//   distance w on the −x side blocks a ray iff dx < 0 and it reaches the wall within M, i.e. iff
//   dx ≤ −a with a = w / M. The blocked fraction is the disc segment beyond x = a over the disc's
//   area: (acos a − a √(1 − a²)) / π, so AO = 1 − (acos a − a √(1 − a²)) / π; at the foot of the
//   wall (a → 0) exactly 1/2.
// Both hold for finite occluders as long as they extend more than M from the point in every
// direction (every blocking hit lies within M of the origin); the quads below extend 10⁴ mm.

fn wall_ao(a: f64) -> f64 {
    1.0 - (a.acos() - a * (1.0 - a * a).sqrt()) / PI
}

#[test]
fn ambient_occlusion_matches_closed_forms_and_is_deterministic() {
    let big = 1.0e4;
    let (x, y, z) = (Vec3::X, Vec3::Y, Vec3::Z);
    let floor = TriangleBvh::new(&quad(Vec3::ZERO, x, y, big));
    let up = [z];
    let rays = 256;
    let bias = 0.01;
    // Open floor: exactly 1.
    let open = ambient_occlusion(&[&floor], &[Vec3::ZERO], &up, rays, 1000.0, bias)[0];
    assert_eq!(open, 1.0);
    // A ceiling 1 mm up (facing down), max distance 1000: c ≈ 1e-3, AO ≈ 1e-6.
    let low = TriangleBvh::new(&quad(Vec3::new(0.0, 0.0, 1.0), y, x, big));
    let shut = ambient_occlusion(&[&floor, &low], &[Vec3::ZERO], &up, rays, 1000.0, bias)[0];
    assert!(shut <= 0.01, "under a low ceiling {shut}");
    // A ceiling 10 mm up, max distance 20: AO = c², c = (10 − bias) / 20.
    let high = TriangleBvh::new(&quad(Vec3::new(0.0, 0.0, 10.0), x, y, big));
    let c = (10.0 - bias as f64) / 20.0;
    let ceil = ambient_occlusion(&[&high], &[Vec3::new(3.0, -7.0, 0.0)], &up, rays, 20.0, bias)[0];
    assert!((ceil as f64 - c * c).abs() <= 0.05, "ceiling {ceil} vs {}", c * c);
    // A wall x = 0 standing on the floor (normal +x): at its foot, and 500 mm from it with M = 1000.
    let wall = TriangleBvh::new(&quad(Vec3::new(0.0, 0.0, 0.0), y, z, big));
    let m = 1000.0;
    let pts = [Vec3::new(bias, 0.0, 0.0), Vec3::new(500.0, 30.0, 0.0)];
    let ao = ambient_occlusion(&[&floor, &wall], &pts, &[z, z], rays, m, bias);
    let expect = [wall_ao(bias as f64 / m as f64), wall_ao(500.0 / m as f64)];
    for (a, e) in ao.iter().zip(expect) {
        assert!((*a as f64 - e).abs() <= 0.05, "wall {a} vs {e}");
    }
    // Unnormalised normals are normalised; a zero normal gives 1.
    let scaled = ambient_occlusion(&[&floor, &wall], &pts, &[z * 5.0, z * 5.0], rays, m, bias);
    assert_eq!(scaled, ao);
    assert_eq!(ambient_occlusion(&[&floor, &low], &[Vec3::ZERO], &[Vec3::ZERO], rays, m, bias), vec![1.0]);
    println!(
        "AO ({rays} rays): open floor {open}, 1 mm ceiling {shut}, 10 mm ceiling {ceil:.4} (exact {:.4}), wall foot {:.4} \
         (exact {:.4}), 500 mm from wall {:.4} (exact {:.4})",
        c * c,
        ao[0],
        expect[0],
        ao[1],
        expect[1]
    );

    // A convex icosphere: every vertex, pushed out along its (supporting-plane) normal, sees the
    // whole hemisphere. A bumpy sphere (radius 80–120) around it: valleys are occluded; the result is bitwise repeatable.
    let sphere = TriMesh::icosphere(Vec3::ZERO, 50.0, 3);
    let s_bvh = TriangleBvh::new(&sphere);
    let s_ao = ambient_occlusion(&[&s_bvh], &sphere.positions, &sphere.vertex_normals(), 64, 500.0, 0.01);
    assert!(s_ao.iter().all(|&a| a == 1.0));
    let bumpy = bumpy_sphere(3);
    let b_bvh = TriangleBvh::new(&bumpy);
    let normals = bumpy.vertex_normals();
    let first = ambient_occlusion(&[&b_bvh, &s_bvh], &bumpy.positions, &normals, 128, 300.0, 0.05);
    let second = ambient_occlusion(&[&b_bvh, &s_bvh], &bumpy.positions, &normals, 128, 300.0, 0.05);
    assert!(first.iter().zip(&second).all(|(a, b)| a.to_bits() == b.to_bits()));
    assert!(first.iter().all(|a| (0.0..=1.0).contains(a)));
    let (mn, mean) = (first.iter().copied().fold(1.0f32, f32::min), first.iter().sum::<f32>() / first.len() as f32);
    assert!(mn < 1.0 && mean > 0.5, "bumpy AO min {mn} mean {mean}");
    println!("AO, bumpy sphere + inner sphere: min {mn:.3}, mean {mean:.3}, identical across two runs");
}

// ---------------------------------------------------------------------------------------------
// Degenerate input.

#[test]
fn degenerate_triangles_break_nothing() {
    let clean = TriMesh::icosphere(Vec3::ZERO, 50.0, 2);
    let mut dirty = clean.clone();
    let f0 = clean.faces[0];
    let n = dirty.positions.len() as u32;
    let mid = (dirty.positions[f0[0] as usize] + dirty.positions[f0[1] as usize]) * 0.5;
    dirty.positions.push(mid); // n: on an edge
    dirty.positions.push(Vec3::new(f32::NAN, 0.0, 0.0)); // n + 1
    dirty.positions.push(Vec3::new(1.0, 2.0, 3.0)); // n + 2, isolated point inside
    dirty.faces.extend([
        [0, 0, 1],             // repeated corner
        [f0[0], n, f0[1]],     // collinear
        [5, 5, 5],             // a point
        [0, 1, n + 1],         // NaN corner
        [0, 1, 9999],          // out of range
        [n + 2, n + 2, n + 2], // a point inside
    ]);
    let (cb, db) = (TriangleBvh::new(&clean), TriangleBvh::new(&dirty));
    assert_eq!(db.num_triangles(), clean.faces.len());
    assert_eq!(db.num_skipped_faces(), 6);
    let mut rng = Rng::new(7);
    let pts: Vec<Vec3> = (0..500).map(|_| rng.in_box(Vec3::ZERO, 80.0)).collect();
    let (sc, sd) = (cb.signed_distances(&pts), db.signed_distances(&pts));
    for (p, (a, b)) in pts.iter().zip(sc.iter().zip(&sd)) {
        assert!(b.is_finite());
        assert!((a - b).abs() <= 1e-4, "{p}: {a} vs {b}");
        if a.abs() > 0.5 {
            assert_eq!(*b < 0.0, inside(&clean, *p));
        }
    }
    // Points on the degenerate faces themselves.
    for p in [dirty.positions[0], mid, dirty.positions[5], Vec3::new(1.0, 2.0, 3.0)] {
        let (s, h) = db.signed_distance(p).unwrap();
        assert!(s.is_finite() && h.point.is_finite() && (h.face as usize) < clean.faces.len());
    }
    for _ in 0..200 {
        let u = rng.unit().as_vec3();
        let (a, b) =
            (cb.intersect_ray(u * 200.0, -u, 0.0, 1e3).unwrap(), db.intersect_ray(u * 200.0, -u, 0.0, 1e3).unwrap());
        assert!((a.t - b.t).abs() <= 1e-4 && b.bary.iter().all(|x| x.is_finite()));
    }
    let ao = ambient_occlusion(&[&db], &clean.positions, &clean.vertex_normals(), 32, 200.0, 0.01);
    assert!(ao.iter().all(|&a| a == 1.0));

    // Wholly degenerate and empty meshes: nothing to find, nothing panics.
    let flat = TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::X * 2.0], vec![[0, 1, 2], [0, 0, 0]]);
    for m in [flat, TriMesh::default()] {
        let b = TriangleBvh::new(&m);
        assert_eq!(b.num_triangles(), 0);
        assert!(b.closest_point(Vec3::ONE).is_none() && b.signed_distance(Vec3::ONE).is_none());
        assert!(b.intersect_ray(Vec3::ONE, -Vec3::ONE, 0.0, 10.0).is_none());
        assert!(!b.occluded(Vec3::ONE, -Vec3::ONE, 0.0, 10.0));
        let h = b.closest_points(&[Vec3::ONE]);
        assert_eq!(h[0].face, NONE);
        assert_eq!(h[0].distance, f32::INFINITY);
        assert_eq!(b.signed_distances(&[Vec3::ONE]), vec![f32::INFINITY]);
        assert_eq!(ambient_occlusion(&[&b], &[Vec3::ZERO], &[Vec3::Z], 16, 10.0, 0.1), vec![1.0]);
    }
    // Non-finite queries.
    assert!(cb.closest_point(Vec3::NAN).is_none());
    assert!(cb.intersect_ray(Vec3::ZERO, Vec3::ZERO, 0.0, 10.0).is_none());
    assert!(cb.intersect_ray(Vec3::ZERO, Vec3::NAN, 0.0, 10.0).is_none());
    let kd = PointKdTree::new(&dirty.positions);
    assert_eq!(kd.len(), dirty.positions.len() - 1);
    assert!(kd.nearest(Vec3::NAN).is_none());
}

// ---------------------------------------------------------------------------------------------
// Timing (printed, not asserted).

#[test]
fn bvh_timing_on_a_large_icosphere() {
    let r = 100.0;
    let mesh = TriMesh::icosphere(Vec3::ZERO, r, 6);
    let t = Instant::now();
    let bvh = TriangleBvh::new(&mesh);
    let build = t.elapsed();
    let mut rng = Rng::new(8);
    let n = 100_000;
    let queries: Vec<Vec3> = (0..n).map(|_| rng.in_box(Vec3::ZERO, 1.5 * r)).collect();

    let t = Instant::now();
    let mut sum = 0.0f64;
    for q in &queries {
        sum += bvh.closest_point(*q).unwrap().distance as f64;
    }
    let seq = t.elapsed();
    let t = Instant::now();
    let par = bvh.closest_points(&queries);
    let par_t = t.elapsed();
    let t = Instant::now();
    let sd = bvh.signed_distances(&queries);
    let sd_t = t.elapsed();
    let par_sum: f64 = par.iter().map(|h| h.distance as f64).sum();
    assert!((par_sum - sum).abs() < 1e-6 * sum);
    assert!(sd.iter().zip(&par).all(|(s, h)| s.abs() == h.distance));
    // Signs against the analytic sphere, away from the surface.
    let delta = chord_error(&mesh, r as f64) as f32;
    let inside_n = queries.iter().filter(|q| q.length() < r).count();
    for (q, s) in queries.iter().zip(&sd) {
        if (q.length() - r).abs() > delta + 0.1 {
            assert_eq!(*s < 0.0, q.length() < r);
        }
    }
    // A few against brute force.
    for q in queries.iter().take(100) {
        let (bd, _) = brute_distance(&mesh, *q);
        assert!((bvh.closest_point(*q).unwrap().distance as f64 - bd).abs() <= 1e-3);
    }

    // Registration-like queries: within ±10 mm of the surface.
    let shell: Vec<Vec3> = (0..n).map(|_| (rng.unit() * (r as f64 + rng.range(-10.0, 10.0))).as_vec3()).collect();
    let t = Instant::now();
    for q in &shell {
        std::hint::black_box(bvh.closest_point(*q));
    }
    let shell_seq = t.elapsed();
    let t = Instant::now();
    let _ = bvh.closest_points(&shell);
    let shell_par = t.elapsed();
    let t = Instant::now();
    let _ = bvh.signed_distances(&shell);
    let shell_sd = t.elapsed();

    let dirs: Vec<Vec3> = (0..n).map(|_| rng.unit().as_vec3()).collect();
    let t = Instant::now();
    let mut hits = 0;
    for (q, d) in queries.iter().zip(&dirs) {
        hits += bvh.intersect_ray(*q, *d, 0.0, f32::INFINITY).is_some() as usize;
    }
    let ray_t = t.elapsed();
    let t = Instant::now();
    let mut occ = 0;
    for (q, d) in queries.iter().zip(&dirs) {
        occ += bvh.occluded(*q, *d, 0.0, f32::INFINITY) as usize;
    }
    let occ_t = t.elapsed();
    assert_eq!(hits, occ);

    let mut refitted = bvh.clone();
    let wobbled: Vec<Vec3> = mesh.positions.iter().map(|p| *p * (1.0 + 0.01 * (p.x * 0.05).sin())).collect();
    let t = Instant::now();
    refitted.refit(&wobbled);
    let refit_t = t.elapsed();

    let t = Instant::now();
    let kd = PointKdTree::new(&queries);
    let kd_build = t.elapsed();
    let probes: Vec<Vec3> = (0..n).map(|_| rng.in_box(Vec3::ZERO, 1.5 * r)).collect();
    let t = Instant::now();
    let mut kd_sum = 0.0f64;
    for q in &probes {
        kd_sum += kd.nearest(*q).unwrap().1 as f64;
    }
    let kd_t = t.elapsed();
    let t = Instant::now();
    let _ = kd.nearest_many(&probes);
    let kd_par = t.elapsed();

    let per = |d: std::time::Duration| d.as_secs_f64() * 1e6 / n as f64;
    println!(
        "timing, icosphere subdivisions 6 ({} faces, {} vertices), {} threads:\n  BVH build {:.1} ms, refit {:.1} ms\n  closest_point \
         {:.2} µs/query sequential ({:.0} ms for {n}); closest_points {:.2} µs/query on rayon ({:.0} ms)\n  \
         signed_distances {:.2} µs/query on rayon (queries uniform in a ±150 mm box; the {inside_n} inside the \
         sphere are slow: near the centre every face is within the {delta:.3} mm chord error of the nearest, so little \
         can be pruned)\n  queries within ±10 \
         mm of the surface: closest_point {:.2} µs/query sequential, closest_points {:.2} µs/query on rayon, \
         signed_distances {:.2} µs/query on rayon\n  intersect_ray {:.2} µs/ray, occluded {:.2} µs/ray \
         sequential ({hits} hits)\n  k-d tree of {n} points: build {:.1} ms, nearest {:.2} µs/query sequential, \
         {:.2} µs/query on rayon (mean distance {:.3} mm)",
        mesh.faces.len(),
        mesh.positions.len(),
        rayon::current_num_threads(),
        build.as_secs_f64() * 1e3,
        refit_t.as_secs_f64() * 1e3,
        per(seq),
        seq.as_secs_f64() * 1e3,
        per(par_t),
        par_t.as_secs_f64() * 1e3,
        per(sd_t),
        per(shell_seq),
        per(shell_par),
        per(shell_sd),
        per(ray_t),
        per(occ_t),
        kd_build.as_secs_f64() * 1e3,
        per(kd_t),
        per(kd_par),
        kd_sum / n as f64
    );
}

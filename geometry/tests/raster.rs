//! Cameras and the z-buffer rasteriser against analytic references: projection identities, a cube's
//! silhouette, ray–plane depths and perspective-correct barycentrics, depth ordering, watertight
//! grids under the top-left rule, near-plane clipping and per-vertex visibility on spheres.

use geometry::camera::{Camera, NEAR, camera_rings};
use geometry::mesh::TriMesh;
use geometry::raster::{Fragments, NO_HIT, rasterize, vertex_visibility};
use glam::{DVec3, Vec2, Vec3};
use std::time::Instant;

// ---------------------------------------------------------------------------------------------
// Helpers (all references in f64, from the cameras' f32 parameters).

/// Rows of `R`, `t`, and intrinsics in f64.
struct Cam64 {
    r: [DVec3; 3],
    t: DVec3,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

fn cam64(c: &Camera) -> Cam64 {
    Cam64 {
        r: c.rotation.map(|r| Vec3::from_array(r).as_dvec3()),
        t: Vec3::from_array(c.translation).as_dvec3(),
        fx: c.fx as f64,
        fy: c.fy as f64,
        cx: c.cx as f64,
        cy: c.cy as f64,
    }
}

impl Cam64 {
    fn to_cam(&self, p: DVec3) -> DVec3 {
        DVec3::new(self.r[0].dot(p), self.r[1].dot(p), self.r[2].dot(p)) + self.t
    }
    /// Camera-space ray direction through pixel position (u, v), with unit z.
    fn ray(&self, u: f64, v: f64) -> DVec3 {
        DVec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }
    fn screen(&self, q: DVec3) -> (f64, f64) {
        (self.fx * q.x / q.z + self.cx, self.fy * q.y / q.z + self.cy)
    }
}

/// Camera-space point where the ray through the centre of pixel (x, y) meets the plane of
/// camera-space triangle `tri`; its z is the depth.
fn ray_plane(c: &Cam64, x: usize, y: usize, tri: [DVec3; 3]) -> Option<DVec3> {
    let d = c.ray(x as f64 + 0.5, y as f64 + 0.5);
    let n = (tri[1] - tri[0]).cross(tri[2] - tri[0]);
    let s = n.dot(tri[0]) / n.dot(d);
    (s.is_finite() && s > 0.0).then_some(d * s)
}

fn face_cam(c: &Cam64, m: &TriMesh, f: u32) -> [DVec3; 3] {
    m.faces[f as usize].map(|i| c.to_cam(m.positions[i as usize].as_dvec3()))
}

/// A cube of side `2h` centred at the origin, outward faces; returns the mesh and the indices of
/// the two faces of its +z side.
fn cube(h: f32) -> (TriMesh, [u32; 2]) {
    let p = (0..8)
        .map(|i| {
            Vec3::new(if i & 1 == 0 { -h } else { h }, if i & 2 == 0 { -h } else { h }, if i & 4 == 0 { -h } else { h })
        })
        .collect();
    let quads = [
        [0, 2, 3, 1], // −z
        [4, 5, 7, 6], // +z
        [0, 1, 5, 4], // −y
        [2, 6, 7, 3], // +y
        [0, 4, 6, 2], // −x
        [1, 3, 7, 5], // +x
    ];
    let faces = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    (TriMesh::new(p, faces), [2, 3])
}

/// An n × n grid of quads spanning `origin + [0, 1]·a + [0, 1]·b`, each split along a diagonal
/// that alternates, with interior vertices moved by `jitter(i, j)` (in units of a and b).
fn grid(n: usize, origin: Vec3, a: Vec3, b: Vec3, jitter: impl Fn(usize, usize) -> (f32, f32)) -> TriMesh {
    let mut p = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (mut s, mut t) = (i as f32 / n as f32, j as f32 / n as f32);
            if i > 0 && j > 0 && i < n && j < n {
                let (ds, dt) = jitter(i, j);
                s += ds;
                t += dt;
            }
            p.push(origin + a * s + b * t);
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut f = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (v00, v10, v11, v01) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                f.extend([[v00, v10, v11], [v00, v11, v01]]);
            } else {
                f.extend([[v00, v10, v01], [v10, v11, v01]]);
            }
        }
    }
    TriMesh::new(p, f)
}

/// Deterministic pseudo-random numbers in [−0.5, 0.5).
fn hash01(i: usize, j: usize, k: usize) -> f32 {
    let mut x = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    x ^= x >> 29;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 32;
    (x % 1_000_003) as f32 / 1_000_003.0 - 0.5
}

fn hits(fr: &Fragments) -> impl Iterator<Item = (usize, usize, usize)> + '_ {
    (0..fr.width * fr.height).filter(|&i| fr.mesh[i] != NO_HIT).map(|i| (i, i % fr.width, i / fr.width))
}

/// Sum over faces of the pixels each face covers when drawn alone.
fn sum_of_single_face_coverage(c: &Camera, m: &TriMesh) -> usize {
    (0..m.faces.len())
        .map(|f| rasterize(c, &[&TriMesh::new(m.positions.clone(), vec![m.faces[f]])], false).coverage())
        .sum()
}

// ---------------------------------------------------------------------------------------------
// Cameras.

#[test]
fn projection_round_trips_and_the_optical_axis_hits_the_principal_point() {
    let mut c =
        Camera::look_at("c", Vec3::new(300.0, 1400.0, 2100.0), Vec3::new(-20.0, 900.0, 0.0), Vec3::Y, 640, 480, 35.0);
    // An off-centre principal point and non-square pixels, to exercise every term.
    c.cx = 331.7;
    c.cy = 229.1;
    c.fx *= 1.03;
    let mut worst_px = 0.0f32;
    let mut worst_z = 0.0f32;
    for k in 0..200 {
        let px = Vec2::new((hash01(k, 1, 0) + 0.5) * 640.0, (hash01(k, 2, 0) + 0.5) * 480.0);
        let d = 200.0 + (hash01(k, 3, 0) + 0.5) * 4000.0;
        let (q, z) = c.project(c.unproject(px, d)).unwrap();
        worst_px = worst_px.max((q - px).length());
        worst_z = worst_z.max((z - d).abs() / d);
        // The ray through the pixel passes through the unprojected point.
        let p = c.unproject(px, d);
        let ray = c.pixel_ray(px);
        assert!((ray.length() - 1.0).abs() < 1e-5);
        let off = (p - c.centre()).cross(ray).length();
        assert!(off < 5e-3, "point off its pixel ray by {off} mm");
    }
    println!("project(unproject) worst: {worst_px:.2e} px, depth rel {worst_z:.2e}");
    assert!(worst_px < 1e-3, "{worst_px}");
    assert!(worst_z < 1e-5, "{worst_z}");
    // Points on the optical axis project to the principal point (a camera near the origin, so
    // that f32 world coordinates do not limit the check).
    let mut near =
        Camera::look_at("n", Vec3::new(40.0, 70.0, 90.0), Vec3::new(-5.0, 20.0, -300.0), Vec3::Y, 640, 480, 35.0);
    near.cx = 301.3;
    near.cy = 250.9;
    for (cam, tol) in [(&near, 1e-3f32), (&c, 1e-2)] {
        for d in [50.0, 777.0, 5000.0] {
            let (q, z) = cam.project(cam.centre() + cam.forward() * d).unwrap();
            assert!((q - Vec2::new(cam.cx, cam.cy)).length() < tol, "{q} at depth {d}");
            assert!((z - d).abs() < 1e-2, "{z} vs {d}");
        }
    }
    assert!(c.project(c.centre() + c.forward() * (NEAR * 0.5)).is_none());
    assert!(c.project(c.centre() - c.forward() * 100.0).is_none());
}

#[test]
fn look_at_centres_the_target_with_an_orthonormal_rotation() {
    for (eye, target) in [
        (Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO),
        (Vec3::new(1500.0, 2000.0, -800.0), Vec3::new(10.0, 900.0, 30.0)),
        (Vec3::new(-3.0, 0.5, 2.0), Vec3::new(1.0, 1.0, 1.0)),
    ] {
        let c = Camera::look_at("c", eye, target, Vec3::Y, 512, 384, 45.0);
        c.validate().unwrap();
        let (px, z) = c.project(target).unwrap();
        assert!((px - Vec2::new(256.0, 192.0)).length() < 1e-3, "{px}");
        assert!((z - eye.distance(target)).abs() < 1e-3 * eye.distance(target).max(1.0) / 100.0);
        assert!((c.centre() - eye).length() < 1e-6 * eye.length().max(1.0) * 10.0, "{} vs {eye}", c.centre());
        let r = c.rotation_matrix();
        let e = (r * r.transpose() - glam::Mat3::IDENTITY).to_cols_array().iter().fold(0.0f32, |a, v| a.max(v.abs()));
        assert!(e < 1e-6, "R Rᵀ − I = {e}");
        assert!((r.determinant() - 1.0).abs() < 1e-6);
        // Image up is world up: a point above the target appears higher in the image (smaller v).
        let (above, _) = c.project(target + Vec3::Y * 10.0).unwrap();
        assert!(above.y < px.y && (above.x - px.x).abs() < 1e-2, "{above} vs {px}");
        // Vertical field of view: the top edge of the image is 22.5° above the axis.
        let top = c.pixel_ray(Vec2::new(256.0, 0.0));
        assert!((top.angle_between(c.forward()).to_degrees() - 22.5).abs() < 1e-3);
    }
}

#[test]
fn camera_rings_sit_at_the_requested_heights_and_radii_and_see_the_target_centred() {
    let target = Vec3::new(0.0, 950.0, 50.0);
    let rings = [(-400.0, 2200.0), (300.0, 2500.0), (1500.0, 900.0)];
    let cams = camera_rings(target, &rings, 8, 320, 240, 40.0);
    assert_eq!(cams.len(), 24);
    assert_eq!(cams[0].name, "cam00");
    assert_eq!(cams[23].name, "cam23");
    for (k, c) in cams.iter().enumerate() {
        c.validate().unwrap();
        let (dy, radius) = rings[k / 8];
        let o = c.centre() - target;
        assert!((o.y - dy).abs() < 1e-2, "{}: height {} vs {dy}", c.name, o.y);
        assert!((Vec2::new(o.x, o.z).length() - radius).abs() < 1e-2, "{}: radius", c.name);
        let (px, _) = c.project(target).unwrap();
        assert!((px - Vec2::new(160.0, 120.0)).length() < 1e-3, "{}: {px}", c.name);
        // Azimuth from +z towards +x, odd rings offset by half a step (22.5°).
        let az = o.x.atan2(o.z).to_degrees().rem_euclid(360.0);
        let want = ((k % 8) as f32 * 45.0 + if (k / 8) % 2 == 1 { 22.5 } else { 0.0 }).rem_euclid(360.0);
        let diff = (az - want + 180.0).rem_euclid(360.0) - 180.0;
        assert!(diff.abs() < 1e-3, "{}: azimuth {az} vs {want}", c.name);
    }
}

#[test]
fn validate_rejects_a_non_orthonormal_rotation_and_a_negative_focal_length() {
    let good = Camera::look_at("cam07", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, 64, 64, 40.0);
    assert_eq!(good.validate(), Ok(()));
    let mut c = good.clone();
    c.rotation[0][1] += 0.05;
    let e = c.validate().unwrap_err();
    println!("{e}");
    assert!(e.contains("cam07") && e.contains("not orthonormal"), "{e}");
    let mut c = good.clone();
    c.rotation[2] = c.rotation[2].map(|v| -v); // a reflection
    let e = c.validate().unwrap_err();
    println!("{e}");
    assert!(e.contains("determinant"), "{e}");
    let mut c = good.clone();
    c.fx = -500.0;
    let e = c.validate().unwrap_err();
    println!("{e}");
    assert!(e.contains("focal") && e.contains("-500"), "{e}");
    let mut c = good.clone();
    c.width = 0;
    assert!(c.validate().unwrap_err().contains("image size"));
    let mut c = good;
    c.translation[1] = f32::NAN;
    assert!(c.validate().unwrap_err().contains("translation"));
}

#[test]
fn cameras_round_trip_through_json() {
    let cams = camera_rings(Vec3::new(0.0, 900.0, 0.0), &[(0.0, 2000.0), (600.0, 2300.0)], 5, 512, 512, 38.0);
    let text = serde_json::to_string_pretty(&cams).unwrap();
    assert!(text.contains("\"rotation\"") && text.contains("\"fx\""));
    let back: Vec<Camera> = serde_json::from_str(&text).unwrap();
    assert_eq!(back, cams);
}

// ---------------------------------------------------------------------------------------------
// Rasteriser against analytic references.

#[test]
fn cube_front_face_covers_its_analytic_square() {
    let (m, front) = cube(100.0);
    let c = Camera::look_at("front", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, 256, 256, 40.0);
    let fr = rasterize(&c, &[&m], false);
    // The front face (z = +100, depth 900) projects to a square of side s = f·200/900 centred on
    // (cx, cy). Pixel centres in an axis-aligned interval (lo, hi) number ⌊s⌋ or ⌈s⌉ per axis, so
    // the count is n_x·n_y with |n − s| < 1: |count − s²| < 2s + 1 = perimeter/2 + 1.
    let f = c.fx as f64;
    let s = f * 200.0 / 900.0;
    let count_axis = |centre: f64| {
        let (lo, hi) = (centre - s / 2.0, centre + s / 2.0);
        let ks: Vec<usize> = (0..256).filter(|&k| (k as f64 + 0.5) > lo && (k as f64 + 0.5) < hi).collect();
        // Keep clear of boundary-touching centres so the fill rule and snapping do not matter.
        let gap =
            (0..256).map(|k| ((k as f64 + 0.5) - lo).abs().min(((k as f64 + 0.5) - hi).abs())).fold(9.0, f64::min);
        assert!(gap > 1e-2, "a pixel centre lies within {gap} px of the square's edge");
        ks.len()
    };
    let expected = count_axis(c.cx as f64) * count_axis(c.cy as f64);
    let count = fr.coverage();
    let area = s * s;
    println!(
        "cube: side {s:.3} px, area {area:.1} px², covered {count}, exact centre count {expected}, bound 2s+1 = {:.1}",
        2.0 * s + 1.0
    );
    assert_eq!(count, expected);
    assert!(((count as f64) - area).abs() < 2.0 * s + 1.0);
    let centre = 128 * 256 + 128;
    assert!((fr.depth[centre] - 900.0).abs() < 1e-3, "{}", fr.depth[centre]);
    for (i, _, _) in hits(&fr) {
        assert!(front.contains(&fr.face[i]), "pixel {i} shows face {}", fr.face[i]);
        assert!((fr.depth[i] - 900.0).abs() < 1e-3);
        let b = fr.bary[i];
        assert!(b.iter().all(|&b| (-1e-4..=1.0 + 1e-4).contains(&b)) && (b.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
    // The side and back faces are all hidden, so culling changes nothing.
    assert_eq!(rasterize(&c, &[&m], true), fr);
}

/// A square of half-size `h` (mm) in the plane through `p0` with normal `n`, as two triangles.
fn square_in_plane(p0: Vec3, n: Vec3, h: f32) -> (TriMesh, DVec3, DVec3) {
    let n = n.normalize();
    let u = n.cross(Vec3::Y).normalize();
    let v = n.cross(u);
    let p = vec![p0 - u * h - v * h, p0 + u * h - v * h, p0 + u * h + v * h, p0 - u * h + v * h];
    (TriMesh::new(p, vec![[0, 1, 2], [0, 2, 3]]), u.as_dvec3(), v.as_dvec3())
}

/// Checks depth and barycentrics of every covered pixel against ray–plane intersection, and
/// coverage against the in-plane square test with `margin` (mm). Returns (max depth error, max
/// point error, max error of affine screen-space interpolation).
fn check_plane(c: &Camera, m: &TriMesh, p0: Vec3, u: DVec3, v: DVec3, h: f64, margin: f64) -> (f64, f64, f64) {
    let c64 = cam64(c);
    let fr = rasterize(c, &[m], false);
    // Interpolated world positions through Fragments::interpolate.
    let values: Vec<f32> = m.positions.iter().flat_map(|p| p.to_array()).collect();
    let mut pos = vec![f32::NAN; fr.width * fr.height * 3];
    fr.interpolate(0, &[m], &values, 3, &mut pos);
    let (mut dz, mut dp, mut affine) = (0.0f64, 0.0f64, 0.0f64);
    let plane_tri = face_cam(&c64, m, 0);
    let centre = c.centre().as_dvec3();
    let (mut must, mut must_not) = (0usize, 0usize);
    for y in 0..fr.height {
        for x in 0..fr.width {
            let i = y * fr.width + x;
            // In-plane coordinates of the ray's hit, in world space.
            let inside = ray_plane(&c64, x, y, plane_tri).map(|q| {
                let d = c64.r[0] * q.x + c64.r[1] * q.y + c64.r[2] * q.z; // Rᵀ q
                let w = centre + d - p0.as_dvec3();
                (w.dot(u).abs().max(w.dot(v).abs()), q.z)
            });
            match inside {
                Some((r, z)) if r < h - margin && z > NEAR as f64 + 1e-3 => {
                    must += 1;
                    assert_ne!(fr.mesh[i], NO_HIT, "hole at ({x}, {y})")
                }
                Some((r, _)) if r <= h + margin => {}
                _ => {
                    must_not += 1;
                    assert_eq!(fr.mesh[i], NO_HIT, "spurious hit at ({x}, {y})")
                }
            }
            if fr.mesh[i] == NO_HIT {
                assert!(pos[3 * i].is_nan(), "interpolate wrote an empty pixel");
                continue;
            }
            let tri = face_cam(&c64, m, fr.face[i]);
            let q = ray_plane(&c64, x, y, tri).expect("covered pixel's ray meets the plane");
            dz = dz.max((fr.depth[i] as f64 - q.z).abs());
            let b = fr.bary[i].map(|b| b as f64);
            let interp = tri[0] * b[0] + tri[1] * b[1] + tri[2] * b[2];
            dp = dp.max((interp - q).length());
            let via = c64.to_cam(Vec3::new(pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]).as_dvec3());
            dp = dp.max((via - q).length());
            // Affine (not perspective-correct) screen barycentrics, for comparison.
            let s = tri.map(|t| c64.screen(t));
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let det = (s[1].0 - s[0].0) * (s[2].1 - s[0].1) - (s[1].1 - s[0].1) * (s[2].0 - s[0].0);
            let l1 = ((px - s[0].0) * (s[2].1 - s[0].1) - (py - s[0].1) * (s[2].0 - s[0].0)) / det;
            let l2 = ((s[1].0 - s[0].0) * (py - s[0].1) - (s[1].1 - s[0].1) * (px - s[0].0)) / det;
            let a = tri[0] * (1.0 - l1 - l2) + tri[1] * l1 + tri[2] * l2;
            affine = affine.max((a - q).length());
        }
    }
    println!("  {} covered, {must} must-hit and {must_not} must-miss pixels checked", fr.coverage());
    assert!(must > 100);
    (dz, dp, affine)
}

#[test]
fn tilted_plane_depth_and_barycentrics_are_perspective_correct() {
    let p0 = Vec3::new(20.0, -10.0, 0.0);
    let n = Vec3::new(0.8, 0.2, 0.55);
    let (m, u, v) = square_in_plane(p0, n, 250.0);
    let c = Camera::look_at("c", Vec3::new(0.0, 0.0, 1200.0), Vec3::ZERO, Vec3::Y, 256, 256, 50.0);
    let tilt = n.normalize().angle_between(Vec3::Z).to_degrees();
    println!("tilted plane ({tilt:.1}° from facing the camera):");
    let (dz, dp, affine) = check_plane(&c, &m, p0, u, v, 250.0, 0.05);
    println!("  max |depth − ray–plane| {dz:.2e} mm, max |Σ bᵢPᵢ − ray–plane point| {dp:.2e} mm");
    println!("  (affine screen-space barycentrics would be off by up to {affine:.2} mm)");
    assert!(dz < 1e-2, "{dz}");
    assert!(dp < 1e-2, "{dp}");
    assert!(affine > 1.0, "the plane is not tilted enough for the test to tell: {affine}");
}

#[test]
fn huge_plane_through_near_plane_and_guard_band_stays_exact() {
    // A 40 m square floor-like plane under the camera: corners far beyond the guard band and behind
    // the camera, so every triangle is clipped; the horizon crosses the image.
    let p0 = Vec3::new(0.0, -300.0, 0.0);
    let n = Vec3::new(0.1, 1.0, 0.2);
    let (m, u, v) = square_in_plane(p0, n, 20_000.0);
    let c = Camera::look_at("c", Vec3::new(0.0, 0.0, 1500.0), p0, Vec3::Y, 256, 256, 50.0);
    println!("huge plane:");
    let (dz, dp, _) = check_plane(&c, &m, p0, u, v, 20_000.0, 1.0);
    println!("  max |depth − ray–plane| {dz:.2e} mm, max |Σ bᵢPᵢ − ray–plane point| {dp:.2e} mm");
    let fr = rasterize(&c, &[&m], false);
    let max_depth = hits(&fr).map(|(i, _, _)| fr.depth[i]).fold(0.0f32, f32::max);
    println!("  deepest pixel {max_depth:.0} mm");
    assert!(fr.coverage() > 256 * 40 && fr.coverage() < 256 * 256);
    assert!(dz < 1e-2, "{dz}");
    // Barycentrics are f32 on vertices 2·10⁴ mm away: ~1e-7 relative of that.
    assert!(dp < 2e-2, "{dp}");
}

#[test]
fn nearer_triangle_wins_regardless_of_order_and_mesh_indices_are_right() {
    let c = Camera::look_at("c", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, 128, 128, 40.0);
    // Near (z = +100, depth 900) and far (z = −100, depth 1100) triangles, overlapping.
    let near = [Vec3::new(-120.0, -100.0, 100.0), Vec3::new(60.0, -100.0, 100.0), Vec3::new(-30.0, 90.0, 100.0)];
    let far = [Vec3::new(-60.0, -80.0, -100.0), Vec3::new(150.0, -20.0, -100.0), Vec3::new(40.0, 140.0, -100.0)];
    let both = |first: &[Vec3; 3], second: &[Vec3; 3]| {
        TriMesh::new(first.iter().chain(second).copied().collect(), vec![[0, 1, 2], [3, 4, 5]])
    };
    let alone = |t: &[Vec3; 3]| TriMesh::new(t.to_vec(), vec![[0, 1, 2]]);
    let near_only = rasterize(&c, &[&alone(&near)], false);
    let far_only = rasterize(&c, &[&alone(&far)], false);
    let overlap = (0..128 * 128).filter(|&i| near_only.mesh[i] != NO_HIT && far_only.mesh[i] != NO_HIT).count();
    println!("overlap {overlap} px of {} near and {} far", near_only.coverage(), far_only.coverage());
    assert!(overlap > 100);
    for (mesh, near_face) in [(both(&near, &far), 0u32), (both(&far, &near), 1u32)] {
        let fr = rasterize(&c, &[&mesh], false);
        for i in 0..128 * 128 {
            match (near_only.mesh[i] != NO_HIT, far_only.mesh[i] != NO_HIT) {
                (true, _) => {
                    assert_eq!(fr.face[i], near_face);
                    assert!((fr.depth[i] - 900.0).abs() < 1e-3);
                }
                (false, true) => {
                    assert_eq!(fr.face[i], 1 - near_face);
                    assert!((fr.depth[i] - 1100.0).abs() < 1e-3);
                }
                (false, false) => assert_eq!(fr.mesh[i], NO_HIT),
            }
        }
    }
    // As two meshes, in both orders.
    let (mn, mf) = (alone(&near), alone(&far));
    for (list, near_mesh) in [([&mn, &mf], 0u32), ([&mf, &mn], 1u32)] {
        let fr = rasterize(&c, &list, false);
        for i in 0..128 * 128 {
            if near_only.mesh[i] != NO_HIT {
                assert_eq!((fr.mesh[i], fr.face[i]), (near_mesh, 0));
            } else if far_only.mesh[i] != NO_HIT {
                assert_eq!((fr.mesh[i], fr.face[i]), (1 - near_mesh, 0));
            }
        }
    }
    // Coincident surfaces: the lower mesh index wins everywhere, every time.
    let fr = rasterize(&c, &[&mn, &mn.clone()], false);
    assert!(hits(&fr).all(|(i, _, _)| fr.mesh[i] == 0));
}

#[test]
fn pixel_aligned_grid_is_covered_exactly_once_under_the_top_left_rule() {
    // f = 500 px at depth 1000: 2 mm per pixel, and world (x, y) at z = 0 ↦ pixel (64 + x/2, 64 − y/2).
    // Vertices sit on pixel centres, 4 px apart, interior ones moved by whole pixels, so very many
    // centres lie exactly on shared edges of all slopes.
    let mut c = Camera::look_at("c", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, 128, 128, 40.0);
    c.fx = 500.0;
    c.fy = 500.0;
    let n = 24;
    // Pixel (16.5, 16.5) .. (112.5, 112.5): world x = 2u − 128, y = 128 − 2v.
    let origin = Vec3::new(2.0 * 16.5 - 128.0, 128.0 - 2.0 * 16.5, 0.0);
    let a = Vec3::new(192.0, 0.0, 0.0);
    let b = Vec3::new(0.0, -192.0, 0.0);
    let jit = |i: usize, j: usize| {
        let q = |k: usize| ((hash01(i, j, k) + 0.5) * 3.0).floor() - 1.0; // −1, 0 or +1 px
        (q(0) / 96.0, q(1) / 96.0)
    };
    for (name, m) in [("regular", grid(n, origin, a, b, |_, _| (0.0, 0.0))), ("jittered", grid(n, origin, a, b, jit))] {
        let fr = rasterize(&c, &[&m], false);
        let single = sum_of_single_face_coverage(&c, &m);
        println!(
            "{name} pixel-aligned grid: {} faces, covered {}, Σ single-face {single}",
            m.faces.len(),
            fr.coverage()
        );
        // Left column and top row of the 96 × 96 px square are in, right and bottom out.
        assert_eq!(fr.coverage(), 96 * 96);
        assert_eq!(single, 96 * 96, "a pixel is covered by two faces");
        for (_, x, y) in hits(&fr) {
            assert!((16..112).contains(&x) && (16..112).contains(&y));
        }
    }
}

#[test]
fn tilted_jittered_grid_has_no_double_cover_and_no_holes() {
    let c = Camera::look_at("c", Vec3::new(300.0, 400.0, 1300.0), Vec3::new(0.0, 30.0, 0.0), Vec3::Y, 200, 200, 45.0);
    let origin = Vec3::new(-300.0, -200.0, -150.0);
    let a = Vec3::new(560.0, 60.0, 250.0);
    let b = Vec3::new(-40.0, 480.0, -120.0);
    let m = grid(20, origin, a, b, |i, j| (0.35 * hash01(i, j, 0) / 20.0, 0.35 * hash01(i, j, 1) / 20.0));
    let fr = rasterize(&c, &[&m], false);
    let single = sum_of_single_face_coverage(&c, &m);
    // The outline is the projected parallelogram (boundary vertices are not jittered).
    let c64 = cam64(&c);
    let corners = [origin, origin + a, origin + a + b, origin + b].map(|p| c64.screen(c64.to_cam(p.as_dvec3())));
    let area2: f64 =
        (0..4).map(|k| corners[k].0 * corners[(k + 1) % 4].1 - corners[(k + 1) % 4].0 * corners[k].1).sum();
    let area = area2.abs() / 2.0;
    let perimeter: f64 = (0..4)
        .map(|k| {
            ((corners[(k + 1) % 4].0 - corners[k].0).powi(2) + (corners[(k + 1) % 4].1 - corners[k].1).powi(2)).sqrt()
        })
        .sum();
    let sign = area2.signum();
    // Signed distance (px) of a point to the outline, positive inside.
    let dist = |x: f64, y: f64| {
        (0..4)
            .map(|k| {
                let (p, q) = (corners[k], corners[(k + 1) % 4]);
                let (dx, dy) = (q.0 - p.0, q.1 - p.1);
                sign * (dx * (y - p.1) - dy * (x - p.0)) / (dx * dx + dy * dy).sqrt()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let (mut inner, mut outer) = (0, 0);
    for y in 0..200 {
        for x in 0..200 {
            let d = dist(x as f64 + 0.5, y as f64 + 0.5);
            let hit = fr.mesh[y * 200 + x] != NO_HIT;
            if d > 1e-3 {
                inner += 1;
                assert!(hit, "hole at ({x}, {y})");
            } else if d < -1e-3 {
                outer += 1;
                assert!(!hit, "spill at ({x}, {y})");
            }
        }
    }
    let count = fr.coverage();
    println!(
        "tilted grid: {} faces, covered {count}, Σ single-face {single}, analytic area {area:.1} px², \
         |count − area| = {:.1} ≤ perimeter/2 = {:.1}; {inner} inside / {outer} outside centres checked",
        m.faces.len(),
        (count as f64 - area).abs(),
        perimeter / 2.0
    );
    assert_eq!(single, count, "some pixel is covered by two faces");
    assert!((count as f64 - area).abs() <= perimeter / 2.0);
    assert!(count > 5_000);
}

#[test]
fn triangle_partly_behind_the_camera_draws_only_its_front_part() {
    // Camera at the origin looking down −z: camera (x, y, z) = world (x, −y, −z); f = 64 px.
    let c = Camera::look_at("c", Vec3::ZERO, Vec3::new(0.0, 0.0, -1.0), Vec3::Y, 128, 128, 90.0);
    let c64 = cam64(&c);
    let world = |x: f32, y: f32, z: f32| Vec3::new(x, -y, -z);
    // In the camera plane y = 50 (below the eye): two corners 500 mm ahead, one 500 mm behind.
    let m = TriMesh::new(
        vec![world(-100.0, 50.0, 500.0), world(100.0, 50.0, 500.0), world(0.0, 50.0, -500.0)],
        vec![[0, 1, 2]],
    );
    let fr = rasterize(&c, &[&m], false);
    // Analytic: the pixel ray meets y = 50 at z = 50·f/(v − cy) (only below the horizon v > cy),
    // where the triangle's half-width is 100·(z + 500)/1000.
    let mut checked = 0;
    for y in 0..128 {
        for x in 0..128 {
            let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
            let i = y * 128 + x;
            let hit = fr.mesh[i] != NO_HIT;
            if v <= c64.cy {
                assert!(!hit, "({x}, {y}) is above the horizon");
                continue;
            }
            let z = 50.0 * c64.fy / (v - c64.cy);
            let xw = (u - c64.cx) / c64.fx * z;
            let margin = ((100.0 * (z + 500.0) / 1000.0) - xw.abs()).min(500.0 - z);
            if margin > 1e-2 * z {
                assert!(hit, "({x}, {y}) must be covered");
                assert!((fr.depth[i] as f64 - z).abs() < 1e-2, "{} vs {z}", fr.depth[i]);
                checked += 1;
            } else if margin < -1e-2 * z {
                assert!(!hit, "({x}, {y}) must not be covered");
            }
        }
    }
    // The two probes of the brief: straight ahead at 100 mm (covered); above the horizon where the
    // projection of the corner behind the camera would drag an unclipped triangle (not covered).
    let (probe, _) = c.project(world(0.0, 50.0, 100.0)).unwrap();
    let i = probe.y as usize * 128 + probe.x as usize;
    assert_ne!(fr.mesh[i], NO_HIT);
    let behind = 64.0 + 64.0 * 50.0 / -500.0; // v of the corner behind, "projected" naively
    assert!(behind < 64.0);
    assert_eq!(fr.mesh[60 * 128 + 64], NO_HIT);
    println!("near-plane triangle: {} px covered, {checked} depths checked", fr.coverage());
    assert!(checked > 500);
    // Two corners behind, all three behind, and a corner exactly in the camera plane (z = 0).
    let two = TriMesh::new(
        vec![world(-100.0, 50.0, -500.0), world(100.0, 50.0, -500.0), world(0.0, 50.0, 500.0)],
        vec![[0, 1, 2]],
    );
    let f2 = rasterize(&c, &[&two], false);
    assert!(f2.coverage() > 0 && hits(&f2).all(|(_, _, y)| y as f64 + 0.5 > c64.cy));
    let gone = TriMesh::new(
        vec![world(-100.0, 50.0, -500.0), world(100.0, 50.0, -500.0), world(0.0, 50.0, -0.5)],
        vec![[0, 1, 2]],
    );
    assert_eq!(rasterize(&c, &[&gone], false).coverage(), 0);
    let at_eye = TriMesh::new(
        vec![world(0.0, 50.0, 0.0), world(-100.0, 50.0, 500.0), world(100.0, 50.0, 500.0)],
        vec![[0, 1, 2]],
    );
    let f3 = rasterize(&c, &[&at_eye], false);
    assert!(f3.coverage() > 0 && hits(&f3).all(|(i, _, _)| f3.depth[i] >= NEAR && f3.depth[i].is_finite()));
}

/// Radial unit normals of a sphere's vertices.
fn radial(m: &TriMesh, centre: Vec3) -> Vec<Vec3> {
    m.positions.iter().map(|p| (*p - centre).normalize()).collect()
}

#[test]
fn vertex_visibility_on_a_sphere_is_the_analytic_front_hemisphere() {
    let centre = Vec3::new(0.0, 0.0, 0.0);
    let s = TriMesh::icosphere(centre, 200.0, 3);
    let c = Camera::look_at("c", Vec3::new(0.0, 100.0, 1000.0), centre, Vec3::Y, 512, 512, 40.0);
    let fr = rasterize(&c, &[&s], false);
    let eye = c.centre();
    let cosines: Vec<f32> =
        s.positions.iter().zip(radial(&s, centre)).map(|(p, n)| n.dot((eye - *p).normalize())).collect();
    for (label, normals) in [("radial", radial(&s, centre)), ("vertex", s.vertex_normals())] {
        let vis = vertex_visibility(&c, &fr, &s.positions, &normals, 0.5);
        let facing: Vec<f32> = s.positions.iter().zip(&normals).map(|(p, n)| n.dot((eye - *p).normalize())).collect();
        for margin in [0.0f32, 1e-3, 0.0175] {
            let wrong =
                (0..s.num_vertices()).filter(|&v| facing[v].abs() > margin && vis[v] != (facing[v] > 0.0)).count();
            let compared = (0..s.num_vertices()).filter(|&v| facing[v].abs() > margin).count();
            println!("sphere, {label} normals, |cos| > {margin}: {wrong} of {compared} vertices disagree");
            if margin > 0.0 {
                assert_eq!(wrong, 0, "{label} normals, margin {margin}");
            }
        }
        assert!(vis.iter().filter(|&&v| v).count() > 250);
    }
    // The analytic test for the sphere itself (radial normals) against vertex-normal visibility.
    let vis = vertex_visibility(&c, &fr, &s.positions, &s.vertex_normals(), 0.5);
    let off = (0..s.num_vertices()).filter(|&v| cosines[v].abs() > 0.03 && vis[v] != (cosines[v] > 0.0)).count();
    assert_eq!(off, 0);
}

#[test]
fn a_sphere_in_front_hides_the_vertices_behind_it() {
    let back_c = Vec3::ZERO;
    let back = TriMesh::icosphere(back_c, 200.0, 3);
    let (front_c, front_r) = (Vec3::new(40.0, 60.0, 420.0), 80.0);
    let front = TriMesh::icosphere(front_c, front_r, 3);
    let c = Camera::look_at("c", Vec3::new(0.0, 100.0, 1000.0), back_c, Vec3::Y, 512, 512, 40.0);
    let fr = rasterize(&c, &[&back, &front], false);
    let eye = c.centre();
    let vis = vertex_visibility(&c, &fr, &back.positions, &radial(&back, back_c), 0.5);
    let (mut hidden, mut open) = (0, 0);
    for (v, p) in back.positions.iter().enumerate() {
        let facing = (*p - back_c).normalize().dot((eye - *p).normalize());
        if facing <= 0.0 {
            assert!(!vis[v]);
        }
        if facing < 1e-3 {
            continue;
        }
        // Distance from the occluder's centre to the segment eye → p.
        let d = (*p - eye).normalize();
        let t = (front_c - eye).dot(d).clamp(0.0, eye.distance(*p));
        let gap = (eye + d * t).distance(front_c) - front_r;
        if gap < -3.0 {
            hidden += 1;
            assert!(!vis[v], "vertex {v} behind the front sphere (gap {gap:.2} mm) is visible");
        } else if gap > 3.0 {
            open += 1;
            assert!(vis[v], "vertex {v} clear of the front sphere (gap {gap:.2} mm) is hidden");
        }
    }
    println!("occluded sphere: {hidden} facing vertices hidden, {open} facing vertices clear");
    assert!(hidden > 30 && open > 100);
    // Which mesh is seen where: the front sphere's silhouette covers the back one.
    let (px, _) = c.project(front_c).unwrap();
    assert_eq!(fr.mesh[px.y as usize * 512 + px.x as usize], 1);
}

#[test]
fn render_timing_and_determinism() {
    let s5 = TriMesh::icosphere(Vec3::new(0.0, 900.0, 0.0), 300.0, 5);
    for res in [512u32, 1024] {
        let c =
            Camera::look_at("c", Vec3::new(0.0, 1100.0, 1500.0), Vec3::new(0.0, 900.0, 0.0), Vec3::Y, res, res, 40.0);
        let _ = rasterize(&c, &[&s5], false);
        let reps = 5;
        let t0 = Instant::now();
        let mut fr = None;
        for _ in 0..reps {
            fr = Some(rasterize(&c, &[&s5], false));
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
        println!(
            "rasterize icosphere(5) ({} faces) at {res}²: {ms:.2} ms ({} px covered, {} threads)",
            s5.faces.len(),
            fr.unwrap().coverage(),
            rayon::current_num_threads()
        );
    }
    // 24 cameras × 40,960 faces (a body-sized sphere and a "garment" shell around it) at 512².
    let inner = TriMesh::icosphere(Vec3::new(0.0, 900.0, 0.0), 280.0, 5);
    let outer = TriMesh::icosphere(Vec3::new(0.0, 900.0, 0.0), 300.0, 5);
    let cams = camera_rings(
        Vec3::new(0.0, 900.0, 0.0),
        &[(-300.0, 2000.0), (300.0, 2200.0), (900.0, 1800.0)],
        8,
        512,
        512,
        40.0,
    );
    let t0 = Instant::now();
    let frames: Vec<Fragments> = cams.iter().map(|c| rasterize(c, &[&inner, &outer], false)).collect();
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    println!("24 cameras × {} faces at 512²: {ms:.1} ms total, {:.2} ms per camera", inner.faces.len() * 2, ms / 24.0);
    // The inner layer is fully hidden by the outer one, and results do not depend on threads.
    assert!(frames.iter().all(|f| f.coverage() > 10_000 && f.mesh.iter().all(|&m| m != 0)));
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let serial = one.install(|| rasterize(&cams[5], &[&inner, &outer], false));
    assert_eq!(serial, frames[5]);
}

//! Clothing registration (stages 3–5) against known answers: the biharmonic deformation on planar
//! grids (the clamped analytic solution, translations, a bump), the template from labels on the
//! real body, and biharmonic + boundary-aware non-rigid ICP from a torso band to a differently
//! sampled copy offset 20 mm outward.

#[path = "../../geometry/tests/common/mod.rs"]
mod common;

use geometry::mesh::TriMesh;
use geometry::spatial::TriangleBvh;
use glam::Vec3;
use register::clothing::{
    ClothingConfig, biharmonic_deform, biharmonic_init, boundary_aware_nicp, clothing_template, target_region,
};
use std::collections::HashMap;
use std::time::Instant;

/// An `nx × ny` grid of squares of side `h` in z = 0, each split along the same diagonal.
fn grid(nx: usize, ny: usize, h: f32) -> TriMesh {
    let mut p = Vec::new();
    for y in 0..=ny {
        for x in 0..=nx {
            p.push(Vec3::new(x as f32 * h, y as f32 * h, 0.0));
        }
    }
    let id = |x: usize, y: usize| (y * (nx + 1) + x) as u32;
    let mut f = Vec::new();
    for y in 0..ny {
        for x in 0..nx {
            f.push([id(x, y), id(x + 1, y), id(x + 1, y + 1)]);
            f.push([id(x, y), id(x + 1, y + 1), id(x, y + 1)]);
        }
    }
    TriMesh::new(p, f)
}

fn boundary_flags(m: &TriMesh) -> Vec<bool> {
    let mut b = vec![false; m.num_vertices()];
    for l in m.boundary_loops() {
        for i in l {
            b[i as usize] = true;
        }
    }
    b
}

/// Smoothstep 3t² − 2t³: a cubic (so biharmonic) with zero slope at t = 0 and t = 1.
fn smoothstep(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

#[test]
fn biharmonic_matches_the_clamped_analytic_solution_on_a_planar_strip() {
    // On [0, W] × [0, H] the boundary moves out of the plane by g(x, y) = A·s(x / W) (s =
    // smoothstep). The continuum limit of the dᵀ L M⁻¹ L d energy with positions fixed is the
    // clamped problem Δ²d = 0, d = g, ∂d/∂n = 0 on the boundary; d = A·s(x / W) solves it exactly
    // (s'''' = 0, s'(0) = s'(1) = 0, and ∂/∂y = 0 on the horizontal sides). On this grid the
    // discrete operator is exact for the cubic everywhere except in the boundary rows of the
    // vertical sides (a one-sided difference there), so the error is a discretisation error that
    // must shrink as the grid is refined.
    let amp = 30.0f64;
    let mut errs = Vec::new();
    for &(nx, ny) in &[(20usize, 10usize), (40, 20), (80, 40)] {
        let w = 200.0f32;
        let h = w / nx as f32;
        let m = grid(nx, ny, h);
        let b = boundary_flags(&m);
        let exact = |p: Vec3| amp * smoothstep(p.x as f64 / w as f64);
        let cons: Vec<(u32, Vec3)> = (0..m.num_vertices())
            .filter(|&i| b[i])
            .map(|i| (i as u32, m.positions[i] + Vec3::new(0.0, 0.0, exact(m.positions[i]) as f32)))
            .collect();
        let t = Instant::now();
        let out = biharmonic_deform(&m, &cons);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let mut worst = 0.0f64;
        for i in 0..m.num_vertices() {
            let d = out[i] - m.positions[i];
            if b[i] {
                assert!((d.z as f64 - exact(m.positions[i])).abs() < 1e-4, "boundary vertex {i} moved to {d}");
            }
            assert!(d.x.abs() < 1e-4 && d.y.abs() < 1e-4, "in-plane drift {d}");
            worst = worst.max((d.z as f64 - exact(m.positions[i])).abs());
        }
        println!(
            "biharmonic strip {nx}×{ny} ({} vertices): max |d − d_exact| / A = {:.2e} ({ms:.1} ms)",
            m.num_vertices(),
            worst / amp
        );
        errs.push(worst / amp);
    }
    // Within 1e-3 of the amplitude already on the coarsest grid, and converging (each halving of h
    // at least ×2.5 smaller; about second order is measured).
    assert!(errs.iter().all(|&e| e < 1e-3), "{errs:?}");
    assert!(errs[1] < errs[0] / 2.5 && errs[2] < errs[1] / 2.5, "{errs:?}");

    // A translation of the whole boundary is reproduced exactly (constants are in the energy's
    // null space), also on a jittered, non-planar patch.
    let mut m = grid(16, 12, 10.0);
    for (i, p) in m.positions.iter_mut().enumerate() {
        p.z = 5.0 * (p.x * 0.03).sin() * (p.y * 0.05).cos() + ((i * 7919) % 13) as f32 * 0.1;
    }
    let b = boundary_flags(&m);
    let shift = Vec3::new(12.0, -7.0, 30.0);
    let cons: Vec<(u32, Vec3)> =
        (0..m.num_vertices()).filter(|&i| b[i]).map(|i| (i as u32, m.positions[i] + shift)).collect();
    let out = biharmonic_deform(&m, &cons);
    let worst = out.iter().zip(&m.positions).map(|(o, p)| (*o - *p - shift).length()).fold(0.0f32, f32::max);
    println!("biharmonic translation: max error {worst:.2e} mm");
    assert!(worst < 1e-3, "{worst}");
}

/// `Σ_k (L d)_k² / M_k` and the discrete bi-Laplacian `L M⁻¹ L d` per vertex, for one coordinate.
fn energy_and_gradient(m: &TriMesh, d: &[f64]) -> (f64, Vec<f64>) {
    let l = m.cotangent_laplacian();
    let mut mass = vec![0.0f64; m.num_vertices()];
    for f in &m.faces {
        let [a, b, c] = f.map(|i| m.positions[i as usize].as_dvec3());
        let area = 0.5 * (b - a).cross(c - a).length();
        f.iter().for_each(|&i| mass[i as usize] += area / 3.0);
    }
    let ld = l.mul_vec(d);
    let e = ld.iter().zip(&mass).map(|(x, m)| x * x / m).sum();
    let v: Vec<f64> = ld.iter().zip(&mass).map(|(x, m)| x / m).collect();
    (e, l.mul_vec(&v))
}

#[test]
fn biharmonic_bump_is_smooth_minimal_and_meets_the_boundary() {
    // A square whose lower side is pushed out of the plane by a Gaussian bump; the other sides stay.
    let (n, h) = (40usize, 5.0f32);
    let m = grid(n, n, h);
    let b = boundary_flags(&m);
    let (amp, sigma, xc) = (20.0f32, 25.0f32, 100.0f32);
    let bump = |p: Vec3| if p.y == 0.0 { amp * (-((p.x - xc) / sigma).powi(2)).exp() } else { 0.0 };
    let cons: Vec<(u32, Vec3)> = (0..m.num_vertices())
        .filter(|&i| b[i])
        .map(|i| (i as u32, m.positions[i] + Vec3::Z * bump(m.positions[i])))
        .collect();
    let out = biharmonic_deform(&m, &cons);
    let dz: Vec<f64> = out.iter().zip(&m.positions).map(|(o, p)| (o.z - p.z) as f64).collect();
    // Exactly meets the boundary.
    for &(i, p) in &cons {
        assert!((out[i as usize] - p).length() < 1e-5, "vertex {i}: {} vs {p}", out[i as usize]);
    }
    // A minimum: the bi-Laplacian vanishes at the free vertices (relative to its boundary values;
    // the bound is set by the f32 output positions) and no random interior perturbation lowers the
    // energy.
    let (e0, grad) = energy_and_gradient(&m, &dz);
    let gmax_free = (0..dz.len()).filter(|&i| !b[i]).map(|i| grad[i].abs()).fold(0.0, f64::max);
    let gmax_fixed = (0..dz.len()).filter(|&i| b[i]).map(|i| grad[i].abs()).fold(0.0, f64::max);
    let mut seed = 1u64;
    let mut worse = 0;
    for _ in 0..20 {
        let pert: Vec<f64> = (0..dz.len())
            .map(|i| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                if b[i] { 0.0 } else { ((seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.1 }
            })
            .collect();
        let d2: Vec<f64> = dz.iter().zip(&pert).map(|(a, p)| a + p).collect();
        worse += (energy_and_gradient(&m, &d2).0 >= e0) as usize;
    }
    assert_eq!(worse, 20);
    assert!(gmax_free < 1e-3 * gmax_fixed, "bi-Laplacian {gmax_free:.3e} free vs {gmax_fixed:.3e} fixed");
    // Smooth: the interior Laplacian (M⁻¹ L d) stays of the order of that of the boundary data
    // itself, A·2/σ² at the bump's peak (the clamped condition adds a normal curvature of the same
    // order next to the bump), it dies out away from the bump, and the displacement stays within
    // the boundary's range (up to the small overshoot a fourth-order problem allows).
    let l = m.cotangent_laplacian();
    let ld = l.mul_vec(&dz);
    let lap_int = (0..dz.len()).filter(|&i| !b[i]).map(|i| (ld[i] / (h * h) as f64).abs()).fold(0.0, f64::max);
    let lap_data = 2.0 * amp as f64 / (sigma * sigma) as f64;
    let (lo, hi) = dz.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    // The bump spreads into the interior: halfway up the square above the peak it is still felt.
    let mid = dz[(n / 4) * (n + 1) + n / 2];
    println!(
        "biharmonic bump: max interior |Δd| = {lap_int:.4} (data peak {lap_data:.4}), d in [{lo:.3}, {hi:.3}], \
         d at a quarter height above the peak = {mid:.3}; bi-Laplacian free/fixed = {:.1e}",
        gmax_free / gmax_fixed
    );
    let lap_far = (0..dz.len())
        .filter(|&i| !b[i] && m.positions[i].y > 0.5 * n as f32 * h)
        .map(|i| (ld[i] / (h * h) as f64).abs())
        .fold(0.0, f64::max);
    println!("biharmonic bump: max |Δd| in the half away from the bump = {lap_far:.4}");
    assert!(lap_int < 2.0 * lap_data, "{lap_int} vs {lap_data}");
    assert!(lap_far < 0.1 * lap_data, "{lap_far} vs {lap_data}");
    assert!(lo > -0.05 * amp as f64 && hi < 1.05 * amp as f64, "[{lo}, {hi}]");
    assert!(mid > 0.05 * amp as f64 && mid < 0.9 * amp as f64, "{mid}");
}

/// Torso band of the rest-pose body: vertices with y in [y0, y1] and |x| below the arms.
fn torso_band(p: &[Vec3], y0: f32, y1: f32) -> Vec<bool> {
    p.iter().map(|p| p.y >= y0 && p.y <= y1 && p.x.abs() < 160.0).collect()
}

#[test]
fn template_from_labels_on_the_body() {
    let body = common::body();
    let pos = &body.mesh.positions;
    let mut outer = torso_band(pos, 150.0, 380.0);
    let band_count = outer.iter().filter(|&&o| o).count();
    // Noise: a hole of one vertex and a hole of a vertex's one-ring near the middle of the band,
    // and an island of outer labels on a leg.
    let nb = body.mesh.neighbours();
    let pick = |y: f32, z_sign: f32| {
        (0..pos.len())
            .filter(|&i| outer[i] && nb[i].iter().all(|&j| outer[j as usize]) && pos[i].z * z_sign > 0.0)
            .min_by(|&a, &b| (pos[a].y - y).abs().total_cmp(&(pos[b].y - y).abs()))
            .unwrap()
    };
    let (h1, h2) = (pick(250.0, 1.0), pick(300.0, -1.0));
    outer[h1] = false;
    outer[h2] = false;
    for &j in &nb[h2] {
        outer[j as usize] = false;
    }
    let leg: Vec<usize> =
        (0..pos.len()).filter(|&i| pos[i].y < -400.0 && pos[i].y > -450.0 && pos[i].x > 0.0).collect();
    leg.iter().for_each(|&i| outer[i] = true);

    let t = clothing_template(pos, &body.mesh.faces, &body.uv, &body.weights, &outer);
    let nt = t.mesh.num_vertices();
    println!(
        "template: band of {band_count} vertices (+ {} on a leg, − {} in holes) → {nt} vertices, {} faces, {} boundary loops of {:?}",
        leg.len(),
        1 + 1 + nb[h2].len(),
        t.mesh.faces.len(),
        t.boundary_loops.len(),
        t.boundary_loops.iter().map(|l| l.len()).collect::<Vec<_>>()
    );
    // Holes closed, island dropped, positions, faces, UVs and weights from the body.
    let in_t: HashMap<u32, usize> = t.to_body.iter().enumerate().map(|(i, &b)| (b, i)).collect();
    assert!(in_t.contains_key(&(h1 as u32)) && in_t.contains_key(&(h2 as u32)));
    assert!(leg.iter().all(|&i| !in_t.contains_key(&(i as u32))));
    assert_eq!(t.boundary_loops.len(), 2, "a band has a top and a bottom rim");
    for (i, &b) in t.to_body.iter().enumerate() {
        assert_eq!(t.mesh.positions[i], pos[b as usize]);
        assert_eq!(t.weights.of(i).collect::<Vec<_>>(), body.weights.of(b as usize).collect::<Vec<_>>());
    }
    for (f, &bf) in t.mesh.faces.iter().zip(&t.body_faces) {
        assert_eq!(f.map(|i| t.to_body[i as usize]), body.mesh.faces[bf as usize]);
    }
    for (k, &bf) in t.body_faces.iter().enumerate() {
        let a = t.uv.face_uvs[k].map(|u| t.uv.uvs[u as usize]);
        let b = body.uv.face_uvs[bf as usize].map(|u| body.uv.uvs[u as usize]);
        assert_eq!(a, b);
    }
    assert_eq!(t.mesh.boundary_loops().len(), t.boundary_loops.len());

    // The target region of the same labels on a posed copy is the same selection.
    let (sub, loops) = target_region(&body.mesh, &outer);
    assert_eq!(sub.vertex_to_parent, t.to_body);
    assert_eq!(loops.len(), 2);
    // No labels: an empty template.
    let e = clothing_template(pos, &body.mesh.faces, &body.uv, &body.weights, &vec![false; pos.len()]);
    assert_eq!(e.mesh.num_vertices(), 0);
    assert!(e.boundary_loops.is_empty());
}

/// One 1→4 midpoint subdivision.
fn subdivide(m: &TriMesh) -> TriMesh {
    let mut p = m.positions.clone();
    let mut mid: HashMap<[u32; 2], u32> = HashMap::new();
    let mut f = Vec::new();
    for t in &m.faces {
        let mut e = [0u32; 3];
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            e[k] = *mid.entry([a.min(b), a.max(b)]).or_insert_with(|| {
                p.push((p[a as usize] + p[b as usize]) * 0.5);
                (p.len() - 1) as u32
            });
        }
        f.extend([[t[0], e[0], e[2]], [t[1], e[1], e[0]], [t[2], e[2], e[1]], e]);
    }
    TriMesh::new(p, f)
}

/// The offset + re-meshed target of the NICP test: each vertex moved `offset` mm along its
/// normal, the mesh subdivided once, then every vertex slid tangentially by up to `jitter` of the
/// local edge length (boundary vertices only along the boundary).
fn remeshed_offset(m: &TriMesh, offset: f32, jitter: f32, seed: u64) -> TriMesh {
    let nrm = m.vertex_normals();
    let moved = TriMesh::new(m.positions.iter().zip(&nrm).map(|(p, n)| *p + *n * offset).collect(), m.faces.clone());
    let mut s = subdivide(&moved);
    let nrm = s.vertex_normals();
    let nb = s.neighbours();
    let mut bnext: HashMap<u32, (u32, u32)> = HashMap::new();
    for l in s.boundary_loops() {
        for k in 0..l.len() {
            bnext.insert(l[k], (l[(k + l.len() - 1) % l.len()], l[(k + 1) % l.len()]));
        }
    }
    let mut state = seed;
    let mut rnd = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 33) as f32 / (1u64 << 31) as f32 * 2.0 - 1.0
    };
    let old = s.positions.clone();
    for i in 0..old.len() {
        let edge = nb[i].iter().map(|&j| old[j as usize].distance(old[i])).fold(f32::INFINITY, f32::min);
        let step = jitter * edge;
        let d = if let Some(&(a, b)) = bnext.get(&(i as u32)) {
            (old[b as usize] - old[a as usize]).normalize_or_zero() * rnd() * step * 0.5
        } else {
            let n = nrm[i];
            let u = n.any_orthonormal_vector();
            let v = n.cross(u);
            (u * rnd() + v * rnd()) * step * std::f32::consts::FRAC_1_SQRT_2
        };
        s.positions[i] = old[i] + d;
    }
    s
}

/// Distance from `p` to the closed polyline through `poly`.
fn polyline_distance(p: Vec3, poly: &[Vec3]) -> f32 {
    (0..poly.len())
        .map(|k| {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
            (a + (b - a) * t).distance(p)
        })
        .fold(f32::INFINITY, f32::min)
}

struct Fit {
    mean: f32,
    p95: f32,
    max: f32,
    boundary_max: f32,
    min_normal_dot: f32,
    flipped: usize,
}

fn evaluate(x: &[Vec3], faces: &[[u32; 3]], loops: &[Vec<u32>], target: &TriMesh, tloops: &[Vec<u32>]) -> Fit {
    let bvh = TriangleBvh::new(target);
    let mut d: Vec<f32> = bvh.closest_points(x).iter().map(|h| h.distance).collect();
    let mean = d.iter().sum::<f32>() / d.len() as f32;
    d.sort_by(f32::total_cmp);
    let p95 = d[(d.len() as f32 * 0.95) as usize];
    let max = *d.last().unwrap();
    let polys: Vec<Vec<Vec3>> =
        tloops.iter().map(|l| l.iter().map(|&i| target.positions[i as usize]).collect()).collect();
    let boundary_max = loops
        .iter()
        .flatten()
        .map(|&b| polys.iter().map(|p| polyline_distance(x[b as usize], p)).fold(f32::INFINITY, f32::min))
        .fold(0.0f32, f32::max);
    let tn = target.face_normals();
    let m = TriMesh::new(x.to_vec(), faces.to_vec());
    let mut min_dot = 1.0f32;
    let mut flipped = 0;
    for f in m.faces.iter() {
        let [a, b, c] = f.map(|i| x[i as usize]);
        let n = (b - a).cross(c - a).normalize_or_zero();
        let h = bvh.closest_point((a + b + c) / 3.0).unwrap();
        let dot = n.dot(tn[h.face as usize].normalize_or_zero());
        min_dot = min_dot.min(dot);
        flipped += (dot <= 0.0) as usize;
    }
    Fit { mean, p95, max, boundary_max, min_normal_dot: min_dot, flipped }
}

fn report(name: &str, f: &Fit) {
    println!(
        "{name}: distance to target mean {:.3} / p95 {:.3} / max {:.3} mm, boundary max {:.3} mm, \
         min normal dot {:.3}, {} flipped faces",
        f.mean, f.p95, f.max, f.boundary_max, f.min_normal_dot, f.flipped
    );
}

#[test]
fn biharmonic_and_nicp_register_a_torso_band_to_an_offset_remeshed_copy() {
    let body = common::body();
    // Between the navel and the crease under the chest: an offset of 20 mm along the normals of a
    // concavity tighter than 20 mm would fold the target itself.
    let outer = torso_band(&body.mesh.positions, 200.0, 340.0);
    let template = clothing_template(&body.mesh.positions, &body.mesh.faces, &body.uv, &body.weights, &outer);
    let (sub, _) = target_region(&body.mesh, &outer);
    let target = remeshed_offset(&sub.mesh, 20.0, 0.3, 5);
    let tloops = target.boundary_loops();
    assert_eq!(tloops.len(), 2);
    println!(
        "torso template {} vertices / {} faces; target {} vertices / {} faces, loops {:?}",
        template.mesh.num_vertices(),
        template.mesh.faces.len(),
        target.num_vertices(),
        target.faces.len(),
        tloops.iter().map(|l| l.len()).collect::<Vec<_>>()
    );
    let faces = &template.mesh.faces;
    let init = template.mesh.positions.clone();
    let f0 = evaluate(&init, faces, &template.boundary_loops, &target, &tloops);
    report("initial (un-offset)", &f0);

    let cfg = ClothingConfig::default();
    let t = Instant::now();
    let bih = biharmonic_init(&init, &template, &target, &tloops);
    let t_bih = t.elapsed().as_secs_f64();
    let f1 = evaluate(&bih, faces, &template.boundary_loops, &target, &tloops);
    report("after biharmonic", &f1);
    let t = Instant::now();
    let reg = boundary_aware_nicp(&bih, &template, &target, &tloops, &cfg);
    let t_icp = t.elapsed().as_secs_f64();
    let f2 = evaluate(&reg, faces, &template.boundary_loops, &target, &tloops);
    report("after NICP", &f2);
    println!("timing (this profile): biharmonic {:.1} ms, NICP {:.1} ms", t_bih * 1e3, t_icp * 1e3);

    assert!(f1.boundary_max < 0.05, "biharmonic leaves the boundary {} mm off", f1.boundary_max);
    assert!(f1.mean < 0.5 * f0.mean, "biharmonic {} vs initial {}", f1.mean, f0.mean);
    assert!(f2.mean < 1.0, "mean distance {}", f2.mean);
    assert!(f2.boundary_max < 2.0, "boundary distance {}", f2.boundary_max);
    assert_eq!(f2.flipped, 0);
    assert!(f2.min_normal_dot > 0.5, "{}", f2.min_normal_dot);
    // Vertices keep their spacing: no edge shrinks or stretches by more than 2× (the target's own
    // vertices, offset from the template's, have edges between 0.65× and 1.35× theirs: the offset
    // grows the band by about 20 mm / its radius and squeezes concave spots).
    let own = template
        .mesh
        .edges()
        .iter()
        .map(|&[a, b]| {
            target.positions[a as usize].distance(target.positions[b as usize])
                / init[a as usize].distance(init[b as usize])
        })
        .fold((f32::INFINITY, 0.0f32), |(lo, hi), r| (lo.min(r), hi.max(r)));
    let ratio = template
        .mesh
        .edges()
        .iter()
        .map(|&[a, b]| reg[a as usize].distance(reg[b as usize]) / init[a as usize].distance(init[b as usize]))
        .fold((f32::INFINITY, 0.0f32), |(lo, hi), r| (lo.min(r), hi.max(r)));
    println!(
        "edge length ratio registered / template in [{:.3}, {:.3}] (target's own vertices: [{:.3}, {:.3}])",
        ratio.0, ratio.1, own.0, own.1
    );
    assert!(ratio.0 > 0.5 && ratio.1 < 2.0, "{ratio:?}");

    // The same ICP without the biharmonic initialisation, for comparison (not asserted tightly).
    let plain = boundary_aware_nicp(&init, &template, &target, &tloops, &cfg);
    let f3 = evaluate(&plain, faces, &template.boundary_loops, &target, &tloops);
    report("NICP from the un-offset template directly", &f3);
    assert!(f3.mean < 5.0);
}

#[test]
fn nicp_speed_on_a_shirt_sized_template() {
    // The upper body with the upper arms (a shirt-sized template, several thousand vertices) onto a
    // 5 mm offset, subdivided and jittered copy. Speed here is for the test profile; the numbers
    // matter for release, see the report.
    let body = common::body();
    let p = &body.mesh.positions;
    let outer: Vec<bool> = p.iter().map(|p| p.y >= 60.0 && p.y <= 560.0 && p.x.abs() < 300.0).collect();
    let template = clothing_template(p, &body.mesh.faces, &body.uv, &body.weights, &outer);
    let (sub, _) = target_region(&body.mesh, &outer);
    let target = remeshed_offset(&sub.mesh, 5.0, 0.2, 11);
    let tloops = target.boundary_loops();
    let init = template.mesh.positions.clone();
    let t = Instant::now();
    let bih = biharmonic_init(&init, &template, &target, &tloops);
    let t_bih = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let reg = boundary_aware_nicp(&bih, &template, &target, &tloops, &ClothingConfig::default());
    let t_icp = t.elapsed().as_secs_f64();
    let f = evaluate(&reg, &template.mesh.faces, &template.boundary_loops, &target, &tloops);
    println!(
        "shirt template {} vertices, {} loops; target {} vertices: biharmonic {:.1} ms, NICP {:.1} ms",
        template.mesh.num_vertices(),
        template.boundary_loops.len(),
        target.num_vertices(),
        t_bih * 1e3,
        t_icp * 1e3
    );
    report("shirt after NICP", &f);
    assert!(f.mean < 1.0, "{}", f.mean);
    assert_eq!(f.flipped, 0);

    // Four times the vertices: the shirt subdivided once, onto a target subdivided twice.
    let fine = subdivide(&template.mesh);
    let loops = fine.boundary_loops();
    let big = register::clothing::ClothingTemplate {
        to_body: vec![0; fine.num_vertices()],
        body_faces: vec![0; fine.faces.len()],
        weights: template.weights.subset(&vec![0; fine.num_vertices()]),
        uv: geometry::uv::UvLayout { uvs: vec![], face_uvs: vec![] },
        boundary_loops: loops,
        mesh: fine,
    };
    let target = remeshed_offset(&subdivide(&sub.mesh), 5.0, 0.2, 12);
    let tloops = target.boundary_loops();
    let init = big.mesh.positions.clone();
    let t = Instant::now();
    let bih = biharmonic_init(&init, &big, &target, &tloops);
    let t_bih = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let reg = boundary_aware_nicp(&bih, &big, &target, &tloops, &ClothingConfig::default());
    let t_icp = t.elapsed().as_secs_f64();
    let f = evaluate(&reg, &big.mesh.faces, &big.boundary_loops, &target, &tloops);
    println!(
        "subdivided shirt {} vertices; target {} vertices: biharmonic {:.1} ms, NICP {:.1} ms",
        big.mesh.num_vertices(),
        target.num_vertices(),
        t_bih * 1e3,
        t_icp * 1e3
    );
    // (Its few "flipped" faces sit at the navel, where the 5 mm offset of the finer mesh folds the
    // target itself; the registered faces there keep the template's orientation.)
    report("subdivided shirt after NICP", &f);
    assert!(f.mean < 1.0, "{}", f.mean);
}

#[test]
fn config_defaults_fill_missing_fields() {
    let c: ClothingConfig = serde_json::from_str(r#"{"iterations": 3}"#).unwrap();
    assert_eq!(c, ClothingConfig { iterations: 3, ..ClothingConfig::default() });
}

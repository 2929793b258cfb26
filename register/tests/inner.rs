//! Inner-layer shape estimation (seed §1.4, Eq. 1–8) on cases with known answers: a sphere under
//! an offset sphere against the analytic equilibrium of the weights, the Laplacian term against a
//! direct solve, and the real MakeHuman body posed by CMU 01_01 under a 22 mm "garment".

#[path = "../../geometry/tests/common/mod.rs"]
mod common;

use common::{asset, body, bvh};
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::lbs::pose_vertices;
use geometry::mesh::TriMesh;
use geometry::retarget::{JointMap, Retarget};
use geometry::skeleton::Pose;
use geometry::spatial::TriangleBvh;
use register::inner::{
    FrameSolver, InnerConfig, LaplacianTarget, LinearSolver, fuse_rest_surfaces, inner_template, keep_clear,
    penetrating_vertices,
};
use std::time::Instant;

const R: f32 = 100.0;

fn sphere() -> TriMesh {
    TriMesh::icosphere(Vec3::ZERO, R, 4)
}

fn radius(p: Vec3) -> f32 {
    p.length()
}

fn mean(v: impl Iterator<Item = f32>) -> f32 {
    let (s, n) = v.fold((0.0f64, 0usize), |(s, n), x| (s + x as f64, n + 1));
    (s / n.max(1) as f64) as f32
}

fn p95(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() as f32 * 0.95) as usize).min(v.len() - 1)]
}

/// Max over clothing vertices of how far they are inside `mesh` (E_out's violation, mm).
fn max_inside(mesh: &TriMesh, points: &[Vec3], labels: &[bool]) -> f32 {
    let bvh = TriangleBvh::new(mesh);
    points.iter().zip(labels).filter(|(_, l)| **l).map(|(p, _)| -bvh.signed_distance(*p).unwrap().0).fold(0.0, f32::max)
}

#[test]
fn fusion_is_the_per_vertex_mean_and_labels_the_majority() {
    let s = vec![
        vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 2.0, 3.0)],
        vec![Vec3::new(3.0, 0.0, 0.0), Vec3::new(1.0, 2.0, 3.0)],
        vec![Vec3::new(0.0, 6.0, 0.0), Vec3::new(4.0, 2.0, 3.0)],
        vec![Vec3::new(1.0, 2.0, 8.0), Vec3::new(2.0, 2.0, 3.0)],
    ];
    // Vertex 0: clothing in 3 of 4 frames; vertex 1: a 2–2 tie, which counts as clothing.
    let l = vec![vec![true, false], vec![true, true], vec![false, true], vec![true, false]];
    let (f, lab) = fuse_rest_surfaces(&s, &l);
    assert!((f[0] - Vec3::new(1.0, 2.0, 2.0)).length() < 1e-6, "{}", f[0]);
    assert!((f[1] - Vec3::new(2.0, 2.0, 3.0)).length() < 1e-6, "{}", f[1]);
    assert_eq!(lab, vec![true, true]);
    let (_, lab) = fuse_rest_surfaces(&s[..3], &[vec![false, true], vec![true, false], vec![false, false]]);
    assert_eq!(lab, vec![false, false]);
}

#[test]
#[should_panic(expected = "inner_template: 3 labels for 642 vertices")]
fn mismatched_labels_are_a_clear_error() {
    let s = TriMesh::icosphere(Vec3::ZERO, R, 3);
    let _ = inner_template(&s, &s.positions, &[true, false, true], &InnerConfig::default());
}

#[test]
fn config_round_trips_through_json_with_paper_defaults() {
    let cfg = InnerConfig::default();
    assert_eq!(
        (cfg.template.out, cfg.template.fit, cfg.template.vis, cfg.template.cpl, cfg.template.lpl),
        (1.0, 0.03, 1.0, 500.0, 10000.0)
    );
    assert_eq!((cfg.frame.out, cfg.frame.vis, cfg.frame.cpl, cfg.epsilon_mm), (1.0, 1.0, 500.0, 10.0));
    let json = serde_json::to_string(&cfg).unwrap();
    assert_eq!(serde_json::from_str::<InnerConfig>(&json).unwrap(), cfg);
    // Missing fields take the defaults.
    let partial: InnerConfig = serde_json::from_str(r#"{"enforce_out": true, "frame": {"cpl": 100.0}}"#).unwrap();
    assert!(
        partial.enforce_out && partial.frame.cpl == 100.0 && partial.frame.out == 1.0 && partial.epsilon_mm == 10.0
    );
    assert_eq!(partial.laplacian, LaplacianTarget::Offset);
}

/// The sphere r = 100 and a "fused" surface with its top half (y > 0, clothing) at `r_top`.
#[test]
fn keep_clear_moves_only_the_movable_clothing_vertices_out_to_the_clearance() {
    // Points 3 mm and 12 mm outside, and 4 mm inside, a sphere of radius R (an icosphere).
    let s = sphere();
    let dirs: Vec<Vec3> = (0..60)
        .map(|k| {
            let (a, b) = (k as f32 * 0.7, k as f32 * 0.37 + 0.2);
            Vec3::new(a.cos() * b.sin(), b.cos(), a.sin() * b.sin()).normalize()
        })
        .collect();
    let radii = [R + 3.0, R + 12.0, R - 4.0];
    let mut points: Vec<Vec3> = dirs.iter().enumerate().map(|(k, d)| *d * radii[k % 3]).collect();
    let movable: Vec<bool> = (0..points.len()).map(|k| k % 2 == 0).collect();
    let before = points.clone();
    let (eps, margin) = (10.0, 0.5);
    let moved = keep_clear(&s, &mut points, &movable, eps, margin);
    let bvh = TriangleBvh::new(&s);
    // Facets lie inside the sphere by less than R (1 − cos θ), θ the icosahedron's edge angle
    // (63.4°) over the 16 segments of 4 subdivisions.
    let sag = R * (1.0 - (63.4f32.to_radians() / 16.0).cos());
    let mut expected_moved = 0;
    for k in 0..points.len() {
        let d = bvh.signed_distance(points[k]).unwrap().0;
        let was = bvh.signed_distance(before[k]).unwrap().0;
        if !movable[k] || was >= eps {
            assert_eq!(points[k], before[k], "point {k} must not move");
        } else {
            expected_moved += 1;
            // Out to ε + margin from the surface, along the outward direction (radially here).
            assert!((d - (eps + margin)).abs() < 1e-3, "point {k}: {d} mm from the surface");
            assert!(points[k].normalize().dot(dirs[k]) > 1.0 - 1e-3, "point {k} left its direction");
            assert!(
                (radius(points[k]) - (R + eps + margin)).abs() < sag + 1e-3,
                "point {k} at radius {}",
                radius(points[k])
            );
        }
    }
    assert_eq!(moved, expected_moved);
    assert_eq!(expected_moved, 20, "the movable points 3 mm outside and 4 mm inside");
}

#[test]
fn keep_clear_lifts_a_pinched_vertex_to_the_nearest_clear_point() {
    // Two spheres of radius 50 mm, centres 112 mm apart on x: 12 mm between them, less than
    // 2ε. No point between them keeps ε = 10 from both; the nearest points keeping ε + margin
    // lie on the circle x = 0, |(y, z)| = √(60.5² − 56²) = 22.9 mm around the start.
    let a = TriMesh::icosphere(Vec3::new(-56.0, 0.0, 0.0), 50.0, 4);
    let b = TriMesh::icosphere(Vec3::new(56.0, 0.0, 0.0), 50.0, 4);
    let offset = a.num_vertices() as u32;
    let mut positions = a.positions.clone();
    positions.extend(&b.positions);
    let mut faces = a.faces.clone();
    faces.extend(b.faces.iter().map(|f| f.map(|k| k + offset)));
    let pinch = TriMesh::new(positions, faces);
    let mut p = [Vec3::ZERO];
    assert_eq!(keep_clear(&pinch, &mut p, &[true], 10.0, 0.5), 1);
    let d = TriangleBvh::new(&pinch).signed_distance(p[0]).unwrap().0;
    let moved = p[0].length();
    println!("pinched vertex moved {moved:.2} mm, now {d:.2} mm from the surface");
    assert!(d >= 10.5 - 1e-3, "{d} mm from the surface");
    // The search steps 2 mm rings: within one ring of the analytic nearest distance (less the
    // facets' sag, ≤ 0.24 mm).
    let nearest = (60.5f32 * 60.5 - 56.0 * 56.0).sqrt();
    assert!(moved >= nearest - 0.8 && moved <= nearest + 2.1, "moved {moved} mm, nearest clear {nearest} mm");
}

fn offset_sphere(r_top: f32) -> (TriMesh, Vec<Vec3>, Vec<bool>) {
    let s = sphere();
    let labels: Vec<bool> = s.positions.iter().map(|p| p.y > 0.0).collect();
    let fused = s.positions.iter().zip(&labels).map(|(p, &c)| if c { *p * (r_top / R) } else { *p }).collect();
    (s, fused, labels)
}

#[test]
fn sphere_template_stays_under_the_offset_sphere_at_the_analytic_equilibrium() {
    let (s, fused, labels) = offset_sphere(120.0);
    let gap = 20.0f64;
    // Far from the equator (y > R/2) the closest point of a fused vertex is its own template
    // vertex and the Laplacian of a uniform radial shift vanishes, so each vertex balances
    // w_fit (g − δ)² against w_cpl δ²: δ = w_fit g / (w_fit + w_cpl).
    let mut runs = vec![("paper weights", InnerConfig::default())];
    let mut weak = InnerConfig::default();
    weak.template.cpl = weak.template.fit;
    weak.template.lpl = 0.0;
    runs.push(("cpl = fit, lpl = 0", weak));
    for (name, cfg) in runs {
        let t0 = Instant::now();
        let (x, rep) = inner_template(&s, &fused, &labels, &cfg);
        let secs = t0.elapsed().as_secs_f32();
        let (wf, wc) = (cfg.template.fit as f64, cfg.template.cpl as f64);
        let expected = (wf * gap / (wf + wc)) as f32;
        let top = mean(s.positions.iter().zip(&x).filter(|(p, _)| p.y > 0.5 * R).map(|(_, q)| radius(*q) - R));
        let top_spread = s
            .positions
            .iter()
            .zip(&x)
            .filter(|(p, _)| p.y > 0.5 * R)
            .map(|(_, q)| (radius(*q) - R - top).abs())
            .fold(0.0, f32::max);
        let bottom = s
            .positions
            .iter()
            .zip(&x)
            .filter(|(p, _)| p.y <= 0.0)
            .map(|(_, q)| (radius(*q) - R).abs())
            .fold(0.0, f32::max);
        let inside = max_inside(&TriMesh::new(x.clone(), s.faces.clone()), &fused, &labels);
        println!(
            "[{name}] top shift {top:.5} mm (analytic {expected:.5}, spread {top_spread:.5}), bottom max |r − 100| {bottom:.5} mm, \
             max E_out violation {inside:.5} mm, {} iterations, {secs:.2} s",
            rep.iterations
        );
        assert!((top - expected).abs() < 0.02 * expected + 2e-4, "top shift {top} vs analytic {expected}");
        assert!(bottom < 1.0, "bottom moved {bottom} mm");
        assert!(inside <= 1e-3, "clothing vertex {inside} mm inside the template");
        assert!(rep.converged);
    }
}

#[test]
fn sphere_template_with_clothing_inside_the_whole_body_template_shows_what_w_out_can_do() {
    // The whole-body template is too fat under the clothing: the fused top half lies at r = 95.
    let (s, fused, labels) = offset_sphere(95.0);
    let g = 5.0f64;
    let cfg = InnerConfig::default();
    let (x, rep) = inner_template(&s, &fused, &labels, &cfg);
    let w = cfg.template;
    let expected = ((w.out + w.fit) as f64 * g / ((w.out + w.fit + w.cpl) as f64)) as f32;
    let top = mean(s.positions.iter().zip(&x).filter(|(p, _)| p.y > 0.5 * R).map(|(_, q)| R - radius(*q)));
    let inside = max_inside(&TriMesh::new(x, s.faces.clone()), &fused, &labels);
    println!(
        "[paper weights] inward shift {top:.5} mm (analytic (w_out + w_fit) g / (w_out + w_fit + w_cpl) = {expected:.5}), \
         max E_out violation {inside:.3} mm, report {:.3} mm",
        rep.max_violation_mm
    );
    // Against the inscribed polyhedron the closest points are on faces, so the shift is the
    // analytic one to within the chord error (a few %).
    assert!((top - expected).abs() < 0.1 * expected, "inward shift {top} vs {expected}");
    assert!(inside > 4.9, "the paper's weights cannot enforce E_out against w_cpl = 500");
    // With E_out enforced by penalty continuation, the violation goes to the tolerance.
    let cfg = InnerConfig { enforce_out: true, ..InnerConfig::default() };
    let (x, rep) = inner_template(&s, &fused, &labels, &cfg);
    let top = mean(s.positions.iter().zip(&x).filter(|(p, _)| p.y > 0.5 * R).map(|(_, q)| radius(*q)));
    let bottom = s
        .positions
        .iter()
        .zip(&x)
        .filter(|(p, _)| p.y < -0.3 * R)
        .map(|(_, q)| (radius(*q) - R).abs())
        .fold(0.0, f32::max);
    let inside = max_inside(&TriMesh::new(x, s.faces.clone()), &fused, &labels);
    println!(
        "[enforce_out] top radius {top:.3} mm, bottom (y < −30) max |r − 100| {bottom:.3} mm, max E_out violation {inside:.4} mm, \
         w_out {:.0}, {} iterations",
        rep.out_weight, rep.iterations
    );
    assert!(inside < 2.0 * cfg.out_tolerance_mm, "violation {inside} mm");
    assert!(top < 95.0 + 0.05 && top > 94.0, "top radius {top}");
    assert!(bottom < 1.0, "bottom moved {bottom} mm");
}

/// Solves `(w_cpl I + w_lpl LᵀL) x = w_cpl v` per coordinate by conjugate gradients.
fn direct_shape_solve(mesh: &TriMesh, v: &[Vec3], w_cpl: f64, w_lpl: f64) -> Vec<Vec3> {
    let l = mesh.uniform_laplacian();
    // Lᵀ y by scattering the rows.
    let lt = |y: &[f64]| {
        let mut out = vec![0.0; y.len()];
        for (r, yr) in y.iter().enumerate() {
            for (c, val) in l.row(r) {
                out[c] += val * yr;
            }
        }
        out
    };
    let apply = |x: &[f64]| -> Vec<f64> {
        let ltl = lt(&l.mul_vec(x));
        x.iter().zip(ltl).map(|(a, b)| w_cpl * a + w_lpl * b).collect()
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut out = vec![Vec3::ZERO; v.len()];
    for c in 0..3 {
        let b: Vec<f64> = v.iter().map(|p| w_cpl * p[c] as f64).collect();
        let mut x: Vec<f64> = v.iter().map(|p| p[c] as f64).collect();
        let ax = apply(&x);
        let mut r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
        let mut p = r.clone();
        let mut rr = dot(&r, &r);
        for _ in 0..5000 {
            if rr.sqrt() < 1e-9 * dot(&b, &b).sqrt() {
                break;
            }
            let ap = apply(&p);
            let alpha = rr / dot(&p, &ap);
            x.iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
            r.iter_mut().zip(&ap).for_each(|(r, a)| *r -= alpha * a);
            let rr2 = dot(&r, &r);
            p = r.iter().zip(&p).map(|(r, p)| r + rr2 / rr * p).collect();
            rr = rr2;
        }
        for (o, x) in out.iter_mut().zip(&x) {
            o[c] = *x as f32;
        }
    }
    out
}

#[test]
fn template_laplacian_of_the_offset_keeps_detail_and_of_the_shape_matches_a_direct_solve() {
    // A bumpy sphere: r = 100 (1 + 0.03 sin(12φ) cos²(latitude)) as the whole-body template, fused = itself.
    let s = sphere();
    let v: Vec<Vec3> = s
        .positions
        .iter()
        .map(|p| {
            let u = *p / R;
            *p * (1.0 + 0.03 * (12.0 * u.z.atan2(u.x)).sin() * (1.0 - u.y * u.y))
        })
        .collect();
    let bumpy = TriMesh::new(v.clone(), s.faces.clone());
    let visible = vec![false; v.len()];
    let amplitude = |x: &[Vec3]| {
        x.iter().map(|p| radius(*p)).fold(f32::MIN, f32::max) - x.iter().map(|p| radius(*p)).fold(f32::MAX, f32::min)
    };
    // Offset: fused = V, every term is zero at V^t = V.
    let (x, rep) = inner_template(&bumpy, &v, &visible, &InnerConfig::default());
    let dev = x.iter().zip(&v).map(|(a, b)| (*a - *b).length()).fold(0.0, f32::max);
    println!(
        "[offset] max |V^t − V| {dev:.5} mm, {} iterations; bump amplitude {:.3} mm",
        rep.iterations,
        amplitude(&x)
    );
    assert!(dev < 0.01, "offset Laplacian moved the detail by {dev} mm");
    // Shape, no distance terms: the linear system (w_cpl I + w_lpl LᵀL) X = w_cpl V exactly.
    let mut cfg = InnerConfig { laplacian: LaplacianTarget::Shape, ..InnerConfig::default() };
    cfg.template.vis = 0.0;
    let (x, _) = inner_template(&bumpy, &v, &visible, &cfg);
    let reference = direct_shape_solve(&bumpy, &v, cfg.template.cpl as f64, cfg.template.lpl as f64);
    let err = x.iter().zip(&reference).map(|(a, b)| (*a - *b).length()).fold(0.0, f32::max);
    let moved = x.iter().zip(&v).map(|(a, b)| (*a - *b).length()).fold(0.0, f32::max);
    println!(
        "[shape, no data] vs conjugate-gradient solve max {err:.5} mm; max move {moved:.3} mm; bump amplitude {:.3} → {:.3} mm",
        amplitude(&v),
        amplitude(&x)
    );
    assert!(err < 1e-3, "differs from the direct solve by {err} mm");
    assert!(amplitude(&x) < 0.9 * amplitude(&v), "the shape Laplacian should flatten the bumps");
    // Shape with the visible data term: it still smooths (vis = 1 cannot hold it against 10000).
    cfg.template.vis = 1.0;
    let (x, _) = inner_template(&bumpy, &v, &visible, &cfg);
    let moved = mean(x.iter().zip(&v).map(|(a, b)| (*a - *b).length()));
    println!("[shape, vis = 1] mean move {moved:.3} mm, bump amplitude {:.3} mm", amplitude(&x));
}

/// The torso / shoulders of the body: vertices mostly skinned to the spine and shoulder joints,
/// less the few armpit vertices that a 22 mm push along the normal would bring near the arm.
fn torso(b: &BodyModel) -> Vec<bool> {
    let joints: Vec<usize> = ["LowerBack", "Spine", "Spine1", "LeftShoulder", "RightShoulder"]
        .iter()
        .map(|n| b.rig.index(n).unwrap())
        .collect();
    let bvh = TriangleBvh::new(&b.mesh);
    let normals = b.mesh.vertex_normals();
    (0..b.mesh.num_vertices())
        .map(|v| {
            let torso = b.weights.of(v).filter(|(j, _)| joints.contains(j)).map(|(_, w)| w).sum::<f32>() > 0.5;
            torso && bvh.signed_distance(b.mesh.positions[v] + normals[v] * 22.0).unwrap().0 > 20.0
        })
        .collect()
}

/// Posed body with the clothing region pushed `offset` mm out along the posed normals.
fn clothed(b: &BodyModel, rest: &[Vec3], pose: &Pose, clothing: &[bool], offset: f32) -> Vec<Vec3> {
    let posed = pose_vertices(&b.rig, &b.weights, rest, pose);
    let normals = TriMesh::new(posed.clone(), b.mesh.faces.clone()).vertex_normals();
    posed.iter().zip(&normals).zip(clothing).map(|((p, n), &c)| if c { *p + *n * offset } else { *p }).collect()
}

fn poses(b: &BodyModel, frames: &[usize]) -> Vec<Pose> {
    let m = bvh();
    let rt = Retarget::new(&b.rig, &m, &JointMap::cmu_mb(), &asset("cmu/01_01.bvh")).unwrap();
    rt.poses(&b.rig, &m, frames)
}

/// A pose with a few joints rotated (local axis-angle, rad): arms raised from the A-pose and
/// bent, spine bent forward and twisted, head turned, one knee up, the whole body turned and
/// moved. Arms stay clear of the torso, so a 22 mm garment on the torso is a feasible answer.
fn bent_pose(b: &BodyModel) -> Pose {
    let mut p = Pose::rest(b.rig.len());
    p.translation = Vec3::new(120.0, -30.0, 250.0);
    for (n, r) in [
        ("Hips", Vec3::new(0.0, 0.7, 0.0)),
        ("LowerBack", Vec3::new(0.15, 0.2, 0.0)),
        ("Spine1", Vec3::new(0.2, 0.15, 0.05)),
        ("Neck", Vec3::new(-0.1, 0.5, 0.0)),
        ("LeftArm", Vec3::new(0.3, 0.0, 0.45)),
        ("LeftForeArm", Vec3::new(0.0, -0.9, 0.0)),
        ("RightArm", Vec3::new(-0.2, 0.3, -0.4)),
        ("LeftUpLeg", Vec3::new(-0.6, 0.0, 0.0)),
        ("LeftLeg", Vec3::new(0.9, 0.0, 0.0)),
    ] {
        p.rotations[b.rig.index(n).unwrap()] = r;
    }
    p
}

fn errors(a: &[Vec3], b: &[Vec3], mask: &[bool], want: bool) -> Vec<f32> {
    a.iter().zip(b).zip(mask).filter(|(_, m)| **m == want).map(|((p, q), _)| (*p - *q).length()).collect()
}

#[test]
fn edge_coupling_alone_returns_the_template_up_to_a_translation() {
    let b = body();
    let pose = &poses(&b, &[700])[0];
    let mut cfg = InnerConfig::default();
    cfg.frame.out = 0.0;
    cfg.frame.vis = 0.0;
    let n = b.mesh.num_vertices();
    let solver = FrameSolver::new(&b.mesh, &cfg);
    // Start from the template moved by (7, −4, 3) mm plus a deterministic jitter of ±2 mm.
    let shift = Vec3::new(7.0, -4.0, 3.0);
    let init: Vec<Vec3> = b
        .mesh
        .positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let h = |k: usize| ((i * 7919 + k * 104729) % 1000) as f32 / 250.0 - 2.0;
            *p + shift + Vec3::new(h(1), h(2), h(3))
        })
        .collect();
    let mean_init =
        init.iter().zip(&b.mesh.positions).map(|(a, p)| (*a - *p).as_dvec3()).sum::<glam::DVec3>() / n as f64;
    let tracked = pose_vertices(&b.rig, &b.weights, &b.mesh.positions, pose);
    let t0 = Instant::now();
    let (y, rep) = solver.solve(&b.rig, &b.weights, pose, &tracked, &vec![false; n], None, Some(&init));
    let offsets: Vec<Vec3> = y.iter().zip(&b.mesh.positions).map(|(a, p)| *a - *p).collect();
    let mean_off = offsets.iter().map(|o| o.as_dvec3()).sum::<glam::DVec3>() / n as f64;
    let spread = offsets.iter().map(|o| (o.as_dvec3() - mean_off).length()).fold(0.0, f64::max);
    println!(
        "edge coupling alone: translation {:.4?} (initial mean offset {:.4?}), max deviation from it {spread:.5} mm, {} iterations, {:.2} s",
        mean_off,
        mean_init,
        rep.iterations,
        t0.elapsed().as_secs_f32()
    );
    assert!(spread < 0.01, "not a translation of V^t: {spread} mm");
    assert!((mean_off - mean_init).length() < 0.05, "translation {mean_off} vs {mean_init}");
}

#[test]
fn frame_inner_layer_recovers_the_posed_body_under_a_22mm_garment() {
    let b = body();
    let clothing = torso(&b);
    // CMU 01_01 frame 0 and a bent pose (in most CMU frames the arms touch the torso, where a
    // garment pushed out along the normals lies inside the arm: no ε-feasible answer there).
    let frames = ["CMU 01_01 frame 0", "bent pose"];
    let poses = vec![poses(&b, &[0]).remove(0), bent_pose(&b)];
    let eps = InnerConfig::default().epsilon_mm;
    // V^t: the ground-truth rest body moved by (6, −4, 5) mm (edge coupling is blind to it, so
    // the known answer is the ground-truth body itself).
    let template =
        TriMesh::new(b.mesh.positions.iter().map(|p| *p + Vec3::new(6.0, -4.0, 5.0)).collect(), b.mesh.faces.clone());
    let tracked: Vec<Vec<Vec3>> = poses.iter().map(|p| clothed(&b, &b.mesh.positions, p, &clothing, 22.0)).collect();
    let labels = vec![clothing.clone(); frames.len()];
    for (p, t) in poses.iter().zip(&tracked) {
        let gt = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, p), b.mesh.faces.clone());
        let cv: Vec<Vec3> = t.iter().zip(&clothing).filter(|(_, c)| **c).map(|(p, _)| *p).collect();
        let pen = penetrating_vertices(&gt, &cv, eps);
        println!("ground truth: {} clothing vertices, {pen} closer than ε to the posed body", cv.len());
        assert_eq!(pen, 0, "the synthetic garment must be ε-feasible");
    }
    let t0 = Instant::now();
    let out =
        FrameSolver::new(&template, &InnerConfig::default()).solve_all(&b.rig, &b.weights, &poses, &tracked, &labels);
    let per_frame = t0.elapsed().as_secs_f32() / frames.len() as f32;
    for ((f, (y, rep)), (p, t)) in frames.iter().zip(&out).zip(poses.iter().zip(&tracked)) {
        let posed = TriMesh::new(pose_vertices(&b.rig, &b.weights, y, p), b.mesh.faces.clone());
        let cv: Vec<Vec3> = t.iter().zip(&clothing).filter(|(_, c)| **c).map(|(p, _)| *p).collect();
        let pen = penetrating_vertices(&posed, &cv, eps - 0.05);
        let vis = errors(y, &b.mesh.positions, &clothing, false);
        let under = errors(y, &b.mesh.positions, &clothing, true);
        let (vm, um, up) = (mean(vis.iter().copied()), mean(under.iter().copied()), p95(under.clone()));
        println!(
            "{f}: penetrating {pen}, visible error mean {vm:.4} mm (p95 {:.4}), under clothing mean {um:.4} mm p95 {up:.4} mm, \
             {} iterations, max violation {:.4} mm",
            p95(vis),
            rep.iterations,
            rep.max_violation_mm
        );
        assert_eq!(pen, 0, "frame {f}: clothing vertices within ε of the inner layer");
        assert!(vm < 1.0, "frame {f}: visible error {vm} mm");
        assert!(um < 3.0 && up < 5.0, "frame {f}: under-clothing error mean {um} p95 {up} mm");
    }
    println!("{per_frame:.2} s per frame ({} frames on rayon)", frames.len());
    // The single-frame entry point gives the same answer.
    let single = FrameSolver::new(&template, &InnerConfig::default())
        .solve(&b.rig, &b.weights, &poses[1], &tracked[1], &clothing, None, None)
        .0;
    let diff = single.iter().zip(&out[1].0).map(|(a, c)| (*a - *c).length()).fold(0.0, f32::max);
    assert!(diff < 1e-4, "one frame solved alone differs from solve_all by {diff} mm");
}

#[test]
fn frame_inner_layer_from_a_too_thick_template_literal_and_enforced() {
    // V^t too thick under the clothing (as a template coupled to a clothed whole-body surface
    // would be): torso pushed out 15 mm; the garment is 22 mm out, so ε = 10 mm is violated by
    // about 3 mm at the start and the inner layer has to move in.
    let b = body();
    let clothing = torso(&b);
    let pose = bent_pose(&b);
    let rest_normals = b.mesh.vertex_normals();
    let thick: Vec<Vec3> = b
        .mesh
        .positions
        .iter()
        .zip(&rest_normals)
        .zip(&clothing)
        .map(|((p, n), &c)| if c { *p + *n * 15.0 } else { *p })
        .collect();
    let template = TriMesh::new(thick.clone(), b.mesh.faces.clone());
    // The garment: the rest body's torso 22 mm out along the rest normals, skinned.
    let garment: Vec<Vec3> = b
        .mesh
        .positions
        .iter()
        .zip(&rest_normals)
        .zip(&clothing)
        .map(|((p, n), &c)| if c { *p + *n * 22.0 } else { *p })
        .collect();
    let tracked = pose_vertices(&b.rig, &b.weights, &garment, &pose);
    let cv: Vec<Vec3> = tracked.iter().zip(&clothing).filter(|(_, c)| **c).map(|(p, _)| *p).collect();
    let eps = InnerConfig::default().epsilon_mm;
    let start = TriMesh::new(pose_vertices(&b.rig, &b.weights, &thick, &pose), b.mesh.faces.clone());
    let gt = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &pose), b.mesh.faces.clone());
    let gt_pen = penetrating_vertices(&gt, &cv, eps);
    println!("ground truth: {gt_pen} clothing vertices closer than ε to the posed body");
    assert_eq!(gt_pen, 0, "the synthetic garment must be ε-feasible");
    println!(
        "start (V^t posed): {} of {} clothing vertices closer than ε",
        penetrating_vertices(&start, &cv, eps),
        cv.len()
    );
    for enforce in [false, true] {
        let cfg = InnerConfig { enforce_out: enforce, ..InnerConfig::default() };
        let t0 = Instant::now();
        let (y, rep) =
            FrameSolver::new(&template, &cfg).solve(&b.rig, &b.weights, &pose, &tracked, &clothing, None, None);
        let secs = t0.elapsed().as_secs_f32();
        let posed = TriMesh::new(pose_vertices(&b.rig, &b.weights, &y, &pose), b.mesh.faces.clone());
        let pen = penetrating_vertices(&posed, &cv, eps - 0.05);
        let vis = mean(errors(&y, &b.mesh.positions, &clothing, false).into_iter());
        let under = errors(&y, &b.mesh.positions, &clothing, true);
        println!(
            "[enforce_out = {enforce}] penetrating {pen}, max violation {:.3} mm, w_out {:.0}, visible error mean {vis:.3} mm, \
             under clothing vs body mean {:.3} p95 {:.3} mm, {} iterations, {secs:.2} s",
            rep.max_violation_mm,
            rep.out_weight,
            mean(under.iter().copied()),
            p95(under.clone()),
            rep.iterations
        );
        if enforce {
            assert_eq!(pen, 0, "enforced E_out left {pen} penetrating vertices");
        } else {
            assert!(rep.max_violation_mm > 0.5, "the paper's weights were expected to leave a violation");
        }
    }
    // Every clothing vertex unobserved: none pushes, so the inner layer stays V^t (15 mm too thick
    // under the clothing) and the clothing gives way instead, keeping ε.
    let cfg = InnerConfig { enforce_out: true, ..InnerConfig::default() };
    let (y, rep) =
        FrameSolver::new(&template, &cfg).solve(&b.rig, &b.weights, &pose, &tracked, &clothing, Some(&clothing), None);
    let under = mean(errors(&y, &b.mesh.positions, &clothing, true).into_iter());
    let drift = y.iter().zip(&thick).map(|(a, t)| (*a - *t).length()).fold(0.0, f32::max);
    println!(
        "[all clothing unobserved] under clothing vs body {under:.3} mm, max move from V^t {drift:.4} mm, {} violating",
        rep.violating
    );
    assert!(drift < 0.05, "ignored clothing vertices moved the inner layer by {drift} mm");
    let posed = TriMesh::new(pose_vertices(&b.rig, &b.weights, &y, &pose), b.mesh.faces.clone());
    let mut layer = cv.clone();
    let moved = keep_clear(&posed, &mut layer, &vec![true; cv.len()], eps, cfg.out_margin_mm);
    let pen = penetrating_vertices(&posed, &layer, eps - 1e-3);
    println!("  keep_clear moved {moved} of {} clothing vertices; penetrating after {pen}", cv.len());
    assert!(moved > 0 && pen == 0, "moved {moved}, penetrating {pen}");
}

#[test]
fn body_template_from_30_fused_frames() {
    let b = body();
    let clothing = torso(&b);
    let n = b.mesh.num_vertices();
    let normals = b.mesh.vertex_normals();
    let hash = |v: usize, k: usize| ((v * 7919 + k * 104729 + v * k * 31) % 1000) as f32 / 1000.0;
    // 30 rest-pose tracked surfaces: the garment 20 ± 3 mm out (varying per frame), ±0.5 mm
    // jitter everywhere, ~2 % of the labels flipped per frame.
    let (surfaces, labels): (Vec<Vec<Vec3>>, Vec<Vec<bool>>) = (0..30)
        .map(|k| {
            let s = (0..n)
                .map(|v| {
                    let jitter = Vec3::new(hash(v, 3 * k), hash(v, 3 * k + 1), hash(v, 3 * k + 2)) - 0.5;
                    let out = if clothing[v] { 20.0 + 3.0 * (0.7 * k as f32 + v as f32 * 0.01).sin() } else { 0.0 };
                    b.mesh.positions[v] + normals[v] * out + jitter
                })
                .collect();
            let l = (0..n).map(|v| clothing[v] != (hash(v, k + 97) < 0.02)).collect();
            (s, l)
        })
        .unzip();
    let t0 = Instant::now();
    let (fused, fused_labels) = fuse_rest_surfaces(&surfaces, &labels);
    let fuse_secs = t0.elapsed().as_secs_f32();
    let agree = fused_labels.iter().zip(&clothing).filter(|(a, b)| a == b).count();
    println!("fused 30 frames in {fuse_secs:.3} s; fused labels agree with the garment on {agree}/{n}");
    assert_eq!(agree, n);
    let report = |name: &str, v: &TriMesh, cfg: &InnerConfig| -> Vec<Vec3> {
        let t0 = Instant::now();
        let (x, rep) = inner_template(v, &fused, &fused_labels, cfg);
        let secs = t0.elapsed().as_secs_f32();
        let vis = errors(&x, &b.mesh.positions, &clothing, false);
        let under = errors(&x, &b.mesh.positions, &clothing, true);
        let moved: Vec<f32> = x.iter().zip(&v.positions).map(|(a, c)| (*a - *c).length()).collect();
        let inside = max_inside(&TriMesh::new(x.clone(), b.mesh.faces.clone()), &fused, &fused_labels);
        println!(
            "[{name}] V^t vs body: visible mean {:.3} p95 {:.3} mm, under clothing mean {:.3} p95 {:.3} mm; |V^t − V| mean {:.4} \
             max {:.3} mm; max E_out violation {inside:.3} mm; {} iterations, {secs:.2} s",
            mean(vis.iter().copied()),
            p95(vis),
            mean(under.iter().copied()),
            p95(under),
            mean(moved.iter().copied()),
            moved.iter().copied().fold(0.0, f32::max),
            rep.iterations
        );
        x
    };
    // V = the body itself (a template already under the clothing): V^t stays on it.
    let x = report("V = body, paper weights", &b.mesh, &InnerConfig::default());
    let under = mean(errors(&x, &b.mesh.positions, &clothing, true).into_iter());
    assert!(under < 0.05, "under-clothing drift {under} mm");
    // The literal reading of E_lpl (‖L V^t‖²) smooths the body's own detail.
    report(
        "V = body, Laplacian of V^t",
        &b.mesh,
        &InnerConfig { laplacian: LaplacianTarget::Shape, ..InnerConfig::default() },
    );
    // V = the clothed fused surface (what single-layer tracking gives): nothing in Eq. 1–4
    // pulls V^t under the garment — E_out and E_fit are both satisfied on it.
    let clothed_v = TriMesh::new(fused.clone(), b.mesh.faces.clone());
    let x = report("V = fused (clothed), paper weights", &clothed_v, &InnerConfig::default());
    let under = mean(errors(&x, &b.mesh.positions, &clothing, true).into_iter());
    assert!(under > 15.0, "expected V^t to stay on the garment, {under} mm from the body");
}

/// The conjugate-gradient solver (`inner.linear_solver = "conjugate_gradient"`) against the
/// sparse Cholesky factorisation on the real body with the registration's settings
/// (configs/register.toml: E_out enforced, the anchor): the same per-frame inner layer under a
/// 12 mm garment in a bent pose from a template 5 mm too thick (so E_out pushes it in), and the
/// same template from a fused garment, each to a hundredth of a millimetre.
#[test]
fn conjugate_gradients_reach_the_factorisations_inner_layer() {
    let b = body();
    let clothing = torso(&b);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/register.toml");
    let chol = register::RegisterConfig::load(&path).unwrap().inner;
    assert_eq!(chol.linear_solver, LinearSolver::Cholesky);
    let cg = InnerConfig { linear_solver: LinearSolver::ConjugateGradient, ..chol.clone() };
    let max_diff = |a: &[Vec3], c: &[Vec3]| a.iter().zip(c).map(|(p, q)| (*p - *q).length()).fold(0.0f32, f32::max);
    let normals = b.mesh.vertex_normals();
    let thick = TriMesh::new(
        b.mesh
            .positions
            .iter()
            .zip(&normals)
            .zip(&clothing)
            .map(|((p, n), &c)| if c { *p + *n * 3.0 } else { *p })
            .collect(),
        b.mesh.faces.clone(),
    );
    let pose = bent_pose(&b);
    let tracked = clothed(&b, &b.mesh.positions, &pose, &clothing, 12.0);
    let solve = |cfg: &InnerConfig| {
        FrameSolver::new(&thick, cfg).solve(&b.rig, &b.weights, &pose, &tracked, &clothing, None, None)
    };
    let ((ya, ra), (yb, rb)) = (solve(&chol), solve(&cg));
    let d = max_diff(&ya, &yb);
    println!(
        "frame: Cholesky {} iterations, conjugate gradients {} iterations ({} CG steps, {} fallbacks); largest difference {d:.5} mm",
        ra.iterations, rb.iterations, rb.linear_iterations, rb.linear_fallbacks
    );
    assert!(ra.linear_iterations == 0 && rb.linear_iterations > 0 && rb.linear_fallbacks == 0, "{ra:?} {rb:?}");
    assert!(d < 0.01, "per-frame inner layers differ by {d} mm");
    let fused: Vec<Vec3> = b
        .mesh
        .positions
        .iter()
        .zip(&normals)
        .zip(&clothing)
        .map(|((p, n), &c)| if c { *p + *n * 20.0 } else { *p })
        .collect();
    let (ta, sa) = inner_template(&b.mesh, &fused, &clothing, &chol);
    let (tb, sb) = inner_template(&b.mesh, &fused, &clothing, &cg);
    let d = max_diff(&ta, &tb);
    println!(
        "template: {} / {} iterations ({} CG steps); largest difference {d:.5} mm",
        sa.iterations, sb.iterations, sb.linear_iterations
    );
    assert!(sb.linear_iterations > 0 && sb.linear_fallbacks == 0, "{sb:?}");
    assert!(d < 0.01, "templates differ by {d} mm");
}

//! Single-layer surface tracking (registration stage 1) on the real MakeHuman body, against known
//! answers: synthetic scans sampled from posed / bumped / offset / reshaped versions of the body,
//! with 1 mm noise and holes, and keypoints with 5 mm noise. Run with `--nocapture` for numbers.

#[path = "../../geometry/tests/common/mod.rs"]
mod common;

use geometry::rng::Rng;

use common::{asset, body, bvh};
use geometry::body::BodyModel;
use geometry::lbs::pose_vertices;
use geometry::mesh::TriMesh;
use geometry::retarget::{JointMap, Retarget, resample_frames};
use geometry::skeleton::{Pose, forward_kinematics, mat3_to_axis_angle};
use geometry::spatial::TriangleBvh;
use geometry::{Mat3, Vec3};
use register::tracking::{
    FrameObservation, TrackingConfig, fit_offsets, fit_pose, initial_pose, personalise_rest_shape, refit_body_pose,
    select_peak_frames, track_sequence,
};
use std::sync::OnceLock;
use std::time::Instant;

/// The default configuration, or one given as JSON in `TRACKING_CONFIG` (for tuning runs).
fn config() -> TrackingConfig {
    match std::env::var("TRACKING_CONFIG") {
        Ok(j) => serde_json::from_str(&j).expect("TRACKING_CONFIG is a JSON TrackingConfig"),
        Err(_) => TrackingConfig::default(),
    }
}

fn model() -> &'static BodyModel {
    static BODY: OnceLock<BodyModel> = OnceLock::new();
    BODY.get_or_init(body)
}

/// Three standard normal draws of the project's generator.
fn gaussian3(rng: &mut Rng) -> Vec3 {
    Vec3::new(rng.normal() as f32, rng.normal() as f32, rng.normal() as f32)
}

/// A synthetic scan of `mesh`: `count` area-uniform random surface points (random faces, random
/// barycentric coordinates) with interpolated unit normals, moved by `noise_mm` Gaussian noise
/// along the normal; points for which `hole` holds are dropped.
fn sample_scan(
    mesh: &TriMesh,
    count: usize,
    noise_mm: f32,
    rng: &mut Rng,
    hole: impl Fn(Vec3) -> bool,
) -> (Vec<Vec3>, Vec<Vec3>) {
    let normals = mesh.vertex_normals();
    let mut cum = Vec::with_capacity(mesh.faces.len());
    let mut total = 0.0f64;
    for n in mesh.face_normals() {
        total += n.length() as f64;
        cum.push(total);
    }
    let (mut pts, mut nrm) = (Vec::new(), Vec::new());
    for _ in 0..count {
        let r = (rng.uniform() as f32) as f64 * total;
        let f = cum.partition_point(|&c| c < r).min(mesh.faces.len() - 1);
        let [a, b, c] = mesh.faces[f].map(|i| i as usize);
        let (mut u, mut v) = ((rng.uniform() as f32), (rng.uniform() as f32));
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let w = 1.0 - u - v;
        let p = mesh.positions[a] * w + mesh.positions[b] * u + mesh.positions[c] * v;
        let n = (normals[a] * w + normals[b] * u + normals[c] * v).normalize_or_zero();
        if hole(p) || n == Vec3::ZERO {
            continue;
        }
        pts.push(p + n * noise_mm * (rng.normal() as f32));
        nrm.push(n);
    }
    (pts, nrm)
}

fn joint(b: &BodyModel, name: &str) -> usize {
    b.rig.index(name).unwrap_or_else(|| panic!("rig has no joint {name}"))
}

/// A pose with several joints rotated 10–40° and the root moved.
fn test_pose(b: &BodyModel) -> Pose {
    let mut p = Pose::rest(b.rig.len());
    p.translation = Vec3::new(40.0, -25.0, 60.0);
    let deg = |d: f32| d.to_radians();
    p.rotations[0] = Vec3::new(0.0, deg(15.0), 0.0);
    p.rotations[joint(b, "LeftArm")] = Vec3::new(deg(10.0), 0.0, deg(-40.0));
    p.rotations[joint(b, "RightArm")] = Vec3::new(deg(-20.0), deg(10.0), deg(30.0));
    // Elbows as hinges (flexion about the rest bend's normal, then a twist about the forearm).
    p.rotations[joint(b, "LeftForeArm")] = elbow(b, "Left", deg(30.0), deg(-15.0));
    p.rotations[joint(b, "RightForeArm")] = elbow(b, "Right", deg(25.0), 0.0);
    p.rotations[joint(b, "LeftUpLeg")] = Vec3::new(deg(-30.0), 0.0, deg(5.0));
    p.rotations[joint(b, "RightUpLeg")] = Vec3::new(deg(15.0), 0.0, deg(-10.0));
    p.rotations[joint(b, "LeftLeg")] = Vec3::new(deg(35.0), 0.0, 0.0);
    p.rotations[joint(b, "Spine1")] = Vec3::new(deg(10.0), deg(10.0), 0.0);
    p.rotations[joint(b, "Neck")] = Vec3::new(deg(-15.0), deg(10.0), 0.0);
    p
}

/// An elbow's local rotation: `flex` about the normal of the rig's rest bend (upper arm × forearm,
/// more bent for positive angles) after `twist` about the rest forearm.
fn elbow(b: &BodyModel, side: &str, flex: f32, twist: f32) -> Vec3 {
    let [a, e, h] = ["Arm", "ForeArm", "Hand"].map(|n| joint(b, &format!("{side}{n}")));
    let (u, f) = ((b.rig.rest[e] - b.rig.rest[a]).normalize(), (b.rig.rest[h] - b.rig.rest[e]).normalize());
    mat3_to_axis_angle(Mat3::from_axis_angle(u.cross(f).normalize(), flex) * Mat3::from_axis_angle(f, twist))
}

/// True joints plus isotropic Gaussian noise; the listed joints left undetected.
fn keypoints(b: &BodyModel, pose: &Pose, noise_mm: f32, missing: &[&str], rng: &mut Rng) -> Vec<Option<Vec3>> {
    let fk = forward_kinematics(&b.rig, pose);
    let missing: Vec<usize> = missing.iter().map(|n| joint(b, n)).collect();
    fk.positions
        .iter()
        .enumerate()
        .map(|(j, p)| (!missing.contains(&j)).then(|| *p + gaussian3(rng) * noise_mm))
        .collect()
}

/// Hole regions of a posed body: under both arms and between the legs (spheres around points
/// derived from the posed joints).
/// The scan of `surface` (20 000 points, 1 mm noise, the holes of `pose`) and the keypoints of
/// `pose` (5 mm noise, `missing` undetected): points, normals, keypoints.
fn scan_and_keypoints(
    b: &BodyModel,
    surface: &TriMesh,
    pose: &Pose,
    missing: &[&str],
    rng: &mut Rng,
) -> (Vec<Vec3>, Vec<Vec3>, Vec<Option<Vec3>>) {
    let hole = holes(b, pose);
    let (pts, nrm) = sample_scan(surface, 20_000, 1.0, rng, &hole);
    let kp = keypoints(b, pose, 5.0, missing, rng);
    (pts, nrm, kp)
}

fn holes(b: &BodyModel, pose: &Pose) -> impl Fn(Vec3) -> bool + use<> {
    let fk = forward_kinematics(&b.rig, pose);
    let at = |n: &str| fk.positions[joint(b, n)];
    let down = Vec3::new(0.0, -110.0, 0.0);
    let centres = [
        (at("LeftArm") + down, 70.0f32),
        (at("RightArm") + down, 70.0),
        ((at("LeftUpLeg") + at("RightUpLeg")) * 0.5 + Vec3::new(0.0, -90.0, 0.0), 80.0),
    ];
    move |p: Vec3| centres.iter().any(|(c, r)| p.distance(*c) < *r)
}

fn mean(v: impl IntoIterator<Item = f32>) -> f32 {
    let (s, n) = v.into_iter().fold((0.0f64, 0usize), |(s, n), x| (s + x as f64, n + 1));
    (s / n.max(1) as f64) as f32
}

fn max(v: impl IntoIterator<Item = f32>) -> f32 {
    v.into_iter().fold(0.0, f32::max)
}

fn joint_errors(b: &BodyModel, a: &Pose, c: &Pose) -> Vec<f32> {
    let (fa, fc) = (forward_kinematics(&b.rig, a), forward_kinematics(&b.rig, c));
    fa.positions.iter().zip(&fc.positions).map(|(x, y)| x.distance(*y)).collect()
}

/// Largest |(L d)_v| (uniform Laplacian) over the flagged vertices.
fn max_laplacian(mesh: &TriMesh, d: &[Vec3], flagged: &[bool]) -> f32 {
    let l = mesh.uniform_laplacian();
    let x: Vec<f64> = d.iter().flat_map(|v| [v.x as f64, v.y as f64, v.z as f64]).collect();
    let y = l.mul_interleaved(&x, 3);
    (0..d.len())
        .filter(|&v| flagged[v])
        .map(|v| Vec3::new(y[3 * v] as f32, y[3 * v + 1] as f32, y[3 * v + 2] as f32).length())
        .fold(0.0, f32::max)
}

#[test]
fn fit_pose_recovers_a_known_pose_from_rest_and_from_a_perturbed_start() {
    let b = model();
    let cfg = config();
    let truth = test_pose(b);
    let posed = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &truth), b.mesh.faces.clone());
    let mut rng = Rng::new(1);
    let (pts, nrm, kp) = scan_and_keypoints(b, &posed, &truth, &["LeftHand", "RightToeBase"], &mut rng);
    let obs = FrameObservation { scan_points: &pts, scan_normals: Some(&nrm), joint_keypoints: &kp };
    // Joints that no detected keypoint below them observes, and `pose_fixed_joints`, are held at
    // their start by design (`pose_frozen_iterations`), so only the other ones are perturbed.
    let mut observed = vec![false; b.rig.len()];
    for (j, k) in kp.iter().enumerate() {
        let mut p = b.rig.parents[j];
        while let (Some(a), Some(_)) = (p, k) {
            observed[a] = true;
            p = b.rig.parents[a];
        }
    }
    for name in &cfg.pose_fixed_joints {
        observed[joint(b, name)] = false;
    }
    let mut perturbed = truth.clone();
    for (r, _) in perturbed.rotations.iter_mut().zip(&observed).filter(|(_, o)| **o) {
        *r += gaussian3(&mut rng).normalize() * 10f32.to_radians();
    }
    perturbed.translation += Vec3::new(15.0, -10.0, 10.0);
    let starts = [
        ("rest + keypoint alignment", initial_pose(&b.rig, &obs)),
        ("rest", Pose::rest(b.rig.len())),
        ("truth perturbed 10°", perturbed),
        ("truth", truth.clone()),
    ];
    let mut results = Vec::new();
    for (name, init) in starts {
        let t = Instant::now();
        let fit = fit_pose(&b.rig, &b.weights, &b.mesh.positions, &b.mesh.faces, &obs, &init, &cfg);
        let secs = t.elapsed().as_secs_f64();
        let je = joint_errors(b, &fit, &truth);
        let start_err = max(joint_errors(b, &init, &truth));
        let surf = pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &fit);
        let se: Vec<f32> = surf.iter().zip(&posed.positions).map(|(a, c)| a.distance(*c)).collect();
        println!(
            "fit_pose from {name}: start max joint error {start_err:.1} mm → max joint error {:.2} mm (mean {:.2}), surface mean {:.2} mm, p-max {:.2} mm, {secs:.2} s ({} scan points)",
            max(je.iter().copied()),
            mean(je.iter().copied()),
            mean(se.iter().copied()),
            max(se.iter().copied()),
            pts.len()
        );
        results.push((name, max(je.iter().copied()), mean(se.iter().copied())));
    }
    for (name, je, se) in results {
        assert!(je < 4.0, "from {name}: max joint error {je}");
        assert!(se < 2.0, "from {name}: surface mean error {se}");
    }
}

/// A vertex on the front of the belly: near the midline at about navel height, the most forward.
fn belly_vertex(b: &BodyModel) -> usize {
    let hips = b.rig.rest[0];
    (0..b.mesh.num_vertices())
        .filter(|&v| {
            let p = b.mesh.positions[v];
            p.x.abs() < 25.0 && (p.y - (hips.y + 80.0)).abs() < 25.0
        })
        .max_by(|&a, &c| b.mesh.positions[a].z.total_cmp(&b.mesh.positions[c].z))
        .expect("a belly vertex")
}

#[test]
fn fit_offsets_recovers_a_bump_and_stays_smooth_in_a_hole() {
    let b = model();
    let cfg = config();
    let pose = test_pose(b);
    let skinned = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &pose), b.mesh.faces.clone());
    let normals = skinned.vertex_normals();
    let centre = belly_vertex(b);
    let c = skinned.positions[centre];
    let (height, sigma) = (15.0f32, 45.0f32);
    let bump: Vec<f32> =
        skinned.positions.iter().map(|p| height * (-p.distance_squared(c) / (2.0 * sigma * sigma)).exp()).collect();
    // Only the front of the belly bulges (the Gaussian would also reach the back through the body).
    let bump: Vec<f32> =
        bump.iter().zip(&normals).map(|(h, n)| if n.dot(normals[centre]) > 0.3 { *h } else { 0.0 }).collect();
    let truth = TriMesh::new(
        skinned.positions.iter().zip(&normals).zip(&bump).map(|((p, n), h)| *p + *n * *h).collect(),
        b.mesh.faces.clone(),
    );
    let mut rng = Rng::new(2);
    let hole = holes(b, &pose);
    let (pts, nrm) = sample_scan(&truth, 20_000, 1.0, &mut rng, &hole);
    let obs = FrameObservation { scan_points: &pts, scan_normals: Some(&nrm), joint_keypoints: &[] };
    let t = Instant::now();
    let d = fit_offsets(&skinned, &obs, &cfg);
    let secs = t.elapsed().as_secs_f64();
    let fitted: Vec<Vec3> = skinned.positions.iter().zip(&d).map(|(s, d)| *s + *d).collect();
    let bvh = TriangleBvh::new(&truth);
    let dist: Vec<f32> = bvh.closest_points(&fitted).iter().map(|h| h.distance).collect();
    let before: Vec<f32> = bvh.closest_points(&skinned.positions).iter().map(|h| h.distance).collect();
    let recovered = d[centre].dot(normals[centre]);
    let on_bump: Vec<usize> = (0..d.len()).filter(|&v| bump[v] > 3.0).collect();
    let bump_after = mean(on_bump.iter().map(|&v| dist[v]));
    let bump_before = mean(on_bump.iter().map(|&v| before[v]));
    // Vertices well inside the holes (no scan point within ~25 mm).
    let in_hole: Vec<bool> = skinned
        .positions
        .iter()
        .map(|p| hole(*p) && !pts.iter().any(|q| q.distance_squared(*p) < 25.0 * 25.0))
        .collect();
    let n_hole = in_hole.iter().filter(|h| **h).count();
    let lap_hole = max_laplacian(&skinned, &d, &in_hole);
    let max_hole_offset = max((0..d.len()).filter(|&v| in_hole[v]).map(|v| d[v].length()));
    let lap_all = max_laplacian(&skinned, &d, &vec![true; d.len()]);
    println!(
        "fit_offsets: distance to the bumped surface mean {:.2} mm (before {:.2}), p-max {:.2}; on the bump ({} vertices) {bump_after:.2} mm (before {bump_before:.2}); bump height {recovered:.2} of {height} mm; {n_hole} hole vertices: max |L d| {lap_hole:.3} mm, max |d| {max_hole_offset:.2} mm; max |L d| overall {lap_all:.3} mm; {secs:.2} s",
        mean(dist.iter().copied()),
        mean(before.iter().copied()),
        max(dist.iter().copied()),
        on_bump.len(),
    );
    assert!(bump_after < 1.5, "mean distance on the bump {bump_after}");
    assert!(mean(dist.iter().copied()) < 1.5, "mean distance {}", mean(dist));
    assert!((recovered - height).abs() < 0.2 * height, "bump height {recovered}");
    assert!(n_hole > 20, "the hole holds {n_hole} vertices");
    assert!(lap_hole < 0.5, "Laplacian spike {lap_hole} mm in the hole");
    assert!(max_hole_offset < 3.0, "hole vertices moved {max_hole_offset} mm");
}

/// Sum of the skinning weights of the torso joints, per vertex (a smooth torso indicator).
fn torso_weight(b: &BodyModel) -> Vec<f32> {
    let torso: Vec<usize> =
        ["LowerBack", "Spine", "Spine1", "LeftShoulder", "RightShoulder"].iter().map(|n| joint(b, n)).collect();
    (0..b.mesh.num_vertices())
        .map(|v| b.weights.of(v).filter(|(j, _)| torso.contains(j)).map(|(_, w)| w).sum())
        .collect()
}

#[test]
fn clothed_like_scan_is_followed_by_pose_and_offsets() {
    let b = model();
    let cfg = config();
    let pose = test_pose(b);
    let skin = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &pose), b.mesh.faces.clone());
    let normals = skin.vertex_normals();
    let torso = torso_weight(b);
    let garment = TriMesh::new(
        skin.positions.iter().zip(&normals).zip(&torso).map(|((p, n), w)| *p + *n * 20.0 * *w).collect(),
        b.mesh.faces.clone(),
    );
    let mut rng = Rng::new(3);
    let (pts, nrm, kp) = scan_and_keypoints(b, &garment, &pose, &[], &mut rng);
    let obs = FrameObservation { scan_points: &pts, scan_normals: Some(&nrm), joint_keypoints: &kp };
    // Tracking from a nearby pose (the previous frame's).
    let mut init = pose.clone();
    for r in &mut init.rotations {
        *r += gaussian3(&mut rng).normalize() * 5f32.to_radians();
    }
    let t = Instant::now();
    let fit = fit_pose(&b.rig, &b.weights, &b.mesh.positions, &b.mesh.faces, &obs, &init, &cfg);
    let skinned = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &fit), b.mesh.faces.clone());
    let d = fit_offsets(&skinned, &obs, &cfg);
    let secs = t.elapsed().as_secs_f64();
    let tracked: Vec<Vec3> = skinned.positions.iter().zip(&d).map(|(s, d)| *s + *d).collect();
    let bvh = TriangleBvh::new(&garment);
    let err: Vec<f32> = bvh.closest_points(&tracked).iter().map(|h| h.distance).collect();
    let before: Vec<f32> = bvh.closest_points(&skinned.positions).iter().map(|h| h.distance).collect();
    let on_torso: Vec<f32> = (0..err.len()).filter(|&v| torso[v] > 0.9).map(|v| err[v]).collect();
    let je = joint_errors(b, &fit, &pose);
    println!(
        "clothed-like: max joint error {:.2} mm; surface error vs the offset surface mean {:.2} mm (skinned only {:.2}), torso mean {:.2}, p-max {:.2}; pose + offsets {secs:.2} s",
        max(je.iter().copied()),
        mean(err.iter().copied()),
        mean(before.iter().copied()),
        mean(on_torso.iter().copied()),
        max(err.iter().copied())
    );
    assert!(mean(err.iter().copied()) < 2.0, "mean error {}", mean(err));
    assert!(mean(on_torso.iter().copied()) < 2.0, "torso mean error {}", mean(on_torso));
    assert!(max(je.iter().copied()) < 12.0, "max joint error {}", max(je));
}

#[test]
fn personalised_rest_shape_recovers_a_reshaped_body() {
    let b = model();
    let cfg = config();
    let n = b.mesh.num_vertices();
    let centre = b.mesh.positions.iter().copied().sum::<Vec3>() / n as f32;
    let reshaped: Vec<Vec3> = b.mesh.positions.iter().map(|p| centre + (*p - centre) * 1.03).collect();
    let mut rng = Rng::new(4);
    let mut poses = vec![test_pose(b)];
    for _ in 0..2 {
        let mut p = Pose::rest(b.rig.len());
        for r in p.rotations.iter_mut().skip(1) {
            *r = gaussian3(&mut rng) * 0.25;
        }
        poses.push(p);
    }
    let mut frames: Vec<(Pose, Vec<Vec3>)> = poses
        .iter()
        .map(|p| {
            let v = pose_vertices(&b.rig, &b.weights, &reshaped, p);
            (p.clone(), v.into_iter().map(|x| x + gaussian3(&mut rng)).collect())
        })
        .collect();
    // One frame tracked badly on a patch: 30 mm off on ~150 vertices.
    let bad = belly_vertex(b);
    let bad_at = frames[1].1[bad];
    for x in &mut frames[1].1 {
        if x.distance(bad_at) < 40.0 {
            *x += Vec3::new(0.0, 0.0, 30.0);
        }
    }
    let t = Instant::now();
    let rest = personalise_rest_shape(&b.rig, &b.weights, &b.mesh, &frames, &cfg);
    let secs = t.elapsed().as_secs_f64();
    let err: Vec<f32> = rest.iter().zip(&reshaped).map(|(a, c)| a.distance(*c)).collect();
    let template_err: Vec<f32> = b.mesh.positions.iter().zip(&reshaped).map(|(a, c)| a.distance(*c)).collect();
    println!(
        "personalise_rest_shape (3 frames, 1 mm noise, one bad patch): mean error {:.2} mm, max {:.2} mm (template {:.2} mm); {secs:.2} s",
        mean(err.iter().copied()),
        max(err.iter().copied()),
        mean(template_err.iter().copied())
    );
    assert!(mean(err.iter().copied()) < 2.0, "mean error {}", mean(err));
    assert!(mean(template_err.iter().copied()) > 5.0, "the reshape should be visible");
}

#[test]
fn peak_frames_are_distinct_and_farthest_first() {
    let b = model();
    let j = b.rig.len();
    let with = |name: &str, angle: f32| {
        let mut p = Pose::rest(j);
        p.rotations[joint(b, name)] = Vec3::new(0.0, 0.0, angle);
        p
    };
    let mut p_rootonly = Pose::rest(j);
    p_rootonly.rotations[0] = Vec3::new(0.0, 3.0, 0.0);
    p_rootonly.translation = Vec3::new(500.0, 0.0, 0.0);
    let poses = vec![
        Pose::rest(j),
        with("LeftArm", 0.1),
        with("LeftArm", 1.0),
        with("LeftArm", 1.0),
        with("RightUpLeg", 0.8),
        with("Spine", 0.5),
        p_rootonly,
    ];
    let picked = select_peak_frames(&poses, 3);
    println!("select_peak_frames: {picked:?}");
    assert_eq!(picked, vec![2, 4, 5]);
    let all = select_peak_frames(&poses, 20);
    let mut sorted = all.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(all.len(), poses.len());
    assert_eq!(sorted.len(), poses.len(), "distinct: {all:?}");
    assert!(select_peak_frames(&[], 3).is_empty());
}

#[test]
fn empty_scan_and_missing_keypoints_degrade_gracefully() {
    let b = model();
    let cfg = config();
    let truth = test_pose(b);
    let mut rng = Rng::new(5);
    let kp = keypoints(b, &truth, 0.0, &[], &mut rng);
    let obs = FrameObservation { scan_points: &[], scan_normals: None, joint_keypoints: &kp };
    let fit = fit_pose(&b.rig, &b.weights, &b.mesh.positions, &b.mesh.faces, &obs, &initial_pose(&b.rig, &obs), &cfg);
    let je = max(joint_errors(b, &fit, &truth));
    println!("keypoints only, no scan: max joint error {je:.2} mm");
    assert!(je < 5.0, "keypoint-only fit: {je}");
    let none = FrameObservation { scan_points: &[], scan_normals: None, joint_keypoints: &[] };
    let same = fit_pose(&b.rig, &b.weights, &b.mesh.positions, &b.mesh.faces, &none, &truth, &cfg);
    assert!(max(joint_errors(b, &same, &truth)) < 1e-3, "no data keeps the initial pose");
    let d = fit_offsets(&b.mesh, &none, &cfg);
    assert!(d.iter().all(|v| *v == Vec3::ZERO));
    // A scan without normals still gives a pose.
    let posed = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &truth), b.mesh.faces.clone());
    let (pts, _) = sample_scan(&posed, 10_000, 1.0, &mut rng, |_| false);
    let obs = FrameObservation { scan_points: &pts, scan_normals: None, joint_keypoints: &[] };
    let mut init = truth.clone();
    init.translation += Vec3::new(10.0, 0.0, -10.0);
    let fit = fit_pose(&b.rig, &b.weights, &b.mesh.positions, &b.mesh.faces, &obs, &init, &cfg);
    let je = max(joint_errors(b, &fit, &truth));
    println!("scan without normals, no keypoints, 14 mm off: max joint error {je:.2} mm");
    assert!(je < 8.0, "normal-less fit: {je}");
}

#[test]
fn track_sequence_follows_real_motion_of_a_reshaped_clothed_subject() {
    let b = model();
    let cfg = TrackingConfig { peak_frames: 3, ..config() };
    // 5 frames of CMU 01_01 at 30 fps (every 6th: 5 Hz), on a subject 6 mm thicker than the
    // template except for the hands (same skeleton, so the keypoints stay the rig's joints) wearing a
    // 20 mm "garment" over the torso.
    let m = bvh();
    let rt = Retarget::new(&b.rig, &m, &JointMap::cmu_mb(), &asset("cmu/01_01.bvh")).unwrap();
    let frames: Vec<usize> =
        resample_frames(m.num_frames(), m.fps(), 30.0).into_iter().skip(40).step_by(6).take(5).collect();
    let poses = rt.poses(&b.rig, &m, &frames);
    let hands: Vec<usize> =
        (0..b.rig.len()).filter(|&j| ["Hand", "Thumb", "Finger"].iter().any(|k| b.rig.names[j].contains(k))).collect();
    let subject: Vec<Vec3> = (0..b.mesh.num_vertices())
        .zip(b.mesh.vertex_normals())
        .map(|(v, n)| {
            let hand: f32 = b.weights.of(v).filter(|(j, _)| hands.contains(j)).map(|(_, w)| w).sum();
            b.mesh.positions[v] + n * 6.0 * (1.0 - hand)
        })
        .collect();
    let torso = torso_weight(b);
    let mut rng = Rng::new(6);
    let mut truths = Vec::new();
    let mut scans = Vec::new();
    let mut kps = Vec::new();
    for p in &poses {
        let skin = TriMesh::new(pose_vertices(&b.rig, &b.weights, &subject, p), b.mesh.faces.clone());
        let nv = skin.vertex_normals();
        let outer = TriMesh::new(
            skin.positions.iter().zip(&nv).zip(&torso).map(|((x, n), w)| *x + *n * 20.0 * *w).collect(),
            b.mesh.faces.clone(),
        );
        scans.push(sample_scan(&outer, 20_000, 1.0, &mut rng, holes(b, p)));
        kps.push(keypoints(b, p, 5.0, &[], &mut rng));
        truths.push(outer);
    }
    let obs: Vec<FrameObservation> = scans
        .iter()
        .zip(&kps)
        .map(|((p, nrm), k)| FrameObservation { scan_points: p, scan_normals: Some(nrm), joint_keypoints: k })
        .collect();
    let t = Instant::now();
    let out = track_sequence(&b.rig, &b.weights, &b.mesh, &obs, &[], &cfg, &|_, _, _| {});
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(out.poses.len(), obs.len());
    assert_eq!(out.tracked.len(), obs.len());
    let mut worst_mean = 0.0f32;
    for (i, truth) in truths.iter().enumerate() {
        let bvh = TriangleBvh::new(truth);
        let err: Vec<f32> = bvh.closest_points(&out.tracked[i]).iter().map(|h| h.distance).collect();
        let per_vertex: Vec<f32> = out.tracked[i].iter().zip(&truth.positions).map(|(a, c)| a.distance(*c)).collect();
        let je = max(joint_errors(b, &out.poses[i], &poses[i]));
        println!(
            "track_sequence frame {i}: surface error mean {:.2} mm (per-vertex {:.2} mm), max joint error {je:.1} mm",
            mean(err.iter().copied()),
            mean(per_vertex.iter().copied())
        );
        worst_mean = worst_mean.max(mean(err.iter().copied()));
    }
    println!("track_sequence: {:.2} s for {} frames ({:.2} s/frame)", secs, obs.len(), secs / obs.len() as f64);
    assert!(worst_mean < 2.0, "worst frame mean surface error {worst_mean}");
}

/// `pose_fixed_joints` keep their start rotation exactly, and the pelvis they would otherwise
/// counter-rotate is found from the hip keypoints: from rest, the fit of a pose whose pelvis is
/// turned 15° turns the pelvis, not the zero-length hip joints.
#[test]
fn fixed_hip_joints_keep_their_rotation_and_the_pelvis_turns() {
    let b = model();
    let cfg = config();
    assert_eq!(cfg.pose_fixed_joints, ["LHipJoint", "RHipJoint"]);
    let truth = test_pose(b);
    let posed = TriMesh::new(pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &truth), b.mesh.faces.clone());
    let mut rng = Rng::new(5);
    let (pts, nrm) = sample_scan(&posed, 20_000, 1.0, &mut rng, |_| false);
    let kp = keypoints(b, &truth, 5.0, &[], &mut rng);
    let obs = FrameObservation { scan_points: &pts, scan_normals: Some(&nrm), joint_keypoints: &kp };
    let mut start = initial_pose(&b.rig, &obs);
    let hip = joint(b, "LHipJoint");
    start.rotations[hip] = Vec3::new(0.0, 0.01, 0.0);
    let fit = fit_pose(&b.rig, &b.weights, &b.mesh.positions, &b.mesh.faces, &obs, &start, &cfg);
    assert_eq!(fit.rotations[hip], start.rotations[hip]);
    assert_eq!(fit.rotations[joint(b, "RHipJoint")], start.rotations[joint(b, "RHipJoint")]);
    // The pelvis's world rotation (the root's) within 2° of the truth's 15° turn.
    let err = (geometry::skeleton::axis_angle_to_mat3(fit.rotations[0]).transpose()
        * geometry::skeleton::axis_angle_to_mat3(truth.rotations[0]))
    .to_cols_array();
    let angle = ((err[0] + err[4] + err[8] - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    assert!(angle < 2.0, "pelvis {angle}° from the truth");
}

#[test]
fn the_body_pose_refit_lets_a_sliding_garment_slide() {
    // A clothed rest shape (the torso 15 mm out, as a personalised rest shape is), posed; then
    // the garment — every vertex the torso carries — hung 20 mm low and 6 mm forward, as a hem
    // lags a jump. Fitted to that scan from the true pose, the plain pose fit explains the lag by
    // moving the spine; the body-pose refit explains it by the garment's translation.
    let b = model();
    let cfg = config();
    let truth = test_pose(b);
    let torso = torso_weight(b);
    let rest_normals = b.mesh.vertex_normals();
    let clothed: Vec<Vec3> =
        b.mesh.positions.iter().zip(&rest_normals).zip(&torso).map(|((p, n), w)| *p + *n * 15.0 * *w).collect();
    let clothing: Vec<bool> = torso.iter().map(|&w| w > 0.5).collect();
    let lag = Vec3::new(0.0, -20.0, 6.0);
    let posed = pose_vertices(&b.rig, &b.weights, &clothed, &truth);
    let scanned = TriMesh::new(
        posed.iter().zip(&clothing).map(|(p, &c)| if c { *p + lag } else { *p }).collect(),
        b.mesh.faces.clone(),
    );
    let mut rng = Rng::new(11);
    let (pts, nrm, kp) = scan_and_keypoints(b, &scanned, &truth, &[], &mut rng);
    let obs = FrameObservation { scan_points: &pts, scan_normals: Some(&nrm), joint_keypoints: &kp };
    let rest = TriMesh::new(clothed.clone(), b.mesh.faces.clone());
    let spine: Vec<usize> = ["LowerBack", "Spine", "Spine1", "Neck"].iter().map(|n| joint(b, n)).collect();
    let spine_error = |p: &Pose| {
        let e = joint_errors(b, p, &truth);
        max(spine.iter().map(|&j| e[j]))
    };
    let torso_error = |p: &Pose| {
        let v = pose_vertices(&b.rig, &b.weights, &clothed, p);
        mean((0..v.len()).filter(|&i| clothing[i]).map(|i| v[i].distance(posed[i])))
    };
    let plain = fit_pose(&b.rig, &b.weights, &clothed, &b.mesh.faces, &obs, &truth, &cfg.refit());
    let (refit, _) = refit_body_pose(&b.rig, &b.weights, &rest, &obs, &truth, &clothing, &cfg);
    println!(
        "garment hung {lag}: spine joints' max error plain {:.2} mm, refit {:.2} mm; torso vertices plain {:.2}, refit {:.2} mm",
        spine_error(&plain),
        spine_error(&refit),
        torso_error(&plain),
        torso_error(&refit)
    );
    assert!(spine_error(&refit) < 4.0, "refit: spine joint error {}", spine_error(&refit));
    assert!(torso_error(&refit) < 2.5, "refit: torso vertex error {}", torso_error(&refit));
    assert!(spine_error(&plain) > spine_error(&refit) + 3.0, "the plain fit does not follow the garment here");
}

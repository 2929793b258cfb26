//! The kinematic body model on the real MakeHuman body and CMU 01_01, against an independent
//! numpy implementation of the same retargeting (`data/pose-01_01.json`, mm) and analytic facts.

mod common;

use common::{asset, body, bvh};
use geometry::Vec3;
use geometry::lbs::{inverse_lbs, lbs, pose_vertices, pose_vertices_batch, skinning_transforms, unpose_vertices_batch};
use geometry::retarget::{JointMap, RestAlignment, Retarget};
use geometry::skeleton::{Pose, forward_kinematics};
use serde_json::Value;

fn reference() -> Value {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/pose-01_01.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn vec3(v: &Value) -> Vec3 {
    Vec3::new(v[0].as_f64().unwrap() as f32, v[1].as_f64().unwrap() as f32, v[2].as_f64().unwrap() as f32)
}

#[test]
fn body_model_has_the_makehuman_sizes_in_millimetres() {
    let b = body();
    assert_eq!(b.mesh.num_vertices(), 13_380);
    assert_eq!(b.mesh.faces.len(), 2 * 13_378);
    assert_eq!(b.vertex_to_source, (0..13_380).collect::<Vec<u32>>(), "body is a contiguous prefix");
    assert_eq!(b.rig.len(), 31);
    assert_eq!(b.rig.names[0], "Hips");
    assert_eq!(b.pose_dim(), 90);
    let h = b.height_mm();
    // The default MakeHuman body is about 1.7 m tall once decimetres are converted.
    assert!((1500.0..1900.0).contains(&h), "height {h} mm");
    for v in 0..b.weights.num_vertices() {
        let s: f32 = b.weights.of(v).map(|(_, w)| w).sum();
        assert!((s - 1.0).abs() < 1e-5 && b.weights.of(v).count() <= 8);
    }
}

#[test]
fn rest_pose_lbs_reproduces_the_template_exactly() {
    let b = body();
    let out = pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &Pose::rest(b.rig.len()));
    let worst = out.iter().zip(&b.mesh.positions).map(|(a, c)| (*a - *c).abs().max_element()).fold(0.0f32, f32::max);
    assert!(worst == 0.0, "rest-pose LBS moved a vertex by {worst} mm");
}

#[test]
fn joints_and_posed_body_match_the_independent_reference() {
    let (b, m, r) = (body(), bvh(), reference());
    // The reference implements the notes' alignment (minimal rotations).
    let rt = Retarget::with_alignment(&b.rig, &m, &JointMap::cmu_mb(), &asset("cmu/01_01.bvh"), RestAlignment::Minimal)
        .unwrap();
    // Leg-length scale ≈ 0.548 dm (54.8 mm) per BVH unit, as the notes measured.
    assert!((rt.scale - 54.8).abs() < 0.5, "scale {}", rt.scale);
    let names: Vec<&str> = r["joint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    let mut worst_joint = 0.0f32;
    for (k, f) in r["frames"].as_array().unwrap().iter().enumerate() {
        let f = f.as_u64().unwrap() as usize;
        let fk = forward_kinematics(&b.rig, &rt.pose(&b.rig, &m, f));
        for (i, name) in names.iter().enumerate() {
            let j = b.rig.index(name).unwrap();
            worst_joint = worst_joint.max((fk.positions[j] - vec3(&r["joints"][k][i])).length());
        }
    }
    println!("max joint distance to reference: {worst_joint:.4} mm");
    assert!(worst_joint < 0.01, "joints differ from the reference by {worst_joint} mm");
    let f = r["posed_frame"].as_u64().unwrap() as usize;
    let posed = pose_vertices(&b.rig, &b.weights, &b.mesh.positions, &rt.pose(&b.rig, &m, f));
    let refv = r["posed_body_vertices"].as_array().unwrap();
    assert_eq!(refv.len(), posed.len());
    let errs: Vec<f32> = posed.iter().zip(refv).map(|(p, q)| (*p - vec3(q)).length()).collect();
    let (max, mean) = (errs.iter().cloned().fold(0.0, f32::max), errs.iter().sum::<f32>() / errs.len() as f32);
    println!("frame {f} body vertices vs reference: mean {mean:.4} mm, max {max:.4} mm");
    assert!(max < 0.01 && mean < 0.005, "mean {mean} max {max}");
}

/// The elbows' out-of-plane angle over the clip (degrees, per frame and arm): the forearm's
/// direction in its upper arm's frame against the rig's rest elbow plane.
fn elbow_off_rest_plane(b: &geometry::body::BodyModel, m: &geometry::bvh::Bvh, rt: &Retarget) -> Vec<f32> {
    let mut off = Vec::new();
    for side in ["Left", "Right"] {
        let [a, e, h] = ["Arm", "ForeArm", "Hand"].map(|n| b.rig.index(&format!("{side}{n}")).unwrap());
        let (u, v) = ((b.rig.rest[e] - b.rig.rest[a]).normalize(), (b.rig.rest[h] - b.rig.rest[e]).normalize());
        let normal = u.cross(v).normalize();
        for f in (0..m.num_frames()).step_by(7) {
            let fk = forward_kinematics(&b.rig, &rt.pose(&b.rig, m, f));
            let d = (fk.rotations[a].transpose() * (fk.positions[h] - fk.positions[e])).normalize();
            off.push(normal.dot(d).clamp(-1.0, 1.0).asin().to_degrees());
        }
    }
    off
}

#[test]
fn the_hinged_alignment_bends_the_elbows_in_the_meshs_rest_plane() {
    let (b, m) = (body(), bvh());
    let path = asset("cmu/01_01.bvh");
    let hinged = Retarget::new(&b.rig, &m, &JointMap::cmu_mb(), &path).unwrap();
    let minimal = Retarget::with_alignment(&b.rig, &m, &JointMap::cmu_mb(), &path, RestAlignment::Minimal).unwrap();
    let names: Vec<&str> = hinged.hinges.iter().map(|&j| b.rig.names[j].as_str()).collect();
    assert_eq!(names, ["LeftArm", "RightArm"], "the elbows are the clip's hinges (knees straight at rest)");
    // Same bone directions, so the same joints at the bones' ends; only the joints the hands carry
    // besides their bone (thumbs, fingers) follow the hands' roll.
    let carried = |mut j: usize| {
        while let Some(p) = b.rig.parents[j] {
            if b.rig.names[p].ends_with("Hand") {
                return true;
            }
            j = p;
        }
        false
    };
    let (mut worst, mut carried_worst) = (0.0f32, 0.0f32);
    for f in (0..m.num_frames()).step_by(97) {
        let (p, q) = (
            forward_kinematics(&b.rig, &hinged.pose(&b.rig, &m, f)),
            forward_kinematics(&b.rig, &minimal.pose(&b.rig, &m, f)),
        );
        for j in 0..b.rig.len() {
            let d = (p.positions[j] - q.positions[j]).length();
            if carried(j) { carried_worst = carried_worst.max(d) } else { worst = worst.max(d) }
        }
    }
    println!("joint positions: bone ends {worst:.4} mm apart, the hands' other joints {carried_worst:.2} mm");
    assert!(worst < 1e-2, "joint positions differ by {worst} mm");
    let rms = |v: &[f32]| (v.iter().map(|x| x * x).sum::<f32>() / v.len() as f32).sqrt();
    let (h, n) = (elbow_off_rest_plane(&b, &m, &hinged), elbow_off_rest_plane(&b, &m, &minimal));
    let h_max = h.iter().fold(0.0f32, |a, x| a.max(x.abs()));
    println!("elbow out of the rest plane: hinged rms {:.3}° max {h_max:.3}°, minimal rms {:.2}°", rms(&h), rms(&n));
    assert!(h_max < 1.0, "the hinged elbow leaves the rest plane by {h_max}°");
    assert!(rms(&n) > 10.0, "the minimal alignment's elbow was expected sideways: {}°", rms(&n));
}

#[test]
fn posed_limb_directions_agree_with_the_bvh_own_kinematics() {
    let (b, m) = (body(), bvh());
    let rt = Retarget::new(&b.rig, &m, &JointMap::cmu_mb(), &asset("cmu/01_01.bvh")).unwrap();
    let limbs = [
        ("LeftUpLeg", "LeftLeg"),
        ("LeftLeg", "LeftFoot"),
        ("RightUpLeg", "RightLeg"),
        ("RightLeg", "RightFoot"),
        ("LeftArm", "LeftForeArm"),
        ("LeftForeArm", "LeftHand"),
        ("RightArm", "RightForeArm"),
        ("RightForeArm", "RightHand"),
    ];
    let mut worst = 0.0f32;
    for f in (0..m.num_frames()).step_by(97) {
        let fk = forward_kinematics(&b.rig, &rt.pose(&b.rig, &m, f));
        let bp = m.joint_positions(f);
        for (a, c) in limbs {
            let (ra, rc) = (b.rig.index(a).unwrap(), b.rig.index(c).unwrap());
            let (ba, bc) = (m.joint_index(a).unwrap(), m.joint_index(c).unwrap());
            let d_rig = (fk.positions[rc] - fk.positions[ra]).normalize();
            let d_bvh = (bp[bc] - bp[ba]).normalize();
            worst = worst.max(d_rig.dot(d_bvh).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    println!("worst limb direction error: {worst:.4}°");
    assert!(worst < 0.1, "limb direction error {worst}°");
}

#[test]
fn inverse_lbs_undoes_lbs_on_real_frames() {
    let (b, m) = (body(), bvh());
    let rt = Retarget::new(&b.rig, &m, &JointMap::cmu_mb(), &asset("cmu/01_01.bvh")).unwrap();
    let poses = rt.poses(&b.rig, &m, &[0, 700, 1400, 2100, 2751]);
    let posed = pose_vertices_batch(&b.rig, &b.weights, &b.mesh.positions, &poses);
    let back = unpose_vertices_batch(&b.rig, &b.weights, &posed, &poses);
    let mut worst = 0.0f32;
    for frame in &back {
        for (p, q) in frame.iter().zip(&b.mesh.positions) {
            worst = worst.max((*p - *q).length());
        }
    }
    println!("inverse LBS ∘ LBS max error: {worst:.5} mm");
    assert!(worst < 0.01, "{worst} mm");
    // The single-frame functions agree with the batch.
    let fk = forward_kinematics(&b.rig, &poses[2]);
    let t = skinning_transforms(&b.rig, &fk);
    assert_eq!(lbs(&b.mesh.positions, &b.weights, &t), posed[2]);
    assert_eq!(inverse_lbs(&posed[2], &b.weights, &t), back[2]);
}

/// Midpoint subdivision: V + E vertices, 4F faces, midpoints exact, weights normalised, UV
/// indices valid.
#[test]
fn subdivided_body_has_midpoints_and_blended_weights() {
    let b = common::body();
    let s = b.subdivided();
    let edges = b.mesh.edges().len();
    assert_eq!(s.mesh.num_vertices(), b.mesh.num_vertices() + edges);
    assert_eq!(s.mesh.faces.len(), 4 * b.mesh.faces.len());
    assert_eq!(s.uv.face_uvs.len(), s.mesh.faces.len());
    assert_eq!(s.weights.num_vertices(), s.mesh.num_vertices());
    // The first split edge of face 0: its midpoint vertex.
    let [a, c] = [b.mesh.faces[0][0] as usize, b.mesh.faces[0][1] as usize];
    let m = s.mesh.faces[0][1] as usize;
    assert!((s.mesh.positions[m] - (b.mesh.positions[a] + b.mesh.positions[c]) * 0.5).length() < 1e-4);
    for v in 0..s.mesh.num_vertices() {
        let total: f32 = s.weights.of(v).map(|(_, w)| w).sum();
        assert!((total - 1.0).abs() < 1e-5, "vertex {v}: weights sum to {total}");
    }
    assert!(s.uv.face_uvs.iter().flatten().all(|&t| (t as usize) < s.uv.uvs.len()));
}

#[test]
fn a_bvh_whose_joints_do_not_map_onto_the_rig_is_refused_naming_them() {
    let b = body();
    let path = asset("cmu/01_01.bvh");
    let text = std::fs::read_to_string(&path).unwrap();
    let renamed = text.replace("JOINT LeftHand\n", "JOINT L_Hand\n").replace("JOINT RightFoot\n", "JOINT R_Foot\n");
    assert_ne!(renamed, text, "the clip names its joints as expected");
    let other = geometry::bvh::Bvh::parse(&renamed, std::path::Path::new("other.bvh")).unwrap();
    let e =
        Retarget::new(&b.rig, &other, &JointMap::cmu_mb(), std::path::Path::new("other.bvh")).unwrap_err().to_string();
    assert!(
        e.contains("other.bvh") && e.contains("LeftHand") && e.contains("RightFoot") && e.contains("2 of the rig's 31"),
        "{e}"
    );
}

/// Longest-edge bisection: one new vertex per split edge, about twice the vertices, every face
/// with a split edge, the surface area kept, and conforming — a T-junction would add boundary
/// edges beyond the two halves of each split boundary edge.
#[test]
fn bisected_body_is_conforming_with_about_twice_the_vertices() {
    let b = common::body();
    let s = b.bisected();
    let (v, nv) = (b.mesh.num_vertices(), s.mesh.num_vertices());
    assert!(nv as f64 > 1.8 * v as f64 && (nv as f64) < 2.3 * v as f64, "{v} → {nv} vertices");
    let area = |m: &geometry::mesh::TriMesh| -> f64 {
        m.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| m.positions[i as usize].as_dvec3());
                0.5 * (b - a).cross(c - a).length()
            })
            .sum()
    };
    assert!((area(&s.mesh) / area(&b.mesh) - 1.0).abs() < 1e-6);
    let boundary = |m: &geometry::mesh::TriMesh| {
        let mut count = std::collections::HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        count.into_iter().filter(|(_, c)| *c == 1).map(|(e, _)| e).collect::<Vec<_>>()
    };
    let before = boundary(&b.mesh);
    // New vertices are the split edges' midpoints: a split boundary edge has one on it.
    let on_edge = |e: &(u32, u32)| {
        let m = (b.mesh.positions[e.0 as usize] + b.mesh.positions[e.1 as usize]) * 0.5;
        s.mesh.positions[v..].iter().any(|p| (*p - m).length() < 1e-5)
    };
    let split_boundary = before.iter().filter(|e| on_edge(e)).count();
    assert_eq!(boundary(&s.mesh).len(), before.len() + split_boundary);
    assert!(s.mesh.faces.len() > b.mesh.faces.len() * 2 - 1);
    assert!(s.uv.face_uvs.iter().flatten().all(|&t| (t as usize) < s.uv.uvs.len()));
    assert_eq!(s.weights.num_vertices(), nv);
}

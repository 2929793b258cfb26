//! The whole two-layer registration (supplementary §1.2–1.4) on short synthetic clips, scored
//! against their ground truth (`gt/`), then fed to the dataset builder; and bad capture folders.
//! Run with `--nocapture` for the report.

use data::AssetPaths;
use data::capture::Capture;
use data::dataset::{DatasetOptions, build_dataset};
use data::registered::RegisteredSequence;
use data::synth::config::SynthConfig;
use data::synth::synthesize;
use geometry::body::BodyModel;
use geometry::spatial::TriangleBvh;
use register::{
    RegisterConfig, Registration, RegistrationReport, SharedTemplates, WholeBody, merge, register, shape_space,
};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use testkit::CapturePreset;

struct Shared {
    _dir: tempfile::TempDir,
    capture: PathBuf,
    out: PathBuf,
    body: BodyModel,
    reg: Registration,
    report: RegistrationReport,
}

/// `c` synthesised into a temporary folder and its `frames` registered with
/// configs/register.toml: (folder, capture, body, config, registration, report).
fn synth_and_register(
    c: &SynthConfig,
    frames: &[usize],
) -> (tempfile::TempDir, PathBuf, BodyModel, RegisterConfig, Registration, RegistrationReport) {
    let dir = tempfile::tempdir().unwrap();
    let capture = dir.path().join("capture");
    let assets = AssetPaths::default();
    synthesize(c, &assets, &capture, &|_, _| {}).unwrap();
    let body = assets.body().unwrap();
    let cfg = RegisterConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/register.toml")).unwrap();
    let cap = Capture::open(&capture).unwrap();
    let space = shape_space(&body, &assets.targets_dir, &assets.rig, &cfg).unwrap();
    let reg = register(&cap, &body, Some(&space), &cfg, frames, None, &|_, _, _| {}).unwrap();
    let report = RegistrationReport::new(&cap, &body, &reg, &cfg).unwrap();
    println!("{}", report.markdown());
    (dir, capture, body, cfg, reg, report)
}

/// Four frames of the default clip, 12 cameras at 160², registered once.
fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let c = CapturePreset::Preview.config("1..5");
        let (dir, capture, body, cfg, reg, report) = synth_and_register(&c, &[0, 1, 2, 3]);
        let out = dir.path().join("registered");
        reg.write(&body, &cfg, &out, &|_, _, _| {}).unwrap();
        report.write(&out).unwrap();
        Shared { _dir: dir, capture, out, body, reg, report }
    })
}

/// A capture other than the default (the suite's slim, taller subject of
/// `scripts/bench-register-suite.sh`: 12 frames of the default clip in 24 cameras at 160²)
/// meets the project's targets (the seed states no accuracy targets) — clothing ≤ 3 mm from the true garment, the inner layer ≤ 5 mm
/// from the true body under the clothing, no clothing vertex within ε — with a margin.
#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn a_slim_taller_subject_meets_the_project_targets_with_a_margin() {
    let mut c = CapturePreset::Preview.config("1..13");
    c.cameras.per_ring = 8; // 24 cameras
    c.subject.shape = [
        ("universal-male-young-averagemuscle-minweight", 0.7),
        ("male-young-averagemuscle-averageweight-maxheight", 0.5),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let frames: Vec<usize> = (0..12).collect();
    let (_dir, _, _, _, reg, report) = synth_and_register(&c, &frames);
    let a = report.accuracy.as_ref().expect("a synthetic capture is scored");
    // Stage 0 found the subject's height (truth 0.5) from the bone lengths.
    let height = reg.body_shape.iter().find(|(n, _)| n.ends_with("maxheight")).map(|(_, w)| *w).unwrap();
    assert!((height - 0.5).abs() < 0.15, "height weight {height}");
    assert!(a.clothing_surface_error_mm.mean <= 2.6, "clothing {:?} (target 3)", a.clothing_surface_error_mm);
    // Measured 1.95 / 4.44 mm at commit c43211e (4.10 on the capture before the hinged retargeting).
    assert!(a.inner_under_clothing_error_mm.mean <= 4.7, "inner {:?} (target 5)", a.inner_under_clothing_error_mm);
    assert_eq!(report.penetrating_vertices, 0, "{:?}", report.per_frame_penetrating_vertices);
}

/// Mean distance (mm) of the clothing layer's boundary vertices to the true garment over the
/// registered frames.
fn rim_distance(reg: &Registration, gt: &RegisteredSequence) -> f32 {
    let boundary: Vec<usize> = reg.clothing_template.boundary_loops.iter().flatten().map(|&v| v as usize).collect();
    let mut d = Vec::new();
    for (i, &f) in reg.frames.iter().enumerate() {
        let [_, garment] = gt.frame_meshes(f).unwrap();
        let points: Vec<_> = boundary.iter().map(|&v| reg.clothing[i][v]).collect();
        d.extend(TriangleBvh::new(&garment).closest_points(&points).iter().map(|h| h.distance));
    }
    d.iter().sum::<f32>() / d.len() as f32
}

/// A garment 30 mm loose stands off the body at its hem, cuffs and collar, where the
/// single-layer surface ramps down under it and is labelled clothing there too: the clothing
/// registration's region is trimmed at the rim (`clothing.rim_rings`), so the clothing layer's
/// boundary comes off the body under the rim onto the garment (on a 40-frame capture 26 mm from
/// the garment without the trim, BENCHMARKS.md). Its last centimetres hang free of the body past
/// where the trimmed region ends, and each frame's boundary is then extended to where the views
/// still see the garment (`clothing.extend_max_mm`). Registered with the defaults, without the
/// trim, and without the extension.
#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn a_loose_garments_rim_is_registered_on_the_garment() {
    let mut c = CapturePreset::Preview.config("1..5");
    c.garment.looseness_mm = 30.0;
    let frames = [0, 1, 2, 3];
    let (_dir, capture, body, cfg, reg, report) = synth_and_register(&c, &frames);
    assert!(cfg.clothing.rim_rings > 0);
    // The region is the labels less a rim.
    for (labels, region) in reg.labels.iter().zip(&reg.regions) {
        assert!(labels.iter().zip(region).all(|(l, r)| *l || !*r), "the region reaches past the labels");
    }
    assert!(report.per_frame_rim_trimmed.iter().all(|&t| t > 0), "{:?}", report.per_frame_rim_trimmed);
    // The same capture without the trim.
    let mut off = cfg.clone();
    off.clothing.rim_rings = 0;
    let assets = AssetPaths::default();
    let cap = Capture::open(&capture).unwrap();
    let space = shape_space(&body, &assets.targets_dir, &assets.rig, &off).unwrap();
    let untrimmed = register(&cap, &body, Some(&space), &off, &frames, None, &|_, _, _| {}).unwrap();
    assert_eq!(untrimmed.regions, untrimmed.labels);
    let untrimmed_report = RegistrationReport::new(&cap, &body, &untrimmed, &off).unwrap();
    // Against the true garment: the boundary, and every clothing vertex.
    let gt = RegisteredSequence::open_header(&capture.join("gt")).unwrap();
    let (rim, rim0) = (rim_distance(&reg, &gt), rim_distance(&untrimmed, &gt));
    let surface = |r: &RegistrationReport| r.accuracy.as_ref().unwrap().clothing_surface_error_mm.mean;
    let (cloth, cloth0) = (surface(&report), surface(&untrimmed_report));
    println!("boundary {rim0:.2} → {rim:.2} mm from the garment, clothing {cloth0:.2} → {cloth:.2} mm");
    assert!(
        rim <= 20.0 && rim <= rim0 - 5.0,
        "the trim left the boundary {rim:.2} mm from the garment ({rim0:.2} without it)"
    );
    assert!(cloth <= cloth0 - 0.3, "clothing {cloth:.2} mm with the trim, {cloth0:.2} without");
    assert_eq!(report.penetrating_vertices, 0, "{:?}", report.per_frame_penetrating_vertices);

    // Without the extension: the true garment's hem, cuffs and collar farther from the layer,
    // its vertices as near the garment.
    assert!(cfg.clothing.extend_max_mm > 0.0);
    let mut short = cfg.clone();
    short.clothing.extend_max_mm = 0.0;
    let unextended = register(&cap, &body, Some(&space), &short, &frames, None, &|_, _, _| {}).unwrap();
    let short_report = RegistrationReport::new(&cap, &body, &unextended, &short).unwrap();
    assert!(short_report.per_frame_rim_extension_mm.iter().all(|&e| e == 0.0));
    assert!(report.per_frame_rim_extension_mm.iter().all(|&e| e > 2.0), "{:?}", report.per_frame_rim_extension_mm);
    let gap = |r: &RegistrationReport| r.accuracy.as_ref().unwrap().garment_rim_gap_mm.mean;
    let (gap, gap1, cloth1) = (gap(&report), gap(&short_report), surface(&short_report));
    println!("garment's rim → layer {gap1:.2} → {gap:.2} mm, clothing → garment {cloth1:.2} → {cloth:.2} mm");
    assert!(gap <= gap1 - 2.0, "the extension left the garment's rim {gap:.2} mm from the layer ({gap1:.2} without)");
    assert!(cloth <= cloth1 + 0.3, "clothing {cloth:.2} mm with the extension, {cloth1:.2} without");
}

#[test]
fn registration_is_scored_against_the_ground_truth() {
    let s = shared();
    let a = s.report.accuracy.as_ref().expect("a synthetic capture is scored");
    // The bounds below are what the pipeline reaches on this small clip (12 cameras at 160²;
    // measured 2.3, 0.985, 3.4, 8.4 vs 20.3) with a margin, so that a regression fails; the
    // project's accuracy targets (the seed states none) are reported (README), not asserted —
    // its clearance target is.
    // Stage 1: the tracked surface lies on the observed outer surface.
    assert!(a.single_layer_error_mm.mean <= 3.0, "single layer {:?}", a.single_layer_error_mm);
    // Stage 2: the MRF fills the undetermined vertices and cleans the vote.
    let g = a.segmentation_accuracy;
    assert!(g.undetermined > 0.05 && g.mrf >= 0.97 && g.mrf > g.vote + 0.05, "{g:?}");
    // Stages 3–5: the clothing layer follows the garment (errors concentrate at the hems, where
    // the single-layer surface bridges garment and skin).
    assert!(a.clothing_surface_error_mm.mean <= 4.5, "clothing {:?}", a.clothing_surface_error_mm);
    // The same clothing against the same garment points: never nearer than the surface (a point
    // is no closer to one point of a surface than to the surface), farther by the drift.
    let (corr, surf) = (&a.clothing_correspondence_error_mm, &a.clothing_surface_error_mm);
    println!("clothing correspondence {corr:?} vs surface {surf:?}");
    assert!(corr.mean.is_finite() && corr.mean > surf.mean && corr.p95 >= surf.p95, "{corr:?} vs {surf:?}");
    // The drift as the printed pattern sees it: a registration that slides unwraps the garment
    // texture off by texels (the ground truth scores 0: train/tests/inverse.rs).
    let drift = &a.clothing_texture_drift_texels;
    println!("clothing texture drift {drift:?}");
    assert!(drift.mean > 0.1 && drift.p95 >= drift.mean && drift.p95.is_finite(), "{drift:?}");
    // Stages 6–7: under the clothing the inner layer is far closer to the body than the single
    // layer is; elsewhere it stays on the tracked surface.
    let (inner, single) = (a.inner_under_clothing_error_mm.mean, a.single_layer_as_inner_under_clothing_mm.mean);
    assert!(inner <= 12.0 && inner < single - 6.0, "inner {inner} vs single layer {single}");
    assert!(a.inner_visible_error_mm.mean <= a.single_layer_vs_visible_body_mm.mean + 3.0, "{a:?}");
    // The ε clearance holds for every clothing vertex (the project's target): the inner layer gave
    // way to the observed clothing, the clothing to the inner layer where it is unobserved or
    // on its boundary rings, or where the solve left it closer.
    assert_eq!(s.report.penetrating_vertices, 0, "{:?}", s.report.per_frame_penetrating_vertices);
    assert_eq!(s.report.per_frame_penetrating_vertices.len(), 4);
    for c in &s.report.per_frame_clearance {
        assert!(c.cleared >= c.solved_penetrating && c.observed_penetrating <= c.solved_penetrating, "{c:?}");
    }
}

#[test]
fn registered_sequence_is_written_and_builds_a_dataset() {
    let s = shared();
    let seq = RegisteredSequence::open(&s.out).unwrap();
    assert_eq!(seq.num_frames(), 4);
    assert_eq!(seq.capture_frames, vec![0, 1, 2, 3]);
    assert_eq!(seq.garment.mesh.num_vertices(), s.reg.clothing_template.mesh.num_vertices());
    // The garment template is a sub-mesh of the body topology with the body's UVs and weights.
    assert!(seq.garment_to_body.iter().all(|&b| (b as usize) < s.body.mesh.num_vertices()));
    assert_eq!(seq.garment_vertices(2).unwrap(), s.reg.clothing[2]);
    for f in ["report.json", "report.md", "register.json", "labels/000003.json", "tracked/000003.ply"] {
        assert!(s.out.join(f).is_file(), "{f}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.out.join("report.json")).unwrap()).unwrap();
    for key in [
        "clothing_surface_error_mm",
        "garment_rim_gap_mm",
        "clothing_correspondence_error_mm",
        "clothing_texture_drift_texels",
        "inner_under_clothing_error_mm",
        "inner_visible_error_mm",
        "single_layer_error_mm",
    ] {
        assert!(report[key]["mean"].as_f64().is_some() && report[key]["p95"].as_f64().is_some(), "{key}");
    }
    assert!(report["segmentation_accuracy"]["vote"].is_f64() && report["segmentation_accuracy"]["mrf"].is_f64());
    assert!(report["penetrating_vertices"].is_u64() && report["seconds_per_frame"].as_f64().unwrap() > 0.0);
    // The dataset builder reads the registration like the ground truth.
    let cap = Capture::open(&s.capture).unwrap();
    let opts =
        DatasetOptions { geometry_size: 32, texture_size: 32, ao_size: 16, ao_rays: 4, ..DatasetOptions::default() };
    let m = build_dataset(&cap, &seq, "registration", &opts, &s.out.join("dataset"), &|_, _| {}).unwrap();
    assert_eq!(m.frames.len(), 4);
}

#[test]
fn skeleton_is_personalised_from_the_keypoints() {
    let s = shared();
    let gt = RegisteredSequence::open_header(&s.capture.join("gt")).unwrap();
    // The subject's shoulders are wider than the template's (synth shape target): the clavicle
    // bones are 9.3 mm longer in the ground-truth rig.
    let bone = |rig: &geometry::rig::Rig, j: &str| {
        let c = rig.index(j).unwrap();
        (rig.rest[c] - rig.rest[rig.parents[c].unwrap()]).length()
    };
    let joint_error = |rig: &geometry::rig::Rig| {
        rig.rest.iter().zip(&gt.rig.rest).map(|(a, b)| (*a - *b).length()).sum::<f32>() / rig.len() as f32
    };
    for j in ["LeftArm", "RightArm"] {
        let (template, truth) = (bone(&s.body.rig, j), bone(&gt.rig, j));
        assert!(truth - template > 8.0, "{j}: template {template}, truth {truth}");
    }
    // Four frames are too few to measure a bone (`skeleton.min_frames` = 10; each length would
    // carry a ~3.5 mm standard error): the template rig is kept. The estimator itself is tested
    // in register::skeleton_fit; on the 120-frame capture it takes the clavicles
    // (README).
    assert!(s.reg.bones.is_empty(), "{:?}", s.reg.bones);
    assert_eq!(s.reg.rig, s.body.rig);
    let a = s.report.accuracy.as_ref().unwrap();
    assert!((a.rig_joint_error_mm.mean as f32 - joint_error(&s.reg.rig)).abs() < 1e-3);
    // Measured anyway (no frame minimum, no significance test), the clavicles' lengths from the
    // capture's keypoints lie within three standard errors of the truth.
    let cap = Capture::open(&s.capture).unwrap();
    let kp: Vec<Vec<Option<geometry::Vec3>>> = (0..4)
        .map(|t| {
            let k = cap.read_keypoints3d(t).unwrap();
            s.body.rig.names.iter().map(|n| cap.meta.keypoint_names.iter().position(|k| k == n).map(|i| k[i])).collect()
        })
        .collect();
    let refs: Vec<&[Option<geometry::Vec3>]> = kp.iter().map(|k| k.as_slice()).collect();
    let any = register::skeleton_fit::SkeletonConfig { min_frames: 3, significance: 0.0, ..Default::default() };
    let (rig, bones) = register::skeleton_fit::personalise_rig(&s.body.rig, &refs, &any);
    for j in ["LeftArm", "RightArm"] {
        let b = bones.iter().find(|b| b.joint == j).unwrap();
        let truth = bone(&gt.rig, j);
        assert!((bone(&rig, j) - truth).abs() < 3.0 * b.stderr_mm, "{b:?} (truth {truth})");
    }
    // The written sequence carries the personalised rig.
    assert_eq!(RegisteredSequence::open_header(&s.out).unwrap().rig, s.reg.rig);
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn parts_share_templates_and_merge_into_one_sequence() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let cap = Capture::open(&s.capture).unwrap();
    let mut cfg =
        RegisterConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/register.toml")).unwrap();
    // Chains of 2 capture frames: the parts below start where chains do.
    cfg.tracking.chain_frames = 2;
    let t = SharedTemplates::read(&s.out, &s.body, cfg.clothing.rim_rings).unwrap();
    assert_eq!(t.rim_depths.as_ref(), Some(&s.reg.rim_depths));
    // Read back exactly as stage 3 and 6 made them.
    assert_eq!(t.clothing.to_body, s.reg.clothing_template.to_body);
    assert_eq!(t.clothing.mesh.faces, s.reg.clothing_template.mesh.faces);
    assert_eq!(t.clothing.boundary_loops, s.reg.clothing_template.boundary_loops);
    assert_eq!(t.rig, s.reg.rig);
    assert_eq!(t.rest, s.reg.tracking.rest);
    let close = |a: &[geometry::Vec3], b: &[geometry::Vec3]| a.iter().zip(b).all(|(p, q)| (*p - *q).length() < 1e-3);
    assert!(
        close(&t.inner_template, &s.reg.inner_template)
            && close(&t.clothing.mesh.positions, &s.reg.clothing_template.mesh.positions)
    );
    // Two more parts with the first one's templates, frames 2..4 and 0..2.
    let mut parts = Vec::new();
    for (name, frames) in [("b", [2usize, 3]), ("c", [0, 1])] {
        let reg = register(&cap, &s.body, None, &cfg, &frames, Some(&t), &|_, _, _| {}).unwrap();
        assert_eq!(reg.clothing_template.to_body, s.reg.clothing_template.to_body);
        assert_eq!(reg.template_frame, None);
        let out = dir.path().join(name);
        reg.write(&s.body, &cfg, &out, &|_, _, _| {}).unwrap();
        let report = RegistrationReport::new(&cap, &s.body, &reg, &cfg).unwrap();
        let a = report.accuracy.unwrap();
        // As accurate as the part that estimated the templates (same bounds as above).
        assert!(a.clothing_surface_error_mm.mean <= 4.5, "{name}: clothing {:?}", a.clothing_surface_error_mm);
        assert!(a.inner_under_clothing_error_mm.mean <= 12.0, "{name}: inner {:?}", a.inner_under_clothing_error_mm);
        parts.push(out);
    }
    // Parts overlapping in capture frames, or with their own templates, do not merge.
    let err = merge(&[s.out.clone(), parts[0].clone()], &dir.path().join("bad")).unwrap_err().to_string();
    assert!(err.contains("capture frame 2 is registered here and in"), "{err}");
    let own = register(
        &cap,
        &s.body,
        None,
        &RegisterConfig { whole_body: WholeBody::Tracked, template_frame: Some(1), ..cfg.clone() },
        &[0, 1],
        None,
        &|_, _, _| {},
    )
    .unwrap();
    own.write(&s.body, &cfg, &dir.path().join("own"), &|_, _, _| {}).unwrap();
    let err = merge(&[parts[0].clone(), dir.path().join("own")], &dir.path().join("bad2")).unwrap_err().to_string();
    assert!(err.contains("differs from") && err.contains("--templates"), "{err}");
    // c then b: capture frames 0..4 in order, every frame's meshes as its part wrote them.
    let merged = dir.path().join("merged");
    assert_eq!(merge(&[parts[1].clone(), parts[0].clone()], &merged).unwrap(), 4);
    let seq = RegisteredSequence::open(&merged).unwrap();
    assert_eq!(seq.capture_frames, vec![0, 1, 2, 3]);
    let b = RegisteredSequence::open(&parts[0]).unwrap();
    assert_eq!(seq.garment_vertices(3).unwrap(), b.garment_vertices(1).unwrap());
    assert_eq!(seq.body_vertices(2).unwrap(), b.body_vertices(0).unwrap());
    assert_eq!(seq.poses[3], b.poses[1]);
    assert!(merged.join("labels/000003.json").is_file() && merged.join("merge.json").is_file());
    // The merged parts are the registration of all four frames with the same templates in one
    // process, byte for byte (but for its report, which has timings, and merge.json).
    let whole = register(&cap, &s.body, None, &cfg, &[0, 1, 2, 3], Some(&t), &|_, _, _| {}).unwrap();
    assert_eq!(whole.rim_depths, s.reg.rim_depths);
    whole.write(&s.body, &cfg, &dir.path().join("whole"), &|_, _, _| {}).unwrap();
    let files = |root: &Path| -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
        walk(root)
            .into_iter()
            .filter(|p| !["merge.json", data::staging::STAMP].contains(&p.file_name().unwrap().to_str().unwrap()))
            .map(|p| {
                let bytes = std::fs::read(&p).unwrap();
                (p.strip_prefix(root).unwrap().to_path_buf(), bytes)
            })
            .collect()
    };
    let (a, b) = (files(&merged), files(&dir.path().join("whole")));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(bytes == &b[name], "{} differs from the unsplit registration's", name.display());
    }
    // …and builds one dataset.
    let opts =
        DatasetOptions { geometry_size: 32, texture_size: 32, ao_size: 16, ao_rays: 4, ..DatasetOptions::default() };
    let m = build_dataset(&cap, &seq, "registration", &opts, &merged.join("dataset"), &|_, _| {}).unwrap();
    assert_eq!(m.frames.len(), 4);
}

/// Every file under `root`.
fn walk(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(root).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() { out.extend(walk(&p)) } else { out.push(p) }
    }
    out
}

#[test]
fn bad_captures_give_clear_errors() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let cfg = RegisterConfig { whole_body: WholeBody::Tracked, ..RegisterConfig::default() };
    let run = |cap: &Path, frames: &[usize]| {
        let c = Capture::open(cap).map_err(|e| e.to_string())?;
        register(&c, &s.body, None, &cfg, frames, None, &|_, _, _| {}).map(|_| ()).map_err(|e| e.to_string())
    };
    // Frames past the capture.
    let err = run(&s.capture, &[2, 3, 4]).unwrap_err();
    assert!(err.contains("capture.json") && err.contains("frame 4 is past the capture's 4 frames"), "{err}");
    // A scan with no points.
    let broken = dir.path().join("empty-scan");
    geometry::io::copy_dir(&s.capture, &broken).unwrap();
    geometry::ply::write_ply(&broken.join("scans/000001.ply"), &[], None, &[]).unwrap();
    let err = run(&broken, &[0, 1]).unwrap_err();
    assert!(err.contains("scans/000001.ply") && err.contains("no points"), "{err}");
    // A camera that sees nothing: cam00 turned to look away from the subject.
    let broken = dir.path().join("blind-camera");
    geometry::io::copy_dir(&s.capture, &broken).unwrap();
    let path = broken.join("cameras.json");
    let mut cams: Vec<geometry::camera::Camera> =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let c = cams[0].centre();
    cams[0] = geometry::camera::Camera::look_at(
        &cams[0].name,
        c,
        c * 2.0,
        geometry::Vec3::Y,
        cams[0].width,
        cams[0].height,
        40.0,
    );
    std::fs::write(&path, serde_json::to_string(&cams).unwrap()).unwrap();
    let err = run(&broken, &[0, 1]).unwrap_err();
    assert!(err.contains("cameras.json") && err.contains("camera 'cam00' sees none"), "{err}");
    // Mismatched frame counts: a keypoint file missing.
    let broken = dir.path().join("missing-keypoints");
    geometry::io::copy_dir(&s.capture, &broken).unwrap();
    std::fs::remove_file(broken.join("keypoints3d/000002.json")).unwrap();
    let err = run(&broken, &[0, 1]).unwrap_err();
    assert!(err.contains("keypoints3d") && err.contains("000002"), "{err}");
}

/// Stage 0 on the real assets: keypoints at the joints of a subject 34 cm taller and slimmer than
/// the template (reshaped the way the synthetic capture reshapes it) give back its height target
/// and put the rig's joints where the subject's are (0.1 mm, up to a translation; the template's
/// are 101 mm off).
#[test]
fn body_shape_recovers_a_taller_subjects_proportions() {
    let assets = AssetPaths::default();
    let body = assets.body().unwrap();
    let cfg = RegisterConfig::default();
    let space = shape_space(&body, &assets.targets_dir, &assets.rig, &cfg).unwrap();
    let mut synth = SynthConfig::default();
    synth.subject.shape = [
        ("male-young-averagemuscle-averageweight-maxheight".to_string(), 0.5),
        ("universal-male-young-averagemuscle-minweight".to_string(), 0.7),
    ]
    .into();
    let subject = data::synth::subject::Subject::build(&synth, &assets).unwrap().body;
    // Twelve frames of keypoints at the subject's joints, each moved rigidly (bone lengths hold).
    let frames: Vec<Vec<Option<geometry::Vec3>>> = (0..12)
        .map(|t| {
            let r = geometry::Mat3::from_rotation_y(0.2 * t as f32);
            let shift = geometry::Vec3::new(10.0 * t as f32, 0.0, -5.0 * t as f32);
            subject.rig.rest.iter().map(|p| Some(r * *p + shift)).collect()
        })
        .collect();
    let refs: Vec<&[Option<geometry::Vec3>]> = frames.iter().map(|k| k.as_slice()).collect();
    let joint_error = |rig: &geometry::rig::Rig| {
        // Rest rigs up to a translation (the pose carries the root).
        let n = rig.len() as f32;
        let shift = rig.rest.iter().zip(&subject.rig.rest).map(|(a, b)| *b - *a).sum::<geometry::Vec3>() / n;
        rig.rest.iter().zip(&subject.rig.rest).map(|(a, b)| (*a + shift - *b).length()).sum::<f32>() / n
    };
    let (rig, shape, weights) = register::body_shape(&body, Some(&space), &refs, &cfg);
    let w = |name: &str| weights.iter().find(|(n, _)| n == name).unwrap().1;
    assert!((w("male-young-averagemuscle-averageweight-maxheight") - 0.5).abs() < 0.05, "{weights:?}");
    assert!(w("male-young-averagemuscle-averageweight-minheight") < 0.05, "{weights:?}");
    let (before, after) = (joint_error(&body.rig), joint_error(&rig));
    assert!(after < 5.0 && before > 20.0 * after, "joints {before} → {after} mm");
    // The shaped template stands as tall as the subject (within 1 %).
    let height = |p: &[geometry::Vec3]| {
        let (lo, hi) = p.iter().fold((f32::MAX, f32::MIN), |(lo, hi), v| (lo.min(v.y), hi.max(v.y)));
        hi - lo
    };
    let (h, truth) = (height(&shape), height(&subject.mesh.positions));
    assert!((h - truth).abs() < 0.01 * truth, "height {h} vs {truth} mm (template {})", height(&body.mesh.positions));
    println!("stage 0: {weights:?}; joints {before:.1} → {after:.1} mm; height {h:.0} vs {truth:.0} mm");
    // Off, or without the joints' basis, the template is kept.
    let off = RegisterConfig {
        body_shape: register::body_shape::BodyShapeConfig { enabled: false, ..Default::default() },
        ..cfg.clone()
    };
    let (rig_off, shape_off, w_off) = register::body_shape(&body, Some(&space), &refs, &off);
    assert!(rig_off == body.rig && shape_off == body.mesh.positions && w_off.is_empty());
}

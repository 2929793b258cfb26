//! The whole two-layer registration (supplementary §1.2–1.4) on a short synthetic clip, scored
//! against its ground truth (`gt/`), then fed to the dataset builder; and bad capture folders.
//! Run with `--nocapture` for the report.

use data::AssetPaths;
use data::capture::Capture;
use data::dataset::{DatasetOptions, build_dataset};
use data::register::{RegisterConfig, Registration, RegistrationReport, WholeBody, register, shape_space};
use data::registered::RegisteredSequence;
use data::synth::config::SynthConfig;
use data::synth::synthesize;
use geometry::body::BodyModel;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

struct Shared {
    _dir: tempfile::TempDir,
    capture: PathBuf,
    out: PathBuf,
    body: BodyModel,
    reg: Registration,
    report: RegistrationReport,
}

/// Four frames of the default clip, 12 cameras at 160², registered once.
fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let mut c = SynthConfig::default();
        c.motion.frames = "1..5".into();
        c.cameras.per_ring = 4;
        c.cameras.width = 160;
        c.cameras.height = 160;
        c.render.texture_size = 128;
        c.render.ao_rays = 8;
        let capture = dir.path().join("capture");
        let assets = AssetPaths::default();
        synthesize(&c, &assets, &capture, &|_, _| {}).unwrap();
        let body = assets.body().unwrap();
        let cfg =
            RegisterConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/register.toml")).unwrap();
        let cap = Capture::open(&capture).unwrap();
        let space = shape_space(&body, &assets.targets_dir, &cfg).unwrap();
        let reg = register(&cap, &body, Some(&space), &cfg, &[0, 1, 2, 3], &|_, _, _| {}).unwrap();
        let out = dir.path().join("registered");
        reg.write(&body, &cfg, &out, &|_, _, _| {}).unwrap();
        let report = RegistrationReport::new(&cap, &body, &reg, &cfg).unwrap();
        report.write(&out).unwrap();
        println!("{}", report.markdown());
        Shared { _dir: dir, capture, out, body, reg, report }
    })
}

#[test]
fn registration_is_scored_against_the_ground_truth() {
    let s = shared();
    let a = s.report.accuracy.as_ref().expect("a synthetic capture is scored");
    // The bounds below are what the pipeline reaches on this small clip (12 cameras at 160²;
    // measured 2.0, 0.986, 3.3, 9.0 vs 18.7, 9.6 %) with a margin, so that a regression fails;
    // the seed's targets are reported (README), not asserted.
    // Stage 1: the tracked surface lies on the observed outer surface.
    assert!(a.single_layer_error_mm.mean <= 3.0, "single layer {:?}", a.single_layer_error_mm);
    // Stage 2: the MRF fills the undetermined vertices and cleans the vote.
    let g = a.segmentation_accuracy;
    assert!(g.undetermined > 0.05 && g.mrf >= 0.97 && g.mrf > g.vote + 0.05, "{g:?}");
    // Stages 3–5: the clothing layer follows the garment (errors concentrate at the hems, where
    // the single-layer surface bridges garment and skin).
    assert!(a.clothing_surface_error_mm.mean <= 4.5, "clothing {:?}", a.clothing_surface_error_mm);
    // Stages 6–7: under the clothing the inner layer is far closer to the body than the single
    // layer is; elsewhere it stays on the tracked surface.
    let (inner, single) = (a.inner_under_clothing_error_mm.mean, a.single_layer_as_inner_under_clothing_mm.mean);
    assert!(inner <= 12.0 && inner < single - 6.0, "inner {inner} vs single layer {single}");
    assert!(a.inner_visible_error_mm.mean <= a.single_layer_vs_visible_body_mm.mean + 3.0, "{a:?}");
    // The ε clearance (target: every clothing vertex) holds for about nine in ten.
    let clothing_total = s.report.clothing_vertices * s.report.frames;
    assert!(
        s.report.penetrating_vertices * 5 < clothing_total,
        "{} of {clothing_total}",
        s.report.penetrating_vertices
    );
    assert_eq!(s.report.per_frame_penetrating_vertices.len(), 4);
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

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn bad_captures_give_clear_errors() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let cfg = RegisterConfig { whole_body: WholeBody::Tracked, ..RegisterConfig::default() };
    let run = |cap: &Path, frames: &[usize]| {
        let c = Capture::open(cap).map_err(|e| e.to_string())?;
        register(&c, &s.body, None, &cfg, frames, &|_, _, _| {}).map(|_| ()).map_err(|e| e.to_string())
    };
    // Frames past the capture.
    let err = run(&s.capture, &[2, 3, 4]).unwrap_err();
    assert!(err.contains("capture.json") && err.contains("frame 4 is past the capture's 4 frames"), "{err}");
    // A scan with no points.
    let broken = dir.path().join("empty-scan");
    copy_dir(&s.capture, &broken);
    geometry::ply::write_ply(&broken.join("scans/000001.ply"), &[], None, &[]).unwrap();
    let err = run(&broken, &[0, 1]).unwrap_err();
    assert!(err.contains("scans/000001.ply") && err.contains("no points"), "{err}");
    // A camera that sees nothing: cam00 turned to look away from the subject.
    let broken = dir.path().join("blind-camera");
    copy_dir(&s.capture, &broken);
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
    copy_dir(&s.capture, &broken);
    std::fs::remove_file(broken.join("keypoints3d/000002.json")).unwrap();
    let err = run(&broken, &[0, 1]).unwrap_err();
    assert!(err.contains("keypoints3d") && err.contains("000002"), "{err}");
}

//! The registration on a capture other than the default (the suite's slim, taller subject of
//! `scripts/bench-register-suite.sh`: 12 frames of the default clip in 24 cameras at 160²),
//! scored against its ground truth: the seed's targets — clothing ≤ 3 mm from the true garment,
//! the inner layer ≤ 5 mm from the true body under the clothing, no clothing vertex within ε —
//! hold with a margin (measured: 2.08, 3.99 mm and 0 at commit 7e8a54c + the garment refit).
//! Run with `--nocapture` for the report.

use data::AssetPaths;
use data::capture::Capture;
use data::synth::config::SynthConfig;
use data::synth::synthesize;
use register::{RegisterConfig, RegistrationReport, register, shape_space};
use std::path::Path;

#[test]
fn a_slim_taller_subject_meets_the_seed_targets_with_a_margin() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = SynthConfig::default();
    c.motion.frames = "1..13".into();
    c.subject.shape = [
        ("universal-male-young-averagemuscle-minweight", 0.7),
        ("male-young-averagemuscle-averageweight-maxheight", 0.5),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    c.cameras.width = 160;
    c.cameras.height = 160;
    c.render.texture_size = 128;
    c.render.ao_rays = 8;
    let capture = dir.path().join("capture");
    let assets = AssetPaths::default();
    synthesize(&c, &assets, &capture, &|_, _| {}).unwrap();
    let body = assets.body().unwrap();
    let cfg = RegisterConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/register.toml")).unwrap();
    let cap = Capture::open(&capture).unwrap();
    let space = shape_space(&body, &assets.targets_dir, &assets.rig, &cfg).unwrap();
    let frames: Vec<usize> = (0..12).collect();
    let reg = register(&cap, &body, Some(&space), &cfg, &frames, None, &|_, _, _| {}).unwrap();
    let report = RegistrationReport::new(&cap, &body, &reg, &cfg).unwrap();
    println!("{}", report.markdown());
    let a = report.accuracy.as_ref().expect("a synthetic capture is scored");
    // Stage 0 found the subject's height (truth 0.5) from the bone lengths.
    let height = reg.body_shape.iter().find(|(n, _)| n.ends_with("maxheight")).map(|(_, w)| *w).unwrap();
    assert!((height - 0.5).abs() < 0.15, "height weight {height}");
    assert!(a.clothing_surface_error_mm.mean <= 2.6, "clothing {:?} (target 3)", a.clothing_surface_error_mm);
    assert!(a.inner_under_clothing_error_mm.mean <= 4.5, "inner {:?} (target 5)", a.inner_under_clothing_error_mm);
    assert_eq!(report.penetrating_vertices, 0, "{:?}", report.per_frame_penetrating_vertices);
}

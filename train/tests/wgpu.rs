//! The wgpu path (a real GPU, or Mesa's lavapipe on CPU-only machines) trains the tiny config for
//! a few iterations and agrees with flex (tolerances below). Built only with `--features wgpu`:
//! `apt-get install mesa-vulkan-drivers && cargo test -p twolayer-train --features wgpu --test wgpu`.
#![cfg(feature = "wgpu")]

use data::capture::Capture;
use data::dataset::{DatasetOptions, build_dataset};
use data::registered::RegisteredSequence;
use std::path::Path;
use train::fit::trainer::{TrainOptions, train};
use train::run::backend::Backend;
use train::run::config::TrainingConfig;

fn losses(run: &Path) -> Vec<f64> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn wgpu_trains_like_flex() {
    let dir = tempfile::tempdir().unwrap();
    let cap = testkit::synthesize(&testkit::CapturePreset::Tiny.config("20..26"), dir.path());
    let opts =
        DatasetOptions { geometry_size: 16, texture_size: 16, ao_size: 16, ao_rays: 8, ..DatasetOptions::default() };
    let ds = dir.path().join("dataset");
    build_dataset(
        &Capture::open(&cap).unwrap(),
        &RegisteredSequence::open(&cap.join("gt")).unwrap(),
        "ground truth",
        &opts,
        &ds,
        &|_, _| {},
    )
    .unwrap();
    let cfg = TrainingConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tiny.toml")).unwrap();
    let mut results = Vec::new();
    for backend in [Backend::Flex, Backend::Wgpu] {
        let run = dir.path().join(format!("{backend:?}"));
        let o = TrainOptions { backend, iterations: Some(3), checkpoint_every: Some(3), ..TrainOptions::default() };
        train(&cfg, &ds, &run, &o, &|_, _, _, _| {}).unwrap();
        results.push(losses(&run));
    }
    println!("flex {:?}\nwgpu {:?}", results[0], results[1]);
    let (flex, wgpu) = (&results[0], &results[1]);
    assert_eq!(flex.len(), wgpu.len());
    // Same data, same initial weights, same noise: the first loss (before any update) agrees to
    // float precision (reduction order differs).
    assert!((flex[0] - wgpu[0]).abs() <= 1e-5 * flex[0].abs(), "first loss: flex {} vs wgpu {}", flex[0], wgpu[0]);
    // After AdamW steps the runs drift apart a little: Adam divides by √v, so parameters whose
    // gradients are near zero take steps of either sign from float-level differences (measured
    // on lavapipe: 0.2 % at iteration 2, 0.02 % at 3). Both must train.
    for (a, b) in flex.iter().zip(wgpu) {
        assert!((a - b).abs() <= 1e-2 * a.abs(), "flex {a} vs wgpu {b}");
    }
    assert!(wgpu.last() < wgpu.first() && flex.last() < flex.first(), "{flex:?} {wgpu:?}");
}

//! What the trainer's integration tests share: a tiny synthetic capture (3 cameras at 64²) and
//! its ground-truth UV dataset at the tiny config's sizes (16² maps, the last 40 % held out).

use data::capture::Capture;
use data::dataset::{DatasetOptions, build_dataset};
use data::registered::RegisteredSequence;
use std::path::{Path, PathBuf};
use testkit::CapturePreset;
use train::run::config::TrainingConfig;

pub fn tiny_config() -> TrainingConfig {
    TrainingConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tiny.toml")).unwrap()
}

/// Synthesises `frames` of the bundled clip into `dir/capture` (with the detector's label noise
/// unless `exact_labels`) and builds `dir/dataset`; returns both paths.
pub fn tiny_capture(dir: &Path, frames: &str, exact_labels: bool) -> (PathBuf, PathBuf) {
    let mut c = CapturePreset::Tiny.config(frames);
    if exact_labels {
        c.detector.label_flip_probability = 0.0;
    }
    let capture = testkit::synthesize(&c, dir);
    let cap = Capture::open(&capture).unwrap();
    let seq = RegisteredSequence::open(&capture.join("gt")).unwrap();
    let opts = DatasetOptions {
        geometry_size: 16,
        texture_size: 16,
        ao_size: 16,
        ao_rays: 8,
        validation_fraction: 0.4,
        ..DatasetOptions::default()
    };
    let dataset = dir.join("dataset");
    build_dataset(&cap, &seq, "ground truth", &opts, &dataset, &|_, _| {}).unwrap();
    (capture, dataset)
}

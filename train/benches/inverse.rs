//! Seconds per inverse-rendering iteration (Eq. 3 through the two-layer renderer, forward and
//! backward, AdamW step) at the `small` config, batch 4 and 8, flex, on a demo-like capture:
//! 8 synthetic frames, 24 cameras at 256², a dataset of every 3rd camera with 64² maps.
//!
//! `cargo bench -p twolayer-train --bench inverse --profile dev -- [ITERATIONS]` (default 8
//! timed iterations per batch size; the first iteration of each is left out as warm-up).

use data::capture::Capture;
use data::dataset::{DatasetOptions, build_dataset};
use data::registered::RegisteredSequence;
use data::synth::config::SynthConfig;
use std::path::Path;
use train::fit::inverse::{InverseOptions, inverse_dir, inverse_render};
use train::fit::trainer::{TrainOptions, train};
use train::run::config::TrainingConfig;

fn main() {
    let iterations: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(8);
    let dir = tempfile::tempdir().expect("temp dir");
    let capture = dir.path().join("capture");
    let mut synth = SynthConfig::default();
    synth.motion.frames = "1..9".into();
    synthesize(&synth, &capture);
    let cap = Capture::open(&capture).expect("capture");
    let seq = RegisteredSequence::open(&capture.join("gt")).expect("ground truth");
    let opts = DatasetOptions {
        cameras: Some(cap.meta.cameras.iter().step_by(3).cloned().collect()),
        ..DatasetOptions::default()
    };
    let dataset = dir.path().join("dataset");
    build_dataset(&cap, &seq, "ground truth", &opts, &dataset, &|_, _| {}).expect("dataset");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let cfg = TrainingConfig::load(&root.join("configs/small.toml")).expect("configs/small.toml");
    let run = dir.path().join("run");
    let o = TrainOptions { iterations: Some(1), ..TrainOptions::default() };
    train(&cfg, &dataset, &run, &o, &|_, _, _, _| {}).expect("train");
    println!(
        "inverse rendering, configs/small.toml, flex, {} cameras at {}×{} ({} in the dataset), {iterations} timed iterations\n",
        cap.cameras.len(),
        cap.cameras[0].width,
        cap.cameras[0].height,
        opts.cameras.as_ref().map_or(0, Vec::len)
    );
    println!("| batch | s / iteration (median) | min | max | images / s |");
    println!("|---|---|---|---|---|");
    for batch in [4, 8] {
        let _ = std::fs::remove_dir_all(inverse_dir(&run));
        let o =
            InverseOptions { iterations: Some(iterations + 1), batch_size: Some(batch), ..InverseOptions::default() };
        inverse_render(&run, &capture, &o, &|_, _, _, _| {}).expect("inverse rendering");
        let cols = train::run::metrics::read(&inverse_dir(&run).join("metrics.csv")).expect("metrics");
        let mut s: Vec<f64> = cols.iter().find(|(n, _)| n == "seconds").expect("seconds column").1[1..].to_vec();
        s.sort_by(f64::total_cmp);
        let median = s[s.len() / 2];
        println!("| {batch} | {median:.3} | {:.3} | {:.3} | {:.1} |", s[0], s[s.len() - 1], batch as f64 / median);
    }
}

fn synthesize(cfg: &SynthConfig, out: &Path) {
    data::synth::synthesize(cfg, &data::AssetPaths::default(), out, &|_, _| {}).expect("synth");
}

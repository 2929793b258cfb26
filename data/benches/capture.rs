//! `cargo bench -p twolayer-data`: frames per second of `synth` and `dataset` at the default
//! settings (configs/synth.toml defaults; dataset 64² / 64² / 32², every 3rd camera, as the demo),
//! disk per frame, and the process's peak resident memory after each phase.

use data::capture::Capture;
use data::dataset::{DatasetOptions, build_dataset};
use data::registered::RegisteredSequence;
use data::synth::config::SynthConfig;
use data::synth::{dir_size, synthesize};
use std::time::Instant;

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok()))
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let frames = 20;
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = SynthConfig::default();
    cfg.motion.frames = format!("0..{frames}");
    let cap = dir.path().join("capture");
    let t = Instant::now();
    let s = synthesize(&cfg, &data::AssetPaths::default(), &cap, &|_, _| {}).unwrap();
    let synth_s = t.elapsed().as_secs_f64();
    let rss_synth = peak_rss_mb();
    let capture = Capture::open(&cap).unwrap();
    let seq = RegisteredSequence::open(&cap.join("gt")).unwrap();
    let cams: Vec<String> = capture.meta.cameras.iter().step_by(3).cloned().collect();
    let opts = DatasetOptions { cameras: Some(cams.clone()), ..DatasetOptions::default() };
    let ds = dir.path().join("dataset");
    let t = Instant::now();
    build_dataset(&capture, &seq, "ground truth", &opts, &ds, &|_, _| {}).unwrap();
    let ds_s = t.elapsed().as_secs_f64();
    let rss_ds = peak_rss_mb();
    println!("| stage | setting | s/frame | frames/s | disk/frame | peak RSS |");
    println!("|---|---|---|---|---|---|");
    println!(
        "| synth | {frames} frames, {} cameras, {}×{}, {} scan points/frame | {:.3} | {:.2} | {:.2} MB | {rss_synth:.0} MB |",
        s.cameras,
        s.width,
        s.height,
        s.scan_points_mean as u64,
        synth_s / frames as f64,
        frames as f64 / synth_s,
        dir_size(&cap) as f64 / 1e6 / frames as f64
    );
    println!(
        "| dataset | {} cameras, geometry {}², texture {}², AO {}² | {:.3} | {:.2} | {:.2} MB | {rss_ds:.0} MB |",
        cams.len(),
        opts.geometry_size,
        opts.texture_size,
        opts.ao_size,
        ds_s / frames as f64,
        frames as f64 / ds_s,
        dir_size(&ds.join("frames")) as f64 / 1e6 / frames as f64
    );
}

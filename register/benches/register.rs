//! Registration benchmark: seconds per frame of every stage of `register` on a short
//! default synthetic capture (24 cameras, 256²), with the 13,380-vertex MakeHuman body as the
//! template and with its midpoint subdivision (~53k vertices). Both use the tracked
//! personalised shape as the inner layer's whole-body template (the shape space is defined on
//! the original topology). Prints a Markdown table. `cargo bench -p twolayer-register --bench register [FRAMES]`.

use data::AssetPaths;
use data::capture::Capture;
use data::synth::config::SynthConfig;
use data::synth::synthesize;
use register::{RegisterConfig, WholeBody, register};
use std::time::Instant;

fn main() {
    let frames: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(4);
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = SynthConfig::default();
    c.motion.frames = format!("1..{}", frames + 1);
    let cap = dir.path().join("capture");
    let assets = AssetPaths::default();
    synthesize(&c, &assets, &cap, &|_, _| {}).expect("synthetic capture");
    let capture = Capture::open(&cap).expect("capture");
    let cfg = RegisterConfig { whole_body: WholeBody::Tracked, ..RegisterConfig::default() };
    let body = assets.body().expect("body");
    let bodies = [("13k", body.clone()), ("53k (subdivided)", body.subdivided())];
    let ids: Vec<usize> = (0..frames).collect();
    let mut columns = Vec::new();
    for (name, b) in &bodies {
        let t = Instant::now();
        let reg = register(&capture, b, None, &cfg, &ids, None, &|_, _, _| {}).expect("registration");
        let total = t.elapsed().as_secs_f64();
        columns.push((format!("{name}: {} vertices", b.mesh.num_vertices()), reg.seconds, total));
    }
    println!("{frames} frames, {} cameras; seconds per frame\n", capture.cameras.len());
    println!("| stage | {} | {} | ratio |", columns[0].0, columns[1].0);
    println!("|---|---|---|---|");
    for (i, (stage, s0)) in columns[0].1.iter().enumerate() {
        let s1 = columns[1].1[i].1;
        let (a, b) = (s0 / frames as f64, s1 / frames as f64);
        println!("| {stage} | {a:.2} | {b:.2} | {:.1}× |", b / a.max(1e-9));
    }
    let (a, b) = (columns[0].2 / frames as f64, columns[1].2 / frames as f64);
    println!("| **total** | **{a:.2}** | **{b:.2}** | {:.1}× |", b / a);
}

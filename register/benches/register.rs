//! Registration benchmark: seconds per frame of every stage of `register` on a short
//! default synthetic capture (24 cameras, 256²), with the 13,380-vertex MakeHuman body as the
//! template, with its longest-edge bisection (~26k) and with its midpoint subdivision (~53k vertices). Both use the tracked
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
    let bodies = [("13k", body.clone()), ("26k (bisected)", body.bisected()), ("53k (subdivided)", body.subdivided())];
    let ids: Vec<usize> = (0..frames).collect();
    let mut columns = Vec::new();
    for (name, b) in &bodies {
        let t = Instant::now();
        let reg = register(&capture, b, None, &cfg, &ids, None, &|_, _, _| {}).expect("registration");
        let total = t.elapsed().as_secs_f64();
        columns.push((format!("{name}: {} vertices", b.mesh.num_vertices()), reg.seconds, total));
    }
    println!("{frames} frames, {} cameras; seconds per frame\n", capture.cameras.len());
    // Each body's time as a multiple of the 13k body's, beside n log n's multiple.
    let n: Vec<f64> = bodies.iter().map(|(_, b)| b.mesh.num_vertices() as f64).collect();
    let nlogn = |k: usize| n[k] * n[k].ln() / (n[0] * n[0].ln());
    println!(
        "| stage | {} | {} | {} | ratios (n log n: {:.1}×, {:.1}×) |",
        columns[0].0,
        columns[1].0,
        columns[2].0,
        nlogn(1),
        nlogn(2)
    );
    println!("|---|---|---|---|---|");
    let row = |name: &str, s: [f64; 3]| {
        let s = s.map(|x| x / frames as f64);
        println!(
            "| {name} | {:.2} | {:.2} | {:.2} | {:.1}×, {:.1}× |",
            s[0],
            s[1],
            s[2],
            s[1] / s[0].max(1e-9),
            s[2] / s[0].max(1e-9)
        );
    };
    for (i, (stage, s0)) in columns[0].1.iter().enumerate() {
        row(stage, [*s0, columns[1].1[i].1, columns[2].1[i].1]);
    }
    row("**total**", [columns[0].2, columns[1].2, columns[2].2]);
}

//! Registration benchmark: seconds per frame of every stage of `register` on a short
//! default synthetic capture (24 cameras, 256²), with the 13,380-vertex MakeHuman body as the
//! template, with its longest-edge bisection (~26k) and with its midpoint subdivision (~53k vertices). Both use the tracked
//! personalised shape as the inner layer's whole-body template (the shape space is defined on
//! the original topology). Prints a Markdown table per inner-layer linear solver named
//! (`cholesky`, `conjugate_gradient`; default: the config's), all on the same capture; the
//! solvers take turns on each body, so that a drift of the machine's speed hits them alike.
//! `cargo bench -p twolayer-register --bench register [FRAMES] [SOLVER…]`.

use data::AssetPaths;
use data::capture::Capture;
use data::synth::config::SynthConfig;
use data::synth::synthesize;
use register::inner::LinearSolver;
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
    let base = RegisterConfig { whole_body: WholeBody::Tracked, ..RegisterConfig::default() };
    let mut solvers: Vec<LinearSolver> = std::env::args()
        .skip(1)
        .filter_map(|a| match a.as_str() {
            "cholesky" => Some(LinearSolver::Cholesky),
            "conjugate_gradient" => Some(LinearSolver::ConjugateGradient),
            _ => None,
        })
        .collect();
    if solvers.is_empty() {
        solvers.push(base.inner.linear_solver);
    }
    let body = assets.body().expect("body");
    let bodies = [("13k", body.clone()), ("26k (bisected)", body.bisected()), ("53k (subdivided)", body.subdivided())];
    let cfgs: Vec<RegisterConfig> = solvers
        .iter()
        .map(|&solver| {
            let mut cfg = base.clone();
            cfg.inner.linear_solver = solver;
            cfg
        })
        .collect();
    let ids: Vec<usize> = (0..frames).collect();
    // columns[solver][body]: the body's name, the stage times and the total (seconds).
    let mut columns: Vec<Vec<Column>> = vec![Vec::new(); cfgs.len()];
    for (name, b) in &bodies {
        for (cfg, col) in cfgs.iter().zip(&mut columns) {
            let t = Instant::now();
            let reg = register(&capture, b, None, cfg, &ids, None, &|_, _, _| {}).expect("registration");
            let total = t.elapsed().as_secs_f64();
            col.push((format!("{name}: {} vertices", b.mesh.num_vertices()), reg.seconds, total));
        }
    }
    for (cfg, col) in cfgs.iter().zip(&columns) {
        table(&capture, &bodies, cfg, col, frames);
    }
}

type Column = (String, Vec<(String, f64)>, f64);

/// Prints one solver's table: seconds per frame of each stage per body, and the growth.
fn table(
    capture: &Capture,
    bodies: &[(&str, geometry::body::BodyModel); 3],
    cfg: &RegisterConfig,
    columns: &[Column],
    frames: usize,
) {
    println!(
        "\n{frames} frames, {} cameras, inner-layer solver {:?}; seconds per frame\n",
        capture.cameras.len(),
        cfg.inner.linear_solver
    );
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

//! Forward and forward + backward time of every network at the `small` config on Flex (CPU),
//! the whole two-layer training step (Eq. 1 + Eq. 2, with and without an AdamW update), the
//! grouped-vs-separate decoder speedup, and each case's peak memory.
//!
//! `cargo bench -p twolayer-models` runs every case in its own child process (this binary with
//! `--case NAME`), so that the child's peak resident set (`VmHWM` of `/proc/self/status`) is that
//! case's peak memory; the parent prints a Markdown table. Options: `--iters N` (default 10,
//! after 2 warm-up iterations), `--batch B` (default 4), `--config FILE` (default
//! `configs/small.toml`), `--case NAME` (one case, in-process). Every case runs twice: with
//! glibc malloc as is, and with `MALLOC_MMAP_THRESHOLD_` / `MALLOC_TRIM_THRESHOLD_` /
//! `MALLOC_TOP_PAD_` raised so that large tensors are not mapped and unmapped on every allocation.

use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use geometry::uv::UvMapping;
use models::avatar::TwoLayerAvatar;
use models::config::{Layer, ModelConfig};
use models::masks::ConditioningMasks;
use models::rng::Rng;
use models::synthetic::{SyntheticStep, avatar_input, layer_input, peak_rss_mb, process_cpu_ms, rand01, randn};
use models::two_layer::TwoLayerDecoder;
use models::wn_conv2d::{ConvMethod, WnConv2dConfig};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

mod common;
use common::assets;

const CASES: &[&str] = &[
    "conv3x3-native",
    "conv3x3-im2col",
    "conv3x3-fused",
    "body-network",
    "clothing-vae",
    "shadow-unet",
    "temporal-cnn",
    "decoders-separate",
    "decoders-grouped",
    "avatar-separate",
    "avatar-grouped",
    "avatar-grouped+adamw",
];

struct Args {
    case: Option<String>,
    iters: usize,
    batch: usize,
    config: PathBuf,
}

fn args() -> Args {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut a = Args { case: None, iters: 10, batch: 4, config: root.join("configs/small.toml") };
    let v: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < v.len() {
        match v[i].as_str() {
            "--case" => {
                a.case = Some(v[i + 1].clone());
                i += 1;
            }
            "--iters" => {
                a.iters = v[i + 1].parse().expect("--iters N");
                i += 1;
            }
            "--batch" => {
                a.batch = v[i + 1].parse().expect("--batch B");
                i += 1;
            }
            "--config" => {
                a.config = PathBuf::from(&v[i + 1]);
                i += 1;
            }
            _ => {} // `--bench` and filters from cargo
        }
        i += 1;
    }
    a
}

/// A scalar that depends on every output element.
fn sq<const D: usize>(t: Tensor<D>) -> Tensor<1> {
    t.square().mean()
}

/// Timing of one case: wall-clock mean and min per iteration, CPU time per iteration.
#[derive(Clone, Copy)]
struct Timing {
    mean: f64,
    min: f64,
    cpu: f64,
}

/// Times `iters` runs of `step` (at least 1.5 s worth) after 2 warm-ups.
fn time(iters: usize, mut step: impl FnMut()) -> Timing {
    for _ in 0..2 {
        step();
    }
    let mut ms = Vec::with_capacity(iters);
    let (start, cpu0) = (Instant::now(), process_cpu_ms());
    while ms.len() < iters || start.elapsed().as_secs_f64() < 1.5 {
        let t = Instant::now();
        step();
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let n = ms.len() as f64;
    Timing {
        mean: ms.iter().sum::<f64>() / n,
        min: ms.iter().cloned().fold(f64::INFINITY, f64::min),
        cpu: (process_cpu_ms() - cpu0) / n,
    }
}

fn run_case(case: &str, a: &Args) {
    let text = std::fs::read_to_string(&a.config).expect("config file");
    let c = ModelConfig::from_toml_str(&text).expect("config");
    let plain = Device::flex();
    let ad = Device::flex().autodiff();
    let b = a.batch;
    let mut rng = Rng::new(17);
    let needs_assets =
        !matches!(case, "temporal-cnn" | "shadow-unet" | "conv3x3-native" | "conv3x3-im2col" | "conv3x3-fused");
    let assets = needs_assets.then(assets);
    let masks = assets.as_ref().map(|x| {
        let m = UvMapping::new(&x.body.mesh.faces, x.body.mesh.num_vertices(), &x.body.uv, 128, 128).unwrap();
        ConditioningMasks::from_skinning(
            &m,
            &x.body.weights,
            &x.body.rig,
            c.pose_dim,
            c.face_dim,
            c.grid_size,
            &c.masks,
        )
        .unwrap()
    });
    // (forward on the plain device, forward + backward on the autodiff device)
    let (fwd, both): (Timing, Timing) = match case {
        "conv3x3-native" | "conv3x3-im2col" | "conv3x3-fused" => {
            // One weight-normalised 3×3 conv, 16 → 16 channels at 64×64 (the small config's top
            // trunk level): Burn's conv2d vs the im2col + matmul path.
            let method = match case {
                "conv3x3-native" => ConvMethod::Native,
                "conv3x3-im2col" => ConvMethod::Im2col,
                _ => ConvMethod::Fused,
            };
            let (n, na) =
                (WnConv2dConfig::new([16, 16], 3, 64).init(&plain), WnConv2dConfig::new([16, 16], 3, 64).init(&ad));
            let run = |conv: &models::wn_conv2d::WnConv2d, d: &Device, rng: &mut Rng, back: bool| {
                let l = sq(conv.forward_with(randn([b, 16, 64, 64], 1.0, rng, d), method));
                if back {
                    let _ = l.backward();
                } else {
                    let _: f32 = l.into_scalar();
                }
            };
            let mut r2 = rng.clone();
            (time(a.iters, || run(&n, &plain, &mut rng, false)), time(a.iters, || run(&na, &ad, &mut r2, true)))
        }
        "body-network" => {
            let m = masks.as_ref().unwrap();
            let (n, na) = (c.body_network().init(m, &plain), c.body_network().init(m, &ad));
            let run = |net: &models::body_network::BodyNetwork, d: &Device, rng: &mut Rng, back: bool| {
                let i = avatar_input(&c, b, rng, d);
                let o = net.forward(i.pose, i.face, i.body.geometry, i.body.texture, i.body.rays, None).decoded;
                let l = sq(o.geometry) + sq(o.texture) + sq(o.residual);
                if back {
                    let _ = l.backward();
                } else {
                    let _: f32 = l.into_scalar();
                }
            };
            let mut r2 = rng.clone();
            (time(a.iters, || run(&n, &plain, &mut rng, false)), time(a.iters, || run(&na, &ad, &mut r2, true)))
        }
        "clothing-vae" => {
            let (n, na) = (c.clothing_vae().init(&plain), c.clothing_vae().init(&ad));
            let run = |net: &models::clothing_vae::ClothingVae, d: &Device, rng: &mut Rng, back: bool| {
                let i = layer_input(&c, Layer::Clothing, b, rng, d);
                let o = net.forward(i.geometry, i.texture, i.rays, None);
                let code = o.code.unwrap();
                let l = sq(o.decoded.geometry) + sq(o.decoded.texture) + sq(o.decoded.residual) + sq(code.logvar);
                if back {
                    let _ = l.backward();
                } else {
                    let _: f32 = l.into_scalar();
                }
            };
            let mut r2 = rng.clone();
            (time(a.iters, || run(&n, &plain, &mut rng, false)), time(a.iters, || run(&na, &ad, &mut r2, true)))
        }
        "shadow-unet" => {
            let (n, na) = (c.shadow(Layer::Body).init(&plain), c.shadow(Layer::Body).init(&ad));
            let run = |net: &models::shadow::ShadowUNet, d: &Device, rng: &mut Rng, back: bool| {
                let s = c.shadow.ao_size;
                let l = sq(net.forward(rand01([b, 1, s, s], rng, d)));
                if back {
                    let _ = l.backward();
                } else {
                    let _: f32 = l.into_scalar();
                }
            };
            let mut r2 = rng.clone();
            (time(a.iters, || run(&n, &plain, &mut rng, false)), time(a.iters, || run(&na, &ad, &mut r2, true)))
        }
        "temporal-cnn" => {
            let (n, na) = (c.tcn().init(&plain), c.tcn().init(&ad));
            let run = |net: &models::tcn::TemporalCnn, d: &Device, rng: &mut Rng, back: bool| {
                let l = sq(net.forward(randn([b, 30, c.pose_dim], 0.3, rng, d)));
                if back {
                    let _ = l.backward();
                } else {
                    let _: f32 = l.into_scalar();
                }
            };
            let mut r2 = rng.clone();
            (time(a.iters, || run(&n, &plain, &mut rng, false)), time(a.iters, || run(&na, &ad, &mut r2, true)))
        }
        "decoders-separate" | "decoders-grouped" => {
            let grouped = case == "decoders-grouped";
            let m = masks.as_ref().unwrap();
            let cfg = c.two_layer_decoder().with_grouped(grouped);
            let (n, na) = (cfg.init(m, &plain).unwrap(), cfg.init(m, &ad).unwrap());
            let run = |net: &TwoLayerDecoder, d: &Device, rng: &mut Rng, back: bool| {
                let i = avatar_input(&c, b, rng, d);
                let z = randn([b, c.latent.channels, c.latent.size, c.latent.size], 1.0, rng, d);
                let zb = c.body.use_latent.then(|| z.clone());
                let o = net.forward(i.pose, i.face, zb, z, i.body.rays, i.clothing.rays);
                let l = sq(o.body.geometry)
                    + sq(o.body.texture)
                    + sq(o.body.residual)
                    + sq(o.clothing.geometry)
                    + sq(o.clothing.texture)
                    + sq(o.clothing.residual);
                if back {
                    let _ = l.backward();
                } else {
                    let _: f32 = l.into_scalar();
                }
            };
            let mut r2 = rng.clone();
            (time(a.iters, || run(&n, &plain, &mut rng, false)), time(a.iters, || run(&na, &ad, &mut r2, true)))
        }
        "avatar-separate" | "avatar-grouped" | "avatar-grouped+adamw" => {
            let x = assets.as_ref().unwrap();
            let (sp, sa) =
                (SyntheticStep::new(&c, &x.body, b, &plain).unwrap(), SyntheticStep::new(&c, &x.body, b, &ad).unwrap());
            let grouped = case != "avatar-separate";
            let n = sp.avatar(grouped, &plain).unwrap();
            let mut na: Option<TwoLayerAvatar> = Some(sa.avatar(grouped, &ad).unwrap());
            let f = time(a.iters, || {
                let _: f32 = sp.loss(&n, &mut rng, &plain).into_scalar();
            });
            let mut optim = AdamWConfig::new().with_epsilon(1e-8).with_weight_decay(1e-2).init();
            let adamw = case.ends_with("adamw");
            let mut r2 = Rng::new(18);
            let fb = time(a.iters, || {
                let net = na.take().unwrap();
                let grads = sa.loss(&net, &mut r2, &ad).backward();
                na = Some(if adamw {
                    let grads = GradientsParams::from_grads(grads, &net);
                    optim.step(1e-3, net, grads)
                } else {
                    net
                });
            });
            (f, fb)
        }
        other => panic!("unknown case {other}; cases: {CASES:?}"),
    };
    println!(
        "RESULT {case} {:.1} {:.1} {:.1} {:.1} {:.1} {:.1} {:.0}",
        fwd.mean,
        fwd.min,
        fwd.cpu,
        both.mean,
        both.min,
        both.cpu,
        peak_rss_mb()
    );
}

fn main() {
    let a = args();
    if let Some(case) = &a.case {
        run_case(case, &a);
        return;
    }
    let exe = std::env::current_exe().unwrap();
    println!(
        "config {} · batch {} · {} iterations after 2 warm-ups · Device::flex() · {} threads",
        a.config.display(),
        a.batch,
        a.iters,
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    // Each case twice: glibc malloc as is, and tuned so that large tensors are not mmap'ed and
    // unmapped on every allocation (the page faults of fresh mappings are a large share of a
    // Flex training step).
    let tuned: [(&str, &str); 3] = [
        ("MALLOC_MMAP_THRESHOLD_", "1073741824"),
        ("MALLOC_TRIM_THRESHOLD_", "4294967296"),
        ("MALLOC_TOP_PAD_", "268435456"),
    ];
    for (label, env) in [
        ("glibc malloc defaults", &[][..]),
        (
            "glibc malloc tuned (MALLOC_MMAP_THRESHOLD_=1 GiB, MALLOC_TRIM_THRESHOLD_=4 GiB, MALLOC_TOP_PAD_=256 MiB)",
            &tuned[..],
        ),
    ] {
        let mut rows = Vec::new();
        for case in CASES {
            let out = Command::new(&exe)
                .args(["--case", case, "--iters", &a.iters.to_string(), "--batch", &a.batch.to_string()])
                .arg("--config")
                .arg(&a.config)
                .envs(env.iter().copied())
                .output()
                .expect("child");
            let text = String::from_utf8_lossy(&out.stdout);
            let line = text.lines().find(|l| l.starts_with("RESULT")).unwrap_or_else(|| {
                panic!("case {case} failed: {}", String::from_utf8_lossy(&out.stderr));
            });
            eprintln!("{line}");
            rows.push(line.split_whitespace().map(String::from).collect::<Vec<_>>());
        }
        println!("\n### {label}\n\nms per iteration: wall-clock mean / min, and process CPU time (both cores)\n");
        println!("| case | forward: mean / min / CPU | forward + backward: mean / min / CPU | peak RSS MB |");
        println!("|---|---|---|---|");
        for f in &rows {
            println!("| {} | {} / {} / {} | {} / {} / {} | {} |", f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8]);
        }
        let get = |name: &str, col: usize| rows.iter().find(|f| f[1] == name).map(|f| f[col].parse::<f64>().unwrap());
        println!();
        for (what, sep, grp) in
            [("decoders", "decoders-separate", "decoders-grouped"), ("whole step", "avatar-separate", "avatar-grouped")]
        {
            for (pass, min_col, cpu_col) in [("forward", 3, 4), ("forward + backward", 6, 7)] {
                if let (Some(s), Some(g), Some(sc), Some(gc)) =
                    (get(sep, min_col), get(grp, min_col), get(sep, cpu_col), get(grp, cpu_col))
                {
                    println!(
                        "- grouped vs separate {what}, {pass}: {:.2}× by min wall ({s:.1} → {g:.1} ms), {:.2}× by CPU ({sc:.1} → {gc:.1} ms)",
                        s / g,
                        sc / gc
                    );
                }
            }
        }
    }
}

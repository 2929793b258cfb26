//! The single-layer baseline and `twolayer compare` as a user runs them, on tiny data: a short
//! synthetic capture registered, the two-layer dataset and the single-layer one (the tracked
//! surfaces) built from that registration, both avatars trained with their temporal CNNs, then
//! compared on the held-out frames against the capture's ground truth.

use std::path::Path;

mod common;
use common::{SMALL_MAPS, bin, ok, s};

/// `configs/tiny.toml` as the single-layer baseline: one layer, with a latent, no clothing table.
fn tiny_single_layer(path: &Path) {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")).unwrap();
    let (head, rest) = text.split_once("\n[model.clothing]").unwrap();
    let (_, tail) = rest.split_once("\n[model.shadow]").unwrap();
    let text = format!("{head}\n[model.shadow]{tail}")
        .replacen("[model]\n", "[model]\nlayers = \"single\"\n", 1)
        .replacen("use_latent = false", "use_latent = true", 1);
    std::fs::write(path, text).unwrap();
}

#[test]
fn the_single_layer_baseline_trains_and_compare_scores_both_against_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Five frames in 12 cameras at 160² (a registration needs the clothing label); 3 held out.
    let synth = d.join("synth.toml");
    std::fs::write(&synth, testkit::CapturePreset::Preview.toml("1..6")).unwrap();
    let (cap, reg) = (d.join("cap"), d.join("reg"));
    ok(bin().args(["synth", "--config", &s(&synth), "--out", &s(&cap), "--quiet"]));
    ok(bin().args(["register", "--capture", &s(&cap), "--out", &s(&reg), "--quiet"]));
    let dataset = |out: &str, extra: &[&str]| {
        ok(bin()
            .args(["dataset", "--capture", &s(&cap), "--registered", &s(&reg), "--out", &s(&d.join(out))])
            .args(["--validation-fraction", "0.6", "--camera-stride", "4", "--quiet"])
            .args(SMALL_MAPS)
            .args(extra));
    };
    dataset("ds2", &[]);
    dataset("ds1", &["--single-layer"]);
    // The single-layer dataset holds one layer in body topology, made of the tracked surfaces.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("ds1/manifest.json")).unwrap()).unwrap();
    let layers = manifest["layers"].as_object().unwrap();
    assert_eq!(layers.keys().collect::<Vec<_>>(), ["single"], "{layers:?}");
    let two: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("ds2/manifest.json")).unwrap()).unwrap();
    assert_eq!(layers["single"]["vertices"], two["layers"]["body"]["vertices"]);
    assert_eq!(manifest["validation_frames"], serde_json::json!([2, 3, 4]));

    let single_cfg = d.join("single.toml");
    tiny_single_layer(&single_cfg);
    // A two-layer config refuses the single-layer dataset, naming what to do.
    let wrong = bin()
        .args(["train", "--config", "configs/tiny.toml", "--data", &s(&d.join("ds1")), "--run", &s(&d.join("wrong"))])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&wrong.stderr);
    assert!(!wrong.status.success() && err.contains("single-layer dataset"), "{err}");
    for (cfg, ds, run) in [("configs/tiny.toml".to_string(), "ds2", "two"), (s(&single_cfg), "ds1", "one")] {
        let run = d.join(run);
        ok(bin().args(["train", "--config", &cfg, "--data", &s(&d.join(ds)), "--run", &s(&run), "--quiet"]));
        ok(bin().args(["train-tcn", "--run", &s(&run), "--iterations", "10", "--quiet"]));
    }
    let header = std::fs::read_to_string(d.join("one/metrics.csv")).unwrap();
    assert!(header.starts_with("iteration,total,geometry,laplacian,texture,kl,validation,seconds"), "{header}");

    let out = d.join("cmp");
    let runs = [s(&d.join("two")), s(&d.join("one"))];
    ok(bin().args(["compare", "--runs", &runs[0], &runs[1], "--capture", &s(&cap), "--out", &s(&out), "--quiet"]));
    for f in ["compare.md", "compare.json", "compare.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    assert_eq!(c["frames"], serde_json::json!([2, 3, 4]));
    let (two, one) = (&c["runs"][0], &c["runs"][1]);
    assert_eq!((two["kind"].as_str(), one["kind"].as_str()), (Some("two-layer"), Some("single-layer")));
    let num = |v: &serde_json::Value| v.as_f64().unwrap();
    // The true garment's posed jitter, recomputed here from the capture's files.
    let frames: Vec<Vec<geometry::Vec3>> = (2..5)
        .map(|f| geometry::ply::read_ply(&cap.join(format!("gt/garment/{f:06}.ply"))).unwrap().positions)
        .collect();
    let mut sum = 0.0;
    for v in 0..frames[0].len() {
        let d2: f64 =
            (0..3).map(|k| (frames[2][v][k] - 2.0 * frames[1][v][k] + frames[0][v][k]) as f64).map(|x| x * x).sum();
        sum += d2.sqrt();
    }
    let truth = sum / frames[0].len() as f64;
    assert!((num(&c["ground_truth_jitter_mm"]) - truth).abs() < 1e-3, "{} vs {truth}", c["ground_truth_jitter_mm"]);
    // The paper's point in one number: under the clothing the two-layer avatar has an inner layer
    // near the true body, while the single layer's surface there is the clothing (the synthetic
    // garment sits ≥ 15 mm off the body).
    let (body2, body1) = (num(&two["body_under_clothing_mm"]["mean"]), num(&one["body_under_clothing_mm"]["mean"]));
    assert!(body2 + 5.0 < body1, "inner layer {body2} mm vs the single layer's surface {body1} mm from the true body");
    // Both clothing regions lie near the true garment (registration accuracy plus a tiny training).
    for r in [two, one] {
        let e = num(&r["clothing_error_mm"]["mean"]);
        assert!(e.is_finite() && e < 30.0, "{r}");
    }
    // Both render into the 12 cameras of the 3 held-out frames: finite scores of images that
    // show the subject (a blank render scores far below 10 dB against these photos).
    for r in [two, one] {
        assert_eq!(r["views"], 36, "{r}");
        let (p, q) = (num(&r["psnr_db"]), num(&r["ssim"]));
        assert!(p > 10.0 && p < 60.0 && q > 0.0 && q <= 1.0, "{r}");
    }
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    assert!(md.contains("| two-layer (L = 3) | single-layer (L = 3) | ground truth |"), "{md}");

    // One run per shard, given to merge in reverse: the unsplit tables, byte for byte.
    let shard = |i: usize| {
        let o = d.join(format!("cmp_{i}"));
        let shard = format!("{i}/2");
        ok(bin()
            .args(["compare", "--runs", &runs[0], &runs[1], "--capture", &s(&cap), "--out", &s(&o)])
            .args(["--shard", &shard, "--quiet"]));
        s(&o)
    };
    let parts = [shard(2), shard(1)];
    let merged = d.join("cmp_merged");
    ok(bin().args(["merge", "--parts", &parts[0], &parts[1], "--out", &s(&merged), "--quiet"]));
    for f in ["compare.md", "compare.json", "compare.png"] {
        assert!(std::fs::read(merged.join(f)).unwrap() == std::fs::read(out.join(f)).unwrap(), "{f} differs");
    }

    // A capture without ground truth is refused with the folder named.
    let no_gt = bin()
        .args(["compare", "--runs", &runs[0], &runs[1], "--capture", &s(&d.join("ds2")), "--out", &s(&out)])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&no_gt.stderr);
    assert!(!no_gt.status.success() && err.contains("ds2/gt") && err.contains("ground truth"), "{err}");
}

//! The Python package on a real run: `train` writes `model.safetensors` in every checkpoint,
//! `export-weights` restores one that is missing (the checkpoint still verifies and resumes),
//! `decode` writes a frame's inputs and maps, and `python -m twolayer.parity run` rebuilds the
//! inputs from the dataset with `twolayer.Dataset`, decodes them with `twolayer.Run(...).avatar()`
//! and matches both within 1e-4 (relative). Needs a Python with numpy, safetensors and torch
//! (`TWOLAYER_PYTHON`, default `python3`); skipped without one unless `TWOLAYER_REQUIRE_PYTHON=1`.

mod common;
use common::{SMALL_MAPS, bin, s, small_capture};
use std::process::Command;

fn python() -> Option<String> {
    let python = std::env::var("TWOLAYER_PYTHON").unwrap_or_else(|_| "python3".into());
    let found = Command::new(&python).args(["-c", "import numpy, safetensors, torch"]).output();
    if found.is_ok_and(|o| o.status.success()) {
        return Some(python);
    }
    let required = std::env::var("TWOLAYER_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    assert!(!required, "{python} cannot import numpy, safetensors and torch, and TWOLAYER_REQUIRE_PYTHON=1");
    eprintln!("skipped: {python} cannot import numpy, safetensors and torch (set TWOLAYER_PYTHON)");
    None
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn a_trained_run_decodes_in_python_as_in_rust() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("synth.toml"), small_capture()).unwrap();
    // With --json every command prints one JSON object on stdout, its summary.
    let json = |c: &mut Command| -> serde_json::Value {
        let o = c.arg("--json").output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)))
    };
    let synth = json(bin().args(["synth", "--config", &s(&d.join("synth.toml")), "--out", &s(&d.join("cap"))]));
    assert_eq!(synth["frames"], 16);
    let ds = json(
        bin()
            .args(["dataset", "--capture", &s(&d.join("cap")), "--from-gt", "--out", &s(&d.join("ds"))])
            .args(SMALL_MAPS),
    );
    assert_eq!(ds["format"], "twolayer-uv-dataset");
    let run = d.join("run");
    let train = |iterations: &str, resume: bool| {
        let mut c = bin();
        c.args(["train", "--config", "configs/tiny.toml", "--data", &s(&d.join("ds")), "--run", &s(&run)]).args([
            "--iterations",
            iterations,
            "--checkpoint-every",
            "2",
        ]);
        if resume {
            c.arg("--resume");
        }
        json(&mut c)
    };
    assert_eq!(train("4", false)["iterations"], 4);
    // A run's config.json (or its folder) is a config: the same run trained again from it.
    let again = d.join("again");
    let from_run = |config: &std::path::Path, to: &std::path::Path| {
        let mut c = bin();
        c.args(["train", "--config", &s(config), "--data", &s(&d.join("ds")), "--run", &s(to), "--iterations", "4"]);
        json(&mut c);
    };
    from_run(&run, &again);
    from_run(&run.join("config.json"), &d.join("again2"));
    let metrics = |r: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(r.join("metrics.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    assert_eq!(metrics(&again), metrics(&run));
    assert_eq!(metrics(&d.join("again2")), metrics(&run));
    // An unknown device, named on the command line or in TWOLAYER_DEVICE, is refused with the choices.
    for c in [
        bin().args(["info", "--device", "tpu"]).output().unwrap(),
        bin().arg("info").env("TWOLAYER_DEVICE", "tpu").output().unwrap(),
    ] {
        let err = String::from_utf8_lossy(&c.stderr);
        assert!(!c.status.success() && err.contains("tpu") && err.contains("flex, wgpu, ndarray"), "{err}");
    }
    let checkpoints = train::run::checkpoint::list(&run);
    assert_eq!(checkpoints.len(), 2);
    let weights = |c: usize| checkpoints[c].1.join("model.safetensors");
    assert!(weights(0).is_file() && weights(1).is_file());
    // A checkpoint from before weights were exported: export-weights writes it again from model.bpk.
    let written = d.join("written.safetensors");
    std::fs::copy(weights(1), &written).unwrap();
    std::fs::remove_file(weights(1)).unwrap();
    let manifest = checkpoints[1].1.join("manifest.json");
    let mut listed: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    listed.remove("model.safetensors").unwrap();
    std::fs::write(&manifest, serde_json::to_string(&listed).unwrap()).unwrap();
    let exported = json(bin().args(["export-weights", "--run", &s(&run)]));
    assert_eq!((exported["written"].as_array().unwrap().len(), &exported["present"]), (1, &serde_json::json!(1)));
    let tensors = |p: &std::path::Path| data::tensors::read_tensors(p).unwrap();
    assert_eq!(tensors(&weights(1)), tensors(&written));
    train::run::checkpoint::verify(&checkpoints[1].1).unwrap();
    train("6", true);

    let decoded = d.join("decoded.safetensors");
    let d13 = json(bin().args(["decode", "--run", &s(&run), "--frame", "13", "--camera", "1", "--out", &s(&decoded)]));
    assert_eq!(d13["tensors"].as_array().unwrap().len(), 20);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(&python)
        .args(["-m", "twolayer.parity", "run", &s(&run), &s(&decoded), "--frame", "13", "--camera", "1"])
        .env("PYTHONPATH", root.join("python"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let diffs: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    // 10 maps and 10 inputs.
    assert_eq!(diffs.as_object().unwrap().len(), 20, "{diffs}");
    // A frame the dataset does not have is refused with its number.
    let bad =
        bin().args(["decode", "--run", &s(&run), "--frame", "999", "--out", &s(&d.join("x.st"))]).output().unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("--frame") && err.contains("999"), "{err}");
    assert!(!d.join("x.st").exists());
}

/// `bench-step --export` and the PyTorch port's training step (`python -m twolayer.bench`): the
/// port builds the same networks from the exported file (parameter counts equal) and times a
/// step of them with a finite loss.
#[test]
fn the_pytorch_step_times_the_exported_networks() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let export = dir.path().join("export");
    let json = |c: &mut Command| -> serde_json::Value {
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)))
    };
    let rust = json(bin().args(["bench-step", "--config", "configs/tiny.toml", "--batch", "2"]).args([
        "--iterations",
        "1",
        "--warmup",
        "0",
        "--export",
        &s(&export),
        "--json",
    ]));
    for f in ["model.safetensors", "geometry.safetensors", "bench.json"] {
        assert!(export.join(f).is_file(), "--export wrote no {f}");
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let torch = json(
        Command::new(&python)
            .args(["-m", "twolayer.bench", &s(&export), "--iters", "2", "--warmup", "0", "--json"])
            .env("PYTHONPATH", root.join("python")),
    );
    assert_eq!(torch["parameters"], rust["parameters"]);
    assert_eq!(torch["batch"], 2);
    assert!(torch["step_ms_min"].as_f64().unwrap() > 0.0, "{torch}");
    assert!(torch["loss"].as_f64().is_some_and(f64::is_finite), "{torch}");
}

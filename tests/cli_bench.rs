//! `twolayer bench-step` as a user runs it: the tiny config's step on flex, its `--json` summary,
//! and a clear refusal of bad options.

mod common;
use common::bin;

#[test]
fn bench_step_times_the_tiny_step_and_refuses_bad_options() {
    // --json: one JSON object on stdout; the prose and the progress on stderr.
    let o = bin()
        .args(["bench-step", "--config", "configs/tiny.toml", "--batch", "2", "--iterations", "3", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (median, min) = (summary["step_ms_median"].as_f64().unwrap(), summary["step_ms_min"].as_f64().unwrap());
    assert!(min > 0.0 && min <= median, "{summary}");
    assert_eq!(summary["steps"], 3);
    assert!(summary["parameters"].as_u64().unwrap() > 1000, "{summary}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("peak RSS") && err.contains("backward"), "{err}");
    // Its stderr is no terminal here: progress comes as plain lines (the last when it ends);
    // --quiet has none, and without --json the prose is on stdout.
    assert!(err.lines().any(|l| l.starts_with("bench-step 5/5, ")), "{err}");
    let q = bin()
        .args(["bench-step", "--config", "configs/tiny.toml", "--batch", "2", "--iterations", "3", "--quiet"])
        .output()
        .unwrap();
    assert!(q.status.success() && !String::from_utf8_lossy(&q.stderr).contains("bench-step"), "{q:?}");
    assert!(String::from_utf8_lossy(&q.stdout).contains("peak RSS"), "{q:?}");
    // From another folder the default configs are the binary's own copies.
    let elsewhere = tempfile::tempdir().unwrap();
    let o = bin()
        .current_dir(elsewhere.path())
        .args(["bench-step", "--config", "configs/tiny.toml", "--batch", "1", "--iterations", "1", "--warmup", "0"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Zero iterations and a missing config: one-line errors, non-zero exit.
    let o = bin().args(["bench-step", "--config", "configs/tiny.toml", "--iterations", "0"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("at least 1"));
    let o = bin().args(["bench-step", "--config", "configs/missing.toml"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("missing.toml"));
}

//! `twolayer bench-step` as a user runs it: the tiny config's step on flex, the machine-readable
//! last line, and a clear refusal of bad options.

mod common;
use common::bin;

#[test]
fn bench_step_times_the_tiny_step_and_refuses_bad_options() {
    let o = bin()
        .args(["bench-step", "--config", "configs/tiny.toml", "--batch", "2", "--iterations", "3"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let last = out.lines().last().unwrap();
    let field = |name: &str| -> f64 {
        let v = last.split_whitespace().find_map(|f| f.strip_prefix(&format!("{name}="))).unwrap();
        v.parse().unwrap()
    };
    let (median, min) = (field("step_ms_median"), field("step_ms_min"));
    println!("{out}");
    assert!(min > 0.0 && min <= median, "{last}");
    assert!(out.contains("peak RSS") && out.contains("backward"), "{out}");
    // Its stderr is no terminal here: progress comes as plain lines (the last when it ends);
    // --quiet has none.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.lines().any(|l| l.starts_with("bench-step 5/5, ")), "{err}");
    let q = bin()
        .args(["bench-step", "--config", "configs/tiny.toml", "--batch", "2", "--iterations", "3", "--quiet"])
        .output()
        .unwrap();
    assert!(q.status.success() && !String::from_utf8_lossy(&q.stderr).contains("bench-step"), "{q:?}");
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

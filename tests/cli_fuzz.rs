//! `twolayer fuzz`: the saved inputs that once crashed a reader (`tests/fuzz/<reader>/`) are
//! refused cleanly now, every reader survives a short mutation run, and the command itself
//! reports a panicking input as a finding.

mod common;
use common::bin;

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn saved_inputs_replay_cleanly_and_every_reader_survives_a_short_run() {
    let found = tempfile::tempdir().unwrap();
    let f = found.path().to_str().unwrap();
    let o = bin().args(["fuzz", "--replay", "tests/fuzz", "--found", f]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("ply: 2 saved inputs replayed"), "{out}");
    assert!(out.contains("registration-json: 1 saved inputs replayed"), "{out}");
    assert!(out.contains("capture-json: 1 saved inputs replayed"), "{out}");
    let o = bin().args(["fuzz", "--seconds", "1", "--found", f]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}{}", String::from_utf8_lossy(&o.stderr));
    for reader in
        ["obj", "ply", "bvh", "weights", "image", "safetensors", "train-config", "cameras-json", "dataset-manifest"]
    {
        assert!(out.contains(&format!("{reader}: ")) && out.contains(" cases in "), "{reader}: {out}");
    }
    assert!(std::fs::read_dir(found.path()).unwrap().next().is_none(), "nothing found, nothing left behind");
    let o = bin().args(["fuzz", "nope", "--found", f]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("invalid value 'nope'") && err.contains("dataset-manifest"), "{err}");
    // A reader that never returns is caught by the per-case watchdog: a finding, its input saved.
    let o = bin()
        .args(["fuzz", "obj", "--inject-hang", "--hang-seconds", "0.5", "--seconds", "600", "--found", f])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("obj: hung: still running after") && out.contains("input saved to"), "{out}");
    assert_eq!(std::fs::read_dir(found.path().join("obj")).unwrap().count(), 1);
}

/// `fuzz --shard I/N` fuzzes its block of the chosen readers (from the flag or a scheduler's
/// array index); more shards than readers are refused.
#[test]
fn a_fuzz_shard_takes_its_block_of_the_readers() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().to_str().unwrap();
    let run = |args: &[&str], env: &[(&str, &str)]| {
        let o = bin()
            .args(["fuzz", "obj", "ply", "bvh", "--seconds", "0.2", "--found", f])
            .args(args)
            .envs(env.iter().copied())
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr))
    };
    let (code, out) = run(&["--shard", "2/2"], &[]);
    assert!(code == Some(0) && out.contains("ply:") && out.contains("bvh:") && !out.contains("obj:"), "{out}");
    let (code, out) = run(&[], &[("JOB_COMPLETION_INDEX", "0"), ("TWOLAYER_SHARDS", "3")]);
    assert!(
        code == Some(0)
            && out.contains("shard 1/3 from JOB_COMPLETION_INDEX=0")
            && out.contains("obj:")
            && !out.contains("ply:"),
        "{out}"
    );
    let (code, out) = run(&["--shard", "1/4"], &[]);
    assert!(code == Some(1) && out.contains("4 shards for 3 readers"), "{out}");
}

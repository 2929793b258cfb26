//! The trainer as a user runs it: a training process killed with SIGKILL mid-run resumes from
//! its last complete checkpoint and ends where an uninterrupted run ends.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{SMALL_MAPS, bin, ok};

fn rows(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

#[test]
fn a_killed_run_resumes_and_matches_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let synth = d.join("synth.toml");
    std::fs::write(&synth, testkit::CapturePreset::Tiny.toml("20..30")).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    ok(bin().args(["synth", "--config", &s(&synth), "--out", &s(&d.join("cap"))]));
    ok(bin()
        .args(["dataset", "--capture", &s(&d.join("cap")), "--from-gt", "--out", &s(&d.join("ds"))])
        .args(SMALL_MAPS));
    let train_for = |run: &str, iterations: &str, extra: &[&str]| {
        let mut c = bin();
        c.args(["train", "--config", "configs/tiny.toml", "--data", &s(&d.join("ds")), "--run", &s(&d.join(run))])
            .args(["--iterations", iterations, "--checkpoint-every", "1"])
            .args(extra);
        c
    };
    let train = |run: &str, extra: &[&str]| train_for(run, "30", extra);
    ok(&mut train("whole", &[]));
    // Start, wait for a few checkpoints, kill -9; resume, kill again; resume to the end.
    let kill_at = |extra: &[&str], checkpoint: usize| {
        let mut child = train("killed", extra)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let ck = d.join("killed/checkpoints");
        let t = Instant::now();
        while train::run::checkpoint::list(&d.join("killed")).last().is_none_or(|c| c.0 < checkpoint) {
            assert!(t.elapsed() < Duration::from_secs(120), "no checkpoint {checkpoint} appeared in {}", ck.display());
            if let Ok(Some(status)) = child.try_wait() {
                panic!("training ended before it could be killed: {status}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        let at_kill = train::run::checkpoint::latest(&d.join("killed")).unwrap().0;
        assert!(at_kill < 30, "the run finished before the kill");
        at_kill
    };
    let first = kill_at(&[], 5);
    let at_kill = kill_at(&["--resume"], first + 8);
    ok(&mut train("killed", &["--resume"]));
    assert_eq!(
        rows(&d.join("whole")),
        rows(&d.join("killed")),
        "killed at {first} and {at_kill}: losses differ after resume"
    );
    // Resuming a finished run whose newest optimizer state is garbage: that checkpoint is named
    // and passed over, and the run continues from the one before.
    let (_, last) = train::run::checkpoint::latest(&d.join("killed")).unwrap();
    std::fs::write(last.join("optim.bpk"), b"garbage").unwrap();
    let o = train_for("killed", "31", &["--resume"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("00000030: optim.bpk is damaged") && err.contains("00000029, the newest intact"), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    // The disk fills while a checkpoint is written (a 256 KiB file-size limit, with SIGXFSZ
    // ignored so that the write fails with EFBIG instead of killing the process): training stops
    // with an error naming the checkpoint, the last good one stays intact, and once there is
    // room again `--resume` goes on from it.
    ok(&mut train_for("full", "2", &[]));
    let mut args = vec![env!("CARGO_BIN_EXE_twolayer").to_string()];
    args.extend(train_for("full", "4", &["--resume"]).get_args().map(|a| a.to_string_lossy().into_owned()));
    let quoted: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
    let o = Command::new("bash")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["-c", &format!("trap '' XFSZ; ulimit -f 256; exec {}", quoted.join(" "))])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("checkpoints") && err.contains("File too large") && !err.contains("panicked"), "{err}");
    let (it, last) = train::run::checkpoint::latest(&d.join("full")).unwrap();
    assert_eq!(it, 2);
    train::run::checkpoint::verify(&last).unwrap();
    ok(&mut train_for("full", "4", &["--resume"]));
    assert_eq!(train::run::checkpoint::latest(&d.join("full")).unwrap().0, 4);
}

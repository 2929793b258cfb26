//! Commands killed with SIGKILL at two moments each, then run again, end with exactly the output
//! of an uninterrupted run: `synth`, `dataset`, `render` and `register` write `OUT.partial` and
//! rename it when complete.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{SMALL_MAPS, bin, ok, s, small_capture};

/// Every file under `root` (relative path, bytes), but the timings, which differ from run to run:
/// `summary.json` and `report.json` left out, `report.md`'s closing "… 2.2 s." cut and its table
/// of stage seconds dropped.
fn files(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if !["summary.json", "report.json"].contains(&p.file_name().unwrap().to_str().unwrap()) {
                let mut bytes = std::fs::read(&p).unwrap();
                if p.file_name().unwrap() == "report.md" {
                    let text = String::from_utf8(bytes).unwrap();
                    let mut in_timings = false;
                    let untimed: Vec<&str> = text
                        .lines()
                        .filter(|l| {
                            in_timings = l.starts_with("| stage | seconds") || (in_timings && l.starts_with('|'));
                            !in_timings
                        })
                        .map(|l| if l.ends_with(" s.") { l.rsplitn(3, ' ').last().unwrap() } else { l })
                        .collect();
                    bytes = untimed.join("\n").into_bytes();
                }
                out.push((p.strip_prefix(root).unwrap().to_path_buf(), bytes));
            }
        }
    }
    out.sort();
    out
}

fn count_files(root: &Path) -> usize {
    let Ok(rd) = std::fs::read_dir(root) else { return 0 };
    rd.flatten().map(|e| if e.path().is_dir() { count_files(&e.path()) } else { 1 }).sum()
}

fn sibling(out: &Path, suffix: &str) -> PathBuf {
    out.with_file_name(format!("{}.{suffix}", out.file_name().unwrap().to_str().unwrap()))
}

/// Starts `cmd`, waits until its `OUT.partial` holds `files` files, kills it with SIGKILL.
fn kill_when(cmd: Command, out: &Path, files: usize) {
    let partial = sibling(out, "partial");
    kill_once(cmd, out, &format!("{} held {files} files", partial.display()), &|| {
        partial.is_dir() && count_files(&partial) >= files
    });
}

/// Starts `cmd`, waits until `ready`, kills it with SIGKILL; it must have left no `out`.
fn kill_once(mut cmd: Command, out: &Path, what: &str, ready: &dyn Fn() -> bool) {
    let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let t = Instant::now();
    while !ready() {
        assert!(t.elapsed() < Duration::from_secs(300), "never {what}");
        if let Ok(Some(status)) = child.try_wait() {
            panic!("{} finished ({status}) before it could be killed when {what}", out.display());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.exists(), "a killed run left {}", out.display());
}

/// Runs `command` into `reference`; into `killed` kills it at its first file and halfway, then
/// runs it to the end: the two outputs must be equal.
fn kill_twice_and_rerun(what: &str, command: &dyn Fn(&Path) -> Command, reference: &Path, killed: &Path) {
    ok(&mut command(reference));
    let all = count_files(reference);
    for at in [1, all / 2] {
        kill_when(command(killed), killed, at);
    }
    ok(&mut command(killed));
    assert!(files(reference) == files(killed), "{what}: the rerun differs from the uninterrupted run");
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn killed_synth_dataset_and_render_runs_rerun_to_the_uninterrupted_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("synth.toml");
    std::fs::write(&cfg, small_capture()).unwrap();
    let synth = |out: &Path| {
        let mut c = bin();
        c.args(["synth", "--config", &s(&cfg), "--out", &s(out)]);
        c
    };
    let reference = d.join("ref");
    kill_twice_and_rerun("synth", &synth, &reference, &d.join("killed"));
    let dataset = |out: &Path| {
        let mut c = bin();
        c.args(["dataset", "--capture", &s(&reference), "--from-gt", "--out", &s(out)]).args(SMALL_MAPS);
        c
    };
    kill_twice_and_rerun("dataset", &dataset, &d.join("ds_ref"), &d.join("ds_killed"));
    let run = d.join("run");
    ok(bin().args(["train", "--config", "configs/tiny.toml", "--data", &s(&d.join("ds_ref")), "--run", &s(&run)]));
    let render = |out: &Path| {
        let mut c = bin();
        c.args(["render", "--run", &s(&run), "--capture", &s(&reference), "--out", &s(out)]);
        c
    };
    kill_twice_and_rerun("render", &render, &d.join("render_ref"), &d.join("render_killed"));
}

/// `register` computes every frame before it writes: killed while it solves (two seconds after it
/// took its folder lock) and while it writes (the first file in `OUT.partial`), then run again
/// (taking over the dead process's lock), it writes what an uninterrupted run writes.
#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn a_killed_register_reruns_to_the_uninterrupted_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Three frames in 12 cameras at 160²: large enough for the clothing label (64² has none).
    let cfg = d.join("synth.toml");
    let capture = testkit::CapturePreset::Preview.toml("1..4");
    std::fs::write(&cfg, capture).unwrap();
    let cap = d.join("capture");
    ok(bin().args(["synth", "--config", &s(&cfg), "--out", &s(&cap)]));
    let register = |out: &Path| {
        let mut c = bin();
        c.args(["register", "--capture", &s(&cap), "--out", &s(out), "--quiet"]);
        c
    };
    let (reference, killed) = (d.join("ref"), d.join("killed"));
    ok(&mut register(&reference));
    let lock = sibling(&killed, "lock");
    let locked_at = std::cell::Cell::new(None::<Instant>);
    kill_once(register(&killed), &killed, "it had solved for two seconds", &|| {
        if locked_at.get().is_none() && lock.exists() {
            locked_at.set(Some(Instant::now()));
        }
        locked_at.get().is_some_and(|t| t.elapsed() > Duration::from_secs(2))
    });
    assert!(lock.exists() && !sibling(&killed, "partial").exists(), "killed before writing, with its lock");
    kill_when(register(&killed), &killed, 1);
    ok(&mut register(&killed));
    assert!(files(&reference) == files(&killed), "register: the rerun differs from the uninterrupted run");
    assert!(!lock.exists(), "the rerun releases the lock it took over");
}

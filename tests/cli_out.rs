//! Output folders never take a user's files (`data::staging`): every command that writes a
//! folder refuses one holding files that are not its own earlier output, the current folder,
//! and a folder that is or holds its input; `--force` replaces a user's folder only when asked.

mod common;
use common::{bin, ok, s};
use std::path::Path;

fn refused(args: &[String], folder: &Path, says: &[&str]) {
    let o = bin().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    for w in says {
        assert!(err.contains(w), "{args:?}: '{w}' not in: {err}");
    }
    assert!(err.contains(&*folder.file_name().unwrap().to_string_lossy()), "{args:?} does not name the folder: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{args:?}: one line, got: {err}");
}

fn strs(a: &[&str]) -> Vec<String> {
    a.iter().map(|x| x.to_string()).collect()
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn a_users_folder_survives_every_command_and_inputs_and_the_current_folder_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("synth.toml");
    std::fs::write(&cfg, testkit::CapturePreset::Micro.toml("20..22")).unwrap();
    // Real inputs: a capture (into an empty folder that exists: allowed) and its dataset.
    let cap = d.join("capture");
    std::fs::create_dir_all(&cap).unwrap();
    ok(bin().args(["synth", "--config", &s(&cfg), "--out", &s(&cap)]));
    ok(bin().args(["synth", "--config", &s(&cfg), "--out", &s(&cap)])); // its own earlier output: replaced
    let ds = d.join("dataset");
    let maps = ["--geometry-size", "16", "--texture-size", "16", "--ao-size", "16"];
    ok(bin().args(["dataset", "--capture", &s(&cap), "--from-gt", "--out", &s(&ds)]).args(maps));

    let mine = d.join("mywork");
    std::fs::create_dir_all(mine.join("notes")).unwrap();
    std::fs::write(mine.join("thesis.tex"), "years of work").unwrap();
    std::fs::write(mine.join("notes/a.txt"), "more").unwrap();
    let m = s(&mine);
    let (c, g, run) = (s(&cap), s(&cap.join("gt")), s(&d.join("no-run")));
    let commands: Vec<Vec<String>> = vec![
        strs(&["synth", "--config", &s(&cfg), "--out", &m]),
        strs(&["dataset", "--capture", &c, "--from-gt", "--out", &m]),
        strs(&["register", "--capture", &c, "--out", &m]),
        strs(&["merge", "--out", &m, "--parts", &g]),
        strs(&["render", "--run", &run, "--capture", &c, "--out", &m]),
        strs(&["align", "--run", &run, "--capture", &c, "--out", &m]),
        strs(&["slide", "--registered", &g, "--capture", &c, "--out", &m]),
        strs(&["pose", "--frames", "0..2", "--out", &m]),
        strs(&["animate", "--run", &run, "--out", &m]),
        strs(&["compare", "--runs", &run, &run, "--capture", &c, "--out", &m]),
        strs(&["show", "--data", &s(&ds), "--out", &m]),
        strs(&["export", "--run", &run, "--out", &s(&d.join("a.glb")), "--obj", &m]),
        strs(&["demo", "--out", &m]),
    ];
    for args in &commands {
        refused(args, &mine, &["--force", "not empty"]);
        assert_eq!(std::fs::read_to_string(mine.join("thesis.tex")).unwrap(), "years of work", "{args:?}");
        assert_eq!(std::fs::read_to_string(mine.join("notes/a.txt")).unwrap(), "more", "{args:?}");
        assert_eq!(std::fs::read_dir(&mine).unwrap().count(), 2, "{args:?} added to the folder");
        assert!(!d.join("mywork.partial").exists(), "{args:?}");
    }
    // Single-file outputs: a user's file is not a GLB or a viewer page.
    let thesis = s(&mine.join("thesis.tex"));
    refused(&strs(&["export", "--run", &run, "--out", &thesis]), &mine.join("thesis.tex"), &["--force"]);
    let glb = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/glb/triangle.glb");
    refused(&strs(&["view", "--glb", &s(&glb), "--out", &thesis]), &mine.join("thesis.tex"), &["--force"]);
    refused(&strs(&["view", "--glb", &s(&glb), "--out", &m]), &mine, &["is a folder"]);
    assert_eq!(std::fs::read_to_string(mine.join("thesis.tex")).unwrap(), "years of work");
    let page = d.join("a.html");
    ok(bin().args(["view", "--glb", &s(&glb), "--out", &s(&page)]));
    ok(bin().args(["view", "--glb", &s(&glb), "--out", &s(&page)])); // its own earlier page: replaced
    // Another command's output is not this one's.
    refused(&strs(&["dataset", "--capture", &c, "--from-gt", "--out", &c]), &cap, &["input"]);
    refused(&strs(&["register", "--capture", &s(&ds), "--out", &s(&ds)]), &ds, &["input"]);
    refused(&strs(&["synth", "--config", &s(&cfg), "--out", &s(&ds)]), &ds, &["`twolayer dataset`", "--force"]);
    // The input itself, or a folder holding it, even with --force.
    for out in [&cap, &d.to_path_buf()] {
        refused(&strs(&["dataset", "--capture", &c, "--from-gt", "--force", "--out", &s(out)]), out, &["input"]);
        refused(&strs(&["align", "--run", &run, "--capture", &c, "--force", "--out", &s(out)]), out, &["input"]);
    }
    // The run itself (an input of render and align), even with --force.
    for cmd in ["render", "align"] {
        refused(&strs(&[cmd, "--run", &run, "--capture", &c, "--force", "--out", &run]), Path::new(&run), &["input"]);
    }
    assert!(cap.join("capture.json").is_file() && ds.join("manifest.json").is_file());
    // The current folder (the tests run in the repository root), even with --force.
    for out in [".", "./", ".."] {
        let o = bin().args(["synth", "--config", &s(&cfg), "--force", "--out", out]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("current folder"), "--out {out}: {err}");
    }
    assert!(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml").is_file());
    // --force replaces the user's folder, when asked.
    ok(bin().args(["synth", "--config", &s(&cfg), "--force", "--out", &m]));
    assert!(!mine.join("thesis.tex").exists() && mine.join("capture.json").is_file());
}

#[test]
fn a_full_disk_names_the_file_and_leaves_the_earlier_output_whole() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("synth.toml");
    std::fs::write(&cfg, testkit::CapturePreset::Micro.toml("20..22")).unwrap();
    let out = d.join("capture");
    ok(bin().args(["synth", "--config", &s(&cfg), "--out", &s(&out)]));
    let before = std::fs::read(out.join("capture.json")).unwrap();
    // The disk "fills" at 16 KiB per file (SIGXFSZ ignored, so writes fail with EFBIG).
    let o = std::process::Command::new("bash")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "-c",
            &format!(
                "trap '' XFSZ; ulimit -f 16; exec '{}' synth --config '{}' --out '{}'",
                env!("CARGO_BIN_EXE_twolayer"),
                s(&cfg),
                s(&out)
            ),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("File too large") && err.contains("capture") && !err.contains("panicked"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert_eq!(std::fs::read(out.join("capture.json")).unwrap(), before, "the earlier capture stays whole");
    let left: Vec<_> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left.len(), 2, "nothing but the config and the capture: {left:?}");
}

#[test]
fn an_idle_client_does_not_block_the_viewer_server() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let glb = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/glb/triangle.glb");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut child = bin()
        .args(["view", "--glb", &s(&glb), "--out", &s(&dir.path().join("a.html")), "--serve", &port.to_string()])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    let idle = loop {
        match std::net::TcpStream::connect(("127.0.0.1", port)) {
            Ok(c) => break c,
            Err(_) if t.elapsed().as_secs() < 60 => std::thread::sleep(std::time::Duration::from_millis(50)),
            Err(e) => panic!("the server never listened: {e}"),
        }
    };
    // The idle client sends nothing; a second one is answered at once, long before its timeout.
    let asked = std::time::Instant::now();
    let mut c = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    c.set_read_timeout(Some(std::time::Duration::from_secs(8))).unwrap();
    c.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut page = Vec::new();
    let got = c.read_to_end(&mut page);
    let waited = asked.elapsed();
    child.kill().unwrap();
    child.wait().unwrap();
    drop(idle);
    got.unwrap();
    let text = String::from_utf8_lossy(&page);
    assert!(
        text.starts_with("HTTP/1.1 200 OK") && text.contains("twolayer avatar"),
        "{}",
        &text[..text.len().min(200)]
    );
    assert!(waited.as_secs_f64() < 5.0, "answered after {waited:?} beside an idle client");
}

//! `twolayer pose`, `info` and `register` as a user runs them: real files on disk, the committed
//! assets, and the independent reference (`geometry/tests/data/pose-01_01.json`, mm).

use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn twolayer(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_twolayer")).args(args).output().expect("binary runs")
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The largest coordinate difference (mm) of `twolayer pose`'s joints from the reference's over
/// its four frames, among the joints `keep` accepts by name.
fn pose_vs_reference(extra: &[&str], keep: impl Fn(&str) -> bool) -> f64 {
    let out = tempfile::tempdir().unwrap();
    let mut args = vec!["pose", "--frames", "0..751:250", "--out", out.path().to_str().unwrap()];
    args.extend(extra);
    let o = twolayer(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [0, 250, 500, 750] {
        let obj = std::fs::read_to_string(out.path().join(format!("frame_{f:05}.obj"))).unwrap();
        assert_eq!(obj.lines().filter(|l| l.starts_with("v ")).count(), 13_380);
        assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), 26_756);
    }
    let ours = json(&out.path().join("joints.json"));
    let reference = json(&Path::new(env!("CARGO_MANIFEST_DIR")).join("geometry/tests/data/pose-01_01.json"));
    let names: Vec<&str> = ours["names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert_eq!(names.len(), 31);
    let mut worst = 0.0f64;
    for k in 0..4 {
        for (ri, rname) in reference["joint_names"].as_array().unwrap().iter().enumerate() {
            let rname = rname.as_str().unwrap();
            if !keep(rname) {
                continue;
            }
            let oi = names.iter().position(|n| *n == rname).unwrap();
            for d in 0..3 {
                let a = ours["frames"][k][oi][d].as_f64().unwrap();
                let b = reference["joints"][k][ri][d].as_f64().unwrap();
                worst = worst.max((a - b).abs());
            }
        }
    }
    worst
}

#[test]
fn pose_writes_meshes_and_joints_that_match_the_reference() {
    // The reference implements the minimal alignment.
    let worst = pose_vs_reference(&["--minimal-alignment"], |_| true);
    assert!(worst < 0.5, "joints differ from the reference by {worst} mm");
    // The default (hinged) alignment rolls the arms about their bones: the joints at the bones'
    // ends stay; the hands' thumbs and fingers follow the hands' roll.
    let in_hand = |n: &str| ["Thumb", "Finger"].iter().any(|h| n.contains(h));
    let worst = pose_vs_reference(&[], |n| !in_hand(n));
    assert!(worst < 0.5, "hinged: joints differ from the reference by {worst} mm");
}

#[test]
fn info_prints_the_body_model() {
    let o = twolayer(&["info"]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(s.contains("13380") && s.contains("31 (root Hips)") && s.contains("pose dimension  90"), "{s}");
}

#[test]
fn bad_input_exits_non_zero_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let bvh = dir.path().join("cut.bvh");
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("data/assets/cmu/01_01.bvh")).unwrap();
    std::fs::write(&bvh, &text[..text.len() / 2]).unwrap();
    let o = twolayer(&["pose", "--bvh", bvh.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(err.contains("cut.bvh") && err.contains("frame"), "{err}");
    assert!(!err.contains("panicked"));
    let o = twolayer(&["info", "--mesh", "/no/such/body.obj"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/no/such/body.obj"));
}

/// `twolayer register` refuses a bad config or capture folder with the file named, exit ≠ 0.
#[test]
fn register_names_a_bad_config_or_capture() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("register.toml");
    // `extends = "register.toml"` in a file of that name is the bundled config, not the file.
    std::fs::write(&cfg, "extends = \"register.toml\"\n[segmentation]\nmin_views = 0\n").unwrap();
    let out = dir.path().join("out");
    let (c, o) = (cfg.to_str().unwrap(), out.to_str().unwrap());
    let r = twolayer(&["register", "--config", c, "--capture", "nowhere", "--out", o]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && err.contains("register.toml") && err.contains("segmentation.min_views"), "{err}");
    // Without a base, every key must be written: the first missing one is named, with the way out.
    std::fs::write(&cfg, "[segmentation]\nmin_views = 2\n").unwrap();
    let r = twolayer(&["register", "--config", c, "--capture", "nowhere", "--out", o]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success()
            && err.contains("config key `body_shape`: missing, and ")
            && err.contains("extends = \"register.toml\""),
        "{err}"
    );
    let r = twolayer(&["register", "--capture", dir.path().to_str().unwrap(), "--out", o]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && err.contains("capture.json") && !err.contains("panicked"), "{err}");
}

/// `twolayer register --templates` and `twolayer merge` name a folder that is not a registration.
#[test]
fn templates_and_merge_name_a_bad_registration() {
    let dir = tempfile::tempdir().unwrap();
    let (d, o) = (dir.path().to_str().unwrap(), dir.path().join("out"));
    let o = o.to_str().unwrap();
    let r = twolayer(&["register", "--capture", d, "--out", o, "--templates", d]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && !err.contains("panicked"), "{err}");
    let r = twolayer(&["merge", "--out", o, "--parts", d]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.code() == Some(1) && err.contains("registration.json") && !err.contains("panicked"), "{err}");
}

/// `twolayer slide` and `drift` name a folder that is not a registration, and a bad setting; no
/// output is left.
#[test]
fn slide_names_a_bad_registration_or_setting() {
    let dir = tempfile::tempdir().unwrap();
    let (d, o) = (dir.path().to_str().unwrap(), dir.path().join("out"));
    let o = o.to_str().unwrap();
    let r = twolayer(&["slide", "--registered", d, "--capture", d, "--out", o]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.code() == Some(1) && err.contains("registration.json") && !err.contains("panicked"), "{err}");
    let bad = dir.path().join("slide.toml");
    std::fs::write(&bad, "damping = -1.0\n").unwrap();
    let r = twolayer(&["slide", "--registered", d, "--capture", d, "--out", o, "--config", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.code() == Some(1) && err.contains("slide.toml") && err.contains("damping"), "{err}");
    let r = twolayer(&["drift", "--registered", d, "--capture", d, "--seen"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.code() == Some(1) && err.contains("gt/registration.json") && !err.contains("panicked"), "{err}");
    assert!(!dir.path().join("out").exists());
}

/// `twolayer render` names a folder that is not a run, or a driver it does not know; exit ≠ 0.
#[test]
fn render_names_a_bad_run_or_driver() {
    let dir = tempfile::tempdir().unwrap();
    let (d, o) = (dir.path().to_str().unwrap(), dir.path().join("out"));
    let o = o.to_str().unwrap();
    let r = twolayer(&["render", "--run", d, "--capture", d, "--out", o]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.code() == Some(1) && err.contains("config.json") && !err.contains("panicked"), "{err}");
    assert!(!dir.path().join("out").exists());
    let r = twolayer(&["render", "--run", d, "--capture", d, "--out", o, "--driver", "pose"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && err.contains("invalid value 'pose'") && err.contains("encoder, tcn"), "{err}");
}

/// A binary moved to another folder finds the assets that travel beside it (`assets/`), before
/// the build's: a copy of the body stretched 10 % in height is the one `info` measures.
#[test]
fn a_moved_binary_reads_the_assets_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("bin");
    let rigs = bin.join("assets/makehuman/rigs");
    std::fs::create_dir_all(&rigs).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_twolayer"), bin.join("twolayer")).unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/assets/makehuman");
    for f in ["rig.cmu_mb.json", "weights.cmu_mb.json"] {
        std::fs::copy(src.join("rigs").join(f), rigs.join(f)).unwrap();
    }
    let obj = std::fs::read_to_string(src.join("base.obj")).unwrap();
    let stretched: Vec<String> = obj
        .lines()
        .map(|l| match l.strip_prefix("v ") {
            Some(rest) => {
                let v: Vec<f64> = rest.split_whitespace().map(|x| x.parse().unwrap()).collect();
                format!("v {} {} {}", v[0], v[1] * 1.1, v[2])
            }
            None => l.to_string(),
        })
        .collect();
    std::fs::write(bin.join("assets/makehuman/base.obj"), stretched.join("\n") + "\n").unwrap();
    let height = |o: std::process::Output| -> f64 {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s = String::from_utf8_lossy(&o.stdout).into_owned();
        let line = s.lines().find(|l| l.trim_start().starts_with("height")).unwrap_or_else(|| panic!("{s}"));
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    };
    let built = height(twolayer(&["info"]));
    let moved = height(Command::new(bin.join("twolayer")).arg("info").current_dir(dir.path()).output().unwrap());
    assert!((moved / built - 1.1).abs() < 1e-3, "height {moved} mm beside the moved binary, {built} mm built");
}

/// `align`'s shard comes from `--shard` (or its former name `--chunks`), else from a scheduler's
/// array index; one out of range is refused naming the value, before any work or output.
#[test]
fn align_names_a_bad_shard_from_the_flag_or_the_environment() {
    let dir = tempfile::tempdir().unwrap();
    let (d, o) = (dir.path().to_str().unwrap(), dir.path().join("out"));
    let o = o.to_str().unwrap();
    for flag in ["--shard", "--chunks"] {
        let r = twolayer(&["align", "--run", d, "--capture", d, "--out", o, flag, "3/2"]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && err.contains("3/2") && err.contains("1 ≤ I ≤ N"), "{flag}: {err}");
    }
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_twolayer"))
        .args(["align", "--run", d, "--capture", d, "--out", o])
        .env("SLURM_ARRAY_TASK_ID", "5")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        r.status.code() == Some(1) && err.contains("SLURM_ARRAY_TASK_ID=5") && err.contains("outside 2 shards"),
        "{err}"
    );
    assert!(!dir.path().join("out").exists());
}

/// `register`'s shard: from `--shard` or a scheduler's array index, and only with the templates
/// of an earlier registration; refused before any work or output.
#[test]
fn register_names_a_bad_shard_or_a_shard_without_templates() {
    let dir = tempfile::tempdir().unwrap();
    let (d, o) = (dir.path().to_str().unwrap(), dir.path().join("out"));
    let o = o.to_str().unwrap();
    let r = twolayer(&["register", "--capture", d, "--out", o, "--shard", "0/0"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && err.contains("0/0") && err.contains("1 ≤ I ≤ N"), "{err}");
    let r = twolayer(&["register", "--capture", d, "--out", o, "--shard", "2/3"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.code() == Some(1) && err.contains("--shard 2/3") && err.contains("--templates"), "{err}");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_twolayer"))
        .args(["register", "--capture", d, "--out", o, "--templates", d])
        .env("JOB_COMPLETION_INDEX", "3")
        .env("TWOLAYER_SHARDS", "3")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        r.status.code() == Some(1) && err.contains("JOB_COMPLETION_INDEX=3") && err.contains("outside 3 shards"),
        "{err}"
    );
    assert!(!dir.path().join("out").exists());
}

/// Two tasks given one output folder: while one holds it, another `align` or `render` is refused
/// by the folder's lock, naming the holder, before any work.
#[test]
fn a_second_task_on_the_same_output_folder_is_refused_by_its_lock() {
    let dir = tempfile::tempdir().unwrap();
    let (d, out) = (dir.path().to_str().unwrap(), dir.path().join("out"));
    let held = data::lock::FolderLock::acquire(&data::lock::beside(&out), &out).unwrap();
    let o = out.to_str().unwrap();
    for args in [["align", "--run", d, "--capture", d, "--out", o], ["render", "--run", d, "--capture", d, "--out", o]]
    {
        let r = twolayer(&[&args[..], &["--shard", "1/2"]].concat());
        let err = String::from_utf8_lossy(&r.stderr);
        let pid = std::process::id().to_string();
        assert!(
            r.status.code() == Some(1) && err.contains("in use by process") && err.contains(&pid),
            "{args:?}: {err}"
        );
    }
    drop(held);
    assert!(!out.exists());
}

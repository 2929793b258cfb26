//! `deploy/slurm`'s recipes on a real Slurm: a one-node cluster (`deploy/slurm/local-cluster.sh`:
//! Debian's slurm-wlm and munge, started as root) runs the pipeline — templates, the register
//! array of 2 tasks and its merge, dataset, training, the align array of 2 tasks and its merge,
//! the retraining — submitted by `deploy/slurm/submit.sh` and waited for with `squeue`; the
//! merged registration and alignment are compared, file by file, with the same stages run
//! unsplit. Without Slurm the test says so and passes, unless `TWOLAYER_REQUIRE_SLURM=1` (as in
//! `.ci/run`), which makes it fail.

mod common;

use common::{SMALL_MAPS, bin, ok, s};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The cluster's `SLURM_CONF`, started (or found running) by `local-cluster.sh`.
fn cluster() -> Option<String> {
    let required = std::env::var("TWOLAYER_REQUIRE_SLURM").is_ok_and(|v| v == "1");
    let missing = ["sbatch", "slurmctld", "slurmd", "munged"]
        .into_iter()
        .filter(|b| !Command::new("sh").args(["-c", &format!("command -v {b}")]).output().unwrap().status.success())
        .collect::<Vec<_>>();
    if !missing.is_empty() {
        assert!(
            !required,
            "TWOLAYER_REQUIRE_SLURM=1 but {missing:?} are not installed (apt-get install slurm-wlm munge)"
        );
        eprintln!("skipped: {missing:?} not installed (apt-get install slurm-wlm munge)");
        return None;
    }
    let root = String::from_utf8_lossy(&Command::new("id").arg("-u").output().unwrap().stdout).trim() == "0";
    if !root {
        assert!(!required, "TWOLAYER_REQUIRE_SLURM=1 but the cluster's daemons start as root only");
        eprintln!("skipped: the one-node cluster's daemons start as root only");
        return None;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm/local-cluster.sh");
    let o = Command::new(&script).arg("start").output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    if !o.status.success() {
        let why = format!("local-cluster.sh start failed: {}{}", out, String::from_utf8_lossy(&o.stderr));
        assert!(!required, "TWOLAYER_REQUIRE_SLURM=1 but {why}");
        eprintln!("skipped: {why}");
        return None;
    }
    let conf = out.lines().find_map(|l| l.strip_prefix("export SLURM_CONF=")).expect("SLURM_CONF printed");
    Some(conf.trim().to_string())
}

/// Every file under `root` but those named in `skip`, by path relative to it.
fn files(root: &Path, skip: &[&str]) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { walk(&p, out) } else { out.push(p) }
        }
    }
    let mut all = Vec::new();
    walk(root, &mut all);
    all.into_iter()
        .filter(|p| !skip.contains(&p.file_name().unwrap().to_str().unwrap()))
        .map(|p| (p.strip_prefix(root).unwrap().to_path_buf(), std::fs::read(&p).unwrap()))
        .collect()
}

/// `merged` holds the files of `whole`, byte for byte, but for the records of how each was made.
fn assert_same(merged: &Path, whole: &Path) {
    let skip = [".twolayer-output", "merge.json", "shard.json", "report.json", "report.md", "align.json"];
    let (a, b) = (files(merged, &skip), files(whole, &skip));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "{} vs {}",
        merged.display(),
        whole.display()
    );
    assert!(a.len() > 10, "{} holds {} files", merged.display(), a.len());
    for (name, bytes) in &a {
        assert!(bytes == &b[name], "{} differs from the unsplit run's", merged.join(name).display());
    }
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn the_pipeline_runs_as_slurm_array_jobs_and_merges_into_the_unsplit_outputs() {
    let Some(conf) = cluster() else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Eight frames in 12 cameras at 160² (a registration needs the clothing label); chains of 4.
    let synth = d.join("synth.toml");
    std::fs::write(&synth, testkit::CapturePreset::Preview.toml("1..9")).unwrap();
    let reg_cfg = d.join("register.toml");
    std::fs::write(&reg_cfg, "extends = \"register.toml\"\n[tracking]\nchain_frames = 4\n").unwrap();
    let (cap, work) = (d.join("cap"), d.join("work"));
    ok(bin().args(["synth", "--config", &s(&synth), "--out", &s(&cap), "--quiet"]));
    let dataset_args = format!("{} --validation-fraction 0.25 --camera-stride 4", SMALL_MAPS.join(" "));
    let align_args = ["--chunk", "2", "--iterations", "2"];
    let submit = Command::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm/submit.sh"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([s(&cap), s(&work), "2".into()])
        .env("SLURM_CONF", &conf)
        .env("TWOLAYER", env!("CARGO_BIN_EXE_twolayer"))
        .env("REGISTER_CONFIG", &reg_cfg)
        .env("TEMPLATE_FRAMES", "4")
        .env("TRAIN_CONFIG", "configs/tiny.toml")
        .env("TRAIN_ARGS", "--iterations 4 --quiet")
        .env("DATASET_ARGS", format!("{dataset_args} --quiet"))
        .env("ALIGN_ARGS", format!("{} --quiet", align_args.join(" ")))
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&submit.stdout).to_string();
    assert!(submit.status.success(), "submit.sh: {printed}{}", String::from_utf8_lossy(&submit.stderr));
    let jobs: Vec<(String, String)> = printed
        .lines()
        .map(|l| l.split_once(' ').map(|(a, b)| (a.to_string(), b.trim().to_string())).unwrap())
        .collect();
    let stages: Vec<&str> = jobs.iter().map(|(s, _)| s.as_str()).collect();
    assert_eq!(
        stages,
        [
            "templates",
            "register",
            "register-merge",
            "dataset",
            "train",
            "align",
            "align-merge",
            "dataset-aligned",
            "retrain"
        ]
    );
    // Wait for the queue to drain, then every job (every array task) must have completed.
    let ids: Vec<&str> = jobs.iter().map(|(_, id)| id.as_str()).collect();
    let slurm = |program: &str, args: &[&str]| -> String {
        let o = Command::new(program).args(args).env("SLURM_CONF", &conf).output().unwrap();
        assert!(o.status.success(), "{program} {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let logs = || {
        std::fs::read_dir(work.join("logs"))
            .map(|r| {
                r.map(|e| {
                    let p = e.unwrap().path();
                    format!("== {}\n{}", p.display(), std::fs::read_to_string(&p).unwrap_or_default())
                })
                .collect::<Vec<_>>()
                .join("\n")
            })
            .unwrap_or_default()
    };
    let start = Instant::now();
    while !slurm("squeue", &["-h", "-j", &ids.join(",")]).trim().is_empty() {
        assert!(start.elapsed() < Duration::from_secs(1800), "the jobs did not finish in 30 minutes\n{}", logs());
        std::thread::sleep(Duration::from_secs(2));
    }
    for (stage, id) in &jobs {
        let info = slurm("scontrol", &["show", "job", id]);
        let states: Vec<&str> = info.split_whitespace().filter_map(|w| w.strip_prefix("JobState=")).collect();
        let expected = if stage == "register" || stage == "align" { 2 } else { 1 };
        assert!(
            states.len() == expected && states.iter().all(|s| *s == "COMPLETED"),
            "{stage} (job {id}): {states:?}\n{}",
            logs()
        );
    }
    // The array tasks took their shards from Slurm's environment.
    let log = logs();
    assert!(log.contains("register: shard 2/2 from SLURM_ARRAY_TASK_ID=2"), "{log}");
    assert!(log.contains("align: shard 1/2 from SLURM_ARRAY_TASK_ID=1"), "{log}");

    // The merged registration is the unsplit one with the same templates and config.
    let whole = d.join("register-whole");
    let templates = work.join("templates");
    let register = |out: &Path| {
        let mut c = bin();
        c.args(["register", "--capture", &s(&cap), "--templates", &s(&templates), "--config", &s(&reg_cfg)]);
        c.args(["--out", &s(out), "--quiet"]);
        c
    };
    ok(&mut register(&whole));
    assert_same(&work.join("register.merged"), &whole);
    // The merged alignment is the unsplit alignment of the same run.
    let aligned = d.join("align-whole");
    ok(bin()
        .args(["align", "--run", &s(&work.join("run")), "--capture", &s(&cap), "--out", &s(&aligned), "--quiet"])
        .args(align_args));
    assert_same(&work.join("align.merged"), &aligned);
    // …and its align.json the unsplit one's but for the timings.
    let untimed = |dir: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("align.json")).unwrap()).unwrap();
        v.as_object_mut().unwrap().remove("seconds");
        v["chunks"].as_array_mut().unwrap().iter_mut().for_each(|c| {
            c.as_object_mut().unwrap().remove("seconds");
        });
        v
    };
    assert_eq!(untimed(&work.join("align.merged")), untimed(&aligned));
    assert!(work.join("run-aligned/metrics.csv").is_file());

    // A task rerun on its complete output is skipped; a merge missing a shard is refused.
    let o = register(&work.join("register/shard-1"))
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_TASK_MIN", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("complete output; skipped"), "{err}");
    let m = d.join("m");
    let o = bin().args(["merge", "--parts", &s(&work.join("register/shard-1")), "--out", &s(&m)]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(1) && err.contains("lack shard 2/2") && !m.exists(), "{err}");
}

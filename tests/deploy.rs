//! The recipes in `deploy/`: the Kubernetes manifests pass the API's schemas (strict), every
//! shell script passes shellcheck, and every `twolayer` command line they hold names flags the
//! binary has. The checkers (Python's kubernetes-validate at `TWOLAYER_PYTHON`, default
//! `python3`; shellcheck) are skipped when missing unless `TWOLAYER_REQUIRE_DEPLOY_TOOLS=1`
//! (`.ci/run` installs both). The Slurm recipes also run for real: tests/slurm.rs.

mod common;

use common::bin;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn files(dir: &str, ends: &[&str]) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(repo().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| ends.iter().any(|e| p.to_str().unwrap().ends_with(e)))
        .collect();
    v.sort();
    v
}

/// Runs `program args files`; `None` (skipped, said on stderr) when the program is missing.
fn check(program: &str, args: &[&str], files: &[PathBuf]) -> Option<std::process::Output> {
    let required = std::env::var("TWOLAYER_REQUIRE_DEPLOY_TOOLS").is_ok_and(|v| v == "1");
    match Command::new(program).args(args).args(files).current_dir(repo()).output() {
        Ok(o) => Some(o),
        Err(e) => {
            assert!(!required, "{program}: {e}, and TWOLAYER_REQUIRE_DEPLOY_TOOLS=1");
            eprintln!("skipped: {program}: {e}");
            None
        }
    }
}

#[test]
fn the_kubernetes_manifests_pass_the_api_schemas() {
    let manifests = files("deploy/k8s", &[".yaml"]);
    assert_eq!(manifests.len(), 10, "{manifests:?}");
    let python = std::env::var("TWOLAYER_PYTHON").unwrap_or_else(|_| "python3".into());
    let required = std::env::var("TWOLAYER_REQUIRE_DEPLOY_TOOLS").is_ok_and(|v| v == "1");
    let found = Command::new(&python).args(["-c", "import kubernetes_validate"]).output();
    if !found.is_ok_and(|o| o.status.success()) {
        assert!(!required, "{python} cannot import kubernetes_validate, and TWOLAYER_REQUIRE_DEPLOY_TOOLS=1");
        eprintln!("skipped: {python} cannot import kubernetes_validate (pip install kubernetes-validate)");
        return;
    }
    let o = check(&python, &["-m", "kubernetes_validate", "--strict"], &manifests).unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(out.matches(" passed for resource ").count(), manifests.len(), "{out}");
    // A manifest the schema refuses is reported (the check can fail).
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.yaml");
    let text = std::fs::read_to_string(&manifests[2]).unwrap().replace("completionMode: Indexed", "completionMode: 7");
    std::fs::write(&bad, text).unwrap();
    let o = check(&python, &["-m", "kubernetes_validate", "--strict"], &[bad]).unwrap();
    assert!(!o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn the_deploy_scripts_pass_shellcheck() {
    let mut scripts = files("deploy/slurm", &[".sh", ".sbatch"]);
    scripts.extend(files("deploy/k8s", &[".sh"]));
    assert!(scripts.len() >= 8, "{scripts:?}");
    if let Some(o) = check("shellcheck", &["--severity=style"], &scripts) {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    }
}

/// Each `twolayer SUBCOMMAND --flag …` of the recipes names a subcommand and flags that exist.
#[test]
fn the_recipes_name_flags_the_binary_has() {
    let mut texts = files("deploy/k8s", &[".yaml"]);
    texts.extend(files("deploy/slurm", &[".sbatch"]));
    let mut seen = 0;
    for path in texts {
        let text = std::fs::read_to_string(&path).unwrap();
        // A command spans its continuation lines (`\` at the end).
        let joined = text.replace("\\\n", " ");
        for line in joined.lines().filter(|l| !l.trim_start().starts_with('#')) {
            let Some((_, rest)) = line.split_once("twolayer ").or_else(|| line.split_once("\"$TWOLAYER\" ")) else {
                continue;
            };
            let mut words = rest.split_whitespace();
            let sub = words.next().unwrap();
            let o = bin().args([sub, "--help"]).output().unwrap();
            let help = String::from_utf8_lossy(&o.stdout);
            assert!(o.status.success(), "{}: `twolayer {sub}` is not a command", path.display());
            for flag in words.filter(|w| w.starts_with("--")) {
                assert!(
                    help.contains(&format!("{flag} "))
                        || help.contains(&format!("{flag}\n"))
                        || help.contains(&format!("{flag} <")),
                    "{}: `twolayer {sub}` has no {flag}",
                    path.display()
                );
                seen += 1;
            }
        }
    }
    assert!(seen > 30, "{seen} flags checked");
}

//! Checkpoints: `RUN/checkpoints/<iteration>/` holding the model and optimizer records
//! (burnpack), the training state and the config. A checkpoint is written into a hidden
//! temporary folder and renamed into place only when complete, so a run killed at any moment
//! leaves only complete checkpoints; the last `keep` are kept. Each carries `manifest.json`, the
//! sha256 of every file in it, written last: [`latest_intact`] resumes from the newest checkpoint
//! whose files match it, and says which damaged ones it passed over.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The checkpoint's file list with each file's sha256.
pub const MANIFEST: &str = "manifest.json";
/// Files every checkpoint has.
const REQUIRED: [&str; 3] = ["model.bpk", "state.json", "config.json"];

/// A checkpoint that could not be written, read or verified.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A checkpoint whose content is wrong (a damaged file, another config, records that failed to
    /// save).
    #[error("{}: {msg}", path.display())]
    Invalid {
        /// The checkpoint folder or file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// A checkpoint file or folder that could not be read, written or removed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The checkpoint folder or file.
        path: PathBuf,
        /// What the operating system said.
        error: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.to_path_buf(), error: source }
}

/// What, besides the records, a run needs to continue exactly.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    /// Iterations completed.
    pub iteration: usize,
    /// Seed of the data order and noise; the order at iteration i is a function of (seed, i).
    pub seed: u64,
    /// Samples per epoch (the data order's permutation length).
    pub epoch_len: usize,
    /// Losses of the last iterations (the explosion detector's window).
    pub recent_losses: Vec<f64>,
    /// sha256 of the resolved config JSON, so that a checkpoint of another config is refused.
    pub config_hash: String,
}

/// `RUN/checkpoints`, the folder holding a run's checkpoints.
pub fn checkpoints_dir(run: &Path) -> PathBuf {
    run.join("checkpoints")
}

fn name(iteration: usize) -> String {
    format!("{iteration:08}")
}

/// Complete checkpoints, oldest first.
pub fn list(run: &Path) -> Vec<(usize, PathBuf)> {
    let dir = checkpoints_dir(run);
    let mut out: Vec<(usize, PathBuf)> = std::fs::read_dir(&dir)
        .map(|rd| {
            rd.flatten()
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    let it = n.parse::<usize>().ok()?;
                    e.path().join("state.json").is_file().then(|| (it, e.path()))
                })
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

/// The newest complete checkpoint (iteration, folder), unverified; `None` without one.
pub fn latest(run: &Path) -> Option<(usize, PathBuf)> {
    list(run).pop()
}

/// Writes a checkpoint atomically: `write_records(tmp_dir)` saves the model and optimizer into a
/// temporary folder; then the state and config are added, and the folder is renamed into place.
pub fn save(
    run: &Path,
    state: &TrainState,
    config_json: &str,
    keep: usize,
    write_records: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<PathBuf, CheckpointError> {
    let dir = checkpoints_dir(run);
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let tmp = dir.join(format!(".tmp-{}-{}", name(state.iteration), std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    write_records(&tmp).map_err(|msg| CheckpointError::Invalid { path: tmp.clone(), msg })?;
    let state_json = serde_json::to_string_pretty(state).expect("state serialises");
    std::fs::write(tmp.join("state.json"), state_json).map_err(io(&tmp))?;
    std::fs::write(tmp.join("config.json"), config_json).map_err(io(&tmp))?;
    let mut manifest = BTreeMap::new();
    for e in std::fs::read_dir(&tmp).map_err(io(&tmp))?.flatten() {
        let sha = data::hash::sha256_file(&e.path())
            .map_err(|err| CheckpointError::Invalid { path: e.path(), msg: err.to_string() })?;
        manifest.insert(e.file_name().to_string_lossy().into_owned(), sha);
    }
    let manifest_json = serde_json::to_string_pretty(&manifest).expect("manifest serialises");
    std::fs::write(tmp.join(MANIFEST), manifest_json).map_err(io(&tmp))?;
    // Flush the files before the rename makes the checkpoint visible.
    for e in std::fs::read_dir(&tmp).map_err(io(&tmp))?.flatten() {
        if let Ok(f) = std::fs::File::open(e.path()) {
            let _ = f.sync_all();
        }
    }
    let final_dir = dir.join(name(state.iteration));
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).map_err(io(&final_dir))?;
    }
    std::fs::rename(&tmp, &final_dir).map_err(io(&final_dir))?;
    let all = list(run);
    for (_, old) in all.iter().take(all.len().saturating_sub(keep)) {
        let _ = std::fs::remove_dir_all(old);
    }
    Ok(final_dir)
}

/// Removes half-written temporary folders left by a killed run.
pub fn clean_partial(run: &Path) {
    if let Ok(rd) = std::fs::read_dir(checkpoints_dir(run)) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(".tmp-") {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

/// Checks a checkpoint's files against its manifest: each required file listed, each listed
/// file present with its sha256. A checkpoint without a manifest (written before they existed)
/// passes with a warning.
pub fn verify(dir: &Path) -> Result<(), CheckpointError> {
    let bad = |msg: String| CheckpointError::Invalid { path: dir.to_path_buf(), msg };
    let p = dir.join(MANIFEST);
    if !p.exists() {
        // Written before checkpoints carried manifests: usable, but nothing to check it against.
        eprintln!("warning: {}: no {MANIFEST} (an older checkpoint), its files are not verified", dir.display());
        return Ok(());
    }
    let text = std::fs::read_to_string(&p).map_err(|e| bad(format!("unreadable {MANIFEST} ({e})")))?;
    let manifest: BTreeMap<String, String> =
        serde_json::from_str(&text).map_err(|e| bad(format!("corrupt {MANIFEST}: {e}")))?;
    if let Some(missing) = REQUIRED.iter().find(|f| !manifest.contains_key(**f)) {
        return Err(bad(format!("{MANIFEST} does not list {missing}")));
    }
    for (file, sha) in &manifest {
        let path = dir.join(file);
        let got = data::hash::sha256_file(&path).map_err(|e| bad(format!("{file}: {e}")))?;
        if &got != sha {
            return Err(bad(format!("{file} is damaged (its sha256 is not the manifest's)")));
        }
    }
    Ok(())
}

/// Adds a file written into a finished checkpoint (`dir/name`) to its manifest, rewritten
/// atomically; a checkpoint without a manifest is left without one.
pub fn add_to_manifest(dir: &Path, name: &str) -> Result<(), CheckpointError> {
    let bad = |msg: String| CheckpointError::Invalid { path: dir.to_path_buf(), msg };
    let p = dir.join(MANIFEST);
    if !p.exists() {
        return Ok(());
    }
    let text = std::fs::read_to_string(&p).map_err(|e| bad(format!("unreadable {MANIFEST} ({e})")))?;
    let mut manifest: BTreeMap<String, String> =
        serde_json::from_str(&text).map_err(|e| bad(format!("corrupt {MANIFEST}: {e}")))?;
    let sha = data::hash::sha256_file(&dir.join(name)).map_err(|e| bad(format!("{name}: {e}")))?;
    manifest.insert(name.to_string(), sha);
    let json = serde_json::to_string_pretty(&manifest).expect("manifest serialises");
    geometry::io::write_atomic(&p, json.as_bytes()).map_err(|e| bad(e.to_string()))
}

/// The newest checkpoint that is intact ([`verify`]) and of this config, with its state; the
/// damaged ones newer than it are named on stderr. `None` when the run has no checkpoint; an
/// error when every checkpoint is damaged, or the newest intact one is of another config.
pub fn latest_intact(run: &Path, config_hash: &str) -> Result<Option<(usize, PathBuf, TrainState)>, CheckpointError> {
    let all = list(run);
    if all.is_empty() {
        return Ok(None);
    }
    let mut damaged = Vec::new();
    for (it, dir) in all.iter().rev() {
        match verify(dir) {
            Ok(()) => {
                let state = read_state(dir, config_hash)?;
                if !damaged.is_empty() {
                    eprintln!("warning: resuming from {}, the newest intact checkpoint", dir.display());
                }
                return Ok(Some((*it, dir.clone(), state)));
            }
            Err(e) => {
                eprintln!("warning: passing over a damaged checkpoint: {e}");
                damaged.push(e.to_string());
            }
        }
    }
    Err(CheckpointError::Invalid {
        path: checkpoints_dir(run),
        msg: format!("every checkpoint is damaged, nothing to resume from ({})", damaged.join("; ")),
    })
}

/// The leaves where two configs (JSON) differ, as `key: A in the checkpoint, B now` (at most
/// `max`, in key order), so a refused resume names what changed.
pub fn config_differences(checkpoint: &str, now: &str, max: usize) -> Vec<String> {
    fn walk(a: &serde_json::Value, b: &serde_json::Value, key: &str, out: &mut Vec<String>) {
        use serde_json::Value::Object;
        match (a, b) {
            (Object(x), Object(y)) => {
                let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
                keys.sort();
                keys.dedup();
                for k in keys {
                    let sub = if key.is_empty() { k.clone() } else { format!("{key}.{k}") };
                    let none = serde_json::Value::Null;
                    walk(x.get(k).unwrap_or(&none), y.get(k).unwrap_or(&none), &sub, out);
                }
            }
            _ if a != b => out.push(format!("{key}: {a} in the checkpoint, {b} now")),
            _ => {}
        }
    }
    let parse = |t: &str| serde_json::from_str::<serde_json::Value>(t).unwrap_or(serde_json::Value::Null);
    let mut out = Vec::new();
    walk(&parse(checkpoint), &parse(now), "", &mut out);
    out.truncate(max);
    out
}

/// Reads a checkpoint's state, refusing one written under another config.
pub fn read_state(dir: &Path, config_hash: &str) -> Result<TrainState, CheckpointError> {
    let p = dir.join("state.json");
    let text = std::fs::read_to_string(&p).map_err(io(&p))?;
    let state: TrainState = serde_json::from_str(&text)
        .map_err(|e| CheckpointError::Invalid { path: p.clone(), msg: format!("corrupt checkpoint state: {e}") })?;
    if state.config_hash != config_hash {
        return Err(CheckpointError::Invalid {
            path: dir.to_path_buf(),
            msg: "this checkpoint was written with another config (config hash differs); start a new run or use that config".into(),
        });
    }
    Ok(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_differences_name_each_changed_leaf_with_both_values() {
        let a = r#"{"model": {"body": {"texture_size": 256, "channels": [8, 4]}, "seed": 1}, "train": {"lr": 0.001}}"#;
        let b = r#"{"model": {"body": {"texture_size": 128, "channels": [8, 4]}, "seed": 1}, "train": {"lr": 0.001, "new": 2}}"#;
        assert_eq!(
            config_differences(a, b, 4),
            ["model.body.texture_size: 256 in the checkpoint, 128 now", "train.new: null in the checkpoint, 2 now"]
        );
        assert_eq!(config_differences(a, b, 1).len(), 1);
        assert!(config_differences(a, a, 4).is_empty());
    }

    fn state(i: usize) -> TrainState {
        TrainState { iteration: i, seed: 1, epoch_len: 10, recent_losses: vec![1.0], config_hash: "h".into() }
    }

    #[test]
    fn checkpoints_are_atomic_and_pruned() {
        let run = tempfile::tempdir().unwrap();
        for i in [10, 20, 30, 40] {
            save(run.path(), &state(i), "{}", 2, |d| {
                std::fs::write(d.join("model.bpk"), b"x").map_err(|e| e.to_string())
            })
            .unwrap();
        }
        let l = list(run.path());
        assert_eq!(l.iter().map(|x| x.0).collect::<Vec<_>>(), vec![30, 40]);
        // A failing writer leaves no visible checkpoint.
        assert!(save(run.path(), &state(50), "{}", 2, |_| Err("disk full".into())).is_err());
        assert_eq!(latest(run.path()).unwrap().0, 40);
        clean_partial(run.path());
        assert_eq!(std::fs::read_dir(checkpoints_dir(run.path())).unwrap().count(), 2);
        let e = read_state(&l[1].1, "other").unwrap_err().to_string();
        assert!(e.contains("another config"), "{e}");
        std::fs::write(l[1].1.join("state.json"), "{").unwrap();
        assert!(read_state(&l[1].1, "h").unwrap_err().to_string().contains("corrupt"));
    }

    #[test]
    fn a_damaged_checkpoint_is_passed_over_for_the_newest_intact_one() {
        let run = tempfile::tempdir().unwrap();
        for i in [10, 20, 30] {
            save(run.path(), &state(i), "{\"a\": 1}", 3, |d| {
                std::fs::write(d.join("model.bpk"), vec![i as u8; 4096]).map_err(|e| e.to_string())
            })
            .unwrap();
        }
        let l = list(run.path());
        for (_, d) in &l {
            verify(d).unwrap();
        }
        assert_eq!(latest_intact(run.path(), "h").unwrap().unwrap().0, 30);
        // One flipped bit in the newest model: resume from 20.
        let model = l[2].1.join("model.bpk");
        let mut bytes = std::fs::read(&model).unwrap();
        bytes[1234] ^= 0x10;
        std::fs::write(&model, bytes).unwrap();
        let e = verify(&l[2].1).unwrap_err().to_string();
        assert!(e.contains("00000030") && e.contains("model.bpk is damaged"), "{e}");
        assert_eq!(latest_intact(run.path(), "h").unwrap().unwrap().0, 20);
        // An emptied config, a truncated state: each damages its checkpoint.
        std::fs::write(l[1].1.join("config.json"), "").unwrap();
        assert!(verify(&l[1].1).unwrap_err().to_string().contains("config.json is damaged"));
        let st = l[0].1.join("state.json");
        let text = std::fs::read_to_string(&st).unwrap();
        std::fs::write(&st, &text[..text.len() / 2]).unwrap();
        let e = latest_intact(run.path(), "h").unwrap_err().to_string();
        assert!(e.contains("every checkpoint is damaged") && e.contains("state.json is damaged"), "{e}");
        // An older checkpoint without a manifest is used unverified; a corrupt manifest is damage.
        std::fs::remove_file(l[2].1.join(MANIFEST)).unwrap();
        verify(&l[2].1).unwrap();
        std::fs::write(l[1].1.join(MANIFEST), "{").unwrap();
        assert!(verify(&l[1].1).unwrap_err().to_string().contains("corrupt manifest.json"));
        // A run without checkpoints has nothing to resume, and that is no error.
        assert!(latest_intact(tempfile::tempdir().unwrap().path(), "h").unwrap().is_none());
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(32))]

            /// A checkpoint reads back as written: the state (every loss to the bit, so that a
            /// resumed run's explosion detector sees the same window), the records byte for byte,
            /// and a manifest that verifies.
            #[test]
            fn a_checkpoint_reads_back_as_written(
                iteration in 0usize..1_000_000, seed in any::<u64>(), epoch_len in 1usize..100_000,
                losses in prop::collection::vec(any::<f64>().prop_filter("finite", |x| x.is_finite()), 0..60),
                hash in "[0-9a-f]{64}", record in prop::collection::vec(any::<u8>(), 0..5000),
            ) {
                let run = tempfile::tempdir().unwrap();
                let state = TrainState { iteration, seed, epoch_len, recent_losses: losses, config_hash: hash.clone() };
                let dir = save(run.path(), &state, "{\"k\": 1}", 3, |d| {
                    std::fs::write(d.join("model.bpk"), &record).map_err(|e| e.to_string())
                })
                .unwrap();
                verify(&dir).unwrap();
                let back = read_state(&dir, &hash).unwrap();
                prop_assert_eq!(back.recent_losses.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    state.recent_losses.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
                prop_assert_eq!(back, state);
                prop_assert_eq!(std::fs::read(dir.join("model.bpk")).unwrap(), record);
                let (it, latest_dir, _) = latest_intact(run.path(), &hash).unwrap().unwrap();
                prop_assert_eq!((it, latest_dir), (iteration, dir));
            }
        }
    }
}

//! Shards of a job split over processes or machines: `--shard I/N` (1-based), or the array index
//! a scheduler gives each task. The parts of a job (chunks, frames, …) go to shards as contiguous
//! blocks, [`Shard::block`]: shard `i` of `n` over `p` parts takes `p·(i−1)/n .. p·i/n`, so every
//! part is in exactly one shard and the assignment depends on `(i, n, p)` alone.
//!
//! Without `--shard`, [`from_env`] reads the scheduler's environment:
//! - Slurm job arrays: `SLURM_ARRAY_TASK_ID` − `SLURM_ARRAY_TASK_MIN` (0 if unset) + 1 of
//!   `SLURM_ARRAY_TASK_COUNT`;
//! - Kubernetes Indexed Jobs: `JOB_COMPLETION_INDEX` + 1 of `TWOLAYER_SHARDS` (the Job's
//!   `completions`, which Kubernetes does not put in the environment: the manifest sets it);
//! - AWS Batch array jobs: `AWS_BATCH_JOB_ARRAY_INDEX` + 1 of `TWOLAYER_SHARDS` (the array size).
//!
//! A shard's output folder records the task it completed ([`TASK`], written by [`record`] once
//! the folder is complete): a task rerun on it ([`completed`]) is skipped, a task killed half-way
//! left only `OUT.partial` (`crate::staging`) and starts again, and two tasks given the same
//! folder are refused by its lock (`crate::lock`).

use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::Path;

/// The file in a shard's output folder naming the task it completed.
pub const TASK: &str = "shard.json";

/// Records `task` (what the shard was asked: command, shard, inputs, settings) in its complete
/// output folder `dir` (or in the staged folder about to be renamed into place).
pub fn record(dir: &Path, task: &serde_json::Value) -> crate::error::Result<()> {
    crate::capture::write_json(&dir.join(TASK), task)
}

/// Whether `out` is a complete output of `command` (stamped: the folder was renamed into place
/// whole) for the very same `task`.
pub fn completed(out: &Path, command: &str, task: &serde_json::Value) -> bool {
    let recorded = std::fs::read_to_string(out.join(TASK)).ok().and_then(|t| serde_json::from_str(&t).ok());
    crate::staging::stamp_of(out).as_deref() == Some(command) && recorded.as_ref() == Some(task)
}

/// Shard `index` (1-based) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("--shard {s}: expected I/N with 1 ≤ I ≤ N (shard I of N)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) =
            (i.trim().parse::<usize>().map_err(|_| bad())?, n.trim().parse::<usize>().map_err(|_| bad())?);
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// This shard's contiguous block of `parts` parts (empty when there are fewer parts than
    /// shards and this one gets none).
    pub fn block(&self, parts: usize) -> Range<usize> {
        parts * (self.index - 1) / self.count..parts * self.index / self.count
    }
}

/// The shard a scheduler's environment names (`var` looks a variable up), with a sentence saying
/// where it came from; `None` outside any array job. A malformed or out-of-range value is an
/// error naming the variable.
pub fn from_env(var: &dyn Fn(&str) -> Option<String>) -> Result<Option<(Shard, String)>, String> {
    let number = |name: &str| -> Result<Option<usize>, String> {
        var(name)
            .map(|v| v.trim().parse::<usize>().map_err(|_| format!("{name}={v}: not a non-negative integer")))
            .transpose()
    };
    let shard = |zero_based: usize, count: usize, why: String| -> Result<Option<(Shard, String)>, String> {
        if count == 0 || zero_based >= count {
            return Err(format!("{why}: index {zero_based} (from 0) is outside {count} shards"));
        }
        let s = Shard { index: zero_based + 1, count };
        Ok(Some((s, format!("shard {s} from {why}"))))
    };
    if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
        let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let count =
            number("SLURM_ARRAY_TASK_COUNT")?.ok_or("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not")?;
        if id < min {
            return Err(format!("SLURM_ARRAY_TASK_ID={id} is below SLURM_ARRAY_TASK_MIN={min}"));
        }
        let why = format!("SLURM_ARRAY_TASK_ID={id} (SLURM_ARRAY_TASK_MIN={min}, SLURM_ARRAY_TASK_COUNT={count})");
        return shard(id - min, count, why);
    }
    for name in ["JOB_COMPLETION_INDEX", "AWS_BATCH_JOB_ARRAY_INDEX"] {
        if let Some(i) = number(name)? {
            let count = number("TWOLAYER_SHARDS")?
                .ok_or_else(|| format!("{name}={i} is set but TWOLAYER_SHARDS (the number of tasks) is not"))?;
            return shard(i, count, format!("{name}={i} (TWOLAYER_SHARDS={count})"));
        }
    }
    Ok(None)
}

/// `--shard` when given, else the scheduler's (see [`from_env`] on the process environment),
/// with the sentence saying which and why.
pub fn resolve(flag: Option<Shard>) -> Result<Option<(Shard, String)>, String> {
    match flag {
        Some(s) => Ok(Some((s, format!("shard {s} from --shard")))),
        None => from_env(&|name| std::env::var(name).ok()),
    }
}

/// The keys of a task record that differ from shard to shard of one task.
const PER_SHARD: [&str; 2] = ["shard", "frames"];

/// Checks that the output folders `parts` are the shards of one task, each shard of its count
/// once: their records ([`TASK`]) equal but for the shard and what follows from it. Parts without
/// a record (split by hand, `register --frames`) are not checked, but may not be mixed with
/// shards. The error names the folder, the differing setting or the missing shard.
pub fn check_shards(parts: &[std::path::PathBuf]) -> crate::error::Result<()> {
    use crate::error::DataError;
    let mut tasks = Vec::new();
    for p in parts {
        let path = p.join(TASK);
        let task: Option<serde_json::Map<String, serde_json::Value>> = match std::fs::read_to_string(&path) {
            Ok(text) => Some(serde_json::from_str(&text).map_err(|e| DataError::invalid(&path, e.to_string()))?),
            Err(_) => None,
        };
        tasks.push(task);
    }
    let Some(first) = tasks.iter().position(Option::is_some) else { return Ok(()) };
    if let Some(k) = tasks.iter().position(Option::is_none) {
        return Err(DataError::invalid(
            &parts[k],
            format!(
                "is not a shard of a task (no {TASK}), but {} is: merge the shards of one task",
                parts[first].display()
            ),
        ));
    }
    let shard_of = |k: usize| -> crate::error::Result<Shard> {
        let t = tasks[k].as_ref().expect("checked");
        t.get("shard")
            .and_then(|v| v.as_str())
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| DataError::invalid(&parts[k].join(TASK), "no shard I/N recorded"))
    };
    let common = |k: usize| {
        let mut t = tasks[k].clone().expect("checked");
        PER_SHARD.iter().for_each(|key| {
            t.remove(*key);
        });
        t
    };
    let (reference, count) = (common(first), shard_of(first)?.count);
    let mut seen: Vec<Option<usize>> = vec![None; count];
    for k in 0..parts.len() {
        let s = shard_of(k)?;
        let t = common(k);
        if t != reference {
            let key = reference.keys().chain(t.keys()).find(|key| reference.get(*key) != t.get(*key)).cloned();
            return Err(DataError::invalid(
                &parts[k],
                format!(
                    "is a shard of another task than {} (its {} differs)",
                    parts[first].display(),
                    key.unwrap_or_default()
                ),
            ));
        }
        if s.count != count {
            return Err(DataError::invalid(
                &parts[k],
                format!("is shard {s}, {} is of {count} shards", parts[first].display()),
            ));
        }
        if let Some(other) = seen[s.index - 1].replace(k) {
            return Err(DataError::invalid(&parts[k], format!("is shard {s}, and so is {}", parts[other].display())));
        }
    }
    let missing: Vec<String> =
        (0..count).filter(|&i| seen[i].is_none()).map(|i| Shard { index: i + 1, count }.to_string()).collect();
    if !missing.is_empty() {
        return Err(DataError::invalid(
            &parts[first],
            format!("the shards given lack shard {} (of this task's {count})", missing.join(", ")),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |name| map.get(name).cloned()
    }

    #[test]
    fn shards_come_from_the_flag_or_the_schedulers_environment() {
        assert_eq!("2/3".parse::<Shard>().unwrap(), Shard { index: 2, count: 3 });
        for bad in ["3/2", "0/0", "0/3", "2", "a/b", "1/-1"] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains(&format!("--shard {bad}")), "{e}");
        }
        assert_eq!(from_env(&env(&[])).unwrap(), None);
        // Slurm numbers tasks from SLURM_ARRAY_TASK_MIN (`--array=1-4`: 1…4).
        let (s, why) = from_env(&env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]))
        .unwrap()
        .unwrap();
        assert_eq!(s, Shard { index: 3, count: 4 });
        assert!(why.contains("SLURM_ARRAY_TASK_ID=3"), "{why}");
        let (s, _) = from_env(&env(&[("SLURM_ARRAY_TASK_ID", "0"), ("SLURM_ARRAY_TASK_COUNT", "2")])).unwrap().unwrap();
        assert_eq!(s, Shard { index: 1, count: 2 });
        let (s, why) = from_env(&env(&[("JOB_COMPLETION_INDEX", "1"), ("TWOLAYER_SHARDS", "2")])).unwrap().unwrap();
        assert_eq!((s, why.contains("JOB_COMPLETION_INDEX=1")), (Shard { index: 2, count: 2 }, true));
        let (s, _) = from_env(&env(&[("AWS_BATCH_JOB_ARRAY_INDEX", "0"), ("TWOLAYER_SHARDS", "5")])).unwrap().unwrap();
        assert_eq!(s, Shard { index: 1, count: 5 });
        // Out of range, malformed, or without its count: an error naming the variable.
        for (pairs, needle) in [
            (vec![("SLURM_ARRAY_TASK_ID", "4"), ("SLURM_ARRAY_TASK_COUNT", "4")], "outside 4 shards"),
            (vec![("SLURM_ARRAY_TASK_ID", "x"), ("SLURM_ARRAY_TASK_COUNT", "4")], "SLURM_ARRAY_TASK_ID=x"),
            (vec![("SLURM_ARRAY_TASK_ID", "1")], "SLURM_ARRAY_TASK_COUNT is not"),
            (
                vec![("SLURM_ARRAY_TASK_ID", "0"), ("SLURM_ARRAY_TASK_MIN", "1"), ("SLURM_ARRAY_TASK_COUNT", "2")],
                "below SLURM_ARRAY_TASK_MIN=1",
            ),
            (vec![("JOB_COMPLETION_INDEX", "2")], "TWOLAYER_SHARDS"),
            (vec![("JOB_COMPLETION_INDEX", "2"), ("TWOLAYER_SHARDS", "2")], "outside 2 shards"),
            (vec![("AWS_BATCH_JOB_ARRAY_INDEX", "0"), ("TWOLAYER_SHARDS", "0")], "outside 0 shards"),
        ] {
            let e = from_env(&env(&pairs)).unwrap_err();
            assert!(e.contains(needle), "{pairs:?}: {e}");
        }
    }

    #[test]
    fn blocks_cover_every_part_once_in_order() {
        for parts in 0..12 {
            for count in 1..6 {
                let blocks: Vec<Range<usize>> = (1..=count).map(|index| Shard { index, count }.block(parts)).collect();
                let all: Vec<usize> = blocks.iter().flat_map(|b| b.clone()).collect();
                assert_eq!(all, (0..parts).collect::<Vec<_>>(), "{parts} parts over {count} shards");
                // Sizes differ by one at most.
                let sizes: Vec<usize> = blocks.iter().map(|b| b.len()).collect();
                assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1, "{sizes:?}");
            }
        }
    }

    #[test]
    fn a_shard_is_complete_when_its_folder_was_committed_for_the_same_task() {
        use crate::staging::{OutputPath, write_folder};
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("s2");
        let task = serde_json::json!({"command": "register", "shard": "2/4", "frames": [3, 4]});
        assert!(!completed(&out, "register", &task));
        // Killed before the commit: only OUT.partial, not complete.
        let err = write_folder(&OutputPath::new(&out, false), "register", &[], |d| -> crate::error::Result<()> {
            record(d, &task)?;
            Err(crate::error::DataError::invalid(d, "killed"))
        });
        assert!(err.is_err() && !completed(&out, "register", &task));
        write_folder(&OutputPath::new(&out, false), "register", &[], |d| record(d, &task)).unwrap();
        assert!(completed(&out, "register", &task));
        // Another task, or another command's folder: not this task's output.
        assert!(!completed(&out, "register", &serde_json::json!({"command": "register", "shard": "3/4"})));
        assert!(!completed(&out, "align", &task));
        std::fs::remove_file(out.join(crate::staging::STAMP)).unwrap();
        assert!(!completed(&out, "register", &task));
    }

    #[test]
    fn merged_shards_are_one_task_each_shard_once() {
        let dir = tempfile::tempdir().unwrap();
        let part = |name: &str, task: Option<serde_json::Value>| {
            let p = dir.path().join(name);
            std::fs::create_dir_all(&p).unwrap();
            if let Some(t) = task {
                record(&p, &t).unwrap();
            }
            p
        };
        let task = |shard: &str, capture: &str| {
            Some(serde_json::json!({"command": "register", "shard": shard, "capture": capture, "frames": [shard]}))
        };
        let (a, b, c) = (part("a", task("1/3", "cap")), part("b", task("2/3", "cap")), part("c", task("3/3", "cap")));
        check_shards(&[c.clone(), a.clone(), b.clone()]).unwrap();
        let msg = |parts: &[std::path::PathBuf]| check_shards(parts).unwrap_err().to_string();
        assert!(msg(&[a.clone(), c.clone()]).contains("lack shard 2/3"), "{}", msg(&[a.clone(), c.clone()]));
        let b2 = part("b2", task("2/3", "cap"));
        let e = msg(&[a.clone(), b.clone(), b2.clone(), c.clone()]);
        assert!(e.contains("b2") && e.contains("is shard 2/3, and so is"), "{e}");
        let other = part("other", task("2/3", "another capture"));
        let e = msg(&[a.clone(), other, c.clone()]);
        assert!(e.contains("another task") && e.contains("its capture differs"), "{e}");
        let e = msg(&[a.clone(), part("four", task("2/4", "cap")), c.clone()]);
        assert!(e.contains("is shard 2/4") && e.contains("of 3 shards"), "{e}");
        let e = msg(&[a.clone(), part("hand", None)]);
        assert!(e.contains("hand") && e.contains("no shard.json"), "{e}");
        // Parts split by hand are not checked.
        check_shards(&[part("x", None), part("y", None)]).unwrap();
    }
}

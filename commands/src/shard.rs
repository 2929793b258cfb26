//! A sharded command's task (`--shard I/N`, or the array index of a scheduler's task;
//! `data::shard`): its shard said on stderr, skipped when its output folder already holds the
//! complete output of the same task, recorded in that folder (`shard.json`) once it is complete.
//! The record is written after the folder is renamed into place, so a task killed between the
//! two does its work again; a task killed before left only `OUT.partial` and starts afresh. Two
//! tasks given one output folder: the second is refused by its lock ([`lock`]).

use data::shard::Shard;
use serde_json::Value;
use std::path::Path;

/// The shard `flag` or the scheduler's environment names, said on stderr with where it came from.
pub fn resolve(command: &str, flag: Option<Shard>) -> anyhow::Result<Option<Shard>> {
    let shard = data::shard::resolve(flag).map_err(anyhow::Error::msg)?;
    if let Some((_, why)) = &shard {
        eprintln!("{command}: {why}");
    }
    Ok(shard.map(|(s, _)| s))
}

/// Whether `out` already holds the complete output of `task` (said on stderr when it does).
pub fn done(command: &str, out: &Path, task: &Value) -> bool {
    let done = data::shard::completed(out, command, task);
    if done {
        eprintln!("{command}: {} holds this shard's complete output; skipped (remove it to redo it)", out.display());
    }
    done
}

/// Records `task` in its completed output folder `out`.
pub fn finish(out: &Path, task: &Value) -> anyhow::Result<()> {
    Ok(data::shard::record(out, task)?)
}

/// The lock of the output folder `out` (`OUT.lock`, `data::lock`), held while a command writes
/// it: a second command given the same folder is refused, naming the holder.
pub fn lock(out: &Path) -> anyhow::Result<data::lock::FolderLock> {
    Ok(data::lock::FolderLock::acquire(&data::lock::beside(out), out)?)
}

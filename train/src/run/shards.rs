//! What the merges of sharded outputs share (`twolayer merge`, docs/scale.md): each shard's
//! record read from its folder, the set checked to be one task's, each shard once
//! (`data::shard::check_shards`), in shard order; the merged folder written whole.

use crate::run::error::TrainError;
use data::shard::Shard;
use data::staging::{OutputPath, Staged};
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// The record `file` (JSON) of every folder of `parts`, ordered by the shard `shard_of` finds in
/// it; an error names the folder of a record that is not a shard's, and an empty set.
pub(crate) fn read_shards<'a, T: DeserializeOwned>(
    parts: &'a [PathBuf],
    file: &str,
    shard_of: impl Fn(&T) -> Option<Shard>,
) -> Result<Vec<(&'a Path, T)>, TrainError> {
    data::shard::check_shards(parts)?;
    let mut shards = Vec::new();
    for p in parts {
        let path = p.join(file);
        let text = std::fs::read_to_string(&path).map_err(|e| TrainError::io(&path, e))?;
        let record: T = serde_json::from_str(&text).map_err(|e| TrainError::invalid(&path, e.to_string()))?;
        let shard =
            shard_of(&record).ok_or_else(|| TrainError::invalid(&path, "not the output of a shard (no shard)"))?;
        shards.push((shard.index, p.as_path(), record));
    }
    if shards.is_empty() {
        return Err(TrainError::invalid(Path::new("."), "nothing to merge: no folder given"));
    }
    shards.sort_by_key(|(i, _, _)| *i);
    Ok(shards.into_iter().map(|(_, p, r)| (p, r)).collect())
}

/// Writes the merged folder `out` of `parts` with `write`: stamped `merge`, replacing only an
/// earlier merge (`data::staging`), put in place when `write` succeeds.
pub(crate) fn write_merged<T>(
    parts: &[PathBuf],
    out: &OutputPath,
    write: impl FnOnce(&Path) -> Result<T, TrainError>,
) -> Result<T, TrainError> {
    let inputs: Vec<&Path> = parts.iter().map(PathBuf::as_path).collect();
    let staged = Staged::begin(out, "merge", &inputs)?;
    let value = write(staged.dir())?;
    staged.commit()?;
    Ok(value)
}

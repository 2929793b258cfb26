//! Output folders written whole or not at all, and never over a user's files.
//!
//! A command writes `OUT.partial` and renames it to `OUT` when complete, so a process killed at
//! any moment leaves no half-written `OUT` (the next run removes the stale `OUT.partial` and
//! starts again). Every folder a command writes carries a stamp, the file [`STAMP`] holding the
//! command's name. `OUT` is replaced only when it is missing, empty, or stamped by the same
//! command (its own earlier output); anything else is refused with one line saying how to go on
//! (`--force`, or another path). Never replaced, even with `--force`: the current folder or one
//! above it, the home folder, and a folder that is or holds one of the command's inputs.

use crate::error::{DataError, Result};
use std::path::{Path, PathBuf};

/// The file naming the command that wrote a folder (its content: the command's name).
pub const STAMP: &str = ".twolayer-output";

/// `OUT.<suffix>` beside `OUT`.
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".");
    name.push(suffix);
    path.with_file_name(name)
}

/// Where a command writes its output folder, and whether the user allowed replacing a folder
/// that is not the command's own (`--force`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutputPath {
    pub path: PathBuf,
    pub force: bool,
}

impl OutputPath {
    pub fn new(path: impl Into<PathBuf>, force: bool) -> Self {
        OutputPath { path: path.into(), force }
    }
}

impl From<&Path> for OutputPath {
    fn from(p: &Path) -> Self {
        OutputPath::new(p, false)
    }
}

impl From<&PathBuf> for OutputPath {
    fn from(p: &PathBuf) -> Self {
        OutputPath::new(p.clone(), false)
    }
}

/// `path` made absolute and resolved as far as it exists (the missing tail kept as written).
fn resolved(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_path_buf())
    };
    let mut tail = Vec::new();
    let mut head = abs.as_path();
    loop {
        if let Ok(c) = std::fs::canonicalize(head) {
            return tail.iter().rev().fold(c, |p: PathBuf, n| p.join(n));
        }
        match (head.parent(), head.file_name()) {
            (Some(parent), Some(name)) => {
                tail.push(name.to_os_string());
                head = parent;
            }
            _ => return abs,
        }
    }
}

/// The command whose stamp a folder carries, if any.
pub fn stamp_of(folder: &Path) -> Option<String> {
    std::fs::read_to_string(folder.join(STAMP)).ok().map(|s| s.trim().to_string())
}

/// Refuses `out` unless `command` may replace it (module doc); `inputs` are the folders and
/// files the command reads.
pub fn check_replaceable(out: &OutputPath, command: &str, inputs: &[&Path]) -> Result<()> {
    let p = &out.path;
    let here = resolved(p);
    let refuse = |why: String| Err(DataError::invalid(p, why));
    if let Ok(cwd) = std::env::current_dir().map(|d| resolved(&d))
        && cwd.starts_with(&here)
    {
        return refuse(format!(
            "is the current folder or holds it; {command} replaces its output folder whole: choose a new folder"
        ));
    }
    if std::env::var_os("HOME").is_some_and(|h| resolved(Path::new(&h)) == here) {
        return refuse(format!("is the home folder; {command} replaces its output folder whole: choose a new folder"));
    }
    for input in inputs {
        if resolved(input).starts_with(&here) {
            return refuse(format!("is or holds {command}'s input {}: choose another output folder", input.display()));
        }
    }
    let meta = match std::fs::symlink_metadata(p) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(DataError::io(p, e)),
    };
    if out.force {
        return Ok(());
    }
    let how = "pass --force to replace it, or choose another output folder";
    if !meta.is_dir() {
        return refuse(format!("exists and is not a folder; {how}"));
    }
    match stamp_of(p) {
        Some(s) if s == command => return Ok(()),
        Some(s) => return refuse(format!("holds the output of `twolayer {s}`, not of `{command}`; {how}")),
        None => {}
    }
    let mut entries = std::fs::read_dir(p).map_err(|e| DataError::io(p, e))?;
    if entries.next().is_some() {
        return refuse(format!("is not empty and is not an earlier output of `twolayer {command}`; {how}"));
    }
    Ok(())
}

/// Removes `dir` when it is ours to remove: missing, stamped by `command`, or holding nothing
/// but a stamp being written (a run killed as it began).
fn remove_own(dir: &Path, command: &str) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let mut names = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    // The stamp, or `write_atomic`'s temporary file of it (`..twolayer-output.<pid>.tmp`).
    let only_stamp = names.all(|e| e.is_ok_and(|e| e.file_name().to_string_lossy().contains(&STAMP[1..])));
    if !only_stamp && stamp_of(dir).as_deref() != Some(command) {
        return Err(DataError::invalid(
            dir,
            format!("is in the way of `{command}`'s staging and is not its own; move it away"),
        ));
    }
    std::fs::remove_dir_all(dir).map_err(|e| DataError::io(dir, e))
}

/// An output folder being written: `OUT.partial`, stamped, renamed to `OUT` by [`commit`](Staged::commit)
/// (`Staged::commit`); dropped without a commit, the partial folder is removed.
#[derive(Debug)]
pub struct Staged {
    out: OutputPath,
    command: String,
    tmp: PathBuf,
    committed: bool,
}

impl Staged {
    /// Checks `out` (module doc) and starts a fresh, stamped `OUT.partial`.
    pub fn begin(out: &OutputPath, command: &str, inputs: &[&Path]) -> Result<Staged> {
        check_replaceable(out, command, inputs)?;
        let tmp = sibling(&out.path, "partial");
        remove_own(&tmp, command)?;
        std::fs::create_dir_all(&tmp).map_err(|e| DataError::io(&tmp, e))?;
        let staged = Staged { out: out.clone(), command: command.to_string(), tmp, committed: false };
        geometry::io::write_atomic(&staged.tmp.join(STAMP), format!("{command}\n").as_bytes())?;
        Ok(staged)
    }

    /// The folder to write into.
    pub fn dir(&self) -> &Path {
        &self.tmp
    }

    /// Puts the complete folder in place of `OUT` (the older `OUT` moved aside, then removed).
    pub fn commit(mut self) -> Result<()> {
        let out = &self.out.path;
        // Checked again: another process may have put something there meanwhile.
        check_replaceable(&self.out, &self.command, &[])?;
        let old = sibling(out, "replaced");
        if std::fs::symlink_metadata(out).is_ok() {
            remove_own(&old, &self.command)?;
            std::fs::rename(out, &old).map_err(|e| DataError::io(out, e))?;
        }
        std::fs::rename(&self.tmp, out).map_err(|e| DataError::io(out, e))?;
        self.committed = true;
        if let Ok(m) = std::fs::symlink_metadata(&old) {
            let gone = if m.is_dir() { std::fs::remove_dir_all(&old) } else { std::fs::remove_file(&old) };
            gone.map_err(|e| DataError::io(&old, e))?;
        }
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Runs `write` on a fresh `OUT.partial` and renames it to `OUT` when it succeeds (replacing
/// `OUT` only as the module doc allows); on failure the partial folder is removed.
pub fn write_folder<T>(
    out: &OutputPath,
    command: &str,
    inputs: &[&Path],
    write: impl FnOnce(&Path) -> Result<T>,
) -> Result<T> {
    let staged = Staged::begin(out, command, inputs)?;
    let value = write(staged.dir())?;
    staged.commit()?;
    Ok(value)
}

/// For a command whose output is one file (`export --out A.glb`, `view --out A.html`): an
/// existing `path` is replaced only when `is_own` recognises it as this command's earlier
/// output, or with `--force`; never when it is a folder.
pub fn check_file_replaceable(path: &Path, command: &str, force: bool, is_own: impl Fn(&[u8]) -> bool) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(DataError::io(path, e)),
        Ok(m) if m.is_dir() => Err(DataError::invalid(path, "is a folder; name a file")),
        Ok(_) if force => Ok(()),
        Ok(_) => {
            let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
            if is_own(&bytes) {
                return Ok(());
            }
            Err(DataError::invalid(
                path,
                format!(
                    "exists and is not an earlier output of `twolayer {command}`; pass --force to replace it, or choose another path"
                ),
            ))
        }
    }
}

/// For a command that adds files to its folder instead of replacing it (`animate`, `pose`,
/// `demo`, …): the same check, then the folder created and stamped.
pub fn claim_folder(out: &OutputPath, command: &str, inputs: &[&Path]) -> Result<()> {
    check_replaceable(out, command, inputs)?;
    let p = &out.path;
    std::fs::create_dir_all(p).map_err(|e| DataError::io(p, e))?;
    if stamp_of(p).as_deref() != Some(command) {
        geometry::io::write_atomic(&p.join(STAMP), format!("{command}\n").as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn out(p: &Path) -> OutputPath {
        OutputPath::from(p)
    }

    #[test]
    fn a_folder_appears_only_when_complete_and_a_failure_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let o = dir.path().join("out.v1");
        assert_eq!(sibling(&o, "partial"), dir.path().join("out.v1.partial"));
        // A killed run's leftovers: stamped by the same command.
        std::fs::create_dir_all(sibling(&o, "partial")).unwrap();
        std::fs::write(sibling(&o, "partial").join(STAMP), "synth\n").unwrap();
        let n = write_folder(&out(&o), "synth", &[], |d| {
            assert!(!o.exists() && d.ends_with("out.v1.partial"));
            std::fs::write(d.join("a"), "1").unwrap();
            Ok(7)
        })
        .unwrap();
        assert_eq!(n, 7);
        assert_eq!(std::fs::read_to_string(o.join("a")).unwrap(), "1");
        assert_eq!(stamp_of(&o).as_deref(), Some("synth"));
        assert!(!sibling(&o, "partial").exists());
        let e = write_folder(&out(&o), "synth", &[], |d| -> Result<()> { Err(DataError::invalid(d, "disk full")) });
        assert!(e.unwrap_err().to_string().contains("disk full"));
        assert_eq!(std::fs::read_to_string(o.join("a")).unwrap(), "1", "the old output stays");
        assert!(!sibling(&o, "partial").exists());
        // A run killed while writing the stamp leaves only the stamp's temporary file.
        std::fs::create_dir_all(sibling(&o, "partial")).unwrap();
        std::fs::write(sibling(&o, "partial").join("..twolayer-output.123.tmp"), "").unwrap();
        write_folder(&out(&o), "synth", &[], |_| Ok(())).unwrap();
        std::fs::write(o.join("a"), "1").unwrap();
        // Its own earlier output is replaced, nothing of the old one is left.
        write_folder(&out(&o), "synth", &[], |d| {
            let _: () = std::fs::write(d.join("b"), "2").unwrap();
            Ok(())
        })
        .unwrap();
        assert!(!o.join("a").exists() && o.join("b").exists() && !sibling(&o, "replaced").exists());
    }

    #[test]
    fn a_users_folder_another_commands_output_a_file_and_inputs_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mine = dir.path().join("mywork");
        std::fs::create_dir_all(&mine).unwrap();
        std::fs::write(mine.join("thesis.tex"), "years of work").unwrap();
        let e = write_folder(&out(&mine), "synth", &[], |_| Ok(())).unwrap_err().to_string();
        assert!(e.contains("mywork") && e.contains("--force") && e.contains("not empty"), "{e}");
        assert_eq!(std::fs::read_to_string(mine.join("thesis.tex")).unwrap(), "years of work");
        assert!(!sibling(&mine, "partial").exists(), "refused before anything is written");
        // Another command's output.
        let cap = dir.path().join("capture");
        write_folder(&out(&cap), "synth", &[], |d| {
            let _: () = std::fs::write(d.join("capture.json"), "{}").unwrap();
            Ok(())
        })
        .unwrap();
        let e = check_replaceable(&out(&cap), "dataset", &[]).unwrap_err().to_string();
        assert!(e.contains("`twolayer synth`") && e.contains("--force"), "{e}");
        // A file where the folder would go.
        let file = dir.path().join("notes.txt");
        std::fs::write(&file, "x").unwrap();
        assert!(check_replaceable(&out(&file), "synth", &[]).unwrap_err().to_string().contains("not a folder"));
        // An empty folder is fine; --force replaces a user's folder.
        let empty = dir.path().join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        check_replaceable(&out(&empty), "synth", &[]).unwrap();
        write_folder(&OutputPath::new(&mine, true), "synth", &[], |d| {
            let _: () = std::fs::write(d.join("c"), "").unwrap();
            Ok(())
        })
        .unwrap();
        assert!(!mine.join("thesis.tex").exists() && mine.join("c").exists());
        // Never the input itself or a folder holding it, even with --force.
        for o in [cap.clone(), dir.path().to_path_buf()] {
            let e = check_replaceable(&OutputPath::new(&o, true), "dataset", &[&cap]).unwrap_err().to_string();
            assert!(e.contains("input") && e.contains("capture"), "{e}");
        }
        // A folder inside the input is allowed (e.g. RUN/renders).
        check_replaceable(&out(&cap.join("renders")), "render", &[&cap]).unwrap();
    }

    #[test]
    fn the_current_folder_and_its_parents_are_never_replaced() {
        let cwd = std::env::current_dir().unwrap();
        for p in [PathBuf::from("."), PathBuf::from(".."), cwd.clone(), PathBuf::from("/")] {
            let e = check_replaceable(&OutputPath::new(&p, true), "synth", &[]).unwrap_err().to_string();
            assert!(e.contains("current folder"), "{}: {e}", p.display());
        }
        // A new folder below it is fine.
        check_replaceable(&out(Path::new("no-such-folder/x")), "synth", &[]).unwrap();
    }

    #[test]
    fn claiming_stamps_a_new_folder_and_keeps_what_it_holds() {
        let dir = tempfile::tempdir().unwrap();
        let anim = dir.path().join("anim");
        claim_folder(&out(&anim), "animate", &[]).unwrap();
        std::fs::write(anim.join("frame_00000.png"), "p").unwrap();
        claim_folder(&out(&anim), "animate", &[]).unwrap();
        assert!(anim.join("frame_00000.png").exists());
        assert!(claim_folder(&out(&anim), "pose", &[]).is_err());
    }
}

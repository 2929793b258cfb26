//! One writer per folder: a lock file holding the writer's process id, created atomically
//! (`create_new`) and removed when the [`FolderLock`] is dropped. A lock whose process is gone
//! (a killed run) is stale and is taken over, with a message on stderr.

use crate::error::{DataError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Held while a command writes into a folder.
#[derive(Debug)]
pub struct FolderLock {
    path: PathBuf,
}

fn process_alive(pid: u32) -> bool {
    // Linux: a live process has /proc/<pid>; elsewhere, assume it is alive (refuse, never clobber).
    if Path::new("/proc/self").exists() { Path::new(&format!("/proc/{pid}")).exists() } else { true }
}

/// The lock beside a folder that is written elsewhere and renamed into place: `OUT.lock`.
pub fn beside(folder: &Path) -> PathBuf {
    crate::staging::sibling(folder, "lock")
}

impl FolderLock {
    /// Takes `lock` (a file path, e.g. `RUN/.lock`) for this process, or says who holds it.
    pub fn acquire(lock: &Path, what: &Path) -> Result<FolderLock> {
        if let Some(parent) = lock.parent() {
            std::fs::create_dir_all(parent).map_err(|e| DataError::io(parent, e))?;
        }
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(lock) {
                Ok(mut f) => {
                    write!(f, "{}", std::process::id()).map_err(|e| DataError::io(lock, e))?;
                    return Ok(FolderLock { path: lock.to_path_buf() });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let text = std::fs::read_to_string(lock).unwrap_or_default();
                    match text.trim().parse::<u32>() {
                        Ok(pid) if process_alive(pid) => {
                            return Err(DataError::invalid(
                                what,
                                format!(
                                    "in use by process {pid} (lock {}); wait for it to finish, or remove the lock if that process is not writing here",
                                    lock.display()
                                ),
                            ));
                        }
                        _ => {
                            eprintln!(
                                "warning: {}: taking over a stale lock (process {} is gone)",
                                what.display(),
                                if text.trim().is_empty() { "?" } else { text.trim() }
                            );
                            std::fs::remove_file(lock).map_err(|e| DataError::io(lock, e))?;
                        }
                    }
                }
                Err(e) => return Err(DataError::io(lock, e)),
            }
        }
        Err(DataError::invalid(what, format!("cannot take the lock {}", lock.display())))
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Only our own lock: never one another process took over.
        let ours = std::fs::read_to_string(&self.path).is_ok_and(|t| t.trim() == std::process::id().to_string());
        if ours {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_writer_and_a_stale_one_is_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let lock = dir.path().join("run/.lock");
        let what = dir.path().join("run");
        let held = FolderLock::acquire(&lock, &what).unwrap();
        assert_eq!(std::fs::read_to_string(&lock).unwrap(), std::process::id().to_string());
        let e = FolderLock::acquire(&lock, &what).unwrap_err().to_string();
        assert!(e.contains(&format!("in use by process {}", std::process::id())) && e.contains(".lock"), "{e}");
        drop(held);
        assert!(!lock.exists(), "the lock is removed when dropped");
        // A lock left by a process that no longer exists (pids are below 2^22 on Linux).
        std::fs::write(&lock, "4194304999").unwrap();
        let taken = FolderLock::acquire(&lock, &what).unwrap();
        assert_eq!(std::fs::read_to_string(&lock).unwrap(), std::process::id().to_string());
        drop(taken);
        assert_eq!(beside(Path::new("/x/out.v2")), Path::new("/x/out.v2.lock"));
        // An empty (half-written) lock is stale too.
        std::fs::write(&lock, "").unwrap();
        drop(FolderLock::acquire(&lock, &what).unwrap());
    }
}

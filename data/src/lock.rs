//! One writer per folder: an exclusive lock on a lock file (`std::fs::File::try_lock`), held by
//! the open file, so the kernel releases it when the process dies — a killed run leaves no lock
//! to take over. The file holds the writer's process id, for the message a second writer gets.
//! The file is removed when the [`FolderLock`] drops; a writer that locked a file just removed
//! (its path now another file, or none) lets go and tries again, so two writers never both hold.

use crate::error::{DataError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Held while a command writes into a folder.
#[derive(Debug)]
pub struct FolderLock {
    path: PathBuf,
    file: std::fs::File,
}

/// The lock beside a folder that is written elsewhere and renamed into place: `OUT.lock`.
pub fn beside(folder: &Path) -> PathBuf {
    crate::staging::sibling(folder, "lock")
}

/// Whether `file` (open) is still the file at `path`.
#[cfg(unix)]
fn still_at(file: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn still_at(_file: &std::fs::File, path: &Path) -> bool {
    path.exists()
}

impl FolderLock {
    /// Takes `lock` (a file path, e.g. `RUN/.lock`) for this process, or says who holds it.
    pub fn acquire(lock: &Path, what: &Path) -> Result<FolderLock> {
        if let Some(parent) = lock.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| DataError::io(parent, e))?;
        }
        for _ in 0..100 {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(lock)
                .map_err(|e| DataError::io(lock, e))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let holder = std::fs::read_to_string(lock).unwrap_or_default();
                    let holder = if holder.trim().is_empty() {
                        "another process".to_string()
                    } else {
                        format!("process {}", holder.trim())
                    };
                    return Err(DataError::invalid(
                        what,
                        format!("in use by {holder} (lock {}); wait for it to finish", lock.display()),
                    ));
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(DataError::io(lock, e)),
            }
            if !still_at(&file, lock) {
                continue; // the holder removed it as we opened it: lock the new one
            }
            let mut f = &file;
            f.set_len(0)
                .and_then(|_| write!(f, "{}", std::process::id()))
                .and_then(|_| f.flush())
                .map_err(|e| DataError::io(lock, e))?;
            return Ok(FolderLock { path: lock.to_path_buf(), file });
        }
        Err(DataError::invalid(what, format!("cannot take the lock {}", lock.display())))
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Removed while still held, so that nobody locks a file that is about to go.
        if still_at(&self.file, &self.path) {
            let _ = std::fs::remove_file(&self.path);
        }
        let _ = self.file.unlock();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_writer_and_a_dead_ones_lock_is_free() {
        let dir = tempfile::tempdir().unwrap();
        let lock = dir.path().join("run/.lock");
        let what = dir.path().join("run");
        let held = FolderLock::acquire(&lock, &what).unwrap();
        assert_eq!(std::fs::read_to_string(&lock).unwrap(), std::process::id().to_string());
        // A second open file description is refused while the first holds it (as another process is).
        let e = FolderLock::acquire(&lock, &what).unwrap_err().to_string();
        assert!(e.contains(&format!("in use by process {}", std::process::id())) && e.contains(".lock"), "{e}");
        drop(held);
        assert!(!lock.exists(), "the lock is removed when dropped");
        // A lock file left by a killed process holds no lock: it is simply taken.
        std::fs::write(&lock, "4194304999").unwrap();
        let taken = FolderLock::acquire(&lock, &what).unwrap();
        assert_eq!(std::fs::read_to_string(&lock).unwrap(), std::process::id().to_string());
        drop(taken);
        assert_eq!(beside(Path::new("/x/out.v2")), Path::new("/x/out.v2.lock"));
    }

    #[test]
    fn writers_racing_for_one_lock_never_hold_it_together() {
        let dir = tempfile::tempdir().unwrap();
        let lock = dir.path().join("x.lock");
        let inside = std::sync::atomic::AtomicUsize::new(0);
        let max = std::sync::atomic::AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for _ in 0..200 {
                        if let Ok(l) = FolderLock::acquire(&lock, dir.path()) {
                            let n = inside.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                            max.fetch_max(n, std::sync::atomic::Ordering::SeqCst);
                            std::thread::yield_now();
                            inside.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
                            drop(l);
                        }
                    }
                });
            }
        });
        assert_eq!(max.into_inner(), 1, "two holders at once");
    }
}

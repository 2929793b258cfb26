//! glibc's allocator settings for the process, set before any work.
//!
//! By default glibc maps every allocation above its (adaptive) threshold — at most 32 MiB —
//! with its own `mmap` and returns it to the kernel on `free`, so the training step's large
//! activations (a 256² texture branch at batch 4: 16–64 MiB each) come back as fresh zeroed
//! pages every step, one page fault per 4 KiB. These settings keep them in the heap and keep
//! the heap's free top instead of trimming it: the same peak memory, a few times fewer page
//! faults (BENCHMARKS.md, "the training step on CPU"). A variable the user set
//! (`MALLOC_MMAP_THRESHOLD_`, `MALLOC_TRIM_THRESHOLD_`, `MALLOC_TOP_PAD_`) wins over its value
//! here.

/// `(glibc's environment variable, mallopt parameter, value)`.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const SETTINGS: [(&str, libc::c_int, libc::c_int); 3] = [
    ("MALLOC_MMAP_THRESHOLD_", libc::M_MMAP_THRESHOLD, 1 << 30),
    ("MALLOC_TRIM_THRESHOLD_", libc::M_TRIM_THRESHOLD, libc::c_int::MAX),
    ("MALLOC_TOP_PAD_", libc::M_TOP_PAD, 256 << 20),
];

/// Applies [`SETTINGS`] (glibc only; elsewhere nothing).
pub fn tune() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    for (var, param, value) in SETTINGS {
        if std::env::var_os(var).is_none() {
            // SAFETY: mallopt only changes the allocator's parameters; called before any thread
            // is started.
            unsafe { libc::mallopt(param, value) };
        }
    }
}

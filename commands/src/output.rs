//! What the commands print and on which device they run, set once from the global options.
//!
//! People read prose on stdout. With `--json` a command prints its summary as one JSON object on
//! stdout instead (the library's summary type, serialised), and its prose goes to stderr with
//! the progress, so that a script reads stdout whole (`scripts/*.sh` do). `--device` (or
//! `TWOLAYER_DEVICE`) picks the compute device of every command.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};
use train::run::backend::Backend;

struct Globals {
    json: bool,
    backend: Backend,
}

static GLOBALS: OnceLock<Globals> = OnceLock::new();

fn globals() -> &'static Globals {
    GLOBALS.get_or_init(|| Globals { json: false, backend: Backend::Flex })
}

/// Sets the global options (once, from `main`).
pub fn set(json: bool, backend: Backend) {
    let _ = GLOBALS.set(Globals { json, backend });
}

/// Whether `--json` was given.
pub fn json() -> bool {
    globals().json
}

/// The backend `--device` names.
pub fn backend() -> Backend {
    globals().backend
}

/// The compute device of `--device`.
pub fn device() -> anyhow::Result<train::run::backend::Device> {
    backend().device().map_err(anyhow::Error::msg)
}

/// Set while a command runs others as its stages (`demo`): their summaries are not printed, the
/// command prints its own.
static STAGES: AtomicBool = AtomicBool::new(false);

/// Holds back (or lets through) the summaries of the commands run as stages.
pub fn hold_reports(hold: bool) {
    STAGES.store(hold, Ordering::Relaxed);
}

/// With `--json`, prints `summary` as one JSON object on stdout.
pub fn report(summary: &impl serde::Serialize) -> anyhow::Result<()> {
    if json() && !STAGES.load(Ordering::Relaxed) {
        println!("{}", serde_json::to_string(summary)?);
    }
    Ok(())
}

/// A line for people: stdout, or stderr under `--json`.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        if $crate::output::json() { eprintln!($($arg)*) } else { println!($($arg)*) }
    };
}

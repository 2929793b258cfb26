//! `readers`: every file reader of the project as one table ([`table`]: its name, the file its
//! input gets, real seed files, what reads it) and a mutation fuzzer that drives them
//! ([`campaign`], with the mutations of [`mutate`]). `twolayer fuzz` is its command line; the
//! coverage-guided targets under `fuzz/` (cargo-fuzz) cover the byte-level readers.
//!
//! A reader may refuse any input with an error; a panic, a case slower than the hang limit (a
//! watchdog thread catches one that never returns, saves its input and ends the process), or a
//! process whose peak memory passes the limit is a finding: the input is saved under the
//! findings folder; a process that dies instead (an allocation failure aborts) leaves its last
//! input in `<found>/.current/<reader>/`.

pub mod campaign;
pub mod mutate;
pub mod table;

pub use campaign::{Campaign, ReaderRun, run};
pub use table::{NAMES, Reader, readers};

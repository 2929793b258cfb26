//! Progress of long stages: an indicatif bar on a terminal; when stderr is not a terminal (a log
//! file, CI), a plain line at most every [`LOG_EVERY`] (and when a stage ends), e.g.
//! `register 37/150, 12.3 s, eta 37.6 s`; nothing with `--quiet`.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static QUIET: AtomicBool = AtomicBool::new(false);

/// How often a log line is written when stderr is not a terminal.
pub const LOG_EVERY: Duration = Duration::from_secs(10);

pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

enum Sink {
    Bar(indicatif::ProgressBar),
    /// (last line written, position, length, message)
    Log {
        last: Option<Instant>,
        pos: u64,
        len: u64,
        msg: String,
    },
    Quiet,
}

/// A progress display in the project's style.
pub struct Progress {
    what: String,
    start: Instant,
    sink: Mutex<Sink>,
}

impl Progress {
    pub fn new(total: u64, what: &str) -> Progress {
        let sink = if QUIET.load(Ordering::Relaxed) {
            Sink::Quiet
        } else if std::io::stderr().is_terminal() {
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{prefix:>10} [{bar:30}] {pos}/{len} {per_sec} eta {eta} {msg}",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            bar.set_prefix(what.to_string());
            Sink::Bar(bar)
        } else {
            Sink::Log { last: None, pos: 0, len: total, msg: String::new() }
        };
        Progress { what: what.to_string(), start: Instant::now(), sink: Mutex::new(sink) }
    }

    fn log_line(&self, pos: u64, len: u64, msg: &str) -> String {
        let t = self.start.elapsed().as_secs_f64();
        let eta = if pos > 0 && len > pos {
            format!(", eta {:.1} s", t / pos as f64 * (len - pos) as f64)
        } else {
            String::new()
        };
        let msg = if msg.is_empty() { String::new() } else { format!(" {msg}") };
        format!("{} {pos}/{len}, {t:.1} s{eta}{msg}", self.what)
    }

    fn update(&self, f: impl FnOnce(&mut u64, &mut u64, &mut String)) {
        let mut sink = self.sink.lock().expect("progress lock");
        if let Sink::Log { last, pos, len, msg } = &mut *sink {
            f(pos, len, msg);
            if last.is_none_or(|l| l.elapsed() >= LOG_EVERY) {
                *last = Some(Instant::now());
                eprintln!("{}", self.log_line(*pos, *len, msg));
            }
        }
    }

    pub fn set_length(&self, n: u64) {
        if let Sink::Bar(b) = &*self.sink.lock().expect("progress lock") {
            return b.set_length(n);
        }
        self.update(|_, len, _| *len = n);
    }

    pub fn set_position(&self, n: u64) {
        if let Sink::Bar(b) = &*self.sink.lock().expect("progress lock") {
            return b.set_position(n);
        }
        self.update(|pos, _, _| *pos = n);
    }

    pub fn set_message(&self, m: impl Into<String>) {
        let m = m.into();
        if let Sink::Bar(b) = &*self.sink.lock().expect("progress lock") {
            return b.set_message(m);
        }
        self.update(|_, _, msg| *msg = m);
    }

    /// Ends the stage: the bar stays drawn; a log gets its last line.
    pub fn finish(&self) {
        match &*self.sink.lock().expect("progress lock") {
            Sink::Bar(b) => b.finish(),
            Sink::Log { pos, len, msg, .. } => eprintln!("{}", self.log_line(*pos, *len, msg)),
            Sink::Quiet => {}
        }
    }

    /// Ends the stage: the bar is removed; a log gets its last line.
    pub fn finish_and_clear(&self) {
        match &*self.sink.lock().expect("progress lock") {
            Sink::Bar(b) => b.finish_and_clear(),
            Sink::Log { pos, len, msg, .. } => eprintln!("{}", self.log_line(*pos, *len, msg)),
            Sink::Quiet => {}
        }
    }
}

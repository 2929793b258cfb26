//! A fuzzing campaign over chosen readers of the [`table`](crate::table): per reader, cases of
//! mutated seeds for a time budget (or, replaying, every saved input once), each written to disk
//! and read; panics, slow cases, hangs and memory past the limit are findings, their inputs
//! saved under the findings folder.

use crate::mutate::mutate;
use crate::table::{Reader, read, readers};
use geometry::io::copy_dir;
use geometry::rng::Rng;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What a campaign fuzzes and its limits.
#[derive(Clone, Debug)]
pub struct Campaign {
    /// The readers, by name ([`crate::NAMES`]), in the order they are fuzzed.
    pub readers: Vec<String>,
    /// Seconds per reader.
    pub seconds: f64,
    /// Seed of the mutations.
    pub seed: u64,
    /// Where inputs that found a problem are saved (`<found>/<reader>/`).
    pub found: PathBuf,
    /// Run each saved input under `<replay>/<reader>/` once instead of fuzzing.
    pub replay: Option<PathBuf>,
    /// A case running longer is a finding; one that never returns ends the process there.
    pub hang_seconds: f64,
    /// Testing: every case hangs (never returns), to exercise the watchdog.
    pub inject_hang: bool,
    /// Peak memory (MB) beyond which an input counts as a finding.
    pub max_rss_mb: u64,
}

/// One reader's part of a campaign.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ReaderRun {
    pub reader: &'static str,
    /// Cases fuzzed (0 when replaying).
    pub cases: usize,
    /// Saved inputs replayed (0 when fuzzing).
    pub replayed: usize,
    pub seconds: f64,
    /// The slowest case's seconds.
    pub slowest_s: f64,
    /// The process's peak memory after the reader's cases.
    pub peak_rss_mb: u64,
    /// Inputs that panicked, ran slow or passed the memory limit.
    pub findings: usize,
}

fn peak_rss_mb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb / 1024)
}

static PANIC_AT: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());

/// The case being run: when it started, its reader and where its input is.
static RUNNING: std::sync::Mutex<Option<(Instant, &'static str, PathBuf)>> = std::sync::Mutex::new(None);

/// A thread that ends the process when a case runs past `hang` (a reader that never returns
/// cannot be timed after it returns): the input is saved under `found` as a finding, said, exit 1.
fn watchdog(found: PathBuf, hang: Duration, say: Arc<dyn Fn(&str) + Send + Sync>) {
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(Duration::from_millis(50));
            let running = RUNNING.lock().unwrap().clone();
            if let Some((start, reader, input)) = running.filter(|(s, _, _)| s.elapsed() > hang) {
                let saved = std::fs::read(&input).ok().and_then(|b| save(&found, reader, &b).ok());
                say(&format!(
                    "{reader}: hung: still running after {:.1} s (input saved to {})",
                    start.elapsed().as_secs_f64(),
                    saved.map_or("nowhere: unreadable".into(), |p| p.display().to_string())
                ));
                std::process::exit(1);
            }
        }
    });
}

/// Runs a reader on one input (`input`: the file that holds it, `path`: what the reader reads);
/// `Some(problem)` for a panic or a slow case (a case past `hang` that never returns ends the
/// process from [`watchdog`]).
fn case(r: &Reader, path: &Path, input: &Path, hang: Duration, inject_hang: bool) -> Option<String> {
    let t = Instant::now();
    *RUNNING.lock().unwrap() = Some((t, r.name, input.to_path_buf()));
    if inject_hang {
        loop {
            std::thread::park();
        }
    }
    let outcome = catch_unwind(AssertUnwindSafe(|| (r.run)(path)));
    *RUNNING.lock().unwrap() = None;
    let took = t.elapsed();
    match outcome {
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic".into());
            Some(format!("panicked at {}: {msg}", PANIC_AT.lock().unwrap()))
        }
        Ok(_) if took > hang => Some(format!("took {:.1} s", took.as_secs_f64())),
        Ok(_) => None,
    }
}

/// Saves a finding's input as `<found>/<reader>/<FNV-1a of the bytes>`.
fn save(found: &Path, reader: &str, input: &[u8]) -> anyhow::Result<PathBuf> {
    let dir = found.join(reader);
    std::fs::create_dir_all(&dir)?;
    let hash: u64 = input.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ b as u64).wrapping_mul(0x1000_0000_01b3));
    let p = dir.join(format!("{hash:016x}"));
    std::fs::write(&p, input)?;
    Ok(p)
}

/// Runs a campaign, its seeds and cases under `work`; every finding and each reader's summary
/// is said as one line. Installs a panic hook (panics are findings, reported once per case with
/// where they happened) and the hang watchdog for the rest of the process.
pub fn run(c: &Campaign, work: &Path, say: Arc<dyn Fn(&str) + Send + Sync>) -> anyhow::Result<Vec<ReaderRun>> {
    let all = readers(work)?;
    let chosen: Vec<&Reader> = c
        .readers
        .iter()
        .map(|n| {
            all.iter().find(|r| r.name == n).ok_or_else(|| {
                anyhow::anyhow!("no reader '{n}': one of {:?}", all.iter().map(|r| r.name).collect::<Vec<_>>())
            })
        })
        .collect::<anyhow::Result<_>>()?;
    std::panic::set_hook(Box::new(|info| {
        if let Some(l) = info.location() {
            *PANIC_AT.lock().unwrap() = format!("{}:{}", l.file(), l.line());
        }
    }));
    let hang = Duration::from_secs_f64(c.hang_seconds);
    watchdog(c.found.clone(), hang, say.clone());
    let mut rows = Vec::new();
    for r in chosen {
        // The case's file lies under `found`: after a crash that no unwinding catches (an
        // allocation failure aborts), the input that caused it is still there.
        let case_root = c.found.join(".current").join(r.name);
        let path = case_root.join(&r.file);
        if let Some(folder) = &r.folder {
            let _ = std::fs::remove_dir_all(&case_root);
            copy_dir(folder, &case_root)?;
        }
        std::fs::create_dir_all(path.parent().unwrap())?;
        let target = if r.folder.is_some() { case_root.clone() } else { path.clone() };
        let start = Instant::now();
        let mut row = ReaderRun {
            reader: r.name,
            cases: 0,
            replayed: 0,
            seconds: 0.0,
            slowest_s: 0.0,
            peak_rss_mb: 0,
            findings: 0,
        };
        if let Some(dir) = &c.replay {
            let inputs: Vec<PathBuf> = std::fs::read_dir(dir.join(r.name))
                .map(|rd| rd.flatten().map(|e| e.path()).collect())
                .unwrap_or_default();
            for input in &inputs {
                std::fs::write(&path, read(input)?)?;
                if let Some(problem) = case(r, &target, &path, hang, c.inject_hang) {
                    say(&format!("{} {}: {problem}", r.name, input.display()));
                    row.findings += 1;
                }
            }
            row.replayed = inputs.len();
            say(&format!("{}: {} saved inputs replayed", r.name, inputs.len()));
        } else {
            let mut rng = Rng::new(c.seed);
            let mut slowest = Duration::ZERO;
            while start.elapsed().as_secs_f64() < c.seconds {
                let seed = &r.seeds[rng.below(r.seeds.len())];
                let input = mutate(seed, &mut rng);
                std::fs::write(&path, &input)?;
                let t = Instant::now();
                let problem = case(r, &target, &path, hang, c.inject_hang);
                slowest = slowest.max(t.elapsed());
                row.cases += 1;
                if let Some(problem) = problem {
                    let saved = save(&c.found, r.name, &input)?;
                    say(&format!("{}: {problem} (input saved to {})", r.name, saved.display()));
                    row.findings += 1;
                }
                if peak_rss_mb() > c.max_rss_mb {
                    let saved = save(&c.found, r.name, &input)?;
                    say(&format!("{}: peak memory {} MB (input saved to {})", r.name, peak_rss_mb(), saved.display()));
                    row.findings += 1;
                    break;
                }
            }
            row.slowest_s = slowest.as_secs_f64();
            say(&format!(
                "{}: {} cases in {:.1} s, slowest {:.3} s, peak RSS {} MB",
                r.name,
                row.cases,
                start.elapsed().as_secs_f64(),
                row.slowest_s,
                peak_rss_mb()
            ));
        }
        let _ = std::fs::remove_dir_all(c.found.join(".current").join(r.name));
        row.seconds = start.elapsed().as_secs_f64();
        row.peak_rss_mb = peak_rss_mb();
        rows.push(row);
    }
    let _ = std::fs::remove_dir(c.found.join(".current"));
    Ok(rows)
}

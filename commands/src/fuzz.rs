//! `twolayer fuzz`: the mutation fuzzer of the `readers` crate (every file reader, seeded from
//! real files) on the command line; the findings' inputs under `--found`, a non-zero exit when
//! there are any. `--replay DIR` runs every saved input (`DIR/<reader>/*`) once — the regression
//! corpus under `tests/fuzz/`.

use std::path::PathBuf;
use std::sync::Arc;

#[derive(clap::Args)]
pub struct FuzzArgs {
    /// Readers to fuzz (default: all, in this order; the last six read a file inside a real
    /// capture or dataset folder).
    #[arg(value_parser = clap::builder::PossibleValuesParser::new(readers::NAMES))]
    pub readers: Vec<String>,
    /// Seconds per reader.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Seed of the mutations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where inputs that found a problem are saved (`<dir>/<reader>/`).
    #[arg(long, default_value = "fuzz-found")]
    pub found: PathBuf,
    /// Run each saved input under `DIR/<reader>/` once instead of fuzzing.
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// A case running longer is a hang: a finding (one that never returns stops the run there,
    /// its input saved).
    #[arg(long, default_value_t = 5.0)]
    pub hang_seconds: f64,
    /// Testing: every case of the chosen readers hangs (never returns), to exercise the watchdog.
    #[arg(long, hide = true)]
    pub inject_hang: bool,
    /// Peak memory (MB) beyond which an input counts as a finding.
    #[arg(long, default_value_t = 4096)]
    pub max_rss_mb: u64,
    /// Fuzz shard I of N: a contiguous block of the chosen readers (their findings go to
    /// `--found/<reader>/` as without it, so the shards may share one --found). Without it, a
    /// Slurm, Kubernetes or AWS Batch array task takes the shard of its index (docs/scale.md).
    #[arg(long)]
    pub shard: Option<data::shard::Shard>,
}

pub fn run(a: FuzzArgs) -> anyhow::Result<()> {
    let names: Vec<String> =
        if a.readers.is_empty() { readers::NAMES.iter().map(|n| n.to_string()).collect() } else { a.readers.clone() };
    let chosen = match super::shard::resolve("fuzz", a.shard)? {
        Some(s) if s.count > names.len() => {
            anyhow::bail!("fuzz --shard {s}: {} shards for {} readers", s.count, names.len())
        }
        Some(s) => names[s.block(names.len())].to_vec(),
        None => names,
    };
    let campaign = readers::Campaign {
        readers: chosen,
        seconds: a.seconds,
        seed: a.seed,
        found: a.found,
        replay: a.replay,
        hang_seconds: a.hang_seconds,
        inject_hang: a.inject_hang,
        max_rss_mb: a.max_rss_mb,
    };
    let work = std::env::temp_dir().join(format!("twolayer-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    let rows = readers::run(&campaign, &work, Arc::new(|line: &str| crate::say!("{line}")));
    let _ = std::fs::remove_dir_all(&work);
    let rows = rows?;
    let findings: usize = rows.iter().map(|r| r.findings).sum();
    if findings > 0 {
        anyhow::bail!("{findings} inputs panicked, hung or ran out of memory");
    }
    super::report(&rows)?;
    Ok(())
}

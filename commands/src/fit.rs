//! `twolayer train` and `twolayer plot`: a training run (or its resume) and its loss curves
//! (`train::fit::trainer`, `train::score::plot`).

use super::progress_bar;
use std::path::PathBuf;
use train::fit::trainer::{TrainOptions, train};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Training config: TOML (`configs/*.toml`, carried by the binary too), or a run's config.json (or its folder).
    #[arg(long, default_value = "configs/small.toml")]
    pub config: PathBuf,
    /// The UV dataset (`twolayer dataset`).
    #[arg(long)]
    pub data: PathBuf,
    /// The run folder (config.json, metrics.csv, checkpoints/).
    #[arg(long)]
    pub run: PathBuf,
    /// Iterations (default: the config's train.iterations).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Iterations between checkpoints (default: the config's train.checkpoint_every).
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Continue from the run's last complete checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Fault injection for soak tests: treat the losses of these iterations as NaN (each once),
    /// so that the roll-back runs (`scripts/soak.sh`).
    #[arg(long, value_delimiter = ',', hide = true)]
    pub inject_nan_at: Vec<usize>,
}

pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    let cfg = super::training_config(&a.config)?;
    let opts = TrainOptions {
        backend: super::backend(),
        iterations: a.iterations,
        checkpoint_every: a.checkpoint_every,
        resume: a.resume,
        inject_nan_at: a.inject_nan_at.clone(),
    };
    let bar = progress_bar(0, "train");
    let s = train(&cfg, &a.data, &a.run, &opts, &|it, total, loss, rate| {
        bar.set_length(total as u64);
        bar.set_position(it as u64);
        bar.set_message(format!("loss {loss:.4} ({rate:.2} it/s)"));
    })?;
    bar.finish_and_clear();
    let curves = train::score::plot::plot_run(&a.run)?;
    crate::say!(
        "trained {} iterations{} in {:.1} s, final loss {:.4}, {} rolled back → {} (metrics.csv, {} loss curves)",
        s.iterations,
        s.resumed_from.map(|r| format!(" (resumed from {r})")).unwrap_or_default(),
        s.seconds,
        s.final_loss,
        s.rolled_back,
        a.run.display(),
        curves
    );
    super::report(&s)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct PlotArgs {
    /// The run whose metrics.csv is plotted (into RUN/plots).
    #[arg(long)]
    pub run: PathBuf,
}

pub fn plot(a: PlotArgs) -> anyhow::Result<()> {
    let n = train::score::plot::plot_run(&a.run)?;
    crate::say!("wrote {n} loss curves to {}", a.run.join("plots").display());
    super::report(&serde_json::json!({"curves": n, "plots": a.run.join("plots")}))?;
    Ok(())
}

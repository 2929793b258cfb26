use super::progress_bar;
use std::path::PathBuf;
use train::backend::Backend;
use train::config::TrainingConfig;
use train::trainer::{TrainOptions, train};

#[derive(clap::Args)]
pub struct TrainArgs {
    #[arg(long, default_value = "configs/small.toml")]
    pub config: PathBuf,
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long)]
    pub run: PathBuf,
    /// flex (CPU, default), wgpu (GPU or lavapipe; feature `wgpu`), ndarray (feature `ndarray`).
    #[arg(long, default_value = "flex")]
    pub device: Backend,
    #[arg(long)]
    pub iterations: Option<usize>,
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
    let cfg = TrainingConfig::from_toml_str(&super::config_text(&a.config)?, &a.config)?;
    let opts = TrainOptions {
        backend: a.device,
        iterations: a.iterations,
        checkpoint_every: a.checkpoint_every,
        resume: a.resume,
        inject_nan_at: a.inject_nan_at.clone(),
        ..TrainOptions::default()
    };
    let bar = progress_bar(0, "train");
    let s = train(&cfg, &a.data, &a.run, &opts, &|it, total, loss, rate| {
        bar.set_length(total as u64);
        bar.set_position(it as u64);
        bar.set_message(format!("loss {loss:.4} ({rate:.2} it/s)"));
    })?;
    bar.finish_and_clear();
    let curves = train::plot::plot_run(&a.run)?;
    println!(
        "trained {} iterations{} in {:.1} s, final loss {:.4}, {} rolled back → {} (metrics.csv, {} loss curves)",
        s.iterations,
        s.resumed_from.map(|r| format!(" (resumed from {r})")).unwrap_or_default(),
        s.seconds,
        s.final_loss,
        s.rolled_back,
        a.run.display(),
        curves
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct PlotArgs {
    pub run: PathBuf,
}

pub fn plot(a: PlotArgs) -> anyhow::Result<()> {
    let n = train::plot::plot_run(&a.run)?;
    println!("wrote {n} loss curves to {}", a.run.join("plots").display());
    Ok(())
}

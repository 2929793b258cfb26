//! eval, train-tcn, ablate-window, compare and animate: thin wrappers over `train`.

use super::progress_bar;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// The trained run (its last checkpoint); the report goes to RUN/eval.
    #[arg(long)]
    pub run: PathBuf,
}

pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let device = super::device()?;
    let r = train::score::eval::evaluate(&a.run, &device)?;
    let mut rows = vec![("encoder", &r.layers)];
    if let Some((_, l)) = &r.pose_driven {
        rows.push(("tcn", l));
    }
    for (driver, layers) in rows {
        for (l, x) in layers {
            crate::say!(
                "{driver:>7} {l:>9}: geometry error mean {:.2} mm, p95 {:.2} mm; texture L1 {:.2} (0–255) on visible texels",
                x.geometry_error_mm.mean,
                x.geometry_error_mm.p95,
                x.texture_error
            );
        }
    }
    for (driver, s) in &r.images {
        crate::say!(
            "{driver:>7} renders: PSNR {:.2} dB, SSIM {:.4}, mask IoU {:.4} in the subject mask ({} held-out views)",
            s.psnr_db,
            s.ssim,
            s.mask_iou,
            s.views
        );
    }
    for n in &r.notes {
        crate::say!("{n}");
    }
    crate::say!("held-out frames {:?} → {}", r.frames, a.run.join("eval").display());
    super::report(&r)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct TrainTcnArgs {
    /// The trained run whose temporal CNN is trained (into RUN/tcn/LNN).
    #[arg(long)]
    pub run: PathBuf,
    /// Window length L (default: the run config's train.tcn.window).
    #[arg(long)]
    pub window: Option<usize>,
    /// Iterations (default: the run config's train.tcn.iterations).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// `latent` (MSE to the clothing encoder's μ) or `geometry` (MSE of the decoded clothing
    /// vertices, mm²); default: the run config's train.tcn.loss.
    #[arg(long, value_parser = super::choices::<train::run::config::TcnLoss>(&["latent", "geometry"]))]
    pub loss: Option<train::run::config::TcnLoss>,
}

pub fn train_tcn(a: TrainTcnArgs) -> anyhow::Result<()> {
    let device = super::device()?;
    let window = match a.window {
        Some(w) => w,
        None => train::run::folder::run_config(&a.run)?.train.tcn.window,
    };
    let opts = train::fit::tcn::TcnOptions { iterations: a.iterations, loss: a.loss, seed: 0 };
    let s = train::fit::tcn::train_tcn(&a.run, window, &opts, &device)?;
    crate::say!(
        "temporal CNN L = {}: {} iterations in {:.1} s, latent MSE {:.4}; held-out clothing error {:.2} mm (p95 {:.2}), jitter {:.3} mm unposed (ground truth {:.3}), {:.3} posed ({:.3}) → {}",
        s.window,
        s.iterations,
        s.seconds,
        s.final_loss,
        s.clothing_error_mm.mean,
        s.clothing_error_mm.p95,
        s.unposed_jitter_mm,
        s.ground_truth_unposed_jitter_mm,
        s.jitter_mm,
        s.ground_truth_jitter_mm,
        train::fit::tcn::tcn_dir(&a.run, s.window).display()
    );
    super::report(&s)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct AblateArgs {
    /// The trained run (its temporal CNNs go to RUN/tcn/, the table to RUN/ablation.md).
    #[arg(long)]
    pub run: PathBuf,
    /// Window lengths L to train and score, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,3,8,15,30,60")]
    pub windows: Vec<usize>,
    /// Seeds per window (initialisation and sample order); the table gives mean ± sd.
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Iterations per temporal CNN (default: the run config's train.tcn.iterations).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Train shard I of N: a contiguous block of the (window, seed) pairs, windows outer; its
    /// summaries go to --out, and `twolayer merge` makes the tables from the shards. Without it,
    /// a Slurm, Kubernetes or AWS Batch array task takes the shard of its index (docs/scale.md).
    #[arg(long)]
    pub shard: Option<data::shard::Shard>,
    /// Where ablation.{md,csv,png,json} go (default: the run folder); a shard's own folder
    /// (required with a shard; a complete one is skipped).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace a shard's --out even when it holds files that are not an earlier output of this
    /// command.
    #[arg(long)]
    pub force: bool,
}

pub fn ablate(a: AblateArgs) -> anyhow::Result<()> {
    let shard = super::shard::resolve("ablate-window", a.shard)?;
    let out = match (&a.out, shard) {
        (Some(o), _) => o.clone(),
        (None, None) => a.run.clone(),
        (None, Some(s)) => anyhow::bail!("ablate-window --shard {s}: give each shard its own --out folder"),
    };
    let opts = train::score::ablation::AblationOptions {
        windows: a.windows.clone(),
        seeds: a.seeds,
        iterations: a.iterations,
        shard,
    };
    let _lock = shard.map(|_| super::shard::lock(&out)).transpose()?;
    let task = shard.map(|s| {
        serde_json::json!({"command": "ablate-window", "shard": s.to_string(), "run": a.run,
            "windows": a.windows, "seeds": a.seeds, "iterations": a.iterations})
    });
    if let Some(t) = &task
        && super::shard::done("ablate-window", &out, t)
    {
        return super::report(&serde_json::json!({"shard": shard, "out": out, "skipped": true}));
    }
    let device = super::device()?;
    let bar = progress_bar((a.windows.len() * a.seeds) as u64, "ablate");
    let done = std::cell::Cell::new(0u64);
    let progress = |l: usize, seed: u64| {
        done.set(done.get() + 1);
        bar.set_position(done.get());
        bar.set_message(format!("L = {l} seed {seed} done"));
    };
    let ablation = match &task {
        None => train::score::ablation::ablate(&a.run, &out, &opts, &device, &progress)?,
        // A shard's folder appears whole, or not at all (`data::staging`).
        Some(t) => {
            let staged_out = data::staging::OutputPath::new(&out, a.force);
            data::staging::check_replaceable(&staged_out, "ablate-window", &[&a.run])?;
            let staged = data::staging::Staged::begin(&staged_out, "ablate-window", &[&a.run])?;
            let ablation = train::score::ablation::ablate(&a.run, staged.dir(), &opts, &device, &progress)?;
            staged.commit()?;
            super::shard::finish(&out, t)?;
            ablation
        }
    };
    bar.finish_and_clear();
    if shard.is_none() {
        crate::say!("{}", std::fs::read_to_string(out.join("ablation.md"))?);
    }
    crate::say!(
        "{} trained temporal CNNs → {} (ablation.json{})",
        ablation.rows.len(),
        out.display(),
        if shard.is_none() { ", ablation.md, ablation.csv, ablation.png" } else { "; merge the shards" }
    );
    super::report(&ablation)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct CompareArgs {
    /// Trained runs, each with its temporal CNN: the two-layer avatar and the single-layer baseline.
    #[arg(long, num_args = 2.., required = true)]
    pub runs: Vec<PathBuf>,
    /// The synthetic capture the runs' datasets were built from (its gt/ is the reference).
    #[arg(long)]
    pub capture: PathBuf,
    /// Temporal CNN window (default: each run config's train.tcn.window).
    #[arg(long)]
    pub window: Option<usize>,
    /// Where compare.md / .json / .png go (default: FIRST_RUN/compare).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even when it holds files that are not an earlier output of this command.
    #[arg(long)]
    pub force: bool,
    /// Score shard I of N: a contiguous block of the runs (seeds of each kind), into --out's
    /// compare.json; `twolayer merge` makes the tables from the shards. Without it, a Slurm,
    /// Kubernetes or AWS Batch array task takes the shard of its index (docs/scale.md).
    #[arg(long)]
    pub shard: Option<data::shard::Shard>,
}

pub fn compare(a: CompareArgs) -> anyhow::Result<()> {
    let shard = super::shard::resolve("compare", a.shard)?;
    let out = match (&a.out, shard) {
        (Some(o), _) => o.clone(),
        (None, None) => a.runs[0].join("compare"),
        (None, Some(s)) => anyhow::bail!("compare --shard {s}: give each shard its own --out folder"),
    };
    let _lock = super::shard::lock(&out)?;
    let task = shard.map(|s| {
        serde_json::json!({"command": "compare", "shard": s.to_string(), "runs": a.runs, "capture": a.capture,
            "window": a.window})
    });
    if let Some(t) = &task
        && super::shard::done("compare", &out, t)
    {
        return super::report(&serde_json::json!({"shard": shard, "out": out, "skipped": true}));
    }
    let device = super::device()?;
    let inputs: Vec<&std::path::Path> = a.runs.iter().map(PathBuf::as_path).chain([a.capture.as_path()]).collect();
    data::staging::claim_folder(&data::staging::OutputPath::new(&out, a.force), "compare", &inputs)?;
    let c = train::score::compare::compare(&a.runs, &a.capture, a.window, shard, &out, &device)?;
    if let Some(t) = &task {
        super::shard::finish(&out, t)?;
        crate::say!(
            "shard {}: {} of {} runs scored → {} (compare.json; merge the shards)",
            t["shard"],
            c.runs.len(),
            c.total_runs,
            out.display()
        );
    } else {
        crate::say!("{}", train::score::compare::markdown(&c));
        crate::say!("→ {} (compare.md, compare.json, compare.png)", out.display());
    }
    super::report(&c)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct AnimateArgs {
    /// The trained run, with its temporal CNN of the window.
    #[arg(long)]
    pub run: PathBuf,
    #[command(flatten)]
    pub clip: super::ClipArgs,
    /// Output folder (an OBJ per frame and layer, textured PNGs, animation.gif).
    #[arg(long)]
    pub out: PathBuf,
    /// Write into --out even when it holds files that are not an earlier output of this command.
    #[arg(long)]
    pub force: bool,
}

pub fn animate(a: AnimateArgs) -> anyhow::Result<()> {
    let device = super::device()?;
    let drive = a.clip.drive();
    data::staging::claim_folder(&data::staging::OutputPath::new(&a.out, a.force), "animate", &[&a.run, &drive.bvh])?;
    let s = train::drive::animate::animate(&a.run, &drive, &a.out, &device)?;
    crate::say!(
        "animated {} frames (window {}) in {:.1} s → {} (body_*.obj, clothing_*.obj, textured frame_*.png, animation.gif{})",
        s.frames,
        s.window,
        s.seconds,
        a.out.display(),
        if s.mp4.is_some() { ", animation.mp4" } else { "" }
    );
    if let Some(note) = &s.mp4_note {
        crate::say!("{note}");
    }
    super::report(&s)?;
    Ok(())
}

//! `twolayer inverse-render`, `twolayer align`, `twolayer slide`, `twolayer drift`: thin wrappers
//! over `train::fit::inverse`, `train::fit::align`, `data::slide` and `data::drift`.

use super::progress_bar;
use data::drift::ClothingDrift;
use std::path::PathBuf;
use train::fit::align::{AlignOptions, AlignReport, Shard};
use train::fit::inverse::{InverseOptions, inverse_dir};

#[derive(clap::Args)]
pub struct InverseRenderArgs {
    /// The trained run to fine-tune (into RUN/inverse).
    #[arg(long)]
    pub run: PathBuf,
    /// The capture the run's dataset was built from.
    #[arg(long)]
    pub capture: PathBuf,
    /// Default: the run config's `inverse_rendering.iterations`.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Views per step (default: the run config's `inverse_rendering.batch_size`).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Continue `RUN/inverse` from its last complete checkpoint.
    #[arg(long)]
    pub resume: bool,
}

pub fn inverse_render(a: InverseRenderArgs) -> anyhow::Result<()> {
    let opts = InverseOptions {
        backend: super::backend(),
        iterations: a.iterations,
        batch_size: a.batch_size,
        resume: a.resume,
        ..InverseOptions::default()
    };
    let bar = progress_bar(0, "inverse");
    let s = train::fit::inverse::inverse_render(&a.run, &a.capture, &opts, &|it, total, loss, rate| {
        bar.set_length(total as u64);
        bar.set_position(it as u64);
        bar.set_message(format!("loss {loss:.3} ({rate:.2} it/s)"));
    })?;
    bar.finish_and_clear();
    let out = inverse_dir(&a.run);
    let curves = train::score::plot::plot_run(&out)?;
    crate::say!(
        "inverse rendering: {} iterations{} in {:.1} s, final loss {:.4}, {} rolled back → {} (metrics.csv, {curves} loss curves; score it with `twolayer render --run {}`)",
        s.iterations,
        s.resumed_from.map(|r| format!(" (resumed from {r})")).unwrap_or_default(),
        s.seconds,
        s.final_loss,
        s.rolled_back,
        out.display(),
        out.display()
    );
    super::report(&s)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct AlignArgs {
    /// The trained run whose avatar is the anchor.
    #[arg(long)]
    pub run: PathBuf,
    /// The capture whose photos the textures are aligned to.
    #[arg(long)]
    pub capture: PathBuf,
    /// The aligned registered sequence (for `twolayer dataset --registered`).
    #[arg(long)]
    pub out: PathBuf,
    /// Frames per chunk (default: the run config's `inverse_rendering.align.chunk`).
    #[arg(long)]
    pub chunk: Option<usize>,
    /// Run shard I of N (a contiguous block of chunks); join the shards with `twolayer merge`.
    /// Without it, a Slurm, Kubernetes or AWS Batch array task takes the shard of its index
    /// (docs/guide.md). `--chunks` is its former name.
    #[arg(long, visible_alias = "chunks")]
    pub shard: Option<Shard>,
    /// Inverse-rendering iterations per chunk (default: `inverse_rendering.align.iterations`).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Views per step (default: the run config's `inverse_rendering.batch_size`).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// The clothing texture while fitting: decoded, frozen, shared or photo (default: the config's
    /// `inverse_rendering.align.texture`).
    #[arg(long, value_parser = super::choices::<train::run::config::AlignTexture>(&train::run::config::AlignTexture::NAMES))]
    pub texture: Option<train::run::config::AlignTexture>,
    /// Replace --out even when it holds files that are not an earlier output of this command
    /// (never the current folder, the home folder or an input).
    #[arg(long)]
    pub force: bool,
}

/// The clothing drift before → after, when the capture has a ground truth.
pub(super) fn print_drift(before: &Option<ClothingDrift>, after: &Option<ClothingDrift>) {
    if let (Some(b), Some(a)) = (before, after) {
        crate::say!(
            "clothing correspondence error {:.2} → {:.2} mm (p95 {:.2} → {:.2}; to the garment surface {:.2} → {:.2}); texture drift {:.2} → {:.2} texels of {}² (p95 {:.2} → {:.2})",
            b.correspondence_error_mm.mean,
            a.correspondence_error_mm.mean,
            b.correspondence_error_mm.p95,
            a.correspondence_error_mm.p95,
            b.surface_error_mm.mean,
            a.surface_error_mm.mean,
            b.texture_drift_texels.mean,
            a.texture_drift_texels.mean,
            b.texture_size,
            b.texture_drift_texels.p95,
            a.texture_drift_texels.p95
        );
        crate::say!(
            "frame-to-frame part: correspondence {:.2} → {:.2} mm (sliding {:.2} → {:.2}), texture drift {:.2} → {:.2} texels, texture flow {:.2} → {:.2} texels",
            b.temporal_correspondence_error_mm.mean,
            a.temporal_correspondence_error_mm.mean,
            b.temporal_sliding_mm.mean,
            a.temporal_sliding_mm.mean,
            b.temporal_texture_drift_texels.mean,
            a.temporal_texture_drift_texels.mean,
            b.temporal_texture_flow_texels.mean,
            a.temporal_texture_flow_texels.mean
        );
    }
}

pub fn align(a: AlignArgs) -> anyhow::Result<AlignReport> {
    let shard = super::shard::resolve("align", a.shard)?;
    let _lock = super::shard::lock(&a.out)?;
    let task = shard.map(|s| {
        serde_json::json!({
            "command": "align",
            "shard": s.to_string(),
            "run": a.run,
            "capture": a.capture,
            "chunk": a.chunk,
            "iterations": a.iterations,
            "batch_size": a.batch_size,
            "texture": a.texture,
        })
    });
    if let Some(t) = &task
        && super::shard::done("align", &a.out, t)
    {
        let text = std::fs::read_to_string(a.out.join("align.json"))?;
        let r: AlignReport =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", a.out.join("align.json").display()))?;
        super::report(&r)?;
        return Ok(r);
    }
    let opts = AlignOptions {
        backend: super::backend(),
        chunk: a.chunk,
        shard,
        iterations: a.iterations,
        batch_size: a.batch_size,
        texture: a.texture,
    };
    let bars = super::StageBars::default();
    let progress = |stage: &str, done: usize, total: usize| bars.update(stage, done, total);
    let r = train::fit::align::align(
        &a.run,
        &a.capture,
        data::staging::OutputPath::new(&a.out, a.force),
        &opts,
        &progress,
    )?;
    bars.finish();
    if let Some(t) = &task {
        super::shard::finish(&a.out, t)?;
    }
    let frames: usize = r.chunks.iter().map(|c| c.frames.len()).sum();
    crate::say!(
        "aligned {} chunks of {} ({frames} frames{}) in {:.1} s → {} (align.json)",
        r.chunks.len(),
        r.chunk,
        r.shard.map(|s| format!(", shard {s} of {} chunks", r.total_chunks)).unwrap_or_default(),
        r.seconds,
        a.out.display()
    );
    print_drift(&r.before, &r.after);
    super::report(&r)?;
    Ok(r)
}

#[derive(clap::Args)]
pub struct DriftArgs {
    /// A registered sequence (registration, alignment, or merged shards).
    #[arg(long)]
    pub registered: PathBuf,
    /// The synthetic capture it registers (its `gt/` is the reference).
    #[arg(long)]
    pub capture: PathBuf,
    /// Also score only the (frame, vertex) pairs some camera sees (`seen`): what photos can correct.
    #[arg(long)]
    pub seen: bool,
}

pub fn drift(a: DriftArgs) -> anyhow::Result<()> {
    let reference = data::drift::DriftReference::open(&a.capture)?.ok_or_else(|| {
        anyhow::anyhow!(
            "{}: no ground truth (gt/registration.json): drift needs a synthetic capture",
            a.capture.display()
        )
    })?;
    let seq = data::registered::RegisteredSequence::open(&a.registered)?;
    let frames = (0..seq.num_frames())
        .map(|i| Ok((seq.capture_frames[i], seq.garment_vertices(i)?)))
        .collect::<data::Result<Vec<_>>>()?;
    let seen = match a.seen {
        true => Some(data::drift::seen_clothing(&data::capture::Capture::open(&a.capture)?, &seq)?),
        false => None,
    };
    let d = reference.score_seen(&seq.garment_to_body, &frames, seen.as_deref())?;
    match super::output::json() {
        true => super::report(&d)?,
        false => crate::say!("{}", serde_json::to_string_pretty(&d)?),
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct SlideArgs {
    /// A registered sequence (registration, alignment, or merged shards).
    #[arg(long)]
    pub registered: PathBuf,
    /// The capture it registers (its photos; a synthetic one's `gt/` scores the result).
    #[arg(long)]
    pub capture: PathBuf,
    /// The corrected registered sequence (for `twolayer dataset --registered`).
    #[arg(long)]
    pub out: PathBuf,
    /// A TOML file of `data::slide::SlideConfig` keys (default: the built-in settings).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Rounds of unwrap → reference → flow → move (overrides the config's).
    #[arg(long)]
    pub rounds: Option<usize>,
    /// Weight of the flow's smoothness term (overrides the config's; 0.3 after `align`).
    #[arg(long)]
    pub smoothness: Option<f64>,
    /// Replace --out even when it holds files that are not an earlier output of this command
    /// (never the current folder, the home folder or an input).
    #[arg(long)]
    pub force: bool,
}

pub fn slide(a: SlideArgs) -> anyhow::Result<()> {
    let mut cfg: data::slide::SlideConfig = match &a.config {
        Some(p) => data::slide::SlideConfig::from_file(p)?,
        None => data::slide::SlideConfig::default(),
    };
    if let Some(r) = a.rounds {
        cfg.rounds = r;
    }
    if let Some(w) = a.smoothness {
        cfg.smoothness = w;
    }
    cfg.validate().map_err(|e| anyhow::anyhow!("--smoothness / --rounds: {e}"))?;
    let s =
        data::slide::slide_sequence(&a.registered, &a.capture, data::staging::OutputPath::new(&a.out, a.force), &cfg)?;
    let list = |v: &[f64]| v.iter().map(|m| format!("{m:.2}")).collect::<Vec<_>>().join(", ");
    crate::say!(
        "sliding correction: {} rounds in {:.1} s, mean move per round {} mm, colour difference to the reference {} → {}",
        cfg.rounds,
        s.report.seconds,
        list(&s.report.rounds),
        list(&s.report.residual),
        a.out.display()
    );
    print_drift(&s.before, &s.after);
    super::report(&s)?;
    Ok(())
}

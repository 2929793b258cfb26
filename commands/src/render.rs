//! `twolayer render`: a thin wrapper over `train::score::render`.

use data::frames::FrameRange;
use models::render::RendererConfig;
use std::path::PathBuf;
use train::score::render::{LatentSource, RenderOptions, RenderReport};

#[derive(clap::Args)]
pub struct RenderArgs {
    /// The trained run (or RUN/inverse) to render.
    #[arg(long)]
    pub run: PathBuf,
    /// The capture the run's dataset was built from.
    #[arg(long)]
    pub capture: PathBuf,
    /// Dataset frames `A..B[:STEP]` (default: every held-out frame and as many training frames).
    #[arg(long)]
    pub frames: Option<FrameRange>,
    /// Camera names, comma-separated, or `all`.
    #[arg(long, default_value = "all")]
    pub cameras: String,
    /// What drives the clothing: `encoder` (reconstruction) or `tcn` (pose only).
    #[arg(long, default_value = "encoder", value_parser = super::choices::<LatentSource>(&["encoder", "tcn"]))]
    pub driver: LatentSource,
    /// Temporal CNN window for `--driver tcn` (default: the run config's).
    #[arg(long)]
    pub window: Option<usize>,
    /// Eq. 4's depth falloff c (mm).
    #[arg(long, default_value_t = 10.0)]
    pub depth_falloff_mm: f64,
    /// Samples per pixel side: draw at N × the cameras' resolution and average (as a camera's
    /// pixel integrates over its area; match the capture's `render.supersample`).
    #[arg(long, default_value_t = 1)]
    pub supersample: usize,
    /// Hard silhouettes (one sample per pixel centre, as the synthetic camera's at
    /// `render.supersample = 1`) instead of the antialiased ones.
    #[arg(long)]
    pub no_antialias: bool,
    /// Write only the report, no per-view images.
    #[arg(long)]
    pub no_images: bool,
    /// Skip the ceiling (a synthetic capture's true geometry and textures drawn by the same renderer).
    #[arg(long)]
    pub no_ceiling: bool,
    /// Texels per side of the ceiling's true textures (default: the dataset's texture size).
    #[arg(long)]
    pub ceiling_size: Option<usize>,
    /// Render shard I of N: a contiguous block of the (frame, camera) views, frame by frame; join
    /// the shards with `twolayer merge`. Without it, a Slurm, Kubernetes or AWS Batch array task
    /// takes the shard of its index (docs/scale.md). A shard whose --out is complete is skipped.
    #[arg(long)]
    pub shard: Option<data::shard::Shard>,
    /// Output folder (report.md; one PNG per view: captured | rendered | error).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace --out even when it holds files that are not an earlier output of this command
    /// (never the current folder, the home folder or an input).
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: RenderArgs) -> anyhow::Result<RenderReport> {
    let shard = super::shard::resolve("render", a.shard)?;
    let _lock = super::shard::lock(&a.out)?;
    let task = shard.map(|s| {
        serde_json::json!({
            "command": "render", "shard": s.to_string(), "run": a.run, "capture": a.capture,
            "frames": a.frames.as_ref().map(|f| f.to_string()), "cameras": a.cameras, "driver": a.driver,
            "window": a.window, "depth_falloff_mm": a.depth_falloff_mm, "supersample": a.supersample,
            "no_antialias": a.no_antialias, "no_images": a.no_images, "no_ceiling": a.no_ceiling,
            "ceiling_size": a.ceiling_size,
        })
    });
    if let Some(t) = &task
        && super::shard::done("render", &a.out, t)
    {
        let path = a.out.join("report.json");
        let r: RenderReport = serde_json::from_str(&std::fs::read_to_string(&path)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        super::report(&r)?;
        return Ok(r);
    }
    let device = super::device()?;
    let cameras = (a.cameras != "all").then(|| a.cameras.split(',').map(|s| s.trim().to_string()).collect());
    let opts = RenderOptions {
        frames: a.frames,
        cameras,
        driver: a.driver,
        window: a.window,
        renderer: RendererConfig::new()
            .with_depth_falloff_mm(a.depth_falloff_mm)
            .with_supersample(a.supersample)
            .with_antialias(!a.no_antialias),
        images: !a.no_images,
        ceiling: !a.no_ceiling,
        ceiling_size: a.ceiling_size,
        shard,
    };
    let r = train::score::render::render_run(
        &a.run,
        &a.capture,
        data::staging::OutputPath::new(&a.out, a.force),
        &opts,
        &device,
    )?;
    if let Some(t) = &task {
        super::shard::finish(&a.out, t)?;
    }
    print_scores(&r);
    crate::say!(
        "{:.1} s → {} (report.md, <frame>_<camera>.png: captured | rendered | error)",
        r.seconds,
        a.out.display()
    );
    super::report(&r)?;
    Ok(r)
}

/// The report's summary lines, per split.
pub fn print_scores(r: &RenderReport) {
    for (name, s) in
        [("training", &r.training), ("held-out", &r.held_out)].into_iter().filter(|(_, s)| s.avatar.views > 0)
    {
        crate::say!(
            "{name:>9} frames {:?}: avatar PSNR {:.2} dB, SSIM {:.4}; baseline (registered geometry, mean-view texture) {:.2} dB, {:.4}{} ({} views)",
            s.frames,
            s.avatar.psnr_db,
            s.avatar.ssim,
            s.baseline.psnr_db,
            s.baseline.ssim,
            s.ceiling.as_ref().zip(r.ceiling_size).map_or(String::new(), |(c, size)| format!(
                "; ceiling (true geometry and textures at {size}²) {:.2} dB, {:.4}",
                c.psnr_db, c.ssim
            )),
            s.avatar.views
        );
        if let Some(f) = &s.forced {
            crate::say!(
                "{name:>9} forced chain (each view's training target through the avatar's last step, dataset cameras): {:.2} dB, {:.4} ({} views)",
                f.psnr_db,
                f.ssim,
                f.views
            );
        }
    }
}

/// `twolayer contact-sheet`: views × panels of `render` folders as one PNG.
#[derive(clap::Args)]
pub struct ContactSheetArgs {
    /// A row: dataset frame and camera, `FRAME:CAMERA` (repeat for more rows).
    #[arg(long = "view", required = true)]
    pub views: Vec<String>,
    /// A column: a `render` folder and a panel of its strips, `DIR:PANEL` or `DIR:baseline:PANEL`
    /// (PANEL: captured, rendered or error; repeat for more columns).
    #[arg(long = "column", required = true)]
    pub columns: Vec<String>,
    /// The PNG to write (an existing file is replaced only when it is a PNG, or with --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace --out even when it is not a PNG.
    #[arg(long)]
    pub force: bool,
}

pub fn contact_sheet(a: ContactSheetArgs) -> anyhow::Result<()> {
    let views = a
        .views
        .iter()
        .map(|v| {
            let (f, c) = v.split_once(':').ok_or_else(|| anyhow::anyhow!("--view {v}: expected FRAME:CAMERA"))?;
            Ok((f.parse::<usize>().map_err(|e| anyhow::anyhow!("--view {v}: frame {f}: {e}"))?, c.to_string()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let columns = a
        .columns
        .iter()
        .map(|c| {
            let (rest, panel) =
                c.rsplit_once(':').ok_or_else(|| anyhow::anyhow!("--column {c}: expected DIR:PANEL"))?;
            let panel = ["captured", "rendered", "error"]
                .iter()
                .position(|p| *p == panel)
                .ok_or_else(|| anyhow::anyhow!("--column {c}: panel {panel} is not captured, rendered or error"))?;
            let (dir, baseline) = match rest.strip_suffix(":baseline") {
                Some(d) => (d, true),
                None => (rest, false),
            };
            Ok(train::score::contact::Column::new(std::path::Path::new(dir), baseline, panel))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    data::staging::check_file_replaceable(&a.out, "contact-sheet", a.force, |b| b.starts_with(b"\x89PNG"))?;
    let sheet = train::score::contact::contact_sheet(&views, &columns)?;
    sheet.write(&a.out)?;
    crate::say!(
        "{} views × {} panels ({}×{} px) → {}",
        views.len(),
        columns.len(),
        sheet.width,
        sheet.height,
        a.out.display()
    );
    super::report(
        &serde_json::json!({"views": views.len(), "panels": columns.len(), "width": sheet.width, "height": sheet.height, "out": a.out}),
    )?;
    Ok(())
}

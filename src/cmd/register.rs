use data::capture::Capture;
use data::frames::FrameRange;
use data::staging::OutputPath;
use register::{RegisterConfig, RegistrationReport, SharedTemplates, WholeBody, register, shape_space};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct RegisterArgs {
    /// Capture folder (images, cameras, segmentation, keypoints, scans).
    #[arg(long)]
    pub capture: PathBuf,
    /// Output folder: the registered two-layer sequence, labels, tracked surfaces and report.
    #[arg(long)]
    pub out: PathBuf,
    /// Capture frames to register, `A..B[:STEP]` (default: all): split a long capture across
    /// machines. Without --templates the skeleton and templates are estimated from these frames.
    #[arg(long)]
    pub frames: Option<FrameRange>,
    /// A registration of another part of the same capture whose skeleton, rest shape, clothing
    /// template and inner-layer template this part reuses (so that `twolayer merge` can join
    /// the parts into one sequence).
    #[arg(long)]
    pub templates: Option<PathBuf>,
    /// Registration settings (TOML); absent keys take the defaults.
    #[arg(long, default_value = "configs/register.toml")]
    pub config: PathBuf,
    #[command(flatten)]
    pub body: super::BodyArgs,
    /// Replace --out even when it holds files that are not an earlier registration.
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: RegisterArgs) -> anyhow::Result<()> {
    let out = OutputPath::new(&a.out, a.force);
    let inputs: Vec<&Path> = [Some(a.capture.as_path()), a.templates.as_deref()].into_iter().flatten().collect();
    // Refused before the work starts, not after it.
    data::staging::check_replaceable(&out, "register", &inputs)?;
    let cfg = RegisterConfig::from_toml(&super::config_text(&a.config)?, &a.config)?;
    let capture = Capture::open(&a.capture)?;
    let body = a.body.load()?;
    let frames = match &a.frames {
        None => (0..capture.meta.num_frames).collect(),
        Some(r) => r.frames(capture.meta.num_frames).map_err(|m| anyhow::anyhow!("--frames {r}: {m}"))?,
    };
    let shared = a.templates.as_deref().map(|d| SharedTemplates::read(d, &body)).transpose()?;
    // The rig JSON the body was loaded with: stage 0 re-reads its joints on each shaped mesh.
    let rig = a.body.rig.clone().unwrap_or_else(|| data::AssetPaths::default().rig);
    let report = run_registration(&capture, &body, &rig, &cfg, &frames, shared.as_ref(), &out, &inputs)?;
    crate::say!("{}", report.markdown());
    crate::say!("registered {} frames into {}", frames.len(), a.out.display());
    super::report(&report)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// Output folder: one registered sequence, the parts' frames in the order given.
    #[arg(long)]
    pub out: PathBuf,
    /// Registration folders of parts of one capture sharing their templates (or `align` shards).
    #[arg(long, required = true, num_args = 1..)]
    pub parts: Vec<PathBuf>,
    /// Replace --out even when it holds files that are not an earlier merge.
    #[arg(long)]
    pub force: bool,
}

pub fn merge(a: MergeArgs) -> anyhow::Result<()> {
    let n = register::merge(&a.parts, OutputPath::new(&a.out, a.force))?;
    crate::say!("merged {} parts ({n} frames) into {}", a.parts.len(), a.out.display());
    super::report(&serde_json::json!({"parts": a.parts, "frames": n, "out": a.out}))?;
    Ok(())
}

/// Registers, writes the sequence and the report, with a progress bar per stage.
pub fn run_registration(
    capture: &Capture,
    body: &geometry::body::BodyModel,
    rig: &std::path::Path,
    cfg: &RegisterConfig,
    frames: &[usize],
    shared: Option<&SharedTemplates>,
    out: &OutputPath,
    inputs: &[&Path],
) -> anyhow::Result<RegistrationReport> {
    let _lock = data::lock::FolderLock::acquire(&data::lock::beside(&out.path), &out.path)?;
    let bars = super::StageBars::default();
    let progress = |stage: &str, done: usize, total: usize| bars.update(stage, done, total);
    let space = match cfg.whole_body {
        WholeBody::ShapeSpace if shared.is_none() => {
            Some(shape_space(body, &data::AssetPaths::default().targets_dir, rig, cfg)?)
        }
        _ => None,
    };
    let reg = register(capture, body, space.as_ref(), cfg, frames, shared, &progress)?;
    // The sequence and its report appear together, when both are complete.
    let report = data::staging::write_folder(out, "register", inputs, |dir| {
        reg.write(body, cfg, dir, &progress)?;
        let report = RegistrationReport::new(capture, body, &reg, cfg)?;
        report.write(dir)?;
        Ok(report)
    })?;
    bars.finish();
    Ok(report)
}

use data::capture::Capture;
use data::frames::FrameRange;
use data::shard::Shard;
use data::staging::OutputPath;
use register::shared::shard_frames;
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
    /// Register shard I of N of the frames, with --templates: a contiguous block of the pose
    /// tracking's chains (`tracking.chain_frames` capture frames each; single frames when 0);
    /// join the shards with `twolayer merge`. Without it, a Slurm, Kubernetes or AWS Batch array
    /// task takes the shard of its index (docs/scale.md). A shard whose --out is complete is
    /// skipped.
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Registration settings (TOML; every key written or inherited, e.g. `extends = "register.toml"`)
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
    let shard = super::shard::resolve("register", a.shard)?;
    if let (Some(s), None) = (shard, &a.templates) {
        anyhow::bail!(
            "register --shard {s}: a shard registers with the templates of a registration made before it: give \
             --templates (register some frames first; docs/scale.md)"
        );
    }
    let capture = Capture::open(&a.capture)?;
    let body = a.body.load()?;
    let mut frames = match &a.frames {
        None => (0..capture.meta.num_frames).collect(),
        Some(r) => r.frames(capture.meta.num_frames).map_err(|m| anyhow::anyhow!("--frames {r}: {m}"))?,
    };
    let mut task = None;
    if let Some(s) = shard {
        frames = shard_frames(&frames, cfg.tracking.chain_frames, s).map_err(anyhow::Error::msg)?;
        if cfg.tracking.chain_frames == 0 && s.count > 1 {
            eprintln!(
                "register: tracking.chain_frames is 0, so this shard's pose tracking starts afresh at its first \
                 frame where an unsplit registration would go on from the frame before; set it (e.g. 30) for \
                 shards that merge into the unsplit registration"
            );
        }
        let t = serde_json::json!({
            "command": "register",
            "shard": s.to_string(),
            "capture": a.capture,
            "templates": a.templates,
            "frames": frames,
            "config": cfg,
        });
        if super::shard::done("register", &a.out, &t) {
            return super::report(&serde_json::json!({"shard": s, "frames": frames, "out": a.out, "skipped": true}));
        }
        task = Some(t);
    }
    let shared = a.templates.as_deref().map(|d| SharedTemplates::read(d, &body, cfg.clothing.rim_rings)).transpose()?;
    // The rig JSON the body was loaded with: stage 0 re-reads its joints on each shaped mesh.
    let rig = a.body.rig.clone().unwrap_or_else(|| data::AssetPaths::default().rig);
    let report = run_registration(&capture, &body, &rig, &cfg, &frames, shared.as_ref(), &out, &inputs)?;
    if let Some(t) = &task {
        super::shard::finish(&a.out, t)?;
    }
    crate::say!("{}", report.markdown());
    crate::say!("registered {} frames into {}", frames.len(), a.out.display());
    super::report(&report)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// Output folder: one registered sequence, the parts' frames in capture order (or one render
    /// folder, or the ablation's or comparison's tables).
    #[arg(long)]
    pub out: PathBuf,
    /// Registration folders of parts of one capture sharing their templates, or the shards of
    /// `align`, `render`, `ablate-window` or `compare`.
    #[arg(long, required = true, num_args = 1..)]
    pub parts: Vec<PathBuf>,
    /// Replace --out even when it holds files that are not an earlier merge.
    #[arg(long)]
    pub force: bool,
}

pub fn merge(a: MergeArgs) -> anyhow::Result<()> {
    // Render, ablation and comparison shards by their stamp; registrations, alignments and
    // earlier merges otherwise.
    if a.parts.first().and_then(|p| data::staging::stamp_of(p)).as_deref() == Some("render") {
        let r = train::score::render::merge(&a.parts, OutputPath::new(&a.out, a.force))?;
        super::render::print_scores(&r);
        crate::say!("merged {} render shards ({} views) into {}", a.parts.len(), r.views.len(), a.out.display());
        return super::report(&r);
    }
    if a.parts.first().and_then(|p| data::staging::stamp_of(p)).as_deref() == Some("ablate-window") {
        let ab = train::score::ablation::merge_ablation(&a.parts, OutputPath::new(&a.out, a.force))?;
        crate::say!("{}", std::fs::read_to_string(a.out.join("ablation.md"))?);
        crate::say!(
            "merged {} ablation shards ({} temporal CNNs) into {}",
            a.parts.len(),
            ab.rows.len(),
            a.out.display()
        );
        return super::report(&ab);
    }
    if a.parts.first().and_then(|p| data::staging::stamp_of(p)).as_deref() == Some("compare") {
        let c = train::score::compare::merge_comparison(&a.parts, OutputPath::new(&a.out, a.force))?;
        crate::say!("{}", train::score::compare::markdown(&c));
        crate::say!("merged {} comparison shards ({} runs) into {}", a.parts.len(), c.runs.len(), a.out.display());
        return super::report(&c);
    }
    // Alignment shards: the sequence, and the align.json of the unsplit alignment.
    if a.parts.first().and_then(|p| data::staging::stamp_of(p)).as_deref() == Some("align") {
        let r = train::fit::align::merged_report(&a.parts, super::backend())?;
        let text = serde_json::to_string_pretty(&r)?;
        let n = register::merge_with(&a.parts, OutputPath::new(&a.out, a.force), |dir| {
            Ok(geometry::io::write_atomic(&dir.join("align.json"), text.as_bytes())?)
        })?;
        super::inverse::print_drift(&r.before, &r.after);
        crate::say!("merged {} alignment shards ({n} frames) into {}", a.parts.len(), a.out.display());
        return super::report(&r);
    }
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
    let _lock = super::shard::lock(&out.path)?;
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

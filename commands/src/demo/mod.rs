//! `twolayer demo`: the main job on the embedded defaults, with small settings; it ends with
//! the animation exported as glTF with its viewer page and textured renders of held-out frames
//! (`twolayer render`). With `--full` it goes on with the
//! appearance stages: inverse rendering (Eq. 3), photometric texture alignment (§5.4), the
//! sliding correction (`twolayer slide`), datasets from the aligned and the slid registrations,
//! retraining on each, and a table of before / after. With `--quality` it trains
//! `configs/quality.toml` instead (textures decoded at the photos' 256², geometry at 64²; its
//! held-out loss logged as it goes), fine-tunes the avatar against the photos by Eq. 3 inverse
//! rendering, trains the temporal CNN of the fine-tuned avatar and renders held-out frames driven
//! by the encoder and by pose alone (`quality.md`).

pub mod config;

use super::{dataset, fit, synth};
use config::{DemoConfig, DemoPreset};
use std::path::{Path, PathBuf};
use train::score::render::RenderReport;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Folder for every stage's output.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// The demo's settings: frames, stages' configs, dataset sizes, presets, renders.
    #[arg(long, default_value = "configs/demo.toml")]
    pub config: PathBuf,
    /// Frames of the 30 fps clip to capture (default: the demo config's `frames`).
    #[arg(long)]
    pub frames: Option<String>,
    /// Training iterations (default: the preset's training config's).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Temporal CNN iterations (default: the preset's training config's).
    #[arg(long)]
    pub tcn_iterations: Option<usize>,
    /// Train on the capture's ground truth instead of registering the capture first
    /// (`twolayer register`, supplementary §1).
    #[arg(long, conflicts_with = "full")]
    pub from_gt: bool,
    /// Go on with inverse-render → align → slide → dataset → retrain → render, and print before / after.
    #[arg(long)]
    pub full: bool,
    /// The quality pipeline: configs/quality.toml (textures at 256²), Eq. 3 inverse rendering,
    /// the temporal CNN, renders driven by the encoder and by pose (about an hour on 2 cores).
    #[arg(long, conflicts_with = "full")]
    pub quality: bool,
    /// Use --out even when it holds files that are not an earlier demo's (its stages' folders
    /// are then replaced too; never the current folder or the home folder).
    #[arg(long)]
    pub force: bool,
}

/// The dataset settings of the demo (the config's `[dataset]`, the preset's texture size).
fn dataset_args(
    cfg: &DemoConfig,
    preset: &DemoPreset,
    capture: &Path,
    registered: Option<PathBuf>,
    out: &Path,
    force: bool,
) -> dataset::DatasetArgs {
    dataset::DatasetArgs {
        capture: capture.to_path_buf(),
        out: out.to_path_buf(),
        from_gt: registered.is_none(),
        registered,
        geometry_size: cfg.dataset.geometry_size,
        texture_size: preset.texture_size,
        ao_size: cfg.dataset.ao_size,
        cameras: None,
        camera_stride: cfg.dataset.camera_stride,
        single_layer: false,
        clothing_uv: preset.clothing_uv,
        validation_fraction: cfg.dataset.validation_fraction,
        validation_frames: None,
        force,
    }
}

fn train_args(preset: &DemoPreset, ds: &Path, run: &Path, iterations: Option<usize>) -> fit::TrainArgs {
    fit::TrainArgs {
        config: preset.config.clone(),
        data: ds.to_path_buf(),
        run: run.to_path_buf(),
        iterations,
        checkpoint_every: None,
        resume: false,
        inject_nan_at: Vec::new(),
    }
}

/// Renders every `render.frame_step`-th held-out frame of `ds` into every capture camera, the
/// clothing driven by the encoder.
fn render_held_out(
    cfg: &DemoConfig,
    run: &Path,
    capture: &Path,
    ds: &Path,
    out: &Path,
    force: bool,
) -> anyhow::Result<RenderReport> {
    render_driven(cfg, run, capture, ds, out, train::score::render::LatentSource::Encoder, force)
}

fn render_driven(
    cfg: &DemoConfig,
    run: &Path,
    capture: &Path,
    ds: &Path,
    out: &Path,
    driver: train::score::render::LatentSource,
    force: bool,
) -> anyhow::Result<RenderReport> {
    let held_out = data::dataset::UvDataset::open(ds)?.manifest.validation_frames;
    let (first, last) = (held_out[0], held_out[held_out.len() - 1]);
    super::render::run(super::render::RenderArgs {
        run: run.to_path_buf(),
        capture: capture.to_path_buf(),
        frames: Some(data::frames::FrameRange { start: first, end: Some(last + 1), step: cfg.render.frame_step }),
        cameras: "all".into(),
        driver,
        window: None,
        depth_falloff_mm: cfg.render.depth_falloff_mm,
        supersample: 1,
        no_antialias: false,
        no_images: false,
        no_ceiling: false,
        ceiling_size: None,
        shard: None,
        out: out.to_path_buf(),
        force,
    })
}

/// The demo's stages in order, each one call and a progress line (~105 lines).
pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    let start = std::time::Instant::now();
    let cfg = DemoConfig::from_toml(&super::config_text(&a.config)?, &a.config)?;
    let (capture, ds, run, anim) =
        (a.out.join("capture"), a.out.join("dataset"), a.out.join("run"), a.out.join("animation"));
    let registered = a.out.join("registered");
    // The demo's own folder: refused when it holds a user's files (`data::staging`).
    data::staging::claim_folder(&data::staging::OutputPath::new(&a.out, a.force), "demo", &[])?;
    let step = |name: &str| crate::say!("[{:6.1} s] {name}", start.elapsed().as_secs_f64());
    super::output::hold_reports(true);
    step("synth: synthetic multi-view capture");
    synth::run(synth::SynthArgs {
        config: cfg.synth.clone(),
        out: capture.clone(),
        bvh: None,
        frames: Some(a.frames.as_deref().unwrap_or(&cfg.frames).parse().map_err(anyhow::Error::msg)?),
        cameras: None,
        resolution: None,
        force: a.force,
    })?;
    let register = !a.from_gt;
    if register {
        step(&format!("register: two-layer registration of the capture ({})", cfg.register.display()));
        super::register::run(super::register::RegisterArgs {
            capture: capture.clone(),
            out: registered.clone(),
            frames: None,
            config: cfg.register.clone(),
            templates: None,
            shard: None,
            body: super::BodyArgs::default(),
            force: a.force,
        })?;
    }
    let preset = if a.quality { &cfg.quality } else { &cfg.plain };
    step(if register {
        "dataset: two-layer UV dataset from the registration"
    } else {
        "dataset: two-layer UV dataset from the ground truth"
    });
    dataset::run(dataset_args(&cfg, preset, &capture, register.then(|| registered.clone()), &ds, a.force))?;
    step(&format!("train: body network + clothing VAE ({})", preset.config.display()));
    if run.exists() {
        std::fs::remove_dir_all(&run)?;
    }
    fit::run(train_args(preset, &ds, &run, a.iterations))?;
    // The quality pipeline fine-tunes the avatar against the photos first; every later stage
    // uses the fine-tuned one.
    let avatar = if a.quality { inverse_render(&run, &capture, &step)? } else { run.clone() };
    step("train-tcn: temporal CNN");
    super::avatar::train_tcn(super::avatar::TrainTcnArgs {
        run: avatar.clone(),
        window: None,
        iterations: a.tcn_iterations,
        loss: None,
    })?;
    step("eval: held-out frames, clothing from the encoder and from the temporal CNN");
    super::avatar::eval(super::avatar::EvalArgs { run: avatar.clone() })?;
    step("animate: pose-driven avatar on CMU 01_01");
    super::avatar::animate(super::avatar::AnimateArgs {
        run: avatar.clone(),
        clip: super::ClipArgs::frames(&cfg.animate.clip)?,
        out: anim.clone(),
        force: a.force,
    })?;
    step("export: the animation as glTF (avatar.glb) and its viewer page (avatar.html)");
    let glb = a.out.join("avatar.glb");
    super::export::export(super::export::ExportArgs {
        run: avatar.clone(),
        clip: super::ClipArgs::frames(&cfg.animate.clip)?,
        driver: train::score::render::LatentSource::Tcn,
        out: glb.clone(),
        obj: None,
        force: a.force,
    })?;
    super::export::view(super::export::ViewArgs { glb: glb.clone(), out: None, serve: None, force: a.force })?;
    step("render: textured renders of held-out frames into every capture camera");
    let renders = a.out.join("renders");
    let rendered = render_held_out(&cfg, &avatar, &capture, &ds, &renders, a.force)?;
    let quality = if a.quality {
        Some(quality_table(&cfg, &a.out, &run, &capture, &ds, &rendered, a.force, &step)?)
    } else {
        None
    };
    let full = if a.full { Some(full(&cfg, &a, &capture, &ds, &run, &rendered, &step)?) } else { None };
    step("done");
    crate::say!("\noutputs:");
    for (what, p) in [
        ("capture (images, segmentation, keypoints, scans, gt/)", &capture),
        ("UV dataset (manifest.json, frames/*.safetensors)", &ds),
        ("run (config.json, metrics.csv, plots/, checkpoints/, eval/, tcn/)", &run),
        ("animation (body_*.obj, clothing_*.obj, textured frame_*.png, animation.gif)", &anim),
        ("renders (report.md; <frame>_<camera>.png: captured | rendered | error)", &renders),
        ("glTF 2.0 of the animation (body and clothing nodes)", &glb),
    ] {
        crate::say!("  {what}: {}", p.display());
    }
    if register {
        crate::say!("  registration (report.md, body/, garment/, labels/, tracked/): {}", registered.display());
    }
    if let Some(table) = &quality {
        crate::say!(
            "  the trained avatar before inverse rendering, its renders: {}, {}",
            run.display(),
            a.out.join("renders_trained").display()
        );
        crate::say!("  renders driven by pose alone (the temporal CNN): {}", a.out.join("renders_pose").display());
        crate::say!("\n{table}");
        geometry::io::write_atomic(&a.out.join("quality.md"), table.as_bytes())?;
    }
    if let Some(table) = &full {
        crate::say!(
            "  appearance stages (run/inverse/, aligned/, slid/, dataset_*/, run_*/, renders_*/): {}",
            a.out.display()
        );
        crate::say!("\n{table}");
        geometry::io::write_atomic(&a.out.join("before_after.md"), table.as_bytes())?;
    }
    crate::say!(
        "\nthe avatar in a browser: open {} (or `twolayer view --glb {} --serve 8000`, then http://127.0.0.1:8000/)",
        glb.with_extension("html").display(),
        glb.display()
    );
    super::output::hold_reports(false);
    super::report(&serde_json::json!({
        "seconds": start.elapsed().as_secs_f64(), "capture": capture, "dataset": ds, "run": run,
        "animation": anim, "renders": renders, "glb": glb, "registered": register.then_some(&registered),
        "quality": quality, "full": full,
    }))?;
    Ok(())
}

/// Eq. 3 inverse rendering of `run` against the capture's photos (its config's
/// `[inverse_rendering]`); returns the fine-tuned run folder (`RUN/inverse`).
fn inverse_render(run: &Path, capture: &Path, step: &dyn Fn(&str)) -> anyhow::Result<PathBuf> {
    step("inverse-render: Eq. 3 through the two-layer renderer (run/inverse)");
    let inverse = train::fit::inverse::inverse_dir(run);
    if inverse.exists() {
        std::fs::remove_dir_all(&inverse)?;
    }
    super::inverse::inverse_render(super::inverse::InverseRenderArgs {
        run: run.to_path_buf(),
        capture: capture.to_path_buf(),
        iterations: None,
        batch_size: None,
        resume: false,
    })?;
    Ok(inverse)
}

/// `--quality`'s table (Markdown): held-out PSNR / SSIM in the subject mask of the trained
/// avatar, the fine-tuned one driven by the encoder and by pose alone, the baseline and the
/// ceiling at the same texture size.
#[allow(clippy::too_many_arguments)]
fn quality_table(
    cfg: &DemoConfig,
    out: &Path,
    run: &Path,
    capture: &Path,
    ds: &Path,
    fine_tuned: &RenderReport,
    force: bool,
    step: &dyn Fn(&str),
) -> anyhow::Result<String> {
    step("render: the trained avatar before inverse rendering, and the fine-tuned one driven by pose");
    let trained = render_held_out(cfg, run, capture, ds, &out.join("renders_trained"), force)?;
    let inverse = train::fit::inverse::inverse_dir(run);
    let pose = render_driven(
        cfg,
        &inverse,
        capture,
        ds,
        &out.join("renders_pose"),
        train::score::render::LatentSource::Tcn,
        force,
    )?;
    let h = &fine_tuned.held_out;
    let mut rows = vec![
        ("avatar, trained (encoder-driven)", trained.held_out.avatar.clone()),
        ("avatar, after Eq. 3 inverse rendering (encoder-driven)", h.avatar.clone()),
        ("avatar, after Eq. 3 inverse rendering (pose-driven, temporal CNN)", pose.held_out.avatar.clone()),
        ("baseline: registered geometry, the frame's mean-view texture", h.baseline.clone()),
    ];
    if let Some(c) = &h.ceiling {
        rows.push(("ceiling: true geometry and textures, same renderer", c.clone()));
    }
    let mut t = format!(
        "held-out frames {:?}, {} views each, texture size {}², Eq. 4's c = {} mm\n\n| what | PSNR (dB) | SSIM |\n|---|---|---|\n",
        h.frames,
        h.avatar.views / h.frames.len().max(1),
        fine_tuned.ceiling_size.unwrap_or(cfg.quality.texture_size),
        fine_tuned.depth_falloff_mm
    );
    for (name, s) in rows {
        t.push_str(&format!("| {name} | {:.2} | {:.4} |\n", s.psnr_db, s.ssim));
    }
    // The contact sheet: the first and last rendered held-out frames in a trained camera and in
    // a novel one (cam05, the back view, when it is novel).
    let trained_cam = fine_tuned.trained_cameras.first().cloned().unwrap_or_default();
    let novel = |c: &String| !fine_tuned.trained_cameras.contains(c);
    let novel_cam = fine_tuned
        .cameras
        .iter()
        .find(|c| c.as_str() == "cam05" && novel(c))
        .or_else(|| fine_tuned.cameras.iter().find(|c| novel(c)))
        .cloned()
        .unwrap_or_default();
    let (first, last) = (h.frames[0], h.frames[h.frames.len() - 1]);
    let views: Vec<(usize, String)> =
        [first, last].into_iter().flat_map(|f| [(f, trained_cam.clone()), (f, novel_cam.clone())]).collect();
    let (enc, pose_dir) = (out.join("renders"), out.join("renders_pose"));
    use train::score::contact::{Column, contact_sheet};
    let columns = [
        Column::new(&enc, false, 0),
        Column::new(&enc, false, 1),
        Column::new(&pose_dir, false, 1),
        Column::new(&enc, true, 1),
        Column::new(&enc, false, 2),
    ];
    let sheet = out.join("contact_sheet.png");
    contact_sheet(&views, &columns)?.write(&sheet)?;
    t.push_str(&format!(
        "\ncontact sheet {}: rows {views:?} ({trained_cam} trained, {novel_cam} novel); columns captured | avatar, encoder-driven | avatar, pose-driven | baseline | the encoder-driven avatar's error (black 0 → red → yellow → white ≥ 64 of 255)\n",
        sheet.display()
    ));
    Ok(t)
}

/// `--full`: inverse rendering of the trained avatar, alignment with it as the anchor, a
/// dataset from the aligned registration and the avatar retrained on it; returns the before /
/// after table (Markdown).
fn full(
    cfg: &DemoConfig,
    a: &DemoArgs,
    capture: &Path,
    ds: &Path,
    run: &Path,
    rendered: &RenderReport,
    step: &dyn Fn(&str),
) -> anyhow::Result<String> {
    let inverse = inverse_render(run, capture, step)?;
    let inverse_render = render_held_out(cfg, &inverse, capture, ds, &a.out.join("renders_inverse"), a.force)?;
    step("align: photometric texture alignment per chunk, anchored on the inverse-rendered avatar");
    let aligned = a.out.join("aligned");
    let _ = std::fs::remove_dir_all(a.out.join("aligned.work"));
    let report = super::inverse::align(super::inverse::AlignArgs {
        run: inverse.clone(),
        capture: capture.to_path_buf(),
        out: aligned.clone(),
        chunk: None,
        shard: None,
        iterations: None,
        batch_size: None,
        texture: None,
        force: a.force,
    })?;
    step("slide: the sliding correction of the aligned clothing (the slid registration)");
    let slid = a.out.join("slid");
    // After `align` a smoother flow slides further (BENCHMARKS.md, "slide after align").
    let slide_cfg = data::slide::SlideConfig { smoothness: cfg.full.slide_smoothness, ..Default::default() };
    let slide =
        data::slide::slide_sequence(&aligned, capture, data::staging::OutputPath::new(&slid, a.force), &slide_cfg)?;
    crate::say!("slid in {:.1} s → {}", slide.report.seconds, slid.display());
    super::inverse::print_drift(&slide.before, &slide.after);
    let mut rows = vec![
        ("trained on the registration", report.before.clone(), rendered.clone()),
        ("after inverse rendering (Eq. 3; same registration)", report.before.clone(), inverse_render),
    ];
    for (name, registered, drift, tag) in [
        ("retrained on the aligned registration (§5.4)", &aligned, report.after.clone(), "aligned"),
        ("retrained on the aligned and slid registration", &slid, slide.after.clone(), "slid"),
    ] {
        step(&format!("dataset, train, render: the avatar retrained on the {tag} registration"));
        let ds = a.out.join(format!("dataset_{tag}"));
        dataset::run(dataset_args(cfg, &cfg.plain, capture, Some(registered.clone()), &ds, a.force))?;
        let run = a.out.join(format!("run_{tag}"));
        if run.exists() {
            std::fs::remove_dir_all(&run)?;
        }
        fit::run(train_args(&cfg.plain, &ds, &run, a.iterations))?;
        let rendered = render_held_out(cfg, &run, capture, &ds, &a.out.join(format!("renders_{tag}")), a.force)?;
        rows.push((name, drift, rendered));
    }
    let mut t = String::from(
        "| avatar | clothing sliding (mm) | texture flow (texels) | held-out PSNR (dB) | held-out SSIM |\n|---|---|---|---|---|\n",
    );
    for (name, d, r) in rows {
        // The frame-to-frame parts: what photos can correct (`data::drift`).
        let (sliding, flow) = d.map_or(("n/a".to_string(), "n/a".to_string()), |d| {
            (format!("{:.2}", d.temporal_sliding_mm.mean), format!("{:.2}", d.temporal_texture_flow_texels.mean))
        });
        t.push_str(&format!(
            "| {name} | {sliding} | {flow} | {:.2} | {:.4} |\n",
            r.held_out.avatar.psnr_db, r.held_out.avatar.ssim
        ));
    }
    Ok(t)
}

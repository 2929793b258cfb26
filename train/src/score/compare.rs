//! `twolayer compare`: the two-layer avatar against the single-layer baseline (Bagautdinov et al.
//! 2021, the paper's comparison) on the held-out frames of a synthetic capture, both **driven by
//! pose only** — each run's latent from its own temporal CNN over the same pose window, the
//! two-layer body from pose (its body network takes no latent) — and scored against the
//! capture's ground truth (`CAPTURE/gt`), posed, in mm:
//!
//! * **clothing region → true garment surface**: the two-layer avatar's clothing layer; the
//!   single layer's vertices in the clothing region (the body vertices the registration's
//!   clothing template was cut from, `garment_to_body`) — each vertex's distance to the closest
//!   point of the true garment.
//! * **body under the clothing → true body surface**: the two-layer avatar's inner layer at
//!   those vertices; the single layer cannot represent a body under its clothing, so what it is
//!   compared with is what it offers there — its own (clothed) surface.
//! * **jitter**: mean ‖x_{t+1} − 2x_t + x_{t−1}‖ of the clothing region over consecutive
//!   held-out frames, posed and unposed (relative to the body), next to the true garment's.
//! * **images**: each avatar rendered into every camera of the capture ([`crate::run::views`], the
//!   renderer's default depth falloff), PSNR and SSIM against the photos in the subject mask.
//!
//! Writes `OUT/compare.{md,json,png}`. Shard I of N (`twolayer compare --shard`: several seeds'
//! runs of each kind) scores a contiguous block of the runs into `OUT/compare.json`;
//! [`merge_comparison`] joins the shards into the tables the unsplit command writes.

use crate::fit::tcn::{TcnAvatar, dataset_poses, jitter, load_tcn, windows};
use crate::run::batcher::{AvatarBatcher, AvatarDataset, Split};
use crate::run::error::TrainError;
use crate::run::views::AvatarViews;
use crate::score::image_metrics::{psnr, ssim};
use crate::score::render::all_u8;
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::tensor::{Device, Tensor};
use data::capture::Capture;
use data::registered::RegisteredSequence;
use data::shard::Shard;
use geometry::Vec3;
use geometry::lbs::{inverse_lbs, skinning_transforms};
use geometry::mesh::TriMesh;
use geometry::skeleton::forward_kinematics;
use geometry::spatial::TriangleBvh;
use geometry::stats::Stat;
use models::render::{Rendered, RendererConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One run's scores on the held-out frames.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunScores {
    /// The run folder.
    pub run: PathBuf,
    /// "two-layer" or "single-layer".
    pub kind: String,
    /// The temporal CNN's window L.
    pub window: usize,
    /// Clothing-region vertices → the true garment surface (mm).
    pub clothing_error_mm: Stat,
    /// Inner layer (two-layer) or the clothed surface itself (single layer) under the clothing →
    /// the true body surface (mm).
    pub body_under_clothing_mm: Stat,
    /// Jitter of the posed clothing region: mean ‖x_{t+1} − 2x_t + x_{t−1}‖ over consecutive
    /// held-out frames (mm).
    pub jitter_mm: f64,
    /// The same, unposed (relative to the body) (mm).
    pub unposed_jitter_mm: f64,
    /// Renders against the photos in the subject mask, mean over (frame, camera) views.
    pub psnr_db: f64,
    /// Renders against the photos in the subject mask: mean SSIM over (frame, camera) views.
    pub ssim: f64,
    /// (frame, camera) views rendered and scored.
    pub views: usize,
}

/// `OUT/compare.json`: the two-layer avatar against the single-layer baseline on held-out frames,
/// both driven by pose only.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Comparison {
    /// The held-out capture frames.
    pub frames: Vec<usize>,
    /// Each run's scores.
    pub runs: Vec<RunScores>,
    /// The true garment's jitter over the same frames, posed and unposed.
    pub ground_truth_jitter_mm: f64,
    /// The true garment's unposed jitter over the same frames (mm).
    pub ground_truth_unposed_jitter_mm: f64,
    /// The shard scored (none: every run) and the runs of the whole command.
    #[serde(default)]
    pub shard: Option<Shard>,
    /// Runs of the whole command, over every shard.
    #[serde(default)]
    pub total_runs: usize,
}

/// The held-out clothing region of a run, posed and unposed per frame, and the inner layer there.
struct Predicted {
    capture_frames: Vec<usize>,
    clothing: Vec<Vec<Vec3>>,
    clothing_unposed: Vec<Vec<Vec3>>,
    body: Vec<Vec<Vec3>>,
    kind: &'static str,
    window: usize,
    /// Per (frame, camera): PSNR (dB) and SSIM.
    images: Vec<[f64; 2]>,
}

fn host(t: Tensor<3>) -> Vec<Vec3> {
    let v: Vec<f32> = t.into_data().try_to_vec().expect("f32");
    v.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
}

fn flat(v: &[Vec<Vec3>]) -> Vec<Vec<f32>> {
    v.iter().map(|f| f.iter().flat_map(|p| p.to_array()).collect()).collect()
}

/// Decodes a run's held-out frames from its temporal CNN's latents (window `window`, default the
/// run's `train.tcn.window`).
fn predict(run: &Path, window: Option<usize>, capture: &Capture, device: &Device) -> Result<Predicted, TrainError> {
    let (cfg, model, ds, ctx) = TcnAvatar::load(run, device)?;
    let window = window.unwrap_or(cfg.train.tcn.window);
    if let TcnAvatar::TwoLayer(m) = &model
        && m.body_encoder.is_some()
    {
        return Err(TrainError::invalid(
            &run.join("config.json"),
            "its body network takes a latent (model.body.use_latent): compare drives the body by pose alone",
        ));
    }
    let tcn = load_tcn(run, window, &cfg, device)?;
    crate::run::views::check_capture(&ds, capture)?;
    let views = AvatarViews::new(&ds, &RendererConfig::new(), device)?;
    let ds = Arc::new(ds);
    let poses = dataset_poses(&ds)?;
    let all = AvatarDataset::new(ds.clone(), Split::All);
    let camera0 = all.first_camera_items();
    let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
    let reg = &ds.registration;
    // The body vertices the clothing covers: where the registration cut its clothing template.
    let mut region: Vec<usize> = reg.garment_to_body.iter().map(|&b| b as usize).collect();
    region.sort_unstable();
    region.dedup();
    let pick = |v: Vec<Vec3>| region.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let kind = match &model {
        TcnAvatar::TwoLayer(_) => "two-layer",
        TcnAvatar::SingleLayer(_) => "single-layer",
    };
    let mut p = Predicted {
        capture_frames: vec![],
        clothing: vec![],
        clothing_unposed: vec![],
        body: vec![],
        kind,
        window,
        images: vec![],
    };
    let first = |t: Tensor<3>| host(t.narrow(0, 0, 1));
    for &f in &ds.manifest.validation_frames {
        let b = batcher.batch(vec![all.get(camera0[&f]).map_err(TrainError::sample)?], device);
        let z = tcn.forward(windows(&poses, &[f], window, poses[0].len(), device));
        let root_t = forward_kinematics(&reg.rig, &reg.poses[f]).rotations[0].transpose();
        let cf = reg.capture_frames[f];
        let (pose, face, tr, cameras) = (b.pose.clone(), b.face.clone(), b.joint_transforms.clone(), &capture.cameras);
        // Decoded once for every camera (the geometry does not depend on the view).
        let rendered = match &model {
            TcnAvatar::TwoLayer(m) => {
                let d = views.decode(m, &ctx, pose, face, None, z, tr, root_t, cameras);
                let geometry = d.output.clothing.decoded.geometry.clone().narrow(0, 0, 1);
                p.clothing.push(first(d.posed[1].clone()));
                p.clothing_unposed.push(host(ctx.geometry[1].unposed(geometry)));
                p.body.push(pick(first(d.posed[0].clone())));
                views.render(cameras, &d)
            }
            TcnAvatar::SingleLayer(m) => {
                let (posed, out, rendered) = views.render_single_layer(m, &ctx, pose, face, z, tr, root_t, cameras);
                let surface = pick(first(posed));
                p.clothing.push(surface.clone());
                p.clothing_unposed.push(pick(host(ctx.geometry[0].unposed(out.decoded.geometry.narrow(0, 0, 1)))));
                p.body.push(surface);
                rendered
            }
        };
        p.images.extend(image_scores(capture, cf, &rendered)?);
        p.capture_frames.push(cf);
    }
    Ok(p)
}

/// PSNR and SSIM of a render into every camera of the capture against capture frame `cf`'s
/// photos, in the subject mask (any label but background).
fn image_scores(capture: &Capture, cf: usize, rendered: &Rendered) -> Result<Vec<[f64; 2]>, TrainError> {
    let rgb = all_u8(rendered.image.clone());
    let mut at = 0;
    (0..capture.cameras.len())
        .map(|c| {
            let photo = capture.read_image(c, cf)?;
            let seg = capture.read_segmentation(c, cf)?;
            let (w, h) = (photo.width, photo.height);
            let mask: Vec<bool> = seg.data.iter().step_by(seg.channels).map(|&l| l != 0).collect();
            let view = &rgb[at..at + 3 * w * h];
            at += 3 * w * h;
            Ok([psnr(&photo.data, view, &mask), ssim(&photo.data, view, w, h, &mask)])
        })
        .collect()
}

/// Per vertex of every frame, the distance to the closest point of that frame's true surface.
fn distances(frames: &[Vec<Vec3>], truth: &[TriangleBvh]) -> Stat {
    let d: Vec<f32> =
        frames.iter().zip(truth).flat_map(|(v, t)| t.closest_points(v).into_iter().map(|h| h.distance)).collect();
    Stat::of(&d)
}

/// Scores `runs` (two-layer or single-layer, in any order) on their held-out frames against
/// `CAPTURE/gt`, or with `shard` only its contiguous block of them; writes
/// `out/compare.json`, and without a shard `out/compare.{md,png}` ([`write_comparison`]).
pub fn compare(
    runs: &[PathBuf],
    capture: &Path,
    window: Option<usize>,
    shard: Option<Shard>,
    out: &Path,
    device: &Device,
) -> Result<Comparison, TrainError> {
    let total_runs = runs.len();
    let runs = match shard {
        Some(s) if s.count > runs.len() => {
            return Err(TrainError::value("--shard", format!("{s}: {} shards for {} runs", s.count, runs.len())));
        }
        Some(s) => &runs[s.block(runs.len())],
        None => runs,
    };
    let gt_dir = capture.join("gt");
    if !gt_dir.join("registration.json").is_file() {
        return Err(TrainError::invalid(
            &gt_dir,
            "compare scores against a synthetic capture's ground truth, and this capture has none (no gt/registration.json)",
        ));
    }
    let gt = RegisteredSequence::open(&gt_dir)?;
    let cap = Capture::open(capture)?;
    let predicted = runs.iter().map(|r| predict(r, window, &cap, device)).collect::<Result<Vec<_>, _>>()?;
    let frames = predicted[0].capture_frames.clone();
    if let Some((r, _)) = runs.iter().zip(&predicted).find(|(_, p)| p.capture_frames != frames) {
        return Err(TrainError::invalid(
            r,
            format!(
                "its held-out frames differ from {}'s: build both datasets from one registration with one --validation-fraction",
                runs[0].display()
            ),
        ));
    }
    if let Some(&f) = frames.iter().find(|&&f| f >= gt.num_frames()) {
        return Err(TrainError::invalid(
            &gt_dir,
            format!("has {} frames, the runs hold out capture frame {f}", gt.num_frames()),
        ));
    }
    let surfaces = |read: fn(&RegisteredSequence, usize) -> data::Result<Vec<Vec3>>, faces: &[[u32; 3]]| {
        frames
            .iter()
            .map(|&f| Ok(TriangleBvh::new(&TriMesh::new(read(&gt, f)?, faces.to_vec()))))
            .collect::<Result<Vec<_>, TrainError>>()
    };
    let garment = surfaces(RegisteredSequence::garment_vertices, &gt.garment.mesh.faces)?;
    let body = surfaces(RegisteredSequence::body_vertices, &gt.body.mesh.faces)?;
    let truth_posed: Vec<Vec<Vec3>> = frames.iter().map(|&f| gt.garment_vertices(f)).collect::<Result<_, _>>()?;
    let truth_unposed: Vec<Vec<Vec3>> = frames
        .iter()
        .zip(&truth_posed)
        .map(|(&f, v)| {
            inverse_lbs(
                v,
                &gt.garment_weights,
                &skinning_transforms(&gt.rig, &forward_kinematics(&gt.rig, &gt.poses[f])),
            )
        })
        .collect();
    let scores: Vec<RunScores> = runs
        .iter()
        .zip(&predicted)
        .map(|(run, p)| RunScores {
            run: run.clone(),
            kind: p.kind.to_string(),
            window: p.window,
            clothing_error_mm: distances(&p.clothing, &garment),
            body_under_clothing_mm: distances(&p.body, &body),
            jitter_mm: jitter(&flat(&p.clothing)),
            unposed_jitter_mm: jitter(&flat(&p.clothing_unposed)),
            psnr_db: p.images.iter().map(|v| v[0]).sum::<f64>() / p.images.len() as f64,
            ssim: p.images.iter().map(|v| v[1]).sum::<f64>() / p.images.len() as f64,
            views: p.images.len(),
        })
        .collect();
    let c = Comparison {
        frames,
        runs: scores,
        ground_truth_jitter_mm: jitter(&flat(&truth_posed)),
        ground_truth_unposed_jitter_mm: jitter(&flat(&truth_unposed)),
        shard,
        total_runs,
    };
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    crate::run::folder::write_json(&out.join("compare.json"), &c)?;
    if shard.is_none() {
        write_comparison(&c, out)?;
    }
    Ok(c)
}

/// Joins the output folders of `compare --shard` (every shard of one task once,
/// `data::shard::check_shards`) into `out`: what the unsplit command writes.
pub fn merge_comparison(
    parts: &[PathBuf],
    out: impl Into<data::staging::OutputPath>,
) -> Result<Comparison, TrainError> {
    let shards = crate::run::shards::read_shards(parts, "compare.json", |c: &Comparison| c.shard)?;
    let (first_dir, first) = &shards[0];
    for (dir, c) in &shards {
        if c.frames != first.frames {
            return Err(TrainError::invalid(dir, format!("its held-out frames differ from {}'s", first_dir.display())));
        }
    }
    let runs: Vec<RunScores> = shards.iter().flat_map(|(_, c)| c.runs.clone()).collect();
    if runs.len() != first.total_runs {
        return Err(TrainError::invalid(
            first_dir,
            format!("the shards hold {} of the task's {} runs", runs.len(), first.total_runs),
        ));
    }
    let c = Comparison { runs, shard: None, ..first.clone() };
    crate::run::shards::write_merged(parts, &out.into(), |dir| {
        crate::run::folder::write_json(&dir.join("compare.json"), &c)?;
        write_comparison(&c, dir)
    })?;
    Ok(c)
}

/// `out/compare.md` (the table) and `out/compare.png` (bars).
pub fn write_comparison(c: &Comparison, out: &Path) -> Result<(), TrainError> {
    geometry::io::write_atomic(&out.join("compare.md"), markdown(c).as_bytes())?;
    let names = ["clothing error", "body under clothing", "posed jitter", "unposed jitter"];
    let series: Vec<(String, Vec<f64>)> = c
        .runs
        .iter()
        .map(|s| {
            let values =
                vec![s.clothing_error_mm.mean, s.body_under_clothing_mm.mean, s.jitter_mm, s.unposed_jitter_mm];
            (format!("{} (L = {})", s.kind, s.window), values)
        })
        .chain([(
            "ground truth".to_string(),
            vec![0.0, 0.0, c.ground_truth_jitter_mm, c.ground_truth_unposed_jitter_mm],
        )])
        .collect();
    let series: Vec<(&str, Vec<f64>)> = series.iter().map(|(n, v)| (n.as_str(), v.clone())).collect();
    crate::score::plot::plot_bars(
        &format!("two layers vs one: {} held-out frames, driven by pose", c.frames.len()),
        &names.map(String::from),
        "measure (vs the capture's ground truth)",
        &series,
        None,
        "mm",
        &out.join("compare.png"),
    )?;
    Ok(())
}

/// The comparison as a Markdown table, one column per run.
pub fn markdown(c: &Comparison) -> String {
    let (first, last) = (c.frames.first().copied().unwrap_or(0), c.frames.last().copied().unwrap_or(0));
    let mut s = format!(
        "# Two layers vs one (seed §3's comparison)\n\n{} held-out capture frames ({first}–{last}), every model driven by pose only (its temporal CNN over the pose window); geometry posed, mm, against the capture's ground truth; images rendered into the capture's {} cameras, PSNR / SSIM in the subject mask. The clothing region is the body vertices the registration's clothing template was cut from. Under the clothing the single layer has no body: what is scored there is its own clothed surface.\n\n| measure |",
        c.frames.len(),
        c.runs.first().map_or(0, |r| r.views / c.frames.len().max(1))
    );
    for r in &c.runs {
        s += &format!(" {} (L = {}) |", r.kind, r.window);
    }
    s += " ground truth |\n|---|";
    s += &"---|".repeat(c.runs.len() + 1);
    s += "\n";
    let row = |name: &str, f: &dyn Fn(&RunScores) -> f64, truth: Option<f64>| {
        let digits = if name.contains("SSIM") { 4 } else { 2 };
        let mut line = format!("| {name} |");
        for r in &c.runs {
            line += &format!(" {:.digits$} |", f(r));
        }
        line += &truth.map_or(" — |".to_string(), |t| format!(" {t:.digits$} |"));
        line + "\n"
    };
    s += &row("clothing region → true garment, mean", &|r| r.clothing_error_mm.mean, None);
    s += &row("clothing region → true garment, p95", &|r| r.clothing_error_mm.p95, None);
    s += &row("body under the clothing → true body, mean", &|r| r.body_under_clothing_mm.mean, None);
    s += &row("body under the clothing → true body, p95", &|r| r.body_under_clothing_mm.p95, None);
    s += &row("jitter of the clothing, posed", &|r| r.jitter_mm, Some(c.ground_truth_jitter_mm));
    s += &row("jitter of the clothing, unposed", &|r| r.unposed_jitter_mm, Some(c.ground_truth_unposed_jitter_mm));
    s += &row("renders vs photos: PSNR (dB)", &|r| r.psnr_db, None);
    s += &row("renders vs photos: SSIM", &|r| r.ssim, None);
    s += "\nRuns:";
    for r in &c.runs {
        s += &format!(" `{}` ({});", r.run.display(), r.kind);
    }
    s.pop();
    s + ".\n"
}

//! `twolayer render`: the trained avatar's appearance seen through the capture's cameras, scored
//! against the captured photos.
//!
//! Per dataset frame: the body is decoded from pose + face, the clothing from its encoder (μ of
//! the frame's geometry and mean-view texture: reconstruction) or from the temporal CNN (the
//! window of poses only); both layers are posed by LBS with the frame's joint transforms, each
//! camera gets its own view-dependent texture and shadow, and [`models::render`] draws both
//! layers (Eq. 4, depth falloff `c`) into the camera ([`crate::run::views`]). The **baseline** renders
//! the frame's registered geometry with its mean-view unwrapped texture, so the numbers have
//! a reference. The **forced** row — the avatar's chain with its inputs forced to the truth — in
//! the dataset's cameras only: the avatar's own last step ([`models::avatar::finish`],
//! `denorm(texture + residual) × shadow` with the run's texture statistics) driven by the view's
//! training target — the texture unwrapped from that camera (z-scored by the batcher, the
//! mean-view texture on the texels that camera did not see), zero residual, shadow 1 (the photos'
//! shading is in the unwrapped texture) — on the registered geometry. It is what a network that
//! reproduced its training targets exactly would score; a render-time path that differed from
//! training (statistics, shadow order) would show as colours off here.
//!
//! Writes, per frame and camera, `DIR/<frame>_<camera>.png`: captured | rendered | |error| heat
//! map (mean over channels, black 0 → red → yellow → white ≥ 64 of 255), and the same strip of
//! the baseline, the ceiling and the forced row (`_baseline`, `_ceiling`, `_forced.png`); and
//! `DIR/report.{json,md}`: PSNR and SSIM ([`crate::score::image_metrics`]) inside the subject
//! mask (the capture's segmentation, any label but background), per camera and overall, for
//! training and held-out frames, for each row; the report keeps every view's scores, from which
//! the summaries are made ([`summarise`]).
//!
//! Shard I of N (`twolayer render --shard`, docs/scale.md) renders a contiguous block
//! ([`Shard::block`]) of the (frame, camera) views in frame-major order; [`merge`] joins the
//! shards' folders into the report (and strips) the unsplit command writes.

use crate::fit::tcn::{dataset_poses, load_tcn};
use crate::run::batcher::{AvatarBatcher, AvatarDataset, Split, pose_window};
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use crate::run::folder::load_trained;
use crate::run::views::{AvatarViews, check_capture};
use crate::score::ceiling::Ceiling;
use crate::score::image_metrics::{psnr, ssim};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::tensor::{Device, Tensor, TensorData};
use data::capture::Capture;
use data::dataset::UvDataset;
use data::frames::FrameRange;
use data::image::Image8;
use data::shard::Shard;
use data::staging::{OutputPath, Staged};
use geometry::camera::Camera;
use models::render::{Rendered, RendererConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What drives the clothing layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LatentSource {
    /// The clothing encoder's μ of the frame (reconstruction).
    Encoder,
    /// The temporal CNN from the window of recent poses (animation by pose only).
    Tcn,
}

impl std::str::FromStr for LatentSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "encoder" => Ok(LatentSource::Encoder),
            "tcn" => Ok(LatentSource::Tcn),
            _ => Err(format!("unknown driver '{s}': use encoder or tcn")),
        }
    }
}

/// How `twolayer render` runs: which frames and cameras, the clothing's driver, the renderer and
/// the outputs.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Dataset frames (default: every held-out frame and as many training frames, evenly spaced).
    pub frames: Option<FrameRange>,
    /// Capture camera names (default: all).
    pub cameras: Option<Vec<String>>,
    /// What drives the clothing layer: its encoder or the temporal CNN.
    pub driver: LatentSource,
    /// Temporal CNN window (default: the run config's `train.tcn.window`).
    pub window: Option<usize>,
    /// The renderer's settings (Eq. 4's depth falloff, antialiasing, supersampling).
    pub renderer: RendererConfig,
    /// Write the per-view PNG strips (the report is always written).
    pub images: bool,
    /// Also score the ceiling ([`crate::score::ceiling`]) when the capture has a ground truth.
    pub ceiling: bool,
    /// Texels per side of the ceiling's true textures (default: the dataset's texture size).
    pub ceiling_size: Option<usize>,
    /// Render only this shard's block of the (frame, camera) views.
    pub shard: Option<Shard>,
}

/// Means over `views` views (NaN, written `null`, over none).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Scores {
    /// Views scored.
    pub views: usize,
    /// Mean PSNR over the views in the subject mask (dB, peak 255).
    #[serde(deserialize_with = "null_as_nan")]
    pub psnr_db: f64,
    /// Mean SSIM over the views in the subject mask.
    #[serde(deserialize_with = "null_as_nan")]
    pub ssim: f64,
    /// Intersection over union of the rendered coverage (> ½) and the subject mask.
    #[serde(deserialize_with = "null_as_nan")]
    pub mask_iou: f64,
}

/// A number, or NaN where JSON has `null` (serde_json writes NaN so).
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The scores of one split of the frames (training or held-out), overall and per camera.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SplitReport {
    /// The dataset frames of the split rendered.
    pub frames: Vec<usize>,
    /// The avatar's renders.
    pub avatar: Scores,
    /// The baseline's renders: the registered geometry with the frame's mean-view unwrapped
    /// texture.
    pub baseline: Scores,
    /// The true geometry and true textures drawn by the same renderer (synthetic captures only).
    pub ceiling: Option<Scores>,
    /// The avatar's chain forced to the dataset's targets (module doc), over the views in the
    /// dataset's cameras (none when no such view was rendered).
    #[serde(default)]
    pub forced: Option<Scores>,
    /// Per camera name.
    pub avatar_per_camera: BTreeMap<String, Scores>,
    /// The baseline's, per camera name.
    pub baseline_per_camera: BTreeMap<String, Scores>,
    /// The ceiling's, per camera name (empty without a ground truth).
    pub ceiling_per_camera: BTreeMap<String, Scores>,
    /// The forced chain's, per dataset camera name.
    #[serde(default)]
    pub forced_per_camera: BTreeMap<String, Scores>,
}

/// One view's scores: `[PSNR, SSIM, mask IoU]` of the avatar, the baseline and (with a ground
/// truth) the ceiling.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ViewScores {
    /// Dataset frame.
    pub frame: usize,
    /// Whether the frame is held out (a validation frame).
    pub held_out: bool,
    /// The capture camera's name.
    pub camera: String,
    /// `[PSNR (dB), SSIM, mask IoU]` of the avatar, the baseline and (with a ground truth) the
    /// ceiling, in that order.
    pub scores: Vec<[f64; 3]>,
    /// The forced chain's `[PSNR, SSIM, mask IoU]` (a view in one of the dataset's cameras).
    #[serde(default)]
    pub forced: Option<[f64; 3]>,
}

/// `DIR/report.json` of `twolayer render`: the avatar's and the baseline's image scores against the
/// photos.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RenderReport {
    /// What drove the clothing layer.
    pub driver: LatentSource,
    /// The capture cameras rendered into.
    pub cameras: Vec<String>,
    /// The cameras whose unwrapped textures the networks were trained on (the others are novel
    /// views).
    pub trained_cameras: Vec<String>,
    /// Eq. 4's depth falloff c of the renderer (mm).
    pub depth_falloff_mm: f64,
    /// Texels per side of the ceiling's textures (none without a ground truth).
    pub ceiling_size: Option<usize>,
    /// Scores on the training frames.
    pub training: SplitReport,
    /// Scores on the held-out frames.
    pub held_out: SplitReport,
    /// The shard rendered (none: every view).
    pub shard: Option<Shard>,
    /// Views of the whole command, every shard's.
    pub total_views: usize,
    /// Every view rendered, in frame-major order.
    pub views: Vec<ViewScores>,
    /// Wall-clock seconds of the render (the shards' sum when merged).
    pub seconds: f64,
}

/// Running means of PSNR and SSIM.
#[derive(Default)]
struct Acc {
    n: usize,
    sums: [f64; 3],
}

impl Acc {
    fn add(&mut self, v: [f64; 3]) {
        self.n += 1;
        (0..3).for_each(|k| self.sums[k] += v[k]);
    }
    fn scores(&self) -> Scores {
        let [psnr_db, ssim, mask_iou] = self.sums.map(|s| if self.n == 0 { f64::NAN } else { s / self.n as f64 });
        Scores { views: self.n, psnr_db, ssim, mask_iou }
    }
}

fn iou(coverage: &[f32], mask: &[bool]) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&c, &m) in coverage.iter().zip(mask) {
        let r = c > 0.5;
        inter += (r && m) as usize;
        union += (r || m) as usize;
    }
    if union == 0 { 1.0 } else { inter as f64 / union as f64 }
}

/// The training and held-out summaries of `views` (in their order: the running means are
/// summed in it), with the ceiling's when `ceiling`.
pub fn summarise(views: &[ViewScores], ceiling: bool) -> [SplitReport; 2] {
    // Avatar, baseline, ceiling, forced.
    let mut all: [[Acc; 4]; 2] = Default::default();
    let mut per_camera: [[BTreeMap<String, Acc>; 4]; 2] = Default::default();
    let mut frames: [Vec<usize>; 2] = Default::default();
    for v in views {
        let s = v.held_out as usize;
        if frames[s].last() != Some(&v.frame) {
            frames[s].push(v.frame);
        }
        for (method, score) in v.scores.iter().enumerate().chain(v.forced.iter().map(|f| (3, f))) {
            all[s][method].add(*score);
            per_camera[s][method].entry(v.camera.clone()).or_default().add(*score);
        }
    }
    let cams = |s: usize, method: usize| -> BTreeMap<String, Scores> {
        per_camera[s][method].iter().map(|(k, a)| (k.clone(), a.scores())).collect()
    };
    [0, 1].map(|s| SplitReport {
        frames: std::mem::take(&mut frames[s]),
        avatar: all[s][0].scores(),
        baseline: all[s][1].scores(),
        ceiling: ceiling.then(|| all[s][2].scores()),
        avatar_per_camera: cams(s, 0),
        baseline_per_camera: cams(s, 1),
        ceiling_per_camera: cams(s, 2),
        forced: (all[s][3].n > 0).then(|| all[s][3].scores()),
        forced_per_camera: cams(s, 3),
    })
}

/// The frames to render: the requested dataset frames, each marked held out or not.
fn pick_frames(ds: &UvDataset, range: Option<&FrameRange>) -> Result<Vec<(usize, bool)>, TrainError> {
    let m = &ds.manifest;
    let held = |f: usize| m.validation_frames.contains(&f);
    match range {
        Some(r) => {
            let frames = r.frames(m.frames.len()).map_err(|e| {
                TrainError::value(
                    "--frames",
                    format!("{r}: {e} (the dataset {} has frames 0..{})", ds.root.display(), m.frames.len()),
                )
            })?;
            Ok(frames.into_iter().map(|f| (f, held(f))).collect())
        }
        None => {
            let v = &m.validation_frames;
            let t = &m.train_frames;
            let k = v.len().min(t.len()).max(1);
            let train: Vec<usize> = crate::fit::trainer::spread(t.len(), k).into_iter().map(|i| t[i]).collect();
            Ok(train.into_iter().map(|f| (f, false)).chain(v.iter().map(|&f| (f, true))).collect())
        }
    }
}

fn pick_cameras(capture: &Capture, names: Option<&[String]>) -> Result<Vec<usize>, TrainError> {
    let all: Vec<&str> = capture.cameras.iter().map(|c| c.name.as_str()).collect();
    match names {
        None => Ok((0..all.len()).collect()),
        Some(names) => names
            .iter()
            .map(|n| {
                all.iter().position(|c| c == n).ok_or_else(|| {
                    TrainError::value(
                        "--cameras",
                        format!(
                            "'{n}' is not a camera of {} (it has {})",
                            capture.root.join("cameras.json").display(),
                            all.join(", ")
                        ),
                    )
                })
            })
            .collect(),
    }
}

fn host(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32")
}

/// `[B, C, H, W]` (0–255 units) → per sample, interleaved 8-bit, samples one after another.
pub(crate) fn all_u8(t: Tensor<4>) -> Vec<u8> {
    let [b, c, h, w] = t.dims();
    let v = host(t);
    let n = h * w;
    (0..b * n * c)
        .map(|j| {
            let (s, j) = (j / (n * c), j % (n * c));
            v[s * c * n + (j % c) * n + j / c].round().clamp(0.0, 255.0) as u8
        })
        .collect()
}

fn heat(err: f32) -> [u8; 3] {
    let t = (err / 64.0).clamp(0.0, 1.0) * 3.0;
    [t.min(1.0), (t - 1.0).clamp(0.0, 1.0), (t - 2.0).clamp(0.0, 1.0)].map(|v| (v * 255.0).round() as u8)
}

/// captured | rendered | |error| side by side.
fn strip(captured: &Image8, rendered: &[u8]) -> Image8 {
    let (w, h) = (captured.width, captured.height);
    let mut out = Image8::new(3 * w, h, 3);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let (c, r) = (&captured.data[3 * i..3 * i + 3], &rendered[3 * i..3 * i + 3]);
            let e = (0..3).map(|k| (c[k] as f32 - r[k] as f32).abs()).sum::<f32>() / 3.0;
            for (panel, px) in [[c[0], c[1], c[2]], [r[0], r[1], r[2]], heat(e)].into_iter().enumerate() {
                let o = 3 * (y * 3 * w + panel * w + x);
                out.data[o..o + 3].copy_from_slice(&px);
            }
        }
    }
    out
}

/// Renders the run's avatar (and the baseline) into the capture's cameras; see the module doc.
///
/// ~140 lines: per frame, the decode, the avatar's, the baseline's (the ceiling's) and the forced
/// row's renders and their scores.
pub fn render_run(
    run: &Path,
    capture_dir: &Path,
    out: impl Into<OutputPath>,
    opts: &RenderOptions,
    device: &Device,
) -> Result<RenderReport, TrainError> {
    let timer = std::time::Instant::now();
    let out = out.into();
    // Refused before the work starts, and written whole or not at all (`data::staging`).
    data::staging::check_replaceable(&out, "render", &[run, capture_dir])?;
    let (cfg, model, ds, ctx) = load_trained(run, device)?;
    let capture = Capture::open(capture_dir)?;
    check_capture(&ds, &capture)?;
    let frames = pick_frames(&ds, opts.frames.as_ref())?;
    let cams = pick_cameras(&capture, opts.cameras.as_deref())?;
    let window = opts.window.unwrap_or(cfg.train.tcn.window);
    let tcn = pose_driver(run, &cfg, &model, opts.driver, window, device)?;
    let ds = Arc::new(ds);
    let reg = &ds.registration;
    let m = &ds.manifest;
    let set = AvatarDataset::new(ds.clone(), Split::All);
    let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
    // The sample of dataset frame `f` in the manifest's camera `c`.
    let item_of = |f: usize, c: usize| -> Result<_, TrainError> {
        let i = set.items().iter().position(|&s| s == (f, c)).expect("every dataset frame has every dataset camera");
        set.get(i).map_err(TrainError::sample)
    };
    // Pose vectors of every dataset frame, for the temporal CNN's windows.
    let poses = if tcn.is_some() { dataset_poses(&ds)? } else { Vec::new() };
    let views = AvatarViews::new(&ds, &opts.renderer, device)?;
    let cameras: Vec<Camera> = cams.iter().map(|&c| capture.cameras[c].clone()).collect();
    let ceiling_size = opts.ceiling_size.unwrap_or(m.texture_size);
    let ceiling = match opts.ceiling {
        true => Ceiling::open(&capture, ceiling_size, &opts.renderer, device)?,
        false => None,
    };
    // This shard's views: a block of (frame, camera) in frame-major order.
    let total_views = frames.len() * cams.len();
    let mine = match opts.shard {
        Some(s) if s.count > total_views => {
            return Err(TrainError::value("--shard", format!("{s}: {} shards for {total_views} views", s.count)));
        }
        Some(s) => s.block(total_views),
        None => 0..total_views,
    };
    let mut rows = Vec::new();
    let staged = Staged::begin(&out, "render", &[run, capture_dir])?;
    let staging = staged.dir();
    for (fi, &(f, held_out)) in frames.iter().enumerate() {
        let here: Vec<usize> = (0..cams.len()).filter(|&k| mine.contains(&(fi * cams.len() + k))).collect();
        if here.is_empty() {
            continue;
        }
        let cams: Vec<usize> = here.iter().map(|&k| cams[k]).collect();
        let cameras: Vec<Camera> = here.iter().map(|&k| cameras[k].clone()).collect();
        let cf = reg.capture_frames.get(f).copied().unwrap_or(f);
        let item = item_of(f, 0)?;
        // The dataset's sample, once per camera (the baseline draws its registered geometry).
        let batch = batcher.batch(vec![item; cameras.len()], device);
        let pose = geometry::skeleton::forward_kinematics(&reg.rig, &reg.poses[f]);
        let root_t = pose.rotations[0].transpose();
        let latent = tcn.as_ref().map(|t| {
            let p = m.pose_dim;
            t.forward(Tensor::from_data(TensorData::new(pose_window(&poses, f, window), [1, window, p]), device))
        });
        let input = AvatarContext::input(&batch);
        let one2 = |t: &Tensor<2>| t.clone().narrow(0, 0, 1);
        let one4 = |t: &Tensor<4>| t.clone().narrow(0, 0, 1);
        let encode = |e: &models::encoder::Encoder, l: &models::avatar::LayerInput| {
            e.forward(one4(&l.geometry), one4(&l.texture)).mu
        };
        let body_latent = model.body_encoder.as_ref().map(|e| encode(e, &input.body));
        let clothing_latent = latent.unwrap_or_else(|| encode(&model.clothing_encoder, &input.clothing));
        let decoded = views.decode(
            &model,
            &ctx,
            one2(&input.pose),
            one2(&input.face),
            body_latent,
            clothing_latent,
            batch.joint_transforms.clone().narrow(0, 0, 1),
            root_t,
            &cameras,
        );
        let avatar = views.render(&cameras, &decoded);
        // Baseline: the registered geometry with the frame's mean-view texture, on the texels
        // some camera saw (unseen ones are black in the unwrapped mean).
        let targets = ctx.targets(&batch);
        let layer = |li: usize| {
            let l = &batch.layers[li];
            let posed = ctx.geometry[li].lbs.forward(targets[li].vertices.clone(), batch.joint_transforms.clone());
            let texture = ctx.textures[li].denormalise(l.texture_mean.clone());
            let seen = seen_by_some_camera(&texture) * views.uv_masks[li].clone();
            views.scene(li, posed, texture, Some(seen))
        };
        let baseline: Rendered = views.renderer.render(&cameras, &layer(0), Some(&layer(1)));
        let ceiling = ceiling.as_ref().map(|c| c.render(cf, &cameras, device)).transpose()?;
        let images: Vec<_> = [Some(&avatar), Some(&baseline), ceiling.as_ref()]
            .into_iter()
            .flatten()
            .map(|r| (all_u8(r.image.clone()), host(r.coverage.clone())))
            .collect();
        const NAMES: [&str; 3] = ["", "_baseline", "_ceiling"];
        let scored = score_views(&capture, &cams, &cameras, (f, cf), &images, &NAMES, opts.images, staging)?;
        // The forced chain in the views of the dataset's cameras.
        let trained: Vec<(usize, usize)> = cameras
            .iter()
            .enumerate()
            .filter_map(|(k, cam)| m.cameras.iter().position(|n| *n == cam.name).map(|d| (k, d)))
            .collect();
        let mut forced = vec![None; cameras.len()];
        if !trained.is_empty() {
            let items = trained.iter().map(|&(_, d)| item_of(f, d)).collect::<Result<Vec<_>, _>>()?;
            let sub: Vec<Camera> = trained.iter().map(|&(k, _)| cameras[k].clone()).collect();
            let sub_cams: Vec<usize> = trained.iter().map(|&(k, _)| cams[k]).collect();
            let r = render_forced(
                &views,
                &ctx,
                [model.body_texture, model.clothing_texture],
                &sub,
                &batcher.batch(items, device),
            );
            let images = [(all_u8(r.image), host(r.coverage))];
            let s = score_views(&capture, &sub_cams, &sub, (f, cf), &images, &["_forced"], opts.images, staging)?;
            for (&(k, _), s) in trained.iter().zip(s) {
                forced[k] = Some(s[0]);
            }
        }
        for ((cam, scores), forced) in cameras.iter().zip(scored).zip(forced) {
            rows.push(ViewScores { frame: f, held_out, camera: cam.name.clone(), scores, forced });
        }
    }
    let [training, held_out] = summarise(&rows, ceiling.is_some());
    let report = RenderReport {
        driver: opts.driver,
        cameras: cameras.iter().map(|c| c.name.clone()).collect(),
        trained_cameras: m.cameras.clone(),
        depth_falloff_mm: opts.renderer.depth_falloff_mm,
        ceiling_size: ceiling.is_some().then_some(ceiling_size),
        training,
        held_out,
        shard: opts.shard,
        total_views,
        views: rows,
        seconds: timer.elapsed().as_secs_f64(),
    };
    write_report(staging, &report)?;
    staged.commit()?;
    Ok(report)
}

fn write_report(dir: &Path, report: &RenderReport) -> Result<(), TrainError> {
    crate::run::folder::write_json(&dir.join("report.json"), report)?;
    geometry::io::write_atomic(&dir.join("report.md"), report_md(report).as_bytes())?;
    Ok(())
}

/// Joins the folders of `render --shard` (every shard of one task once, `data::shard::check_shards`)
/// into `out`: every view's strips, and the report the unsplit command writes (its views in the
/// same order, so the same means; `seconds` the shards' sum). Returns it.
pub fn merge(parts: &[PathBuf], out: impl Into<OutputPath>) -> Result<RenderReport, TrainError> {
    let reports = crate::run::shards::read_shards(parts, "report.json", |r: &RenderReport| r.shard)?;
    let (first_dir, first) = &reports[0];
    let views: Vec<ViewScores> = reports.iter().flat_map(|(_, r)| r.views.clone()).collect();
    if views.len() != first.total_views {
        return Err(TrainError::invalid(
            first_dir,
            format!("the shards hold {} views of the task's {}", views.len(), first.total_views),
        ));
    }
    let [training, held_out] = summarise(&views, first.ceiling_size.is_some());
    let report = RenderReport {
        training,
        held_out,
        shard: None,
        views,
        seconds: reports.iter().map(|(_, r)| r.seconds).sum(),
        ..first.clone()
    };
    crate::run::shards::write_merged(parts, &out.into(), |dir| {
        for (part, _) in &reports {
            for e in std::fs::read_dir(part).map_err(|e| TrainError::io(part, e))? {
                let path = e.map_err(|e| TrainError::io(part, e))?.path();
                if path.extension().is_some_and(|x| x == "png") {
                    let bytes = std::fs::read(&path).map_err(|e| TrainError::io(&path, e))?;
                    geometry::io::write_atomic(&dir.join(path.file_name().expect("a file")), &bytes)?;
                }
            }
        }
        write_report(dir, &report)
    })?;
    Ok(report)
}

/// The temporal CNN that drives the clothing by pose (`LatentSource::Tcn`), or none (`LatentSource::Encoder`).
fn pose_driver(
    run: &Path,
    cfg: &crate::run::config::TrainingConfig,
    model: &models::avatar::TwoLayerAvatar,
    driver: LatentSource,
    window: usize,
    device: &Device,
) -> Result<Option<models::tcn::TemporalCnn>, TrainError> {
    Ok(match driver {
        LatentSource::Encoder => None,
        LatentSource::Tcn => {
            if model.body_encoder.is_some() {
                return Err(TrainError::invalid(
                    &run.join("config.json"),
                    "the body decoder takes a latent; driving by pose only needs a pose-only body",
                ));
            }
            Some(load_tcn(run, window, cfg, device)?)
        }
    })
}

/// The forced row (module doc): a batch of one frame's samples in the dataset's cameras drawn
/// into those `cameras` by the avatar's last step ([`models::avatar::finish`] with the run's
/// texture `statistics`) from the samples' own targets, on the registered geometry.
fn render_forced(
    views: &AvatarViews,
    ctx: &AvatarContext,
    statistics: [models::avatar::TextureNormalisation; 2],
    cameras: &[Camera],
    batch: &crate::run::batcher::AvatarBatch,
) -> Rendered {
    let targets = ctx.targets(batch);
    let layer = |li: usize| {
        let l = &batch.layers[li];
        let [b, _, t, _] = l.texture.dims();
        let seen = l.visibility.clone();
        // The view's own unwrapped texture where it saw the texel, the mean-view one elsewhere
        // (Eq. 4 lets the body show through the clothing).
        let texture = l.texture.clone() * seen.clone() + l.texture_mean.clone() * (seen.clone().neg() + 1.0);
        let residual = texture.zeros_like();
        let decoded = models::decoder_trunk::DecoderOutput { geometry: l.geometry.clone(), texture, residual };
        let shadow = Tensor::<4>::ones([b, 1, t, t], &seen.device());
        let out = models::avatar::finish(decoded, shadow, None, statistics[li]);
        let mean_seen = seen_by_some_camera(&ctx.textures[li].denormalise(l.texture_mean.clone()));
        let mask = (mean_seen + seen).greater_elem(0.5).float() * views.uv_masks[li].clone();
        let posed = ctx.geometry[li].lbs.forward(targets[li].vertices.clone(), batch.joint_transforms.clone());
        views.scene(li, posed, out.final_texture, Some(mask))
    };
    views.renderer.render(cameras, &layer(0), Some(&layer(1)))
}

/// The texels of a frame's de-normalised mean-view texture `[B, 3, T, T]` (0–255) that some camera
/// saw, `[B, 1, T, T]` 0/1: the unwrapped mean is black on the others.
fn seen_by_some_camera(mean_view: &Tensor<4>) -> Tensor<4> {
    mean_view.clone().sum_dim(1).greater_elem(0.5).float()
}

/// PSNR, SSIM and mask IoU of renders (`images`: per method the cameras' RGB and coverage; the
/// avatar's, the baseline's, the ceiling's — or the forced row's) against frame `cf`'s photos in
/// every camera, in the subject mask; with `write_images`, the strips (photo | render | error) of
/// dataset frame `f` into `staging`, named `<frame>_<camera><names[method]>.png`.
#[allow(clippy::too_many_arguments)]
fn score_views(
    capture: &Capture,
    cams: &[usize],
    cameras: &[Camera],
    (f, cf): (usize, usize),
    images: &[(Vec<u8>, Vec<f32>)],
    names: &[&str],
    write_images: bool,
    staging: &Path,
) -> Result<Vec<Vec<[f64; 3]>>, TrainError> {
    cams.par_iter()
        .zip(cameras)
        .enumerate()
        .map(|(k, (&c, cam))| -> Result<Vec<[f64; 3]>, TrainError> {
            let photo = capture.read_image(c, cf)?;
            let seg = capture.read_segmentation(c, cf)?;
            let (w, h) = (cam.width as usize, cam.height as usize);
            if photo.channels != 3 || photo.width != w || photo.height != h {
                return Err(TrainError::invalid(
                    &capture.image_path(c, cf),
                    format!("{}×{}×{} image for a {w}×{h} RGB camera", photo.width, photo.height, photo.channels),
                ));
            }
            let mask: Vec<bool> = seg.data.iter().step_by(seg.channels).map(|&l| l != 0).collect();
            let mut v = vec![[0.0; 3]; images.len()];
            for (method, (rgb, cov)) in images.iter().enumerate() {
                let (rgb, cov) = (&rgb[k * 3 * w * h..(k + 1) * 3 * w * h], &cov[k * w * h..(k + 1) * w * h]);
                v[method] = [psnr(&photo.data, rgb, &mask), ssim(&photo.data, rgb, w, h, &mask), iou(cov, &mask)];
                if write_images {
                    let name = format!("{f:06}_{}{}.png", cam.name, names[method]);
                    strip(&photo, rgb).write(&staging.join(name))?;
                }
            }
            Ok(v)
        })
        .collect()
}

fn report_md(r: &RenderReport) -> String {
    let mut md = format!(
        "# Renders of the avatar (clothing from the {})\n\nPSNR (dB) and SSIM inside the subject mask; baseline: the registered geometry with the frame's mean-view texture. Depth falloff c = {} mm.\n\n| frames | views | avatar PSNR | avatar SSIM | avatar mask IoU | baseline PSNR | baseline SSIM | baseline mask IoU |{}\n|---|---|---|---|---|---|---|---|{}\n",
        if r.driver == LatentSource::Encoder { "encoder" } else { "temporal CNN" },
        r.depth_falloff_mm,
        r.ceiling_size.map_or(String::new(), |_| " ceiling PSNR | ceiling SSIM | ceiling mask IoU |".into()),
        if r.ceiling_size.is_some() { "---|---|---|" } else { "" }
    );

    for (name, s) in [("training", &r.training), ("held-out", &r.held_out)] {
        if s.avatar.views == 0 {
            continue;
        }
        md.push_str(&format!(
            "| {name} ({} frames) | {} | {:.2} | {:.4} | {:.4} | {:.2} | {:.4} | {:.4} |{}\n",
            s.frames.len(),
            s.avatar.views,
            s.avatar.psnr_db,
            s.avatar.ssim,
            s.avatar.mask_iou,
            s.baseline.psnr_db,
            s.baseline.ssim,
            s.baseline.mask_iou,
            s.ceiling
                .as_ref()
                .map_or(String::new(), |c| format!(" {:.2} | {:.4} | {:.4} |", c.psnr_db, c.ssim, c.mask_iou))
        ));
    }
    if [&r.training, &r.held_out].iter().any(|s| s.forced.is_some()) {
        md.push_str("\nForced chain: the avatar's last step, `denorm(texture + residual) × shadow`, driven by each view's training target (its unwrapped texture, zero residual, shadow 1) on the registered geometry, in the dataset's cameras; the avatar and the baseline in the same views beside it.\n\n| frames | views | forced PSNR | forced SSIM | avatar PSNR | baseline PSNR |\n|---|---|---|---|---|---|\n");
        for (name, s) in [("training", &r.training), ("held-out", &r.held_out)] {
            let Some(fc) = &s.forced else { continue };
            let within = |per: &BTreeMap<String, Scores>| {
                let (n, sum) = s
                    .forced_per_camera
                    .keys()
                    .filter_map(|c| per.get(c))
                    .fold((0, 0.0), |(n, sum), x| (n + x.views, sum + x.psnr_db * x.views as f64));
                sum / n as f64
            };
            md.push_str(&format!(
                "| {name} | {} | {:.2} | {:.4} | {:.2} | {:.2} |\n",
                fc.views,
                fc.psnr_db,
                fc.ssim,
                within(&s.avatar_per_camera),
                within(&s.baseline_per_camera)
            ));
        }
    }
    for (name, s) in [("training", &r.training), ("held-out", &r.held_out)] {
        if s.avatar.views == 0 {
            continue;
        }
        md.push_str(&format!(
            "\n## Per camera ({name} frames)\n\n| camera | trained on | avatar PSNR | avatar SSIM | baseline PSNR | baseline SSIM | forced PSNR |\n|---|---|---|---|---|---|---|\n"
        ));
        for (cam, a) in &s.avatar_per_camera {
            let b = &s.baseline_per_camera[cam];
            let trained = if r.trained_cameras.contains(cam) { "yes" } else { "no (novel view)" };
            let forced = s.forced_per_camera.get(cam).map_or("—".into(), |f| format!("{:.2}", f.psnr_db));
            md.push_str(&format!(
                "| {cam} | {trained} | {:.2} | {:.4} | {:.2} | {:.4} | {forced} |\n",
                a.psnr_db, a.ssim, b.psnr_db, b.ssim
            ));
        }
    }
    if let Some(s) = r.ceiling_size {
        md.push_str(&format!(
            "\nCeiling: the capture's true geometry with its true per-camera textures at {s}² (the synthetic image model evaluated per texel), drawn by the same renderer.\n"
        ));
    }
    md.push_str(&format!("\nCameras: {}. {:.1} s.\n", r.cameras.join(", "), r.seconds));
    md
}

//! `twolayer eval`: the trained avatar on held-out frames — per-layer geometry error of the posed
//! vertices (mean and 95th percentile, mm), texture error on visible texels (0…255 units), and
//! PNGs / OBJs of predictions next to the ground truth. Scored twice when the run has a temporal
//! CNN (for the config's window): with the clothing latent from the encoder (reconstruction)
//! and from the temporal CNN (driven by pose only). When the dataset's capture is on disk, also
//! the image metrics of textured renders of every 5th held-out frame in every capture camera
//! (PSNR / SSIM / mask IoU in the subject mask, [`crate::score::render`]), per driver, in
//! `RUN/eval/render_<driver>/`.

use crate::fit::tcn::{dataset_poses, load_tcn, tcn_dir, vertex_errors};
use crate::run::batcher::{AvatarBatcher, AvatarDataset, Split, pose_window};
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use crate::run::folder::load_trained;
use crate::score::render::{LatentSource, RenderOptions, render_run};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::tensor::{Device, Tensor, TensorData};
use data::dataset::LAYERS;
use data::frames::FrameRange;
use geometry::Vec3;
pub use geometry::stats::Stat;
use geometry::uv::{UvMap, write_png};
use models::render::RendererConfig;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// One layer's held-out scores.
#[derive(Clone, Debug, Serialize)]
pub struct LayerReport {
    /// Distance of each posed predicted vertex to the registered one, over the held-out frames
    /// (mm).
    pub geometry_error_mm: Stat,
    /// Mean absolute error of the final texture against the sample camera's unwrapped texture over
    /// its visible texels and channels (0–255 units).
    pub texture_error: f64,
}

/// `RUN/eval/report.json`: the trained avatar on the held-out frames.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// The held-out (validation) dataset frames scored.
    pub frames: Vec<usize>,
    /// (frame, camera) samples of the held-out frames.
    pub samples: usize,
    /// Encoder-driven clothing (reconstruction).
    pub layers: BTreeMap<String, LayerReport>,
    /// The temporal CNN's window and its pose-driven scores, when one is trained.
    pub pose_driven: Option<(usize, BTreeMap<String, LayerReport>)>,
    /// Held-out render scores per driver ("encoder", "tcn"), when the capture is on disk.
    pub images: BTreeMap<String, crate::score::render::Scores>,
    /// Why a part is missing (no temporal CNN, no capture).
    pub notes: Vec<String>,
}

fn planar_png(t: Tensor<4>, index: usize, mask: &[u8], path: &Path) -> Result<(), TrainError> {
    let [_, c, s, _] = t.dims();
    let v: Vec<f32> = t.slice([index..index + 1, 0..c, 0..s, 0..s]).into_data().try_to_vec().expect("f32");
    let map = UvMap::from_planar(&v, c, s, mask.iter().map(|&m| m != 0).collect());
    Ok(write_png(&map, path)?)
}

fn write_mesh(v: Tensor<3>, index: usize, faces: &[[u32; 3]], path: &Path) -> Result<(), TrainError> {
    let [_, n, _] = v.dims();
    let p: Vec<f32> = v.slice([index..index + 1, 0..n, 0..3]).into_data().try_to_vec().expect("f32");
    let pos: Vec<Vec3> = p.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect();
    Ok(geometry::obj::write_obj(path, &pos, faces, None)?)
}

/// Evaluates the run's last checkpoint on the dataset's validation frames; writes
/// `RUN/eval/{report.json, report.md}` and pictures of the first validation frame.
///
/// ~105 lines: per held-out frame, both drivers' decodes scored per layer.
pub fn evaluate(run: &Path, device: &Device) -> Result<EvalReport, TrainError> {
    let (cfg, model, ds, ctx) = load_trained(run, device)?;
    let ds = Arc::new(ds);
    let set = AvatarDataset::new(ds.clone(), Split::Validation);
    if set.is_empty() {
        return Err(TrainError::invalid(&ds.root, "the dataset has no validation frames"));
    }
    let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
    let out_dir = run.join("eval");
    let m = ds.manifest.clone();
    let mut notes = Vec::new();
    let window = cfg.train.tcn.window;
    let tcn = if tcn_dir(run, window).join("model.bpk").is_file() && model.body_encoder.is_none() {
        Some(load_tcn(run, window, &cfg, device)?)
    } else {
        notes.push(format!("no pose-driven scores: no temporal CNN for window {window} (twolayer train-tcn)"));
        None
    };
    // Pose vectors of every dataset frame, for the temporal CNN's windows.
    let poses = if tcn.is_some() { dataset_poses(&ds)? } else { Vec::new() };
    // Per driver (encoder, tcn) and layer: vertex errors and texture L1 sums.
    let mut geo_err = vec![[Vec::new(), Vec::new()]; 2];
    let mut tex_err = [[(0.0f64, 0.0f64); 2]; 2];
    let frames: Vec<usize> = m.validation_frames.clone();
    for (fi, &f) in frames.iter().enumerate() {
        let idx: Vec<usize> = (0..set.len()).filter(|&i| set.items()[i].0 == f).collect();
        let items = idx.iter().map(|&i| set.get(i).map_err(TrainError::sample)).collect::<Result<Vec<_>, _>>()?;
        let batch = batcher.batch(items, device);
        let input = AvatarContext::input(&batch);
        let mut outputs = vec![model.forward(input.clone(), None)];
        if let Some(t) = &tcn {
            let b = idx.len();
            let w = pose_window(&poses, f, window);
            let z = t.forward(Tensor::from_data(TensorData::new(w, [1, window, m.pose_dim]), device));
            let [_, c, h, ww] = z.dims();
            let (rays, ao) = (
                [input.body.rays.clone(), input.clothing.rays.clone()],
                [input.body.ao.clone(), input.clothing.ao.clone()],
            );
            outputs.push(model.decode(input.pose.clone(), input.face.clone(), None, z.expand([b, c, h, ww]), rays, ao));
        }
        let targets = ctx.targets(&batch);
        for (di, out) in outputs.iter().enumerate() {
            for (li, (lo, g)) in
                [(&out.body, &ctx.geometry[0]), (&out.clothing, &ctx.geometry[1])].into_iter().enumerate()
            {
                let pred = g.lbs.forward(g.unposed(lo.decoded.geometry.clone()), batch.joint_transforms.clone());
                let truth = g.lbs.forward(targets[li].vertices.clone(), batch.joint_transforms.clone());
                // Geometry does not depend on the camera: count the first sample of the frame.
                let [_, v, _] = pred.dims();
                geo_err[di][li].extend(vertex_errors(
                    pred.clone().slice([0..1, 0..v, 0..3]),
                    truth.clone().slice([0..1, 0..v, 0..3]),
                ));
                let target = lo.normalisation.denormalise(targets[li].texture.clone());
                let diff = ((lo.final_texture.clone() - target.clone()).abs() * targets[li].visible.clone()).sum();
                let vis = targets[li].visible.clone().sum().into_scalar::<f32>() as f64 * 3.0;
                tex_err[di][li].0 += diff.into_scalar::<f32>() as f64;
                tex_err[di][li].1 += vis;
                if fi == 0 && di == 0 {
                    let l = LAYERS[li];
                    let mask = &ds.constants[&format!("{l}.geometry_mask")].bytes;
                    let tmask = &ds.constants[&format!("{l}.texture_mask")].bytes;
                    planar_png(lo.decoded.geometry.clone(), 0, mask, &out_dir.join(format!("{l}_geometry_pred.png")))?;
                    planar_png(
                        batch_layer(&batch, li).geometry.clone(),
                        0,
                        mask,
                        &out_dir.join(format!("{l}_geometry_gt.png")),
                    )?;
                    planar_png(lo.final_texture.clone(), 0, tmask, &out_dir.join(format!("{l}_texture_pred.png")))?;
                    planar_png(target, 0, tmask, &out_dir.join(format!("{l}_texture_gt.png")))?;
                    let t = if li == 0 { &ds.registration.body } else { &ds.registration.garment };
                    write_mesh(pred, 0, &t.mesh.faces, &out_dir.join(format!("{l}_pred.obj")))?;
                    write_mesh(truth, 0, &t.mesh.faces, &out_dir.join(format!("{l}_gt.obj")))?;
                }
            }
        }
    }
    let layers_of = |di: usize| -> BTreeMap<String, LayerReport> {
        (0..2)
            .map(|li| {
                let r = LayerReport {
                    geometry_error_mm: Stat::of(&geo_err[di][li]),
                    texture_error: tex_err[di][li].0 / tex_err[di][li].1.max(1.0),
                };
                (LAYERS[li].to_string(), r)
            })
            .collect()
    };
    let images = image_scores(run, &m, &frames, tcn.is_some(), window, &out_dir, &mut notes, device)?;
    let report = EvalReport {
        frames,
        samples: set.len(),
        layers: layers_of(0),
        pose_driven: tcn.as_ref().map(|_| (window, layers_of(1))),
        images,
        notes,
    };
    crate::run::folder::write_json(&out_dir.join("report.json"), &report)?;
    let md = report_md(&report);
    geometry::io::write_atomic(&out_dir.join("report.md"), md.as_bytes())?;
    Ok(report)
}

/// `RUN/eval/report.md`: the geometry and texture table per driver and layer, the render scores.
fn report_md(report: &EvalReport) -> String {
    let mut md = String::from(
        "# Evaluation on held-out frames\n\n| clothing from | layer | geometry mean (mm) | geometry p95 (mm) | texture L1 (0–255) |\n|---|---|---|---|---|\n",
    );
    let mut rows = vec![("encoder (reconstruction)".to_string(), &report.layers)];
    if let Some((w, l)) = &report.pose_driven {
        rows.push((format!("temporal CNN, L = {w} (pose only)"), l));
    }
    for (driver, layers) in rows {
        for (l, r) in layers {
            md.push_str(&format!(
                "| {driver} | {l} | {:.2} | {:.2} | {:.2} |\n",
                r.geometry_error_mm.mean, r.geometry_error_mm.p95, r.texture_error
            ));
        }
    }
    if !report.images.is_empty() {
        md.push_str("\n| renders, clothing from | views | PSNR (dB) | SSIM | mask IoU |\n|---|---|---|---|---|\n");
        for (d, s) in &report.images {
            md.push_str(&format!("| {d} | {} | {:.2} | {:.4} | {:.4} |\n", s.views, s.psnr_db, s.ssim, s.mask_iou));
        }
    }
    md.push_str(&format!(
        "\nFrames {:?}, {} (frame, camera) samples; pictures of frame {} beside this file.\n",
        report.frames, report.samples, report.frames[0]
    ));
    for n in &report.notes {
        md.push_str(&format!("\n{n}.\n"));
    }
    md
}

/// Image metrics: renders of every 5th held-out frame into every capture camera, per driver (the
/// encoder, and the temporal CNN when there is one); a note instead when the capture is not on disk.
#[allow(clippy::too_many_arguments)]
fn image_scores(
    run: &Path,
    m: &data::dataset::Manifest,
    frames: &[usize],
    has_tcn: bool,
    window: usize,
    out_dir: &Path,
    notes: &mut Vec<String>,
    device: &Device,
) -> Result<BTreeMap<String, crate::score::render::Scores>, TrainError> {
    let mut images = BTreeMap::new();
    let capture = Path::new(&m.capture);
    if capture.join("capture.json").is_file() {
        let drivers: &[LatentSource] =
            if has_tcn { &[LatentSource::Encoder, LatentSource::Tcn] } else { &[LatentSource::Encoder] };
        for &driver in drivers {
            let opts = RenderOptions {
                frames: Some(FrameRange { start: frames[0], end: Some(frames[frames.len() - 1] + 1), step: 5 }),
                cameras: None,
                driver,
                window: Some(window),
                renderer: RendererConfig::new(),
                images: false,
                ceiling: false,
                ceiling_size: None,
                shard: None,
            };
            let name = if driver == LatentSource::Encoder { "encoder" } else { "tcn" };
            let r = render_run(run, capture, &out_dir.join(format!("render_{name}")), &opts, device)?;
            images.insert(name.to_string(), r.held_out.avatar);
        }
    } else {
        notes.push(format!("no image metrics: the dataset's capture {} is not on disk", capture.display()));
    }
    Ok(images)
}

fn batch_layer(b: &crate::run::batcher::AvatarBatch, li: usize) -> &crate::run::batcher::LayerBatch {
    &b.layers[li]
}

//! `twolayer eval`: the trained avatar on held-out frames — per-layer geometry error of the posed
//! vertices (mean and 95th percentile, mm), texture error on visible texels (0…255 units), and
//! PNGs / OBJs of predictions next to the ground truth.

use crate::context::AvatarContext;
use crate::trainer::{TrainError, load_trained};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::tensor::{Device, Tensor};
use data::dataset::LAYERS;
use data::dataset::batcher::{Split, TwoLayerBatcher, TwoLayerDataset};
use geometry::Vec3;
use geometry::uv::{UvMap, write_png};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

#[derive(Clone, Debug, Serialize)]
pub struct Stat {
    pub mean: f64,
    pub p95: f64,
}

pub fn stat(mut v: Vec<f64>) -> Stat {
    if v.is_empty() {
        return Stat { mean: f64::NAN, p95: f64::NAN };
    }
    v.sort_by(f64::total_cmp);
    Stat { mean: v.iter().sum::<f64>() / v.len() as f64, p95: v[((v.len() - 1) as f64 * 0.95).round() as usize] }
}

#[derive(Clone, Debug, Serialize)]
pub struct LayerReport {
    pub geometry_error_mm: Stat,
    pub texture_error: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub frames: Vec<usize>,
    pub samples: usize,
    pub layers: BTreeMap<String, LayerReport>,
}

/// Per-vertex distances between two `[B, V, 3]` tensors.
pub fn vertex_errors(a: Tensor<3>, b: Tensor<3>) -> Vec<f64> {
    let d: Vec<f32> = (a - b).square().sum_dim(2).sqrt().into_data().try_to_vec().expect("f32");
    d.into_iter().map(f64::from).collect()
}

fn planar_png(t: Tensor<4>, index: usize, mask: &[u8], path: &Path) -> Result<(), TrainError> {
    let [_, c, s, _] = t.dims();
    let v: Vec<f32> = t.slice([index..index + 1, 0..c, 0..s, 0..s]).into_data().try_to_vec().expect("f32");
    let map = UvMap::from_planar(&v, c, s, mask.iter().map(|&m| m != 0).collect());
    write_png(&map, path).map_err(|e| TrainError::Other(e.to_string()))
}

fn write_mesh(v: Tensor<3>, index: usize, faces: &[[u32; 3]], path: &Path) -> Result<(), TrainError> {
    let [_, n, _] = v.dims();
    let p: Vec<f32> = v.slice([index..index + 1, 0..n, 0..3]).into_data().try_to_vec().expect("f32");
    let pos: Vec<Vec3> = p.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect();
    geometry::obj::write_obj(path, &pos, faces, None).map_err(|e| TrainError::Other(e.to_string()))
}

/// Evaluates the run's last checkpoint on the dataset's validation frames; writes
/// `RUN/eval/{report.json, report.md}` and pictures of the first validation frame.
pub fn evaluate(run: &Path, device: &Device) -> Result<EvalReport, TrainError> {
    let (_cfg, model, ds, ctx) = load_trained(run, device)?;
    let ds = Arc::new(ds);
    let set = TwoLayerDataset::new(ds.clone(), Split::Validation);
    if set.is_empty() {
        return Err(TrainError::Other(format!("{}: the dataset has no validation frames", ds.root.display())));
    }
    let batcher = TwoLayerBatcher { shapes: ctx.shapes.clone() };
    let out_dir = run.join("eval");
    let m = ds.manifest.clone();
    let mut geo_err: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let mut tex_err = [(0.0f64, 0.0f64); 2];
    let frames: Vec<usize> = m.validation_frames.clone();
    for (fi, &f) in frames.iter().enumerate() {
        let idx: Vec<usize> = (0..set.len()).filter(|&i| set.items()[i].0 == f).collect();
        let items = idx
            .iter()
            .map(|&i| set.get(i).map_err(|e| TrainError::Other(e.to_string())))
            .collect::<Result<Vec<_>, _>>()?;
        let batch = batcher.batch(items, device);
        let out = model.forward(AvatarContext::input(&batch), None);
        let targets = ctx.targets(&batch);
        for (li, (lo, g)) in [(&out.body, &ctx.geometry[0]), (&out.clothing, &ctx.geometry[1])].into_iter().enumerate()
        {
            let pred = g.lbs.forward(g.unposed(lo.decoded.geometry.clone()), batch.joint_transforms.clone());
            let truth = g.lbs.forward(targets[li].vertices.clone(), batch.joint_transforms.clone());
            // Geometry does not depend on the camera: count the first sample of the frame.
            let [_, v, _] = pred.dims();
            geo_err[li]
                .extend(vertex_errors(pred.clone().slice([0..1, 0..v, 0..3]), truth.clone().slice([0..1, 0..v, 0..3])));
            let target = lo.normalisation.denormalise(targets[li].texture.clone());
            let diff = ((lo.final_texture.clone() - target.clone()).abs() * targets[li].visible.clone()).sum();
            let vis = targets[li].visible.clone().sum().into_scalar::<f32>() as f64 * 3.0;
            tex_err[li].0 += diff.into_scalar::<f32>() as f64;
            tex_err[li].1 += vis;
            if fi == 0 {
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
    let mut layers = BTreeMap::new();
    for li in 0..2 {
        layers.insert(
            LAYERS[li].to_string(),
            LayerReport {
                geometry_error_mm: stat(geo_err[li].clone()),
                texture_error: tex_err[li].0 / tex_err[li].1.max(1.0),
            },
        );
    }
    let report = EvalReport { frames, samples: set.len(), layers };
    crate::write_json(&out_dir.join("report.json"), &report)?;
    let mut md = String::from(
        "# Evaluation on held-out frames\n\n| layer | geometry mean (mm) | geometry p95 (mm) | texture L1 (0–255) |\n|---|---|---|---|\n",
    );
    for (l, r) in &report.layers {
        md.push_str(&format!(
            "| {l} | {:.2} | {:.2} | {:.2} |\n",
            r.geometry_error_mm.mean, r.geometry_error_mm.p95, r.texture_error
        ));
    }
    md.push_str(&format!(
        "\nFrames {:?}, {} (frame, camera) samples; pictures of frame {} beside this file.\n",
        report.frames, report.samples, report.frames[0]
    ));
    geometry::error::write_atomic(&out_dir.join("report.md"), md.as_bytes())
        .map_err(|e| TrainError::Other(e.to_string()))?;
    Ok(report)
}

fn batch_layer(b: &data::dataset::batcher::TwoLayerBatch, li: usize) -> &data::dataset::batcher::LayerBatch {
    if li == 0 { &b.body } else { &b.clothing }
}

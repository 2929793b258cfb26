//! `twolayer render`: the trained avatar's appearance seen through the capture's cameras, scored
//! against the captured photos.
//!
//! Per dataset frame: the body is decoded from pose + face, the clothing from its encoder (μ of
//! the frame's geometry and mean-view texture: reconstruction) or from the temporal CNN (the
//! window of poses only); both layers are posed by LBS with the frame's joint transforms; each
//! camera's final view-dependent texture `denorm(texture + residual) × shadow` is decoded with
//! that camera's view rays (computed like the dataset's: per texel, the ray from the camera
//! centre to the decoded posed surface, in the root joint's frame) and the shadow from the
//! ambient occlusion of the decoded geometry (both layers occluding, the dataset builder's
//! default 24 rays within 300 mm); then [`models::render`] draws both layers (Eq. 4, depth falloff
//! `c`) into the camera. The **baseline** renders the frame's registered geometry with its
//! mean-view unwrapped texture, so the numbers have a reference.
//!
//! Writes, per frame and camera, `DIR/<frame>_<camera>.png`: captured | rendered | |error| heat
//! map (mean over channels, black 0 → red → yellow → white ≥ 64 of 255), and the same strip of
//! the baseline, `DIR/<frame>_<camera>_baseline.png`; and `DIR/report.{json,md}`:
//! PSNR and SSIM ([`crate::image_metrics`]) inside the subject mask (the capture's segmentation,
//! any label but background), per camera and overall, for training and held-out frames, for the
//! avatar and for the baseline.

use crate::context::AvatarContext;
use crate::image_metrics::{psnr, ssim};
use crate::tcn::{load_tcn, tcn_dir};
use crate::trainer::{TrainError, load_trained};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::tensor::{Device, Tensor, TensorData};
use data::capture::Capture;
use data::dataset::batcher::{Split, TwoLayerBatch, TwoLayerBatcher, TwoLayerDataset, pose_window};
use data::dataset::{DatasetOptions, LAYERS, UvDataset};
use data::frames::FrameRange;
use data::image::Image8;
use geometry::Vec3;
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::spatial::{TriangleBvh, ambient_occlusion};
use geometry::uv::{UvMapping, UvRaster, to_uv};
use glam::Mat3;
use models::avatar::{AvatarOutput, TwoLayerAvatar};
use models::render::{LayerScene, RenderMesh, Rendered, Renderer, RendererConfig};
use serde::Serialize;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// What drives the clothing layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Driver {
    /// The clothing encoder's μ of the frame (reconstruction).
    Encoder,
    /// The temporal CNN from the window of recent poses (animation by pose only).
    Tcn,
}

impl std::str::FromStr for Driver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "encoder" => Ok(Driver::Encoder),
            "tcn" => Ok(Driver::Tcn),
            _ => Err(format!("unknown driver '{s}': use encoder or tcn")),
        }
    }
}

#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Dataset frames (default: every held-out frame and as many training frames, evenly spaced).
    pub frames: Option<FrameRange>,
    /// Capture camera names (default: all).
    pub cameras: Option<Vec<String>>,
    pub driver: Driver,
    /// Temporal CNN window (default: the run config's `train.tcn.window`).
    pub window: Option<usize>,
    pub renderer: RendererConfig,
    /// Write the per-view PNG strips (the report is always written).
    pub images: bool,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Scores {
    pub views: usize,
    pub psnr_db: f64,
    pub ssim: f64,
    /// Intersection over union of the rendered coverage (> ½) and the subject mask.
    pub mask_iou: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SplitReport {
    pub frames: Vec<usize>,
    pub avatar: Scores,
    pub baseline: Scores,
    /// Per camera name.
    pub avatar_per_camera: BTreeMap<String, Scores>,
    pub baseline_per_camera: BTreeMap<String, Scores>,
}

#[derive(Clone, Debug, Serialize)]
pub struct RenderReport {
    pub driver: Driver,
    pub cameras: Vec<String>,
    /// The cameras whose unwrapped textures the networks were trained on (the others are novel
    /// views).
    pub trained_cameras: Vec<String>,
    pub depth_falloff_mm: f64,
    pub training: SplitReport,
    pub held_out: SplitReport,
    pub seconds: f64,
}

fn other(e: impl std::fmt::Display) -> TrainError {
    TrainError::Other(e.to_string())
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

/// Per split (training, held-out), per method (avatar, baseline): overall and per camera.
#[derive(Default)]
struct Tally {
    all: [[Acc; 2]; 2],
    per_camera: [[BTreeMap<String, Acc>; 2]; 2],
}

/// The frames to render: the requested dataset frames, each marked held out or not.
fn pick_frames(ds: &UvDataset, range: Option<&FrameRange>) -> Result<Vec<(usize, bool)>, TrainError> {
    let m = &ds.manifest;
    let held = |f: usize| m.validation_frames.contains(&f);
    match range {
        Some(r) => {
            let frames = r.frames(m.frames.len()).map_err(|e| {
                TrainError::Other(format!(
                    "--frames {r}: {e} (the dataset {} has frames 0..{})",
                    ds.root.display(),
                    m.frames.len()
                ))
            })?;
            Ok(frames.into_iter().map(|f| (f, held(f))).collect())
        }
        None => {
            let v = &m.validation_frames;
            let t = &m.train_frames;
            let k = v.len().min(t.len()).max(1);
            let train: Vec<usize> = (0..k).map(|i| t[i * t.len() / k]).collect();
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
                    TrainError::Other(format!(
                        "--cameras: '{n}' is not a camera of {} (it has {})",
                        capture.root.join("cameras.json").display(),
                        all.join(", ")
                    ))
                })
            })
            .collect(),
    }
}

/// The capture must be the one the dataset was built from: same cameras.json (sha256).
fn check_capture(ds: &UvDataset, capture: &Capture) -> Result<(), TrainError> {
    let path = capture.root.join("cameras.json");
    let ours = data::hash::sha256_file(&path).map_err(other)?;
    match ds.manifest.hashes.get("cameras.json") {
        Some(h) if *h != ours => Err(TrainError::Other(format!(
            "{}: does not match the dataset {} (its cameras.json had sha256 {h}, this one {ours})",
            path.display(),
            ds.root.display()
        ))),
        _ => Ok(()),
    }
}

/// Per texel of a `T × T` raster, the unit ray from the camera centre to the posed surface, in
/// the root joint's frame (`root_t` = the root's world rotation transposed): `[3, T, T]` planar,
/// zero on uncovered texels (as the dataset's view directions).
pub fn view_rays(raster: &UvRaster, faces: &[[u32; 3]], posed: &[Vec3], root_t: Mat3, camera: &Camera) -> Vec<f32> {
    let n = raster.width * raster.height;
    let mut out = vec![0.0; 3 * n];
    let eye = camera.centre();
    for i in 0..n {
        let f = raster.texel_face[i];
        if f == geometry::uv::NO_FACE {
            continue;
        }
        let (fv, b) = (faces[f as usize], raster.texel_bary[i]);
        let p: Vec3 = (0..3).map(|k| posed[fv[k] as usize] * b[k]).sum();
        let d = root_t * (p - eye).normalize();
        for k in 0..3 {
            out[k * n + i] = d[k];
        }
    }
    out
}

fn host_vertices(t: Tensor<3>) -> Vec<Vec3> {
    let v: Vec<f32> = t.into_data().try_into_vec::<f32>().expect("f32");
    v.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
}

fn host(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32")
}

/// `[B, C, H, W]` (0–255 units) → per sample, interleaved 8-bit, samples one after another.
fn all_u8(t: Tensor<4>) -> Vec<u8> {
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

/// The decoded avatar of one frame for `b` cameras (batch of identical samples but for the rays
/// and the clothing latent's source), with per-camera rays and AO from the decoded geometry.
struct FrameRender {
    output: AvatarOutput,
    posed: [Tensor<3>; 2],
}

#[allow(clippy::too_many_arguments)]
fn decode_frame(
    model: &TwoLayerAvatar,
    ctx: &AvatarContext,
    batch: &TwoLayerBatch,
    clothing_latent: Option<Tensor<4>>,
    cameras: &[Camera],
    rasters: &[UvMapping; 2],
    ao_maps: &[UvMapping; 2],
    faces: [&[[u32; 3]]; 2],
    root_t: Mat3,
) -> FrameRender {
    let device = batch.pose.device();
    let b = cameras.len();
    let input = AvatarContext::input(batch);
    let z_body =
        model.body_encoder.as_ref().map(|e| e.forward(input.body.geometry.clone(), input.body.texture.clone()).mu);
    let z_cloth = clothing_latent.unwrap_or_else(|| {
        model.clothing_encoder.forward(input.clothing.geometry.clone(), input.clothing.texture.clone()).mu
    });
    // Geometry does not depend on the view: decode it once, for one sample, with the dataset's rays.
    let one2 = |t: &Tensor<2>| t.clone().narrow(0, 0, 1);
    let one4 = |t: &Tensor<4>| t.clone().narrow(0, 0, 1);
    let first = model.decoder.forward(
        one2(&input.pose),
        one2(&input.face),
        z_body.as_ref().map(one4),
        one4(&z_cloth),
        one4(&input.body.rays),
        one4(&input.clothing.rays),
    );
    let pose_layer = |li: usize, g: Tensor<4>| {
        let lg = &ctx.geometry[li];
        lg.lbs.forward(lg.unposed(g), batch.joint_transforms.clone().narrow(0, 0, 1))
    };
    let posed = [pose_layer(0, first.body.geometry), pose_layer(1, first.clothing.geometry)];
    let meshes: Vec<TriMesh> =
        (0..2).map(|li| TriMesh::new(host_vertices(posed[li].clone()), faces[li].to_vec())).collect();
    let bvhs = [TriangleBvh::new(&meshes[0]), TriangleBvh::new(&meshes[1])];
    let opts = DatasetOptions::default();
    let rays_and_ao: Vec<(Tensor<4>, Tensor<4>)> = (0..2)
        .map(|li| {
            let raster = &rasters[li].raster;
            let t = raster.width;
            let rays: Vec<f32> =
                cameras.iter().flat_map(|c| view_rays(raster, faces[li], &meshes[li].positions, root_t, c)).collect();
            let normals = meshes[li].vertex_normals();
            let ao = ambient_occlusion(
                &[&bvhs[0], &bvhs[1]],
                &meshes[li].positions,
                &normals,
                opts.ao_rays,
                opts.ao_distance_mm,
                0.5,
            );
            let map = to_uv(&ao_maps[li], &ao, 1);
            let a = ao_maps[li].raster.width;
            let ao: Vec<f32> = (0..b).flat_map(|_| map.data.iter().copied()).collect();
            (
                Tensor::from_data(TensorData::new(rays, [b, 3, t, t]), &device),
                Tensor::from_data(TensorData::new(ao, [b, 1, a, a]), &device),
            )
        })
        .collect();
    let output = model.decode(
        input.pose,
        input.face,
        z_body,
        z_cloth,
        [rays_and_ao[0].0.clone(), rays_and_ao[1].0.clone()],
        [rays_and_ao[0].1.clone(), rays_and_ao[1].1.clone()],
    );
    let expand = |t: Tensor<3>| {
        let [_, v, _] = t.dims();
        t.expand([b, v, 3])
    };
    FrameRender { output, posed: posed.map(expand) }
}

fn scene<'a>(mesh: &'a RenderMesh, vertices: Tensor<3>, texture: Tensor<4>, texel_mask: Tensor<4>) -> LayerScene<'a> {
    LayerScene { mesh, vertices, texture, texel_mask: Some(texel_mask) }
}

/// Renders the run's avatar (and the baseline) into the capture's cameras; see the module doc.
pub fn render_run(
    run: &Path,
    capture_dir: &Path,
    out: &Path,
    opts: &RenderOptions,
    device: &Device,
) -> Result<RenderReport, TrainError> {
    let timer = std::time::Instant::now();
    let (cfg, model, ds, ctx) = load_trained(run, device)?;
    let capture = Capture::open(capture_dir)?;
    check_capture(&ds, &capture)?;
    let frames = pick_frames(&ds, opts.frames.as_ref())?;
    let cams = pick_cameras(&capture, opts.cameras.as_deref())?;
    let window = opts.window.unwrap_or(cfg.train.tcn.window);
    let tcn = match opts.driver {
        Driver::Encoder => None,
        Driver::Tcn => {
            if model.body_encoder.is_some() {
                return Err(TrainError::Other(format!(
                    "{}: the body decoder takes a latent; driving by pose only needs a pose-only body",
                    run.join("config.json").display()
                )));
            }
            let path = tcn_dir(run, window).join("model.bpk");
            if !path.is_file() {
                return Err(TrainError::Other(format!(
                    "{}: no temporal CNN for window {window} (run `twolayer train-tcn --run {} --window {window}`)",
                    path.display(),
                    run.display()
                )));
            }
            Some(load_tcn(run, window, &cfg, device)?)
        }
    };
    let ds = Arc::new(ds);
    let reg = &ds.registration;
    let m = &ds.manifest;
    let set = TwoLayerDataset::new(ds.clone(), Split::All);
    let batcher = TwoLayerBatcher { shapes: ctx.shapes.clone() };
    let item_of = |f: usize| -> Result<_, TrainError> {
        let i = set.items().iter().position(|&(ff, c)| ff == f && c == 0).expect("every dataset frame has camera 0");
        set.get(i).map_err(other)
    };
    // Pose vectors of every dataset frame, for the temporal CNN's windows.
    let poses: Vec<Vec<f32>> = if tcn.is_some() {
        (0..m.frames.len()).map(|f| item_of(f).map(|it| it.pose)).collect::<Result<_, _>>()?
    } else {
        Vec::new()
    };
    let templates = [&reg.body, &reg.garment];
    let faces = [templates[0].mesh.faces.as_slice(), templates[1].mesh.faces.as_slice()];
    let mapping = |li: usize, s: usize| {
        let t = templates[li];
        UvMapping::new(&t.mesh.faces, t.mesh.num_vertices(), &t.uv, s, s).map_err(other)
    };
    let rasters = [mapping(0, m.texture_size)?, mapping(1, m.texture_size)?];
    let ao_maps = [mapping(0, m.ao_size)?, mapping(1, m.ao_size)?];
    let meshes = templates.map(|t| RenderMesh::new(t.mesh.num_vertices(), &t.mesh.faces, &t.uv));
    // The texels inside the UV layout, `[1, 1, T, T]`.
    let uv_masks = LAYERS.map(|l| {
        let bytes = &ds.constants[&format!("{l}.texture_mask")].bytes;
        let v: Vec<f32> = bytes.iter().map(|&b| (b != 0) as u8 as f32).collect();
        Tensor::<4>::from_data(TensorData::new(v, [1, 1, m.texture_size, m.texture_size]), device)
    });
    let renderer: Renderer = opts.renderer.init();
    let cameras: Vec<Camera> = cams.iter().map(|&c| capture.cameras[c].clone()).collect();
    let mut tally = Tally::default();
    let staging = out.with_extension("partial");
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| TrainError::Other(format!("{}: {e}", staging.display())))?;
    }
    std::fs::create_dir_all(&staging).map_err(|e| TrainError::Other(format!("{}: {e}", staging.display())))?;
    for &(f, held_out) in &frames {
        let cf = reg.capture_frames.get(f).copied().unwrap_or(f);
        let item = item_of(f)?;
        let batch = batcher.batch(vec![item; cameras.len()], device);
        let pose = geometry::skeleton::forward_kinematics(&reg.rig, &reg.poses[f]);
        let root_t = pose.rotations[0].transpose();
        let latent = tcn.as_ref().map(|t| {
            let p = m.pose_dim;
            let w: Vec<f32> = (0..cameras.len()).flat_map(|_| pose_window(&poses, f, window)).collect();
            t.forward(Tensor::from_data(TensorData::new(w, [cameras.len(), window, p]), device))
        });
        let fr = decode_frame(&model, &ctx, &batch, latent, &cameras, &rasters, &ao_maps, faces, root_t);
        let avatar = renderer.render(
            &cameras,
            &scene(&meshes[0], fr.posed[0].clone(), fr.output.body.final_texture.clone(), uv_masks[0].clone()),
            Some(&scene(
                &meshes[1],
                fr.posed[1].clone(),
                fr.output.clothing.final_texture.clone(),
                uv_masks[1].clone(),
            )),
        );
        // Baseline: the registered geometry with the frame's mean-view texture, on the texels
        // some camera saw (unseen ones are black in the unwrapped mean).
        let targets = ctx.targets(&batch);
        let layer = |li: usize| {
            let l = if li == 0 { &batch.body } else { &batch.clothing };
            let posed = ctx.geometry[li].lbs.forward(targets[li].vertices.clone(), batch.joint_transforms.clone());
            let texture = ctx.textures[li].denormalise(l.texture_mean.clone());
            let seen = texture.clone().sum_dim(1).greater_elem(0.5).float() * uv_masks[li].clone();
            scene(&meshes[li], posed, texture, seen)
        };
        let baseline: Rendered = renderer.render(&cameras, &layer(0), Some(&layer(1)));
        let images = [&avatar, &baseline].map(|r| (all_u8(r.image.clone()), host(r.coverage.clone())));
        let split = held_out as usize;
        let scored: Vec<[[f64; 3]; 2]> = cams
            .par_iter()
            .zip(&cameras)
            .enumerate()
            .map(|(k, (&c, cam))| -> Result<[[f64; 3]; 2], TrainError> {
                let photo = capture.read_image(c, cf)?;
                let seg = capture.read_segmentation(c, cf)?;
                let (w, h) = (cam.width as usize, cam.height as usize);
                if photo.channels != 3 || photo.width != w || photo.height != h {
                    return Err(TrainError::Other(format!(
                        "{}: {}×{}×{} image for a {w}×{h} RGB camera",
                        capture.image_path(c, cf).display(),
                        photo.width,
                        photo.height,
                        photo.channels
                    )));
                }
                let mask: Vec<bool> = seg.data.iter().step_by(seg.channels).map(|&l| l != 0).collect();
                let mut v = [[0.0; 3]; 2];
                for (method, (rgb, cov)) in images.iter().enumerate() {
                    let (rgb, cov) = (&rgb[k * 3 * w * h..(k + 1) * 3 * w * h], &cov[k * w * h..(k + 1) * w * h]);
                    v[method] = [psnr(&photo.data, rgb, &mask), ssim(&photo.data, rgb, w, h, &mask), iou(cov, &mask)];
                    if opts.images {
                        let name = format!("{f:06}_{}{}.png", cam.name, ["", "_baseline"][method]);
                        strip(&photo, rgb).write(&staging.join(name))?;
                    }
                }
                Ok(v)
            })
            .collect::<Result<_, _>>()?;
        for (cam, v) in cameras.iter().zip(scored) {
            for method in 0..2 {
                tally.all[split][method].add(v[method]);
                tally.per_camera[split][method].entry(cam.name.clone()).or_default().add(v[method]);
            }
        }
    }
    let split = |s: usize| SplitReport {
        frames: frames.iter().filter(|(_, h)| *h as usize == s).map(|(f, _)| *f).collect(),
        avatar: tally.all[s][0].scores(),
        baseline: tally.all[s][1].scores(),
        avatar_per_camera: tally.per_camera[s][0].iter().map(|(k, a)| (k.clone(), a.scores())).collect(),
        baseline_per_camera: tally.per_camera[s][1].iter().map(|(k, a)| (k.clone(), a.scores())).collect(),
    };
    let report = RenderReport {
        driver: opts.driver,
        cameras: cameras.iter().map(|c| c.name.clone()).collect(),
        trained_cameras: m.cameras.clone(),
        depth_falloff_mm: opts.renderer.depth_falloff_mm,
        training: split(0),
        held_out: split(1),
        seconds: timer.elapsed().as_secs_f64(),
    };
    crate::write_json(&staging.join("report.json"), &report)?;
    geometry::error::write_atomic(&staging.join("report.md"), report_md(&report).as_bytes()).map_err(other)?;
    // Nothing half-written: the folder appears complete or not at all.
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| TrainError::Other(format!("{}: {e}", out.display())))?;
    }
    std::fs::rename(&staging, out).map_err(|e| TrainError::Other(format!("{}: {e}", out.display())))?;
    Ok(report)
}

fn report_md(r: &RenderReport) -> String {
    let mut md = format!(
        "# Renders of the avatar ({:?}-driven clothing)\n\nPSNR (dB) and SSIM inside the subject mask; baseline: the registered geometry with the frame's mean-view texture. Depth falloff c = {} mm.\n\n| frames | views | avatar PSNR | avatar SSIM | avatar mask IoU | baseline PSNR | baseline SSIM | baseline mask IoU |\n|---|---|---|---|---|---|---|---|\n",
        r.driver, r.depth_falloff_mm
    );
    for (name, s) in [("training", &r.training), ("held-out", &r.held_out)] {
        md.push_str(&format!(
            "| {name} ({} frames) | {} | {:.2} | {:.4} | {:.4} | {:.2} | {:.4} | {:.4} |\n",
            s.frames.len(),
            s.avatar.views,
            s.avatar.psnr_db,
            s.avatar.ssim,
            s.avatar.mask_iou,
            s.baseline.psnr_db,
            s.baseline.ssim,
            s.baseline.mask_iou
        ));
    }
    for (name, s) in [("training", &r.training), ("held-out", &r.held_out)] {
        if s.avatar.views == 0 {
            continue;
        }
        md.push_str(&format!(
            "\n## Per camera ({name} frames)\n\n| camera | trained on | avatar PSNR | avatar SSIM | baseline PSNR | baseline SSIM |\n|---|---|---|---|---|---|\n"
        ));
        for (cam, a) in &s.avatar_per_camera {
            let b = &s.baseline_per_camera[cam];
            let trained = if r.trained_cameras.contains(cam) { "yes" } else { "no (novel view)" };
            md.push_str(&format!(
                "| {cam} | {trained} | {:.2} | {:.4} | {:.2} | {:.4} |\n",
                a.psnr_db, a.ssim, b.psnr_db, b.ssim
            ));
        }
    }
    md.push_str(&format!("\nCameras: {}. {:.1} s.\n", r.cameras.join(", "), r.seconds));
    md
}

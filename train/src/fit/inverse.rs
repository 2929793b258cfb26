//! Inverse rendering with the two-layer representation (the main paper's §5.3; seed §2.1): the
//! trained avatar — body network and clothing VAE together — fine-tuned through the
//! differentiable renderer ([`models::render`]) on the captured photos, with Eq. 3 in the
//! project's reading ([`models::inverse_loss`]) and Eq. 4's depth falloff `c`.
//!
//! Per iteration, `inverse_rendering.batch_size` (frame, camera) samples of the dataset's
//! training frames and cameras (the capture's other cameras stay novel views) are decoded like in
//! training (the clothing latent sampled from the encoder with the seed's noise, the sample
//! camera's view rays and AO from the dataset), both layers are posed by LBS with the frame's joint
//! transforms and drawn into the sample's camera, and Eq. 3 compares the composite with the photo
//! and each layer's coverage with the segmentation (label `upper_clothing` for the clothing, any
//! label but background for the subject). Photos and cameras are downsampled by
//! `inverse_rendering.image_scale` (box filter; the masks become covered fractions).
//!
//! `RUN/inverse/` is a run folder in its own right (config.json, dataset.txt, metrics.csv,
//! plots, checkpoints), so `twolayer render --run RUN/inverse` scores the fine-tuned avatar.

use crate::fit::optimise::{LoopSettings, Progress, StepLoss, TrainSummary, optimise};
use crate::fit::trainer::batch_indices;
use crate::run::backend::Backend;
use crate::run::batcher::{AvatarBatcher, AvatarDataset, Split};
use crate::run::config::{InverseRenderingConfig, OptimizerConfig, TrainingConfig};
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use crate::run::folder::{config_json, inverse_config_hash, load_trained};
use crate::run::views::{AvatarViews, check_capture};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::tensor::{Device, Tensor, TensorData};
use data::capture::Capture;
use data::dataset::UvDataset;
use geometry::camera::Camera;
use models::avatar::{LatentNoise, TwoLayerAvatar};
use models::inverse_loss::{InverseRenderingWeights, LayerVertices, PhotoTargets, inverse_rendering_loss};
use models::latent::standard_normal;
use models::render::RendererConfig;
use models::rng::{Rng, derive_seed};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `RUN/inverse/metrics.csv` columns.
pub const COLUMNS: [&str; 9] =
    ["iteration", "total", "image", "clothing_mask", "subject_mask", "vertex", "laplacian", "clothing_kl", "seconds"];

/// The segmentation label of the clothing layer.
pub const CLOTHING_LABEL: &str = "upper_clothing";

/// `RUN/inverse`, the fine-tuned avatar's run folder.
pub fn inverse_dir(run: &Path) -> PathBuf {
    run.join("inverse")
}

/// The capture's photos and segmentations for the dataset's cameras, at an image scale.
pub struct Photos {
    /// The capture the dataset was built from.
    pub capture: Capture,
    /// Per dataset camera: the capture camera, scaled.
    pub cameras: Vec<Camera>,
    capture_index: Vec<usize>,
    clothing_label: u8,
    scale: usize,
}

impl Photos {
    /// The capture at `capture_dir` for the dataset's cameras, downsampled by `scale`; refuses
    /// another capture (cameras.json's sha256), a scale that does not divide an image, and a
    /// capture without the clothing label.
    pub fn open(ds: &UvDataset, capture_dir: &Path, scale: usize) -> Result<Photos, TrainError> {
        let capture = Capture::open(capture_dir)?;
        check_capture(ds, &capture)?;
        let cams_path = capture.root.join("cameras.json");
        let mut capture_index = Vec::new();
        let mut cameras = Vec::new();
        for name in &ds.manifest.cameras {
            let i = capture
                .cameras
                .iter()
                .position(|c| &c.name == name)
                .ok_or_else(|| TrainError::invalid(&cams_path, format!("no camera '{name}' (the dataset's)")))?;
            let mut c = capture.cameras[i].clone();
            if !(c.width as usize).is_multiple_of(scale) || !(c.height as usize).is_multiple_of(scale) {
                return Err(TrainError::value(
                    "inverse_rendering.image_scale",
                    format!("{scale} does not divide camera {name}'s {}×{} image", c.width, c.height),
                ));
            }
            let s = scale as f32;
            // Pixel centres sit at (x + ½, y + ½), so intrinsics scale as they are.
            (c.width, c.height, c.fx, c.fy, c.cx, c.cy) =
                (c.width / scale as u32, c.height / scale as u32, c.fx / s, c.fy / s, c.cx / s, c.cy / s);
            capture_index.push(i);
            cameras.push(c);
        }
        let label = capture.meta.labels.iter().find(|(_, n)| n.as_str() == CLOTHING_LABEL).map(|(k, _)| *k);
        let clothing_label = label.ok_or_else(|| {
            TrainError::invalid(
                &capture.root.join("capture.json"),
                format!("no '{CLOTHING_LABEL}' among the segmentation labels"),
            )
        })?;
        Ok(Photos { capture, cameras, capture_index, clothing_label, scale })
    }

    /// The capture's index of each dataset camera.
    pub fn capture_cameras(&self) -> &[usize] {
        &self.capture_index
    }

    /// Photo (0–255), subject and clothing masks of a (capture frame, dataset camera), each
    /// planar at the scaled size.
    fn read(&self, frame: usize, camera: usize) -> Result<[Vec<f32>; 3], TrainError> {
        let c = self.capture_index[camera];
        let full = &self.capture.cameras[c];
        let (w, h) = (full.width as usize, full.height as usize);
        let photo = self.capture.read_image(c, frame)?;
        let seg = self.capture.read_segmentation(c, frame)?;
        for (im, path) in
            [(&photo, self.capture.image_path(c, frame)), (&seg, self.capture.segmentation_path(c, frame))]
        {
            if im.width != w || im.height != h {
                return Err(TrainError::invalid(
                    &path,
                    format!("{}×{} image for camera {} of {}×{} (cameras.json)", im.width, im.height, full.name, w, h),
                ));
            }
        }
        let s = self.scale;
        let (sw, sh) = (w / s, h / s);
        let n = sw * sh;
        let mut out = [vec![0.0; 3 * n], vec![0.0; n], vec![0.0; n]];
        let norm = 1.0 / (s * s) as f32;
        for y in 0..h {
            for x in 0..w {
                let (i, o) = (y * w + x, (y / s) * sw + x / s);
                for k in 0..3 {
                    out[0][k * n + o] += photo.data[3 * i + k] as f32 * norm;
                }
                let l = seg.data[i];
                out[1][o] += (l != 0) as u8 as f32 * norm;
                out[2][o] += (l == self.clothing_label) as u8 as f32 * norm;
            }
        }
        Ok(out)
    }

    /// The targets of (capture frame, dataset camera) samples, read in parallel.
    pub fn targets(&self, samples: &[(usize, usize)], device: &Device) -> Result<PhotoTargets, TrainError> {
        let read: Vec<[Vec<f32>; 3]> = samples.par_iter().map(|&(f, c)| self.read(f, c)).collect::<Result<_, _>>()?;
        let (w, h) = (self.cameras[0].width as usize, self.cameras[0].height as usize);
        let b = samples.len();
        let stack = |k: usize, ch: usize| {
            let v: Vec<f32> = read.iter().flat_map(|r| r[k].iter().copied()).collect();
            Tensor::<4>::from_data(TensorData::new(v, [b, ch, h, w]), device)
        };
        Ok(PhotoTargets { photo: stack(0, 3), subject: stack(1, 1), clothing: stack(2, 1) })
    }
}

/// Everything one Eq. 3 step needs: the dataset's samples of some frames, the photos, the
/// renderer.
pub struct InverseProblem {
    /// The UV dataset.
    pub ds: Arc<UvDataset>,
    /// The dataset's constants for the networks.
    pub ctx: AvatarContext,
    /// The photos and segmentations.
    pub photos: Photos,
    /// The layers' constants for decoding and drawing views.
    pub views: AvatarViews,
    set: AvatarDataset,
    /// Indices into `set` of the samples this problem draws from.
    samples: Vec<usize>,
    batcher: AvatarBatcher,
    weights: InverseRenderingWeights,
    /// The clothing texture drawn (alignment's `texture`; inverse rendering fits the decoded one).
    pub texture: TextureMode,
}

/// Which clothing texture the photos are compared with.
#[derive(Clone, Debug)]
pub enum TextureMode {
    /// The network's final texture, fitted along with the geometry.
    Decoded,
    /// The network's final texture, held (no gradient through it).
    Frozen,
    /// One view-independent texture `[1, 3, T, T]` (normalised units) for every frame, held;
    /// each view's residual and shadow are the network's, held:
    /// `denorm(shared + residual) × shadow`.
    Shared(Tensor<4>),
    /// A texture of the photos themselves, `[1, 3, T, T]` (0–255), drawn on the texels of `mask`
    /// (`[1, 1, T, T]`, those some photo saw), held; no shadow (the photos have it).
    Photo {
        /// The photos' mean texture `[1, 3, T, T]` (0–255).
        texture: Tensor<4>,
        /// The texels some photo saw, `[1, 1, T, T]` (1 seen, 0 not).
        mask: Tensor<4>,
    },
}

impl InverseProblem {
    /// The samples of `frames` (dataset frames; `None`: the training frames), every dataset camera.
    pub fn new(
        cfg: &TrainingConfig,
        ds: Arc<UvDataset>,
        ctx: AvatarContext,
        capture: &Path,
        frames: Option<&[usize]>,
        device: &Device,
    ) -> Result<InverseProblem, TrainError> {
        let ir = &cfg.inverse_rendering;
        let photos = Photos::open(&ds, capture, ir.image_scale)?;
        let renderer = RendererConfig::new().with_depth_falloff_mm(ir.depth_falloff_mm);
        let views = AvatarViews::new(&ds, &renderer, device)?;
        let set = AvatarDataset::new(ds.clone(), Split::All);
        let wanted = frames.map(<[usize]>::to_vec).unwrap_or_else(|| ds.manifest.train_frames.clone());
        let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
        let weights = InverseRenderingWeights::new(
            ir.lambda_image,
            ir.lambda_mask,
            ir.lambda_vertex,
            ir.lambda_laplacian,
            ir.lambda_kl,
        );
        let mut p = InverseProblem {
            ds,
            ctx,
            photos,
            views,
            set,
            samples: Vec::new(),
            batcher,
            weights,
            texture: TextureMode::Decoded,
        };
        p.select(&wanted)?;
        Ok(p)
    }

    /// Draws from the samples of `frames` (dataset frames) from now on.
    pub fn select(&mut self, frames: &[usize]) -> Result<(), TrainError> {
        self.samples =
            self.set.items().iter().enumerate().filter(|(_, (f, _))| frames.contains(f)).map(|(i, _)| i).collect();
        if self.samples.is_empty() {
            return Err(TrainError::invalid(&self.ds.root, format!("no samples of frames {frames:?}")));
        }
        Ok(())
    }

    /// Samples drawn from.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no samples to draw from.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Eq. 3 of iteration `it` (samples and noise a function of `(seed, it)`).
    pub fn step(
        &self,
        model: &TwoLayerAvatar,
        cfg: &TrainingConfig,
        seed: u64,
        batch_size: usize,
        it: usize,
        device: &Device,
    ) -> Result<StepLoss, TrainError> {
        let items = batch_indices(seed, self.samples.len(), batch_size, it)
            .into_iter()
            .map(|i| self.set.get(self.samples[i]).map_err(TrainError::sample))
            .collect::<Result<Vec<_>, _>>()?;
        let reg = &self.ds.registration;
        let keys: Vec<(usize, usize)> =
            items.iter().map(|s| (reg.capture_frames.get(s.frame).copied().unwrap_or(s.frame), s.camera)).collect();
        let cameras: Vec<Camera> = items.iter().map(|s| self.photos.cameras[s.camera].clone()).collect();
        let targets = self.photos.targets(&keys, device)?;
        let batch = self.batcher.batch(items, device);
        let (b, lc, ls) = (batch_size, cfg.model.latent.channels, cfg.model.latent.size);
        let mut rng = Rng::new(derive_seed(seed ^ 0x1AE5, it as u64));
        let noise = LatentNoise {
            body: model.body_encoder.as_ref().map(|_| standard_normal([b, lc, ls, ls], &mut rng, device)),
            clothing: Some(standard_normal([b, lc, ls, ls], &mut rng, device)),
        };
        let out = model.forward(AvatarContext::input(&batch), Some(noise));
        let registered = self.ctx.targets(&batch);
        let layer_outputs = [&out.body, &out.clothing];
        let unposed: Vec<Tensor<3>> =
            (0..2).map(|li| self.ctx.geometry[li].unposed(layer_outputs[li].decoded.geometry.clone())).collect();
        let posed: Vec<Tensor<3>> = (0..2)
            .map(|li| self.ctx.geometry[li].lbs.forward(unposed[li].clone(), batch.joint_transforms.clone()))
            .collect();
        let scene = |li: usize| {
            let out = layer_outputs[li];
            let (texture, mask) = match (&self.texture, li) {
                (_, 0) | (TextureMode::Decoded, _) => (out.final_texture.clone(), None),
                (TextureMode::Frozen, _) => (out.final_texture.clone().detach(), None),
                (TextureMode::Shared(shared), _) => {
                    let [b, c, h, w] = out.decoded.residual.dims();
                    let albedo = shared.clone().expand([b, c, h, w]) + out.decoded.residual.clone().detach();
                    (out.normalisation.denormalise(albedo) * out.shadow.clone().detach(), None)
                }
                (TextureMode::Photo { texture, mask }, _) => {
                    let [_, c, h, w] = texture.dims();
                    (texture.clone().expand([batch_size, c, h, w]), Some(mask.clone()))
                }
            };
            self.views.scene(li, posed[li].clone(), texture, mask)
        };
        let rendered = self.views.renderer.render(&cameras, &scene(0), Some(&scene(1)));
        let layers: Vec<LayerVertices> = (0..2)
            .map(|li| LayerVertices {
                laplacian: &self.ctx.geometry[li].laplacian,
                decoded: unposed[li].clone(),
                registered: registered[li].vertices.clone(),
            })
            .collect();
        let kl = out.clothing.code.as_ref().map(models::loss::kl_divergence);
        let t = inverse_rendering_loss(&rendered, &targets, &layers, kl, &self.weights);
        let scalar = |x: &Tensor<1>| x.clone().into_scalar::<f32>() as f64;
        let terms = vec![
            ("image", scalar(&t.image)),
            ("clothing_mask", scalar(&t.clothing_mask)),
            ("subject_mask", scalar(&t.subject_mask)),
            ("vertex", scalar(&t.vertex)),
            ("laplacian", scalar(&t.laplacian)),
            ("clothing_kl", t.kl.as_ref().map_or(0.0, scalar)),
        ];
        Ok(StepLoss { total: t.total, terms })
    }
}

/// Command-line overrides and test hooks.
#[derive(Clone, Debug)]
pub struct InverseOptions {
    /// The backend to fit on.
    pub backend: Backend,
    /// Iterations (default: `inverse_rendering.iterations`).
    pub iterations: Option<usize>,
    /// (frame, camera) samples per iteration (default: `inverse_rendering.batch_size`).
    pub batch_size: Option<usize>,
    /// Continue from the newest intact checkpoint.
    pub resume: bool,
    /// Iterations whose loss is replaced by NaN (exercises the roll-back path in tests).
    pub inject_nan_at: Vec<usize>,
}

impl Default for InverseOptions {
    fn default() -> Self {
        InverseOptions {
            backend: Backend::Flex,
            iterations: None,
            batch_size: None,
            resume: false,
            inject_nan_at: vec![],
        }
    }
}

/// Runs the Eq. 3 loop on a problem into `out` (a run folder), starting from `anchor`.
#[allow(clippy::too_many_arguments)]
pub fn fit(
    cfg: &TrainingConfig,
    problem: &InverseProblem,
    anchor: &TwoLayerAvatar,
    out: &Path,
    optimizer: &OptimizerConfig,
    iterations: usize,
    seed: u64,
    opts: &InverseOptions,
    device: &Device,
    progress: Progress,
) -> Result<(TwoLayerAvatar, TrainSummary), TrainError> {
    let ir: &InverseRenderingConfig = &cfg.inverse_rendering;
    let batch_size = opts.batch_size.unwrap_or(ir.batch_size);
    let (json, _) = config_json(cfg);
    let hash = inverse_config_hash(cfg);
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    let ds_abs = std::fs::canonicalize(&problem.ds.root).unwrap_or_else(|_| problem.ds.root.clone());
    geometry::io::write_atomic(&out.join("dataset.txt"), ds_abs.display().to_string().as_bytes())?;
    let network = crate::run::weights::network_json(&cfg.model.avatar());
    let settings = LoopSettings {
        run: out,
        config_json: &json,
        config_hash: &hash,
        network_json: &network,
        iterations,
        checkpoint_every: ir.checkpoint_every,
        keep_checkpoints: ir.keep_checkpoints,
        seed,
        epoch_len: problem.len(),
        explode_factor: cfg.train.explode_factor,
        max_bad_steps: cfg.train.max_bad_steps,
        optimizer,
        columns: &COLUMNS,
        resume: opts.resume,
        inject_nan_at: opts.inject_nan_at.clone(),
    };
    let init = || Ok(anchor.clone());
    let mut step = |m: &TwoLayerAvatar, it: usize| problem.step(m, cfg, seed, batch_size, it, device);
    optimise(settings, &init, &mut step, None, progress)
}

/// `twolayer inverse-render`: fine-tunes the run's avatar on the capture's photos into
/// `RUN/inverse/` (see the module doc).
pub fn inverse_render(
    run: &Path,
    capture: &Path,
    opts: &InverseOptions,
    progress: Progress,
) -> Result<TrainSummary, TrainError> {
    let device = opts.backend.device().map_err(TrainError::Device)?.autodiff();
    let (mut cfg, anchor, ds, ctx) = load_trained(run, &device)?;
    if let Some(n) = opts.iterations {
        cfg.inverse_rendering.iterations = n;
    }
    if let Some(b) = opts.batch_size {
        cfg.inverse_rendering.batch_size = b;
    }
    cfg.validate().map_err(|e| TrainError::invalid(&run.join("config.json"), e.to_string()))?;
    let problem = InverseProblem::new(&cfg, Arc::new(ds), ctx, capture, None, &device)?;
    let ir = cfg.inverse_rendering.clone();
    let (_, summary) = fit(
        &cfg,
        &problem,
        &anchor,
        &inverse_dir(run),
        &ir.optimizer,
        ir.iterations,
        ir.seed,
        opts,
        &device,
        progress,
    )?;
    Ok(summary)
}

//! The temporal CNN for clothing animation (seed §2.2.2) and the temporal-window ablation (§3).
//! Every frame is encoded by the trained clothing encoder (its μ) — or, for the single-layer
//! baseline, by its one VAE's encoder ([`TcnAvatar`]); the TCN learns the window of
//! the L most recent pose vectors → that latent, with latent MSE (the baseline loss) or the MSE
//! of the clothing vertices decoded from it (the option, `train.tcn.loss = "geometry"`), AdamW.
//! Held-out frames are scored by decoding the predicted latent: clothing vertex error (mm,
//! posed) and temporal jitter, mean ‖x_{t+1} − 2x_t + x_{t−1}‖, next to the ground truth's.

use crate::fit::optimise::adamw;
use crate::fit::trainer::batch_indices;
use crate::run::batcher::{AvatarBatch, AvatarBatcher, AvatarDataset, Split, pose_window};
use crate::run::config::TcnLoss;
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use crate::run::folder::{load_module, load_run, run_config};
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use geometry::stats::Stat;
use models::avatar::TwoLayerAvatar;
use models::rng::derive_seed;
use models::single_layer::SingleLayerAvatar;
use models::tcn::TemporalCnn;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A trained temporal CNN and its held-out scores, written as `RUN/tcn/L<window>/summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TcnSummary {
    /// Pose window length L (frames).
    pub window: usize,
    /// Training iterations run.
    pub iterations: usize,
    /// The last iteration's training loss: latent MSE, or the decoded clothing vertices' MSE (mm²)
    /// with the geometry loss.
    pub final_loss: f64,
    /// Wall-clock seconds of the training loop.
    pub seconds: f64,
    /// Decoded clothing vertices on held-out frames vs ground truth (mm).
    pub clothing_error_mm: Stat,
    /// Mean second difference of predicted / ground-truth clothing vertices over consecutive held-out frames (mm).
    pub jitter_mm: f64,
    /// The same for the ground-truth (registered) clothing vertices (mm).
    pub ground_truth_jitter_mm: f64,
    /// The same in the unposed space (before LBS), where the body's own acceleration does not
    /// count: the clothing's motion relative to the body.
    pub unposed_jitter_mm: f64,
    /// The same for the ground-truth (registered) clothing vertices, unposed (mm).
    pub ground_truth_unposed_jitter_mm: f64,
    /// The seed index (0: the run config's seeds; k > 0: seeds derived from them).
    pub seed: u64,
}

/// How `train_tcn` trains, beyond the run config.
#[derive(Clone, Debug, Default)]
pub struct TcnOptions {
    /// Iterations (default: `train.tcn.iterations`).
    pub iterations: Option<usize>,
    /// Default: `train.tcn.loss`.
    pub loss: Option<TcnLoss>,
    /// Seed index: 0 uses the config's initialisation and sample-order seeds, k > 0 seeds derived
    /// from them (the ablation's repeats); its model goes to `tcn_dir(run, window)` + `-seed<k>`.
    pub seed: u64,
}

/// `RUN/tcn/L<window>`, the folder of window `window`'s temporal CNN (seed index 0).
pub fn tcn_dir(run: &Path, window: usize) -> PathBuf {
    run.join("tcn").join(format!("L{window:02}"))
}

fn seeded_dir(run: &Path, window: usize, seed: u64) -> PathBuf {
    match seed {
        0 => tcn_dir(run, window),
        k => run.join("tcn").join(format!("L{window:02}-seed{k}")),
    }
}

/// The trained avatar whose latent a temporal CNN predicts from pose: the two-layer avatar's
/// clothing VAE, or the single-layer baseline's one VAE.
#[derive(Module, Debug)]
pub enum TcnAvatar {
    /// The two-layer avatar: the temporal CNN predicts its clothing latent.
    TwoLayer(TwoLayerAvatar),
    /// The single-layer baseline: the temporal CNN predicts its one layer's latent.
    SingleLayer(SingleLayerAvatar),
}

impl TcnAvatar {
    /// A run's trained avatar, either kind, as its config says.
    pub fn load(
        run: &Path,
        device: &Device,
    ) -> Result<(crate::run::config::TrainingConfig, TcnAvatar, data::dataset::UvDataset, AvatarContext), TrainError>
    {
        // Loaded as the concrete module (the enum's record would name its variant).
        if run_config(run)?.model.is_single_layer() {
            let (cfg, m, ds, ctx) = load_run(run, device, &|cfg, ctx| Ok(ctx.init_single_layer(cfg, device)))?;
            Ok((cfg, TcnAvatar::SingleLayer(m), ds, ctx))
        } else {
            let (cfg, m, ds, ctx) = crate::run::folder::load_trained(run, device)?;
            Ok((cfg, TcnAvatar::TwoLayer(m), ds, ctx))
        }
    }

    /// The layer the latent drives (the context's and the batch's index): clothing, or the one layer.
    pub fn layer(&self) -> usize {
        match self {
            TcnAvatar::TwoLayer(_) => 1,
            TcnAvatar::SingleLayer(_) => 0,
        }
    }

    /// The encoder's μ for a batch.
    pub fn encode(&self, b: &AvatarBatch) -> Tensor<4> {
        let l = b.layers[self.layer()].clone();
        match self {
            TcnAvatar::TwoLayer(m) => m.clothing_encoder.forward(l.geometry, l.texture_mean).mu,
            TcnAvatar::SingleLayer(m) => m.encode(&AvatarContext::layer_input(&l)).mu,
        }
    }

    /// The driven layer's geometry UV map decoded from latent `z` for the batch's pose, face and
    /// views (the two-layer body's latent off, as in the paper's body network).
    pub fn decode_geometry(&self, b: &AvatarBatch, z: Tensor<4>) -> Tensor<4> {
        match self {
            TcnAvatar::TwoLayer(m) => {
                let (body_view, clothing_view) = (b.body().view_dir.clone(), b.clothing().view_dir.clone());
                m.decoder.forward(b.pose.clone(), b.face.clone(), None, z, body_view, clothing_view).clothing.geometry
            }
            TcnAvatar::SingleLayer(m) => {
                let l = b.body();
                m.decode(b.pose.clone(), b.face.clone(), z, l.view_dir.clone(), l.ao.clone()).decoded.geometry
            }
        }
    }
}

/// Per dataset frame: pose vector, clothing μ (flattened), and the camera-0 sample (for decoding).
struct FrameData {
    poses: Vec<Vec<f32>>,
    latents: Vec<Vec<f32>>,
}

fn encode_frames(
    model: &TcnAvatar,
    set: &AvatarDataset,
    ctx: &AvatarContext,
    device: &Device,
) -> Result<FrameData, TrainError> {
    let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
    let mut poses = Vec::new();
    let mut latents = Vec::new();
    for i in (0..set.len()).filter(|&i| set.items()[i].1 == 0) {
        let item = set.get(i).map_err(TrainError::sample)?;
        poses.push(item.pose.clone());
        let b = batcher.batch(vec![item], device);
        latents.push(model.encode(&b).into_data().try_to_vec::<f32>().expect("f32"));
    }
    Ok(FrameData { poses, latents })
}

/// The pose vector of every dataset frame, in frame order (the temporal CNN's windows read them).
pub fn dataset_poses(ds: &Arc<data::dataset::UvDataset>) -> Result<Vec<Vec<f32>>, TrainError> {
    let all = AvatarDataset::new(ds.clone(), Split::All);
    (0..all.len())
        .filter(|&i| all.items()[i].1 == 0)
        .map(|i| all.get(i).map(|it| it.pose).map_err(TrainError::sample))
        .collect()
}

pub(crate) fn windows(poses: &[Vec<f32>], frames: &[usize], window: usize, p: usize, device: &Device) -> Tensor<3> {
    let data: Vec<f32> = frames.iter().flat_map(|&f| pose_window(poses, f, window)).collect();
    Tensor::from_data(TensorData::new(data, [frames.len(), window, p]), device)
}

/// Trains the TCN for window `window` as `opts` say, saves it under `RUN/tcn/L<window>/`
/// (`-seed<k>` for seed k > 0), scores it on the held-out frames.
pub fn train_tcn(run: &Path, window: usize, opts: &TcnOptions, device: &Device) -> Result<TcnSummary, TrainError> {
    let (cfg, model, ds, ctx) = TcnAvatar::load(run, device)?;
    let t = &cfg.train.tcn;
    let loss_kind = opts.loss.unwrap_or(t.loss);
    if window == 0 || window > cfg.model.max_window() {
        return Err(TrainError::value("window", format!("{window} must be in 1..={}", cfg.model.max_window())));
    }
    let ds = Arc::new(ds);
    let all = AvatarDataset::new(ds.clone(), Split::All);
    let frames = encode_frames(&model, &all, &ctx, device)?;
    let m = ds.manifest.clone();
    let (p, lc, ls) = (m.pose_dim, cfg.model.latent.channels, cfg.model.latent.size);
    let ad = device.clone().autodiff();
    // The geometry loss backpropagates through the trained decoder, frozen, on the autodiff device.
    let decoded = match loss_kind {
        TcnLoss::Geometry => {
            let (_, m, _, c) = TcnAvatar::load(run, &ad)?;
            Some((m.no_grad(), c))
        }
        _ => None,
    };
    let camera0 = all.first_camera_items();
    let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
    let mut tcn_cfg = cfg.model.tcn();
    let mut order_seed = cfg.train.seed;
    if opts.seed > 0 {
        tcn_cfg.seed = derive_seed(tcn_cfg.seed, opts.seed);
        order_seed = derive_seed(order_seed, opts.seed);
    }
    let mut tcn: TemporalCnn = tcn_cfg.init(&ad);
    let mut optim = adamw(&t.optimizer);
    let iterations = opts.iterations.unwrap_or(t.iterations);
    let timer = std::time::Instant::now();
    let dir = seeded_dir(run, window, opts.seed);
    std::fs::create_dir_all(&dir).map_err(|e| TrainError::io(&dir, e))?;
    let mut csv = format!("iteration,{}_mse\n", loss_kind.name());
    let mut last = f64::NAN;
    for it in 0..iterations {
        let pick: Vec<usize> = batch_indices(order_seed, m.train_frames.len(), t.batch_size, it)
            .into_iter()
            .map(|i| m.train_frames[i])
            .collect();
        let x = windows(&frames.poses, &pick, window, p, &ad);
        let z = tcn.forward(x);
        let loss = match &decoded {
            None => {
                let target: Vec<f32> = pick.iter().flat_map(|&f| frames.latents[f].clone()).collect();
                let target = Tensor::<4>::from_data(TensorData::new(target, [pick.len(), lc, ls, ls]), &ad);
                (z - target).square().mean()
            }
            // Unposed clothing vertices (mm) decoded from z vs the frame's (camera-0 sample's).
            Some((m, c)) => {
                let items = pick
                    .iter()
                    .map(|f| all.get(camera0[f]).map_err(TrainError::sample))
                    .collect::<Result<Vec<_>, _>>()?;
                let b = batcher.batch(items, &ad);
                let li = m.layer();
                let truth = c.targets(&b)[li].vertices.clone();
                (c.geometry[li].unposed(m.decode_geometry(&b, z)) - truth).square().mean()
            }
        };
        last = loss.clone().into_scalar::<f32>() as f64;
        if !last.is_finite() {
            return Err(TrainError::Diverged(format!(
                "temporal CNN loss is {last} at iteration {it}; lower train.tcn.optimizer.learning_rate"
            )));
        }
        csv.push_str(&format!("{},{last:.6e}\n", it + 1));
        let grads = GradientsParams::from_grads(loss.backward(), &tcn);
        tcn = optim.step(t.optimizer.learning_rate, tcn, grads);
    }
    let seconds = timer.elapsed().as_secs_f64();
    geometry::io::write_atomic(&dir.join("metrics.csv"), csv.as_bytes())?;
    let tcn = tcn.valid();
    tcn.clone()
        .save_file(dir.join("model.bpk"))
        .map_err(|e| TrainError::invalid(&dir.join("model.bpk"), e.to_string()))?;
    crate::run::weights::save(
        &tcn,
        &crate::run::weights::network_json(&tcn_cfg),
        &dir.join(crate::run::weights::FILE),
    )?;
    let held_out =
        score_held_out(&model, &tcn, &ctx, &all, &camera0, &frames.poses, &m.validation_frames, window, device)?;
    let summary = TcnSummary {
        window,
        iterations,
        final_loss: last,
        seconds,
        clothing_error_mm: held_out.error,
        jitter_mm: held_out.jitter[0],
        ground_truth_jitter_mm: held_out.jitter[1],
        unposed_jitter_mm: held_out.jitter[2],
        ground_truth_unposed_jitter_mm: held_out.jitter[3],
        seed: opts.seed,
    };
    crate::run::folder::write_json(&dir.join("summary.json"), &summary)?;
    Ok(summary)
}

/// The held-out scores of a temporal CNN: clothing vertices decoded from its latent (mm, posed)
/// against the targets, and the jitter `[posed, targets' posed, unposed, targets' unposed]`.
struct HeldOut {
    error: Stat,
    jitter: [f64; 4],
}

/// Decodes `frames` in order from the temporal CNN's latent of each frame's pose window.
#[allow(clippy::too_many_arguments)]
fn score_held_out(
    model: &TcnAvatar,
    tcn: &TemporalCnn,
    ctx: &AvatarContext,
    all: &AvatarDataset,
    camera0: &std::collections::HashMap<usize, usize>,
    poses: &[Vec<f32>],
    frames: &[usize],
    window: usize,
    device: &Device,
) -> Result<HeldOut, TrainError> {
    let batcher = AvatarBatcher { shapes: ctx.shapes.clone() };
    let p = poses[0].len();
    let g = &ctx.geometry[model.layer()];
    let host = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().expect("f32");
    // Per held-out frame: predicted and ground-truth clothing, unposed and posed.
    let (mut pred_seq, mut gt_seq, mut pred_unposed, mut gt_unposed) = (vec![], vec![], vec![], vec![]);
    let mut errs = Vec::new();
    for &f in frames {
        let b = batcher.batch(vec![all.get(camera0[&f]).map_err(TrainError::sample)?], device);
        let z = tcn.forward(windows(poses, &[f], window, p, device));
        let unposed = g.unposed(model.decode_geometry(&b, z));
        let truth_unposed = ctx.targets(&b)[model.layer()].vertices.clone();
        let pred = g.lbs.forward(unposed.clone(), b.joint_transforms.clone());
        let truth = g.lbs.forward(truth_unposed.clone(), b.joint_transforms.clone());
        errs.extend(vertex_errors(pred.clone(), truth.clone()));
        pred_seq.push(host(pred));
        gt_seq.push(host(truth));
        pred_unposed.push(host(unposed));
        gt_unposed.push(host(truth_unposed));
    }
    Ok(HeldOut {
        error: Stat::of(&errs),
        jitter: [jitter(&pred_seq), jitter(&gt_seq), jitter(&pred_unposed), jitter(&gt_unposed)],
    })
}

/// Mean ‖x_{t+1} − 2x_t + x_{t−1}‖ over vertices and consecutive frames (flattened xyz per frame).
pub fn jitter(seq: &[Vec<f32>]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for w in seq.windows(3) {
        for v in 0..w[0].len() / 3 {
            let d: f64 =
                (0..3).map(|k| (w[2][3 * v + k] - 2.0 * w[1][3 * v + k] + w[0][3 * v + k]) as f64).map(|x| x * x).sum();
            sum += d.sqrt();
            n += 1;
        }
    }
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// Loads a trained TCN of a run.
pub fn load_tcn(
    run: &Path,
    window: usize,
    cfg: &crate::run::config::TrainingConfig,
    device: &Device,
) -> Result<TemporalCnn, TrainError> {
    let path = tcn_dir(run, window).join("model.bpk");
    if !path.is_file() {
        return Err(TrainError::invalid(
            &path,
            format!(
                "no temporal CNN of window {window} (train it first: twolayer train-tcn --run {} --window {window})",
                run.display()
            ),
        ));
    }
    load_module(cfg.model.tcn().init(device), &path)
}

/// Per-vertex distances between two `[B, V, 3]` tensors.
pub fn vertex_errors(a: Tensor<3>, b: Tensor<3>) -> Vec<f64> {
    let d: Vec<f32> = (a - b).square().sum_dim(2).sqrt().into_data().try_to_vec().expect("f32");
    d.into_iter().map(f64::from).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_is_the_mean_second_difference() {
        // Second differences: a straight line at constant speed has none; one kink has |Δ²| = 2.
        assert_eq!(jitter(&[vec![0.0, 0.0, 0.0], vec![1.0, 0.0, 0.0], vec![2.0, 0.0, 0.0]]), 0.0);
        assert_eq!(jitter(&[vec![0.0, 0.0, 0.0], vec![1.0, 0.0, 0.0], vec![0.0, 0.0, 0.0]]), 2.0);
    }
}

//! `twolayer bench-step`: the two-layer training step of a config — Eq. (1) + Eq. (2) forward,
//! backward and the AdamW update of the config's `[train.optimizer]` — on random data of the
//! config's real sizes ([`models::synthetic::SyntheticStep`]: the real MakeHuman body, the
//! clothing stand-in). What `../shared/bench/torch_small_step.py` times in PyTorch.

use crate::fit::optimise::adamw;
use crate::run::backend::Backend;
use crate::run::config::TrainingConfig;
use crate::run::error::TrainError;
use burn::module::Module;
use burn::optim::GradientsParams;
use geometry::body::BodyModel;
use models::rng::Rng;
use models::synthetic::{SyntheticStep, peak_rss_mb, process_cpu_ms};
use models::wn_conv2d::{ConvMethod, set_flex_method};
use std::time::Instant;

/// How `twolayer bench-step` runs: the batch, the step counts, the backend and the convolution
/// method.
#[derive(Clone, Debug)]
pub struct StepBenchOptions {
    /// Samples per batch.
    pub batch: usize,
    /// Timed steps.
    pub iterations: usize,
    /// Untimed steps before them.
    pub warmup: usize,
    /// The backend to time.
    pub backend: Backend,
    /// How Flex computes the weight-normalised convolutions (`Auto`: the fused operation).
    pub conv: ConvMethod,
    /// A folder to write the step's networks and tables into before timing ([`export`]), for
    /// the PyTorch port's step of the same networks (`python -m twolayer.bench`).
    pub export: Option<std::path::PathBuf>,
}

/// Times of the timed steps.
#[derive(Clone, Debug)]
pub struct StepBench {
    /// Trainable parameters of the two-layer avatar.
    pub parameters: usize,
    /// Wall-clock time of each timed step (ms): random batch, forward, loss, backward and AdamW
    /// update.
    pub step_ms: Vec<f64>,
    /// Per timed step: [random batch + forward + loss, backward, AdamW update] ms.
    pub phase_ms: Vec<[f64; 3]>,
    /// Process CPU time (all threads) per timed step, ms.
    pub cpu_ms: f64,
    /// Peak resident set of the process (`VmHWM`), MB.
    pub peak_rss_mb: f64,
    /// Convolution multiply-adds per timed step (forward and backward) by the fused Flex kernels
    /// (0 where they do not run: another backend or `--conv im2col / native`).
    pub conv_macs: u64,
}

impl StepBench {
    /// Median of the timed steps (ms).
    pub fn median_ms(&self) -> f64 {
        median(self.step_ms.clone())
    }

    /// Fastest timed step (ms).
    pub fn min_ms(&self) -> f64 {
        self.step_ms.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// The fused convolutions' rate over the fastest step, GFLOP/s (2 FLOPs per multiply-add,
    /// the whole step's time in the denominator).
    pub fn conv_gflops(&self) -> f64 {
        2.0 * self.conv_macs as f64 / (self.min_ms() * 1e-3) / 1e9
    }

    /// Median of each phase (forward, backward, update), ms.
    pub fn phase_median_ms(&self) -> [f64; 3] {
        std::array::from_fn(|i| median(self.phase_ms.iter().map(|p| p[i]).collect()))
    }
}

/// Writes what the PyTorch port needs to time the same step into `dir`: `model.safetensors` (the
/// initial networks, [`crate::run::weights`]), `geometry.safetensors` (each layer's `from_uv` and
/// Laplacian gather tables, `{layer}.{uv,laplacian}.{index,weight}` as `[rows, k]`, and its mean
/// vertices in mm) and `bench.json` (batch, sizes, loss weights, the AdamW settings).
pub fn export(
    cfg: &TrainingConfig,
    step: &SyntheticStep,
    avatar: &models::avatar::TwoLayerAvatar,
    batch: usize,
    dir: &std::path::Path,
) -> Result<(), TrainError> {
    use data::tensors::{HostTensor, TensorMap, write_tensors_with_metadata};
    use models::config::Layer;
    std::fs::create_dir_all(dir).map_err(|e| TrainError::invalid(dir, e.to_string()))?;
    let network = crate::run::weights::network_json(&step.avatar_config(cfg.model.grouped));
    crate::run::weights::save(avatar, &network, &dir.join(crate::run::weights::FILE))?;
    let mut tensors = TensorMap::new();
    for (name, g) in ["body", "clothing"].into_iter().zip(&step.geometry) {
        for (part, t) in [("uv", &g.from_uv.table), ("laplacian", &g.laplacian.table)] {
            let index: Vec<u8> = t.index.iter().flat_map(|&i| (i as i64).to_le_bytes()).collect();
            let shape = vec![t.rows, t.k];
            let i = HostTensor { dtype: safetensors::Dtype::I64, shape: shape.clone(), bytes: index };
            tensors.insert(format!("{name}.{part}.index"), i);
            tensors.insert(format!("{name}.{part}.weight"), HostTensor::f32(&shape, &t.weight));
        }
        let mean =
            g.mean.clone().into_data().try_to_vec::<f32>().map_err(|e| TrainError::invalid(dir, format!("{e:?}")))?;
        tensors.insert(format!("{name}.mean"), HostTensor::f32(&[mean.len() / 3, 3], &mean));
    }
    write_tensors_with_metadata(&dir.join("geometry.safetensors"), &tensors, None)?;
    let m = &cfg.model;
    let layer = |l: Layer| {
        serde_json::json!({
            "uv_size": m.uv_size(l), "texture_size": m.texture_size(l), "ao_size": m.shadow.ao_size,
        })
    };
    let o = &cfg.train.optimizer;
    let json = serde_json::json!({
        "batch": batch,
        "pose_dim": m.pose_dim,
        "face_dim": m.face_dim,
        "body": layer(Layer::Body),
        "clothing": layer(Layer::Clothing),
        "loss": m.loss,
        "optimizer": {
            "learning_rate": o.learning_rate, "beta_1": o.beta_1, "beta_2": o.beta_2,
            "epsilon": o.epsilon, "weight_decay": o.weight_decay,
        },
    });
    let text = serde_json::to_string_pretty(&json).expect("JSON");
    geometry::io::write_atomic(&dir.join("bench.json"), text.as_bytes())?;
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Runs `warmup + iterations` training steps of `cfg`'s two-layer avatar (its `grouped`
/// setting) on fresh random batches; `progress(done, total)` after each.
pub fn bench_step(
    cfg: &TrainingConfig,
    body: &BodyModel,
    opts: &StepBenchOptions,
    progress: &dyn Fn(usize, usize),
) -> Result<StepBench, TrainError> {
    if opts.batch == 0 || opts.iterations == 0 {
        return Err(TrainError::value("bench-step: --batch and --iterations", "must be at least 1"));
    }
    set_flex_method(opts.conv);
    let device = opts.backend.device().map_err(TrainError::Device)?.autodiff();
    let step = SyntheticStep::new(&cfg.model, body, opts.batch, &device).map_err(TrainError::Model)?;
    let avatar = step.avatar(cfg.model.grouped, &device).map_err(TrainError::Model)?;
    let parameters = avatar.num_params();
    if let Some(dir) = &opts.export {
        export(cfg, &step, &avatar, opts.batch, dir)?;
    }
    let mut net = Some(avatar);
    let o = &cfg.train.optimizer;
    let mut optim = adamw(o);
    let mut rng = Rng::new(cfg.train.seed);
    let total = opts.warmup + opts.iterations;
    let (mut step_ms, mut phase_ms, mut cpu0) = (Vec::new(), Vec::new(), 0.0);
    let sync =
        |device: &burn::tensor::Device| device.sync().map_err(|e| TrainError::Device(format!("bench-step: {e:?}")));
    for i in 0..total {
        if i == opts.warmup {
            cpu0 = process_cpu_ms();
            models::cpu_conv::kernel::take_macs();
        }
        let t = Instant::now();
        let model = net.take().expect("model");
        let loss = step.loss(&model, &mut rng, &device);
        sync(&device)?;
        let t_forward = t.elapsed().as_secs_f64();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        sync(&device)?;
        let t_backward = t.elapsed().as_secs_f64();
        net = Some(optim.step(o.learning_rate, model, grads));
        sync(&device)?;
        let t_step = t.elapsed().as_secs_f64();
        if i >= opts.warmup {
            step_ms.push(t_step * 1e3);
            phase_ms.push([t_forward * 1e3, (t_backward - t_forward) * 1e3, (t_step - t_backward) * 1e3]);
        }
        progress(i + 1, total);
    }
    let cpu_ms = (process_cpu_ms() - cpu0) / opts.iterations as f64;
    let conv_macs = models::cpu_conv::kernel::take_macs() / opts.iterations as u64;
    Ok(StepBench { parameters, step_ms, phase_ms, cpu_ms, peak_rss_mb: peak_rss_mb(), conv_macs })
}

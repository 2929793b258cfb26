//! The trainer on a real (tiny) synthetic capture: exact resume, roll-back of bad losses, clear
//! errors for foreign or corrupt checkpoints, and the whole tiny pipeline end to end.

use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::optim::GradientsParams;
use burn::tensor::Device;
use data::dataset::UvDataset;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use train::drive::animate::PoseClip;
use train::fit::optimise::adamw;
use train::fit::trainer::{TrainOptions, train};
use train::run::batcher::{AvatarBatcher, AvatarDataset, Split};
use train::run::context::AvatarContext;

mod common;
use common::{tiny_capture, tiny_config};

struct Shared {
    _dir: tempfile::TempDir,
    capture: PathBuf,
    dataset: PathBuf,
}

/// 10 frames, 3 cameras at 64², the dataset at the tiny config's sizes (16² maps), 4 held out.
fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (capture, dataset) = tiny_capture(dir.path(), "20..30", false);
        Shared { _dir: dir, capture, dataset }
    })
}

fn rows_without_time(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// The run's final weights, observed through the decoder's outputs on a fixed validation batch
/// (burnpack files also hold random parameter ids, so the bytes differ between runs).
fn final_outputs(run: &Path) -> Vec<f32> {
    let device = Device::flex();
    let (_, model, ds, ctx) = train::run::folder::load_trained(run, &device).unwrap();
    let set = AvatarDataset::new(Arc::new(ds), Split::Validation);
    let batch = AvatarBatcher { shapes: ctx.shapes.clone() }.batch(vec![set.get(0).unwrap()], &device);
    let out = model.forward(AvatarContext::input(&batch), None);
    let mut v: Vec<f32> = out.body.decoded.geometry.into_data().try_to_vec().unwrap();
    v.extend(out.clothing.final_texture.into_data().try_to_vec::<f32>().unwrap());
    v
}

fn tcn_opts(iterations: usize, loss: Option<&str>) -> train::fit::tcn::TcnOptions {
    train::fit::tcn::TcnOptions { iterations: Some(iterations), loss: loss.map(|l| l.parse().unwrap()), seed: 0 }
}

fn opts(iterations: usize, resume: bool) -> TrainOptions {
    TrainOptions { iterations: Some(iterations), checkpoint_every: Some(2), resume, ..TrainOptions::default() }
}

#[test]
fn resume_reproduces_an_uninterrupted_run_bit_for_bit() {
    let s = shared();
    let cfg = tiny_config();
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    train(&cfg, &s.dataset, &a, &opts(6, false), &|_, _, _, _| {}).unwrap();
    train(&cfg, &s.dataset, &b, &opts(3, false), &|_, _, _, _| {}).unwrap();
    let r = train(&cfg, &s.dataset, &b, &opts(6, true), &|_, _, _, _| {}).unwrap();
    assert_eq!(r.resumed_from, Some(3));
    let (ra, rb) = (rows_without_time(&a), rows_without_time(&b));
    assert_eq!(ra.len(), 7, "header + 6 rows");
    assert_eq!(ra, rb, "losses differ after resume");
    let (oa, ob) = (final_outputs(&a), final_outputs(&b));
    assert!(oa.iter().zip(&ob).all(|(x, y)| x.to_bits() == y.to_bits()), "weights differ after resume");
    // A bit flipped in the newest checkpoint's weights: resumed from the one before, same result.
    let c = dir.path().join("c");
    train(&cfg, &s.dataset, &c, &opts(4, false), &|_, _, _, _| {}).unwrap();
    let model = c.join("checkpoints/00000004/model.bpk");
    let mut bytes = std::fs::read(&model).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x01;
    std::fs::write(&model, bytes).unwrap();
    let r = train(&cfg, &s.dataset, &c, &opts(6, true), &|_, _, _, _| {}).unwrap();
    assert_eq!(r.resumed_from, Some(2));
    assert_eq!(rows_without_time(&c), ra, "losses differ after resuming past a damaged checkpoint");
    let oc = final_outputs(&c);
    assert!(oa.iter().zip(&oc).all(|(x, y)| x.to_bits() == y.to_bits()), "weights differ");
    // Not resuming into a run with checkpoints is refused.
    let e = train(&cfg, &s.dataset, &a, &opts(6, false), &|_, _, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("--resume"), "{e}");
}

#[test]
fn a_bad_loss_rolls_back_and_too_many_give_up() {
    let s = shared();
    let cfg = tiny_config();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("nan");
    let mut o = opts(6, false);
    o.inject_nan_at = vec![3];
    let r = train(&cfg, &s.dataset, &run, &o, &|_, _, _, _| {}).unwrap();
    assert_eq!(r.rolled_back, 1);
    let rows = rows_without_time(&run);
    // Row of iteration 4 (batch index 3) skipped; every other row present and its losses finite
    // (the validation loss, the last column, is logged every other iteration).
    let its: Vec<usize> = rows[1..].iter().map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(its, vec![1, 2, 3, 5, 6]);
    let losses = |l: &String| {
        l.rsplit_once(',').unwrap().0.split(',').skip(1).map(|v| v.parse::<f64>().unwrap()).collect::<Vec<_>>()
    };
    assert!(rows[1..].iter().all(|l| losses(l).iter().all(|v| v.is_finite())));
    let mut o = opts(12, false);
    // Every batch from the third on is bad: each is skipped after a roll-back, none succeeds.
    o.inject_nan_at = (2..12).collect();
    let e = train(&cfg, &s.dataset, &dir.path().join("bad"), &o, &|_, _, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("giving up") && e.contains("bad losses in a row"), "{e}");
}

#[test]
fn foreign_or_corrupt_checkpoints_give_clear_errors() {
    let s = shared();
    let cfg = tiny_config();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("r");
    train(&cfg, &s.dataset, &run, &opts(2, false), &|_, _, _, _| {}).unwrap();
    let mut other = cfg.clone();
    other.train.optimizer.learning_rate = 5e-4;
    let e = train(&other, &s.dataset, &run, &opts(4, true), &|_, _, _, _| {}).unwrap_err().to_string();
    // The key that changed is named with both values.
    assert!(
        e.contains("another config")
            && e.contains("train.optimizer.learning_rate: 0.001 in the checkpoint, 0.0005 now"),
        "{e}"
    );
    // A run folder another writer holds is refused, and left as it was.
    let held = data::lock::FolderLock::acquire(&run.join(".lock"), &run).unwrap();
    let e = train(&cfg, &s.dataset, &run, &opts(4, true), &|_, _, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("in use by process") && e.contains(&run.display().to_string()), "{e}");
    drop(held);
    assert_eq!(train::run::checkpoint::latest(&run).unwrap().0, 2);
    let (_, ck) = train::run::checkpoint::latest(&run).unwrap();
    std::fs::write(ck.join("model.bpk"), b"not a burnpack").unwrap();
    let e = train(&cfg, &s.dataset, &run, &opts(4, true), &|_, _, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("model.bpk is damaged") && e.contains("every checkpoint is damaged"), "{e}");
}

#[test]
fn one_step_lowers_the_loss_on_a_fixed_batch() {
    let s = shared();
    let cfg = tiny_config();
    let ad = Device::flex().autodiff();
    let ds = Arc::new(UvDataset::open(&s.dataset).unwrap());
    let ctx = AvatarContext::new(&cfg, &ds, &ad).unwrap();
    let set = AvatarDataset::new(ds.clone(), Split::Train);
    let batch = AvatarBatcher { shapes: ctx.shapes.clone() }.batch((0..4).map(|i| set.get(i).unwrap()).collect(), &ad);
    let mut model = ctx.init_avatar(&cfg, &ad).unwrap();
    let mut optim = adamw(&cfg.train.optimizer);
    let loss_of = |m: &models::avatar::TwoLayerAvatar| {
        let out = m.forward(AvatarContext::input(&batch), None);
        let t = ctx.targets(&batch);
        m.loss(&out, [&ctx.geometry[0], &ctx.geometry[1]], None, [&t[0], &t[1]], &cfg.model.loss).total
    };
    let before = loss_of(&model);
    let b: f32 = before.clone().into_scalar();
    let grads = GradientsParams::from_grads(before.backward(), &model);
    model = optim.step(1e-3, model, grads);
    let a: f32 = loss_of(&model).into_scalar();
    println!("fixed batch: loss {b:.4} → {a:.4} after one AdamW step");
    assert!(a < b, "loss rose from {b} to {a}");
}

#[test]
fn the_tiny_pipeline_runs_end_to_end() {
    let s = shared();
    let cfg = tiny_config();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    train(&cfg, &s.dataset, &run, &opts(4, false), &|_, _, _, _| {}).unwrap();
    assert!(run.join("config.json").is_file() && run.join("metrics.csv").is_file());
    assert!(train::score::plot::plot_run(&run).unwrap() >= 7);
    let device = Device::flex();
    let report = train::score::eval::evaluate(&run, &device).unwrap();
    assert_eq!(report.frames, vec![6, 7, 8, 9]);
    for l in ["body", "clothing"] {
        let r = &report.layers[l];
        assert!(r.geometry_error_mm.mean.is_finite() && r.geometry_error_mm.p95 >= r.geometry_error_mm.mean * 0.5);
        assert!(r.texture_error.is_finite());
    }
    assert!(run.join("eval/report.md").is_file() && run.join("eval/clothing_pred.obj").is_file());
    let t = train::fit::tcn::train_tcn(&run, 3, &tcn_opts(3, None), &device).unwrap();
    assert!(t.final_loss.is_finite() && t.jitter_mm.is_finite() && t.ground_truth_jitter_mm > 0.0);
    // The decoded-geometry loss (mm²) trains through the frozen decoder and lowers itself.
    let g = train::fit::tcn::train_tcn(&run, 3, &tcn_opts(12, Some("geometry")), &device).unwrap();
    let csv = std::fs::read_to_string(train::fit::tcn::tcn_dir(&run, 3).join("metrics.csv")).unwrap();
    let losses: Vec<f64> = csv.lines().skip(1).map(|l| l.split(',').nth(1).unwrap().parse().unwrap()).collect();
    assert!(csv.starts_with("iteration,geometry_mse") && losses.len() == 12, "{csv}");
    assert!(losses[11] < 0.2 * losses[0] && (g.final_loss - losses[11]).abs() <= 1e-5 * losses[11], "{losses:?}");
    let e = "chamfer".parse::<train::run::config::TcnLoss>().unwrap_err();
    assert!(e.contains("\"latent\" or \"geometry\""), "{e}");
    let out = dir.path().join("anim");
    let bvh = data::AssetPaths::default().bvh;
    let drive = train::drive::animate::PoseClip {
        frames: Some("100..103".parse().unwrap()),
        window: Some(3),
        ..PoseClip::new(&bvh)
    };
    let a = train::drive::animate::animate(&run, &drive, &out, &device).unwrap();
    assert_eq!(a.frames, 3);
    let obj = std::fs::read_to_string(out.join("clothing_00002.obj")).unwrap();
    let garment_vertices = UvDataset::open(&s.dataset).unwrap().manifest.layers["clothing"].vertices;
    assert_eq!(obj.lines().filter(|l| l.starts_with("v ")).count(), garment_vertices);
    let frame = data::image::Image8::read(&out.join("frame_00002.png")).unwrap();
    assert_eq!((frame.width, frame.height, frame.channels), (256, 256, 3));
    // Textured, not blank: the subject covers part of the orbiting camera's view.
    let lit = frame.data.chunks(3).filter(|p| p.iter().any(|&c| c > 0)).count();
    assert!(lit > 500 && lit < 256 * 256 / 2, "{lit} lit pixels");
    // `drive` draws the same frames, from the clip and from pose lines of the same poses.
    let driven = train::drive::animate::PoseDrivenAvatar::open(&run, &drive, &device).unwrap();
    let lines: String = (0..driven.len())
        .map(|t| {
            let p = driven.pose(t);
            let v: Vec<String> = std::iter::once(p.translation)
                .chain(p.rotations.iter().copied())
                .flat_map(|r| r.to_array())
                .map(|x| x.to_string())
                .collect();
            format!("{}\n", v.join(" "))
        })
        .collect();
    let opts = train::drive::stream::DriveOptions { window: Some(3), orbit_frames: None, ao_rays: None };
    let bvh_dir = dir.path().join("drive_bvh");
    let source = train::drive::stream::PoseSource::Bvh(drive.clone());
    let r = train::drive::stream::drive(
        &run,
        source,
        train::drive::stream::FrameSink::Pngs(bvh_dir.clone()),
        &opts,
        &device,
    )
    .unwrap();
    assert_eq!((r.frames, r.width, r.height, r.times.total.len()), (3, 256, 256, 3));
    let mut raw = Vec::new();
    let source =
        train::drive::stream::PoseSource::Lines(Box::new(std::io::Cursor::new(format!("# header\n\n{lines}"))));
    let opts3 = train::drive::stream::DriveOptions { orbit_frames: Some(3), ..opts };
    train::drive::stream::drive(
        &run,
        source,
        train::drive::stream::FrameSink::Raw(Box::new(&mut raw)),
        &opts3,
        &device,
    )
    .unwrap();
    assert_eq!(raw.len(), 3 * 256 * 256 * 3);
    for t in 0..3 {
        let animated = data::image::Image8::read(&out.join(format!("frame_{t:05}.png"))).unwrap();
        let from_bvh = data::image::Image8::read(&bvh_dir.join(format!("frame_{t:05}.png"))).unwrap();
        assert!(animated.data == from_bvh.data, "frame {t}: drive differs from animate");
        assert!(raw[t * 256 * 256 * 3..][..256 * 256 * 3] == animated.data[..], "frame {t}: pose lines differ");
    }
    // Fewer AO rays approximate the shadows: the frames move a little, not much.
    let mut few = Vec::new();
    let source = train::drive::stream::PoseSource::Lines(Box::new(std::io::Cursor::new(lines.clone())));
    let opts_few = train::drive::stream::DriveOptions { ao_rays: Some(6), ..opts3 };
    train::drive::stream::drive(
        &run,
        source,
        train::drive::stream::FrameSink::Raw(Box::new(&mut few)),
        &opts_few,
        &device,
    )
    .unwrap();
    let mse = few.iter().zip(&raw).map(|(&a, &b)| (a as f64 - b as f64).powi(2)).sum::<f64>() / raw.len() as f64;
    assert!(mse > 0.0 && 10.0 * (255.0f64.powi(2) / mse).log10() > 35.0, "6 rays: MSE {mse} against 24");
    let zero = train::drive::stream::DriveOptions { ao_rays: Some(0), ..opts3 };
    let source = train::drive::stream::PoseSource::Lines(Box::new(std::io::Cursor::new(lines.clone())));
    let e = train::drive::stream::drive(&run, source, train::drive::stream::FrameSink::Discard, &zero, &device)
        .unwrap_err();
    assert!(e.to_string().contains("--ao-rays"), "{e}");
    let bad = train::drive::stream::PoseSource::Lines(Box::new(std::io::Cursor::new("1 2 3\n")));
    let e = train::drive::stream::drive(&run, bad, train::drive::stream::FrameSink::Discard, &opts, &device)
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 1: 3 numbers, expected 3 + 3 × 31 = 96"), "{e}");
    let gif = std::fs::read(out.join("animation.gif")).unwrap();
    assert!(gif.starts_with(b"GIF89a"), "not a GIF");
    // An MP4 exactly when ffmpeg is on PATH (otherwise a note says why there is none).
    assert_eq!(a.mp4.is_some(), a.mp4_note.is_none());
    if let Some(mp4) = &a.mp4 {
        assert_eq!(&std::fs::read(mp4).unwrap()[4..8], b"ftyp", "not an MP4");
    }
    let opts =
        |shard| train::score::ablation::AblationOptions { windows: vec![1, 3], seeds: 2, iterations: Some(2), shard };
    let rows = train::score::ablation::ablate(&run, &run, &opts(None), &device, &|_, _| {}).unwrap().rows;
    assert_eq!(rows.len(), 4);
    // Two seeds of one window: other initialisations, other losses; their models kept apart.
    assert_ne!(rows[2].final_loss, rows[3].final_loss);
    assert!(
        train::fit::tcn::tcn_dir(&run, 3).join("model.bpk").is_file() && run.join("tcn/L03-seed1/model.bpk").is_file()
    );
    assert!(rows.iter().all(|r| r.unposed_jitter_mm.is_finite() && r.ground_truth_unposed_jitter_mm > 0.0));
    let md = std::fs::read_to_string(run.join("ablation.md")).unwrap();
    assert!(md.contains("| 1 |") && md.contains("| 3 |") && md.contains(" ± "), "{md}");
    assert_eq!(std::fs::read_to_string(run.join("ablation.csv")).unwrap().lines().count(), 5);
    assert!(run.join("ablation.csv").is_file() && run.join("ablation.png").is_file());
    // Three shards of the 4 (window, seed) pairs, merged: the same tables, byte for byte.
    let parts: Vec<std::path::PathBuf> = (1..=3).map(|i| dir.path().join(format!("ablation_{i}"))).collect();
    for (i, p) in parts.iter().enumerate() {
        let shard = data::shard::Shard { index: i + 1, count: 3 };
        let a = train::score::ablation::ablate(&run, p, &opts(Some(shard)), &device, &|_, _| {}).unwrap();
        assert_eq!(a.rows.len(), shard.block(4).len());
        assert!(!p.join("ablation.md").exists());
    }
    let merged = dir.path().join("ablation_merged");
    train::score::ablation::merge_ablation(&parts, &merged).unwrap();
    for name in ["ablation.md", "ablation.csv", "ablation.png"] {
        assert!(std::fs::read(merged.join(name)).unwrap() == std::fs::read(run.join(name)).unwrap(), "{name} differs");
    }
    let e =
        train::score::ablation::merge_ablation(&parts[..2], &dir.path().join("ablation_bad")).unwrap_err().to_string();
    assert!(e.contains("the shards hold 2 of the task's 4"), "{e}");
}

/// The Burn `Dataset` / `Batcher` over the UV dataset (`train::run::batcher`; `data` knows no Burn).
#[test]
fn batches_have_the_manifest_shapes_and_face_keypoints_move() {
    let ds = Arc::new(UvDataset::open(&shared().dataset).unwrap());
    let m = ds.manifest.clone();
    assert_eq!((m.frames.len(), m.train_frames.len(), m.validation_frames.len()), (10, 6, 4));
    assert_eq!((m.pose_dim, m.face_dim, m.num_joints), (90, 60, 31));
    assert!(m.hashes.contains_key("asset:base.obj") && m.hashes.contains_key("registration.json"));
    let train = AvatarDataset::new(ds.clone(), Split::Train);
    assert_eq!(train.len(), m.train_frames.len() * m.cameras.len());
    let items: Vec<_> = (0..3).map(|i| train.get(i).unwrap()).collect();
    let batcher = AvatarBatcher { shapes: train.shapes() };
    let b = batcher.batch(items, &Device::flex());
    let (g, t, a) = (m.geometry_size, m.texture_size, m.ao_size);
    assert_eq!(b.body().geometry.dims(), [3, 3, g, g]);
    assert_eq!(b.clothing().vertices.dims(), [3, m.layers["clothing"].vertices, 3]);
    assert_eq!(b.body().texture.dims(), [3, 3, t, t]);
    assert_eq!(b.clothing().visibility.dims(), [3, 1, t, t]);
    assert_eq!(b.body().ao.dims(), [3, 1, a, a]);
    assert_eq!(b.joint_transforms.dims(), [3, 31, 3, 4]);
    assert_eq!(b.cameras, vec![0, 1, 2]);
    // View directions are unit vectors on every covered texel.
    let v: Vec<f32> = b.clothing().view_dir.clone().slice([0..1, 0..3, 0..t, 0..t]).into_data().try_to_vec().unwrap();
    let n = t * t;
    let covered = &ds.constants["clothing.texture_mask"].bytes;
    let worst = (0..n)
        .filter(|&i| covered[i] != 0)
        .map(|i| ((v[i] * v[i] + v[n + i] * v[n + i] + v[2 * n + i] * v[2 * n + i]).sqrt() - 1.0).abs())
        .fold(0.0, f32::max);
    assert!(worst < 2e-3, "view direction norm off by {worst}");
    // Face keypoints (head frame, mean removed) move with the expressions: std over frames.
    let faces: Vec<Vec<f32>> = m.frames.iter().map(|&f| ds.read_frame(f).unwrap()["face"].to_f32()).collect();
    let spread = (0..m.face_dim)
        .map(|k| {
            let mean = faces.iter().map(|x| x[k]).sum::<f32>() / faces.len() as f32;
            (faces.iter().map(|x| (x[k] - mean).powi(2)).sum::<f32>() / faces.len() as f32).sqrt()
        })
        .fold(0.0, f32::max);
    println!("largest face keypoint std over frames: {spread:.2} mm");
    assert!(spread > 1.0, "face keypoints do not move ({spread} mm)");
}

/// The single-layer baseline through the same loop: resumed, it repeats an uninterrupted run bit
/// for bit, and its temporal CNN trains. Its dataset is built from a registered sequence whose
/// `tracked/` surfaces are stand-ins — the capture's true body meshes (body topology, as a
/// registration's tracked surfaces have); what the surface is does not matter to the trainer.
#[test]
fn the_single_layer_baseline_resumes_bit_for_bit_and_its_temporal_cnn_trains() {
    let dir = tempfile::tempdir().unwrap();
    let (capture, _) = tiny_capture(dir.path(), "20..26", false);
    let gt = capture.join("gt");
    let seq = data::registered::RegisteredSequence::open(&gt).unwrap();
    for f in 0..seq.num_frames() {
        let to = data::registered::RegisteredSequence::tracked_path(&gt, f);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(data::registered::RegisteredSequence::body_path(&gt, f), to).unwrap();
    }
    let opts_ds = data::dataset::DatasetOptions {
        geometry_size: 16,
        texture_size: 16,
        ao_size: 16,
        ao_rays: 8,
        validation_fraction: 0.5,
        layers: data::dataset::DatasetLayers::Single,
        ..data::dataset::DatasetOptions::default()
    };
    let ds = dir.path().join("single");
    let cap = data::capture::Capture::open(&capture).unwrap();
    let m = data::dataset::build_dataset(&cap, &seq, "stand-in", &opts_ds, &ds, &|_, _| {}).unwrap();
    assert_eq!(m.layer_names(), ["single"]);
    assert_eq!(m.layers["single"].vertices, seq.body.mesh.num_vertices());
    let mut cfg = tiny_config();
    // The two-layer config refuses the single-layer dataset.
    let e = train(&cfg, &ds, &dir.path().join("x"), &opts(2, false), &|_, _, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("single-layer dataset"), "{e}");
    cfg.model.layers = models::config::ModelLayers::Single;
    cfg.model.body.use_latent = true;
    cfg.model.clothing = cfg.model.body.layer.clone();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    train(&cfg, &ds, &a, &opts(6, false), &|_, _, _, _| {}).unwrap();
    train(&cfg, &ds, &b, &opts(3, false), &|_, _, _, _| {}).unwrap();
    assert_eq!(train(&cfg, &ds, &b, &opts(6, true), &|_, _, _, _| {}).unwrap().resumed_from, Some(3));
    let (ra, rb) = (rows_without_time(&a), rows_without_time(&b));
    assert_eq!(ra[0], "iteration,total,geometry,laplacian,texture,kl,validation");
    assert_eq!(ra.len(), 7);
    // The held-out loss every other iteration (tiny.toml's validate_every = 2), resumed alike.
    let validation: Vec<bool> = ra[1..].iter().map(|l| l.rsplit(',').next().unwrap() != "NaN").collect();
    assert_eq!(validation, [false, true, false, true, false, true]);
    assert_eq!(ra, rb, "losses differ after resume");
    let outputs = |run: &Path| -> Vec<f32> {
        let device = Device::flex();
        let (_, model, ds, ctx) = train::fit::tcn::TcnAvatar::load(run, &device).unwrap();
        let set = AvatarDataset::new(Arc::new(ds), Split::Validation);
        let batch = AvatarBatcher { shapes: ctx.shapes.clone() }.batch(vec![set.get(0).unwrap()], &device);
        let z = model.encode(&batch);
        model.decode_geometry(&batch, z).into_data().try_to_vec().unwrap()
    };
    let (oa, ob) = (outputs(&a), outputs(&b));
    assert!(oa.iter().zip(&ob).all(|(x, y)| x.to_bits() == y.to_bits()), "weights differ after resume");
    // Commands that need a two-layer run say so.
    let e = train::run::folder::load_trained(&a, &Device::flex()).err().unwrap().to_string();
    assert!(e.contains("single-layer run"), "{e}");
    let s = train::fit::tcn::train_tcn(&a, 3, &tcn_opts(4, None), &Device::flex()).unwrap();
    assert!(s.final_loss.is_finite() && s.clothing_error_mm.mean.is_finite(), "{s:?}");
}

/// Textures decoded finer than the geometry (16² geometry, 32² textures): the dataset unwrapped
/// at 32² trains, its validation loss is logged every `validate_every` iterations (NaN between),
/// the trained avatar renders; a dataset unwrapped at the geometry's size is refused naming both.
#[test]
fn textures_finer_than_the_geometry_train_and_log_a_validation_loss() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let cap = data::capture::Capture::open(&s.capture).unwrap();
    let seq = data::registered::RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let opts_ds = data::dataset::DatasetOptions {
        geometry_size: 16,
        texture_size: 32,
        ao_size: 16,
        ao_rays: 8,
        validation_fraction: 0.4,
        ..data::dataset::DatasetOptions::default()
    };
    let ds = dir.path().join("dataset32");
    data::dataset::build_dataset(&cap, &seq, "ground truth", &opts_ds, &ds, &|_, _| {}).unwrap();
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tiny.toml")).unwrap();
    let fine = text
        .replace("uv_size = 16", "uv_size = 16\ntexture_size = 32\ntexture_channels = [4]")
        .replace("view_channels = [8, 4]", "view_channels = [8, 4, 4]");
    let cfg = train::run::config::TrainingConfig::from_toml_str(&fine, Path::new("fine.toml")).unwrap();
    assert_eq!((cfg.train.validate_every, cfg.model.texture_size(models::config::Layer::Clothing)), (2, 32));
    // The tiny capture's 16² dataset does not fit: both sizes named.
    let e = train(&cfg, &s.dataset, &dir.path().join("refused"), &opts(1, false), &|_, _, _, _| {}).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("texture_size are 16 / 32") && msg.contains("16² / 16²"), "{msg}");
    assert!(!dir.path().join("refused/metrics.csv").exists());
    let run = dir.path().join("run");
    train(&cfg, &ds, &run, &opts(4, false), &|_, _, _, _| {}).unwrap();
    let cols = train::run::metrics::read(&run.join("metrics.csv")).unwrap();
    let col = |n: &str| cols.iter().find(|(c, _)| c == n).unwrap().1.clone();
    let (v, total) = (col("validation"), col("total"));
    assert!(v[0].is_nan() && v[2].is_nan(), "{v:?}");
    assert!(v[1].is_finite() && v[3].is_finite() && v[1] > 0.0, "{v:?}");
    // The held-out loss is of the training loss's kind (same terms, z = μ), not another scale.
    assert!(v[3] < 10.0 * total[3] && v[3] > 0.1 * total[3], "validation {} vs training {}", v[3], total[3]);
    // Resumed with another texture branch: refused, naming the key and both values.
    let mut wider = cfg.clone();
    wider.model.clothing.texture_channels = vec![8];
    wider.model.body.layer.texture_channels = vec![8];
    let e = train(&wider, &ds, &run, &opts(6, true), &|_, _, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("model.body.texture_channels: [4] in the checkpoint, [8] now"), "{e}");
    let device = Device::flex();
    let (_, model, _, _) = train::run::folder::load_trained(&run, &device).unwrap();
    assert_eq!(model.clothing_shadow.texture_size, 32);
    let report = train::score::eval::evaluate(&run, &device).unwrap();
    assert!(report.layers["clothing"].texture_error.is_finite());
}

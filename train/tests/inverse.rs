//! Inverse rendering (`train::fit::inverse`) and photometric texture alignment (`train::fit::align`) on a
//! real (tiny) synthetic capture: resume is bit-identical and a bad loss rolls back, the
//! fine-tuned run is a run that `load_trained` reads, photos and cameras downsample together,
//! alignment's shards merged equal the unsharded run and build a dataset, the ground truth has
//! no drift, and bad input gets one-line errors.

use burn::tensor::Device;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use train::fit::align::{AlignOptions, Shard, align};
use train::fit::inverse::{InverseOptions, inverse_dir, inverse_render};
use train::fit::trainer::{TrainOptions, train};

mod common;
use common::{tiny_capture, tiny_config};

struct Shared {
    dir: tempfile::TempDir,
    capture: PathBuf,
    run: PathBuf,
}

/// 6 frames, 3 cameras at 64², 16² maps; the tiny config trained 3 iterations.
fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (capture, dataset) = tiny_capture(dir.path(), "40..46", true);
        let run = dir.path().join("run");
        let o = TrainOptions { iterations: Some(3), ..TrainOptions::default() };
        train(&tiny_config(), &dataset, &run, &o, &|_, _, _, _| {}).unwrap();
        Shared { dir, capture, run }
    })
}

/// A private copy of the trained run (tests write into it).
fn run_copy(name: &str) -> PathBuf {
    let s = shared();
    let run = s.dir.path().join(name);
    geometry::io::copy_dir(&s.run, &run).unwrap();
    run
}

fn quiet(_: usize, _: usize, _: f64, _: f64) {}

fn metrics_without_seconds(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect()
}

#[test]
fn inverse_rendering_resumes_bit_identically() {
    let s = shared();
    let (a, b) = (run_copy("ir_straight"), run_copy("ir_resumed"));
    let opts = |n: usize, resume: bool| InverseOptions { iterations: Some(n), resume, ..InverseOptions::default() };
    let sa = inverse_render(&a, &s.capture, &opts(4, false), &quiet).unwrap();
    assert_eq!(sa.iterations, 4);
    assert!(sa.final_loss.is_finite());
    inverse_render(&b, &s.capture, &opts(2, false), &quiet).unwrap();
    // Without --resume a second run refuses to overwrite the checkpoints.
    let e = inverse_render(&b, &s.capture, &opts(4, false), &quiet).unwrap_err().to_string();
    assert!(e.contains("--resume"), "{e}");
    let sb = inverse_render(&b, &s.capture, &opts(4, true), &quiet).unwrap();
    assert_eq!(sb.resumed_from, Some(2));
    let ckpt = |r: &Path| std::fs::read(inverse_dir(r).join("checkpoints/00000004/model.bpk")).unwrap();
    assert!(ckpt(&a) == ckpt(&b), "resumed inverse rendering differs from the straight run");
    assert_eq!(metrics_without_seconds(&inverse_dir(&a)), metrics_without_seconds(&inverse_dir(&b)));
    let header = metrics_without_seconds(&inverse_dir(&a)).remove(0);
    assert_eq!(header, "iteration,total,image,clothing_mask,subject_mask,vertex,laplacian,clothing_kl");
    // The fine-tuned avatar is a run in its own right, and differs from the anchor.
    let (_, tuned, _, _) = train::run::folder::load_trained(&inverse_dir(&a), &Device::flex()).unwrap();
    let (_, anchor, _, _) = train::run::folder::load_trained(&a, &Device::flex()).unwrap();
    let flat = |m: &models::avatar::TwoLayerAvatar| -> Vec<f32> {
        m.clothing_encoder.mu.v.val().into_data().try_into_vec::<f32>().unwrap()
    };
    let d: f32 = flat(&tuned).iter().zip(flat(&anchor)).map(|(x, y)| (x - y).abs()).sum();
    assert!(d > 0.0, "inverse rendering left the clothing encoder unchanged");
}

#[test]
fn a_changed_config_is_refused_on_resume() {
    let s = shared();
    let run = run_copy("ir_config");
    let opts = |resume: bool| InverseOptions { iterations: Some(2), resume, ..InverseOptions::default() };
    inverse_render(&run, &s.capture, &opts(false), &quiet).unwrap();
    // Another λ_m in the run's config: its inverse checkpoints are from another config.
    let path = run.join("config.json");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("\"lambda_mask\": 1000.0", "\"lambda_mask\": 10.0")).unwrap();
    let e = inverse_render(&run, &s.capture, &opts(true), &quiet).unwrap_err().to_string();
    assert!(e.contains("another config"), "{e}");
}

#[test]
fn alignment_shards_merged_equal_the_unsharded_run() {
    let s = shared();
    let opts =
        |shard: Option<Shard>| AlignOptions { chunk: Some(2), iterations: Some(2), shard, ..AlignOptions::default() };
    let dir = s.dir.path();
    let whole = align(&s.run, &s.capture, &dir.join("aligned"), &opts(None), &|_, _, _| {}).unwrap();
    assert_eq!(whole.total_chunks, 3);
    assert_eq!(whole.chunks.iter().map(|c| c.frames.len()).sum::<usize>(), 6);
    let (before, after) = (whole.before.clone().unwrap(), whole.after.clone().unwrap());
    println!("drift before {before:?}\nafter {after:?}");
    assert_eq!(before.frames, 6);
    assert!(before.vertices > 100);
    let mut parts = Vec::new();
    for i in 1..=2 {
        let out = dir.join(format!("aligned_{i}"));
        let r = align(&s.run, &s.capture, &out, &opts(Some(Shard { index: i, count: 2 })), &|_, _, _| {}).unwrap();
        assert_eq!(r.total_chunks, 3);
        parts.push(out);
    }
    // Given in reverse: merge orders the parts by capture frame.
    parts.reverse();
    let merged = dir.join("aligned_merged");
    assert_eq!(register::merge(&parts, &merged).unwrap(), 6);
    // The shards' report is the unsplit one but for its timings: chunks, drift before and after.
    let report = train::fit::align::merged_report(&parts, train::run::backend::Backend::Flex).unwrap();
    let untimed = |r: &train::fit::align::AlignReport| {
        let mut v = serde_json::to_value(r).unwrap();
        v.as_object_mut().unwrap().remove("seconds");
        v["chunks"].as_array_mut().unwrap().iter_mut().for_each(|c| {
            c.as_object_mut().unwrap().remove("seconds");
        });
        v
    };
    assert_eq!(untimed(&report), untimed(&whole));
    let e = train::fit::align::merged_report(&parts[..1], train::run::backend::Backend::Flex).unwrap_err().to_string();
    assert!(e.contains("the shards hold chunks [1, 2] of the task's 3"), "{e}");
    let a = data::registered::RegisteredSequence::open(&dir.join("aligned")).unwrap();
    let m = data::registered::RegisteredSequence::open(&merged).unwrap();
    assert_eq!(a.capture_frames, m.capture_frames);
    for f in 0..6 {
        assert_eq!(a.garment_vertices(f).unwrap(), m.garment_vertices(f).unwrap(), "frame {f}");
        assert_eq!(a.body_vertices(f).unwrap(), m.body_vertices(f).unwrap(), "frame {f}");
    }
    // The aligned sequence is a registration the dataset builder reads.
    let cap = data::capture::Capture::open(&s.capture).unwrap();
    let ds_opts = data::dataset::DatasetOptions {
        geometry_size: 16,
        texture_size: 16,
        ao_size: 16,
        ao_rays: 8,
        validation_fraction: 0.4,
        ..data::dataset::DatasetOptions::default()
    };
    data::dataset::build_dataset(&cap, &a, "aligned", &ds_opts, &dir.join("aligned_dataset"), &|_, _| {}).unwrap();
}

#[test]
fn the_drift_of_the_ground_truth_is_zero() {
    // The ground truth scored against itself: no correspondence error, no drift.
    let s = shared();
    let gt = data::registered::RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let reference = data::drift::DriftReference::open(&s.capture).unwrap().unwrap();
    let frames: Vec<_> = (0..3).map(|f| (f, gt.garment_vertices(f).unwrap())).collect();
    let d = reference.score(&gt.garment_to_body, &frames).unwrap();
    assert_eq!(d.vertices, gt.garment.mesh.num_vertices());
    assert!(d.correspondence_error_mm.mean < 1e-4 && d.surface_error_mm.p95 < 1e-3, "{d:?}");
    assert!(d.texture_drift_texels.p95 < 1e-2 && d.texture_flow_texels.p95 < 1e-3, "{d:?}");
    // A constant offset is no temporal drift; one that flips sign between frames is all temporal.
    let x0 = gt.garment_vertices(0).unwrap();
    let shift = |v: geometry::Vec3| x0.iter().map(|p| *p + v).collect::<Vec<_>>();
    let v = geometry::Vec3::new(3.0, -2.0, 6.0);
    let constant = reference.score(&gt.garment_to_body, &[(0, shift(v)), (0, shift(v)), (0, shift(v))]).unwrap();
    assert!((constant.correspondence_error_mm.mean - v.length() as f64).abs() < 1e-3, "{constant:?}");
    assert!(constant.temporal_correspondence_error_mm.p95 < 1e-3, "{constant:?}");
    assert!(
        constant.texture_flow_texels.mean > 0.3 && constant.temporal_texture_flow_texels.p95 < 1e-3,
        "{constant:?}"
    );
    assert!(
        constant.texture_drift_texels.mean > 0.3 && constant.temporal_texture_drift_texels.p95 < 1e-3,
        "{constant:?}"
    );
    let flip = reference.score(&gt.garment_to_body, &[(0, shift(v)), (0, shift(-v))]).unwrap();
    assert!((flip.temporal_correspondence_error_mm.mean - v.length() as f64).abs() < 1e-3, "{flip:?}");
    let (d, dt) = (flip.texture_drift_texels.mean, flip.temporal_texture_drift_texels.mean);
    assert!(dt > 0.6 * d && dt < 1.2 * d, "{flip:?}");
    // The flow of a shift that flips is all frame-to-frame, and as large as the shift's own.
    let (f, ft) = (flip.texture_flow_texels.mean, flip.temporal_texture_flow_texels.mean);
    assert!((ft - f).abs() < 1e-3 * f.max(1.0) && (f - constant.texture_flow_texels.mean).abs() < 1e-3, "{flip:?}");
    // A capture without gt has none.
    let no_gt = s.dir.path().join("no_gt");
    std::fs::create_dir_all(&no_gt).unwrap();
    assert!(data::drift::DriftReference::open(&no_gt).unwrap().is_none());
}

#[test]
fn bad_input_gets_one_line_errors() {
    let s = shared();
    let dir = s.dir.path();
    let err = |r: Result<train::fit::align::AlignReport, train::run::error::TrainError>| r.unwrap_err().to_string();
    // A chunk longer than the sequence.
    let long = AlignOptions { chunk: Some(7), ..AlignOptions::default() };
    let e = err(align(&s.run, &s.capture, &dir.join("bad1"), &long, &|_, _, _| {}));
    assert!(e.contains("--chunk 7 is longer than the sequence (6 frames)"), "{e}");
    // More shards than chunks; a shard index past the count.
    let many = AlignOptions { chunk: Some(3), shard: Some(Shard { index: 1, count: 3 }), ..AlignOptions::default() };
    let e = err(align(&s.run, &s.capture, &dir.join("bad2"), &many, &|_, _, _| {}));
    assert!(e.contains("3 shards for 2 chunks"), "{e}");
    let e = "3/2".parse::<Shard>().unwrap_err();
    assert!(e.contains("--shard 3/2"), "{e}");
    assert!(!dir.join("bad1").exists() && !dir.join("bad2").exists());
    // A capture whose image is missing, or of another size than cameras.json says.
    let broken = dir.join("broken_capture");
    geometry::io::copy_dir(&s.capture, &broken).unwrap();
    let cap = data::capture::Capture::open(&broken).unwrap();
    let photo = cap.image_path(0, 0);
    std::fs::remove_file(&photo).unwrap();
    let opts = InverseOptions { iterations: Some(40), ..InverseOptions::default() };
    let e = inverse_render(&run_copy("ir_missing"), &broken, &opts, &quiet).unwrap_err().to_string();
    assert!(e.contains("images/cam00") && e.contains("000000.png is missing"), "{e}");
    data::image::Image8::new(32, 32, 3).write(&photo).unwrap();
    let e = inverse_render(&run_copy("ir_small"), &broken, &opts, &quiet).unwrap_err().to_string();
    assert!(e.contains(&photo.display().to_string()) && e.contains("32×32"), "{e}");
    // A capture of another set of cameras than the dataset's.
    let other = dir.join("other_capture");
    geometry::io::copy_dir(&s.capture, &other).unwrap();
    let cams = other.join("cameras.json");
    let text = std::fs::read_to_string(&cams).unwrap();
    std::fs::write(&cams, text.replacen("\"fx\":", "\"fx\":1", 1)).unwrap();
    let e = inverse_render(&run_copy("ir_other"), &other, &opts, &quiet).unwrap_err().to_string();
    assert!(e.contains("cameras.json"), "{e}");
}

#[test]
fn a_non_finite_loss_is_rolled_back() {
    let s = shared();
    let run = run_copy("ir_nan");
    // The third iteration comes right after the checkpoint at 2: the loop goes back to it and
    // skips that batch.
    let opts = InverseOptions { iterations: Some(4), inject_nan_at: vec![2], ..InverseOptions::default() };
    let sum = inverse_render(&run, &s.capture, &opts, &quiet).unwrap();
    assert_eq!((sum.iterations, sum.rolled_back), (4, 1));
    let rows = metrics_without_seconds(&inverse_dir(&run));
    let iterations: Vec<&str> = rows[1..].iter().map(|r| r.split(',').next().unwrap()).collect();
    assert_eq!(iterations, ["1", "2", "4"], "the skipped batch has no row");
    assert!(inverse_dir(&run).join("checkpoints/00000004/model.bpk").is_file());
    // Skipping the last batch still ends the run with its checkpoint.
    let run = run_copy("ir_nan_last");
    let opts = InverseOptions { iterations: Some(4), inject_nan_at: vec![3], ..InverseOptions::default() };
    let sum = inverse_render(&run, &s.capture, &opts, &quiet).unwrap();
    assert_eq!((sum.iterations, sum.rolled_back), (4, 1));
    assert!(inverse_dir(&run).join("checkpoints/00000004/model.bpk").is_file());
}

#[test]
fn photos_and_cameras_downsample_together() {
    use burn::tensor::{Tensor, TensorData};
    use models::render::{LayerScene, RenderMesh, RendererConfig};
    let s = shared();
    let device = Device::flex();
    let ds = data::dataset::UvDataset::open(&s.dir.path().join("dataset")).unwrap();
    let photos = train::fit::inverse::Photos::open(&ds, &s.capture, 2).unwrap();
    let cam = &photos.cameras[0];
    let full = photos.capture.cameras.iter().find(|c| c.name == cam.name).unwrap();
    assert_eq!(
        (cam.width, cam.height, cam.fx, cam.cx),
        (full.width / 2, full.height / 2, full.fx / 2.0, full.cx / 2.0)
    );
    let t = photos.targets(&[(0, 0)], &device).unwrap();
    let v = |x: Tensor<4>| x.into_data().try_into_vec::<f32>().unwrap();
    let photo = v(t.photo);
    // Box filter: each pixel the mean of its 2 × 2 block of the PNG.
    let ci = photos.capture.cameras.iter().position(|c| c.name == cam.name).unwrap();
    let png = photos.capture.read_image(ci, 0).unwrap();
    let (w, n) = (full.width as usize, (cam.width * cam.height) as usize);
    for (o, y, x) in [(0, 0, 0), (1, 5, 9), (2, 20, 17)] {
        let mean: f32 = [(0, 0), (0, 1), (1, 0), (1, 1)]
            .iter()
            .map(|(dy, dx)| png.data[3 * ((2 * y + dy) * w + 2 * x + dx) + o] as f32)
            .sum::<f32>()
            / 4.0;
        let got = photo[o * n + y * cam.width as usize + x];
        assert!((got - mean).abs() < 1e-4, "channel {o} at ({x}, {y}): {got} vs {mean}");
    }
    // The ground truth drawn into the scaled camera covers the downsampled subject mask: the
    // same area and centroid.
    let gt = data::registered::RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let layer = |t: &data::registered::Template, p: Vec<geometry::Vec3>| {
        let flat: Vec<f32> = p.iter().flat_map(|q| q.to_array()).collect();
        let verts = Tensor::<3>::from_data(TensorData::new(flat, [1, p.len(), 3]), &device);
        (RenderMesh::new(t.mesh.num_vertices(), &t.mesh.faces, &t.uv), verts)
    };
    let (bm, bv) = layer(&gt.body, gt.body_vertices(0).unwrap());
    let (gm, gv) = layer(&gt.garment, gt.garment_vertices(0).unwrap());
    let tex = Tensor::<4>::ones([1, 3, 8, 8], &device);
    let silhouettes = |photos: &train::fit::inverse::Photos| {
        let scene = |mesh, vertices| LayerScene { mesh, vertices, texture: tex.clone(), texel_mask: None };
        let r = RendererConfig::new().init().render(
            &photos.cameras[..1],
            &scene(&bm, bv.clone()),
            Some(&scene(&gm, gv.clone())),
        );
        let subject = v(photos.targets(&[(0, 0)], &device).unwrap().subject);
        // Area (pixels) and centroid of each mask, in the camera's pixels.
        let w = photos.cameras[0].width as usize;
        let moments = |m: &[f32]| {
            let (mut a, mut x, mut y) = (0.0, 0.0, 0.0);
            for (i, &c) in m.iter().enumerate() {
                a += c as f64;
                x += c as f64 * ((i % w) as f64 + 0.5);
                y += c as f64 * ((i / w) as f64 + 0.5);
            }
            [a, x / a, y / a]
        };
        (moments(&v(r.coverage)), moments(&subject))
    };
    // At 64² the centroids agree to 0.1 px; at 32² the subject is ~8 px wide and the antialiased
    // silhouette of so small a figure is off by up to a third of a pixel (on the demo's 256²
    // capture, scales 1, 2 and 4 agree to 0.1 full-size pixel).
    let whole = train::fit::inverse::Photos::open(&ds, &s.capture, 1).unwrap();
    for (scale, tolerance, (ours, mask)) in [(1, 0.1, silhouettes(&whole)), (2, 0.4, silhouettes(&photos))] {
        println!("scale {scale}: rendered area, centroid {ours:?}; subject mask {mask:?}");
        assert!((ours[0] / mask[0] - 1.0).abs() < 0.05, "scale {scale}: area {ours:?} vs {mask:?}");
        let off = ((ours[1] - mask[1]).powi(2) + (ours[2] - mask[2]).powi(2)).sqrt();
        assert!(off < tolerance, "scale {scale}: centroids {off} px apart: {ours:?} vs {mask:?}");
    }
}

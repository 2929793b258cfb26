//! `train::score::render` on a real (tiny) synthetic capture: the renders line up with the capture (the
//! baseline's silhouettes against the capture's segmentation; the view rays against the
//! dataset's), the report and images are written, and bad input is refused with nothing written.

use burn::tensor::Device;
use data::capture::Capture;
use data::dataset::UvDataset;
use data::registered::RegisteredSequence;
use data::shard::Shard;
use geometry::uv::UvMapping;
use models::render::RendererConfig;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use train::fit::trainer::{TrainOptions, train};
use train::run::views::view_rays;
use train::score::render::{LatentSource, RenderOptions, render_run};

mod common;
use common::{tiny_capture, tiny_config};

struct Shared {
    dir: tempfile::TempDir,
    capture: PathBuf,
    dataset: PathBuf,
    run: PathBuf,
}

/// 8 frames, 3 cameras at 64², 16² maps, 3 held out; the tiny config trained 3 iterations, and a
/// temporal CNN with window 3.
fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        // Exact labels, so that the silhouettes can be compared with the renders'.
        let (capture, dataset) = tiny_capture(dir.path(), "40..48", true);
        let cfg = tiny_config();
        let run = dir.path().join("run");
        let o = TrainOptions { iterations: Some(3), ..TrainOptions::default() };
        train(&cfg, &dataset, &run, &o, &|_, _, _, _| {}).unwrap();
        train::fit::tcn::train_tcn(
            &run,
            3,
            &train::fit::tcn::TcnOptions { iterations: Some(2), ..Default::default() },
            &Device::flex(),
        )
        .unwrap();
        Shared { dir, capture, dataset, run }
    })
}

fn options(driver: LatentSource) -> RenderOptions {
    RenderOptions {
        frames: None,
        cameras: None,
        driver,
        window: Some(3),
        renderer: RendererConfig::new(),
        images: true,
        ceiling: true,
        ceiling_size: None,
        shard: None,
    }
}

#[test]
fn the_ceiling_drawn_like_the_capture_reproduces_its_photos() {
    let s = shared();
    let ceiling = |renderer: RendererConfig, size: usize| {
        let o = RenderOptions { renderer, images: false, ceiling_size: Some(size), ..options(LatentSource::Encoder) };
        let r = render_run(&s.run, &s.capture, &s.dir.path().join(format!("ceiling_{size}")), &o, &Device::flex());
        let r = r.unwrap();
        assert_eq!(r.ceiling_size, Some(size));
        (r.held_out.ceiling.clone().expect("a synthetic capture has a ceiling"), r.held_out.baseline.clone())
    };
    // Drawn as the synthetic camera draws (one sample per pixel, the front surface only), the true
    // geometry and textures give the photos back up to the texture resampling.
    let (hard, _) = ceiling(RendererConfig::new().with_antialias(false).with_depth_falloff_mm(0.01), 512);
    // The renderer's defaults (antialiased edges, Eq. 4's c = 10 mm), and at the dataset's size.
    let (soft, _) = ceiling(RendererConfig::new(), 512);
    let (small, baseline) = ceiling(RendererConfig::new(), 16);
    println!(
        "ceiling: {:.2} dB drawn like the capture, {:.2} dB antialiased with c = 10 mm; at 16²: {:.2} dB (baseline {:.2})",
        hard.psnr_db, soft.psnr_db, small.psnr_db, baseline.psnr_db
    );
    assert!(hard.psnr_db > 40.0 && hard.mask_iou > 0.99, "{hard:?}");
    assert!(soft.psnr_db < hard.psnr_db - 3.0, "{soft:?}");
    assert!(small.psnr_db > baseline.psnr_db, "the true view-dependent texture beats the mean-view one");
}

#[test]
fn the_forced_chain_scores_the_views_training_targets() {
    // The avatar's last step driven by each view's own training target on the capture's true
    // geometry (the tiny dataset is built from it), in the dataset's cameras only: its renders
    // are the photos unwrapped and drawn back, so at least as close to the photos as the
    // mean-view baseline (equal where a texel is seen by one camera only, as at 16²) and far
    // from the untrained avatar; a de-normalisation that differed from training's would put
    // every colour off.
    let s = shared();
    let o = RenderOptions { images: true, ..options(LatentSource::Encoder) };
    let out = s.dir.path().join("forced");
    let r = render_run(&s.run, &s.capture, &out, &o, &Device::flex()).unwrap();
    let ds = UvDataset::open(&s.dataset).unwrap();
    for split in [&r.training, &r.held_out] {
        let forced = split.forced.as_ref().expect("the dataset's cameras were rendered");
        assert_eq!(forced.views, split.frames.len() * ds.manifest.cameras.len());
        assert_eq!(split.forced_per_camera.keys().collect::<Vec<_>>(), ds.manifest.cameras.iter().collect::<Vec<_>>());
        println!(
            "forced {:.2} dB / {:.4}, baseline {:.2}, ceiling {:.2}, avatar {:.2}",
            forced.psnr_db,
            forced.ssim,
            split.baseline.psnr_db,
            split.ceiling.as_ref().unwrap().psnr_db,
            split.avatar.psnr_db
        );
        assert!(forced.psnr_db > split.baseline.psnr_db - 0.05, "{forced:?} {:?}", split.baseline);
        assert!(forced.psnr_db > split.avatar.psnr_db + 2.0, "{forced:?} {:?}", split.avatar);
        assert!(forced.mask_iou > 0.99, "{forced:?}");
    }
    assert!(out.join("000005_cam00_forced.png").is_file());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Forced chain") && md.contains("| forced PSNR |"), "{md}");
}

#[test]
fn renders_line_up_with_the_capture_and_are_scored() {
    let s = shared();
    let out = s.dir.path().join("render_encoder");
    let r = render_run(&s.run, &s.capture, &out, &options(LatentSource::Encoder), &Device::flex()).unwrap();
    println!("{}", std::fs::read_to_string(out.join("report.md")).unwrap());
    // Default frames: the 3 held-out ones and 3 training frames, every camera.
    assert_eq!(r.held_out.frames, vec![5, 6, 7]);
    assert_eq!(r.training.frames.len(), 3);
    assert_eq!(r.held_out.avatar.views, 9);
    let cap = Capture::open(&s.capture).unwrap();
    let (photo, seg) = (cap.read_image(0, 5).unwrap(), cap.read_segmentation(0, 5).unwrap());
    let mask: Vec<bool> = seg.data.iter().map(|&l| l != 0).collect();
    let black = train::score::image_metrics::psnr(&photo.data, &vec![0; photo.data.len()], &mask);
    // The baseline is the capture's own (ground-truth) geometry: its silhouettes must be the
    // capture's exact segmentation up to the antialiased outline.
    for split in [&r.training, &r.held_out] {
        assert!(split.baseline.mask_iou > 0.99, "baseline mask IoU {}", split.baseline.mask_iou);
        // Colour: far above a black render's (16² textures on 64² images are blurry, so not more).
        assert!(split.baseline.psnr_db > black + 5.0, "baseline {} dB, black {black} dB", split.baseline.psnr_db);
        assert!(split.avatar.psnr_db.is_finite() && split.avatar.ssim.is_finite());
        assert!(split.avatar.mask_iou > 0.5, "avatar mask IoU {}", split.avatar.mask_iou);
    }
    let strip = data::image::Image8::read(&out.join("000005_cam00.png")).unwrap();
    assert_eq!((strip.width, strip.height, strip.channels), (192, 64, 3));
    assert!(out.join("report.json").is_file());
    // Driven by pose only, from the temporal CNN.
    let tcn =
        render_run(&s.run, &s.capture, &s.dir.path().join("render_tcn"), &options(LatentSource::Tcn), &Device::flex())
            .unwrap();
    assert!(tcn.held_out.avatar.psnr_db.is_finite() && tcn.held_out.avatar.mask_iou > 0.5);
    // `eval` scores both drivers, in geometry and in renders.
    let e = train::score::eval::evaluate(&s.run, &Device::flex()).unwrap();
    let (window, pose_driven) = e.pose_driven.as_ref().expect("pose-driven scores");
    assert_eq!(*window, 3);
    for l in ["body", "clothing"] {
        assert!(pose_driven[l].geometry_error_mm.mean.is_finite() && e.layers[l].geometry_error_mm.mean.is_finite());
    }
    // The body does not depend on the clothing's latent.
    assert!((pose_driven["body"].geometry_error_mm.mean - e.layers["body"].geometry_error_mm.mean).abs() < 1e-6);
    assert_eq!(e.images.keys().collect::<Vec<_>>(), vec!["encoder", "tcn"]);
    assert!(e.images["tcn"].views == 3 && e.notes.is_empty(), "{:?} {:?}", e.images, e.notes);
    let md = std::fs::read_to_string(s.run.join("eval/report.md")).unwrap();
    assert!(md.contains("temporal CNN, L = 3") && md.contains("| tcn |"), "{md}");
}

#[test]
fn view_rays_match_the_datasets() {
    let s = shared();
    let ds = UvDataset::open(&s.dataset).unwrap();
    let seq = RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let cap = Capture::open(&s.capture).unwrap();
    let frame = 2;
    let t = &seq.garment;
    let tsz = ds.manifest.texture_size;
    let mapping = UvMapping::new(&t.mesh.faces, t.mesh.num_vertices(), &t.uv, tsz, tsz).unwrap();
    let fk = geometry::skeleton::forward_kinematics(&seq.rig, &seq.poses[frame]);
    let posed = seq.garment_vertices(frame).unwrap();
    let stored = ds.read_frame(frame).unwrap();
    let dirs = stored.get("clothing.view_dir").unwrap().to_f32();
    let n = tsz * tsz;
    let mut worst = 0.0f32;
    for (ci, name) in ds.manifest.cameras.iter().enumerate() {
        let cam = cap.cameras.iter().find(|c| &c.name == name).unwrap();
        let ours = view_rays(&mapping.raster, &t.mesh.faces, &posed, fk.rotations[0].transpose(), cam);
        for i in 0..3 * n {
            worst = worst.max((ours[i] - dirs[ci * 3 * n + i]).abs());
        }
    }
    // The dataset stores them as f16.
    assert!(worst < 2e-3, "view rays differ from the dataset's by {worst}");
}

#[test]
fn bad_input_is_refused_and_nothing_is_written() {
    let s = shared();
    let device = Device::flex();
    let out = s.dir.path().join("refused");
    let err = |o: &RenderOptions, capture: &Path| {
        let e = render_run(&s.run, capture, &out, o, &device).unwrap_err().to_string();
        assert!(!out.exists() && !out.with_extension("partial").exists(), "{e}: something was written");
        e
    };
    let mut o = options(LatentSource::Encoder);
    o.cameras = Some(vec!["cam00".into(), "nope".into()]);
    let e = err(&o, &s.capture);
    assert!(e.contains("'nope'") && e.contains("cameras.json"), "{e}");
    let mut o = options(LatentSource::Encoder);
    o.frames = Some("6..12".parse().unwrap());
    let e = err(&o, &s.capture);
    assert!(e.contains("--frames 6..12") && e.contains("0..8"), "{e}");
    let mut o = options(LatentSource::Tcn);
    o.window = Some(5);
    let e = err(&o, &s.capture);
    assert!(e.contains("L05") && e.contains("train-tcn"), "{e}");
    // A capture whose cameras differ from the dataset's.
    let other = s.dir.path().join("other_capture");
    geometry::io::copy_dir(&s.capture, &other).unwrap();
    let cams = other.join("cameras.json");
    let text = std::fs::read_to_string(&cams).unwrap().replacen("\"fx\":", "\"fx\":1", 1);
    std::fs::write(&cams, text).unwrap();
    let e = err(&options(LatentSource::Encoder), &other);
    assert!(e.contains("cameras.json") && e.contains("does not match the dataset"), "{e}");
}

/// Shards of (frame, camera) views, the last one splitting a frame's cameras, merge into the
/// unsplit render: the same report (but for its time) and the same strips, byte for byte.
#[test]
fn render_shards_merge_into_the_unsplit_render() {
    let s = shared();
    let d = s.dir.path();
    let device = Device::flex();
    let opts = |shard| RenderOptions { shard, ..options(LatentSource::Tcn) };
    let whole = render_run(&s.run, &s.capture, &d.join("r_whole"), &opts(None), &device).unwrap();
    // 6 frames (3 held out, 3 trained) × 3 cameras in 5 shards: blocks of 3 or 4 views.
    assert_eq!(whole.total_views, 18);
    let parts: Vec<PathBuf> = (1..=5).rev().map(|i| d.join(format!("r_{i}"))).collect();
    for (k, p) in parts.iter().enumerate() {
        let r = render_run(&s.run, &s.capture, p, &opts(Some(Shard { index: 5 - k, count: 5 })), &device).unwrap();
        assert_eq!(r.views.len(), Shard { index: 5 - k, count: 5 }.block(18).len());
    }
    let merged = train::score::render::merge(&parts, &d.join("r_merged")).unwrap();
    let json = |r: &train::score::render::RenderReport| {
        let mut v = serde_json::to_value(r).unwrap();
        v.as_object_mut().unwrap().remove("seconds");
        v
    };
    assert_eq!(json(&merged), json(&whole));
    let pngs = |dir: &Path| -> Vec<(std::ffi::OsString, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "png"))
            .map(|p| (p.file_name().unwrap().to_owned(), std::fs::read(&p).unwrap()))
            .collect();
        v.sort();
        v
    };
    let (a, b) = (pngs(&d.join("r_merged")), pngs(&d.join("r_whole")));
    assert_eq!(a.len(), 18 * 4);
    assert!(a == b, "the merged strips differ from the unsplit render's");
    // A shard short, or one twice: the views do not add up, nothing is written.
    for (bad, set) in [("r_bad1", &parts[1..]), ("r_bad2", &[parts.clone(), vec![parts[0].clone()]].concat()[..])] {
        let e = train::score::render::merge(set, &d.join(bad)).unwrap_err().to_string();
        assert!(e.contains("views of the task's 18"), "{e}");
        assert!(!d.join(bad).exists());
    }
    // More shards than views.
    let e = render_run(&s.run, &s.capture, &d.join("r_many"), &opts(Some(Shard { index: 1, count: 19 })), &device)
        .unwrap_err()
        .to_string();
    assert!(e.contains("19 shards for 18 views"), "{e}");
}

//! The synthetic capture and the UV dataset against ground truth and independent references.
//! One small capture is synthesised once (6 frames, 8 cameras, 160²) and shared by the tests.

use data::AssetPaths;
use data::capture::Capture;
use data::dataset::{ClothingUv, DatasetLayers, DatasetOptions, FILL_MARGIN_TEXELS, UvDataset, build_dataset};
use data::registered::RegisteredSequence;
use data::synth::config::SynthConfig;
use data::synth::dynamics::GarmentDynamics;
use data::synth::subject::Subject;
use data::synth::{clip_poses, synthesize};
use geometry::camera::Camera;
use geometry::lbs::{lbs, pose_vertices, skinning_transforms};
use geometry::mesh::TriMesh;
use geometry::raster::vertex_visibility;
use geometry::skeleton::forward_kinematics;
use geometry::spatial::TriangleBvh;
use geometry::uv::{UvMap, UvMapping, from_uv};
use geometry::{Vec2, Vec3};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn config() -> SynthConfig {
    let mut c = SynthConfig::default();
    c.motion.frames = "30..36".into();
    c.cameras.per_ring = 3; // 3 rings × 3 = 9 cameras
    c.cameras.width = 160;
    c.cameras.height = 160;
    c.render.texture_size = 256;
    c
}

struct Shared {
    _dir: tempfile::TempDir,
    capture: PathBuf,
    clean: PathBuf,
    dataset: PathBuf,
}

/// A capture with the default detector corruption, the same without it, and a dataset.
fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let assets = AssetPaths::default();
        let capture = dir.path().join("capture");
        synthesize(&config(), &assets, &capture, &|_, _| {}).unwrap();
        let mut clean_cfg = config();
        clean_cfg.detector.label_flip_probability = 0.0;
        clean_cfg.detector.keypoint_dropout = 0.0;
        let clean = dir.path().join("clean");
        synthesize(&clean_cfg, &assets, &clean, &|_, _| {}).unwrap();
        let dataset = dir.path().join("dataset");
        let cap = Capture::open(&capture).unwrap();
        let seq = RegisteredSequence::open(&capture.join("gt")).unwrap();
        let opts = DatasetOptions { geometry_size: 256, texture_size: 128, ao_size: 64, ..DatasetOptions::default() };
        build_dataset(&cap, &seq, "ground truth", &opts, &dataset, &|_, _| {}).unwrap();
        Shared { _dir: dir, capture, clean, dataset }
    })
}

fn percentile(mut v: Vec<f32>, p: f32) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * p).round() as usize]
}

/// Point-in-triangle by brute force (independent of the rasteriser): is the pixel centre inside?
fn covered_by_projection(cam: &Camera, meshes: &[&TriMesh]) -> Vec<bool> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut mask = vec![false; w * h];
    for m in meshes {
        for f in &m.faces {
            let Some(p) =
                f.iter().map(|&i| cam.project(m.positions[i as usize]).map(|x| x.0)).collect::<Option<Vec<Vec2>>>()
            else {
                continue;
            };
            let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
            let area = (p[1] - p[0]).perp_dot(p[2] - p[0]);
            if area.abs() < 1e-9 {
                continue;
            }
            for y in (lo.y.floor().max(0.0) as usize)..(hi.y.ceil().min(h as f32) as usize) {
                for x in (lo.x.floor().max(0.0) as usize)..(hi.x.ceil().min(w as f32) as usize) {
                    let c = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                    let e = [
                        (p[1] - p[0]).perp_dot(c - p[0]),
                        (p[2] - p[1]).perp_dot(c - p[1]),
                        (p[0] - p[2]).perp_dot(c - p[2]),
                    ];
                    if e.iter().all(|v| v * area.signum() >= 0.0) {
                        mask[y * w + x] = true;
                    }
                }
            }
        }
    }
    mask
}

fn gt_meshes(seq: &RegisteredSequence, f: usize) -> (TriMesh, TriMesh) {
    (
        TriMesh::new(seq.body_vertices(f).unwrap(), seq.body.mesh.faces.clone()),
        TriMesh::new(seq.garment_vertices(f).unwrap(), seq.garment.mesh.faces.clone()),
    )
}

#[test]
fn rendered_subject_mask_matches_the_projected_ground_truth() {
    let s = shared();
    let cap = Capture::open(&s.clean).unwrap();
    let seq = RegisteredSequence::open(&s.clean.join("gt")).unwrap();
    let (mut inter, mut union) = (0usize, 0usize);
    for f in [0, 5] {
        let (b, g) = gt_meshes(&seq, f);
        for (ci, cam) in cap.cameras.iter().enumerate() {
            let labels = cap.read_segmentation(ci, f).unwrap();
            let reference = covered_by_projection(cam, &[&b, &g]);
            for (l, r) in labels.data.iter().zip(&reference) {
                let ours = *l != 0;
                inter += (ours && *r) as usize;
                union += (ours || *r) as usize;
            }
        }
    }
    let iou = inter as f64 / union as f64;
    println!("subject mask IoU vs projected ground truth: {iou:.5} ({union} pixels)");
    assert!(iou > 0.995, "IoU {iou}");
}

#[test]
fn scan_points_lie_within_noise_of_the_ground_truth_surface() {
    let s = shared();
    let cap = Capture::open(&s.capture).unwrap();
    let seq = RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let mut d = Vec::new();
    for f in [0, 3] {
        let (b, g) = gt_meshes(&seq, f);
        let (bb, gb) = (TriangleBvh::new(&b), TriangleBvh::new(&g));
        let scan = cap.read_scan(f).unwrap();
        assert!(scan.positions.len() > 10_000 && scan.normals.is_some());
        for p in &scan.positions {
            let db = bb.closest_point(*p).unwrap().distance;
            let dg = gb.closest_point(*p).unwrap().distance;
            d.push(db.min(dg));
        }
    }
    let mean = d.iter().sum::<f32>() / d.len() as f32;
    let p99 = percentile(d.clone(), 0.99);
    println!("scan → ground-truth surface: mean {mean:.3} mm, p99 {p99:.3} mm over {} points", d.len());
    // σ = 1 mm along the rays, averaged per 8 mm voxel.
    assert!(mean < 1.0 && p99 < 4.0, "mean {mean} p99 {p99}");
}

#[test]
fn segmentation_labels_agree_with_ground_truth_visibility() {
    let s = shared();
    for (path, min_acc) in [(&s.clean, 0.96), (&s.capture, 0.93)] {
        let cap = Capture::open(path).unwrap();
        let seq = RegisteredSequence::open(&path.join("gt")).unwrap();
        let (mut right, mut total) = (0usize, 0usize);
        for f in [0, 5] {
            let (b, g) = gt_meshes(&seq, f);
            let (bn, gn) = (b.vertex_normals(), g.vertex_normals());
            let under: Vec<bool> = {
                let mut u = vec![false; b.num_vertices()];
                seq.garment_to_body.iter().for_each(|&v| u[v as usize] = true);
                u
            };
            for (ci, cam) in cap.cameras.iter().enumerate() {
                let labels = cap.read_segmentation(ci, f).unwrap();
                let frags = geometry::raster::rasterize(cam, &[&b, &g], false);
                // Interior pixels only: the vertex's 3×3 neighbourhood inside the projected subject
                // (at silhouettes a visible vertex can fall on a background pixel centre).
                let inside = covered_by_projection(cam, &[&b, &g]);
                let w = cam.width as usize;
                let interior = |px: Vec2| {
                    let (x, y) = (px.x as usize, px.y as usize);
                    x >= 1
                        && y >= 1
                        && x + 1 < w
                        && y + 1 < cam.height as usize
                        && (0..9).all(|k| inside[(y + k / 3 - 1) * w + x + k % 3 - 1])
                };
                for (mesh, n, want_cloth) in [(&g, &gn, true), (&b, &bn, false)] {
                    let vis = vertex_visibility(cam, &frags, &mesh.positions, n, 2.0);
                    for (v, p) in mesh.positions.iter().enumerate() {
                        if !vis[v] || (!want_cloth && under[v]) {
                            continue;
                        }
                        let (px, _) = cam.project(*p).unwrap();
                        if !interior(px) {
                            continue;
                        }
                        let l = labels.data[px.y as usize * labels.width + px.x as usize];
                        total += 1;
                        right += ((l == 1) == want_cloth && l != 0) as usize;
                    }
                }
            }
        }
        let acc = right as f64 / total as f64;
        println!(
            "{}: label accuracy at visible vertices {acc:.4} ({total})",
            path.file_name().unwrap().to_string_lossy()
        );
        assert!(acc > min_acc, "accuracy {acc}");
    }
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn garment_keeps_clearance_and_its_lag_follows_acceleration() {
    // Dynamics alone over 4 s of the default clip (no rendering).
    let mut cfg = SynthConfig::default();
    cfg.motion.frames = "1..121".into();
    let assets = AssetPaths::default();
    let subject = Subject::build(&cfg, &assets).unwrap();
    let (_, poses) = clip_poses(&cfg, &subject, &assets).unwrap();
    let (body, garment) = (&subject.body, &subject.garment);
    let dt = 1.0 / cfg.motion.fps;
    let mut dynamics: Option<GarmentDynamics> = None;
    let mut targets = Vec::new();
    let mut positions = Vec::new();
    let (mut min_clear, mut min_surface) = (f32::INFINITY, f32::INFINITY);
    let (mut close_samples, mut inside_samples, mut all_samples) = (0usize, 0usize, 0usize);
    // Points inside each face other than the dynamics' own samples (centroid, edge midpoints).
    let inside = [[0.6, 0.2, 0.2], [0.2, 0.6, 0.2], [0.2, 0.2, 0.6], [0.25, 0.25, 0.5], [0.5, 0.25, 0.25]];
    for pose in &poses {
        let b =
            TriMesh::new(pose_vertices(&body.rig, &body.weights, &body.mesh.positions, pose), body.mesh.faces.clone());
        let target = pose_vertices(&body.rig, &garment.weights, &garment.mesh.positions, pose);
        let bvh = TriangleBvh::new(&b);
        let d = dynamics.get_or_insert_with(|| GarmentDynamics::new(&target, &garment.mesh.faces, &cfg.dynamics));
        d.step(&target, dt, &b, &bvh);
        for sd in bvh.signed_distances(&d.positions) {
            min_clear = min_clear.min(sd);
        }
        let x = &d.positions;
        let samples: Vec<Vec3> = garment
            .mesh
            .faces
            .iter()
            .flat_map(|f| inside.iter().map(move |b| (0..3).map(|k| x[f[k] as usize] * b[k]).sum::<Vec3>()))
            .collect();
        for sd in bvh.signed_distances(&samples) {
            min_surface = min_surface.min(sd);
            close_samples += usize::from(sd < cfg.dynamics.min_clearance_mm - 1.0);
            inside_samples += usize::from(sd < 0.0);
            all_samples += 1;
        }
        targets.push(target);
        positions.push(d.spring_state().to_vec());
    }
    println!(
        "minimum garment clearance over {} frames: vertices {min_clear:.3} mm, inside faces {min_surface:.3} mm; \
         face points closer than ε − 1 mm: {close_samples}, inside the body: {inside_samples} of {all_samples}",
        poses.len()
    );
    assert!(min_clear >= cfg.dynamics.min_clearance_mm - 0.05, "clearance {min_clear} mm");
    // The surface between the vertices keeps it too, except where the body pinches the garment
    // (1.9 % of face points are closer than ε − 1 mm without the dynamics' surface push; 0.25 % with it).
    let close = close_samples as f64 / all_samples as f64;
    assert!(close < 0.005, "{:.3} % of face points closer than ε − 1 mm", 100.0 * close);
    // The spring's offset from the skinned target (before the surface push, whose crease
    // projections are static) vs the target's recent acceleration — the change of its
    // velocity over the last frame (≈ 0.033 s, a sixth of the 5 Hz spring's period): o ≈ −ÿ / k.
    let (mut sxy, mut sxx, mut syy) = (0f64, 0f64, 0f64);
    let n = 1;
    for t in n + 1..poses.len() {
        for v in 0..targets[t].len() {
            let vel = |t: usize| (targets[t][v] - targets[t - 1][v]) / dt;
            let acc = (vel(t) - vel(t - n)) / (n as f32 * dt);
            let o = positions[t][v] - targets[t][v];
            for k in 0..3 {
                let (x, y) = ((-acc[k]) as f64, o[k] as f64);
                sxy += x * y;
                sxx += x * x;
                syy += y * y;
            }
        }
    }
    let r = sxy / (sxx * syy).sqrt();
    println!("correlation of garment offset with −(recent target acceleration): {r:.3}");
    assert!(r > 0.6, "correlation {r}");
}

#[test]
fn a_capture_starting_mid_clip_starts_with_the_garments_lag_built_up() {
    // Three tiny captures (one camera, 32²): A from the clip's frame 1, B from frame 5 with the
    // pre-roll (which reaches back to frame 1, so it replays A's first four frames unrecorded),
    // C from frame 5 without it.
    let tiny = |frames: &str, preroll: usize| {
        let mut c = SynthConfig::default();
        c.motion.frames = frames.into();
        c.dynamics.preroll_frames = preroll;
        c.cameras.rings = vec![[200.0, 2600.0]];
        c.cameras.per_ring = 1;
        (c.cameras.width, c.cameras.height) = (32, 32);
        (c.render.texture_size, c.render.ao_rays) = (64, 4);
        c
    };
    let (dir, assets) = (tempfile::tempdir().unwrap(), AssetPaths::default());
    let garment = |frames: &str, preroll: usize, name: &str| {
        let out = dir.path().join(name);
        synthesize(&tiny(frames, preroll), &assets, &out, &|_, _| {}).unwrap();
        let seq = RegisteredSequence::open(&out.join("gt")).unwrap();
        (0..seq.num_frames()).map(|f| seq.garment_vertices(f).unwrap()).collect::<Vec<_>>()
    };
    let (a, b, c) = (garment("1..7", 0, "a"), garment("5..7", 30, "b"), garment("5..7", 0, "c"));
    let mean_distance =
        |p: &[Vec3], q: &[Vec3]| p.iter().zip(q).map(|(x, y)| (*x - *y).length()).sum::<f32>() / p.len() as f32;
    for f in 0..2 {
        assert_eq!(b[f], a[f + 4], "frame {f}: the pre-rolled garment is the one captured from frame 1");
    }
    let (late, next) = (mean_distance(&c[0], &a[4]), mean_distance(&c[1], &a[5]));
    println!("garment started at rest on frame 5 vs. moving since frame 1: {late:.2} mm, a frame later {next:.2} mm");
    assert!(late > 1.0, "starting at rest should lag the moving garment: {late} mm");
}

/// Reads a [C, S, S] tensor as a UV map for from_uv.
fn planar_map(values: &[f32], channels: usize, size: usize) -> UvMap {
    UvMap::from_planar(values, channels, size, vec![true; size * size])
}

#[test]
fn geometry_maps_decode_back_to_the_posed_ground_truth() {
    let s = shared();
    let ds = UvDataset::open(&s.dataset).unwrap();
    let seq = RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let g = ds.manifest.geometry_size;
    for (li, layer) in ["body", "clothing"].iter().enumerate() {
        let t = if li == 0 { &seq.body } else { &seq.garment };
        let w = if li == 0 { &seq.body_weights } else { &seq.garment_weights };
        let mapping = UvMapping::new(&t.mesh.faces, t.mesh.num_vertices(), &t.uv, g, g).unwrap();
        let mean = ds.constants[&format!("{layer}.mean")].to_f32();
        let mut errs = Vec::new();
        for f in [0, 4] {
            let frame = ds.read_frame(f).unwrap();
            let map = planar_map(&frame[&format!("{layer}.geometry")].to_f32(), 3, g);
            let off = from_uv(&mapping, &map);
            let rest: Vec<Vec3> = (0..t.mesh.num_vertices())
                .map(|v| {
                    Vec3::new(
                        off[3 * v] + mean[3 * v],
                        off[3 * v + 1] + mean[3 * v + 1],
                        off[3 * v + 2] + mean[3 * v + 2],
                    )
                })
                .collect();
            let fk = forward_kinematics(&seq.rig, &seq.poses[f]);
            let posed = lbs(&rest, w, &skinning_transforms(&seq.rig, &fk));
            let truth = if li == 0 { seq.body_vertices(f).unwrap() } else { seq.garment_vertices(f).unwrap() };
            errs.extend(posed.iter().zip(&truth).map(|(a, b)| (*a - *b).length()));
        }
        let mean_e = errs.iter().sum::<f32>() / errs.len() as f32;
        let max_e = errs.iter().cloned().fold(0.0, f32::max);
        let far = errs.iter().filter(|e| **e > 5.0).count() as f32 / errs.len() as f32;
        println!(
            "{layer}: from_uv + mean + LBS vs ground truth at {g}²: mean {mean_e:.3} mm, max {max_e:.3} mm, \
             {:.2} % beyond 5 mm",
            100.0 * far
        );
        // The lagging garment's unposed offsets change faster than a texel where the push-out
        // holds it off a crease (the capture starts mid-clip with its lag built up: 13 of its
        // 2157 vertices beyond 5 mm in frame 0, the worst 12.8 mm).
        assert!(mean_e < 1.0 && far < 0.01 && max_e < 15.0, "{layer}: mean {mean_e} max {max_e} beyond 5 mm {far}");
    }
}

#[test]
fn unwrapped_texels_equal_the_rendered_colour_and_ao_is_plausible() {
    let s = shared();
    let ds = UvDataset::open(&s.dataset).unwrap();
    let cap = Capture::open(&s.capture).unwrap();
    let seq = RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let tsz = ds.manifest.texture_size;
    let f = 2;
    let frame = ds.read_frame(f).unwrap();
    // Each visible texel's colour must be the image's colour where the texel's surface point projects.
    let (b, g) = gt_meshes(&seq, f);
    let mut diffs = Vec::new();
    for (li, mesh) in [&b, &g].iter().enumerate() {
        let layer = ["body", "clothing"][li];
        let t = if li == 0 { &seq.body } else { &seq.garment };
        let raster = geometry::uv::rasterize(&t.uv, tsz, tsz);
        let tex = frame[&format!("{layer}.texture")].to_f32();
        let vis = frame[&format!("{layer}.visibility")].to_f32();
        for ci in 0..ds.manifest.cameras.len() {
            let im = cap.read_image(ci, f).unwrap();
            for i in 0..tsz * tsz {
                if vis[ci * tsz * tsz + i] == 0.0 {
                    continue;
                }
                let fv = t.mesh.faces[raster.texel_face[i] as usize];
                let bc = raster.texel_bary[i];
                let p: Vec3 = (0..3).map(|k| mesh.positions[fv[k] as usize] * bc[k]).sum();
                let (px, _) = cap.cameras[ci].project(p).unwrap();
                let pix = im.pixel(px.x as usize, px.y as usize);
                for k in 0..3 {
                    diffs.push((tex[(ci * 3 + k) * tsz * tsz + i] - pix[k] as f32).abs());
                }
            }
        }
    }
    let med = percentile(diffs.clone(), 0.5);
    let p90 = percentile(diffs.clone(), 0.9);
    println!(
        "unwrapped texel vs image pixel at its projection: median {med:.1}, p90 {p90:.1} (0..255) over {} values",
        diffs.len()
    );
    assert!(diffs.len() > 10_000 && med <= 3.0 && p90 <= 30.0, "median {med} p90 {p90}");
    // AO: in [0, 1], and darker in the armpits than on the chest (clothing layer, rest-pose regions).
    let asz = ds.manifest.ao_size;
    let ao = frame["clothing.ao"].to_f32();
    assert!(ao.iter().all(|a| (0.0..=1.0).contains(a)));
    let mapping =
        UvMapping::new(&seq.garment.mesh.faces, seq.garment.mesh.num_vertices(), &seq.garment.uv, asz, asz).unwrap();
    let per_vertex = from_uv(&mapping, &planar_map(&ao, 1, asz));
    let rest = &seq.garment.mesh.positions;
    let joint = |n: &str| seq.rig.rest[seq.rig.index(n).unwrap()];
    let region_mean = |centre: Vec3, r: f32| {
        let vals: Vec<f32> =
            (0..rest.len()).filter(|&v| (rest[v] - centre).length() < r).map(|v| per_vertex[v]).collect();
        assert!(!vals.is_empty());
        vals.iter().sum::<f32>() / vals.len() as f32
    };
    let armpit = |side: &str| {
        let a = joint(&format!("{side}Arm"));
        region_mean(Vec3::new(a.x * 0.75, a.y - 90.0, a.z), 50.0)
    };
    let spine = joint("Spine1");
    let chest = region_mean(Vec3::new(spine.x, spine.y, rest.iter().map(|p| p.z).fold(f32::MIN, f32::max)), 70.0);
    let (left, right) = (armpit("Left"), armpit("Right"));
    println!("clothing AO: chest {chest:.3}, left armpit {left:.3}, right armpit {right:.3}");
    assert!(left < chest - 0.1 && right < chest - 0.1);
}

#[test]
fn a_filled_clothing_layout_unwraps_the_same_photos_onto_more_texels() {
    let s = shared();
    let cap = Capture::open(&s.capture).unwrap();
    let seq = RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts =
        DatasetOptions { geometry_size: 32, texture_size: 64, ao_size: 16, ao_rays: 4, ..DatasetOptions::default() };
    let fill = DatasetOptions { clothing_uv: ClothingUv::Fill, ..opts.clone() };
    let (a, b) = (dir.path().join("template"), dir.path().join("fill"));
    build_dataset(&cap, &seq, "ground truth", &opts, &a, &|_, _| {}).unwrap();
    build_dataset(&cap, &seq, "ground truth", &fill, &b, &|_, _| {}).unwrap();
    let (ta, tb) = (UvDataset::open(&a).unwrap(), UvDataset::open(&b).unwrap());
    assert_eq!((ta.manifest.clothing_uv, tb.manifest.clothing_uv), (ClothingUv::Template, ClothingUv::Fill));
    // The dataset's copy of the registration carries the layout: its box is the map less 2 texels.
    let box_of = |l: &geometry::uv::UvLayout| {
        let used = l.face_uvs.iter().flatten().map(|&i| l.uvs[i as usize]);
        used.fold((Vec2::splat(9.0), Vec2::splat(-9.0)), |(lo, hi), p| (lo.min(p), hi.max(p)))
    };
    let layout = &tb.registration.garment.uv;
    let m = FILL_MARGIN_TEXELS / 32.0;
    let (lo, hi) = box_of(layout);
    assert!((lo - Vec2::splat(m)).abs().max_element() < 1e-5 && (hi - Vec2::splat(1.0 - m)).abs().max_element() < 1e-5);
    assert_eq!(ta.registration.garment.uv.uvs, seq.garment.uv.uvs, "the template layout is the registration's");
    // Every visible texel of the filled clothing texture is the photo's colour where its surface
    // point projects (the layout read back from the dataset's own copy).
    let f = 2;
    let frame = tb.read_frame(f).unwrap();
    let (_, garment) = gt_meshes(&seq, f);
    let raster = geometry::uv::rasterize(layout, 64, 64);
    let (tex, vis) = (frame["clothing.texture"].to_f32(), frame["clothing.visibility"].to_f32());
    let mut diffs = Vec::new();
    for ci in 0..tb.manifest.cameras.len() {
        let im = cap.read_image(ci, f).unwrap();
        for i in (0..64 * 64).filter(|&i| vis[ci * 64 * 64 + i] != 0.0) {
            let fv = seq.garment.mesh.faces[raster.texel_face[i] as usize];
            let p: Vec3 = (0..3).map(|k| garment.positions[fv[k] as usize] * raster.texel_bary[i][k]).sum();
            let (px, _) = cap.cameras[ci].project(p).unwrap();
            // Bilinear between the four pixel centres around the point (centres at +0.5).
            let (x, y) = (px.x - 0.5, px.y - 0.5);
            let (x0, y0, fx, fy) = (x.floor() as usize, y.floor() as usize, x - x.floor(), y - y.floor());
            let at = |x: usize, y: usize, k: usize| im.pixel(x.min(im.width - 1), y.min(im.height - 1))[k] as f32;
            diffs.extend((0..3).map(|k| {
                let top = at(x0, y0, k) * (1.0 - fx) + at(x0 + 1, y0, k) * fx;
                let bottom = at(x0, y0 + 1, k) * (1.0 - fx) + at(x0 + 1, y0 + 1, k) * fx;
                (tex[(ci * 3 + k) * 64 * 64 + i] - (top * (1.0 - fy) + bottom * fy)).abs()
            }));
        }
    }
    let (med, p90) = (percentile(diffs.clone(), 0.5), percentile(diffs.clone(), 0.9));
    println!("filled layout: unwrapped texel vs the photo at its projection: median {med:.2}, p90 {p90:.2}");
    assert!(diffs.len() > 3_000 && med <= 1.0 && p90 <= 3.0, "{} values, median {med}, p90 {p90}", diffs.len());
    // The seen texels grow like the chart's box (the template's box against the map less its
    // margins), and the geometry map holds the garment closer.
    let area = |l| {
        let (lo, hi) = box_of(l);
        (hi - lo).x * (hi - lo).y
    };
    let expected = area(layout) / area(&seq.garment.uv);
    let seen = |ds: &UvDataset| {
        let v = ds.read_frame(f).unwrap()["clothing.visibility"].to_f32();
        (0..64 * 64).filter(|&i| (0..ds.manifest.cameras.len()).any(|c| v[c * 64 * 64 + i] != 0.0)).count() as f32
    };
    let ratio = seen(&tb) / seen(&ta);
    let floor = |ds: &UvDataset| ds.manifest.layers["clothing"].geometry_floor_mm.unwrap().mean;
    println!(
        "filled / template: {ratio:.2}× the seen texels (the boxes: {expected:.2}×), geometry floor {} → {} mm",
        floor(&ta),
        floor(&tb)
    );
    assert!(expected > 2.0 && (ratio / expected - 1.0).abs() < 0.1, "ratio {ratio}, expected {expected}");
    assert!(floor(&tb) < floor(&ta), "floors {} {}", floor(&ta), floor(&tb));
    // The single-layer dataset has no clothing layer to lay out.
    let single = DatasetOptions { layers: DatasetLayers::Single, ..fill };
    let e = build_dataset(&cap, &seq, "ground truth", &single, &dir.path().join("single"), &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("single-layer") && !dir.path().join("single").exists(), "{e}");
}

#[test]
fn broken_capture_folders_give_clear_errors() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let fresh = |name: &str| {
        let p = dir.path().join(name);
        geometry::io::copy_dir(&s.clean, &p).unwrap();
        p
    };
    let err = |p: &Path| Capture::open(p).unwrap_err().to_string();
    assert!(Capture::open(&s.clean).is_ok());
    // A missing camera folder.
    let p = fresh("missing_camera");
    std::fs::remove_dir_all(p.join("images/cam04")).unwrap();
    let e = err(&p);
    assert!(e.contains("images/cam04") && e.contains("missing"), "{e}");
    // An image of the wrong size.
    let p = fresh("wrong_size");
    data::image::Image8::new(100, 80, 3).write(&p.join("images/cam02/000003.png")).unwrap();
    let e = err(&p);
    assert!(e.contains("cam02/000003.png") && e.contains("100×80"), "{e}");
    // A frame gap.
    let p = fresh("gap");
    std::fs::remove_file(p.join("segmentation/cam01/000002.png")).unwrap();
    let e = err(&p);
    assert!(e.contains("segmentation/cam01") && e.contains("frame gap") && e.contains("000002"), "{e}");
    // A frame count far past the files (found by the fuzzer: a table of that many frames was
    // allocated and the process aborted): the first missing frame is named.
    let p = fresh("count");
    let meta = std::fs::read_to_string(p.join("capture.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&meta).unwrap();
    v["num_frames"] = serde_json::json!(1_844_674_407_370u64);
    std::fs::write(p.join("capture.json"), v.to_string()).unwrap();
    let e = err(&p);
    assert!(e.contains("images/cam00") && e.contains("frame gap: 000006.png is missing"), "{e}");
    // A scan missing, a corrupt cameras.json, a camera not in cameras.json.
    let p = fresh("scan");
    std::fs::remove_file(p.join("scans/000005.ply")).unwrap();
    assert!(err(&p).contains("000005.ply is missing"));
    let p = fresh("cams");
    std::fs::write(p.join("cameras.json"), "[{\"name\": 1}").unwrap();
    let e = err(&p);
    assert!(e.contains("cameras.json") && e.contains("invalid JSON"), "{e}");
    // Keypoints: a value past f32's range, a camera with one keypoint too few.
    let p = fresh("keypoints");
    let cap = Capture::open(&p).unwrap();
    let k3 = cap.keypoints3d_path(1);
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&k3).unwrap()).unwrap();
    v[0][1] = serde_json::json!(1e39);
    std::fs::write(&k3, v.to_string()).unwrap();
    let e = cap.read_keypoints3d(1).unwrap_err().to_string();
    // Refused as it is read (serde_json with float_roundtrip: an f32 past its range).
    assert!(e.contains("000001.json") && e.contains("number out of range"), "{e}");
    let k2 = cap.keypoints2d_path(2);
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&k2).unwrap()).unwrap();
    v["cam03"].as_array_mut().unwrap().pop();
    std::fs::write(&k2, v.to_string()).unwrap();
    let e = cap.read_keypoints2d(2).unwrap_err().to_string();
    assert!(
        e.contains("000002.json") && e.contains("camera 'cam03'") && e.contains("keypoints, capture.json names"),
        "{e}"
    );
    // The registered meshes and the capture must agree on the frame count.
    let p = fresh("frames");
    let poses = p.join("gt/poses.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&poses).unwrap()).unwrap();
    v["poses"].as_array_mut().unwrap().pop();
    std::fs::write(&poses, v.to_string()).unwrap();
    let e = RegisteredSequence::open(&p.join("gt")).unwrap_err().to_string();
    assert!(e.contains("poses.json") && e.contains("5 poses for 6 frames"), "{e}");
}

#[test]
fn a_truncated_dataset_frame_is_refused_when_the_dataset_opens() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    geometry::io::copy_dir(&s.dataset, &ds).unwrap();
    let frame = UvDataset::open(&ds).unwrap().frame_path(3);
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..bytes.len() - 100]).unwrap();
    let e = UvDataset::open(&ds).unwrap_err().to_string();
    assert!(e.contains(&frame.display().to_string()) && e.contains("truncated"), "{e}");
}

/// A registration of part of a capture (`capture_frames`) builds dataset frames from the right
/// capture images: capture frames 3 and 4 of the ground truth, registered alone, unwrap exactly
/// the textures and visibilities that the whole sequence's dataset has at frames 3 and 4.
#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn a_registered_frame_subset_reads_its_capture_frames() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let full = RegisteredSequence::open(&s.capture.join("gt")).unwrap();
    let picked = [3usize, 4];
    let sub_root = dir.path().join("subset");
    let sub = RegisteredSequence {
        root: sub_root.clone(),
        poses: picked.iter().map(|&f| full.poses[f].clone()).collect(),
        capture_frames: picked.to_vec(),
        ..full.clone()
    };
    sub.write_header(&sub_root).unwrap();
    for (i, &f) in picked.iter().enumerate() {
        let (b, g) = gt_meshes(&full, f);
        RegisteredSequence::write_frame(&sub_root, i, &b, &g).unwrap();
    }
    let sub = RegisteredSequence::open(&sub_root).unwrap();
    assert_eq!(sub.capture_frames, picked);
    let cap = Capture::open(&s.capture).unwrap();
    let opts = DatasetOptions { geometry_size: 256, texture_size: 128, ao_size: 64, ..DatasetOptions::default() };
    let out = dir.path().join("dataset");
    build_dataset(&cap, &sub, "subset", &opts, &out, &|_, _| {}).unwrap();
    let (a, whole) = (UvDataset::open(&out).unwrap(), UvDataset::open(&s.dataset).unwrap());
    for (i, &f) in picked.iter().enumerate() {
        let (x, y) = (a.read_frame(i).unwrap(), whole.read_frame(f).unwrap());
        for key in ["body.texture", "clothing.texture", "body.visibility", "clothing.visibility"] {
            assert_eq!(x[key].to_f32(), y[key].to_f32(), "{key} of capture frame {f}");
        }
    }
    // A capture frame past the capture is refused, naming the registration.
    let bad_root = dir.path().join("bad");
    RegisteredSequence { root: bad_root.clone(), capture_frames: vec![3, 99], ..sub.clone() }
        .write_header(&bad_root)
        .unwrap();
    for i in 0..2 {
        let (b, g) = gt_meshes(&full, 3);
        RegisteredSequence::write_frame(&bad_root, i, &b, &g).unwrap();
    }
    let err = build_dataset(
        &cap,
        &RegisteredSequence::open(&bad_root).unwrap(),
        "bad",
        &opts,
        &dir.path().join("d2"),
        &|_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("bad") && err.contains("registered capture frame 99"), "{err}");
}

/// A copy of `from` whose RGB images are JPEGs (quality 95, encoded by the `image` crate), the
/// cameras in `cameras` only (all when empty), as `.{ext}`.
fn jpeg_copy(from: &Path, to: &Path, ext: &str, cameras: &[&str]) {
    use image::ImageEncoder;
    geometry::io::copy_dir(from, to).unwrap();
    for cam in std::fs::read_dir(to.join("images")).unwrap() {
        let cam = cam.unwrap().path();
        if !cameras.is_empty() && !cameras.contains(&cam.file_name().unwrap().to_str().unwrap()) {
            continue;
        }
        for e in std::fs::read_dir(&cam).unwrap() {
            let png = e.unwrap().path();
            let im = image::open(&png).unwrap().into_rgb8();
            let out = std::fs::File::create(png.with_extension(ext)).unwrap();
            image::codecs::jpeg::JpegEncoder::new_with_quality(out, 95)
                .write_image(im.as_raw(), im.width(), im.height(), image::ExtendedColorType::Rgb8)
                .unwrap();
            std::fs::remove_file(&png).unwrap();
        }
    }
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn a_capture_with_jpeg_images_opens_and_reads_close_to_the_png_one() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let png = Capture::open(&s.clean).unwrap();
    assert_eq!(png.image_extension, "png");
    for ext in ["jpg", "jpeg"] {
        let p = dir.path().join(ext);
        jpeg_copy(&s.clean, &p, ext, &[]);
        let jpg = Capture::open(&p).unwrap();
        assert_eq!(jpg.image_extension, ext);
        assert!(jpg.image_path(3, 2).ends_with(format!("images/cam03/000002.{ext}")));
        let (mut diffs, mut subject) = (Vec::new(), Vec::new());
        for f in [0, 5] {
            for c in 0..jpg.cameras.len() {
                let (a, b) = (png.read_image(c, f).unwrap(), jpg.read_image(c, f).unwrap());
                assert_eq!((b.width, b.height, b.channels), (a.width, a.height, 3));
                let labels = png.read_segmentation(c, f).unwrap();
                for (i, (x, y)) in a.data.iter().zip(&b.data).enumerate() {
                    let d = x.abs_diff(*y) as f32;
                    diffs.push(d);
                    if labels.data[i / 3] != 0 {
                        subject.push(d);
                    }
                }
            }
        }
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        let (all, on) = (mean(&diffs), mean(&subject));
        let (p99, max) = (percentile(subject.clone(), 0.99), percentile(subject.clone(), 1.0));
        println!(
            ".{ext} vs .png images: mean {all:.3} over all {} values; on the subject mean {on:.3}, p99 {p99}, max {max} \
             (0..255, {} values)",
            diffs.len(),
            subject.len()
        );
        // Lossy but close: quality 95 keeps the shading within a level or two; the largest
        // errors are the ringing at the silhouette and the garment's printed pattern.
        assert!(subject.len() > 50_000 && on > 0.2 && on < 4.0 && p99 <= 16.0, "subject mean {on} p99 {p99}");
        assert!(all < on, "the black background is nearly exact");
        // Segmentations stay PNG and read the same.
        assert_eq!(jpg.read_segmentation(4, 3).unwrap(), png.read_segmentation(4, 3).unwrap());
    }
    // One extension per capture.
    let p = dir.path().join("mixed");
    jpeg_copy(&s.clean, &p, "jpg", &["cam05"]);
    let e = Capture::open(&p).unwrap_err().to_string();
    assert!(e.contains("cam05/000000.jpg") && e.contains("one extension"), "{e}");
    let p = dir.path().join("both");
    jpeg_copy(&s.clean, &p, "jpg", &[]);
    std::fs::copy(s.clean.join("images/cam00/000000.png"), p.join("images/cam00/000000.png")).unwrap();
    let e = Capture::open(&p).unwrap_err().to_string();
    assert!(e.contains("images/cam00") && e.contains(".png and .jpg"), "{e}");
    // A corrupt JPEG: garbage fails at open (its header), a truncated one when read; both name it.
    std::fs::remove_file(p.join("images/cam00/000000.png")).unwrap();
    let bad = p.join("images/cam02/000004.jpg");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let cap = Capture::open(&p).unwrap();
    let e = cap.read_image(2, 4).unwrap_err().to_string();
    assert!(e.contains("cam02/000004.jpg") && e.contains("JPEG"), "{e}");
    std::fs::write(&bad, b"\xff\xd8\xff\xe0 this is not a JPEG").unwrap();
    let e = Capture::open(&p).unwrap_err().to_string();
    assert!(e.contains("cam02/000004.jpg"), "{e}");
}

#[test]
fn a_face_unit_moving_a_vertex_past_the_mesh_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut assets = AssetPaths::default();
    let units = dir.path().join("faceunits");
    geometry::io::copy_dir(&assets.faceunits_dir, &units).unwrap();
    let cfg = SynthConfig::default();
    let name = &cfg.subject.expression_units[0];
    let path = units.join(format!("{name}.target"));
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("99999999 0.01 0 0\n");
    std::fs::write(&path, text).unwrap();
    assets.faceunits_dir = units;
    let err = Subject::build(&cfg, &assets).expect_err("an index past the mesh is refused").to_string();
    assert!(err.contains(&format!("{name}.target")) && err.contains("moves vertex 99999999"), "{err}");
}

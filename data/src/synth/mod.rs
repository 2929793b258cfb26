//! Synthetic multi-view captures with ground truth, made from the real assets: the MakeHuman
//! body posed by CMU motion, a synthetic upper garment with history-dependent dynamics, rendered
//! by the project's CPU rasteriser into a capture folder ([`crate::capture`]) plus `gt/`.
//! The detectors of the paper (segmentation, keypoints) and its multi-view stereo scans are
//! simulated: labels, keypoints and scans come from the renderer with configurable corruption.

pub mod appearance;
pub mod config;
pub mod dynamics;
pub mod garment;
pub mod render;
pub mod scan;
pub mod subject;
pub mod texture;

use crate::assets::AssetPaths;
use crate::capture::{CaptureMeta, FORMAT, frame_name, write_json};
use crate::error::{DataError, Result};
use crate::frames::FrameRange;
use crate::registered::{RegisteredSequence, Template};
use config::SynthConfig;
use dynamics::GarmentDynamics;
use geometry::Vec3;
use geometry::bvh::Bvh;
use geometry::camera::{Camera, camera_rings};
use geometry::lbs::pose_vertices;
use geometry::mesh::TriMesh;
use geometry::ply::write_ply;
use geometry::retarget::{JointMap, Retarget, resample_frames};
use geometry::skeleton::{Pose, forward_kinematics};
use geometry::spatial::{TriangleBvh, ambient_occlusion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use render::{Layer, corrupt_labels, keypoints_2d, render_view};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use subject::Subject;
use texture::{PartSegmentation, SurfaceKind, body_surface_kinds, body_texture, capture_labels, garment_texture};

/// What `synthesize` made.
#[derive(Clone, Debug, Serialize)]
pub struct SynthSummary {
    pub frames: usize,
    pub cameras: usize,
    pub width: u32,
    pub height: u32,
    pub body_vertices: usize,
    pub garment_vertices: usize,
    pub scan_points_mean: f64,
    pub bytes: u64,
    pub seconds: f64,
}

/// The resampled clip's poses for the configured frames (in place if configured).
pub fn clip_poses(cfg: &SynthConfig, subject: &Subject, assets: &AssetPaths) -> Result<(Vec<usize>, Vec<Pose>)> {
    let clip = clip(cfg, subject, assets)?;
    Ok((clip.source_frames, clip.poses))
}

/// The configured frames of the resampled clip and the garment's pre-roll before them.
struct Clip {
    /// BVH frame of each captured frame.
    source_frames: Vec<usize>,
    poses: Vec<Pose>,
    /// BVH frame of each pre-roll frame, and its pose.
    preroll_frames: Vec<usize>,
    preroll: Vec<Pose>,
}

fn clip(cfg: &SynthConfig, subject: &Subject, assets: &AssetPaths) -> Result<Clip> {
    let bvh_path = cfg.motion.bvh.clone().unwrap_or_else(|| assets.bvh.clone());
    let bvh = Bvh::read(&bvh_path)?;
    let rt = Retarget::new(&subject.body.rig, &bvh, &JointMap::cmu_mb(), &bvh_path)?;
    let resampled = resample_frames(bvh.num_frames(), bvh.fps(), cfg.motion.fps);
    let range: FrameRange = cfg.motion.frames.parse().map_err(|m: String| DataError::invalid(&bvh_path, m))?;
    let picked = range
        .frames(resampled.len())
        .map_err(|m| DataError::invalid(&bvh_path, format!("at {} fps: {m}", cfg.motion.fps)))?;
    // The pre-roll: up to `preroll_frames` resampled frames before the first, never frame 0.
    let first = picked.first().copied().unwrap_or(0);
    let preroll_indices = first.saturating_sub(cfg.dynamics.preroll_frames).max(1)..first.max(1);
    let source: Vec<usize> = picked.iter().map(|&i| resampled[i]).collect();
    let preroll_frames: Vec<usize> = preroll_indices.map(|i| resampled[i]).collect();
    let in_place = |mut poses: Vec<Pose>| {
        if cfg.motion.in_place {
            for p in &mut poses {
                p.translation.x = 0.0;
                p.translation.z = 0.0;
            }
        }
        poses
    };
    let poses = in_place(rt.poses(&subject.body.rig, &bvh, &source));
    let preroll = in_place(rt.poses(&subject.body.rig, &bvh, &preroll_frames));
    Ok(Clip { source_frames: source, poses, preroll_frames, preroll })
}

/// The capture's cameras: rings around the vertical axis through the subject's rest root.
pub fn capture_cameras(cfg: &SynthConfig) -> Vec<Camera> {
    let c = &cfg.cameras;
    let rings: Vec<(f32, f32)> = c.rings.iter().map(|r| (r[0], r[1])).collect();
    camera_rings(Vec3::new(0.0, c.target_height_mm, 0.0), &rings, c.per_ring, c.width, c.height, c.vertical_fov_deg)
}

fn label_of_part(parts: &PartSegmentation, part: usize) -> u8 {
    let name = parts.names.get(part).map(String::as_str).unwrap_or("body");
    match name {
        "hand.L" => 5,
        "hand.R" => 6,
        "foot.L" => 7,
        "foot.R" => 8,
        "body" => 2,
        _ => 4, // head, eyes, mouth, tongue
    }
}

/// Writes a synthetic capture into `out` (whole or not at all: [`crate::staging`]);
/// `progress(done, total)` after every frame.
pub fn synthesize(
    cfg: &SynthConfig,
    assets: &AssetPaths,
    out: impl Into<crate::staging::OutputPath>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SynthSummary> {
    let out = out.into();
    cfg.validate().map_err(|m| DataError::invalid(&out.path, format!("synth config: {m}")))?;
    let bvh = cfg.motion.bvh.clone().unwrap_or_else(|| assets.bvh.clone());
    let inputs = [bvh.as_path(), assets.base_obj.as_path()];
    crate::staging::write_folder(&out, "synth", &inputs, |dir| synthesize_into(cfg, assets, dir, progress))
}

fn synthesize_into(
    cfg: &SynthConfig,
    assets: &AssetPaths,
    out: &Path,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SynthSummary> {
    let start = std::time::Instant::now();
    let subject = Subject::build(cfg, assets)?;
    let Clip { source_frames, poses, preroll_frames, preroll } = clip(cfg, &subject, assets)?;
    let studio = Studio::new(cfg, assets, &subject, out)?;
    std::fs::create_dir_all(out).map_err(|e| DataError::io(out, e))?;
    studio.write_header(assets, &poses)?;
    let dt = 1.0 / cfg.motion.fps;
    let mut dynamics: Option<GarmentDynamics> = None;
    for pose in &preroll {
        studio.step_garment(pose, &subject.expression_weights(0.0), &mut dynamics);
    }
    let mut expressions = Vec::with_capacity(poses.len());
    let mut scan_points = 0usize;
    for (f, pose) in poses.iter().enumerate() {
        let weights = subject.expression_weights(f as f32 * dt);
        scan_points += studio.frame(f, pose, &weights, &mut dynamics)?;
        expressions.push(weights);
        progress(f + 1, poses.len());
    }
    write_json(
        &out.join("gt/motion.json"),
        &serde_json::json!({ "source_frames": source_frames, "preroll_source_frames": preroll_frames, "expression_units": cfg.subject.expression_units, "expression_weights": expressions }),
    )?;
    let summary = SynthSummary {
        frames: poses.len(),
        cameras: studio.cameras.len(),
        width: cfg.cameras.width,
        height: cfg.cameras.height,
        body_vertices: subject.body.mesh.num_vertices(),
        garment_vertices: subject.garment.mesh.num_vertices(),
        scan_points_mean: scan_points as f64 / poses.len().max(1) as f64,
        bytes: dir_size(out),
        seconds: start.elapsed().as_secs_f64(),
    };
    write_json(&out.join("gt/summary.json"), &summary)?;
    Ok(summary)
}

/// What every frame is made with: the subject, the cameras, both layers' textures and per-face
/// labels, which keypoints lie on the surface, and where the capture goes.
struct Studio<'a> {
    cfg: &'a SynthConfig,
    subject: &'a Subject,
    cameras: Vec<Camera>,
    body_tex: texture::Texture,
    garment_tex: texture::Texture,
    body_face_labels: Vec<u8>,
    garment_face_labels: Vec<u8>,
    /// Per keypoint (the rig's joints, then the face landmarks): on the body surface.
    on_surface: Vec<bool>,
    out: &'a Path,
}

impl<'a> Studio<'a> {
    fn new(cfg: &'a SynthConfig, assets: &AssetPaths, subject: &'a Subject, out: &'a Path) -> Result<Studio<'a>> {
        let parts = PartSegmentation::load(&assets.segmentation_png, &assets.segmentation_yaml)?;
        let body = &subject.body;
        let hips_y = body.rig.rest[0].y;
        let kinds = body_surface_kinds(body, &parts, hips_y + cfg.garment.hem_above_hips_mm + 10.0);
        let body_face_labels: Vec<u8> = kinds
            .iter()
            .zip(&body.uv.face_uvs)
            .map(|(k, t)| match k {
                SurfaceKind::Trousers => 3,
                _ => {
                    let uv = t.iter().map(|&i| body.uv.uvs[i as usize]).sum::<geometry::Vec2>() / 3.0;
                    label_of_part(&parts, parts.part_at(uv))
                }
            })
            .collect();
        let mut on_surface = vec![false; body.rig.len()];
        on_surface.extend(vec![true; subject.landmarks.len()]);
        Ok(Studio {
            cfg,
            subject,
            cameras: capture_cameras(cfg),
            body_tex: body_texture(&body.uv, &kinds, cfg.render.texture_size),
            garment_tex: garment_texture(cfg.render.texture_size, cfg.render.garment_print),
            body_face_labels,
            garment_face_labels: vec![1u8; subject.garment.mesh.faces.len()],
            on_surface,
            out,
        })
    }

    /// `capture.json`, `cameras.json` and the ground truth's constant files: the config, the
    /// subject, the hashes of the real assets used, the textures, the registered-sequence header.
    fn write_header(&self, assets: &AssetPaths, poses: &[Pose]) -> Result<()> {
        let (cfg, out) = (self.cfg, self.out);
        let (body, garment) = (&self.subject.body, &self.subject.garment);
        let mut keypoint_names = body.rig.names.clone();
        keypoint_names.extend((0..self.subject.landmarks.len()).map(|i| format!("face{i:02}")));
        let meta = CaptureMeta {
            format: FORMAT.into(),
            version: 1,
            units: "mm".into(),
            fps: cfg.motion.fps,
            num_frames: poses.len(),
            image_width: cfg.cameras.width,
            image_height: cfg.cameras.height,
            cameras: self.cameras.iter().map(|c| c.name.clone()).collect(),
            labels: capture_labels().into_iter().map(|(k, v)| (k, v.to_string())).collect(),
            keypoint_names,
            keypoint_on_surface: self.on_surface.clone(),
            synthetic: true,
            source: "twolayer synth: MakeHuman body (CC0), CMU motion capture (mocap.cs.cmu.edu)".into(),
        };
        write_json(&out.join("capture.json"), &meta)?;
        write_json(&out.join("cameras.json"), &self.cameras)?;
        let gt = out.join("gt");
        write_json(&gt.join("synth.json"), cfg)?;
        write_json(
            &gt.join("subject.json"),
            &serde_json::json!({
                "units": "mm",
                "garment_to_body": garment.to_body,
                "garment_body_faces": garment.body_faces,
                "face_landmarks": self.subject.landmarks,
                "face_units": self.subject.face_units.iter().map(|u| u.name.clone()).collect::<Vec<_>>(),
                "body_clothing_labels": garment.body_labels(),
            }),
        )?;
        let bvh_path = cfg.motion.bvh.clone().unwrap_or_else(|| assets.bvh.clone());
        let mut inputs = vec![
            assets.base_obj.clone(),
            assets.rig.clone(),
            assets.weights.clone(),
            bvh_path,
            assets.segmentation_png.clone(),
        ];
        inputs.extend(cfg.subject.shape.keys().map(|n| assets.targets_dir.join(format!("{n}.target.gz"))));
        inputs.extend(cfg.subject.expression_units.iter().map(|n| assets.faceunits_dir.join(format!("{n}.target"))));
        let hashes: BTreeMap<String, String> = inputs
            .iter()
            .map(|p| {
                Ok((p.file_name().unwrap_or_default().to_string_lossy().into_owned(), crate::hash::sha256_file(p)?))
            })
            .collect::<Result<_>>()?;
        write_json(&gt.join("assets.json"), &hashes)?;
        self.body_tex.to_image().write(&gt.join("textures/body.png"))?;
        self.garment_tex.to_image().write(&gt.join("textures/garment.png"))?;
        // Ground truth in the registered-sequence layout, so the dataset builder reads it like a registration.
        RegisteredSequence {
            root: gt.clone(),
            rig: body.rig.clone(),
            body: Template { mesh: body.mesh.clone(), uv: body.uv.clone() },
            body_weights: body.weights.clone(),
            garment: Template { mesh: garment.mesh.clone(), uv: garment.uv.clone() },
            garment_weights: garment.weights.clone(),
            garment_to_body: garment.to_body.clone(),
            poses: poses.to_vec(),
            capture_frames: (0..poses.len()).collect(),
        }
        .write_header(&gt)
    }

    /// The body posed with its expression (and its BVH), and the garment after its dynamics
    /// stepped one frame towards its skinned target on it (started at rest on the first frame).
    fn step_garment(
        &self,
        pose: &Pose,
        expression: &[f32],
        dynamics: &mut Option<GarmentDynamics>,
    ) -> (TriMesh, TriangleBvh, TriMesh) {
        let (body, garment) = (&self.subject.body, &self.subject.garment);
        let rest = self.subject.rest_body(expression);
        let posed_body = TriMesh::new(pose_vertices(&body.rig, &body.weights, &rest, pose), body.mesh.faces.clone());
        let target = pose_vertices(&body.rig, &garment.weights, &garment.mesh.positions, pose);
        let body_bvh = TriangleBvh::new(&posed_body);
        let dynamics =
            dynamics.get_or_insert_with(|| GarmentDynamics::new(&target, &garment.mesh.faces, &self.cfg.dynamics));
        dynamics.step(&target, 1.0 / self.cfg.motion.fps, &posed_body, &body_bvh);
        (posed_body, body_bvh, TriMesh::new(dynamics.positions.clone(), garment.mesh.faces.clone()))
    }

    /// Frame `f`: the body posed with its expression, the garment stepped by its dynamics (the
    /// state carried from frame to frame in `dynamics`), every camera's photo and labels, the 2-D
    /// and 3-D keypoints with detector noise, the fused scan and the ground-truth meshes. Returns
    /// the scan's point count.
    fn frame(
        &self,
        f: usize,
        pose: &Pose,
        expression: &[f32],
        dynamics: &mut Option<GarmentDynamics>,
    ) -> Result<usize> {
        let (cfg, out) = (self.cfg, self.out);
        let (body, garment) = (&self.subject.body, &self.subject.garment);
        let (posed_body, body_bvh, posed_garment) = self.step_garment(pose, expression, dynamics);
        let garment_bvh = TriangleBvh::new(&posed_garment);
        let (bn, gn) = (posed_body.vertex_normals(), posed_garment.vertex_normals());
        let occluders = [&body_bvh, &garment_bvh];
        let (ao_rays, ao_dist) = (cfg.render.ao_rays, cfg.render.ao_distance_mm);
        let body_ao = ambient_occlusion(&occluders, &posed_body.positions, &bn, ao_rays, ao_dist, 0.5);
        let garment_ao = ambient_occlusion(&occluders, &posed_garment.positions, &gn, ao_rays, ao_dist, 0.5);
        let layers = [
            Layer {
                mesh: &posed_body,
                uv: &body.uv,
                normals: &bn,
                ao: &body_ao,
                texture: &self.body_tex,
                face_labels: &self.body_face_labels,
            },
            Layer {
                mesh: &posed_garment,
                uv: &garment.uv,
                normals: &gn,
                ao: &garment_ao,
                texture: &self.garment_tex,
                face_labels: &self.garment_face_labels,
            },
        ];
        // Keypoints: joints and face landmarks (ground truth, then detector noise).
        let fk = forward_kinematics(&body.rig, pose);
        let mut kp: Vec<Vec3> = fk.positions.clone();
        kp.extend(self.subject.landmarks.iter().map(|&v| posed_body.positions[v as usize]));
        let name = frame_name(f);
        let per_camera: Vec<Result<(Vec<(Vec3, Vec3)>, Vec<render::Keypoint2d>)>> = self
            .cameras
            .par_iter()
            .enumerate()
            .map(|(ci, cam)| {
                let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ ((f as u64) << 20) ^ ((ci as u64) << 8) ^ 0x5CA7);
                let view = render_view(cam, &layers, &cfg.render);
                view.rgb.write(&out.join("images").join(&cam.name).join(format!("{name}.png")))?;
                let labels = corrupt_labels(&view.labels, &cfg.detector, &mut rng);
                labels.write(&out.join("segmentation").join(&cam.name).join(format!("{name}.png")))?;
                let k2 = keypoints_2d(cam, &view.frags, &kp, &self.on_surface, &cfg.detector, &mut rng);
                Ok((scan::depth_points(cam, &view.frags, &cfg.scan, &mut rng), k2))
            })
            .collect();
        let mut k2d = BTreeMap::new();
        let mut all_points = Vec::new();
        for (cam, r) in self.cameras.iter().zip(per_camera) {
            let (pts, k2) = r?;
            all_points.extend(pts);
            k2d.insert(cam.name.clone(), k2.iter().map(|k| (k.x, k.y, k.visible)).collect::<Vec<_>>());
        }
        let (sp, sn) = scan::fuse(all_points, cfg.scan.voxel_mm);
        write_ply(&out.join("scans").join(format!("{name}.ply")), &sp, Some(&sn), &[])?;
        write_json(&out.join("keypoints2d").join(format!("{name}.json")), &k2d)?;
        let noise3 = Normal::new(0.0, cfg.detector.keypoint_3d_noise_mm.max(1e-9)).expect("σ > 0");
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ ((f as u64) << 20) ^ 0x3D);
        let k3: Vec<[f32; 3]> = kp
            .iter()
            .map(|p| {
                (*p + Vec3::new(noise3.sample(&mut rng), noise3.sample(&mut rng), noise3.sample(&mut rng))).to_array()
            })
            .collect();
        write_json(&out.join("keypoints3d").join(format!("{name}.json")), &k3)?;
        RegisteredSequence::write_frame(&out.join("gt"), f, &posed_body, &posed_garment)?;
        Ok(sp.len())
    }
}

/// Total size of the files under a folder.
pub fn dir_size(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| match e.metadata() {
                    Ok(m) if m.is_dir() => dir_size(&e.path()),
                    Ok(m) => m.len(),
                    Err(_) => 0,
                })
                .sum()
        })
        .unwrap_or(0)
}

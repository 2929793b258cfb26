//! `twolayer animate`: drive the avatar by pose only (seed §6 of the paper, via the notes) — the
//! temporal CNN maps the window of recent poses to the clothing latent, the clothing decoder
//! decodes it, the body decoder decodes pose (face at its mean); both layers are posed by LBS
//! and written as per-frame OBJ meshes, plus a shaded preview image per frame.

use crate::tcn::load_tcn;
use crate::trainer::{TrainError, load_trained};
use burn::tensor::{Device, Tensor, TensorData};
use data::dataset::batcher::pose_window;
use data::frames::FrameRange;
use data::image::Image8;
use geometry::Vec3;
use geometry::bvh::Bvh;
use geometry::camera::Camera;
use geometry::lbs::{skinning_transforms, transforms_3x4};
use geometry::mesh::TriMesh;
use geometry::raster::{NO_HIT, rasterize};
use geometry::retarget::{JointMap, Retarget, resample_frames};
use geometry::skeleton::forward_kinematics;
use std::path::Path;

#[derive(Clone, Debug, serde::Serialize)]
pub struct AnimateSummary {
    pub frames: usize,
    pub window: usize,
    pub seconds: f64,
}

fn err(e: impl std::fmt::Display) -> TrainError {
    TrainError::Other(e.to_string())
}

/// `[1, J, 3, 4]` LBS transforms of a pose.
fn transforms(rig: &geometry::rig::Rig, pose: &geometry::skeleton::Pose, device: &Device) -> Tensor<4> {
    let v = transforms_3x4(&skinning_transforms(rig, &forward_kinematics(rig, pose)));
    Tensor::from_data(TensorData::new(v, [1, rig.len(), 3, 4]), device)
}

fn to_vec3(t: Tensor<3>) -> Vec<Vec3> {
    let v: Vec<f32> = t.into_data().try_to_vec().expect("f32");
    v.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
}

/// A shaded preview: body in skin tone, clothing in red, Lambert from the camera.
fn preview(camera: &Camera, layers: &[&TriMesh]) -> Image8 {
    let frags = rasterize(camera, layers, false);
    let normals: Vec<Vec<Vec3>> = layers.iter().map(|m| m.vertex_normals()).collect();
    let colours = [Vec3::new(0.85, 0.65, 0.55), Vec3::new(0.75, 0.18, 0.15)];
    let mut im = Image8::new(frags.width, frags.height, 3);
    let eye = camera.centre();
    for i in 0..frags.width * frags.height {
        let m = frags.mesh[i];
        if m == NO_HIT {
            continue;
        }
        let (mesh, f, b) = (layers[m as usize], frags.face[i] as usize, frags.bary[i]);
        let face = mesh.faces[f];
        let n: Vec3 = (0..3).map(|k| normals[m as usize][face[k] as usize] * b[k]).sum::<Vec3>().normalize_or_zero();
        let p: Vec3 = (0..3).map(|k| mesh.positions[face[k] as usize] * b[k]).sum();
        let shade = 0.25 + 0.75 * n.dot((eye - p).normalize()).abs();
        let c = colours[m as usize] * shade;
        for k in 0..3 {
            im.data[3 * i + k] = (c[k].clamp(0.0, 1.0) * 255.0) as u8;
        }
    }
    im
}

pub fn animate(
    run: &Path,
    bvh_path: &Path,
    out: &Path,
    frames: Option<FrameRange>,
    fps: f32,
    window: Option<usize>,
    device: &Device,
) -> Result<AnimateSummary, TrainError> {
    let timer = std::time::Instant::now();
    let (cfg, model, ds, ctx) = load_trained(run, device)?;
    let window = window.unwrap_or(cfg.train.tcn.window);
    let tcn = load_tcn(run, window, &cfg, device)?;
    let reg = &ds.registration;
    let rig = &reg.rig;
    let bvh = Bvh::read(bvh_path)?;
    let rt = Retarget::new(rig, &bvh, &JointMap::cmu_mb(), bvh_path)?;
    let resampled = resample_frames(bvh.num_frames(), bvh.fps(), fps);
    let range = frames.unwrap_or(FrameRange { start: 0, end: Some(resampled.len().min(60)), step: 1 });
    let picked =
        range.frames(resampled.len()).map_err(|m| TrainError::Other(format!("{}: {m}", bvh_path.display())))?;
    let poses = rt.poses(rig, &bvh, &picked.iter().map(|&i| resampled[i]).collect::<Vec<_>>());
    let vectors: Vec<Vec<f32>> = poses.iter().map(|p| p.pose_vector()).collect();
    let (p, f, s) = (ds.manifest.pose_dim, ds.manifest.face_dim, ds.manifest.texture_size);
    // The view only changes the texture; geometry is decoded with rays along −z (root frame).
    let rays: Vec<f32> = (0..3 * s * s).map(|i| if i / (s * s) == 2 { -1.0 } else { 0.0 }).collect();
    let rays = Tensor::<4>::from_data(TensorData::new(rays, [1, 3, s, s]), device);
    std::fs::create_dir_all(out).map_err(|e| TrainError::Other(format!("{}: {e}", out.display())))?;
    let faces = [&reg.body.mesh.faces, &reg.garment.mesh.faces];
    let uvs = [&reg.body.uv, &reg.garment.uv];
    for (t, pose) in poses.iter().enumerate() {
        let w = pose_window(&vectors, t, window);
        let z = tcn.forward(Tensor::from_data(TensorData::new(w, [1, window, p]), device));
        let pv = Tensor::<2>::from_data(TensorData::new(vectors[t].clone(), [1, p]), device);
        let face = Tensor::<2>::zeros([1, f], device);
        let dec = model.decoder.forward(pv, face, None, z, rays.clone(), rays.clone());
        let tr = transforms(rig, pose, device);
        let mut meshes = Vec::new();
        for (li, geo) in [dec.body.geometry, dec.clothing.geometry].into_iter().enumerate() {
            let g = &ctx.geometry[li];
            let posed = to_vec3(g.lbs.forward(g.unposed(geo), tr.clone()));
            let name = ["body", "clothing"][li];
            geometry::obj::write_obj(
                &out.join(format!("{name}_{t:05}.obj")),
                &posed,
                faces[li],
                Some((&uvs[li].uvs, &uvs[li].face_uvs)),
            )
            .map_err(err)?;
            meshes.push(TriMesh::new(posed, faces[li].clone()));
        }
        let root = forward_kinematics(rig, pose).positions[0];
        let cam = Camera::look_at(
            "preview",
            root + Vec3::new(0.0, 100.0, 3200.0),
            root + Vec3::new(0.0, 50.0, 0.0),
            Vec3::Y,
            256,
            256,
            40.0,
        );
        preview(&cam, &[&meshes[0], &meshes[1]]).write(&out.join(format!("frame_{t:05}.png"))).map_err(err)?;
    }
    Ok(AnimateSummary { frames: poses.len(), window, seconds: timer.elapsed().as_secs_f64() })
}

//! `twolayer animate`: drive the avatar by pose only (seed §6 of the paper, via the notes) — the
//! temporal CNN maps the window of recent poses to the clothing latent, the clothing decoder
//! decodes it, the body decoder decodes pose (face at its mean); both layers are posed by LBS
//! and written as per-frame OBJ meshes, and rendered with their view-dependent textures
//! ([`crate::run::views`]) from a camera that orbits the subject once over the clip: `frame_*.png`,
//! `animation.gif`, and `animation.mp4` when `ffmpeg` is on PATH.

use crate::fit::tcn::load_tcn;
use crate::run::batcher::pose_window;
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use crate::run::folder::load_trained;
use crate::run::views::{AvatarViews, DecodedViews};
use crate::score::render::all_u8;
use burn::tensor::{Device, Tensor, TensorData};
use data::dataset::UvDataset;
use data::frames::FrameRange;
use data::image::Image8;
use geometry::Vec3;
use geometry::bvh::Bvh;
use geometry::camera::Camera;
use geometry::lbs::{skinning_transforms, transforms_3x4};
use geometry::retarget::{JointMap, Retarget, resample_frames};
use geometry::skeleton::{Pose, forward_kinematics};
use models::avatar::TwoLayerAvatar;
use models::render::RendererConfig;
use models::tcn::TemporalCnn;
use std::path::{Path, PathBuf};

/// What `twolayer animate` wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AnimateSummary {
    /// Frames of the clip decoded and drawn.
    pub frames: usize,
    /// The temporal CNN's pose window length L (frames).
    pub window: usize,
    /// Wall-clock seconds of the whole animation.
    pub seconds: f64,
    /// The MP4, or why there is none (no ffmpeg on PATH).
    pub mp4: Option<PathBuf>,
    /// Why there is no MP4 (`None` when it was written).
    pub mp4_note: Option<String>,
}

/// `[1, J, 3, 4]` LBS transforms of a pose.
fn transforms(rig: &geometry::rig::Rig, pose: &geometry::skeleton::Pose, device: &Device) -> Tensor<4> {
    let v = transforms_3x4(&skinning_transforms(rig, &forward_kinematics(rig, pose)));
    Tensor::from_data(TensorData::new(v, [1, rig.len(), 3, 4]), device)
}

/// The orbiting camera of frame `t` of `n`: 3.2 m from the root, one turn over the clip.
pub fn orbit(root: Vec3, t: usize, n: usize) -> Camera {
    let a = t as f32 / n.max(1) as f32 * std::f32::consts::TAU;
    let eye = root + Vec3::new(3200.0 * a.sin(), 100.0, 3200.0 * a.cos());
    Camera::look_at("orbit", eye, root + Vec3::new(0.0, 50.0, 0.0), Vec3::Y, 256, 256, 40.0)
}

/// An endlessly looping GIF of RGB frames, written atomically.
fn write_gif(frames: &[Image8], fps: f32, path: &Path) -> Result<(), TrainError> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 10);
        enc.set_repeat(Repeat::Infinite).map_err(|e| TrainError::invalid(path, e.to_string()))?;
        let delay = image::Delay::from_numer_denom_ms(1000, fps.max(1.0).round() as u32);
        for f in frames {
            let rgba: Vec<u8> = f.data.chunks(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
            let buf = image::RgbaImage::from_raw(f.width as u32, f.height as u32, rgba).expect("frame size");
            enc.encode_frame(image::Frame::from_parts(buf, 0, 0, delay))
                .map_err(|e| TrainError::invalid(path, e.to_string()))?;
        }
    }
    Ok(geometry::io::write_atomic(path, &bytes)?)
}

/// `frame_%05d.png` → `animation.mp4` with ffmpeg when it is on PATH; `None` (and why) otherwise.
fn write_mp4(dir: &Path, fps: f32) -> Result<Option<PathBuf>, String> {
    let found = std::process::Command::new("ffmpeg").arg("-version").output().is_ok_and(|o| o.status.success());
    if !found {
        return Err("ffmpeg is not on PATH: no MP4 written".into());
    }
    let tmp = dir.join("animation.partial.mp4");
    let out = std::process::Command::new("ffmpeg")
        .args(["-y", "-loglevel", "error", "-framerate", &fps.to_string(), "-i"])
        .arg(dir.join("frame_%05d.png"))
        .args(["-pix_fmt", "yuv420p", "-c:v", "libx264"])
        .arg(&tmp)
        .output()
        .map_err(|e| format!("ffmpeg: {e}"))?;
    if !out.status.success() {
        let _ = std::fs::remove_file(&tmp);
        return Err(format!("ffmpeg failed: {}", String::from_utf8_lossy(&out.stderr).trim()));
    }
    let mp4 = dir.join("animation.mp4");
    std::fs::rename(&tmp, &mp4).map_err(|e| format!("{}: {e}", mp4.display()))?;
    Ok(Some(mp4))
}

/// A BVH clip retargeted onto a run's rig, decoded frame by frame: the temporal CNN maps the
/// window of recent poses to the clothing latent, the body decoder decodes the pose (face at its
/// mean). What `animate` draws and `export` writes.
pub struct PoseDrivenAvatar {
    /// The run's trained two-layer avatar.
    pub model: TwoLayerAvatar,
    /// The run's UV dataset (its rig, registration and manifest).
    pub ds: UvDataset,
    /// The dataset's constants for the networks.
    pub ctx: AvatarContext,
    /// The layers' constants for decoding and drawing views.
    pub views: AvatarViews,
    tcn: TemporalCnn,
    poses: Vec<Pose>,
    vectors: Vec<Vec<f32>>,
    /// The temporal CNN's pose window length L (frames).
    pub window: usize,
    device: Device,
}

/// The clip that drives a trained avatar by pose, and the temporal CNN that reads it.
#[derive(Clone, Debug)]
pub struct PoseClip {
    /// A BVH the rig's joint map covers (CMU's naming).
    pub bvh: PathBuf,
    /// Frames of the clip resampled to `fps` (default: the first 60).
    pub frames: Option<FrameRange>,
    /// Frame rate the clip is resampled to (frames per second; default 30).
    pub fps: f32,
    /// The temporal CNN's window (default: the run config's; its `RUN/tcn/` must exist).
    pub window: Option<usize>,
}

impl PoseClip {
    /// The first 60 frames of `bvh` at 30 fps, the run's window.
    pub fn new(bvh: &Path) -> PoseClip {
        PoseClip { bvh: bvh.to_path_buf(), frames: None, fps: 30.0, window: None }
    }
}

impl PoseDrivenAvatar {
    /// The run's avatar and temporal CNN driven by `drive`'s clip, retargeted onto the run's rig.
    pub fn open(run: &Path, drive: &PoseClip, device: &Device) -> Result<PoseDrivenAvatar, TrainError> {
        let &PoseClip { ref bvh, frames, fps, window } = drive;
        let bvh_path = bvh.as_path();
        let mut driven = PoseDrivenAvatar::open_stream(run, window, device)?;
        let rig = &driven.ds.registration.rig;
        let bvh = Bvh::read(bvh_path)?;
        let rt = Retarget::new(rig, &bvh, &JointMap::cmu_mb(), bvh_path)?;
        let resampled = resample_frames(bvh.num_frames(), bvh.fps(), fps);
        let range = frames.unwrap_or(FrameRange { start: 0, end: Some(resampled.len().min(60)), step: 1 });
        let picked = range.frames(resampled.len()).map_err(|m| TrainError::invalid(bvh_path, m))?;
        for pose in rt.poses(rig, &bvh, &picked.iter().map(|&i| resampled[i]).collect::<Vec<_>>()) {
            driven.push(pose);
        }
        Ok(driven)
    }

    /// The run's avatar and temporal CNN with no poses yet ([`push`](Self::push) adds them).
    pub fn open_stream(run: &Path, window: Option<usize>, device: &Device) -> Result<PoseDrivenAvatar, TrainError> {
        let (cfg, model, ds, ctx) = load_trained(run, device)?;
        let window = window.unwrap_or(cfg.train.tcn.window);
        let tcn = load_tcn(run, window, &cfg, device)?;
        let views = AvatarViews::new(&ds, &RendererConfig::new(), device)?;
        let (poses, vectors) = (Vec::new(), Vec::new());
        Ok(PoseDrivenAvatar { model, ds, ctx, views, tcn, poses, vectors, window, device: device.clone() })
    }

    /// Appends the next frame's pose (the rig's joints, root displacement in mm).
    pub fn push(&mut self, pose: Pose) {
        self.vectors.push(pose.pose_vector());
        self.poses.push(pose);
    }

    /// Frame `t`'s pose.
    pub fn pose(&self, t: usize) -> &Pose {
        &self.poses[t]
    }

    /// The rig the poses are of.
    pub fn rig(&self) -> &geometry::rig::Rig {
        &self.ds.registration.rig
    }

    /// Frames pushed so far.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether no frame has been pushed.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Frame `t` decoded for the camera orbiting the subject once over the clip (returned too).
    pub fn decode(&self, t: usize) -> (DecodedViews, Camera) {
        let cam = orbit(self.root(t), t, self.len());
        (self.decode_for(t, std::slice::from_ref(&cam)), cam)
    }

    /// Frame `t` decoded for `cameras` at once (batch = cameras).
    pub fn decode_for(&self, t: usize, cameras: &[Camera]) -> DecodedViews {
        self.decode_latent(t, self.clothing_latent(t), cameras)
    }

    /// The temporal CNN's clothing latent of frame `t` (from the window of poses ending there).
    pub fn clothing_latent(&self, t: usize) -> Tensor<4> {
        let p = self.ds.manifest.pose_dim;
        let w = pose_window(&self.vectors, t, self.window);
        self.tcn.forward(Tensor::from_data(TensorData::new(w, [1, self.window, p]), &self.device))
    }

    /// Frame `t` decoded with clothing latent `z` for `cameras`: both decoders (face at its
    /// mean), LBS, each camera's view rays and the AO of the posed layers.
    pub fn decode_latent(&self, t: usize, z: Tensor<4>, cameras: &[Camera]) -> DecodedViews {
        let device = &self.device;
        let (p, f) = (self.ds.manifest.pose_dim, self.ds.manifest.face_dim);
        let pv = Tensor::<2>::from_data(TensorData::new(self.vectors[t].clone(), [1, p]), device);
        let face = Tensor::<2>::zeros([1, f], device);
        let rig = &self.ds.registration.rig;
        let tr = transforms(rig, &self.poses[t], device);
        let fk = forward_kinematics(rig, &self.poses[t]);
        self.views.decode(&self.model, &self.ctx, pv, face, None, z, tr, fk.rotations[0].transpose(), cameras)
    }

    /// The root joint's position at frame `t` (mm).
    pub fn root(&self, t: usize) -> Vec3 {
        forward_kinematics(&self.ds.registration.rig, &self.poses[t]).positions[0]
    }

    /// `n` cameras evenly around the subject at frame `t`, 3.2 m from its root.
    pub fn ring(&self, t: usize, n: usize) -> Vec<Camera> {
        (0..n).map(|k| orbit(self.root(t), k, n)).collect()
    }
}

pub(crate) fn to_vec3(t: Tensor<3>) -> Vec<Vec3> {
    let v: Vec<f32> = t.into_data().try_to_vec().expect("f32");
    v.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
}

/// `twolayer animate`: drives the run's avatar by `drive`'s clip and writes per-frame OBJ meshes of
/// both layers, `frame_*.png`, `animation.gif` and, with ffmpeg, `animation.mp4` into `out`.
pub fn animate(run: &Path, drive: &PoseClip, out: &Path, device: &Device) -> Result<AnimateSummary, TrainError> {
    let timer = std::time::Instant::now();
    let driven = PoseDrivenAvatar::open(run, drive, device)?;
    let reg = &driven.ds.registration;
    let mut frames_rgb = Vec::new();
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    let faces = [&reg.body.mesh.faces, &reg.garment.mesh.faces];
    let uvs = [&reg.body.uv, &reg.garment.uv];
    for t in 0..driven.len() {
        let (decoded, cam) = driven.decode(t);
        for (li, posed) in decoded.posed.iter().enumerate() {
            let name = ["body", "clothing"][li];
            geometry::obj::write_obj(
                &out.join(format!("{name}_{t:05}.obj")),
                &to_vec3(posed.clone()),
                faces[li],
                Some((&uvs[li].uvs, &uvs[li].face_uvs)),
            )?;
        }
        let image = driven.views.render(&[cam], &decoded).image;
        let [_, _, h, w] = image.dims();
        let frame = Image8 { width: w, height: h, channels: 3, data: all_u8(image) };
        frame.write(&out.join(format!("frame_{t:05}.png")))?;
        frames_rgb.push(frame);
    }
    write_gif(&frames_rgb, drive.fps, &out.join("animation.gif"))?;
    let (mp4, mp4_note) = match write_mp4(out, drive.fps) {
        Ok(p) => (p, None),
        Err(note) => (None, Some(note)),
    };
    Ok(AnimateSummary {
        frames: driven.len(),
        window: driven.window,
        seconds: timer.elapsed().as_secs_f64(),
        mp4,
        mp4_note,
    })
}

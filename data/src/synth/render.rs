//! Rendering one captured view of the two-layer subject with the project's CPU rasteriser:
//! RGB (texture × Lambert × ambient occlusion), the part-segmentation image and keypoints.

use super::config::{DetectorConfig, RenderConfig};
use super::texture::Texture;
use crate::image::Image8;
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::raster::{Fragments, NO_HIT, rasterize};
use geometry::uv::UvLayout;
use geometry::{Vec2, Vec3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// One layer of the posed scene.
pub struct Layer<'a> {
    pub mesh: &'a TriMesh,
    pub uv: &'a UvLayout,
    pub normals: &'a [Vec3],
    /// Per-vertex ambient occlusion in [0, 1] (1 = open).
    pub ao: &'a [f32],
    pub texture: &'a Texture,
    /// Segmentation label of each face.
    pub face_labels: &'a [u8],
}

/// What one camera recorded.
pub struct View {
    pub rgb: Image8,
    /// Clean per-pixel labels (before detector-like corruption).
    pub labels: Image8,
    pub frags: Fragments,
}

/// Renders the layers (body first, garment second) as seen by `camera`.
pub fn render_view(camera: &Camera, layers: &[Layer], cfg: &RenderConfig) -> View {
    let meshes: Vec<&TriMesh> = layers.iter().map(|l| l.mesh).collect();
    let frags = rasterize(camera, &meshes, false);
    let (w, h) = (frags.width, frags.height);
    let light = Vec3::from_array(cfg.light_direction).normalize();
    let mut rgb = Image8::new(w, h, 3);
    let mut labels = Image8::new(w, h, 1);
    let eye = camera.centre();
    for i in 0..w * h {
        let m = frags.mesh[i];
        if m == NO_HIT {
            continue;
        }
        let l = &layers[m as usize];
        let (f, b) = (frags.face[i] as usize, frags.bary[i]);
        let face = l.mesh.faces[f];
        let tuv = l.uv.face_uvs[f];
        let uv: Vec2 = (0..3).map(|k| l.uv.uvs[tuv[k] as usize] * b[k]).sum();
        let mut n: Vec3 = (0..3).map(|k| l.normals[face[k] as usize] * b[k]).sum::<Vec3>().normalize_or_zero();
        let p: Vec3 = (0..3).map(|k| l.mesh.positions[face[k] as usize] * b[k]).sum();
        if n.dot(eye - p) < 0.0 {
            n = -n; // seen from behind (inside of a sleeve)
        }
        let ao: f32 = (0..3).map(|k| l.ao[face[k] as usize] * b[k]).sum();
        let shade = (cfg.ambient + (1.0 - cfg.ambient) * n.dot(light).max(0.0)) * ao;
        let c = l.texture.sample(uv) * shade;
        for k in 0..3 {
            // Display gamma.
            rgb.data[3 * i + k] = (c[k].clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0).round() as u8;
        }
        labels.data[i] = l.face_labels[f];
    }
    View { rgb, labels, frags }
}

/// Detector-like label noise: pixels within `band` of a label boundary take a neighbour's label
/// with the configured probability (the paper's segmentation is a learned detector).
pub fn corrupt_labels(labels: &Image8, cfg: &DetectorConfig, rng: &mut impl Rng) -> Image8 {
    let (w, h) = (labels.width, labels.height);
    let band = cfg.label_noise_band_px as isize;
    let mut out = labels.clone();
    if band == 0 || cfg.label_flip_probability == 0.0 {
        return out;
    }
    for y in 0..h as isize {
        for x in 0..w as isize {
            let me = labels.data[(y as usize) * w + x as usize];
            let mut other = None;
            'search: for dy in -band..=band {
                for dx in -band..=band {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && xx < w as isize && yy < h as isize {
                        let l = labels.data[yy as usize * w + xx as usize];
                        if l != me {
                            other = Some(l);
                            break 'search;
                        }
                    }
                }
            }
            if let Some(l) = other {
                if rng.random::<f32>() < cfg.label_flip_probability {
                    out.data[y as usize * w + x as usize] = l;
                }
            }
        }
    }
    out
}

/// A 2-D keypoint: pixel position and whether the detector reports it.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct Keypoint2d {
    pub x: f32,
    pub y: f32,
    pub visible: bool,
}

/// Projects 3-D keypoints into a view. `surface[k]` says whether keypoint k lies on the surface
/// (a face landmark: visible when the depth buffer agrees within 15 mm) or inside the body
/// (a joint: visible when no surface lies more than 150 mm in front of it). Visible keypoints
/// get pixel noise and may be dropped, as a learned detector would.
pub fn keypoints_2d(
    camera: &Camera,
    frags: &Fragments,
    points: &[Vec3],
    surface: &[bool],
    cfg: &DetectorConfig,
    rng: &mut impl Rng,
) -> Vec<Keypoint2d> {
    let noise = Normal::new(0.0, cfg.keypoint_2d_noise_px.max(1e-9)).expect("σ > 0");
    points
        .iter()
        .zip(surface)
        .map(|(p, &on_surface)| {
            let Some((px, z)) = camera.project(*p) else { return Keypoint2d { x: -1.0, y: -1.0, visible: false } };
            let inside = px.x >= 0.0 && px.y >= 0.0 && px.x < frags.width as f32 && px.y < frags.height as f32;
            let mut visible = inside && {
                let i = px.y as usize * frags.width + px.x as usize;
                let d = frags.depth[i];
                if on_surface { (d - z).abs() < 15.0 } else { d > z - 150.0 }
            };
            if visible && rng.random::<f32>() < cfg.keypoint_dropout {
                visible = false;
            }
            let (nx, ny) = if visible { (noise.sample(rng), noise.sample(rng)) } else { (0.0, 0.0) };
            Keypoint2d { x: px.x + nx, y: px.y + ny, visible }
        })
        .collect()
}

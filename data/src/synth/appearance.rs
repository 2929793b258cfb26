//! A synthetic capture's true appearance in texture space: per layer and camera, the colour the
//! synthetic camera records at each texel's surface point — the image model of
//! [`super::render`] (albedo from `gt/textures/`, Lambert + Blinn–Phong under the configured
//! light, per-vertex ambient occlusion of both layers, display gamma) evaluated at the texel
//! instead of the pixel. Drawn by a texture-space renderer with the true geometry it is the best
//! any avatar with `size`² textures can do: the ceiling of `twolayer render`.

use super::config::SynthConfig;
use super::render::shade;
use super::texture::Texture;
use crate::capture::{Capture, read_json};
use crate::error::{DataError, Result};
use crate::registered::RegisteredSequence;
use geometry::Vec3;
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::spatial::{TriangleBvh, ambient_occlusion};
use geometry::uv::{NO_FACE, UvMapping};
use rayon::prelude::*;

/// The ground truth of a synthetic capture, ready to give each frame's true textures.
pub struct TrueAppearance {
    pub truth: RegisteredSequence,
    pub config: SynthConfig,
    /// Body and garment albedo (linear, 0–1).
    textures: [Texture; 2],
    /// Body and garment UV mappings at `size`².
    pub mappings: [UvMapping; 2],
    pub size: usize,
}

/// One frame: the true posed meshes (world mm) and, per layer, the `[C, 3, size, size]` planar
/// colours (0–255, display gamma; 0 outside the layout) for each of the cameras asked for.
pub struct TrueFrame {
    pub meshes: [TriMesh; 2],
    pub textures: [Vec<f32>; 2],
}

impl TrueAppearance {
    /// `None` when the capture has no ground truth (a real capture).
    pub fn open(capture: &Capture, size: usize) -> Result<Option<TrueAppearance>> {
        let gt = capture.root.join("gt");
        if !gt.join("synth.json").is_file() {
            return Ok(None);
        }
        let config: SynthConfig = read_json(&gt.join("synth.json"))?;
        let truth = RegisteredSequence::open(&gt)?;
        let textures =
            [Texture::read(&gt.join("textures/body.png"))?, Texture::read(&gt.join("textures/garment.png"))?];
        let map = |t: &crate::registered::Template| {
            UvMapping::new(&t.mesh.faces, t.mesh.num_vertices(), &t.uv, size, size).map_err(DataError::from)
        };
        let mappings = [map(&truth.body)?, map(&truth.garment)?];
        Ok(Some(TrueAppearance { truth, config, textures, mappings, size }))
    }

    /// Capture frame `cf` seen by `cameras`.
    pub fn frame(&self, cf: usize, cameras: &[Camera]) -> Result<TrueFrame> {
        let i = self.truth.capture_frames.iter().position(|&f| f == cf).ok_or_else(|| {
            DataError::invalid(&self.truth.root, format!("the ground truth has no capture frame {cf}"))
        })?;
        let meshes = self.truth.frame_meshes(i)?;
        let r = &self.config.render;
        // As the capture was made: vertex normals, AO against both layers.
        let normals = [meshes[0].vertex_normals(), meshes[1].vertex_normals()];
        let bvhs = [TriangleBvh::new(&meshes[0]), TriangleBvh::new(&meshes[1])];
        let occluders = [&bvhs[0], &bvhs[1]];
        let ao: Vec<Vec<f32>> = (0..2)
            .map(|l| ambient_occlusion(&occluders, &meshes[l].positions, &normals[l], r.ao_rays, r.ao_distance_mm, 0.5))
            .collect();
        let light = Vec3::from_array(r.light_direction).normalize();
        let s = self.size;
        let textures = [0, 1].map(|l| {
            let (m, map, tex) = (&meshes[l], &self.mappings[l], &self.textures[l]);
            let mut out = vec![0.0f32; cameras.len() * 3 * s * s];
            out.par_chunks_mut(3 * s * s).zip(cameras).for_each(|(o, cam)| {
                let eye = cam.centre();
                for t in 0..s * s {
                    let face = map.raster.texel_face[t];
                    if face == NO_FACE {
                        continue;
                    }
                    let (fv, b) = (map.faces[face as usize], map.raster.texel_bary[t]);
                    let at = |v: &dyn Fn(usize) -> Vec3| (0..3).map(|k| v(fv[k] as usize) * b[k]).sum::<Vec3>();
                    let p = at(&|v| m.positions[v]);
                    let mut n = at(&|v| normals[l][v]).normalize_or_zero();
                    if n.dot(eye - p) < 0.0 {
                        n = -n; // seen from behind, as the capture's renderer shades it
                    }
                    let a: f32 = (0..3).map(|k| ao[l][fv[k] as usize] * b[k]).sum();
                    // The texel's centre in UV (v up), where the capture's texture is sampled.
                    let (x, y) = (t % s, t / s);
                    let uv = geometry::Vec2::new((x as f32 + 0.5) / s as f32, 1.0 - (y as f32 + 0.5) / s as f32);
                    let c = shade(n, light, (eye - p).normalize_or_zero(), tex.sample(uv), a, r);
                    for k in 0..3 {
                        o[k * s * s + t] = c[k].clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0;
                    }
                }
            });
            out
        });
        Ok(TrueFrame { meshes, textures })
    }
}

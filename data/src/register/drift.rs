//! How far a registered clothing layer has slid from where the garment really is, scored against
//! a synthetic capture's ground truth (`gt/`): what photometric texture alignment (the main
//! paper's §5.4) corrects, and what no surface distance sees.
//!
//! Each registered clothing vertex `j` is made from a body vertex (`garment_to_body[j]`); the
//! ground-truth garment has its own vertex `g` made from the same body vertex. Per frame:
//! * **correspondence error** (mm): `|x_j − x*_g|`, the surface error plus the tangential drift;
//! * **surface error** (mm): the distance of `x_j` to the ground-truth garment surface;
//! * **texture drift** (texels): the registered vertex lands on the ground-truth garment at its
//!   closest point, whose garment UV `u_hit` is the printed pattern it unwraps; the pattern it
//!   should unwrap is `g`'s UV `u*`; the drift is `|u_hit − u*| · S`, with `S` the ground-truth
//!   garment texture's size — the optical flow of the printed pattern in the texture, computed
//!   from the ground truth instead of estimated from images. At a UV seam `g` has several UVs;
//!   the nearest to `u_hit` is taken.

use super::report::Stat;
use crate::error::{DataError, Result};
use crate::registered::RegisteredSequence;
use geometry::mesh::TriMesh;
use geometry::spatial::TriangleBvh;
use geometry::{Vec2, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClothingDrift {
    pub frames: usize,
    /// Registered clothing vertices scored per frame (those whose body vertex the ground-truth
    /// garment has).
    pub vertices: usize,
    pub correspondence_error_mm: Stat,
    /// Distance of the same vertices to the ground-truth garment surface (mm): the part of the
    /// correspondence error that is not sliding.
    pub surface_error_mm: Stat,
    pub texture_drift_texels: Stat,
    /// The ground-truth garment texture's size `S`.
    pub texture_size: usize,
}

/// The ground truth of a synthetic capture, ready to score clothing layers against.
pub struct DriftReference {
    gt: RegisteredSequence,
    /// Body vertex → ground-truth garment vertex made from it.
    garment_of_body: Vec<Option<u32>>,
    /// Per ground-truth garment vertex, its UVs (several at a seam).
    vertex_uvs: Vec<Vec<Vec2>>,
    texture_size: usize,
}

impl DriftReference {
    /// `capture/gt`, or `None` for a capture without ground truth.
    pub fn open(capture: &Path) -> Result<Option<DriftReference>> {
        let gt_dir = capture.join("gt");
        if !gt_dir.join("registration.json").is_file() {
            return Ok(None);
        }
        let gt = RegisteredSequence::open_header(&gt_dir)?;
        let tex = gt_dir.join("textures/garment.png");
        let (w, _) = image::image_dimensions(&tex).map_err(|e| DataError::invalid(&tex, e.to_string()))?;
        let nb = gt.body.mesh.num_vertices();
        let mut garment_of_body = vec![None; nb];
        for (g, &b) in gt.garment_to_body.iter().enumerate() {
            garment_of_body[b as usize] = Some(g as u32);
        }
        let mut vertex_uvs = vec![Vec::new(); gt.garment.mesh.num_vertices()];
        for (f, t) in gt.garment.mesh.faces.iter().zip(&gt.garment.uv.face_uvs) {
            for k in 0..3 {
                let uv = gt.garment.uv.uvs[t[k] as usize];
                let list: &mut Vec<Vec2> = &mut vertex_uvs[f[k] as usize];
                if !list.iter().any(|u| (*u - uv).length() < 1e-6) {
                    list.push(uv);
                }
            }
        }
        Ok(Some(DriftReference { gt, garment_of_body, vertex_uvs, texture_size: w as usize }))
    }

    /// Scores clothing layers: per frame, the capture frame and the posed clothing vertices (mm)
    /// of a clothing template whose vertex `j` is made from body vertex `to_body[j]`.
    pub fn score(&self, to_body: &[u32], frames: &[(usize, Vec<Vec3>)]) -> Result<ClothingDrift> {
        let pairs: Vec<(usize, u32)> = to_body
            .iter()
            .enumerate()
            .filter_map(|(j, &b)| self.garment_of_body.get(b as usize).copied().flatten().map(|g| (j, g)))
            .collect();
        let root = &self.gt.root;
        let per_frame: Vec<Result<[Vec<f32>; 3]>> = frames
            .par_iter()
            .map(|(cf, x)| {
                if *cf >= self.gt.num_frames() {
                    return Err(DataError::invalid(
                        root,
                        format!("capture frame {cf} is past the ground truth's {} frames", self.gt.num_frames()),
                    ));
                }
                if x.len() != to_body.len() {
                    return Err(DataError::invalid(
                        root,
                        format!("{} clothing vertices for a {}-vertex template", x.len(), to_body.len()),
                    ));
                }
                let mesh = TriMesh::new(self.gt.garment_vertices(*cf)?, self.gt.garment.mesh.faces.clone());
                let bvh = TriangleBvh::new(&mesh);
                let layout = &self.gt.garment.uv;
                let s = self.texture_size as f32;
                let [mut corr, mut surface, mut drift] = [(); 3].map(|_| Vec::with_capacity(pairs.len()));
                for &(j, g) in &pairs {
                    corr.push((x[j] - mesh.positions[g as usize]).length());
                    if let Some(h) = bvh.closest_point(x[j]) {
                        surface.push(h.distance);
                        let t = layout.face_uvs[h.face as usize];
                        let hit: Vec2 = (0..3).map(|k| layout.uvs[t[k] as usize] * h.bary[k]).sum();
                        let d = self.vertex_uvs[g as usize]
                            .iter()
                            .map(|u| (*u - hit).length())
                            .fold(f32::INFINITY, f32::min);
                        drift.push(d * s);
                    }
                }
                Ok([corr, surface, drift])
            })
            .collect();
        let [mut corr, mut surface, mut drift] = [(); 3].map(|_| Vec::new());
        for r in per_frame {
            let [c, s, d] = r?;
            corr.extend(c);
            surface.extend(s);
            drift.extend(d);
        }
        Ok(ClothingDrift {
            frames: frames.len(),
            vertices: pairs.len(),
            correspondence_error_mm: Stat::of(corr),
            surface_error_mm: Stat::of(surface),
            texture_drift_texels: Stat::of(drift),
            texture_size: self.texture_size,
        })
    }
}

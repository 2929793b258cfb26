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
//!
//! Each of the two sliding measures is also split into its **constant** and its **temporal**
//! part: a vertex's offset averaged over the scored frames is a fixed re-parameterisation of the
//! garment — every photo looks the same under it, so no photometric method can see it, and it does
//! not blur a texture; what moves from frame to frame is what blurs the decoded texture and what
//! §5.4's alignment can correct. The temporal correspondence error is `|o_t − ō|`, with `o_t` the
//! offset `x_j − x*_g` in the ground-truth garment's local frame at `g` (its vertex normal, and
//! the direction to a fixed neighbour projected on the tangent plane), so that the body's motion
//! does not count, and its tangential part, the **sliding**; the temporal texture drift is `|δ_t − δ̄| · S` with `δ_t = u_hit − u*`.

use crate::error::{DataError, Result};
use crate::registered::RegisteredSequence;
use geometry::mesh::TriMesh;
use geometry::spatial::TriangleBvh;
use geometry::stats::Stat;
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
    /// The frame-to-frame part of the correspondence error (mm): each vertex's mean offset in
    /// the garment's local frame removed.
    #[serde(default)]
    pub temporal_correspondence_error_mm: Stat,
    /// The frame-to-frame part of the texture drift (texels): each vertex's mean UV offset removed.
    #[serde(default)]
    pub temporal_texture_drift_texels: Stat,
    /// The texture drift without the closest point: the offset `x_j − x*_g` carried into `g`'s
    /// UV chart through the ground-truth triangle at `g` (its linear map from the surface to UV),
    /// in texels — the printed pattern's flow, the same for small offsets, but not a jump of tens
    /// of texels where the closest point lands across a UV seam.
    #[serde(default)]
    pub texture_flow_texels: Stat,
    /// Its frame-to-frame part (each vertex's mean flow removed).
    #[serde(default)]
    pub temporal_texture_flow_texels: Stat,
    /// The tangential part of the frame-to-frame correspondence error (mm): sliding along the
    /// garment, what a photo of its printed pattern shows (the normal part is surface error).
    #[serde(default)]
    pub temporal_sliding_mm: Stat,
    /// The ground-truth garment texture's size `S`.
    pub texture_size: usize,
    /// With the photos' visibility ([`DriftReference::score_seen`]): the share of scored
    /// (frame, vertex) pairs some camera sees, and the sliding and frame-to-frame texture drift
    /// over those only — what a photometric method can correct.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seen: Option<SeenDrift>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SeenDrift {
    pub fraction: f64,
    pub temporal_sliding_mm: Stat,
    pub temporal_texture_drift_texels: Stat,
    pub temporal_texture_flow_texels: Stat,
}

/// One frame's offsets of the scored vertices (in the garment's local frame, mm; in UV).
#[derive(Default)]
struct FrameScores {
    offset: Vec<Vec3>,
    uv_offset: Vec<Option<Vec2>>,
    /// The offset through the ground-truth triangle at `g`, in UV.
    uv_flow: Vec<Vec2>,
    surface: Vec<f32>,
}

/// The ground truth of a synthetic capture, ready to score clothing layers against.
pub struct DriftReference {
    gt: RegisteredSequence,
    /// Body vertex → ground-truth garment vertex made from it.
    garment_of_body: Vec<Option<u32>>,
    /// Per ground-truth garment vertex, its UVs (several at a seam).
    vertex_uvs: Vec<Vec<Vec2>>,
    /// Per ground-truth garment vertex, a neighbour: the tangent direction of its local frame.
    neighbour: Vec<u32>,
    /// Per ground-truth garment vertex, a face it is a corner of (its UV chart's linear map).
    face_of: Vec<u32>,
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
        let mut neighbour = vec![u32::MAX; gt.garment.mesh.num_vertices()];
        let mut face_of = vec![0u32; gt.garment.mesh.num_vertices()];
        for (fi, (f, t)) in gt.garment.mesh.faces.iter().zip(&gt.garment.uv.face_uvs).enumerate() {
            for k in 0..3 {
                if neighbour[f[k] as usize] == u32::MAX {
                    neighbour[f[k] as usize] = f[(k + 1) % 3];
                    face_of[f[k] as usize] = fi as u32;
                }
                let uv = gt.garment.uv.uvs[t[k] as usize];
                let list: &mut Vec<Vec2> = &mut vertex_uvs[f[k] as usize];
                if !list.iter().any(|u| (*u - uv).length() < 1e-6) {
                    list.push(uv);
                }
            }
        }
        Ok(Some(DriftReference { gt, garment_of_body, vertex_uvs, neighbour, face_of, texture_size: w as usize }))
    }

    /// Scores clothing layers: per frame, the capture frame and the posed clothing vertices (mm)
    /// of a clothing template whose vertex `j` is made from body vertex `to_body[j]`.
    pub fn score(&self, to_body: &[u32], frames: &[(usize, Vec<Vec3>)]) -> Result<ClothingDrift> {
        self.score_seen(to_body, frames, None)
    }

    /// [`Self::score`], and with `seen` (per frame, per clothing vertex: some camera sees it) the
    /// same measures over the seen vertices ([`ClothingDrift::seen`]).
    ///
    /// One pass over the frames (~130 lines): the closest-point drift, the flow and their
    /// frame-to-frame parts are accumulated together per (frame, vertex) pair.
    pub fn score_seen(
        &self,
        to_body: &[u32],
        frames: &[(usize, Vec<Vec3>)],
        seen: Option<&[Vec<bool>]>,
    ) -> Result<ClothingDrift> {
        if let Some(seen) = seen.filter(|s| s.len() != frames.len()) {
            return Err(DataError::invalid(
                &self.gt.root,
                format!("visibility of {} frames for {} scored frames", seen.len(), frames.len()),
            ));
        }
        let pairs: Vec<(usize, u32)> = to_body
            .iter()
            .enumerate()
            .filter_map(|(j, &b)| self.garment_of_body.get(b as usize).copied().flatten().map(|g| (j, g)))
            .collect();
        let root = &self.gt.root;
        let per_frame: Vec<Result<FrameScores>> = frames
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
                let normals = mesh.vertex_normals();
                let bvh = TriangleBvh::new(&mesh);
                let layout = &self.gt.garment.uv;
                let mut out = FrameScores::default();
                for &(j, g) in &pairs {
                    let (g, xg) = (g as usize, mesh.positions[g as usize]);
                    let o = x[j] - xg;
                    let n = normals[g];
                    let e = mesh.positions[self.neighbour[g] as usize] - xg;
                    let t1 = (e - n * e.dot(n)).normalize_or_zero();
                    out.offset.push(Vec3::new(o.dot(t1), o.dot(n.cross(t1)), o.dot(n)));
                    out.uv_flow.push(surface_to_uv(&mesh, layout, self.face_of[g] as usize, o));
                    out.uv_offset.push(bvh.closest_point(x[j]).map(|h| {
                        out.surface.push(h.distance);
                        let t = layout.face_uvs[h.face as usize];
                        let hit: Vec2 = (0..3).map(|k| layout.uvs[t[k] as usize] * h.bary[k]).sum();
                        let nearest = self.vertex_uvs[g]
                            .iter()
                            .min_by(|a, b| (**a - hit).length().total_cmp(&(**b - hit).length()))
                            .copied()
                            .unwrap_or(hit);
                        hit - nearest
                    }));
                }
                Ok(out)
            })
            .collect();
        let per_frame: Vec<FrameScores> = per_frame.into_iter().collect::<Result<_>>()?;
        let s = self.texture_size as f32;
        let nf = per_frame.len().max(1) as f32;
        let mean_offset: Vec<Vec3> =
            (0..pairs.len()).map(|p| per_frame.iter().map(|f| f.offset[p]).sum::<Vec3>() / nf).collect();
        let mean_uv: Vec<Vec2> = (0..pairs.len())
            .map(|p| {
                let seen: Vec<Vec2> = per_frame.iter().filter_map(|f| f.uv_offset[p]).collect();
                seen.iter().copied().sum::<Vec2>() / seen.len().max(1) as f32
            })
            .collect();
        let (mut corr, mut surface, mut drift, mut corr_t, mut drift_t, mut slide_t) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mean_flow: Vec<Vec2> =
            (0..pairs.len()).map(|p| per_frame.iter().map(|f| f.uv_flow[p]).sum::<Vec2>() / nf).collect();
        let (mut flow, mut flow_t, mut seen_flow) = (Vec::new(), Vec::new(), Vec::new());
        for f in &per_frame {
            for (p, u) in f.uv_flow.iter().enumerate() {
                flow.push(u.length() * s);
                flow_t.push((*u - mean_flow[p]).length() * s);
            }
        }
        let (mut seen_slide, mut seen_drift, mut seen_count) = (Vec::new(), Vec::new(), 0usize);
        for (k, f) in per_frame.iter().enumerate() {
            let Some(seen) = seen.map(|s| &s[k]) else { break };
            for (p, (o, d)) in f.offset.iter().zip(&f.uv_offset).enumerate() {
                if seen.get(pairs[p].0).copied().unwrap_or(false) {
                    seen_count += 1;
                    seen_slide.push((*o - mean_offset[p]).truncate().length());
                    seen_flow.push((f.uv_flow[p] - mean_flow[p]).length() * s);
                    if let Some(d) = d {
                        seen_drift.push((*d - mean_uv[p]).length() * s);
                    }
                }
            }
        }
        for f in per_frame {
            surface.extend(f.surface);
            for (p, (o, d)) in f.offset.iter().zip(&f.uv_offset).enumerate() {
                corr.push(o.length());
                let t = *o - mean_offset[p];
                corr_t.push(t.length());
                slide_t.push(t.truncate().length());
                if let Some(d) = d {
                    drift.push(d.length() * s);
                    drift_t.push((*d - mean_uv[p]).length() * s);
                }
            }
        }
        Ok(ClothingDrift {
            frames: frames.len(),
            vertices: pairs.len(),
            correspondence_error_mm: Stat::of(&corr),
            surface_error_mm: Stat::of(&surface),
            texture_drift_texels: Stat::of(&drift),
            temporal_correspondence_error_mm: Stat::of(&corr_t),
            temporal_texture_drift_texels: Stat::of(&drift_t),
            temporal_sliding_mm: Stat::of(&slide_t),
            texture_flow_texels: Stat::of(&flow),
            temporal_texture_flow_texels: Stat::of(&flow_t),
            texture_size: self.texture_size,
            seen: seen.map(|_| SeenDrift {
                fraction: seen_count as f64 / (frames.len() * pairs.len()).max(1) as f64,
                temporal_sliding_mm: Stat::of(&seen_slide),
                temporal_texture_drift_texels: Stat::of(&seen_drift),
                temporal_texture_flow_texels: Stat::of(&seen_flow),
            }),
        })
    }
}

/// A displacement `d` (mm) at face `face` of `mesh` carried into its UV layout: `d` projected
/// onto the triangle's plane, in the triangle's edge coordinates, applied to its UV edges.
fn surface_to_uv(mesh: &TriMesh, layout: &geometry::uv::UvLayout, face: usize, d: Vec3) -> Vec2 {
    let (f, t) = (mesh.faces[face], layout.face_uvs[face]);
    let p = f.map(|v| mesh.positions[v as usize]);
    let u = t.map(|i| layout.uvs[i as usize]);
    let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
    let (g11, g12, g22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let det = g11 * g22 - g12 * g12;
    if det.abs() < 1e-12 {
        return Vec2::ZERO;
    }
    let (r1, r2) = (e1.dot(d), e2.dot(d));
    let a = (g22 * r1 - g12 * r2) / det;
    let b = (g11 * r2 - g12 * r1) / det;
    (u[1] - u[0]) * a + (u[2] - u[0]) * b
}

/// Per frame of the registered sequence `seq` (its clothing, with its body as occluder), which
/// clothing vertices some camera of `capture` sees ([`crate::unwrap::seen_vertices`]).
pub fn seen_clothing(capture: &crate::capture::Capture, seq: &RegisteredSequence) -> Result<Vec<Vec<bool>>> {
    let cameras: Vec<usize> = (0..capture.cameras.len()).collect();
    let tolerance = crate::dataset::build::DatasetOptions::default().visibility_tolerance_mm;
    (0..seq.num_frames())
        .into_par_iter()
        .map(|f| {
            let meshes = seq.frame_meshes(f)?;
            crate::unwrap::seen_vertices(capture, &cameras, seq.capture_frames[f], &meshes, 1, tolerance)
        })
        .collect()
}

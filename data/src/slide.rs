//! Sliding correction: moves a registered clothing layer along its own surface, frame by frame,
//! until the photos unwrapped onto it agree with one texture for the whole sequence — the
//! frame-to-frame sliding that no surface distance sees and that blurs the decoded texture
//! (docs/appearance.md). The project's addition after §5.4's per-chunk fine-tuning
//! (`train::align`); it knows no networks and can run on any registered sequence.
//!
//! Per round:
//! 1. every frame's photos are unwrapped onto its clothing (`unwrap::frame_texture`, all
//!    cameras, the body as occluder) at `texture_size`² texels: `T_f`;
//! 2. the reference `R` is their mean over the frames — in the first `key_rounds` rounds the
//!    middle frame's texture, sharp where the mean of disagreeing frames is a double image — or
//!    a texture given by the caller;
//! 3. per frame, a flow `d` in texture space (texels; one 2-vector per UV corner of the layout,
//!    interpolated over each triangle) with `T_f(u) ≈ R(u + d(u))` — what the frame shows at `u`
//!    the reference shows at `u + d` — is estimated by Gauss–Newton on
//!    `Σ_texels |T_f(u) − R(u + d(u))|² + smoothness · Σ_edges |d_a − d_b|² + damping · Σ |d|²`,
//!    coarse to fine over Gaussian-blurred textures (`levels`, σ in texels), both with their
//!    low frequencies (shading; `highpass_sigma`) removed, colours in 0–1;
//! 4. each vertex (UV `u_v`) moves to the frame's current surface point at `u_v − d(u_v)`, where
//!    the reference's content at `u_v` is — a move along the surface, so the surface error does
//!    not change beyond the re-triangulation of a curved surface. A target outside the layout, or
//!    in another chart of it, keeps the vertex where it is.
//!
//! What the flow cannot see stays: plain regions of the print move only as their neighbours pull
//! them (the smoothness term), and a vertex's constant offset over the sequence is invisible to
//! any photo (the reference is itself made from the frames).

use crate::capture::Capture;
use crate::error::{DataError, Result};
use crate::unwrap::frame_texture;
use geometry::mesh::TriMesh;
use geometry::sparse::CsrMatrix;
use geometry::uv::{NO_FACE, UvLayout, UvMapping};
use geometry::{Vec2, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlideConfig {
    /// Rounds of unwrap → reference → flow → move.
    pub rounds: usize,
    /// The first `key_rounds` rounds align to the middle frame's texture (the mean where that
    /// frame saw nothing) instead of the mean: the mean of frames that disagree is a blurred
    /// double image halfway between them, one frame is sharp.
    pub key_rounds: usize,
    /// Texels per side of the compared textures (near the photos' resolution of the garment).
    pub texture_size: usize,
    /// Gaussian σ (texels) of each level, coarse to fine.
    pub levels: Vec<f32>,
    /// σ (texels) of the low-pass taken off both textures (slow shading); 0 keeps it.
    pub highpass_sigma: f32,
    /// Gauss–Newton iterations per level.
    pub iterations: usize,
    /// Weight of `Σ_edges |d_a − d_b|²` (texels²) against the colour term (0–1 colours summed
    /// over texels and channels).
    pub smoothness: f64,
    /// Weight of `Σ |d|²`: no motion where the print says nothing.
    pub damping: f64,
    /// Colour difference (0–1, per channel) beyond which a texel's weight falls off (Cauchy);
    /// 0 = plain least squares.
    pub robust_scale: f64,
    /// Largest flow per round (texels).
    pub max_step_texels: f32,
    /// A texel is seen by a camera when its surface point is within this depth of the front-most
    /// surface there (mm).
    pub visibility_tolerance_mm: f32,
}

impl Default for SlideConfig {
    fn default() -> Self {
        SlideConfig {
            rounds: 3,
            key_rounds: 0,
            texture_size: 256,
            levels: vec![3.0, 1.5, 0.75],
            highpass_sigma: 6.0,
            iterations: 3,
            smoothness: 0.03,
            damping: 1e-3,
            robust_scale: 0.0,
            max_step_texels: 3.0,
            visibility_tolerance_mm: crate::dataset::build::DatasetOptions::default().visibility_tolerance_mm,
        }
    }
}

impl SlideConfig {
    /// A TOML file of these keys (the others keep their defaults); unknown keys and bad values
    /// are errors naming the file.
    pub fn from_file(path: &std::path::Path) -> Result<SlideConfig> {
        let text = geometry::io::read_text(path)?;
        let cfg: SlideConfig = toml::from_str(&text).map_err(|e| DataError::invalid(path, e.message().to_string()))?;
        cfg.validate().map_err(|e| DataError::invalid(path, e))?;
        Ok(cfg)
    }

    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.texture_size < 8 || self.texture_size > 4096 {
            return Err(format!("texture_size = {}: expected 8..=4096", self.texture_size));
        }
        if self.levels.iter().any(|s| !(s.is_finite() && *s >= 0.0 && *s <= 64.0)) {
            return Err(format!("levels = {:?}: each σ must be in 0..=64 texels", self.levels));
        }
        let finite = [self.smoothness, self.damping, self.robust_scale].iter().all(|w| w.is_finite() && *w >= 0.0);
        if !finite || self.damping <= 0.0 {
            return Err("smoothness and robust_scale must be ≥ 0 and damping > 0 (finite)".into());
        }
        if !(self.max_step_texels.is_finite() && self.max_step_texels > 0.0) {
            return Err(format!("max_step_texels = {}: expected > 0", self.max_step_texels));
        }
        if !(self.highpass_sigma.is_finite() && (0.0..=256.0).contains(&self.highpass_sigma)) {
            return Err(format!("highpass_sigma = {}: expected 0..=256 texels", self.highpass_sigma));
        }
        Ok(())
    }
}

/// A planar RGB texture (0–1) with the texels that hold a colour.
#[derive(Clone, Debug)]
pub struct Texture {
    pub size: usize,
    pub rgb: Vec<f32>,
    pub valid: Vec<bool>,
}

impl Texture {
    /// From planar sums (0–255) and per-texel view counts, as `unwrap` returns them.
    pub fn from_sums(size: usize, sum: &[f32], count: &[f32]) -> Texture {
        let n = size * size;
        let rgb = (0..3 * n).map(|i| sum[i] / count[i % n].max(1.0) / 255.0).collect();
        Texture { size, rgb, valid: count.iter().map(|&c| c > 0.0).collect() }
    }

    /// As an 8-bit RGB image (row 0 at the top, as the texture's texels), black where unseen.
    pub fn to_image(&self) -> crate::image::Image8 {
        let n = self.size * self.size;
        let mut im = crate::image::Image8::new(self.size, self.size, 3);
        for i in (0..n).filter(|&i| self.valid[i]) {
            (0..3).for_each(|c| im.data[i * 3 + c] = (self.rgb[c * n + i] * 255.0).round().clamp(0.0, 255.0) as u8);
        }
        im
    }

    /// Normalised Gaussian blur at σ (texels; 0 = none) minus, when `highpass` > 0, the same at
    /// σ = `highpass`; valid where the texture was.
    fn filtered(&self, sigma: f32, highpass: f32) -> Texture {
        let mut rgb = blur(self, sigma);
        if highpass > 0.0 {
            rgb.iter_mut().zip(blur(self, highpass)).for_each(|(a, b)| *a -= b);
        }
        Texture { size: self.size, rgb, valid: self.valid.clone() }
    }
}

/// Normalised convolution of the valid texels with a Gaussian of σ texels (separable).
fn blur(t: &Texture, sigma: f32) -> Vec<f32> {
    let (s, n) = (t.size, t.size * t.size);
    if sigma <= 0.0 {
        return t.rgb.iter().enumerate().map(|(i, &v)| if t.valid[i % n] { v } else { 0.0 }).collect();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-r..=r).map(|k| (-(k * k) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; n];
        for y in 0..s {
            for x in 0..s {
                let mut acc = 0.0;
                for (j, w) in kernel.iter().enumerate() {
                    let o = j as isize - r;
                    let (xx, yy) = if horizontal { (x as isize + o, y as isize) } else { (x as isize, y as isize + o) };
                    if xx >= 0 && yy >= 0 && (xx as usize) < s && (yy as usize) < s {
                        acc += w * src[yy as usize * s + xx as usize];
                    }
                }
                out[y * s + x] = acc;
            }
        }
        out
    };
    let mask: Vec<f32> = t.valid.iter().map(|&v| v as u8 as f32).collect();
    let weight = pass(&pass(&mask, true), false);
    let mut out = vec![0.0f32; 3 * n];
    for c in 0..3 {
        let plane: Vec<f32> = (0..n).map(|i| t.rgb[c * n + i] * mask[i]).collect();
        let b = pass(&pass(&plane, true), false);
        for i in 0..n {
            out[c * n + i] = if weight[i] > 1e-6 { b[i] / weight[i] } else { 0.0 };
        }
    }
    out
}

/// A filtered reference with its gradients, sampled bilinearly in texel-centre coordinates
/// (texel (x, y)'s centre at (x, y), y down).
struct Sampler {
    size: usize,
    value: Vec<f32>,
    grad: [Vec<f32>; 2],
    /// Texels whose value and central-difference gradient exist.
    ok: Vec<bool>,
}

impl Sampler {
    fn new(t: &Texture) -> Sampler {
        let (s, n) = (t.size, t.size * t.size);
        let (mut gx, mut gy, mut ok) = (vec![0.0; 3 * n], vec![0.0; 3 * n], vec![false; n]);
        for y in 1..s.saturating_sub(1) {
            for x in 1..s - 1 {
                let i = y * s + x;
                if !(t.valid[i] && t.valid[i - 1] && t.valid[i + 1] && t.valid[i - s] && t.valid[i + s]) {
                    continue;
                }
                ok[i] = true;
                for c in 0..3 {
                    gx[c * n + i] = (t.rgb[c * n + i + 1] - t.rgb[c * n + i - 1]) / 2.0;
                    gy[c * n + i] = (t.rgb[c * n + i + s] - t.rgb[c * n + i - s]) / 2.0;
                }
            }
        }
        Sampler { size: s, value: t.rgb.clone(), grad: [gx, gy], ok }
    }

    /// Value and gradient per channel at `q`, if its four texels are usable.
    fn sample(&self, q: Vec2) -> Option<[(f32, Vec2); 3]> {
        let (x0, y0) = (q.x.floor(), q.y.floor());
        if !(x0 >= 0.0 && y0 >= 0.0 && (x0 as usize) + 1 < self.size && (y0 as usize) + 1 < self.size) {
            return None;
        }
        let (fx, fy) = (q.x - x0, q.y - y0);
        let (s, n) = (self.size, self.size * self.size);
        let i = y0 as usize * s + x0 as usize;
        let corners =
            [(i, (1.0 - fx) * (1.0 - fy)), (i + 1, fx * (1.0 - fy)), (i + s, (1.0 - fx) * fy), (i + s + 1, fx * fy)];
        if corners.iter().any(|&(j, _)| !self.ok[j]) {
            return None;
        }
        let mut out = [(0.0, Vec2::ZERO); 3];
        for (c, o) in out.iter_mut().enumerate() {
            for &(j, w) in &corners {
                o.0 += w * self.value[c * n + j];
                o.1 += w * Vec2::new(self.grad[0][c * n + j], self.grad[1][c * n + j]);
            }
        }
        Some(out)
    }
}

/// The clothing layout at one resolution: per face its welded UV corners (the flow's unknowns),
/// per corner its texel-centre position, the layout's edges.
pub struct SlideLayout {
    mapping: UvMapping,
    face_uvs: Vec<[u32; 3]>,
    corner_position: Vec<Vec2>,
    edges: Vec<(u32, u32)>,
    /// Per position vertex, one of its UV corners (`u32::MAX` for a vertex no face uses).
    vertex_corner: Vec<u32>,
    /// Per corner, its chart (the smallest corner connected to it).
    chart: Vec<u32>,
}

impl SlideLayout {
    pub fn new(faces: &[[u32; 3]], num_vertices: usize, layout: &UvLayout, size: usize) -> Result<SlideLayout> {
        let mapping = UvMapping::new(faces, num_vertices, layout, size, size)?;
        let s = size as f32;
        // One unknown per (position vertex, UV point): corners a layout lists apart but that are
        // the same point of the same vertex are welded, so the smoothness term connects faces.
        let mut id = std::collections::HashMap::new();
        let mut corner_position = Vec::new();
        let face_uvs: Vec<[u32; 3]> = faces
            .iter()
            .zip(&layout.face_uvs)
            .map(|(f, t)| {
                [0, 1, 2].map(|k| {
                    let u = layout.uvs[t[k] as usize];
                    *id.entry((f[k], u.x.to_bits(), u.y.to_bits())).or_insert_with(|| {
                        corner_position.push(Vec2::new(u.x * s - 0.5, (1.0 - u.y) * s - 0.5));
                        (corner_position.len() - 1) as u32
                    })
                })
            })
            .collect();
        let mut edges: Vec<(u32, u32)> = face_uvs
            .iter()
            .flat_map(|t| (0..3).map(move |k| (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]))))
            .collect();
        edges.sort_unstable();
        edges.dedup();
        // Charts: connected components of the corners; a vertex only moves within its own.
        let mut chart: Vec<u32> = (0..corner_position.len() as u32).collect();
        fn root(chart: &mut [u32], mut a: u32) -> u32 {
            while chart[a as usize] != a {
                chart[a as usize] = chart[chart[a as usize] as usize];
                a = chart[a as usize];
            }
            a
        }
        for &(a, b) in &edges {
            let (ra, rb) = (root(&mut chart, a), root(&mut chart, b));
            chart[ra.max(rb) as usize] = ra.min(rb);
        }
        let chart: Vec<u32> = (0..chart.len() as u32).map(|a| root(&mut chart, a)).collect();
        let mut vertex_corner = vec![u32::MAX; num_vertices];
        for (f, t) in faces.iter().zip(&face_uvs) {
            for k in 0..3 {
                if vertex_corner[f[k] as usize] == u32::MAX {
                    vertex_corner[f[k] as usize] = t[k];
                }
            }
        }
        Ok(SlideLayout { mapping, face_uvs, corner_position, edges, vertex_corner, chart })
    }

    /// Unknowns of the flow: the layout's distinct (vertex, UV point) corners.
    pub fn num_corners(&self) -> usize {
        self.corner_position.len()
    }

    pub fn size(&self) -> usize {
        self.mapping.raster.width
    }

    /// The photos of capture frame `frame` unwrapped onto `meshes[layer]`, all cameras.
    pub fn unwrap(
        &self,
        capture: &Capture,
        frame: usize,
        meshes: &[TriMesh],
        layer: usize,
        tol: f32,
    ) -> Result<Texture> {
        let cameras: Vec<usize> = (0..capture.cameras.len()).collect();
        let (sum, count) = frame_texture(capture, &cameras, frame, meshes, layer, &self.mapping, tol)?;
        Ok(Texture::from_sums(self.size(), &sum, &count))
    }

    /// The flow (texels, per UV corner) with `frame(u) ≈ reference(u + d(u))` (module doc, step 3).
    pub fn flow(&self, frame: &Texture, reference: &Texture, cfg: &SlideConfig) -> Vec<Vec2> {
        let nc = self.corner_position.len();
        let mut d = vec![Vec2::ZERO; nc];
        let raster = &self.mapping.raster;
        let s = raster.width;
        for &sigma in &cfg.levels {
            let f = frame.filtered(sigma, cfg.highpass_sigma);
            let r = Sampler::new(&reference.filtered(sigma, cfg.highpass_sigma));
            for _ in 0..cfg.iterations {
                let mut triplets: Vec<(u32, u32, f64)> = Vec::new();
                let mut rhs = vec![0.0f64; 2 * nc];
                for (i, (&face, b)) in raster.texel_face.iter().zip(&raster.texel_bary).enumerate() {
                    if face == NO_FACE || !f.valid[i] {
                        continue;
                    }
                    let t = self.face_uvs[face as usize];
                    let di: Vec2 = (0..3).map(|k| d[t[k] as usize] * b[k]).sum();
                    let q = Vec2::new((i % s) as f32, (i / s) as f32) + di;
                    let Some(samples) = r.sample(q) else { continue };
                    // Σ_c g gᵀ and Σ_c g e for this texel, weighted down where the colours disagree
                    // beyond what a slide explains (an occluder, a shadow): Cauchy's IRLS weight.
                    let e: [f64; 3] = [0, 1, 2].map(|c| (f.rgb[c * s * s + i] - samples[c].0) as f64);
                    let w = match cfg.robust_scale {
                        c if c > 0.0 => 1.0 / (1.0 + e.iter().map(|e| e * e).sum::<f64>() / (3.0 * c * c)),
                        _ => 1.0,
                    };
                    let (mut gg, mut ge) = ([[0.0f64; 2]; 2], [0.0f64; 2]);
                    for (c, (_, g)) in samples.iter().enumerate() {
                        let e = w * e[c];
                        let g = [g.x as f64, g.y as f64];
                        for a in 0..2 {
                            ge[a] += g[a] * e;
                            for bb in 0..2 {
                                gg[a][bb] += w * g[a] * g[bb];
                            }
                        }
                    }
                    for k in 0..3 {
                        for a in 0..2 {
                            rhs[2 * t[k] as usize + a] += b[k] as f64 * ge[a];
                        }
                        for l in 0..3 {
                            let w = (b[k] * b[l]) as f64;
                            for a in 0..2 {
                                for bb in 0..2 {
                                    let row = 2 * t[k] + a as u32;
                                    triplets.push((row, 2 * t[l] + bb as u32, w * gg[a][bb]));
                                }
                            }
                        }
                    }
                }
                for &(a, b) in &self.edges {
                    let diff = d[a as usize] - d[b as usize];
                    for c in 0..2u32 {
                        let (ra, rb) = (2 * a + c, 2 * b + c);
                        triplets.extend([
                            (ra, ra, cfg.smoothness),
                            (rb, rb, cfg.smoothness),
                            (ra, rb, -cfg.smoothness),
                            (rb, ra, -cfg.smoothness),
                        ]);
                        rhs[ra as usize] -= cfg.smoothness * diff[c as usize] as f64;
                        rhs[rb as usize] += cfg.smoothness * diff[c as usize] as f64;
                    }
                }
                for (k, dk) in d.iter().enumerate() {
                    for c in 0..2 {
                        triplets.push(((2 * k + c) as u32, (2 * k + c) as u32, cfg.damping));
                        rhs[2 * k + c] -= cfg.damping * dk[c] as f64;
                    }
                }
                let h = CsrMatrix::from_triplets(2 * nc, 2 * nc, triplets);
                let step = conjugate_gradient(&h, &rhs, 1000, 1e-8);
                for (k, dk) in d.iter_mut().enumerate() {
                    *dk += Vec2::new(step[2 * k] as f32, step[2 * k + 1] as f32);
                    let len = dk.length();
                    if len > cfg.max_step_texels {
                        *dk *= cfg.max_step_texels / len;
                    }
                }
            }
        }
        d
    }

    /// The mean colour difference (0–255) of `frame` to `reference` over the covered texels both
    /// hold, at the finest level's filter.
    pub fn residual(&self, frame: &Texture, reference: &Texture, cfg: &SlideConfig) -> f64 {
        let sigma = cfg.levels.last().copied().unwrap_or(0.0);
        let (f, r) = (frame.filtered(sigma, cfg.highpass_sigma), reference.filtered(sigma, cfg.highpass_sigma));
        let n = f.size * f.size;
        let (mut sum, mut count) = (0.0f64, 0usize);
        for i in (0..n).filter(|&i| f.valid[i] && r.valid[i] && self.mapping.raster.texel_face[i] != NO_FACE) {
            sum += (0..3).map(|c| (f.rgb[c * n + i] - r.rgb[c * n + i]).abs() as f64).sum::<f64>() / 3.0;
            count += 1;
        }
        255.0 * sum / count.max(1) as f64
    }

    /// Each vertex moved to the surface point at its UV minus the flow (module doc, step 4).
    pub fn slide(&self, positions: &[Vec3], faces: &[[u32; 3]], d: &[Vec2]) -> Vec<Vec3> {
        let raster = &self.mapping.raster;
        let s = raster.width as isize;
        positions
            .iter()
            .enumerate()
            .map(|(v, &x)| {
                let t = self.vertex_corner[v];
                if t == u32::MAX {
                    return x;
                }
                let q = self.corner_position[t as usize] - d[t as usize];
                let (tx, ty) = (q.x.round() as isize, q.y.round() as isize);
                if tx < 0 || ty < 0 || tx >= s || ty >= s {
                    return x;
                }
                let face = raster.texel_face[(ty * s + tx) as usize];
                if face == NO_FACE || self.chart[self.face_uvs[face as usize][0] as usize] != self.chart[t as usize] {
                    return x;
                }
                let c = self.face_uvs[face as usize].map(|k| self.corner_position[k as usize]);
                let b = barycentric(q, c).map(|w| w.max(0.0));
                let total: f32 = b.iter().sum();
                if total <= 0.0 {
                    return x;
                }
                let f = faces[face as usize];
                (0..3).map(|k| positions[f[k] as usize] * (b[k] / total)).sum()
            })
            .collect()
    }
}

fn barycentric(q: Vec2, c: [Vec2; 3]) -> [f32; 3] {
    let (e1, e2, p) = (c[1] - c[0], c[2] - c[0], q - c[0]);
    let det = e1.x * e2.y - e1.y * e2.x;
    if det.abs() < 1e-12 {
        return [1.0, 0.0, 0.0];
    }
    let b1 = (p.x * e2.y - p.y * e2.x) / det;
    let b2 = (e1.x * p.y - e1.y * p.x) / det;
    [1.0 - b1 - b2, b1, b2]
}

/// Jacobi-preconditioned conjugate gradient for the SPD system `a x = b`.
fn conjugate_gradient(a: &CsrMatrix, b: &[f64], max_iterations: usize, tolerance: f64) -> Vec<f64> {
    let n = b.len();
    let diag: Vec<f64> = (0..n).map(|r| a.get(r, r).max(1e-12)).collect();
    let mut x = vec![0.0; n];
    let mut r = b.to_vec();
    let mut z: Vec<f64> = r.iter().zip(&diag).map(|(r, d)| r / d).collect();
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let norm_b = b.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-30);
    for _ in 0..max_iterations {
        let ap = a.mul_vec(&p);
        let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
        if pap <= 0.0 {
            break;
        }
        let alpha = rz / pap;
        x.iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
        r.iter_mut().zip(&ap).for_each(|(r, ap)| *r -= alpha * ap);
        if r.iter().map(|v| v * v).sum::<f64>().sqrt() < tolerance * norm_b {
            break;
        }
        z = r.iter().zip(&diag).map(|(r, d)| r / d).collect();
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        p = z.iter().zip(&p).map(|(z, p)| z + rz_new / rz * p).collect();
        rz = rz_new;
    }
    x
}

/// One frame of the clothing to correct: the capture frame and its scene (posed, mm), the
/// clothing at `layer`.
pub struct SlideFrame {
    pub capture_frame: usize,
    pub meshes: Vec<TriMesh>,
}

/// Per round, the mean move of the clothing vertices (mm) and the mean colour difference to the
/// reference over the texels both hold (0–255, before the move, at the finest level's filter).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct SlideReport {
    pub rounds: Vec<f64>,
    pub residual: Vec<f64>,
    pub seconds: f64,
}

/// Runs the correction (module doc) on `frames` in place; `reference`: a texture to align to at
/// the layout's size (else the frames' own mean, re-made every round). Returns the report and the
/// last round's reference.
pub fn correct_sliding(
    capture: &Capture,
    frames: &mut [SlideFrame],
    layer: usize,
    layout: &UvLayout,
    reference: Option<&Texture>,
    cfg: &SlideConfig,
) -> Result<(SlideReport, Option<Texture>)> {
    cfg.validate().map_err(|e| DataError::invalid(&capture.root, format!("sliding correction: {e}")))?;
    let timer = std::time::Instant::now();
    let Some(first) = frames.first() else { return Ok((SlideReport::default(), None)) };
    let mesh = &first.meshes[layer];
    let sl = SlideLayout::new(&mesh.faces, mesh.num_vertices(), layout, cfg.texture_size)?;
    let mut report = SlideReport::default();
    let mut last = None;
    for round in 0..cfg.rounds {
        let textures: Vec<Texture> = frames
            .par_iter()
            .map(|f| sl.unwrap(capture, f.capture_frame, &f.meshes, layer, cfg.visibility_tolerance_mm))
            .collect::<Result<_>>()?;
        let (mean, keyed);
        let reference = match reference {
            Some(r) => r,
            None => {
                mean = mean_of(&textures);
                if round < cfg.key_rounds {
                    keyed = with_fallback(&textures[textures.len() / 2], &mean);
                    &keyed
                } else {
                    &mean
                }
            }
        };
        let moves: Vec<(f64, f64)> = frames
            .par_iter_mut()
            .zip(&textures)
            .map(|(f, t)| {
                let residual = sl.residual(t, reference, cfg);
                let d = sl.flow(t, reference, cfg);
                let clothing = &mut f.meshes[layer];
                let moved = sl.slide(&clothing.positions, &clothing.faces, &d);
                let total: f64 = moved.iter().zip(&clothing.positions).map(|(a, b)| (*a - *b).length() as f64).sum();
                clothing.positions = moved;
                (total / clothing.positions.len().max(1) as f64, residual)
            })
            .collect();
        let n = moves.len() as f64;
        report.rounds.push(moves.iter().map(|m| m.0).sum::<f64>() / n);
        report.residual.push(moves.iter().map(|m| m.1).sum::<f64>() / n);
        last = Some(reference.clone());
    }
    report.seconds = timer.elapsed().as_secs_f64();
    Ok((report, last))
}

/// `t` where it holds a colour, `fallback` elsewhere.
fn with_fallback(t: &Texture, fallback: &Texture) -> Texture {
    let n = t.size * t.size;
    let mut out = fallback.clone();
    for i in (0..n).filter(|&i| t.valid[i]) {
        (0..3).for_each(|c| out.rgb[c * n + i] = t.rgb[c * n + i]);
        out.valid[i] = true;
    }
    out
}

/// The mean of textures over the frames that saw each texel.
pub fn mean_of(textures: &[Texture]) -> Texture {
    let size = textures[0].size;
    let n = size * size;
    let (mut sum, mut count) = (vec![0.0f32; 3 * n], vec![0.0f32; n]);
    for t in textures {
        for i in (0..n).filter(|&i| t.valid[i]) {
            (0..3).for_each(|c| sum[c * n + i] += t.rgb[c * n + i] * 255.0);
            count[i] += 1.0;
        }
    }
    Texture::from_sums(size, &sum, &count)
}

/// What `twolayer slide` did: the correction's report and, for a synthetic capture, the clothing
/// drift of the input and of the corrected sequence.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SlideSummary {
    pub registered: std::path::PathBuf,
    pub capture: std::path::PathBuf,
    pub config: SlideConfig,
    pub report: SlideReport,
    pub before: Option<crate::drift::ClothingDrift>,
    pub after: Option<crate::drift::ClothingDrift>,
}

/// Corrects the clothing of the registered sequence `registered` of `capture` and writes the
/// result to `out` (whole or not at all; `out/slide.json` holds the [`SlideSummary`]).
pub fn slide_sequence(
    registered: &std::path::Path,
    capture: &std::path::Path,
    out: &std::path::Path,
    cfg: &SlideConfig,
) -> Result<SlideSummary> {
    use crate::registered::RegisteredSequence;
    let seq = RegisteredSequence::open(registered)?;
    let cap = Capture::open(capture)?;
    let mut frames = (0..seq.num_frames())
        .into_par_iter()
        .map(|f| Ok(SlideFrame { capture_frame: seq.capture_frames[f], meshes: seq.frame_meshes(f)?.to_vec() }))
        .collect::<Result<Vec<_>>>()?;
    let reference = crate::drift::DriftReference::open(capture)?;
    let score = |frames: &[SlideFrame]| -> Result<Option<crate::drift::ClothingDrift>> {
        let Some(r) = &reference else { return Ok(None) };
        let x: Vec<(usize, Vec<Vec3>)> =
            frames.iter().map(|f| (f.capture_frame, f.meshes[1].positions.clone())).collect();
        r.score(&seq.garment_to_body, &x).map(Some)
    };
    let before = score(&frames)?;
    let (report, texture) = correct_sliding(&cap, &mut frames, 1, &seq.garment.uv, None, cfg)?;
    let summary = SlideSummary {
        registered: registered.to_path_buf(),
        capture: capture.to_path_buf(),
        config: cfg.clone(),
        report,
        before,
        after: score(&frames)?,
    };
    crate::staging::write_folder(out, |tmp| {
        let mut header = seq.clone();
        header.root = tmp.to_path_buf();
        header.write_header(tmp)?;
        for (k, f) in frames.iter().enumerate() {
            RegisteredSequence::write_frame(tmp, k, &f.meshes[0], &f.meshes[1])?;
        }
        if let Some(t) = &texture {
            t.to_image().write(&tmp.join("reference.png"))?;
        }
        crate::capture::write_json(&tmp.join("slide.json"), &summary)
    })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `n × n`-vertex grid over a 400 mm square (z = 0), its UVs spanning [0, 1]².
    fn grid(n: usize) -> (TriMesh, UvLayout) {
        let mut positions = Vec::new();
        let mut uvs = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (u, v) = (i as f32 / (n - 1) as f32, j as f32 / (n - 1) as f32);
                positions.push(Vec3::new(u * 400.0 - 200.0, v * 400.0 - 200.0, 0.0));
                uvs.push(Vec2::new(u, v));
            }
        }
        let mut faces = Vec::new();
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let a = (j * n + i) as u32;
                faces.push([a, a + 1, a + n as u32 + 1]);
                faces.push([a, a + n as u32 + 1, a + n as u32]);
            }
        }
        (TriMesh::new(positions, faces.clone()), UvLayout { uvs, face_uvs: faces })
    }

    /// A smooth print: three channels of crossed sinusoids (texel-centre coordinates).
    fn print(size: usize, shift: Vec2) -> Texture {
        let n = size * size;
        let mut rgb = vec![0.0; 3 * n];
        for i in 0..n {
            let (x, y) = ((i % size) as f32 + shift.x, (i / size) as f32 + shift.y);
            rgb[i] = 0.5 + 0.4 * (x / 2.5).sin() * (y / 3.5).cos();
            rgb[n + i] = 0.5 + 0.4 * (x / 3.0 + 1.0).cos();
            rgb[2 * n + i] = 0.5 + 0.4 * (y / 2.8 + 0.3).sin();
        }
        Texture { size, rgb, valid: vec![true; n] }
    }

    #[test]
    fn a_shifted_print_gives_its_shift_as_flow_and_the_vertices_slide_by_it_along_the_surface() {
        let size = 64;
        let (mesh, layout) = grid(9);
        let sl = SlideLayout::new(&mesh.faces, mesh.num_vertices(), &layout, size).unwrap();
        // The frame shows at u what the reference shows at u + (1.3, −0.7) texels.
        let shift = Vec2::new(1.3, -0.7);
        let cfg = SlideConfig { levels: vec![2.0, 1.0, 0.0], iterations: 4, damping: 1e-4, ..SlideConfig::default() };
        let d = sl.flow(&print(size, shift), &print(size, Vec2::ZERO), &cfg);
        // Every UV corner two grid cells from the border (where the reference's samples run out)
        // gets it.
        let errors: Vec<(usize, f32)> = (sl.corner_position.iter().enumerate())
            .filter(|(_, p)| p.x > 10.0 && p.y > 10.0 && p.x < 54.0 && p.y < 54.0)
            .map(|(k, _)| (k, (d[k] - shift).length()))
            .collect();
        // (Bilinear interpolation of the reference between texels costs a few hundredths.)
        let mean = errors.iter().map(|e| e.1).sum::<f32>() / errors.len() as f32;
        assert!(errors.len() >= 25 && mean < 0.05 && errors.iter().all(|e| e.1 < 0.1), "{errors:?}");
        let moved = sl.slide(&mesh.positions, &mesh.faces, &d);
        // 400 mm over 64 texels; texel y runs down, the square's y up: the vertex goes to the
        // surface point at its UV − d, i.e. Δx = −1.3 · 6.25 mm, Δy = −0.7 · 6.25 mm.
        let mm = 400.0 / size as f32;
        let mut interior = 0;
        for (v, (a, b)) in moved.iter().zip(&mesh.positions).enumerate() {
            assert!(a.z.abs() < 1e-4, "vertex {v} left the surface: {a}");
            if b.x.abs() < 150.0 && b.y.abs() < 150.0 {
                let expect = Vec3::new(-shift.x * mm, shift.y * mm, 0.0);
                assert!((*a - *b - expect).length() < 0.4, "vertex {v}: moved {} expected {expect}", *a - *b);
                interior += 1;
            }
        }
        assert!(interior >= 25, "{interior} interior vertices");
        // A print that shows nothing (flat colour) moves nothing.
        let flat = Texture { size, rgb: vec![0.5; 3 * size * size], valid: vec![true; size * size] };
        assert!(sl.flow(&flat, &flat, &cfg).iter().all(|d| d.length() < 1e-6));
    }

    #[test]
    fn a_bad_setting_is_named() {
        let bad = SlideConfig { damping: 0.0, ..SlideConfig::default() };
        assert!(bad.validate().unwrap_err().contains("damping"));
        let bad = SlideConfig { levels: vec![f32::NAN], ..SlideConfig::default() };
        assert!(bad.validate().unwrap_err().contains("levels"));
    }
}

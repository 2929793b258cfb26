//! The flow in texture space: the clothing layout at one resolution and its Gauss–Newton solve.

use super::SlideConfig;
use super::texture::{Sampler, Texture};
use crate::capture::Capture;
use crate::error::Result;
use crate::unwrap::frame_texture;
use geometry::mesh::TriMesh;
use geometry::sparse::CsrMatrix;
use geometry::uv::{NO_FACE, UvLayout, UvMapping};
use geometry::{Vec2, Vec3};

/// The clothing layout at one resolution: per face its welded UV corners (the flow's unknowns),
/// per corner its texel-centre position, the layout's edges.
pub struct SlideLayout {
    mapping: UvMapping,
    face_uvs: Vec<[u32; 3]>,
    pub(super) corner_position: Vec<Vec2>,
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

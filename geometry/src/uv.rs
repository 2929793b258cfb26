//! UV-space maps: rasterising a mesh's texture layout into a per-texel (triangle, barycentric)
//! map, carrying vertex attributes into UV space ([`to_uv`]) and back ([`from_uv`]), and writing
//! maps as PNG images for a person to look at ([`write_png`]).
//!
//! # Conventions
//!
//! * A map of `W × H` texels is stored row-major, **row 0 at the top of the image**. Texel
//!   `(x, y)` (index `y·W + x`) has its centre at `u = (x + 0.5) / W`, `v = 1 − (y + 0.5) / H`:
//!   OBJ's `v` points up, image rows go down. In *texel coordinates* a UV point `(u, v)` lies at
//!   `(u·W, (1 − v)·H)`, and the centre of texel `(x, y)` at `(x + 0.5, y + 0.5)`.
//! * **Coverage.** A texel belongs to a triangle when its centre is inside it. The test is exact:
//!   the corners are snapped to a fixed-point grid of 1/65536 texel and the edge functions are
//!   evaluated in integer arithmetic. A centre exactly on an edge or a corner follows the
//!   **top-left fill rule**: it belongs to the triangle for which that edge is a top edge
//!   (horizontal, interior below) or a left edge (interior to its right). This is the same as
//!   moving every centre by an infinitesimal step to the right and a far smaller one down, so a
//!   centre on an edge shared by two triangles, or on a corner shared by a fan that tiles its
//!   neighbourhood, belongs to exactly one of them. Both windings are accepted (UV triangles may
//!   be clockwise or counter-clockwise; the rule is applied after orienting each one);
//!   degenerate triangles (zero area after snapping), triangles with non-finite or absurdly
//!   large UVs, and triangles whose UV indices are out of range are skipped. Where triangles of
//!   the layout overlap, a texel goes to the **lowest-index** triangle containing its centre.
//! * **Barycentrics** are those of the texel centre with respect to the triangle's three corners
//!   in the order of `faces[f]` (equivalently `face_uvs[f]`); they are non-negative and sum to 1.
//! * **Sampling back** ([`from_uv`]): each vertex reads, at each of its UV coordinates (a vertex
//!   on a seam has several), the bilinear weights of the four texels whose centres surround the
//!   point, keeping only covered texels and renormalising; if none of the four is covered it
//!   takes the nearest covered texel whose centre is within 3 texels. The duplicates of a seam
//!   vertex are averaged with equal weight. Vertices used by no face get no samples and read 0.
//!
//! Rasterisation, [`to_uv`] and [`from_uv`] run in parallel with rayon.

use crate::error::{GeometryError, Result};
use crate::io::write_atomic;
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::path::Path;

/// Texture coordinates of a mesh: per triangle the indices into `uvs` (parallel to the mesh's
/// position faces). Seams = a position vertex with several uv indices.
#[derive(Clone, Debug)]
pub struct UvLayout {
    pub uvs: Vec<Vec2>,
    pub face_uvs: Vec<[u32; 3]>,
}

impl UvLayout {
    /// The layout stretched, each axis on its own, so that the bounding box of the UVs its faces
    /// use becomes `[margin, 1 − margin]²`: a chart that fills part of a shared atlas (the
    /// clothing cut from the body's UVs) then gets every texel of its own map. An affine map of
    /// each axis, so the triangles, their barycentrics and the seams are unchanged; texels become
    /// rectangles on the surface where the two axes' factors differ. A layout whose used UVs are
    /// degenerate along an axis (or that no face uses) is returned unchanged along it.
    pub fn filled(&self, margin: f32) -> UvLayout {
        let used = self.face_uvs.iter().flatten().filter_map(|&i| self.uvs.get(i as usize)).filter(|p| p.is_finite());
        let (lo, hi) = used
            .fold((Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        let span = 1.0 - 2.0 * margin;
        let axis = |x: f32, lo: f32, hi: f32| if hi > lo { margin + (x - lo) / (hi - lo) * span } else { x };
        let uvs = self.uvs.iter().map(|p| Vec2::new(axis(p.x, lo.x, hi.x), axis(p.y, lo.y, hi.y))).collect();
        UvLayout { uvs, face_uvs: self.face_uvs.clone() }
    }
}

/// Marks an uncovered texel in [`UvRaster::texel_face`].
pub const NO_FACE: u32 = u32::MAX;

/// Per-texel (triangle, barycentric) map.
#[derive(Clone, Debug)]
pub struct UvRaster {
    pub width: usize,
    pub height: usize,
    /// Per texel (row-major, row 0 at the top) the triangle whose interior holds its centre, or [`NO_FACE`].
    pub texel_face: Vec<u32>,
    /// Per texel the barycentrics of its centre in that triangle (zero where uncovered).
    pub texel_bary: Vec<[f32; 3]>,
}

impl UvRaster {
    /// Per texel: covered by a triangle.
    pub fn coverage(&self) -> Vec<bool> {
        self.texel_face.iter().map(|&f| f != NO_FACE).collect()
    }
}

/// Fixed-point resolution of the rasteriser: 2^16 steps per texel.
const SUB_BITS: u32 = 16;
const ONE: i64 = 1 << SUB_BITS;
const HALF: i64 = ONE / 2;
/// Snapped coordinates beyond this magnitude make a triangle be skipped (keeps i128 products safe).
const MAX_SNAPPED: f64 = (1u64 << 42) as f64;

/// A triangle prepared for rasterisation, in fixed-point texel coordinates.
struct Setup {
    face: u32,
    /// Per edge i (opposite corner i, from corner i+1 to corner i+2): start point and direction.
    a: [[i64; 2]; 3],
    d: [[i64; 2]; 3],
    /// Twice the signed area (sum of the three edge functions).
    area: i128,
    /// +1 or −1: makes every edge function positive inside.
    sign: i128,
    /// 0 where the edge is top or left (a centre on it counts), −1 otherwise.
    bias: [i128; 3],
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl Setup {
    /// Edge function of edge `i` at fixed-point point (px, py).
    #[inline]
    fn edge(&self, i: usize, px: i64, py: i64) -> i128 {
        let [ax, ay] = self.a[i];
        let [dx, dy] = self.d[i];
        dx as i128 * (py - ay) as i128 - dy as i128 * (px - ax) as i128
    }
}

fn snap(uv: Vec2, width: usize, height: usize) -> Option<[i64; 2]> {
    let sx = uv.x as f64 * width as f64 * ONE as f64;
    let sv = uv.y as f64 * height as f64 * ONE as f64;
    if !(sx.is_finite() && sv.is_finite()) || sx.abs() > MAX_SNAPPED || sv.abs() > MAX_SNAPPED {
        return None;
    }
    // y grows downwards: (1 − v)·H, computed from the snapped v so it stays an exact integer.
    Some([sx.round() as i64, height as i64 * ONE - sv.round() as i64])
}

/// Inclusive range of texel indices `k` in `0..n` whose centre `k·ONE + HALF` lies in `[lo, hi]`.
fn texel_range(lo: i64, hi: i64, n: usize) -> Option<(usize, usize)> {
    let kmin = -((HALF - lo).div_euclid(ONE)); // ceil((lo − HALF) / ONE)
    let kmax = (hi - HALF).div_euclid(ONE);
    let kmin = kmin.max(0);
    let kmax = kmax.min(n as i64 - 1);
    (kmin <= kmax).then_some((kmin as usize, kmax as usize))
}

fn setup(face: usize, t: [u32; 3], uvs: &[Vec2], width: usize, height: usize) -> Option<Setup> {
    if t.iter().any(|&i| i as usize >= uvs.len()) {
        return None;
    }
    let q = [
        snap(uvs[t[0] as usize], width, height)?,
        snap(uvs[t[1] as usize], width, height)?,
        snap(uvs[t[2] as usize], width, height)?,
    ];
    let mut a = [[0i64; 2]; 3];
    let mut d = [[0i64; 2]; 3];
    for i in 0..3 {
        let (p, r) = (q[(i + 1) % 3], q[(i + 2) % 3]);
        a[i] = p;
        d[i] = [r[0] - p[0], r[1] - p[1]];
    }
    // Twice the signed area = edge function of edge 2 (corner 0 → 1) at corner 2.
    let area = d[2][0] as i128 * (q[2][1] - q[0][1]) as i128 - d[2][1] as i128 * (q[2][0] - q[0][0]) as i128;
    if area == 0 {
        return None;
    }
    let sign: i128 = if area > 0 { 1 } else { -1 };
    let mut bias = [0i128; 3];
    for i in 0..3 {
        // Direction of the edge as traversed with the interior on its positive side (x right, y down).
        let (dx, dy) = (sign as i64 * d[i][0], sign as i64 * d[i][1]);
        let top_left = dy < 0 || (dy == 0 && dx > 0);
        bias[i] = if top_left { 0 } else { -1 };
    }
    let xs = q.map(|p| p[0]);
    let ys = q.map(|p| p[1]);
    let (x0, x1) = texel_range(*xs.iter().min().unwrap(), *xs.iter().max().unwrap(), width)?;
    let (y0, y1) = texel_range(*ys.iter().min().unwrap(), *ys.iter().max().unwrap(), height)?;
    Some(Setup { face: face as u32, a, d, area, sign, bias, x0, x1, y0, y1 })
}

/// Rasterises a UV layout at `width × height`: per texel the triangle containing its centre and
/// the centre's barycentrics (see the module doc for the fill rule). Triangles are bucketed by the
/// rows their bounding box spans and the rows are filled in parallel.
pub fn rasterize(layout: &UvLayout, width: usize, height: usize) -> UvRaster {
    let n = width * height;
    let mut texel_face = vec![NO_FACE; n];
    let mut texel_bary = vec![[0.0f32; 3]; n];
    if n == 0 {
        return UvRaster { width, height, texel_face, texel_bary };
    }
    let tris: Vec<Setup> =
        layout.face_uvs.par_iter().enumerate().filter_map(|(f, &t)| setup(f, t, &layout.uvs, width, height)).collect();
    // Row buckets (CSR), each in increasing triangle order so the lowest index wins overlaps.
    let mut row_start = vec![0usize; height + 1];
    for t in &tris {
        for y in t.y0..=t.y1 {
            row_start[y + 1] += 1;
        }
    }
    for y in 0..height {
        row_start[y + 1] += row_start[y];
    }
    let mut fill = row_start.clone();
    let mut bucket = vec![0u32; row_start[height]];
    for (i, t) in tris.iter().enumerate() {
        for y in t.y0..=t.y1 {
            bucket[fill[y]] = i as u32;
            fill[y] += 1;
        }
    }
    texel_face.par_chunks_mut(width).zip(texel_bary.par_chunks_mut(width)).enumerate().for_each(
        |(y, (faces, barys))| {
            let py = y as i64 * ONE + HALF;
            for &ti in &bucket[row_start[y]..row_start[y + 1]] {
                let t = &tris[ti as usize];
                let inv_area = 1.0 / t.area as f64;
                for x in t.x0..=t.x1 {
                    if faces[x] != NO_FACE {
                        continue;
                    }
                    let px = x as i64 * ONE + HALF;
                    let e = [t.edge(0, px, py), t.edge(1, px, py), t.edge(2, px, py)];
                    if (0..3).all(|i| t.sign * e[i] + t.bias[i] >= 0) {
                        faces[x] = t.face;
                        barys[x] = e.map(|e| (e as f64 * inv_area) as f32);
                    }
                }
            }
        },
    );
    UvRaster { width, height, texel_face, texel_bary }
}

/// A mesh's UV mapping at a resolution: the raster plus, per position vertex, the texels and
/// weights [`from_uv`] reads.
#[derive(Clone, Debug)]
pub struct UvMapping {
    pub raster: UvRaster,
    pub faces: Vec<[u32; 3]>,
    pub num_vertices: usize,
    /// CSR: samples of vertex v are `sample_index[sample_offsets[v]..sample_offsets[v+1]]` with
    /// `sample_weight` (sum to 1; empty for vertices used by no face).
    pub sample_offsets: Vec<usize>,
    pub sample_index: Vec<u32>,
    pub sample_weight: Vec<f32>,
}

/// Search radius, in texels, for a UV point none of whose four surrounding texels is covered.
const FALLBACK_RADIUS: i64 = 3;

/// Samples (texel index, weight) that one UV point reads: bilinear over covered texels, else the
/// nearest covered texel within [`FALLBACK_RADIUS`].
fn point_samples(uv: Vec2, covered: &[bool], width: usize, height: usize) -> Option<Vec<(u32, f64)>> {
    // In the grid of texel centres: centre of texel (x, y) at integer (x, y).
    let px = uv.x as f64 * width as f64 - 0.5;
    let py = (1.0 - uv.y as f64) * height as f64 - 0.5;
    if !(px.is_finite() && py.is_finite()) || px.abs() > 1e12 || py.abs() > 1e12 {
        return None;
    }
    let (fx0, fy0) = (px.floor(), py.floor());
    let (fx, fy) = (px - fx0, py - fy0);
    let (x0, y0) = (fx0 as i64, fy0 as i64);
    let texel = |x: i64, y: i64| -> Option<usize> {
        (x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height)
            .then(|| y as usize * width + x as usize)
            .filter(|&i| covered[i])
    };
    let corners = [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)];
    let mut out: Vec<(u32, f64)> = corners
        .iter()
        .filter(|c| c.2 > 0.0)
        .filter_map(|&(dx, dy, w)| texel(x0 + dx, y0 + dy).map(|i| (i as u32, w)))
        .collect();
    let total: f64 = out.iter().map(|s| s.1).sum();
    if total > 0.0 {
        out.iter_mut().for_each(|s| s.1 /= total);
        return Some(out);
    }
    let r = FALLBACK_RADIUS;
    let mut best: Option<(f64, usize)> = None;
    for y in y0 - r..=y0 + 1 + r {
        for x in x0 - r..=x0 + 1 + r {
            if let Some(i) = texel(x, y) {
                let d2 = (x as f64 - px).powi(2) + (y as f64 - py).powi(2);
                if d2 <= (r * r) as f64 && best.is_none_or(|b| d2 < b.0) {
                    best = Some((d2, i));
                }
            }
        }
    }
    best.map(|(_, i)| vec![(i as u32, 1.0)])
}

impl UvMapping {
    /// Rasterises `layout` at `width × height` and precomputes each vertex's samples (see the
    /// module doc). `faces` are the position triangles, parallel to `layout.face_uvs`.
    ///
    /// Errors when the resolution is empty, the faces and the layout disagree in length, an index
    /// is out of range (or a corner has no UV), or some (vertex, uv) corner has no covered texel
    /// among its four neighbours nor within 3 texels (the error names the vertex).
    pub fn new(
        faces: &[[u32; 3]],
        num_vertices: usize,
        layout: &UvLayout,
        width: usize,
        height: usize,
    ) -> Result<UvMapping> {
        let err = |msg: String| GeometryError::Other(format!("uv mapping at {width}×{height}: {msg}"));
        if width == 0 || height == 0 {
            return Err(err("empty resolution".into()));
        }
        if width * height > u32::MAX as usize {
            return Err(err("too many texels for u32 indices".into()));
        }
        if faces.len() != layout.face_uvs.len() {
            return Err(err(format!("{} faces but {} uv faces", faces.len(), layout.face_uvs.len())));
        }
        for (f, (p, t)) in faces.iter().zip(&layout.face_uvs).enumerate() {
            if let Some(&v) = p.iter().find(|&&v| v as usize >= num_vertices) {
                return Err(err(format!("face {f} uses vertex {v} but the mesh has {num_vertices}")));
            }
            if let Some(&i) = t.iter().find(|&&i| i as usize >= layout.uvs.len()) {
                return Err(err(format!(
                    "face {f} has uv index {} (the layout has {} uvs)",
                    if i == u32::MAX { "none".to_string() } else { i.to_string() },
                    layout.uvs.len()
                )));
            }
        }
        let raster = rasterize(layout, width, height);
        let covered = raster.coverage();

        let mut corners: Vec<(u32, u32)> =
            faces.iter().zip(&layout.face_uvs).flat_map(|(p, t)| (0..3).map(move |k| (p[k], t[k]))).collect();
        corners.par_sort_unstable();
        corners.dedup();
        let samples: Vec<Option<Vec<(u32, f64)>>> =
            corners.par_iter().map(|&(_, t)| point_samples(layout.uvs[t as usize], &covered, width, height)).collect();
        if let Some(k) = samples.iter().position(|s| s.is_none()) {
            let (v, t) = corners[k];
            let uv = layout.uvs[t as usize];
            return Err(err(format!(
                "vertex {v} (uv index {t} at ({}, {})) has no covered texel within {FALLBACK_RADIUS} texels",
                uv.x, uv.y
            )));
        }

        let mut sample_offsets = Vec::with_capacity(num_vertices + 1);
        let mut sample_index = Vec::new();
        let mut sample_weight = Vec::new();
        sample_offsets.push(0);
        let mut k = 0;
        let mut merged: Vec<(u32, f64)> = Vec::new();
        for v in 0..num_vertices as u32 {
            let start = k;
            while k < corners.len() && corners[k].0 == v {
                k += 1;
            }
            if k > start {
                let n = (k - start) as f64;
                merged.clear();
                for s in &samples[start..k] {
                    merged.extend(s.as_ref().unwrap().iter().map(|&(i, w)| (i, w / n)));
                }
                merged.sort_unstable_by_key(|s| s.0);
                let mut j = 0;
                while j < merged.len() {
                    let i = merged[j].0;
                    let mut w = 0.0;
                    while j < merged.len() && merged[j].0 == i {
                        w += merged[j].1;
                        j += 1;
                    }
                    sample_index.push(i);
                    sample_weight.push(w as f32);
                }
            }
            sample_offsets.push(sample_index.len());
        }
        Ok(UvMapping { raster, faces: faces.to_vec(), num_vertices, sample_offsets, sample_index, sample_weight })
    }

    /// Per texel: covered by a triangle.
    pub fn coverage(&self) -> Vec<bool> {
        self.raster.coverage()
    }

    /// The vertices [`to_uv`] reads (those of the triangles holding a texel centre), sorted and
    /// distinct: a per-vertex quantity needed only in UV space (the AO map) can be computed at
    /// these alone.
    pub fn read_vertices(&self) -> Vec<u32> {
        let mut read = vec![false; self.num_vertices];
        for &f in self.raster.texel_face.iter().filter(|&&f| f != NO_FACE) {
            for v in self.faces[f as usize] {
                read[v as usize] = true;
            }
        }
        (0..self.num_vertices as u32).filter(|&v| read[v as usize]).collect()
    }
}

/// A multi-channel map in UV space, row-major, row 0 = top of the image (v = 1).
#[derive(Clone, Debug)]
pub struct UvMap {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    /// `width × height × channels`, texel-major (the channels of a texel are adjacent).
    pub data: Vec<f32>,
    /// Per texel: holds a value (covered).
    pub mask: Vec<bool>,
}

impl UvMap {
    /// A square map from planar `[C, S, S]` values (the tensor layout of the networks and datasets).
    pub fn from_planar(values: &[f32], channels: usize, size: usize, mask: Vec<bool>) -> UvMap {
        assert_eq!(values.len(), channels * size * size, "planar map of {channels} × {size}²");
        let mut data = vec![0.0; values.len()];
        for i in 0..size * size {
            for k in 0..channels {
                data[i * channels + k] = values[k * size * size + i];
            }
        }
        UvMap { width: size, height: size, channels, data, mask }
    }

    /// The values as planar `[C, H, W]`.
    pub fn to_planar(&self) -> Vec<f32> {
        let n = self.width * self.height;
        let mut out = vec![0.0; self.data.len()];
        for i in 0..n {
            for k in 0..self.channels {
                out[k * n + i] = self.data[i * self.channels + k];
            }
        }
        out
    }
}

/// Vertex attributes (num_vertices × channels, row-major) → UV map: barycentric interpolation of
/// the triangle's three vertex values at each covered texel; mask = coverage; uncovered texels 0.
///
/// Panics when `values.len() != num_vertices × channels`.
pub fn to_uv(mapping: &UvMapping, values: &[f32], channels: usize) -> UvMap {
    assert_eq!(
        values.len(),
        mapping.num_vertices * channels,
        "to_uv: {} values for {} vertices × {channels} channels",
        values.len(),
        mapping.num_vertices
    );
    let r = &mapping.raster;
    let (w, h, ch) = (r.width, r.height, channels);
    let mut data = vec![0.0f32; w * h * ch];
    if ch > 0 {
        data.par_chunks_mut(w * ch).enumerate().for_each(|(y, row)| {
            for x in 0..w {
                let i = y * w + x;
                let f = r.texel_face[i];
                if f == NO_FACE {
                    continue;
                }
                let b = r.texel_bary[i];
                let [a, bb, c] = mapping.faces[f as usize].map(|v| v as usize * ch);
                for k in 0..ch {
                    row[x * ch + k] = b[0] * values[a + k] + b[1] * values[bb + k] + b[2] * values[c + k];
                }
            }
        });
    }
    UvMap { width: w, height: h, channels: ch, data, mask: mapping.coverage() }
}

/// [`to_uv`] for 3-vectors (e.g. positions in mm): a 3-channel map.
pub fn to_uv_vec3(mapping: &UvMapping, values: &[Vec3]) -> UvMap {
    let flat: Vec<f32> = values.iter().flat_map(|v| v.to_array()).collect();
    to_uv(mapping, &flat, 3)
}

/// UV map → vertex attributes: per vertex, bilinear sampling at each of its UV coordinates over
/// covered texels only (weights renormalised), seam duplicates averaged. Uses the precomputed
/// samples, so the coverage that counts is the mapping's, not `map.mask`. Vertices used by no
/// face read 0. Returns `num_vertices × channels` values.
///
/// Panics when the map's size differs from the mapping's raster.
pub fn from_uv(mapping: &UvMapping, map: &UvMap) -> Vec<f32> {
    let r = &mapping.raster;
    assert!(
        map.width == r.width && map.height == r.height && map.data.len() == map.width * map.height * map.channels,
        "from_uv: map is {}×{}×{} with {} values, mapping is {}×{}",
        map.width,
        map.height,
        map.channels,
        map.data.len(),
        r.width,
        r.height
    );
    let ch = map.channels;
    let mut out = vec![0.0f32; mapping.num_vertices * ch];
    if ch > 0 {
        out.par_chunks_mut(ch).enumerate().for_each(|(v, o)| {
            for s in mapping.sample_offsets[v]..mapping.sample_offsets[v + 1] {
                let t = mapping.sample_index[s] as usize * ch;
                let w = mapping.sample_weight[s];
                for (k, o) in o.iter_mut().enumerate() {
                    *o += w * map.data[t + k];
                }
            }
        });
    }
    out
}

/// [`from_uv`] for a 3-channel map. Panics when `map.channels != 3`.
pub fn from_uv_vec3(mapping: &UvMapping, map: &UvMap) -> Vec<Vec3> {
    assert_eq!(map.channels, 3, "from_uv_vec3 needs a 3-channel map");
    from_uv(mapping, map).chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
}

/// Write a UV map as an 8-bit PNG for a person to look at: 1 channel → gray, 3 → RGB (other
/// counts: the first 3 when there are more, the first 1 when there are 2), each channel
/// normalised min..max over covered texels (a constant channel → mid-gray), uncovered black.
/// Non-finite values are left out of the range and written black.
pub fn write_png(map: &UvMap, path: &Path) -> Result<()> {
    let (w, h, ch) = (map.width, map.height, map.channels);
    if w == 0 || h == 0 || ch == 0 {
        return Err(GeometryError::invalid(path, format!("cannot write a {w}×{h}×{ch} map as PNG")));
    }
    if map.data.len() != w * h * ch || map.mask.len() != w * h {
        return Err(GeometryError::invalid(
            path,
            format!("map is {w}×{h}×{ch} but has {} values and {} mask entries", map.data.len(), map.mask.len()),
        ));
    }
    if w > u32::MAX as usize || h > u32::MAX as usize {
        return Err(GeometryError::invalid(path, "map too large for PNG"));
    }
    let out_ch = if ch >= 3 { 3 } else { 1 };
    let mut lo = vec![f32::INFINITY; out_ch];
    let mut hi = vec![f32::NEG_INFINITY; out_ch];
    for i in (0..w * h).filter(|&i| map.mask[i]) {
        for k in 0..out_ch {
            let x = map.data[i * ch + k];
            if x.is_finite() {
                lo[k] = lo[k].min(x);
                hi[k] = hi[k].max(x);
            }
        }
    }
    let mut pixels = vec![0u8; w * h * out_ch];
    pixels.par_chunks_mut(out_ch).enumerate().for_each(|(i, px)| {
        if !map.mask[i] {
            return;
        }
        for k in 0..out_ch {
            let x = map.data[i * ch + k];
            px[k] = if !x.is_finite() {
                0
            } else if hi[k] > lo[k] {
                (((x - lo[k]) / (hi[k] - lo[k])) * 255.0).round().clamp(0.0, 255.0) as u8
            } else {
                128
            };
        }
    });
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w as u32, h as u32);
        enc.set_color(if out_ch == 3 { png::ColorType::Rgb } else { png::ColorType::Grayscale });
        enc.set_depth(png::BitDepth::Eight);
        let png_err = |e: png::EncodingError| GeometryError::invalid(path, format!("PNG encoding: {e}"));
        let mut writer = enc.write_header().map_err(png_err)?;
        writer.write_image_data(&pixels).map_err(png_err)?;
        writer.finish().map_err(png_err)?;
    }
    write_atomic(path, &bytes)
}

//! A CPU z-buffer rasteriser for rendering synthetic multi-view captures of layered meshes (body +
//! clothing) and for visibility tests.
//!
//! Pipeline, per camera:
//! 1. every vertex goes to camera space (f64);
//! 2. triangles with a vertex in front of the near plane (`z < NEAR`, 1 mm) or beyond a guard band
//!    of 4096 px around the image are **clipped** (Sutherland–Hodgman in camera space, against the
//!    near plane and the four guard-band planes) and the clipped polygon is fanned into triangles;
//!    new vertices on an edge are computed from the edge's endpoints in a canonical order, so two
//!    faces sharing a clipped edge get bit-identical vertices and stay watertight;
//! 3. optional back-face culling on the unclipped camera-space triangle: a face is front-facing
//!    when `dot((b − a) × (c − a), centre − a) > 0` (counter-clockwise seen from the camera, the
//!    convention of [`TriMesh::icosphere`] and of outward-oriented meshes);
//! 4. coverage is decided on vertices snapped to 1/4096 px with exact integer edge functions and
//!    the top-left fill rule (x right, y down), so a pixel centre on an edge shared by two
//!    triangles is drawn by exactly one of them, and pixels are tested at their centres
//!    `(i + 0.5, j + 0.5)`;
//! 5. depth and barycentrics are perspective-correct: screen-space barycentrics `l_i` of the pixel
//!    centre (from the unsnapped projected vertices, so exact up to f64 rounding) give
//!    `1/z = Σ l_i / z_i` and `b_i = (l_i / z_i) · z`; the depth stored is the camera-space z of the
//!    surface point at the pixel centre, and `Σ b_i P_i` is that 3-D point. Barycentrics refer to
//!    the original (unclipped) face. At silhouette pixels they can fall outside [0, 1] by the
//!    snapping error (about 1e-4 / the triangle's size in pixels); on slivers so thin that this
//!    would exceed 1e-3 the snapped (always in-range) barycentrics are used instead;
//! 6. the depth test keeps the nearest fragment; ties go to the lower mesh index, then the lower
//!    face index, so the output does not depend on thread scheduling;
//! 7. triangles are binned by bands of 16 rows and the bands are filled in parallel (rayon).

use crate::camera::{Camera, NEAR};
use crate::mesh::TriMesh;
use glam::{DVec3, Vec2, Vec3};
use rayon::prelude::*;

/// Marks a pixel that no triangle covers, in [`Fragments::mesh`] and [`Fragments::face`].
pub const NO_HIT: u32 = u32::MAX;

/// Fixed-point coverage resolution: 2^12 steps per pixel.
const SUB_BITS: u32 = 12;
const ONE: i64 = 1 << SUB_BITS;
const HALF: i64 = ONE / 2;
/// Guard band (pixels) around the image: triangles reaching beyond it are clipped to it, which
/// bounds snapped coordinates and keeps the i64 edge functions exact.
const GUARD: f64 = 4096.0;
/// Largest image side the i64 edge functions support with margin.
const MAX_SIDE: u32 = 32768;
/// Rows per parallel band.
const BAND: usize = 16;
/// Float barycentrics below this make a pixel fall back to the snapped (in-range) ones.
const SLIVER: f64 = -1e-3;

/// Per pixel (row-major, `y * width + x`): depth (camera z, mm; `+inf` where empty), which mesh
/// and triangle is visible ([`NO_HIT`] where empty), and the perspective-correct barycentrics of
/// the pixel centre on that triangle (`[0, 0, 0]` where empty).
#[derive(Clone, Debug, PartialEq)]
pub struct Fragments {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f32>,
    pub mesh: Vec<u32>,
    pub face: Vec<u32>,
    pub bary: Vec<[f32; 3]>,
}

impl Fragments {
    /// An empty buffer: nothing hit.
    pub fn empty(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            depth: vec![f32::INFINITY; n],
            mesh: vec![NO_HIT; n],
            face: vec![NO_HIT; n],
            bary: vec![[0.0; 3]; n],
        }
    }

    /// Number of pixels with a hit.
    pub fn coverage(&self) -> usize {
        self.mesh.iter().filter(|&&m| m != NO_HIT).count()
    }

    /// Interpolates per-vertex attributes of mesh `mesh_index` (`values`: `num_vertices ×
    /// channels`, vertex-major) at the pixels where that mesh is visible, with the
    /// perspective-correct barycentrics, into `out` (`width × height × channels`, pixel-major).
    /// Other pixels of `out` are left untouched.
    ///
    /// Panics when the sizes disagree or `meshes` is not the list that was rendered.
    pub fn interpolate(&self, mesh_index: u32, meshes: &[&TriMesh], values: &[f32], channels: usize, out: &mut [f32]) {
        let mesh = meshes[mesh_index as usize];
        assert_eq!(
            values.len(),
            mesh.num_vertices() * channels,
            "Fragments::interpolate: {} values for {} vertices × {channels} channels",
            values.len(),
            mesh.num_vertices()
        );
        assert_eq!(
            out.len(),
            self.width * self.height * channels,
            "Fragments::interpolate: output of {} for {} × {} pixels × {channels} channels",
            out.len(),
            self.width,
            self.height
        );
        if channels == 0 || self.width == 0 {
            return;
        }
        out.par_chunks_mut(self.width * channels).enumerate().for_each(|(y, row)| {
            for x in 0..self.width {
                let i = y * self.width + x;
                if self.mesh[i] != mesh_index {
                    continue;
                }
                let f = mesh.faces[self.face[i] as usize];
                let b = self.bary[i];
                let o = &mut row[x * channels..(x + 1) * channels];
                for (c, o) in o.iter_mut().enumerate() {
                    *o = (0..3).map(|k| b[k] * values[f[k] as usize * channels + c]).sum();
                }
            }
        });
    }
}

/// The camera in f64, with the clipping planes' coefficients.
struct View {
    rows: [DVec3; 3],
    t: DVec3,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    w: f64,
    h: f64,
}

impl View {
    fn new(c: &Camera) -> Self {
        Self {
            rows: c.rotation.map(|r| Vec3::from_array(r).as_dvec3()),
            t: Vec3::from_array(c.translation).as_dvec3(),
            fx: c.fx as f64,
            fy: c.fy as f64,
            cx: c.cx as f64,
            cy: c.cy as f64,
            w: c.width as f64,
            h: c.height as f64,
        }
    }

    fn to_camera(&self, p: Vec3) -> DVec3 {
        let p = p.as_dvec3();
        DVec3::new(self.rows[0].dot(p), self.rows[1].dot(p), self.rows[2].dot(p)) + self.t
    }

    /// Signed distances (any scale) to the clipping planes, non-negative inside: near, then the
    /// guard band's left, right, top and bottom (valid for `z > 0`, which the near plane ensures).
    fn plane(&self, k: usize, q: DVec3) -> f64 {
        match k {
            0 => q.z - NEAR as f64,
            1 => self.fx * q.x + (self.cx + GUARD) * q.z,
            2 => (self.w + GUARD - self.cx) * q.z - self.fx * q.x,
            3 => self.fy * q.y + (self.cy + GUARD) * q.z,
            _ => (self.h + GUARD - self.cy) * q.z - self.fy * q.y,
        }
    }

    fn inside(&self, q: DVec3) -> bool {
        q.is_finite() && (0..5).all(|k| self.plane(k, q) >= 0.0)
    }

    /// Continuous pixel coordinates.
    fn screen(&self, q: DVec3) -> [f64; 2] {
        [self.fx * q.x / q.z + self.cx, self.fy * q.y / q.z + self.cy]
    }
}

fn snap(s: [f64; 2]) -> [i64; 2] {
    s.map(|v| (v * ONE as f64).round() as i64)
}

/// A vertex in camera space with its barycentrics on the original face.
#[derive(Clone, Copy, Debug)]
struct ClipVert {
    q: DVec3,
    beta: DVec3,
}

fn canonical_less(a: DVec3, b: DVec3) -> bool {
    a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)).is_lt()
}

/// Sutherland–Hodgman against one plane; intersections are computed from the edge's endpoints in
/// canonical order so that a shared edge gives the same point from both faces.
fn clip_against(view: &View, k: usize, poly: &[ClipVert], out: &mut Vec<ClipVert>) {
    out.clear();
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (da, db) = (view.plane(k, a.q), view.plane(k, b.q));
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let (u, v, du, dv) = if canonical_less(a.q, b.q) { (a, b, da, db) } else { (b, a, db, da) };
            let s = du / (du - dv);
            out.push(ClipVert { q: u.q + (v.q - u.q) * s, beta: u.beta + (v.beta - u.beta) * s });
        }
    }
}

/// A triangle set up for rasterisation, corners ordered so that its snapped area is positive.
#[derive(Clone, Debug)]
struct Prepared {
    /// Edge functions (edge j opposite corner j) at the centre of pixel (col0, row0), and their
    /// steps per pixel in x and y.
    e0: [i64; 3],
    sx: [i64; 3],
    sy: [i64; 3],
    /// 0 for top-left edges (a centre on them is inside), −1 otherwise.
    bias: [i64; 3],
    inv_area: f64,
    /// Float screen barycentrics: `l_j = δ_j0 + la_j (u − u0) + lb_j (v − v0)`; `exact` false when
    /// the unsnapped triangle is degenerate.
    origin: [f64; 2],
    la: [f64; 3],
    lb: [f64; 3],
    exact: bool,
    inv_z: [f64; 3],
    /// Barycentrics of each corner on the original face.
    beta: [[f32; 3]; 3],
    mesh: u32,
    face: u32,
    col0: u32,
    col1: u32,
    row0: u32,
    row1: u32,
}

/// Inclusive range of pixel indices in `0..n` whose centre lies in `[lo, hi]` (fixed point).
fn pixel_range(lo: i64, hi: i64, n: usize) -> Option<(u32, u32)> {
    let kmin = (-((HALF - lo).div_euclid(ONE))).max(0); // ceil((lo − HALF) / ONE)
    let kmax = (hi - HALF).div_euclid(ONE).min(n as i64 - 1);
    (kmin <= kmax).then_some((kmin as u32, kmax as u32))
}

struct Target {
    width: usize,
    height: usize,
    cull: bool,
}

#[allow(clippy::too_many_arguments)]
fn emit(
    tg: &Target,
    mut s: [[f64; 2]; 3],
    mut p: [[i64; 2]; 3],
    mut inv_z: [f64; 3],
    mut beta: [[f32; 3]; 3],
    mesh: u32,
    face: u32,
    out: &mut Vec<Prepared>,
) {
    let area2 =
        |p: &[[i64; 2]; 3]| (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
    let mut area = area2(&p);
    if area == 0 {
        return;
    }
    if area < 0 {
        s.swap(1, 2);
        p.swap(1, 2);
        inv_z.swap(1, 2);
        beta.swap(1, 2);
        area = -area;
    }
    let xs = p.map(|v| v[0]);
    let ys = p.map(|v| v[1]);
    let Some((col0, col1)) = pixel_range(*xs.iter().min().unwrap(), *xs.iter().max().unwrap(), tg.width) else {
        return;
    };
    let Some((row0, row1)) = pixel_range(*ys.iter().min().unwrap(), *ys.iter().max().unwrap(), tg.height) else {
        return;
    };
    let (px0, py0) = (col0 as i64 * ONE + HALF, row0 as i64 * ONE + HALF);
    let mut e0 = [0i64; 3];
    let mut sx = [0i64; 3];
    let mut sy = [0i64; 3];
    let mut bias = [0i64; 3];
    for j in 0..3 {
        let (a, b) = (p[(j + 1) % 3], p[(j + 2) % 3]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        e0[j] = dx * (py0 - a[1]) - dy * (px0 - a[0]);
        sx[j] = -dy * ONE;
        sy[j] = dx * ONE;
        bias[j] = if dy < 0 || (dy == 0 && dx > 0) { 0 } else { -1 };
    }
    // Float barycentric gradients from the unsnapped corners.
    let d = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[1][1] - s[0][1]) * (s[2][0] - s[0][0]);
    let mut la = [0.0; 3];
    let mut lb = [0.0; 3];
    let exact = d != 0.0 && d.is_finite();
    if exact {
        for j in 0..3 {
            let (a, b) = (s[(j + 1) % 3], s[(j + 2) % 3]);
            la[j] = -(b[1] - a[1]) / d;
            lb[j] = (b[0] - a[0]) / d;
        }
    }
    out.push(Prepared {
        e0,
        sx,
        sy,
        bias,
        inv_area: 1.0 / area as f64,
        origin: s[0],
        la,
        lb,
        exact,
        inv_z,
        beta,
        mesh,
        face,
        col0,
        col1,
        row0,
        row1,
    });
}

/// A vertex transformed once per camera.
#[derive(Clone, Copy)]
struct Vert {
    q: DVec3,
    inside: bool,
    s: [f64; 2],
    p: [i64; 2],
}

const IDENTITY: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn prepare_face(view: &View, tg: &Target, verts: &[Vert], f: [u32; 3], mesh: u32, face: u32, out: &mut Vec<Prepared>) {
    let [a, b, c] = f.map(|i| verts[i as usize]);
    if tg.cull {
        let n = (b.q - a.q).cross(c.q - a.q);
        if n.dot(-a.q).partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return;
        }
    }
    if a.inside && b.inside && c.inside {
        let inv_z = [1.0 / a.q.z, 1.0 / b.q.z, 1.0 / c.q.z];
        emit(tg, [a.s, b.s, c.s], [a.p, b.p, c.p], inv_z, IDENTITY, mesh, face, out);
        return;
    }
    if !(a.q.is_finite() && b.q.is_finite() && c.q.is_finite()) {
        return;
    }
    // All three outside one plane: nothing to draw.
    if (0..5).any(|k| [a, b, c].iter().all(|v| view.plane(k, v.q) < 0.0)) {
        return;
    }
    let mut poly = vec![
        ClipVert { q: a.q, beta: DVec3::X },
        ClipVert { q: b.q, beta: DVec3::Y },
        ClipVert { q: c.q, beta: DVec3::Z },
    ];
    let mut next = Vec::with_capacity(8);
    for k in 0..5 {
        if poly.iter().all(|v| view.plane(k, v.q) >= 0.0) {
            continue;
        }
        clip_against(view, k, &poly, &mut next);
        std::mem::swap(&mut poly, &mut next);
        if poly.len() < 3 {
            return;
        }
    }
    let s: Vec<[f64; 2]> = poly.iter().map(|v| view.screen(v.q)).collect();
    for i in 1..poly.len() - 1 {
        let idx = [0, i, i + 1];
        emit(
            tg,
            idx.map(|k| s[k]),
            idx.map(|k| snap(s[k])),
            idx.map(|k| 1.0 / poly[k].q.z),
            idx.map(|k| poly[k].beta.as_vec3().to_array()),
            mesh,
            face,
            out,
        );
    }
}

/// Fills the pixels of one band (rows `y0 .. y0 + rows`) with triangle `t`.
#[allow(clippy::too_many_arguments)]
fn raster_band(
    t: &Prepared,
    y0: usize,
    rows: usize,
    width: usize,
    depth: &mut [f32],
    mesh: &mut [u32],
    face: &mut [u32],
    bary: &mut [[f32; 3]],
) {
    let r0 = (t.row0 as usize).max(y0);
    let r1 = (t.row1 as usize).min(y0 + rows - 1);
    for y in r0..=r1 {
        let dy = (y - t.row0 as usize) as i64;
        let mut e = [0, 1, 2].map(|j| t.e0[j] + t.sy[j] * dy);
        let v = y as f64 + 0.5;
        let row = (y - y0) * width;
        for x in t.col0 as usize..=t.col1 as usize {
            if (e[0] + t.bias[0]) | (e[1] + t.bias[1]) | (e[2] + t.bias[2]) >= 0 {
                let mut l = [0.0f64; 3];
                let mut ok = t.exact;
                if ok {
                    let (du, dv) = (x as f64 + 0.5 - t.origin[0], v - t.origin[1]);
                    l = [1.0 + t.la[0] * du + t.lb[0] * dv, t.la[1] * du + t.lb[1] * dv, t.la[2] * du + t.lb[2] * dv];
                    ok = l.iter().all(|&l| l >= SLIVER);
                }
                if !ok {
                    l = e.map(|e| e as f64 * t.inv_area);
                }
                let w = [l[0] * t.inv_z[0], l[1] * t.inv_z[1], l[2] * t.inv_z[2]];
                let sum = w[0] + w[1] + w[2];
                let z = (1.0 / sum) as f32;
                let i = row + x;
                let cur = depth[i];
                if z < cur || (z == cur && (t.mesh, t.face) < (mesh[i], face[i])) {
                    depth[i] = z;
                    mesh[i] = t.mesh;
                    face[i] = t.face;
                    let b = w.map(|w| w / sum);
                    bary[i] = [0, 1, 2].map(|k| {
                        (b[0] * t.beta[0][k] as f64 + b[1] * t.beta[1][k] as f64 + b[2] * t.beta[2][k] as f64) as f32
                    });
                }
            }
            for (e, s) in e.iter_mut().zip(t.sx) {
                *e += s;
            }
        }
    }
}

/// Renders several meshes (world coordinates, mm) seen by one camera into per-pixel depth,
/// mesh, face and barycentrics; see the module documentation for clipping (triangles crossing the
/// near plane are clipped, not skipped), the fill rule, perspective correction and tie-breaking.
/// Both facings are drawn unless `cull_back_faces`.
///
/// Panics when the camera is invalid (see [`Camera::validate`]), an image side exceeds 32768
/// pixels, or a face indexes past its mesh's vertices.
pub fn rasterize(camera: &Camera, meshes: &[&TriMesh], cull_back_faces: bool) -> Fragments {
    if let Err(e) = camera.validate() {
        panic!("rasterize: {e}");
    }
    assert!(
        camera.width <= MAX_SIDE && camera.height <= MAX_SIDE,
        "rasterize: image {} × {} exceeds {MAX_SIDE} pixels a side",
        camera.width,
        camera.height
    );
    let (width, height) = (camera.width as usize, camera.height as usize);
    let mut frags = Fragments::empty(width, height);
    let view = View::new(camera);
    let tg = Target { width, height, cull: cull_back_faces };
    let mut tris: Vec<Prepared> = Vec::new();
    for (mi, mesh) in meshes.iter().enumerate() {
        let verts: Vec<Vert> = mesh
            .positions
            .par_iter()
            .map(|&p| {
                let q = view.to_camera(p);
                let inside = view.inside(q);
                let s = if inside { view.screen(q) } else { [0.0; 2] };
                Vert { q, inside, s, p: snap(s) }
            })
            .collect();
        let chunks: Vec<Vec<Prepared>> = mesh
            .faces
            .par_chunks(2048)
            .enumerate()
            .map(|(ci, chunk)| {
                let mut out = Vec::with_capacity(chunk.len());
                for (k, &f) in chunk.iter().enumerate() {
                    let fi = (ci * 2048 + k) as u32;
                    prepare_face(&view, &tg, &verts, f, mi as u32, fi, &mut out);
                }
                out
            })
            .collect();
        for c in chunks {
            tris.extend(c);
        }
    }
    // Bin by bands, each bin in increasing (mesh, face) order.
    let nbands = height.div_ceil(BAND);
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); nbands];
    for (i, t) in tris.iter().enumerate() {
        for bin in &mut bins[t.row0 as usize / BAND..=t.row1 as usize / BAND] {
            bin.push(i as u32);
        }
    }
    let chunk = BAND * width;
    let Fragments { depth, mesh, face, bary, .. } = &mut frags;
    depth
        .par_chunks_mut(chunk)
        .zip(mesh.par_chunks_mut(chunk))
        .zip(face.par_chunks_mut(chunk))
        .zip(bary.par_chunks_mut(chunk))
        .enumerate()
        .for_each(|(b, (((d, m), f), br))| {
            let rows = d.len() / width;
            for &ti in &bins[b] {
                raster_band(&tris[ti as usize], b * BAND, rows, width, d, m, f, br);
            }
        });
    frags
}

/// Per-vertex visibility of a mesh in a camera, against a depth buffer rendered from that camera.
///
/// Vertex `v` with normal `n` is visible when
/// - it projects inside the image (depth > [`NEAR`]),
/// - it faces the camera: `dot(n, centre − v) > 0`, and
/// - it is not behind the depth buffer by more than `tolerance` mm: `z_v ≤ d + tolerance`, where
///   `d` is the buffer's depth **bilinearly interpolated** (in `1/z`, which is affine in screen
///   space on a plane) between the four pixel centres around the vertex's projection (clamped at
///   the image border). When any of those four pixels is empty the vertex lies on the silhouette
///   of everything rendered and nothing can be in front of it: it counts as visible.
///
/// Interpolating `1/z` is exact on planar surfaces and, on a convex surface, never puts the
/// surface in front of its own vertices (the front surface's `1/z` is concave in screen space), so
/// a small tolerance suffices even at grazing angles. Vertices nearer than the buffer (not part of
/// what was rendered) count as visible. Returns one flag per vertex.
pub fn vertex_visibility(
    camera: &Camera,
    frags: &Fragments,
    positions: &[Vec3],
    normals: &[Vec3],
    tolerance: f32,
) -> Vec<bool> {
    assert_eq!(positions.len(), normals.len(), "vertex_visibility: positions and normals differ in length");
    assert!(
        frags.width == camera.width as usize && frags.height == camera.height as usize,
        "vertex_visibility: fragments of {} × {} for a {} × {} camera",
        frags.width,
        frags.height,
        camera.width,
        camera.height
    );
    let c = camera.centre();
    positions
        .par_iter()
        .zip(normals)
        .map(|(&p, &n)| {
            if n.dot(c - p).partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                return false;
            }
            let Some((px, z)) = camera.project(p) else { return false };
            if !camera.in_image(px) {
                return false;
            }
            match sample_depth(frags, px) {
                Some(d) => z <= d + tolerance,
                None => true,
            }
        })
        .collect()
}

/// Depth at a pixel position, bilinear in `1/z` over the four surrounding pixel centres; `None`
/// when any of them is empty.
fn sample_depth(frags: &Fragments, px: Vec2) -> Option<f32> {
    let (w, h) = (frags.width as i64, frags.height as i64);
    let (u, v) = (px.x as f64 - 0.5, px.y as f64 - 0.5);
    let (x0, y0) = (u.floor(), v.floor());
    let (tx, ty) = (u - x0, v - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let cx = |x: i64| x.clamp(0, w - 1) as usize;
    let cy = |y: i64| y.clamp(0, h - 1) as usize;
    let mut inv = 0.0f64;
    for (dx, dy, wgt) in
        [(0, 0, (1.0 - tx) * (1.0 - ty)), (1, 0, tx * (1.0 - ty)), (0, 1, (1.0 - tx) * ty), (1, 1, tx * ty)]
    {
        let d = frags.depth[cy(y0 + dy) * frags.width + cx(x0 + dx)];
        if !d.is_finite() {
            return None;
        }
        inv += wgt / d as f64;
    }
    Some((1.0 / inv) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn screen_camera(w: u32, h: u32) -> Camera {
        // Looking down −z from z = 1000 with f = 1000: world (x, y) at z = 0 ↦ pixel (x + w/2, h/2 − y).
        let mut c = Camera::look_at("t", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, w, h, 90.0);
        c.fx = 1000.0;
        c.fy = 1000.0;
        c
    }

    /// World point at z = 0 that projects to pixel position (u, v) under `screen_camera`.
    fn at(c: &Camera, u: f32, v: f32) -> Vec3 {
        Vec3::new(u - c.cx, c.cy - v, 0.0)
    }

    #[test]
    fn pixel_range_rounds_towards_the_covered_centres() {
        assert_eq!(pixel_range(HALF, HALF, 4), Some((0, 0)));
        assert_eq!(pixel_range(HALF + 1, ONE + HALF - 1, 4), None);
        assert_eq!(pixel_range(-10 * ONE, 2 * ONE + HALF, 4), Some((0, 2)));
        assert_eq!(pixel_range(-10 * ONE, -ONE, 4), None);
    }

    #[test]
    fn split_square_through_pixel_centres_covers_each_centre_once() {
        // A 4 × 4 px square whose corners and diagonal run through pixel centres.
        let c = screen_camera(8, 8);
        let p = [at(&c, 1.5, 1.5), at(&c, 5.5, 1.5), at(&c, 5.5, 5.5), at(&c, 1.5, 5.5)];
        for faces in [vec![[0, 1, 2], [0, 2, 3]], vec![[1, 3, 0], [1, 2, 3]]] {
            let m = TriMesh::new(p.to_vec(), faces.clone());
            let all = rasterize(&c, &[&m], false);
            let single: usize =
                faces.iter().map(|&f| rasterize(&c, &[&TriMesh::new(p.to_vec(), vec![f])], false).coverage()).sum();
            // Top-left rule: left column and top row of centres in, right and bottom out.
            assert_eq!(all.coverage(), 16, "{faces:?}");
            assert_eq!(single, 16, "{faces:?}");
            for y in 0..8 {
                for x in 0..8 {
                    let hit = all.mesh[y * 8 + x] != NO_HIT;
                    assert_eq!(hit, (1..5).contains(&x) && (1..5).contains(&y), "({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn clipped_vertices_keep_their_barycentrics() {
        let c = Camera::look_at("c", Vec3::ZERO, Vec3::new(0.0, 0.0, -1.0), Vec3::Y, 16, 16, 90.0);
        let view = View::new(&c);
        let p = [Vec3::new(-50.0, -10.0, -100.0), Vec3::new(50.0, -10.0, -100.0), Vec3::new(0.0, -10.0, 300.0)];
        let poly: Vec<ClipVert> = p
            .iter()
            .zip([DVec3::X, DVec3::Y, DVec3::Z])
            .map(|(&p, beta)| ClipVert { q: view.to_camera(p), beta })
            .collect();
        let mut out = Vec::new();
        clip_against(&view, 0, &poly, &mut out);
        assert_eq!(out.len(), 4);
        for v in &out {
            let q = poly[0].q * v.beta.x + poly[1].q * v.beta.y + poly[2].q * v.beta.z;
            assert!((q - v.q).length() < 1e-9);
            assert!(v.q.z >= NEAR as f64 - 1e-9);
        }
    }

    #[test]
    fn culling_drops_faces_turned_away() {
        let c = screen_camera(16, 16);
        let ccw = TriMesh::new(vec![at(&c, 2.0, 2.0), at(&c, 2.0, 12.0), at(&c, 12.0, 2.0)], vec![[0, 1, 2]]);
        // Seen from +z with y up, (2,2) → (2,12) → (12,2) in pixels is counter-clockwise in world.
        let front = rasterize(&c, &[&ccw], true).coverage();
        let flipped = TriMesh::new(ccw.positions.clone(), vec![[0, 2, 1]]);
        assert!(front > 0);
        assert_eq!(rasterize(&c, &[&flipped], true).coverage(), 0);
        assert_eq!(rasterize(&c, &[&flipped], false).coverage(), front);
    }
}

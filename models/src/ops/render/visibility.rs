//! The renderer's non-differentiable half, on the host: which triangle each pixel sees (the
//! geometry crate's z-buffer rasteriser, one layer at a time), and which neighbouring pixel pairs
//! straddle a silhouette edge, with the edge each pair crosses.
//!
//! A pair `(p, q)` of horizontally or vertically adjacent pixels is an antialiasing pair when
//! they show different triangles (or one shows none): `p` is the nearer of the two (an empty
//! pixel is infinitely far), `f` its triangle. The edge of `f` that the segment from `p`'s centre
//! to `q`'s leaves `f` through is the one with the smallest crossing parameter `t ∈ [0, 1]`
//! (edge functions are linear along the segment); only edges more vertical than horizontal count
//! for horizontal pairs and the others for vertical pairs, so that each stretch of an edge is
//! filtered once, across its major axis (a near-horizontal edge crossing a horizontal pair would
//! make `t` hypersensitive to the edge's height). It is a **silhouette edge** when no triangle
//! shares it (a boundary) or the triangle across it faces the other way on screen (nvdiffrast's
//! rule); other pairs (a surface continuing across the edge) are left alone.

use super::mesh::{NO_NEIGHBOUR, RenderMesh};
use geometry::Vec3;
use geometry::camera::{Camera, NEAR};
use geometry::mesh::TriMesh;
use geometry::raster::{NO_HIT, rasterize};

/// Visible fragments and antialiasing pairs of one layer over a batch of `(camera, vertices)`
/// samples. Pixel indices are global: `b · H · W + y · W + x`; vertex indices `b · V + v`.
#[derive(Clone, Debug, Default)]
pub struct Visibility {
    /// Samples `B` (one camera each).
    pub batch: usize,
    /// Image width `W`, pixels.
    pub width: usize,
    /// Image height `H`, pixels.
    pub height: usize,
    /// Per fragment: its sample, global pixel, triangle, and pixel centre `(x + 0.5, y + 0.5)`.
    pub sample: Vec<i64>,
    /// Per fragment: its global pixel `b · H · W + y · W + x`.
    pub pixel: Vec<i64>,
    /// Per fragment: the triangle it shows.
    pub face: Vec<u32>,
    /// Per fragment: its pixel centre `(x + 0.5, y + 0.5)`.
    pub centre: Vec<[f32; 2]>,
    /// The antialiasing pairs.
    pub pairs: EdgePairs,
}

/// Antialiasing pairs (see the module doc). The pixel `dst` takes the share
/// `sign · (t − ½)` of `src`'s values, where `t` is where the edge `(edge_a, edge_b)` crosses the
/// segment from `centre_p` (the front pixel) to `centre_q`: `dst = q`, `sign = +1` when the edge
/// lies nearer `q` (`t > ½`), else `dst = p`, `sign = −1`.
#[derive(Clone, Debug, Default)]
pub struct EdgePairs {
    /// Per pair: the global pixel whose values are shared.
    pub src: Vec<i64>,
    /// Per pair: the global pixel that takes the share.
    pub dst: Vec<i64>,
    /// Per pair: the crossed edge's first vertex, global `b · V + v`.
    pub edge_a: Vec<i64>,
    /// Per pair: the crossed edge's second vertex, global `b · V + v`.
    pub edge_b: Vec<i64>,
    /// Per pair: the front pixel's centre.
    pub centre_p: Vec<[f32; 2]>,
    /// Per pair: the other pixel's centre.
    pub centre_q: Vec<[f32; 2]>,
    /// Per pair: +1 when `dst = q`, −1 when `dst = p`.
    pub sign: Vec<f32>,
}

impl EdgePairs {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.src.len()
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.src.is_empty()
    }
}

fn cross(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

fn centre(i: usize, w: usize) -> [f64; 2] {
    [(i % w) as f64 + 0.5, (i / w) as f64 + 0.5]
}

/// Rasterises `mesh` with each sample's vertices (`vertices[b]`, world mm) in `cameras[b]`
/// (all of one image size) and collects fragments and, when `antialias`, the edge pairs.
/// Triangles with a vertex at or nearer than the near plane are not drawn (their screen-space
/// barycentrics are undefined; a camera inside the subject is not a use of this renderer).
pub fn visibility(mesh: &RenderMesh, cameras: &[Camera], vertices: &[Vec<Vec3>], antialias: bool) -> Visibility {
    assert_eq!(cameras.len(), vertices.len(), "visibility: {} cameras for {} samples", cameras.len(), vertices.len());
    assert!(!cameras.is_empty(), "visibility: no samples");
    let (w, h) = (cameras[0].width as usize, cameras[0].height as usize);
    assert!(
        cameras.iter().all(|c| c.width as usize == w && c.height as usize == h),
        "visibility: the cameras' image sizes differ"
    );
    let nv = mesh.num_vertices;
    let mut out = Visibility { batch: cameras.len(), width: w, height: h, ..Visibility::default() };
    for (b, (cam, verts)) in cameras.iter().zip(vertices).enumerate() {
        assert_eq!(verts.len(), nv, "visibility: sample {b} has {} vertices, the mesh {nv}", verts.len());
        // Screen positions (f64) and whether each vertex is in front of the near plane.
        let screen: Vec<Option<[f64; 2]>> = verts
            .iter()
            .map(|&p| {
                let q = cam.world_to_camera(p).as_dvec3();
                (q.z > NEAR as f64)
                    .then(|| [cam.fx as f64 * q.x / q.z + cam.cx as f64, cam.fy as f64 * q.y / q.z + cam.cy as f64])
            })
            .collect();
        let corners = |f: u32| -> Option<[[f64; 2]; 3]> {
            let f = mesh.faces[f as usize];
            Some([screen[f[0] as usize]?, screen[f[1] as usize]?, screen[f[2] as usize]?])
        };
        let drawable: Vec<bool> = (0..mesh.faces.len() as u32).map(|f| corners(f).is_some()).collect();
        let tri = TriMesh::new(verts.clone(), mesh.faces.clone());
        let frags = rasterize(cam, &[&tri], false);
        let face_at = |i: usize| {
            let f = frags.face[i];
            if f != NO_HIT && drawable[f as usize] { f } else { NO_HIT }
        };
        let base = b * w * h;
        for i in 0..w * h {
            let f = face_at(i);
            if f != NO_HIT {
                out.sample.push(b as i64);
                out.pixel.push((base + i) as i64);
                out.face.push(f);
                let c = centre(i, w);
                out.centre.push([c[0] as f32, c[1] as f32]);
            }
        }
        if !antialias {
            continue;
        }
        let depth = |i: usize| if face_at(i) == NO_HIT { f32::INFINITY } else { frags.depth[i] };
        let orientation = |f: u32| corners(f).map(|s| cross(s[0], s[1], s[2]).signum());
        for i in 0..w * h {
            let (x, y) = (i % w, i / w);
            for j in [(x + 1 < w).then_some(i + 1), (y + 1 < h).then_some(i + w)].into_iter().flatten() {
                let (fi, fj) = (face_at(i), face_at(j));
                if fi == fj {
                    continue;
                }
                let (p, q) = if depth(i) <= depth(j) { (i, j) } else { (j, i) };
                let f = face_at(p);
                let s = corners(f).expect("drawable face");
                let sign = cross(s[0], s[1], s[2]).signum();
                if sign == 0.0 {
                    continue;
                }
                let (cp, cq) = (centre(p, w), centre(q, w));
                let horizontal_pair = j == i + 1;
                let mut best: Option<(f64, usize)> = None;
                for k in 0..3 {
                    let (a, bb) = (s[(k + 1) % 3], s[(k + 2) % 3]);
                    // Only the pair direction across the edge's major axis (nvdiffrast's rule).
                    let steep = (bb[1] - a[1]).abs() >= (bb[0] - a[0]).abs();
                    if steep != horizontal_pair {
                        continue;
                    }
                    let (ep, eq) = (sign * cross(a, bb, cp), sign * cross(a, bb, cq));
                    if eq < 0.0 && ep > eq {
                        let t = ep / (ep - eq);
                        if best.is_none_or(|(bt, _)| t < bt) {
                            best = Some((t, k));
                        }
                    }
                }
                let Some((t, k)) = best else { continue };
                let g = mesh.neighbours[f as usize][k];
                if g != NO_NEIGHBOUR && orientation(g) == Some(sign) {
                    continue; // the surface continues across the edge
                }
                let fv = mesh.faces[f as usize];
                let (src, dst, sg) = if t > 0.5 { (p, q, 1.0) } else { (q, p, -1.0) };
                let e = &mut out.pairs;
                e.src.push((base + src) as i64);
                e.dst.push((base + dst) as i64);
                e.edge_a.push((b * nv + fv[(k + 1) % 3] as usize) as i64);
                e.edge_b.push((b * nv + fv[(k + 2) % 3] as usize) as i64);
                e.centre_p.push([cp[0] as f32, cp[1] as f32]);
                e.centre_q.push([cq[0] as f32, cq[1] as f32]);
                e.sign.push(sg);
            }
        }
    }
    out
}

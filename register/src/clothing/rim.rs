//! The garment's rim on the single-layer surface (the project's; not in the seed).
//!
//! A loose garment's hem, cuffs and collar stand off the body, and the single-layer tracked
//! surface cannot fold under them: past the rim it ramps down to the body over the smoothing
//! length. Cameras see garment pixels where those ramp vertices project (the garment hangs in
//! front of them), and the MRF's smoothness carries the clothing label a ring further, onto the
//! body below the rim, so the clothing region's boundary — which the boundary-aware ICP pulls the
//! template's boundary onto — lies on the body under the rim, not at the rim: with a 30 mm-loose
//! garment the registered rim was 26 mm from the garment and the ring inside it 17 mm
//! (BENCHMARKS.md).
//!
//! [`surface_evidence`] asks the views about each vertex with the scan: in each view that sees a
//! vertex (z-buffer of the tracked mesh, facing the camera by at least `rim_min_view_cos`), the
//! scan is splatted into a depth map (every point a disc of radius `rim_splat_mm`, the nearest
//! depth kept) and the vertex is *on* the observed surface where its depth is within
//! `rim_tolerance_mm` of the scan's at its pixel — then the pixel's part label says whether it is
//! garment — and *off* it otherwise: behind the garment seen in front of it, or floating in front
//! of the body seen behind it from below. [`trim_rims`] then peels every frame's region from its
//! boundary inward, up to `rim_rings` rings, a boundary loop's whole ring at a time where, over
//! the sequence, most of that ring's vertices are seen on the garment by fewer views than off the
//! observed surface or on another part. The trimmed region is the
//! clothing registration's (template and targets); the inner layer keeps the segmentation's
//! labels, so the body under the rim stays free to lie inside the garment.

use super::ClothingConfig;
use crate::segmentation::{LabelView, SegmentationConfig};
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::raster::{rasterize, vertex_visibility};
use geometry::rig::SkinWeights;
use glam::Vec3;
use rayon::prelude::*;

/// Per vertex of a tracked surface: the views that see it on the observed (scanned) surface
/// where the part label is the garment's, on it where the label is another part's, and off it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SurfaceEvidence {
    pub garment: Vec<u32>,
    pub other: Vec<u32>,
    pub off: Vec<u32>,
}

impl SurfaceEvidence {
    fn zero(n: usize) -> Self {
        Self { garment: vec![0; n], other: vec![0; n], off: vec![0; n] }
    }

    /// Whether fewer views see vertex `v` on the garment than off the surface or on another part.
    pub fn not_garment(&self, v: usize) -> bool {
        self.garment[v] < self.off[v] + self.other[v]
    }
}

/// The scan's depth in `camera`: every point splatted as a disc of `radius_mm` (at least half a
/// pixel), the nearest depth kept per pixel; `f32::INFINITY` where no point falls.
pub fn scan_depth_map(camera: &Camera, scan: &[Vec3], radius_mm: f32) -> Vec<f32> {
    let (w, h) = (camera.width as i64, camera.height as i64);
    let mut depth = vec![f32::INFINITY; (w * h) as usize];
    for &p in scan {
        let Some((px, z)) = camera.project(p) else { continue };
        let r = (camera.fx.abs().max(camera.fy.abs()) * radius_mm / z).max(0.5);
        let (x0, x1) = ((px.x - r).floor() as i64, (px.x + r).ceil() as i64);
        let (y0, y1) = ((px.y - r).floor() as i64, (px.y + r).ceil() as i64);
        for y in y0.max(0)..y1.min(h) {
            for x in x0.max(0)..x1.min(w) {
                let (dx, dy) = (x as f32 + 0.5 - px.x, y as f32 + 0.5 - px.y);
                if dx * dx + dy * dy <= r * r {
                    let d = &mut depth[(y * w + x) as usize];
                    *d = d.min(z);
                }
            }
        }
    }
    depth
}

/// The counts of the module doc for every vertex of `mesh` over `views`, against the scan points
/// `scan` (mm); the garment's and the background's labels are the segmentation's (`labels`),
/// and background pixels count for neither. Views in parallel.
///
/// Panics when a label image's size does not match its camera.
pub fn surface_evidence(
    mesh: &TriMesh,
    views: &[LabelView],
    scan: &[Vec3],
    labels: &SegmentationConfig,
    cfg: &ClothingConfig,
) -> SurfaceEvidence {
    let n = mesh.num_vertices();
    let normals = mesh.vertex_normals();
    if scan.is_empty() {
        return SurfaceEvidence::zero(n);
    }
    views
        .par_iter()
        .map(|view| {
            view.assert_sized("surface_evidence");
            let cam = view.camera;
            let frags = rasterize(cam, &[mesh], false);
            // The mesh's own z-buffer decides which vertices this camera sees (as the vote does).
            let visible = vertex_visibility(cam, &frags, &mesh.positions, &normals, cfg.rim_tolerance_mm);
            let depth = scan_depth_map(cam, scan, cfg.rim_splat_mm);
            let (w, centre) = (cam.width as usize, cam.centre());
            let mut e = SurfaceEvidence::zero(n);
            for v in (0..n).filter(|&v| visible[v]) {
                let p = mesh.positions[v];
                if normals[v].dot((centre - p).normalize_or_zero()) < cfg.rim_min_view_cos {
                    continue;
                }
                let Some((px, z)) = cam.project(p) else { continue };
                if !cam.in_image(px) {
                    continue;
                }
                let pixel = px.y as usize * w + px.x as usize;
                let s = depth[pixel];
                if !s.is_finite() {
                    continue;
                }
                let label = view.labels[pixel];
                if (z - s).abs() > cfg.rim_tolerance_mm {
                    e.off[v] += 1;
                } else if label == labels.outer_label {
                    e.garment[v] += 1;
                } else if label != labels.background_label {
                    e.other[v] += 1;
                }
            }
            e
        })
        .reduce(
            || SurfaceEvidence::zero(n),
            |mut a, b| {
                a.garment.iter_mut().zip(b.garment).for_each(|(x, y)| *x += y);
                a.other.iter_mut().zip(b.other).for_each(|(x, y)| *x += y);
                a.off.iter_mut().zip(b.off).for_each(|(x, y)| *x += y);
                a
            },
        )
}

/// Every frame's clothing region (`regions`, per vertex of the topology `faces`) peeled at its
/// boundary loops by a number of rings decided once for the sequence per loop (see the module
/// doc): a loop — a connected run of region vertices with a neighbour outside the region (a hem,
/// a cuff, the collar) — is known across frames by its *key*, the joint carrying most of its
/// vertices' skinning weight (`weights`); the vertices of every frame's region are given their
/// ring (0 on the boundary) and the key of the loop their ring grew from, and a key's rings are
/// peeled, from ring 0 inward and up to `rings` of them, while over all frames (`evidence`, per
/// frame) more than half of the ring's vertices are seen on the garment by fewer views than off
/// the observed surface or on another part ([`SurfaceEvidence::not_garment`]; a vertex no view
/// sees counts as garment). One decision per loop for the sequence keeps the boundary as smooth
/// as the segmentation's and the same ring from frame to frame: decided vertex by vertex the
/// boundary zig-zagged, decided per frame a loop's ring came and went, and the boundary-aware
/// ICP, which pulls the template's boundary onto the frame's, slid the whole garment along the
/// body with it (its correspondence error up by a fifth to a half, BENCHMARKS.md).
pub fn trim_rims(
    faces: &[[u32; 3]],
    weights: &SkinWeights,
    regions: &[Vec<bool>],
    evidence: &[SurfaceEvidence],
    rings: usize,
) -> Vec<Vec<bool>> {
    let depths = rim_depths(faces, weights, regions, evidence, rings);
    peel_rims(faces, weights, regions, &depths, rings)
}

/// Per boundary loop's key (the joint carrying most of its skinning weight), the rings
/// [`trim_rims`] peels from it: the decision it makes once for a sequence, which a part of a
/// capture registered with another part's templates takes from that part (`rims.json`).
pub type RimDepths = std::collections::BTreeMap<usize, usize>;

/// [`trim_rims`]'s decision over the sequence's frames: per loop key, how many of its rings,
/// from ring 0 inward, more than half of whose vertices are not seen on the garment.
pub fn rim_depths(
    faces: &[[u32; 3]],
    weights: &SkinWeights,
    regions: &[Vec<bool>],
    evidence: &[SurfaceEvidence],
    rings: usize,
) -> RimDepths {
    assert_eq!(
        regions.len(),
        evidence.len(),
        "trim_rims: {} regions for {} frames of evidence",
        regions.len(),
        evidence.len()
    );
    let n = weights.num_vertices();
    for (r, e) in regions.iter().zip(evidence) {
        assert!(
            r.len() == n && [&e.garment, &e.other, &e.off].iter().all(|c| c.len() == n),
            "trim_rims: a region of {} vertices or evidence of {} for {n}",
            r.len(),
            e.garment.len()
        );
    }
    if rings == 0 {
        return RimDepths::new();
    }
    // Pooled over the frames: per key and ring, (vertices, those not seen on the garment).
    let mut pooled: std::collections::HashMap<usize, Vec<(usize, usize)>> = std::collections::HashMap::new();
    for (rr, e) in region_rings(faces, weights, regions, rings).iter().zip(evidence) {
        for (v, r) in rr.iter().enumerate() {
            if let Some((ring, key)) = *r {
                let c = &mut pooled.entry(key).or_insert_with(|| vec![(0, 0); rings])[ring];
                c.0 += 1;
                c.1 += e.not_garment(v) as usize;
            }
        }
    }
    pooled.iter().map(|(&key, c)| (key, c.iter().take_while(|(all, off)| 2 * off > *all).count())).collect()
}

/// Every frame's region peeled at each boundary loop by the rings `depths` gives its key (none
/// for a key it does not name), up to `rings`.
pub fn peel_rims(
    faces: &[[u32; 3]],
    weights: &SkinWeights,
    regions: &[Vec<bool>],
    depths: &RimDepths,
    rings: usize,
) -> Vec<Vec<bool>> {
    if rings == 0 {
        return regions.to_vec();
    }
    let depth = |key: usize| depths.get(&key).copied().unwrap_or(0);
    regions
        .iter()
        .zip(region_rings(faces, weights, regions, rings))
        .map(|(region, rr)| {
            (0..region.len()).map(|v| region[v] && rr[v].is_none_or(|(ring, key)| ring >= depth(key))).collect()
        })
        .collect()
}

/// Per frame and vertex of its region: (ring, loop key) within `rings` of the boundary.
fn region_rings(
    faces: &[[u32; 3]],
    weights: &SkinWeights,
    regions: &[Vec<bool>],
    rings: usize,
) -> Vec<Vec<Option<(usize, usize)>>> {
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); weights.num_vertices()];
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            neighbours[a as usize].push(b);
            neighbours[b as usize].push(a);
        }
    }
    regions.iter().map(|region| loop_rings(&neighbours, weights, region, rings)).collect()
}

/// Per vertex of `region`: its ring (0: a neighbour outside the region) and the key of its
/// boundary loop, for rings below `rings`; `None` deeper in and outside the region.
fn loop_rings(
    neighbours: &[Vec<u32>],
    weights: &SkinWeights,
    region: &[bool],
    rings: usize,
) -> Vec<Option<(usize, usize)>> {
    let n = region.len();
    let mut out: Vec<Option<(usize, usize)>> = vec![None; n];
    let boundary: Vec<bool> = (0..n).map(|v| region[v] && neighbours[v].iter().any(|&u| !region[u as usize])).collect();
    // Ring 0: each connected run of boundary vertices, keyed by its dominant joint.
    let mut front = Vec::new();
    for s in 0..n {
        if !boundary[s] || out[s].is_some() {
            continue;
        }
        let mut run = vec![s];
        out[s] = Some((0, usize::MAX));
        let mut k = 0;
        while k < run.len() {
            let v = run[k];
            k += 1;
            for &u in &neighbours[v] {
                let u = u as usize;
                if boundary[u] && out[u].is_none() {
                    out[u] = Some((0, usize::MAX));
                    run.push(u);
                }
            }
        }
        let mut total: std::collections::HashMap<usize, f32> = std::collections::HashMap::new();
        for &v in &run {
            for (j, w) in weights.of(v) {
                *total.entry(j).or_default() += w;
            }
        }
        let key = total.into_iter().max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0))).map_or(0, |(j, _)| j);
        run.iter().for_each(|&v| out[v] = Some((0, key)));
        front.extend(run);
    }
    // Deeper rings, each vertex taking the key of the first ring vertex that reaches it.
    for ring in 1..rings {
        let mut next = Vec::new();
        for &v in &front {
            let key = out[v].expect("on the front").1;
            for &u in &neighbours[v] {
                let u = u as usize;
                if region[u] && out[u].is_none() {
                    out[u] = Some((ring, key));
                    next.push(u);
                }
            }
        }
        front = next;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tube of `k` rings of `m` vertices (vertex `r·m + a`), two triangles per quad.
    fn tube(k: u32, m: u32) -> Vec<[u32; 3]> {
        let v = |r: u32, a: u32| r * m + a % m;
        (0..k - 1)
            .flat_map(|r| {
                (0..m).flat_map(move |a| {
                    [[v(r, a), v(r, a + 1), v(r + 1, a)], [v(r, a + 1), v(r + 1, a + 1), v(r + 1, a)]]
                })
            })
            .collect()
    }

    #[test]
    fn a_boundary_loop_loses_the_same_rings_in_every_frame_where_most_of_them_are_not_seen_on_the_garment() {
        let (k, m) = (8u32, 4u32);
        let faces = tube(k, m);
        let n = (k * m) as usize;
        let ring = |v: usize| v / m as usize;
        // Rings 0..4 skinned to joint 0, rings 4..8 to joint 1: the two loops' keys.
        let weights = SkinWeights {
            offsets: (0..=n).collect(),
            joints: (0..n).map(|v| (ring(v) >= 4) as u16).collect(),
            weights: vec![1.0; n],
        };
        // Three frames of one region, rings 2..6: boundary loops at ring 2 (key 0) and ring 5 (key 1).
        let region: Vec<bool> = (0..n).map(|v| (2..6).contains(&ring(v))).collect();
        let regions = vec![region.clone(); 3];
        fn not_garment(ev: &mut SurfaceEvidence, v: usize, other: bool) {
            ev.garment[v] = 1;
            if other { ev.other[v] = 3 } else { ev.off[v] = 3 }
        }
        let seen = SurfaceEvidence { garment: vec![5; n], other: vec![0; n], off: vec![0; n] };
        let mut frames = vec![seen.clone(); 3];
        for (f, ev) in frames.iter_mut().enumerate() {
            // Ring 5: three of four not seen on the garment in frames 0 and 1, one in frame 2
            // (7 of 12 over the sequence); ring 4: one of four; ring 2 (the other loop): two of
            // four, a tie; ring 3 (behind it): all four.
            let top: &[usize] = if f < 2 { &[20, 21, 22] } else { &[21] };
            top.iter().for_each(|&v| not_garment(ev, v, v == 22));
            not_garment(ev, 17, false);
            [8, 9].iter().for_each(|&v| not_garment(ev, v, true));
            (12..16).for_each(|v| not_garment(ev, v, false));
        }
        let only = |lo: usize, hi: usize| (0..n).map(|v| (lo..hi).contains(&ring(v))).collect::<Vec<_>>();
        // Ring 5 goes in every frame, frame 2 included; ring 4 and the tied loop stay.
        assert_eq!(trim_rims(&faces, &weights, &regions, &frames, 4), vec![only(2, 5); 3]);
        assert_eq!(trim_rims(&faces, &weights, &regions, &frames, 0), regions);
        // Ring 4 mostly off as well: with two rings both go, with one only ring 5.
        frames.iter_mut().for_each(|ev| [16, 18].iter().for_each(|&v| not_garment(ev, v, false)));
        assert_eq!(trim_rims(&faces, &weights, &regions, &frames, 2), vec![only(2, 4); 3]);
        assert_eq!(trim_rims(&faces, &weights, &regions, &frames, 1), vec![only(2, 5); 3]);
        // A vertex no view sees counts as garment: ring 5 unseen in frames 0 and 1 leaves 1 of 12.
        for ev in &mut frames[..2] {
            (20..24).for_each(|v| (ev.garment[v], ev.other[v], ev.off[v]) = (0, 0, 0));
        }
        assert_eq!(trim_rims(&faces, &weights, &regions, &frames, 4), regions);
    }

    #[test]
    fn a_vertex_behind_or_in_front_of_the_scanned_surface_is_off_it_and_on_it_the_label_decides() {
        // A square 200 mm plate 1000 mm in front of the camera, seen face-on.
        let cam = Camera::look_at("c", Vec3::new(0.0, 0.0, -1000.0), Vec3::ZERO, Vec3::Y, 64, 64, 20.0);
        let mut mesh = TriMesh::new(
            vec![
                Vec3::new(-100.0, -100.0, 0.0),
                Vec3::new(100.0, -100.0, 0.0),
                Vec3::new(100.0, 100.0, 0.0),
                Vec3::new(-100.0, 100.0, 0.0),
                Vec3::new(0.0, 0.0, 0.0),
            ],
            vec![[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]],
        );
        if mesh.vertex_normals()[4].z > 0.0 {
            mesh.faces.iter_mut().for_each(|f| f.swap(1, 2));
        }
        // Labels: garment (1) in the image's left half, another part (2) in its right half.
        let labels: Vec<u8> = (0..64 * 64).map(|i| if i % 64 < 32 { 1 } else { 2 }).collect();
        let views = [LabelView { camera: &cam, labels: &labels }];
        let seg = SegmentationConfig { outer_label: 1, background_label: 0, ..SegmentationConfig::default() };
        // The scan: an 8 mm grid over the plate, `dz` nearer the camera than the plate where
        // |x|, |y| < 40 (around the centre vertex), on the plate elsewhere.
        let scan = |dz: f32| -> Vec<Vec3> {
            (-13..=13)
                .flat_map(|i| (-13..=13).map(move |j| (i as f32 * 8.0, j as f32 * 8.0)))
                .map(|(x, y)| Vec3::new(x, y, if x.abs() < 40.0 && y.abs() < 40.0 { -dz } else { 0.0 }))
                .collect()
        };
        let cfg = ClothingConfig::default();
        let counts = |ev: &SurfaceEvidence, v: usize| (ev.garment[v], ev.other[v], ev.off[v]);
        // 30 mm of garment in front of the centre: off. The corners lie on the scan, on the
        // garment's half of the image or the other part's (the image's right is the world's −x).
        let ev = surface_evidence(&mesh, &views, &scan(30.0), &seg, &cfg);
        assert_eq!(counts(&ev, 4), (0, 0, 1));
        let side = |v: usize| match cam.project(mesh.positions[v]) {
            Some((px, _)) if px.x < 32.0 => (1, 0, 0),
            _ => (0, 1, 0),
        };
        for v in 0..4 {
            assert_eq!(counts(&ev, v), side(v), "corner {v} at {}", mesh.positions[v]);
        }
        // The scan 30 mm behind the centre: it floats in front of it — off as well.
        assert_eq!(counts(&surface_evidence(&mesh, &views, &scan(-30.0), &seg, &cfg), 4), (0, 0, 1));
        // Within the tolerance: on, and its pixel (the image centre, the right half) is the other part's.
        assert_eq!(counts(&surface_evidence(&mesh, &views, &scan(4.0), &seg, &cfg), 4), (0, 1, 0));
    }
}

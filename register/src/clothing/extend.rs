//! The registered garment's rim extended to where the views still see the garment (the
//! project's; not in the seed).
//!
//! The clothing region ends where the single-layer surface leaves the garment (the segmentation,
//! then the rim trim of `rim.rs`), and the boundary-aware ICP pulls the template's boundary onto
//! that end: the part of a loose garment that hangs free of the body — the last 10–25 mm of the
//! hem, the cuffs and the collar on the demo's subject — is not in the registered layer, and
//! where it stands against the background every view that sees it renders background where the
//! photo shows the garment (BENCHMARKS.md, "registration").
//!
//! [`extend_rims`] walks each boundary vertex of a frame's registered layer outward, in its
//! tangent plane and across its loop, in steps of `extend_step_mm` up to `extend_max_mm`, and asks
//! the views about each probe point as the rim trim asks about a vertex: a view counts where the
//! boundary vertex faces it (cosine between its normal and the direction to the camera at least
//! `rim_min_view_cos`); there the probe is *on* the observed surface where its depth is within
//! `rim_tolerance_mm` of the scan's at its pixel (the scan splatted as in [`scan_depth_map`]) —
//! on the garment or on another part by the pixel's label —, *off* it where it floats in front
//! of the scan or no scan point falls on its pixel, and hidden (no vote) where it lies behind
//! the scan. A boundary vertex *reaches* the last step of the run of probes, from the first,
//! that more views see on the garment than off the surface or on another part. The reaches are
//! median-filtered along each loop (`extend_median_window` vertices); each boundary vertex moves
//! by its reach, every vertex `extend_rings` or more edges from the boundary stays where the ICP
//! put it, and the rings between move by the graph-harmonic blend of the two.

use super::ClothingConfig;
use super::rim::scan_depth_map;
use crate::segmentation::{LabelView, SegmentationConfig};
use geometry::mesh::{TriMesh, edge_distance};
use glam::Vec3;
use rayon::prelude::*;

/// What [`extend_rims`] did to one frame's layer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RimExtension {
    /// The layer's positions after the extension (template topology, mm).
    pub positions: Vec<Vec3>,
    /// Per boundary vertex (the template's loops in order): how far it moved outward (mm).
    pub reach_mm: Vec<f32>,
}

impl RimExtension {
    /// Mean reach over the boundary vertices (mm; 0 without any).
    pub fn mean_reach_mm(&self) -> f32 {
        if self.reach_mm.is_empty() { 0.0 } else { self.reach_mm.iter().sum::<f32>() / self.reach_mm.len() as f32 }
    }
}

/// The extension of the module doc of one frame's registered layer `positions` (triangles
/// `faces`, boundary loops `loops`: the template's) against that frame's part-label `views` and
/// scan points `scan` (mm). With `extend_max_mm` 0, or without a scan, the positions come back
/// as they are.
///
/// Panics when a face indexes past `positions` or a label image does not match its camera.
pub fn extend_rims(
    positions: &[Vec3],
    faces: &[[u32; 3]],
    loops: &[Vec<u32>],
    views: &[LabelView],
    scan: &[Vec3],
    labels: &SegmentationConfig,
    cfg: &ClothingConfig,
) -> RimExtension {
    let n = positions.len();
    let boundary: Vec<u32> = loops.iter().flatten().copied().collect();
    let unchanged = RimExtension { positions: positions.to_vec(), reach_mm: vec![0.0; boundary.len()] };
    let steps = if cfg.extend_step_mm > 0.0 { (cfg.extend_max_mm / cfg.extend_step_mm).floor() as usize } else { 0 };
    if steps == 0 || scan.is_empty() || boundary.is_empty() {
        return unchanged;
    }
    let mesh = TriMesh::new(positions.to_vec(), faces.to_vec());
    let normals = mesh.vertex_normals();
    let neighbours = mesh.neighbours();
    let rings = edge_distance(&neighbours, &boundary);
    let depths: Vec<Vec<f32>> = views
        .par_iter()
        .map(|view| {
            view.assert_sized("extend_rims");
            scan_depth_map(view.camera, scan, cfg.rim_splat_mm)
        })
        .collect();

    // Per loop, per vertex: the outward direction and the raw reach.
    let mut reach: Vec<f32> = Vec::with_capacity(boundary.len());
    let mut outward: Vec<Vec3> = Vec::with_capacity(boundary.len());
    for lp in loops {
        let m = lp.len();
        let dirs: Vec<Option<Vec3>> = (0..m)
            .map(|k| {
                let (prev, b, next) = (lp[(k + m - 1) % m] as usize, lp[k] as usize, lp[(k + 1) % m] as usize);
                outward_direction(&mesh.positions, &normals[b], &neighbours[b], &rings, [prev, b, next])
            })
            .collect();
        let raw: Vec<f32> = (0..m)
            .into_par_iter()
            .map(|k| {
                let b = lp[k] as usize;
                let votes = |q: Vec3| probe_votes(q, positions[b], normals[b], views, &depths, labels, cfg);
                let Some(d) = dirs[k] else { return 0.0 };
                let mut last = 0;
                for s in 1..=steps {
                    let (garment, against) = votes(positions[b] + d * (s as f32 * cfg.extend_step_mm));
                    if garment <= against {
                        break;
                    }
                    last = s;
                }
                last as f32 * cfg.extend_step_mm
            })
            .collect();
        reach.extend(median_along_loop(&raw, cfg.extend_median_window));
        outward.extend(dirs.iter().map(|d| d.unwrap_or(Vec3::ZERO)));
    }
    if reach.iter().all(|&r| r == 0.0) {
        return RimExtension { reach_mm: reach, ..unchanged };
    }
    // Ring 0 moved by its reach, rings ≥ extend_rings fixed, the rings between blended.
    let mut moved = vec![Vec3::ZERO; n];
    for (&b, (&r, &d)) in boundary.iter().zip(reach.iter().zip(&outward)) {
        moved[b as usize] = d * r;
    }
    harmonic_blend(&neighbours, &rings, cfg.extend_rings, &mut moved);
    RimExtension { positions: positions.iter().zip(&moved).map(|(p, d)| *p + *d).collect(), reach_mm: reach }
}

/// `moved` (per vertex; given on ring 0, zero from ring `fixed` on) filled in on the rings
/// between by the graph-harmonic interpolation — each such vertex's move the mean of its
/// neighbours' (Gauss–Seidel until no move changes by 0.001 mm): a convex combination of the
/// boundary's moves, so never larger than the largest (a cotangent-weighted field overshoots on
/// the thin, irregular band of triangles a rim is).
fn harmonic_blend(neighbours: &[Vec<u32>], rings: &[usize], fixed: usize, moved: &mut [Vec3]) {
    let free: Vec<usize> = (0..moved.len()).filter(|&v| rings[v] > 0 && rings[v] < fixed).collect();
    for _ in 0..1000 {
        let mut change = 0.0f32;
        for &v in &free {
            let nb = &neighbours[v];
            let mean = nb.iter().map(|&u| moved[u as usize]).sum::<Vec3>() / nb.len() as f32;
            change = change.max((mean - moved[v]).length());
            moved[v] = mean;
        }
        if change < 1e-3 {
            break;
        }
    }
}

/// Unit direction at boundary vertex `b` (of `[prev, b, next]` along its loop) in its tangent
/// plane, across the loop, away from the layer's interior (its neighbours off the boundary);
/// `None` where the loop or the normal is degenerate.
fn outward_direction(
    positions: &[Vec3],
    normal: &Vec3,
    neighbours: &[u32],
    rings: &[usize],
    [prev, b, next]: [usize; 3],
) -> Option<Vec3> {
    let across = (positions[next] - positions[prev]).cross(*normal).normalize_or_zero();
    let inner: Vec<Vec3> =
        neighbours.iter().filter(|&&u| rings[u as usize] > 0).map(|&u| positions[u as usize]).collect();
    let towards_inside = if inner.is_empty() {
        neighbours.iter().map(|&u| positions[u as usize]).sum::<Vec3>() / neighbours.len().max(1) as f32 - positions[b]
    } else {
        inner.iter().sum::<Vec3>() / inner.len() as f32 - positions[b]
    };
    if across == Vec3::ZERO || towards_inside.length_squared() == 0.0 {
        return None;
    }
    Some(if across.dot(towards_inside) > 0.0 { -across } else { across })
}

/// The views' votes on probe point `q` past boundary vertex `p` (normal `normal`): (on the
/// garment, off the observed surface or on another part), as the module doc counts them.
fn probe_votes(
    q: Vec3,
    p: Vec3,
    normal: Vec3,
    views: &[LabelView],
    depths: &[Vec<f32>],
    labels: &SegmentationConfig,
    cfg: &ClothingConfig,
) -> (u32, u32) {
    let (mut garment, mut against) = (0, 0);
    for (view, depth) in views.iter().zip(depths) {
        let cam = view.camera;
        if normal.dot((cam.centre() - p).normalize_or_zero()) < cfg.rim_min_view_cos {
            continue;
        }
        let Some((px, z)) = cam.project(q) else { continue };
        if !cam.in_image(px) {
            continue;
        }
        let pixel = px.y as usize * cam.width as usize + px.x as usize;
        let s = depth[pixel];
        if !s.is_finite() || z < s - cfg.rim_tolerance_mm {
            against += 1;
        } else if z <= s + cfg.rim_tolerance_mm {
            let label = view.labels[pixel];
            if label == labels.outer_label {
                garment += 1;
            } else if label != labels.background_label {
                against += 1;
            }
        }
    }
    (garment, against)
}

/// `values` (one closed loop's) median-filtered over `window` consecutive entries (odd; 1 or
/// less: unchanged).
fn median_along_loop(values: &[f32], window: usize) -> Vec<f32> {
    let m = values.len();
    let half = window / 2;
    if half == 0 || m == 0 {
        return values.to_vec();
    }
    (0..m)
        .map(|k| {
            let mut w: Vec<f32> = (0..=2 * half)
                .map(|j| values[(k as isize + j as isize - half as isize).rem_euclid(m as isize) as usize])
                .collect();
            w.sort_by(f32::total_cmp);
            w[half]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::camera::Camera;

    const RADIUS: f32 = 60.0;

    /// A sleeve along +x: rings of 24 vertices at x = 0, 20, …, `20·(k − 1)` on a cylinder of
    /// radius 60 mm, faces oriented outward.
    fn sleeve(k: u32) -> TriMesh {
        crate::clothing::tube::tube(RADIUS, 0.0, 20.0, k, 24)
    }

    /// Points every 3 mm on the cylinder of `radius` about the x axis over `x0..x1`, with `label`.
    fn cylinder_points(radius: f32, x0: f32, x1: f32, label: u8) -> Vec<(Vec3, u8)> {
        let around = (std::f32::consts::TAU * radius / 3.0).ceil() as usize;
        let along = ((x1 - x0) / 3.0).ceil() as usize;
        (0..=along)
            .flat_map(|i| {
                (0..around).map(move |a| {
                    let t = a as f32 / around as f32 * std::f32::consts::TAU;
                    (Vec3::new(x0 + (x1 - x0) * i as f32 / along as f32, radius * t.cos(), radius * t.sin()), label)
                })
            })
            .collect()
    }

    /// The part labels a camera sees of labelled points: each a 4 mm disc, the nearest kept
    /// (background 0 where none falls).
    fn label_image(cam: &Camera, points: &[(Vec3, u8)]) -> Vec<u8> {
        let (w, h) = (cam.width as i64, cam.height as i64);
        let mut depth = vec![f32::INFINITY; (w * h) as usize];
        let mut labels = vec![0u8; (w * h) as usize];
        for &(p, label) in points {
            let Some((px, z)) = cam.project(p) else { continue };
            let r = (cam.fx * 4.0 / z).max(0.5);
            for y in ((px.y - r).floor() as i64).max(0)..((px.y + r).ceil() as i64).min(h) {
                for x in ((px.x - r).floor() as i64).max(0)..((px.x + r).ceil() as i64).min(w) {
                    let (dx, dy) = (x as f32 + 0.5 - px.x, y as f32 + 0.5 - px.y);
                    let k = (y * w + x) as usize;
                    if dx * dx + dy * dy <= r * r && z < depth[k] {
                        (depth[k], labels[k]) = (z, label);
                    }
                }
            }
        }
        labels
    }

    #[test]
    fn a_sleeve_registered_short_of_its_cuff_reaches_the_cuff_and_keeps_its_middle() {
        // The registered sleeve ends at x = 240; the garment at 280, over an arm of radius 35 mm
        // that the scan sees past both ends of the sleeve.
        let mesh = sleeve(13);
        let loops = mesh.boundary_loops();
        assert_eq!(loops.len(), 2);
        let mut points = cylinder_points(RADIUS, 0.0, 280.0, 1);
        points.extend(cylinder_points(35.0, -150.0, 0.0, 2));
        points.extend(cylinder_points(35.0, 280.0, 450.0, 2));
        let scan: Vec<Vec3> = points.iter().map(|p| p.0).collect();
        // Eight cameras around the x axis, 1.2 m away (4.7 mm per pixel).
        let cameras: Vec<Camera> = (0..8)
            .map(|c| {
                let t = c as f32 / 8.0 * std::f32::consts::TAU;
                let eye = Vec3::new(140.0, 1200.0 * t.cos(), 1200.0 * t.sin());
                Camera::look_at(format!("c{c}"), eye, Vec3::new(140.0, 0.0, 0.0), Vec3::X, 128, 128, 28.0)
            })
            .collect();
        let images: Vec<Vec<u8>> = cameras.iter().map(|c| label_image(c, &points)).collect();
        let views: Vec<LabelView> =
            cameras.iter().zip(&images).map(|(camera, labels)| LabelView { camera, labels }).collect();
        let seg = SegmentationConfig { outer_label: 1, background_label: 0, ..SegmentationConfig::default() };
        let cfg = ClothingConfig { extend_max_mm: 80.0, ..ClothingConfig::default() };

        let ext = extend_rims(&mesh.positions, &mesh.faces, &loops, &views, &scan, &seg, &cfg);
        let mut offset = 0;
        for lp in &loops {
            let reach = &ext.reach_mm[offset..offset + lp.len()];
            offset += lp.len();
            let at_cuff = mesh.positions[lp[0] as usize].x > 100.0;
            let (lo, hi) = if at_cuff { (36.0, 48.0) } else { (0.0, 6.0) };
            for (&v, &r) in lp.iter().zip(reach) {
                assert!((lo..=hi).contains(&r), "boundary vertex {v} (cuff: {at_cuff}) reaches {r} mm");
                let (before, after) = (mesh.positions[v as usize], ext.positions[v as usize]);
                // Moved along the sleeve, on its cylinder.
                assert!((after.x - before.x - if at_cuff { r } else { -r }).abs() < 0.5, "{before} → {after}");
                assert!((Vec3::new(0.0, after.y, after.z).length() - RADIUS).abs() < 1.0, "{after}");
            }
        }
        // Rings 3 to 9 (x = 60 … 180) stay; the rings between move part of the way, in order.
        for (v, (before, after)) in mesh.positions.iter().zip(&ext.positions).enumerate() {
            let ring = v / 24;
            if (3..=9).contains(&ring) {
                assert_eq!(before, after, "vertex {v} of ring {ring}");
            }
        }
        // No vertex moves farther than the farthest-reaching boundary vertex.
        let farthest = ext.reach_mm.iter().copied().fold(0.0f32, f32::max);
        for (before, after) in mesh.positions.iter().zip(&ext.positions) {
            assert!((*after - *before).length() <= farthest + 1e-3, "{before} → {after}, reach ≤ {farthest}");
        }
        let mean_x = |ring: usize| ext.positions[ring * 24..ring * 24 + 24].iter().map(|p| p.x).sum::<f32>() / 24.0;
        assert!(mean_x(9) < mean_x(10) && mean_x(10) < mean_x(11) && mean_x(11) < mean_x(12));
        assert!(mean_x(12) > 276.0 && mean_x(12) < 288.0, "cuff at x = {}", mean_x(12));
        assert!(ext.mean_reach_mm() > 18.0 && ext.mean_reach_mm() < 24.0, "{}", ext.mean_reach_mm());

        // Off, or without a scan: as it was.
        let off = ClothingConfig { extend_max_mm: 0.0, ..cfg.clone() };
        for (c, s) in [(&off, &scan[..]), (&cfg, &[][..])] {
            let e = extend_rims(&mesh.positions, &mesh.faces, &loops, &views, s, &seg, c);
            assert_eq!(e.positions, mesh.positions);
            assert_eq!(e.mean_reach_mm(), 0.0);
        }
    }

    #[test]
    fn the_median_along_a_loop_drops_a_lone_reach_and_wraps_around() {
        assert_eq!(median_along_loop(&[0.0, 0.0, 20.0, 0.0, 0.0, 0.0], 5), vec![0.0; 6]);
        assert_eq!(median_along_loop(&[8.0, 8.0, 0.0, 0.0, 0.0, 8.0], 3), vec![8.0, 8.0, 0.0, 0.0, 0.0, 8.0]);
        assert_eq!(median_along_loop(&[8.0, 0.0, 0.0, 0.0, 8.0, 8.0], 5), vec![8.0, 0.0, 0.0, 0.0, 8.0, 8.0]);
        assert_eq!(median_along_loop(&[1.0, 5.0], 1), vec![1.0, 5.0]);
    }
}

//! The registered garment's outline fitted to the views' silhouettes (the project's; not in the
//! seed).
//!
//! The clothing layer is fitted to the tracked single-layer surface, which follows the scan; where
//! the views see the garment against the background the scan is thinnest (stereo drops grazing
//! surfaces), and a layer a few millimetres inside the garment there leaves a band of the
//! photo's garment pixels uncovered along the outline — most of what the avatar's images miss
//! (BENCHMARKS.md, "registration"). The part labels see that outline directly.
//!
//! [`fit_silhouettes`] compares, per view, the layer's drawn outline with the label image's:
//! - **Which vertices**: those the view sees (not behind what is drawn by more than
//!   `rim_tolerance_mm`) at a grazing angle (|cos| between the normal and the direction to the
//!   camera at most `silhouette_max_cos`), off the layer's boundary (where a walk can leave the
//!   drawn layer past its end: the extension's part).
//! - **The walk**: along the normal's projection, from `silhouette_search_px` pixels inside to as
//!   far outside, in the label image (garment, another part, background) and in the drawing (the
//!   layer, the rest of the subject — the tracked surface off the clothing region —, nothing)
//!   alike. Where both leave the garment for the background, each crossing is read from the
//!   walk's length on the garment — counted, so that a detector's labels flipped on either side
//!   of the outline cancel (the first background sample ends the walk early at every flip inside:
//!   −1.9 mm on the true garment's own outline).
//! - **The residual**: the difference of the two crossings (the pixel grid is the same in both,
//!   so its quantisation cancels on average) over how many pixels a millimetre along the normal
//!   moves the vertex (mm), where the drawn crossing lies within a pixel of the vertex (it is on
//!   the drawn outline). Each vertex takes the mean of its views' residuals, each clamped to
//!   `silhouette_max_mm` — a mean, not a median: one view's residual is a whole number of pixels
//!   or nearly, and only the mean over views and neighbours, whose pixel phases differ, resolves
//!   the sub-pixel offsets that matter.
//! - **The move**: the measured vertices' residuals averaged with their measured neighbours'
//!   `silhouette_smoothing` times, the other vertices filled in by the harmonic interpolation
//!   with a decay (`s = Σ s_neighbours / (degree + μ)`, `μ = silhouette_decay`: the moves fade
//!   within a few rings of what the outlines measured); every vertex moves by `s` along its
//!   normal. `silhouette_passes` rounds of drawing and moving.
//!
//! Off by default (`silhouette_passes = 0`): it brings the images what the layer loses in
//! millimetres, and at coarse pixels it is mostly noise (BENCHMARKS.md, "registration").

use super::ClothingConfig;
use crate::segmentation::{LabelView, SegmentationConfig};
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::raster::{Fragments, NO_HIT, rasterize, vertex_visibility};
use glam::{Vec2, Vec3};
use rayon::prelude::*;

/// Samples per pixel along the walk across the outline.
const WALK_STEPS_PER_PX: f32 = 4.0;
/// Background this long (pixels) along the walk ends it: past the outline.
const BACKGROUND_RUN_PX: f32 = 1.5;

/// What [`fit_silhouettes`] did to one frame's layer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SilhouetteFit {
    /// The layer's positions after the fit (template topology, mm).
    pub positions: Vec<Vec3>,
    /// Mean residual (mm, signed: positive where the layer lies inside the outlines) of the
    /// vertices with one, first pass (before any move).
    pub first_residual_mm: f32,
    /// Vertices with a residual, last pass.
    pub fitted_vertices: usize,
}

/// What a pixel shows, in a label image or in the drawing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Class {
    Garment,
    Other,
    Background,
}

/// The fit of the module doc of one frame's registered layer `positions` (triangles `faces`,
/// boundary loops `loops`: the template's) against that frame's part-label `views`, the rest of the subject `others` (drawn, never
/// moved; mm). With `silhouette_passes` 0 the positions come back as they are.
///
/// Panics when a face indexes past `positions` or a label image does not match its camera.
pub fn fit_silhouettes(
    positions: &[Vec3],
    faces: &[[u32; 3]],
    loops: &[Vec<u32>],
    others: &TriMesh,
    views: &[LabelView],
    labels: &SegmentationConfig,
    cfg: &ClothingConfig,
) -> SilhouetteFit {
    let mut fit = SilhouetteFit { positions: positions.to_vec(), ..Default::default() };
    if cfg.silhouette_passes == 0 || views.is_empty() || faces.is_empty() {
        return fit;
    }
    views.iter().for_each(|v| v.assert_sized("fit_silhouettes"));
    let mut on_boundary = vec![false; positions.len()];
    for &v in loops.iter().flatten() {
        on_boundary[v as usize] = true;
    }
    for pass in 0..cfg.silhouette_passes {
        let mesh = TriMesh::new(fit.positions.clone(), faces.to_vec());
        let normals = mesh.vertex_normals();
        // Per view: each vertex's residual (mm) and the view's pixel there (mm), where it has one.
        let per_view: Vec<Vec<Option<(f32, f32)>>> = views
            .par_iter()
            .map(|view| {
                let frags = rasterize(view.camera, &[&mesh, others], false);
                let visible = vertex_visibility(view.camera, &frags, &mesh.positions, &normals, cfg.rim_tolerance_mm);
                (0..mesh.positions.len())
                    .map(|v| {
                        if !visible[v] || on_boundary[v] {
                            return None;
                        }
                        view_residual(view, &frags, mesh.positions[v], normals[v], labels, cfg)
                    })
                    .collect()
            })
            .collect();
        let n = mesh.positions.len();
        let mut residual = vec![0.0f32; n];
        let mut variance = vec![0.0f32; n];
        let mut has = vec![false; n];
        for v in 0..n {
            let measured: Vec<(f32, f32)> = per_view
                .iter()
                .filter_map(|view| view[v])
                .map(|(r, px)| (r.clamp(-cfg.silhouette_max_mm, cfg.silhouette_max_mm), px))
                .collect();
            if measured.is_empty() {
                continue;
            }
            let k = measured.len() as f32;
            let mean = measured.iter().map(|x| x.0).sum::<f32>() / k;
            // The mean's variance: the views' spread, at least the quantisation's (each crossing
            // uniform over a pixel: a difference of two has px²/6).
            let spread = if measured.len() > 1 {
                measured.iter().map(|x| (x.0 - mean).powi(2)).sum::<f32>() / (k - 1.0)
            } else {
                0.0
            };
            let quantisation = measured.iter().map(|x| x.1 * x.1 / 6.0).sum::<f32>() / k;
            (residual[v], variance[v], has[v]) = (mean, spread.max(quantisation) / k, true);
        }
        let fitted = has.iter().filter(|&&h| h).count();
        fit.fitted_vertices = fitted;
        if pass == 0 && fitted > 0 {
            fit.first_residual_mm = (0..n).filter(|&v| has[v]).map(|v| residual[v]).sum::<f32>() / fitted as f32;
        }
        if fitted == 0 {
            break;
        }
        let moves = smooth_field(
            &mesh.neighbours(),
            &residual,
            &variance,
            &has,
            cfg.silhouette_smoothing,
            cfg.silhouette_min_z,
            cfg.silhouette_decay,
        );
        for ((p, n), s) in fit.positions.iter_mut().zip(&normals).zip(&moves) {
            *p += *n * *s;
        }
    }
    fit
}

/// One view's residual (mm, along the vertex's normal) for the vertex at `p` (normal `n`) and
/// the length of a pixel there (mm along the normal), or `None` where the view does not see it
/// at a grazing angle on both outlines (module doc).
fn view_residual(
    view: &LabelView,
    frags: &Fragments,
    p: Vec3,
    n: Vec3,
    labels: &SegmentationConfig,
    cfg: &ClothingConfig,
) -> Option<(f32, f32)> {
    let cam = view.camera;
    let to_camera = (cam.centre() - p).normalize_or_zero();
    let cos = n.dot(to_camera);
    if cos.abs() > cfg.silhouette_max_cos {
        return None;
    }
    let across = (n - to_camera * cos).normalize_or_zero();
    let (at, _) = cam.project(p)?;
    let (past, _) = cam.project(p + across)?;
    let rate = (past - at).length(); // pixels per millimetre along `across`
    if rate < 1e-4 {
        return None;
    }
    let dir = (past - at) / rate;
    let photo = |q: Vec2| pixel(cam, q).map(|i| photo_class(view.labels[i], labels));
    let drawn = |q: Vec2| pixel(cam, q).map(|i| drawn_class(frags.mesh[i]));
    let drawn_edge = crossing(&drawn, at, dir, cfg.silhouette_search_px)?;
    if !(-1.0..=1.0).contains(&drawn_edge) {
        return None;
    }
    let photo_edge = crossing(&photo, at, dir, cfg.silhouette_search_px)?;
    // The normal's projection can shrink the move's image length by `1/rate`; along the normal
    // itself the vertex moves `residual / (rate · |across · n|)` — `across · n = sin` of the
    // grazing angle, near 1.
    let px_mm = 1.0 / (rate * across.dot(n).max(0.5));
    Some(((photo_edge - drawn_edge) * px_mm, px_mm))
}

/// Where (pixels from `at` along `dir`) the walk from `search` pixels inside to `search` outside
/// leaves the garment for the background, read as the walk's garment length: the start plus the
/// garment samples met before the background has lasted `BACKGROUND_RUN_PX` (or the walk meets
/// another part after the garment, or ends). Counting, not the first non-garment sample, so that
/// labels flipped on both sides of a noisy outline (a detector's) cancel instead of every flip
/// inside ending the walk early. `None` when the walk does not start on the garment, meets
/// another part before the background, or never leaves the garment.
fn crossing(class: &dyn Fn(Vec2) -> Option<Class>, at: Vec2, dir: Vec2, search: f32) -> Option<f32> {
    let steps = (2.0 * search * WALK_STEPS_PER_PX).ceil() as usize;
    let t = |k: usize| -search + k as f32 / WALK_STEPS_PER_PX;
    if class(at + dir * t(0))? != Class::Garment {
        return None;
    }
    let run_end = (BACKGROUND_RUN_PX * WALK_STEPS_PER_PX).ceil() as usize;
    let (mut garment, mut background, mut run) = (1usize, 0usize, 0usize);
    for k in 1..=steps {
        match class(at + dir * t(k)) {
            Some(Class::Garment) => {
                garment += 1;
                run = 0;
            }
            // Out of the image counts as background.
            Some(Class::Background) | None => {
                background += 1;
                run += 1;
                if run >= run_end {
                    break;
                }
            }
            Some(Class::Other) if background == 0 => return None,
            Some(Class::Other) => break,
        }
    }
    (background > 0).then(|| t(0) + garment as f32 / WALK_STEPS_PER_PX)
}

/// The pixel index at image position `q`, `None` outside the image.
fn pixel(cam: &Camera, q: Vec2) -> Option<usize> {
    cam.in_image(q).then(|| q.y as usize * cam.width as usize + q.x as usize)
}

fn photo_class(label: u8, labels: &SegmentationConfig) -> Class {
    if label == labels.outer_label {
        Class::Garment
    } else if label == labels.background_label {
        Class::Background
    } else {
        Class::Other
    }
}

/// Mesh 0 is the layer, mesh 1 the rest of the subject.
fn drawn_class(mesh: u32) -> Class {
    match mesh {
        0 => Class::Garment,
        NO_HIT => Class::Background,
        _ => Class::Other,
    }
}

/// The residual field smoothed over the mesh (module doc): `rounds` sweeps of averaging each
/// measured vertex with its measured neighbours (the variance of each residual's mean,
/// `variance`, divided by the first sweep's count and averaged alike), each measured vertex's
/// value shrunk by `max(0, 1 − z²·variance / value²)` (a move under `z` standard errors of its
/// noise fades; 0: none), then the unmeasured vertices filled in by the decaying harmonic
/// interpolation (Gauss–Seidel until no value changes by 0.001 mm, at most 500 sweeps).
#[allow(clippy::too_many_arguments)]
fn smooth_field(
    neighbours: &[Vec<u32>],
    residual: &[f32],
    variance: &[f32],
    has: &[bool],
    rounds: usize,
    z: f32,
    decay: f32,
) -> Vec<f32> {
    let mut s: Vec<f32> = residual.iter().zip(has).map(|(&r, &h)| if h { r } else { 0.0 }).collect();
    let mut e: Vec<f32> = variance.to_vec();
    for round in 0..rounds {
        let (prev, prev_e) = (s.clone(), e.clone());
        for v in (0..s.len()).filter(|&v| has[v]) {
            let set: Vec<usize> =
                std::iter::once(v).chain(neighbours[v].iter().map(|&u| u as usize).filter(|&u| has[u])).collect();
            let count = set.len() as f32;
            s[v] = set.iter().map(|&u| prev[u]).sum::<f32>() / count;
            let mean_e = set.iter().map(|&u| prev_e[u]).sum::<f32>() / count;
            e[v] = if round == 0 { mean_e / count } else { mean_e };
        }
    }
    for v in (0..s.len()).filter(|&v| has[v]) {
        if s[v] != 0.0 {
            s[v] *= (1.0 - z * z * e[v] / (s[v] * s[v])).max(0.0);
        }
    }
    for _ in 0..500 {
        let mut change = 0.0f32;
        for v in (0..s.len()).filter(|&v| !has[v]) {
            let nb = &neighbours[v];
            let next = nb.iter().map(|&u| s[u as usize]).sum::<f32>() / (nb.len() as f32 + decay).max(1e-6);
            change = change.max((next - s[v]).abs());
            s[v] = next;
        }
        if change < 1e-3 {
            break;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::camera::Camera;

    /// A tube about the x axis: `rings` rings of 48 vertices, 10 mm apart from x = `x0`.
    fn tube(radius: f32, x0: f32, rings: u32) -> TriMesh {
        crate::clothing::tube::tube(radius, x0, 10.0, rings, 48)
    }

    /// 24 cameras around the x axis, as the capture's ring (every vertex seen grazing by one or
    /// more of them: a view measures the vertices at cos 0 … 0.3 on its side), 1.2 m away
    /// (4.7 mm per pixel), each rolled a little, and each one's labels of
    /// `garment` (label 1; background 0), drawn as the synthetic camera draws (pixel centres).
    fn views_of(garment: &TriMesh) -> (Vec<Camera>, Vec<Vec<u8>>) {
        let cameras: Vec<Camera> = (0..24)
            .map(|c| {
                let t = (c as f32 + 0.3) / 24.0 * std::f32::consts::TAU;
                let eye = Vec3::new(100.0, 1200.0 * t.cos(), 1200.0 * t.sin());
                // The tube tilted in the image, so that its outline crosses the pixel grid at every
                // phase (an outline along a pixel column would quantise every residual alike).
                let up = Vec3::new(1.0, 0.35 * (t + 1.0).cos(), 0.35 * (t + 1.0).sin());
                Camera::look_at(format!("c{c}"), eye, Vec3::new(100.0, 0.0, 0.0), up, 128, 128, 28.0)
            })
            .collect();
        let images = cameras
            .iter()
            .map(|c| rasterize(c, &[garment], false).mesh.iter().map(|&m| u8::from(m != NO_HIT)).collect())
            .collect();
        (cameras, images)
    }

    fn mean_radius(positions: &[Vec3], rings: std::ops::Range<usize>) -> f32 {
        let ps = &positions[rings.start * 48..rings.end * 48];
        ps.iter().map(|p| Vec3::new(0.0, p.y, p.z).length()).sum::<f32>() / ps.len() as f32
    }

    #[test]
    fn a_layer_inside_or_outside_the_garment_moves_onto_its_silhouettes() {
        // The garment: radius 66 mm over x = −100 … 300; the registered layer over x = 0 … 200.
        let (cameras, images) = views_of(&tube(66.0, -100.0, 41));
        let views: Vec<LabelView> =
            cameras.iter().zip(&images).map(|(camera, labels)| LabelView { camera, labels }).collect();
        let seg = SegmentationConfig { outer_label: 1, background_label: 0, ..SegmentationConfig::default() };
        let cfg = ClothingConfig { silhouette_passes: 3, ..ClothingConfig::default() };
        let nothing = TriMesh::new(Vec::new(), Vec::new());
        for start in [60.0, 72.0] {
            let layer = tube(start, 0.0, 21);
            let fit =
                fit_silhouettes(&layer.positions, &layer.faces, &layer.boundary_loops(), &nothing, &views, &seg, &cfg);
            // 6 mm (1.3 pixels) off: every ring off the boundary within 1 mm of the garment after
            // the fit, the whole layer within 0.6 mm; the boundary rings (not measured: the
            // walk can leave the layer past its end) follow part of the way.
            for ring in 1..20 {
                let r = mean_radius(&fit.positions, ring..ring + 1);
                assert!((r - 66.0).abs() < 1.0, "from {start} mm: ring {ring} at {r} mm");
            }
            for ring in [0, 20] {
                let r = mean_radius(&fit.positions, ring..ring + 1);
                assert!(
                    (r - start).abs() > 1.0 && (r - 66.0).abs() < (start - 66.0).abs(),
                    "from {start}: ring {ring} at {r}"
                );
            }
            let r = mean_radius(&fit.positions, 1..20);
            assert!((r - 66.0).abs() < 0.6, "from {start} mm: the layer at {r} mm");
            assert!(fit.fitted_vertices > 500, "{} vertices measured", fit.fitted_vertices);
            // Moved along the normals only: x unchanged.
            for (a, b) in layer.positions.iter().zip(&fit.positions) {
                assert!((a.x - b.x).abs() < 0.05, "{a} → {b}");
            }
        }
        // On the garment already: stays within half a millimetre; off: as it was.
        let layer = tube(66.0, 0.0, 21);
        let fit =
            fit_silhouettes(&layer.positions, &layer.faces, &layer.boundary_loops(), &nothing, &views, &seg, &cfg);
        assert!((mean_radius(&fit.positions, 0..21) - 66.0).abs() < 0.5);
        let off = ClothingConfig { silhouette_passes: 0, ..cfg.clone() };
        assert_eq!(
            fit_silhouettes(&layer.positions, &layer.faces, &layer.boundary_loops(), &nothing, &views, &seg, &off)
                .positions,
            layer.positions
        );
    }

    #[test]
    fn an_outline_against_another_part_is_not_measured() {
        // The same garment, every camera's view of it behind an "arm" that covers the whole
        // image's other label (2): no view measures the layer, which stays where it is.
        let (cameras, images) = views_of(&tube(66.0, -100.0, 41));
        let images: Vec<Vec<u8>> =
            images.iter().map(|im| im.iter().map(|&l| if l == 1 { 1 } else { 2 }).collect()).collect();
        let views: Vec<LabelView> =
            cameras.iter().zip(&images).map(|(camera, labels)| LabelView { camera, labels }).collect();
        let seg = SegmentationConfig { outer_label: 1, background_label: 0, ..SegmentationConfig::default() };
        let layer = tube(60.0, 0.0, 21);
        let cfg = ClothingConfig { silhouette_passes: 2, ..ClothingConfig::default() };
        let fit = fit_silhouettes(
            &layer.positions,
            &layer.faces,
            &layer.boundary_loops(),
            &TriMesh::new(Vec::new(), Vec::new()),
            &views,
            &seg,
            &cfg,
        );
        assert_eq!(fit.fitted_vertices, 0);
        assert_eq!(fit.positions, layer.positions);
    }

    #[test]
    fn the_smoothed_field_keeps_dense_residuals_and_fades_away_from_them() {
        // A path of 30 vertices, the first 10 measured at 4 mm.
        let neighbours: Vec<Vec<u32>> =
            (0..30u32).map(|v| [v.checked_sub(1), (v < 29).then_some(v + 1)].into_iter().flatten().collect()).collect();
        let residual: Vec<f32> = (0..30).map(|v| if v < 10 { 4.0 } else { 0.0 }).collect();
        let has: Vec<bool> = (0..30).map(|v| v < 10).collect();
        let s = smooth_field(&neighbours, &residual, &[0.0; 30], &has, 3, 0.0, 1.0);
        assert!(s[..8].iter().all(|&x| (x - 4.0).abs() < 0.3), "{s:?}");
        assert!(s[10] < 4.0 && s[10] > 0.5, "{s:?}");
        assert!(s[20..].iter().all(|&x| x.abs() < 0.01), "{s:?}");
        assert!(s.windows(2).skip(9).all(|w| w[1] <= w[0]), "{s:?}");

        // Shrunk by their noise: 4 mm at a standard error of 1 mm (after the first round's
        // count of 2–3) survives z = 2 nearly whole; 4 mm at 6 mm per vertex does not.
        let quiet = smooth_field(&neighbours, &residual, &[2.5; 30], &has, 3, 2.0, 1.0);
        assert!(quiet[..8].iter().all(|&x| x > 2.5 && x < 4.0), "{quiet:?}");
        let noisy = smooth_field(&neighbours, &residual, &[36.0; 30], &has, 3, 2.0, 1.0);
        assert!(noisy.iter().all(|&x| x == 0.0), "{noisy:?}");
    }
}

//! Stages 3–5 of the registration (supplementary §1.3): the clothing template, its per-frame
//! initialisation by a biharmonic deformation field, and boundary-aware non-rigid ICP.
//!
//! * **Template** ([`clothing_template`]): the outer-labelled region of one chosen frame as a
//!   sub-mesh of the body topology (the body's triangulation reused), its UVs taken from the
//!   body's face UVs (there is no artist here), each template vertex mapped to its body vertex and
//!   skinned with that vertex's LBS weights.
//! * **Target** ([`target_region`]): the outer-labelled region of a frame's tracked surface.
//! * **Deformation initialisation** ([`biharmonic_init`], [`biharmonic_deform`]): a displacement
//!   field `d` minimising the discrete squared-Laplacian energy `dᵀ L M⁻¹ L d` (cotangent
//!   Laplacian `L` of the initial shape, lumped barycentric mass `M`; Jacobson et al. 2010) with
//!   `d` fixed on the template's boundary loops, each boundary vertex moved onto the matched target
//!   boundary loop: to its closest point there, made order-preserving along the loop (independent
//!   closest points bunch and fold where one loop zig-zags against the other; see
//!   `arc_length_targets`). Every row of `L` takes part, the boundary rows
//!   included — the standard discretisation (libigl's `harmonic(…, k = 2)`). With position
//!   constraints only, that energy also drives the displacement's normal derivative at the
//!   boundary towards zero (the boundary bias Stein et al. 2018 discuss), so near a boundary the surface moves
//!   with it almost rigidly and the change is blended smoothly into the interior: the continuum
//!   limit is the *clamped* biharmonic problem `Δ²d = 0`, `d = g` and `∂d/∂n = 0` on the boundary.
//!   Constant displacements (translations) are reproduced exactly.
//! * **Boundary-aware non-rigid ICP** ([`boundary_aware_nicp`]): per iteration, closest points on
//!   the target surface (a [`TriangleBvh`](geometry::spatial::TriangleBvh)) for every template vertex, trimmed by distance, by
//!   normal agreement and (optionally) when the closest point lies on the target's boundary; then
//!   the sparse linear least squares
//!
//!   `icp_weight·Σ_i c_i‖x_i − p_i‖² + w_L·‖L x − L x⁰‖² + boundary_weight·Σ_b ‖x_b − q_b‖²`
//!
//!   with `L` the uniform (umbrella) Laplacian of the template, `x⁰` the initial shape (its
//!   Laplacian coordinates are preserved), `p_i` the accepted closest points (`c_i ∈ {0, 1}`) and
//!   `q_b` the closest point of the matched target boundary loop to boundary vertex `b`. The
//!   Laplacian weight `w_L` decays geometrically from `laplacian_weight_start` to
//!   `laplacian_weight` over the iterations (stiff first, detailed last). The normal matrix has a
//!   fixed sparsity pattern, so its symbolic Cholesky factorisation (faer) is computed once.
//!
//! Boundary loops are matched one-to-one, greedily by ascending distance between their
//! (length-weighted) centroids; a template loop left without a partner keeps zero displacement in
//! the initialisation and gets no boundary term in the ICP.
//!
//! All lengths are millimetres.
//!
//! Before the template is cut and each frame's target chosen, the clothing region is trimmed at
//! the garment's rim where the single-layer surface ramps down under it (`rim.rs`, the
//! project's addition); after the ICP, each frame's registered boundary is extended to where the
//! views see the garment end (`extend.rs`, the project's too), and the layer's outline is fitted
//! to the label images' (`silhouette.rs`, the project's too).
//!
//! Files: this one (config, template, target region), `biharmonic.rs` (the initialisation),
//! `loops.rs` (the boundary loops' matching), `nicp.rs` (the ICP), `rim.rs` (the rim trim),
//! `extend.rs` (each frame's registered rim extended to where the views see the garment end),
//! `silhouette.rs` (each frame's layer fitted to the views' outlines of the garment).

mod biharmonic;
mod extend;
mod loops;
mod nicp;
mod rim;
mod silhouette;
#[cfg(test)]
mod tube;

pub use biharmonic::{biharmonic_deform, biharmonic_init};
pub use extend::{RimExtension, extend_rims};
pub use nicp::boundary_aware_nicp;
pub use rim::{RimDepths, SurfaceEvidence, peel_rims, rim_depths, scan_depth_map, surface_evidence, trim_rims};
pub use silhouette::{SilhouetteFit, fit_silhouettes};

use geometry::mesh::{SubMesh, TriMesh};
use geometry::rig::SkinWeights;
use geometry::uv::UvLayout;
use glam::Vec3;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Settings of the clothing registration (a section of the registration config).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ClothingConfig {
    /// Weight of the ICP term (per accepted vertex, on squared mm).
    pub icp_weight: f32,
    /// Final weight of the Laplacian term (on the squared change of uniform Laplacian
    /// coordinates, mm²).
    pub laplacian_weight: f32,
    /// Laplacian weight of the first iteration; it decays geometrically to `laplacian_weight`.
    pub laplacian_weight_start: f32,
    /// Weight of the boundary term (per boundary vertex, on squared mm).
    pub boundary_weight: f32,
    /// Number of ICP iterations (at most; see `tolerance_mm`).
    pub iterations: usize,
    /// Closest points farther than this (mm) are not used.
    pub max_match_distance_mm: f32,
    /// A closest point is used only where the cosine between the template vertex normal and the
    /// target face normal is at least this.
    pub min_normal_cos: f32,
    /// Ignore closest points on the target's boundary edges (template parts beyond the target's
    /// region would otherwise be dragged onto its rim).
    pub reject_boundary_matches: bool,
    /// Stop once the Laplacian weight has reached its final value and no vertex moved more than
    /// this (mm) in an iteration.
    pub tolerance_mm: f32,
    /// Most rings of the clothing region peeled at a boundary loop where, over the sequence, the
    /// views do not see the tracked surface there on the garment (under a loose garment's rim;
    /// `rim.rs`). 0: the segmentation's region.
    pub rim_rings: usize,
    /// A vertex within this depth (mm) of the scan at its pixel is on the observed surface.
    pub rim_tolerance_mm: f32,
    /// Radius (mm) of the disc each scan point covers in the views' depth maps (about the scan's
    /// point spacing).
    pub rim_splat_mm: f32,
    /// A view counts for the rim only where the cosine between the vertex normal and the
    /// direction to the camera is at least this.
    pub rim_min_view_cos: f32,
    /// Farthest (mm) a boundary vertex of a frame's registered layer moves outward to where the
    /// views still see the garment (`extend.rs`). 0: the boundary stays where the ICP put it.
    pub extend_max_mm: f32,
    /// Length (mm) of the steps the extension probes the garment in.
    pub extend_step_mm: f32,
    /// Boundary vertices along a loop whose reaches are median-filtered (odd; 1: none).
    pub extend_median_window: usize,
    /// Vertices this many edges or more from the boundary stay where the ICP put them; the rings
    /// between are blended (graph-harmonic).
    pub extend_rings: usize,
    /// Rounds of the outline fit to the views' silhouettes after the extension
    /// (`silhouette.rs`). 0: off (the default: it trades the layer's millimetres for the
    /// images' pixels, BENCHMARKS.md "registration"; 2 is the measured setting).
    pub silhouette_passes: usize,
    /// A view measures a vertex's outline only where |cos| between its normal and the direction
    /// to the camera is at most this (grazing).
    pub silhouette_max_cos: f32,
    /// How far (pixels) the walk across the outline goes to each side of the vertex.
    pub silhouette_search_px: f32,
    /// Largest move (mm) of one vertex in one round.
    pub silhouette_max_mm: f32,
    /// Rounds of averaging each measured vertex's residual with its measured neighbours'.
    pub silhouette_smoothing: usize,
    /// Weight μ pulling a vertex without a residual to no move (against 1 per neighbour).
    pub silhouette_decay: f32,
    /// A smoothed residual under this many standard errors of its noise (the views' spread, at
    /// least the pixels' quantisation) is shrunk towards no move; 0: none.
    pub silhouette_min_z: f32,
}

impl Default for ClothingConfig {
    fn default() -> Self {
        Self {
            icp_weight: 1.0,
            laplacian_weight: 1.0,
            laplacian_weight_start: 25.0,
            boundary_weight: 10.0,
            iterations: 12,
            max_match_distance_mm: 50.0,
            min_normal_cos: 0.5,
            reject_boundary_matches: true,
            tolerance_mm: 0.01,
            rim_rings: 4,
            rim_tolerance_mm: 8.0,
            rim_splat_mm: 6.0,
            rim_min_view_cos: 0.5,
            extend_max_mm: 30.0,
            extend_step_mm: 2.0,
            extend_median_window: 5,
            extend_rings: 3,
            silhouette_passes: 0,
            silhouette_max_cos: 0.3,
            silhouette_search_px: 3.0,
            silhouette_max_mm: 15.0,
            silhouette_smoothing: 3,
            silhouette_decay: 4.0,
            silhouette_min_z: 0.0,
        }
    }
}

/// The clothing template: a sub-mesh of the body topology.
#[derive(Clone, Debug)]
pub struct ClothingTemplate {
    /// Rest pose, mm.
    pub mesh: TriMesh,
    /// Texture coordinates: the body's face UVs of the template's faces (only the used UVs kept).
    pub uv: UvLayout,
    /// Template vertex → body vertex.
    pub to_body: Vec<u32>,
    /// Template face → body face.
    pub body_faces: Vec<u32>,
    /// LBS weights of the template vertices (their body vertices' weights).
    pub weights: SkinWeights,
    /// Boundary loops of `mesh` (template vertex indices, oriented as the faces run).
    pub boundary_loops: Vec<Vec<u32>>,
}

/// A connected non-outer region (necessarily enclosed by outer vertices) of at most
/// `max(MIN_HOLE_VERTICES, HOLE_FRACTION × outer vertex count)` vertices is a hole and joins the
/// outer region; in particular a vertex whose one-ring is all outer always joins.
pub const HOLE_FRACTION: f64 = 0.02;
/// See [`HOLE_FRACTION`].
pub const MIN_HOLE_VERTICES: usize = 16;

/// The template from one frame's labels (see the module doc): faces whose three vertices are
/// outer (after small holes are closed, see [`HOLE_FRACTION`]), their largest edge-connected
/// component, positions from `rest_surface`, UVs from `body_uv`, weights from `body_weights`.
///
/// Panics when the lengths disagree. An empty outer region gives an empty template.
pub fn clothing_template(
    rest_surface: &[Vec3],
    body_faces: &[[u32; 3]],
    body_uv: &UvLayout,
    body_weights: &SkinWeights,
    outer: &[bool],
) -> ClothingTemplate {
    let n = rest_surface.len();
    assert_eq!(outer.len(), n, "clothing_template: {} labels for {n} vertices", outer.len());
    assert_eq!(
        body_weights.num_vertices(),
        n,
        "clothing_template: weights of {} vertices for {n}",
        body_weights.num_vertices()
    );
    assert_eq!(
        body_uv.face_uvs.len(),
        body_faces.len(),
        "clothing_template: {} UV faces for {} faces",
        body_uv.face_uvs.len(),
        body_faces.len()
    );
    let keep = region_faces(n, body_faces, outer);
    template_from_faces(rest_surface, body_faces, body_uv, body_weights, &keep)
}

/// The template made of the body faces `keep` (per body face) of `rest_surface`: what
/// [`clothing_template`] builds once the region is chosen, and how a template saved by an
/// earlier registration (its faces as body faces) is rebuilt exactly.
pub fn template_from_faces(
    rest_surface: &[Vec3],
    body_faces: &[[u32; 3]],
    body_uv: &UvLayout,
    body_weights: &SkinWeights,
    keep: &[bool],
) -> ClothingTemplate {
    assert_eq!(
        keep.len(),
        body_faces.len(),
        "template_from_faces: {} flags for {} faces",
        keep.len(),
        body_faces.len()
    );
    let body = TriMesh::new(rest_surface.to_vec(), body_faces.to_vec());
    let sub = body.submesh_by_faces(keep);
    // Compact UVs: only those the template's faces use, in first-use order.
    let mut uv_map: HashMap<u32, u32> = HashMap::new();
    let mut uvs = Vec::new();
    let face_uvs = sub
        .face_to_parent
        .iter()
        .map(|&f| {
            body_uv.face_uvs[f as usize].map(|t| {
                *uv_map.entry(t).or_insert_with(|| {
                    uvs.push(body_uv.uvs[t as usize]);
                    (uvs.len() - 1) as u32
                })
            })
        })
        .collect();
    let weights = body_weights.subset(&sub.vertex_to_parent);
    let boundary_loops = sub.mesh.boundary_loops();
    ClothingTemplate {
        mesh: sub.mesh,
        uv: UvLayout { uvs, face_uvs },
        to_body: sub.vertex_to_parent,
        body_faces: sub.face_to_parent,
        weights,
        boundary_loops,
    }
}

/// The target region of a frame: the sub-mesh of its tracked (posed) surface selected by its
/// outer labels with the rule of [`clothing_template`], and that sub-mesh's boundary loops (sub-mesh
/// vertex indices).
pub fn target_region(tracked: &TriMesh, outer: &[bool]) -> (SubMesh, Vec<Vec<u32>>) {
    assert_eq!(
        outer.len(),
        tracked.num_vertices(),
        "target_region: {} labels for {} vertices",
        outer.len(),
        tracked.num_vertices()
    );
    let keep = region_faces(tracked.num_vertices(), &tracked.faces, outer);
    let sub = tracked.submesh_by_faces(&keep);
    let loops = sub.mesh.boundary_loops();
    (sub, loops)
}

/// Faces of the region: holes closed, faces with three outer vertices, largest edge-connected
/// component.
fn region_faces(n: usize, faces: &[[u32; 3]], outer: &[bool]) -> Vec<bool> {
    let mut nb: Vec<Vec<u32>> = vec![Vec::new(); n];
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            assert!((a as usize) < n && (b as usize) < n, "face {f:?} indexes past {n} vertices");
            nb[a as usize].push(b);
            nb[b as usize].push(a);
        }
    }
    // Close holes: small connected components of non-outer vertices.
    let num_outer = outer.iter().filter(|&&o| o).count();
    let max_hole = ((num_outer as f64 * HOLE_FRACTION) as usize).max(MIN_HOLE_VERTICES);
    let mut closed = outer.to_vec();
    let mut seen = outer.to_vec();
    let mut comp = Vec::new();
    for s in 0..n {
        if seen[s] || nb[s].is_empty() || num_outer == 0 {
            continue;
        }
        comp.clear();
        comp.push(s as u32);
        seen[s] = true;
        let mut k = 0;
        while k < comp.len() {
            let u = comp[k] as usize;
            k += 1;
            for &v in &nb[u] {
                if !seen[v as usize] {
                    seen[v as usize] = true;
                    comp.push(v);
                }
            }
        }
        if comp.len() <= max_hole {
            comp.iter().for_each(|&v| closed[v as usize] = true);
        }
    }
    let cand: Vec<bool> = faces.iter().map(|f| f.iter().all(|&i| closed[i as usize])).collect();
    // Largest component of candidate faces connected through shared edges (union–find).
    let mut parent: Vec<u32> = (0..faces.len() as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    let mut first: HashMap<[u32; 2], u32> = HashMap::new();
    for (fi, f) in faces.iter().enumerate().filter(|(fi, _)| cand[*fi]) {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            match first.entry([a.min(b), a.max(b)]) {
                std::collections::hash_map::Entry::Occupied(e) => {
                    let (x, y) = (find(&mut parent, *e.get()), find(&mut parent, fi as u32));
                    if x != y {
                        parent[x.max(y) as usize] = x.min(y);
                    }
                }
                std::collections::hash_map::Entry::Vacant(e) => {
                    e.insert(fi as u32);
                }
            }
        }
    }
    let mut size = vec![0usize; faces.len()];
    for (fi, _) in cand.iter().enumerate().filter(|(_, c)| **c) {
        let r = find(&mut parent, fi as u32);
        size[r as usize] += 1;
    }
    let Some(best) = (0..faces.len()).filter(|&f| size[f] > 0).max_by_key(|&f| (size[f], std::cmp::Reverse(f))) else {
        return vec![false; faces.len()];
    };
    (0..faces.len()).map(|f| cand[f] && find(&mut parent, f as u32) == best as u32).collect()
}

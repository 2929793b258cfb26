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
//!   the target surface (a [`TriangleBvh`]) for every template vertex, trimmed by distance, by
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

use geometry::mesh::{SubMesh, TriMesh};
use geometry::rig::SkinWeights;
use geometry::spatial::TriangleBvh;
use geometry::uv::UvLayout;
use faer::Mat;
use faer::Side;
use faer::prelude::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use glam::{DVec3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};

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

/// The biharmonic deformation of the module doc on a given mesh: vertex `i` of each constraint
/// `(i, p)` goes to `p`, the displacement of every other vertex minimises `dᵀ L M⁻¹ L d`. Returns
/// the deformed positions (`mesh.positions + d`). Without constraints the mesh is returned as is.
///
/// A vertex in a connected part without constraints keeps its position (a tiny Tikhonov term,
/// 1e-10 of the mean diagonal, keeps the system definite; it changes nothing measurable).
pub fn biharmonic_deform(mesh: &TriMesh, constraints: &[(u32, Vec3)]) -> Vec<Vec3> {
    let n = mesh.num_vertices();
    let mut fixed: Vec<Option<DVec3>> = vec![None; n];
    for &(i, p) in constraints {
        assert!((i as usize) < n, "biharmonic_deform: constraint on vertex {i} of {n}");
        fixed[i as usize] = Some(p.as_dvec3() - mesh.positions[i as usize].as_dvec3());
    }
    if constraints.is_empty() || n == 0 {
        return mesh.positions.clone();
    }
    let l = mesh.cotangent_laplacian();
    let mass = lumped_mass(mesh);
    // Free vertices get consecutive indices.
    let mut free = vec![u32::MAX; n];
    let mut nf = 0usize;
    for i in 0..n {
        if fixed[i].is_none() {
            free[i] = nf as u32;
            nf += 1;
        }
    }
    let mut out: Vec<Vec3> = mesh.positions.clone();
    for i in 0..n {
        if let Some(d) = fixed[i] {
            out[i] = (mesh.positions[i].as_dvec3() + d).as_vec3();
        }
    }
    if nf == 0 {
        return out;
    }
    // Q = Σ_k l_k l_kᵀ / M_k over all rows k of L; keep the free × free block and move the
    // free × fixed block to the right-hand side.
    let mut trip: Vec<(u32, u32, f64)> = Vec::new();
    let mut rhs = vec![DVec3::ZERO; nf];
    for (k, &mk) in mass.iter().enumerate() {
        let row: Vec<(usize, f64)> = l.row(k).filter(|&(_, v)| v != 0.0).collect();
        let inv_m = 1.0 / mk;
        for &(i, li) in &row {
            if free[i] == u32::MAX {
                continue;
            }
            for &(j, lj) in &row {
                let q = li * lj * inv_m;
                match fixed[j] {
                    None => trip.push((free[i], free[j], q)),
                    Some(d) => rhs[free[i] as usize] -= d * q,
                }
            }
        }
    }
    for i in 0..nf as u32 {
        trip.push((i, i, 0.0));
    }
    let q = geometry::sparse::CsrMatrix::from_triplets(nf, nf, trip);
    let mean_diag = (0..nf).map(|i| q.get(i, i)).sum::<f64>() / nf as f64;
    let reg = 1e-10 * mean_diag.max(f64::MIN_POSITIVE);
    let pattern = SymPattern::new(&q);
    let mut values = q.values.clone();
    for &d in &pattern.diag {
        values[d] += reg;
    }
    let Some(x) = pattern.solve(&values, &rhs) else {
        return out;
    };
    for i in 0..n {
        if free[i] != u32::MAX {
            out[i] = (mesh.positions[i].as_dvec3() + x[free[i] as usize]).as_vec3();
        }
    }
    out
}

/// Lumped (barycentric) vertex areas, mm², floored at 1e-8 of the mean so that no row blows up.
fn lumped_mass(mesh: &TriMesh) -> Vec<f64> {
    let mut m = vec![0.0f64; mesh.num_vertices()];
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| mesh.positions[i as usize].as_dvec3());
        let area = 0.5 * (b - a).cross(c - a).length();
        for &i in f {
            m[i as usize] += area / 3.0;
        }
    }
    let mean = m.iter().sum::<f64>() / m.len().max(1) as f64;
    let floor = (1e-8 * mean).max(f64::MIN_POSITIVE);
    m.iter().map(|&x| x.max(floor)).collect()
}

/// Biharmonic initialisation of a frame's clothing: `initial` (the template in the frame's pose,
/// e.g. skinned by LBS) deformed so that each template boundary loop lies on its matched target
/// boundary loop (see the module doc). `target_loops` index `target`'s vertices.
pub fn biharmonic_init(
    initial: &[Vec3],
    template: &ClothingTemplate,
    target: &TriMesh,
    target_loops: &[Vec<u32>],
) -> Vec<Vec3> {
    let n = template.mesh.num_vertices();
    assert_eq!(initial.len(), n, "biharmonic_init: {} positions for a template of {n}", initial.len());
    let mesh = TriMesh::new(initial.to_vec(), template.mesh.faces.clone());
    let targets = boundary_targets(initial, &template.boundary_loops, target, target_loops);
    let constraints: Vec<(u32, Vec3)> = template
        .boundary_loops
        .iter()
        .flatten()
        .map(|&b| (b, targets.get(&b).copied().unwrap_or(initial[b as usize])))
        .collect();
    biharmonic_deform(&mesh, &constraints)
}

/// Per template boundary vertex of a matched loop: its point on the matched target loop, by
/// arc length (see [`arc_length_targets`]).
fn boundary_targets(
    positions: &[Vec3],
    loops: &[Vec<u32>],
    target: &TriMesh,
    target_loops: &[Vec<u32>],
) -> HashMap<u32, Vec3> {
    let matches = match_loops(positions, loops, &target.positions, target_loops);
    let mut out = HashMap::new();
    for (lp, m) in loops.iter().zip(&matches) {
        let Some(m) = *m else { continue };
        let src: Vec<Vec3> = lp.iter().map(|&i| positions[i as usize]).collect();
        let poly: Vec<Vec3> = target_loops[m].iter().map(|&i| target.positions[i as usize]).collect();
        for (&b, q) in lp.iter().zip(arc_length_targets(&src, &poly)) {
            out.insert(b, q);
        }
    }
    out
}

/// Order-preserving correspondence of a closed polyline `src` onto a closed polyline `dst`, by
/// arc-length parameter `σ_i` on `dst` per vertex `i` of `src`:
///
/// 1. `c_i`: the parameter of the vertex's closest point on `dst`;
/// 2. a reference `σ⁰_i = s₀ ± t_i·|dst|` (`t_i` the vertex's arc-length fraction on `src`), with
///    the direction and offset `s₀` that agree best with the `c_i` (circular mean of `c_i ∓ t_i·|dst|`;
///    the direction with the more concentrated offsets wins); the `c_i` are unwrapped next to it;
/// 3. `σ` = the least-squares fit to the unwrapped `c_i` that runs in loop order with every step
///    at least half the reference step (isotonic regression, pool-adjacent-violators, after
///    subtracting the cumulative minimum steps).
///
/// So the vertices follow their closest points wherever those run in order, and are spread out in
/// order where independent closest points would bunch or cross (a loop zig-zagging against the
/// other, an offset loop whose length grows unevenly).
fn arc_length_targets(src: &[Vec3], dst: &[Vec3]) -> Vec<Vec3> {
    let (m, k) = (src.len(), dst.len());
    if m == 0 || k == 0 {
        return src.to_vec();
    }
    if k == 1 {
        return vec![dst[0]; m];
    }
    let cum = |p: &[Vec3]| {
        let mut c = vec![0.0f64; p.len() + 1];
        for i in 0..p.len() {
            c[i + 1] = c[i] + p[i].distance(p[(i + 1) % p.len()]) as f64;
        }
        c
    };
    let (cs, cd) = (cum(src), cum(dst));
    let (ls, ld) = (cs[m], cd[k]);
    if ld <= 0.0 {
        return vec![dst[0]; m];
    }
    // Arc-length parameter on dst of each src vertex's closest point.
    let closest: Vec<f64> = src
        .iter()
        .map(|&p| {
            let mut best = (f32::INFINITY, 0.0f64);
            for j in 0..k {
                let (a, b) = (dst[j], dst[(j + 1) % k]);
                let ab = b - a;
                let len2 = ab.length_squared();
                let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
                let d = (a + ab * t).distance_squared(p);
                if d < best.0 {
                    best = (d, cd[j] + t as f64 * (cd[j + 1] - cd[j]));
                }
            }
            best.1
        })
        .collect();
    let frac: Vec<f64> = (0..m).map(|i| if ls > 0.0 { cs[i] / ls } else { i as f64 / m as f64 }).collect();
    let tau = std::f64::consts::TAU;
    let (mut best_r, mut best) = (-1.0f64, (1.0f64, 0.0f64));
    for dir in [1.0f64, -1.0] {
        let (mut sx, mut sy) = (0.0, 0.0);
        for i in 0..m {
            let a = tau * (closest[i] - dir * frac[i] * ld) / ld;
            sx += a.cos();
            sy += a.sin();
        }
        let r = (sx * sx + sy * sy).sqrt() / m as f64;
        if r > best_r + 1e-12 {
            best_r = r;
            best = (dir, sy.atan2(sx) / tau * ld);
        }
    }
    let (dir, s0) = best;
    // In the frame where the loop runs forwards: reference, unwrapped closest points, and the
    // closest points less the cumulative minimum steps.
    let mut min_step = 0.0f64;
    let mut u: Vec<f64> = Vec::with_capacity(m);
    let mut steps: Vec<f64> = Vec::with_capacity(m);
    for i in 0..m {
        let reference = dir * s0 + frac[i] * ld;
        let c = dir * closest[i];
        let r = (c - reference + 0.5 * ld).rem_euclid(ld) - 0.5 * ld;
        steps.push(min_step);
        u.push(reference + r - min_step);
        let next = if i + 1 < m { frac[i + 1] } else { 1.0 };
        min_step += 0.5 * (next - frac[i]) * ld;
    }
    let fit = isotonic(&u);
    (0..m)
        .map(|i| {
            let s = (dir * (fit[i] + steps[i])).rem_euclid(ld);
            let j = cd.partition_point(|&c| c <= s).saturating_sub(1).min(k - 1);
            let seg = cd[j + 1] - cd[j];
            let t = if seg > 0.0 { ((s - cd[j]) / seg) as f32 } else { 0.0 };
            dst[j].lerp(dst[(j + 1) % k], t)
        })
        .collect()
}

/// Least-squares non-decreasing fit (pool adjacent violators, equal weights).
fn isotonic(y: &[f64]) -> Vec<f64> {
    // Blocks of (mean, count).
    let mut blocks: Vec<(f64, usize)> = Vec::with_capacity(y.len());
    for &v in y {
        blocks.push((v, 1));
        while blocks.len() > 1 && blocks[blocks.len() - 2].0 > blocks[blocks.len() - 1].0 {
            let (b, nb) = blocks.pop().unwrap();
            let (a, na) = blocks.pop().unwrap();
            blocks.push(((a * na as f64 + b * nb as f64) / (na + nb) as f64, na + nb));
        }
    }
    blocks.iter().flat_map(|&(v, n)| std::iter::repeat_n(v, n)).collect()
}

/// Length-weighted centroid of a closed polyline.
fn loop_centroid(positions: &[Vec3], lp: &[u32]) -> Vec3 {
    let m = lp.len();
    let (mut acc, mut total) = (DVec3::ZERO, 0.0f64);
    for k in 0..m {
        let (a, b) = (positions[lp[k] as usize].as_dvec3(), positions[lp[(k + 1) % m] as usize].as_dvec3());
        let w = (b - a).length();
        acc += (a + b) * 0.5 * w;
        total += w;
    }
    if total > 0.0 {
        (acc / total).as_vec3()
    } else {
        lp.iter().map(|&i| positions[i as usize]).sum::<Vec3>() / m.max(1) as f32
    }
}

/// One-to-one matching of loops by ascending centroid distance (greedy). Per source loop the
/// matched destination loop, if any.
fn match_loops(src: &[Vec3], src_loops: &[Vec<u32>], dst: &[Vec3], dst_loops: &[Vec<u32>]) -> Vec<Option<usize>> {
    let cs: Vec<Vec3> = src_loops.iter().map(|l| loop_centroid(src, l)).collect();
    let cd: Vec<Vec3> = dst_loops.iter().map(|l| loop_centroid(dst, l)).collect();
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for (i, a) in cs.iter().enumerate() {
        for (j, b) in cd.iter().enumerate() {
            if !dst_loops[j].is_empty() && !src_loops[i].is_empty() {
                pairs.push((a.distance(*b), i, j));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let mut out = vec![None; src_loops.len()];
    let mut taken = vec![false; dst_loops.len()];
    for (_, i, j) in pairs {
        if out[i].is_none() && !taken[j] {
            out[i] = Some(j);
            taken[j] = true;
        }
    }
    out
}

/// Closest point to `p` on the closed polyline through `poly`.
fn closest_on_polyline(p: Vec3, poly: &[Vec3]) -> Vec3 {
    let m = poly.len();
    if m == 1 {
        return poly[0];
    }
    let mut best = (f32::INFINITY, p);
    for k in 0..m {
        let (a, b) = (poly[k], poly[(k + 1) % m]);
        let ab = b - a;
        let len2 = ab.length_squared();
        let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let q = a + ab * t;
        let d = q.distance_squared(p);
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

/// Boundary-aware non-rigid ICP of the module doc, from `init` (e.g. [`biharmonic_init`]'s
/// output) towards `target`, whose boundary loops are `target_loops`. Returns the registered
/// positions in the template's topology.
pub fn boundary_aware_nicp(
    init: &[Vec3],
    template: &ClothingTemplate,
    target: &TriMesh,
    target_loops: &[Vec<u32>],
    cfg: &ClothingConfig,
) -> Vec<Vec3> {
    let n = template.mesh.num_vertices();
    assert_eq!(init.len(), n, "boundary_aware_nicp: {} positions for a template of {n}", init.len());
    if n == 0 || target.faces.is_empty() || cfg.iterations == 0 {
        return init.to_vec();
    }
    let faces = &template.mesh.faces;
    let x0 = TriMesh::new(init.to_vec(), faces.clone());
    let l = x0.uniform_laplacian();
    let x0d: Vec<f64> = init.iter().flat_map(|p| [p.x as f64, p.y as f64, p.z as f64]).collect();
    let delta = l.mul_interleaved(&x0d, 3);
    // LᵀL (with every diagonal entry present) and Lᵀδ.
    let mut trip: Vec<(u32, u32, f64)> = (0..n as u32).map(|i| (i, i, 0.0)).collect();
    let mut lt_delta = vec![DVec3::ZERO; n];
    for k in 0..n {
        let row: Vec<(usize, f64)> = l.row(k).collect();
        let dk = DVec3::new(delta[3 * k], delta[3 * k + 1], delta[3 * k + 2]);
        for &(i, li) in &row {
            lt_delta[i] += dk * li;
            for &(j, lj) in &row {
                trip.push((i as u32, j as u32, li * lj));
            }
        }
    }
    let ltl = geometry::sparse::CsrMatrix::from_triplets(n, n, trip);
    let pattern = SymPattern::new(&ltl);

    let bvh = TriangleBvh::new(target);
    let target_normals: Vec<Vec3> = target.face_normals().iter().map(|v| v.normalize_or_zero()).collect();
    let (boundary_edges, boundary_vertex) = boundary_features(target);
    let matches = match_loops(init, &template.boundary_loops, &target.positions, target_loops);
    let polys: Vec<Option<Vec<Vec3>>> = matches
        .iter()
        .map(|m| m.map(|j| target_loops[j].iter().map(|&i| target.positions[i as usize]).collect()))
        .collect();

    let (w_icp, w_b) = (cfg.icp_weight.max(0.0) as f64, cfg.boundary_weight.max(0.0) as f64);
    let (w_end, w_start) = (cfg.laplacian_weight.max(0.0) as f64, cfg.laplacian_weight_start.max(0.0) as f64);
    let iters = cfg.iterations;
    let mut x: Vec<Vec3> = init.to_vec();
    for it in 0..iters {
        let w_lap = if iters == 1 || w_start <= 0.0 || w_end <= 0.0 {
            w_end
        } else {
            let t = (it as f64 / (iters - 1) as f64).min(1.0);
            w_start * (w_end / w_start).powf(t)
        };
        let cur = TriMesh::new(x.clone(), faces.clone());
        let normals = cur.vertex_normals();
        let hits = bvh.closest_points(&x);
        let accept: Vec<bool> = (0..n)
            .into_par_iter()
            .map(|i| {
                let h = &hits[i];
                if h.face == geometry::mesh::NONE || h.distance > cfg.max_match_distance_mm {
                    return false;
                }
                if normals[i].dot(target_normals[h.face as usize]) < cfg.min_normal_cos {
                    return false;
                }
                !(cfg.reject_boundary_matches
                    && on_boundary(target.faces[h.face as usize], h.bary, &boundary_edges, &boundary_vertex))
            })
            .collect();
        let mut bt: Vec<Option<Vec3>> = vec![None; n];
        for (lp, poly) in template.boundary_loops.iter().zip(&polys) {
            if let Some(poly) = poly {
                for &b in lp {
                    bt[b as usize] = Some(closest_on_polyline(x[b as usize], poly));
                }
            }
        }
        // Normal equations: (w_icp C + w_lap LᵀL + w_b B + ε I) x = w_icp C p + w_lap Lᵀδ + w_b B q + ε x.
        let eps = 1e-8 * (w_lap + w_icp + w_b).max(f64::MIN_POSITIVE);
        let mut values: Vec<f64> = ltl.values.iter().map(|v| v * w_lap).collect();
        let mut rhs: Vec<DVec3> = lt_delta.iter().map(|d| *d * w_lap).collect();
        for i in 0..n {
            let mut diag = eps;
            rhs[i] += x[i].as_dvec3() * eps;
            if accept[i] {
                diag += w_icp;
                rhs[i] += hits[i].point.as_dvec3() * w_icp;
            }
            if let Some(q) = bt[i] {
                diag += w_b;
                rhs[i] += q.as_dvec3() * w_b;
            }
            values[pattern.diag[i]] += diag;
        }
        let Some(sol) = pattern.solve(&values, &rhs) else { break };
        let mut moved = 0.0f32;
        for i in 0..n {
            let p = sol[i].as_vec3();
            moved = moved.max(p.distance(x[i]));
            x[i] = p;
        }
        if moved < cfg.tolerance_mm && (w_lap - w_end).abs() <= 1e-9 * w_end.max(1.0) {
            break;
        }
    }
    x
}

/// Boundary edges (as sorted pairs) and boundary-vertex flags of a mesh.
fn boundary_features(mesh: &TriMesh) -> (HashSet<[u32; 2]>, Vec<bool>) {
    let mut count: HashMap<[u32; 2], u32> = HashMap::new();
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry([a.min(b), a.max(b)]).or_default() += 1;
        }
    }
    let edges: HashSet<[u32; 2]> = count.into_iter().filter(|&(_, c)| c == 1).map(|(e, _)| e).collect();
    let mut vert = vec![false; mesh.num_vertices()];
    for e in &edges {
        vert[e[0] as usize] = true;
        vert[e[1] as usize] = true;
    }
    (edges, vert)
}

/// Whether a closest point (face, barycentrics) lies on a boundary edge or boundary vertex.
fn on_boundary(f: [u32; 3], bary: [f32; 3], edges: &HashSet<[u32; 2]>, vert: &[bool]) -> bool {
    const TOL: f32 = 1e-4;
    let zero: Vec<usize> = (0..3).filter(|&k| bary[k] <= TOL).collect();
    match zero.len() {
        0 => false,
        1 => {
            let k = zero[0];
            let (a, b) = (f[(k + 1) % 3], f[(k + 2) % 3]);
            edges.contains(&[a.min(b), a.max(b)])
        }
        _ => {
            let k = (0..3).max_by(|&a, &b| bary[a].total_cmp(&bary[b])).unwrap();
            vert[f[k] as usize]
        }
    }
}

/// A symmetric sparsity pattern (from a structurally symmetric CSR matrix, which is then also its
/// own CSC), with its symbolic Cholesky factorisation.
struct SymPattern {
    n: usize,
    structure: SymbolicSparseColMat<usize>,
    symbolic: Option<SymbolicLlt<usize>>,
    /// Per column: index of the diagonal entry in the value array.
    diag: Vec<usize>,
}

impl SymPattern {
    fn new(a: &geometry::sparse::CsrMatrix) -> Self {
        let n = a.rows;
        let row_idx: Vec<usize> = a.indices.iter().map(|&i| i as usize).collect();
        let diag = (0..n)
            .map(|c| {
                (a.offsets[c]..a.offsets[c + 1]).find(|&k| a.indices[k] as usize == c).expect("diagonal entry present")
            })
            .collect();
        let structure = SymbolicSparseColMat::new_checked(n, n, a.offsets.clone(), None, row_idx);
        let symbolic = SymbolicLlt::try_new(structure.as_ref(), Side::Lower).ok();
        Self { n, structure, symbolic, diag }
    }

    /// Solves `A x = b` for the matrix with this pattern and `values` (3 right-hand sides).
    /// `None` when the factorisation fails (not positive definite).
    fn solve(&self, values: &[f64], b: &[DVec3]) -> Option<Vec<DVec3>> {
        let symbolic = self.symbolic.clone()?;
        let mat = SparseColMatRef::new(self.structure.as_ref(), values);
        let llt = Llt::try_new_with_symbolic(symbolic, mat, Side::Lower).ok()?;
        let mut rhs = Mat::from_fn(self.n, 3, |i, j| b[i][j]);
        llt.solve_in_place(rhs.as_mut());
        let out: Vec<DVec3> = (0..self.n).map(|i| DVec3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)])).collect();
        out.iter().all(|v| v.is_finite()).then_some(out)
    }
}

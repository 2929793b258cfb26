//! Stage 5: boundary-aware non-rigid ICP.

use super::loops::{closest_on_polyline, match_loops};
use super::*;
use faer::Mat;
use faer::Side;
use faer::prelude::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use geometry::mesh::TriMesh;
use geometry::spatial::TriangleBvh;
use glam::{DVec3, Vec3};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};

/// Boundary-aware non-rigid ICP of the module doc, from `init` (e.g. [`biharmonic_init`]'s
/// output) towards `target`, whose boundary loops are `target_loops`. Returns the registered
/// positions in the template's topology.
///
/// One ICP loop (~110 lines): the correspondences, the trimmed weights and the factorised system
/// of an iteration share the iterate.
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
pub(super) struct SymPattern {
    pub(super) n: usize,
    pub(super) structure: SymbolicSparseColMat<usize>,
    pub(super) symbolic: Option<SymbolicLlt<usize>>,
    /// Per column: index of the diagonal entry in the value array.
    pub(super) diag: Vec<usize>,
}

impl SymPattern {
    pub(super) fn new(a: &geometry::sparse::CsrMatrix) -> Self {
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
    pub(super) fn solve(&self, values: &[f64], b: &[DVec3]) -> Option<Vec<DVec3>> {
        let symbolic = self.symbolic.clone()?;
        let mat = SparseColMatRef::new(self.structure.as_ref(), values);
        let llt = Llt::try_new_with_symbolic(symbolic, mat, Side::Lower).ok()?;
        let mut rhs = Mat::from_fn(self.n, 3, |i, j| b[i][j]);
        llt.solve_in_place(rhs.as_mut());
        let out: Vec<DVec3> = (0..self.n).map(|i| DVec3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)])).collect();
        out.iter().all(|v| v.is_finite()).then_some(out)
    }
}

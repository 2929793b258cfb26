//! The per-vertex offsets of stage 1 (see the parent module's notes): non-rigid ICP on the
//! skinned surface with a Laplacian-regularised solve.

use super::{FrameObservation, TrackingConfig};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Mat, Side};
use geometry::mesh::TriMesh;
use geometry::sparse::CsrMatrix;
use geometry::spatial::PointKdTree;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Smoothness-regularised per-vertex least squares on a fixed topology, the discretisation of
/// `∫ m |x − b|² dA + ℓ⁴ ∫ (Δx)² dA + ε ∫ |x|² dA`: with the cotangent Laplacian `C` of the
/// current surface and its barycentric vertex areas `A`, the matrix is
/// `diag(A m) + ℓ⁴ Cᵀ A⁻¹ C + ε diag(A)` (the same for x, y and z). `ℓ` is a length (mm):
/// deformations much wider than ℓ pass, much narrower ones are smoothed out. The cotangent
/// Laplacian is exact (zero) on linear fields, so smooth offsets cost nothing on an irregular
/// mesh, and area weighting makes the result independent of the tessellation density. The
/// sparsity pattern (edges + diagonal, squared) is the topology's, so one symbolic Cholesky
/// analysis serves every surface and frame.
pub(super) struct LaplacianSolver {
    n: usize,
    /// The Laplacian's pattern (CSR: `offsets`, `indices`), diagonal included.
    l_offsets: Vec<usize>,
    l_indices: Vec<u32>,
    /// `CᵀA⁻¹C`'s pattern (symmetric: its CSR is its CSC) and where each diagonal sits.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    diag: Vec<usize>,
    /// For Laplacian row r and entries (a, b) of it, in order: the position of (a, b) in the
    /// product's values.
    scatter: Vec<u32>,
    faces: Vec<[u32; 3]>,
    symbolic: Option<SymbolicLlt<usize>>,
}

/// The surface-dependent part of a [`LaplacianSolver`] system.
pub(super) struct SurfaceOperator {
    /// `CᵀA⁻¹C` values (in the solver's pattern), scaled by the mean vertex area.
    ctc: Vec<f64>,
    /// Vertex areas over their mean.
    area: Vec<f64>,
}

impl LaplacianSolver {
    pub(super) fn new(mesh: &TriMesh) -> Self {
        let n = mesh.num_vertices();
        // The Laplacian's pattern: the edges plus every diagonal (isolated vertices have none).
        let l = mesh.cotangent_laplacian();
        let mut tl: Vec<(u32, u32, f64)> = (0..n as u32).map(|i| (i, i, 0.0)).collect();
        for r in 0..n {
            tl.extend(l.row(r).map(|(c, v)| (r as u32, c as u32, v)));
        }
        let pattern = CsrMatrix::from_triplets(n, n, tl);
        let (l_offsets, l_indices) = (pattern.offsets, pattern.indices);
        let mut t: Vec<(u32, u32, f64)> = Vec::new();
        for r in 0..n {
            let row = &l_indices[l_offsets[r]..l_offsets[r + 1]];
            for &a in row {
                for &b in row {
                    t.push((a, b, 0.0));
                }
            }
        }
        let ctc = CsrMatrix::from_triplets(n, n, t);
        let find = |a: usize, b: u32| {
            ctc.offsets[a]
                + ctc.indices[ctc.offsets[a]..ctc.offsets[a + 1]].binary_search(&b).expect("entry of the pattern")
        };
        let mut scatter = Vec::new();
        for r in 0..n {
            let row = &l_indices[l_offsets[r]..l_offsets[r + 1]];
            for &a in row {
                for &b in row {
                    scatter.push(find(a as usize, b) as u32);
                }
            }
        }
        let diag = (0..n).map(|r| find(r, r as u32)).collect();
        let col_ptr = ctc.offsets.clone();
        let row_idx: Vec<usize> = ctc.indices.iter().map(|&c| c as usize).collect();
        let symbolic = if n == 0 {
            None
        } else {
            let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
            SymbolicLlt::try_new(sym, Side::Lower).ok()
        };
        LaplacianSolver {
            n,
            l_offsets,
            l_indices,
            col_ptr,
            row_idx,
            diag,
            scatter,
            faces: mesh.faces.clone(),
            symbolic,
        }
    }

    /// The operator of the surface with these vertex positions (the solver's topology).
    pub(super) fn operator(&self, positions: &[Vec3]) -> SurfaceOperator {
        assert_eq!(positions.len(), self.n);
        let mesh = TriMesh::new(positions.to_vec(), self.faces.clone());
        let mut area = vec![0.0f64; self.n];
        for (f, fnrm) in self.faces.iter().zip(mesh.face_normals()) {
            for &i in f {
                area[i as usize] += fnrm.length() as f64 / 6.0;
            }
        }
        let mean_area = (area.iter().sum::<f64>() / self.n.max(1) as f64).max(1e-12);
        area.iter_mut().for_each(|a| *a = (*a / mean_area).max(1e-3));
        let l = mesh.cotangent_laplacian();
        let mut ctc = vec![0.0; self.row_idx.len()];
        let mut k = 0;
        for (r, a) in area.iter().enumerate() {
            let cols = &self.l_indices[self.l_offsets[r]..self.l_offsets[r + 1]];
            // Row r of C in the solver's pattern (absent entries are zero).
            let vals: Vec<f64> = cols.iter().map(|&c| l.get(r, c as usize)).collect();
            // (C x)_r ≈ A_r Δx, so ∫ (Δx)² dA ≈ Σ (C x)_r² / A_r; over the whole energy's
            // normalisation by Ā that is Σ (C x)_r² / (a_r Ā²) with a_r = A_r / Ā.
            let w = 1.0 / (a * mean_area * mean_area);
            for &va in &vals {
                for &vb in &vals {
                    ctc[self.scatter[k] as usize] += w * va * vb;
                    k += 1;
                }
            }
        }
        SurfaceOperator { ctc, area }
    }

    /// The minimiser for data weights `m`, targets `b` (per vertex), smoothing length `ell`
    /// (mm) and damping `eps`.
    pub(super) fn solve(&self, op: &SurfaceOperator, m: &[f64], b: &[DVec3], ell: f64, eps: f64) -> Vec<DVec3> {
        assert_eq!(m.len(), self.n);
        let Some(symbolic) = &self.symbolic else { return Vec::new() };
        let lambda = ell.powi(4);
        let mut values: Vec<f64> = op.ctc.iter().map(|v| v * lambda).collect();
        for (i, &d) in self.diag.iter().enumerate() {
            values[d] += op.area[i] * (m[i] + eps.max(1e-9));
        }
        let mat = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx),
            &values,
        );
        let llt = Llt::try_new_with_symbolic(symbolic.clone(), mat, Side::Lower)
            .expect("the regularised system is positive definite");
        let mut rhs = Mat::<f64>::from_fn(self.n, 3, |i, c| op.area[i] * m[i] * b[i][c]);
        llt.solve_in_place(rhs.as_mut());
        (0..self.n).map(|i| DVec3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)])).collect()
    }
}

/// Per-frame vertex offsets (mm) on top of the skinned mesh, by non-rigid ICP to the scan with
/// Laplacian regularisation (see the module notes). Zero offsets for an empty scan.
pub fn fit_offsets(skinned: &TriMesh, obs: &FrameObservation, cfg: &TrackingConfig) -> Vec<Vec3> {
    let solver = LaplacianSolver::new(skinned);
    let tree = PointKdTree::new(obs.scan_points);
    fit_offsets_with(&solver, &tree, skinned, obs, cfg)
}

pub(super) fn fit_offsets_with(
    solver: &LaplacianSolver,
    tree: &PointKdTree,
    skinned: &TriMesh,
    obs: &FrameObservation,
    cfg: &TrackingConfig,
) -> Vec<Vec3> {
    let n = skinned.num_vertices();
    let mut d = vec![DVec3::ZERO; n];
    if tree.is_empty() || n == 0 {
        return vec![Vec3::ZERO; n];
    }
    let beta = cfg.offset_tangential_weight as f64;
    let min_cos = cfg.normal_min_cos;
    let max_tangential = cfg.offset_max_tangential_mm as f64;
    // The regulariser's operator is that of the skinned surface, fixed over the iterations.
    let op = solver.operator(&skinned.positions);
    for it in 0..cfg.offset_iterations {
        let cur: Vec<Vec3> = skinned.positions.iter().zip(&d).map(|(s, d)| *s + d.as_vec3()).collect();
        let normals = TriMesh::new(cur.clone(), skinned.faces.clone()).vertex_normals();
        let nn = tree.nearest_many(&cur);
        // (vertex, |point-to-plane residual|, displacement to the target)
        let mut pairs: Vec<(usize, f64, DVec3)> = nn
            .par_iter()
            .enumerate()
            .filter_map(|(v, hit)| {
                let (i, dist) = (*hit)?;
                if dist > cfg.offset_max_distance_mm {
                    return None;
                }
                let nv = normals[v];
                let normal = match obs.normal(i as usize) {
                    Some(ns) if ns.dot(nv) < min_cos => return None,
                    Some(ns) => ns,
                    None if nv == Vec3::ZERO => return None,
                    None => nv,
                }
                .as_dvec3();
                let gap = (obs.scan_points[i as usize] - cur[v]).as_dvec3();
                let along = normal.dot(gap);
                // A match far along the surface is a vertex at a hole's rim reaching across it.
                if (gap - normal * along).length() > max_tangential {
                    return None;
                }
                Some((v, along.abs(), normal * along + (gap - normal * along) * beta))
            })
            .collect();
        // Trimming starts on the second iteration, once the first solve has explained the real
        // deformation: what is left far off then is a wrong match, not a bulge.
        let trim = cfg.offset_trim_fraction.clamp(0.0, 1.0) as f64;
        if it > 0 && trim > 0.0 && pairs.len() > 1 {
            let keep = ((pairs.len() as f64) * (1.0 - trim)).ceil() as usize;
            let nth = keep.min(pairs.len() - 1);
            pairs.select_nth_unstable_by(nth, |a, b| a.1.total_cmp(&b.1));
            pairs.truncate(keep);
        }
        let mut m = vec![0.0; n];
        let mut b = vec![DVec3::ZERO; n];
        for (v, _, step) in pairs {
            m[v] = 1.0;
            b[v] = d[v] + step;
        }
        d = solver.solve(&op, &m, &b, cfg.offset_smoothing_mm as f64, cfg.offset_damping as f64);
    }
    d.iter().map(|v| v.as_vec3()).collect()
}

//! The Gauss–Newton solver of the inner-layer energies (Eq. 1 and Eq. 5–8 of the parent
//! module): the block sparsity pattern, the linearised distance terms and the iteration.

use super::{InnerConfig, LinearSolver, SolveReport};
use faer::Side;
use faer::prelude::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use geometry::mesh::TriMesh;
use geometry::spatial::TriangleBvh;
use glam::{DMat3, DVec3, Vec3};
use rayon::prelude::*;

/// Symmetric block sparsity of the 3N × 3N normal equations (3 × 3 blocks), the lower-triangle
/// CSC layout faer factorises, and its symbolic Cholesky factorisation (made on the first
/// Cholesky solve: the conjugate-gradient path never needs it).
pub(super) struct Pattern {
    n: usize,
    /// Block row a holds blocks `row_start[a]..row_start[a + 1]`, columns `cols` ascending.
    row_start: Vec<usize>,
    pub(super) cols: Vec<u32>,
    /// Block index of (a, a).
    pub(super) diag: Vec<usize>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Scalar lower entry → `block * 9 + 3 q + p` (the block of (column vertex, row vertex)).
    src: Vec<usize>,
    symbolic: std::sync::OnceLock<SymbolicLlt<usize>>,
}

impl Pattern {
    /// `pairs[a]`: vertices coupled to a (made symmetric; the diagonal and every face's vertex
    /// pairs are added).
    pub(super) fn new(mesh: &TriMesh, mut pairs: Vec<Vec<u32>>) -> Self {
        let n = mesh.num_vertices();
        for f in &mesh.faces {
            for &a in f {
                pairs[a as usize].extend_from_slice(f);
            }
        }
        for (a, p) in pairs.iter_mut().enumerate() {
            p.push(a as u32);
        }
        // Symmetrise.
        let extra: Vec<(u32, u32)> =
            pairs.iter().enumerate().flat_map(|(a, p)| p.iter().map(move |&b| (b, a as u32))).collect();
        for (b, a) in extra {
            pairs[b as usize].push(a);
        }
        let mut row_start = vec![0usize];
        let mut cols = Vec::new();
        let mut diag = Vec::with_capacity(n);
        for (a, p) in pairs.iter_mut().enumerate() {
            p.sort_unstable();
            p.dedup();
            diag.push(cols.len() + p.binary_search(&(a as u32)).unwrap());
            cols.extend_from_slice(p);
            row_start.push(cols.len());
        }
        // Lower triangle, column c = 3b + q, rows r = 3a + p >= c, from block row b (symmetry).
        let mut col_ptr = vec![0usize];
        let mut row_idx = Vec::new();
        let mut src = Vec::new();
        for b in 0..n {
            for q in 0..3 {
                for (k, &a) in cols.iter().enumerate().take(row_start[b + 1]).skip(row_start[b]) {
                    let a = a as usize;
                    if a < b {
                        continue;
                    }
                    for p in if a == b { q..3 } else { 0..3 } {
                        row_idx.push(3 * a + p);
                        src.push(k * 9 + 3 * q + p);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        Pattern { n, row_start, cols, diag, col_ptr, row_idx, src, symbolic: std::sync::OnceLock::new() }
    }

    fn symbolic(&self) -> &SymbolicLlt<usize> {
        self.symbolic.get_or_init(|| {
            let n3 = 3 * self.n;
            let sym = SymbolicSparseColMatRef::new_checked(n3, n3, &self.col_ptr, None, &self.row_idx);
            SymbolicLlt::try_new(sym, Side::Lower).expect("symbolic Cholesky of the inner-layer system")
        })
    }

    /// `H x` for the block matrix `blocks` on the pattern (block k of row a: `H[3a + p, 3 cols[k] + q]`
    /// at `3 p + q`), into `out`; rows in parallel, each summed in a fixed order.
    fn block_mul(&self, blocks: &[[f64; 9]], x: &[f64], out: &mut [f64]) {
        out.par_chunks_mut(3).enumerate().for_each(|(a, o)| {
            let mut acc = [0.0f64; 3];
            for k in self.row_start[a]..self.row_start[a + 1] {
                let (b, blk) = (self.cols[k] as usize, &blocks[k]);
                let xb = &x[3 * b..3 * b + 3];
                for p in 0..3 {
                    acc[p] += blk[3 * p] * xb[0] + blk[3 * p + 1] * xb[1] + blk[3 * p + 2] * xb[2];
                }
            }
            o.copy_from_slice(&acc);
        });
    }

    pub(super) fn block(&self, a: usize, b: usize) -> usize {
        let r = self.row_start[a]..self.row_start[a + 1];
        r.start + self.cols[r].binary_search(&(b as u32)).expect("pair in the sparsity pattern")
    }

    /// `K x` for a scalar matrix on the pattern (one value per block), applied per coordinate.
    pub(super) fn mul(&self, k: &[f64], x: &[DVec3]) -> Vec<DVec3> {
        (0..self.n)
            .map(|a| (self.row_start[a]..self.row_start[a + 1]).map(|i| x[self.cols[i] as usize] * k[i]).sum())
            .collect()
    }
}

/// The quadratic part `Xᵀ (K ⊗ I₃) X − 2 Bᵀ X` (coupling and Laplacian), K on the pattern.
pub(super) struct Regulariser {
    pub(super) k: Vec<f64>,
    pub(super) b: Vec<DVec3>,
}

/// The signed-distance terms: per target `always · (d − offset)²` plus `hinge · (d − offset)²`
/// where `d < offset` for clothing targets, `vis · d²` for the others.
pub(super) struct DistanceTerms<'a> {
    pub(super) targets: &'a [Vec3],
    pub(super) labels: &'a [bool],
    /// Targets that take no part (see [`InnerConfig::unobserved_mm`]).
    pub(super) ignored: Option<&'a [bool]>,
    pub(super) offset: f64,
    pub(super) always: f64,
    pub(super) hinge: f64,
    pub(super) vis: f64,
}

/// One linearised distance term: residual `c + Σ_k h_k · y_k` (`d − offset` to first order).
#[derive(Clone)]
pub(super) struct Linearised {
    face: u32,
    corners: [u32; 3],
    h: [DVec3; 3],
    c: f64,
    /// The exactly measured `d − offset` at the current iterate.
    residual: f64,
}

impl Linearised {
    pub(super) fn eval(&self, y: &[DVec3]) -> f64 {
        self.c + (0..3).map(|i| self.h[i].dot(y[self.corners[i] as usize])).sum::<f64>()
    }
}

/// Most halvings of one Gauss–Newton step by the descent check.
pub(super) const MAX_HALVINGS: usize = 6;

/// The energy at an iterate, with the hinge part apart so that it can be re-weighted.
pub(super) struct EnergyParts {
    /// Coupling and Laplacian, `Yᵀ(K ⊗ I)Y − 2BᵀY` (up to a constant).
    reg: f64,
    /// `always · r²` (clothing) plus `vis · r²` (the rest).
    plain: f64,
    /// `Σ min{0, r}²` over clothing targets against the inner layer's clothing region, to be
    /// multiplied by the (continued) hinge weight.
    hinge: f64,
    /// The same against the rest of the inner layer, times the fixed `w_out`.
    hinge_fixed: f64,
}

impl EnergyParts {
    pub(super) fn new(
        pattern: &Pattern,
        reg: &Regulariser,
        terms: &DistanceTerms,
        lin: &[Option<Linearised>],
        outlier: &[bool],
        y: &[DVec3],
    ) -> Self {
        let ky = pattern.mul(&reg.k, y);
        let reg = y.iter().zip(&ky).zip(&reg.b).map(|((y, k), b)| y.dot(*k) - 2.0 * y.dot(*b)).sum();
        let (mut plain, mut hinge, mut hinge_fixed) = (0.0, 0.0, 0.0);
        for ((l, &clothing), &out) in lin.iter().zip(terms.labels).zip(outlier) {
            let Some(l) = l else { continue };
            let r2 = l.residual * l.residual;
            if clothing {
                plain += terms.always * r2;
                if l.residual < 0.0 {
                    match continued(terms, l, out) {
                        true => hinge += r2,
                        false => hinge_fixed += terms.hinge * r2,
                    }
                }
            } else {
                plain += terms.vis * r2;
            }
        }
        EnergyParts { reg, plain, hinge, hinge_fixed }
    }

    pub(super) fn total(&self, hinge_weight: f64) -> f64 {
        self.reg + self.plain + hinge_weight * self.hinge + self.hinge_fixed
    }
}

/// Whether a clothing target's hinge takes part in the `enforce_out` continuation: its closest
/// point lies on the inner layer's own clothing region (a face with a clothing corner — the
/// labels are per vertex of the shared topology). A clothing vertex against a visible part
/// (the garment touching an arm) keeps the paper's `w_out`, so the observed arm is not crushed.
pub(super) fn continued(terms: &DistanceTerms, l: &Linearised, outlier: bool) -> bool {
    !outlier && l.corners.iter().any(|&k| terms.labels[k as usize])
}

/// A hinge that held a vertex (its linearised residual stayed negative: it was pushing) stays on
/// while the vertex is within this band (mm) above its offset, so that a vertex pinned at the
/// offset is not released by second-order changes of the closest point and sprung back.
pub(super) const HINGE_BAND_MM: f64 = 0.5;

/// Hinge planes remembered per clothing target. Above a concave valley of the inner layer a
/// clothing vertex sits on the medial axis of the distance field, and its closest point
/// alternates between the two sides from one iteration to the next; constraining only the
/// current side zig-zags. A plane (face, barycentrics, normal) that held the vertex stays a
/// constraint while it still holds it.
pub(super) const HELD_PLANES: usize = 3;

/// Adds `w (c + h·Y)²` to the normal equations (`H += w h hᵀ`, `rhs −= w h c`).
pub(super) fn add_term(pattern: &Pattern, blocks: &mut [[f64; 9]], rhs: &mut [f64], l: &Linearised, w: f64) {
    if w == 0.0 {
        return;
    }
    for i in 0..3 {
        let a = l.corners[i] as usize;
        let g = l.h[i] * (-w * l.c);
        rhs[3 * a] += g.x;
        rhs[3 * a + 1] += g.y;
        rhs[3 * a + 2] += g.z;
        for j in 0..3 {
            let blk = &mut blocks[pattern.block(a, l.corners[j] as usize)];
            let (hi, hj) = (l.h[i], l.h[j]);
            for p in 0..3 {
                for q in 0..3 {
                    blk[3 * p + q] += w * hi[p] * hj[q];
                }
            }
        }
    }
}

/// Closest point of `v` on the current surface, linearised (see the module notes).
pub(super) fn linearise(
    bvh: &TriangleBvh,
    mesh: &TriMesh,
    skin: Option<&[(DMat3, DVec3)]>,
    v: Vec3,
    offset: f64,
) -> Option<Linearised> {
    let (d, hit) = bvh.signed_distance(v)?;
    let f = mesh.faces[hit.face as usize];
    let corners = f.map(|k| mesh.positions[k as usize].as_dvec3());
    let v = v.as_dvec3();
    let dir = v - hit.point.as_dvec3();
    let n = if dir.length() > 1e-6 {
        dir.normalize() * if d < 0.0 { -1.0 } else { 1.0 }
    } else {
        (corners[1] - corners[0]).cross(corners[2] - corners[0]).try_normalize()?
    };
    let mut c = n.dot(v) - offset;
    let mut h = [DVec3::ZERO; 3];
    for i in 0..3 {
        let b = hit.bary[i] as f64;
        let (a, t) = skin.map_or((DMat3::IDENTITY, DVec3::ZERO), |s| s[f[i] as usize]);
        c -= b * n.dot(t);
        h[i] = -(a.transpose() * n) * b;
    }
    Some(Linearised { face: hit.face, corners: f, h, c, residual: n.dot(dir) - offset })
}

/// Levenberg–Marquardt on the inner layer's energy with the E_out penalty continuation. One
/// loop of ~130 lines on purpose: the step, its halvings, the damping and the continuation share
/// the iterate, its mesh and tree, and the held hinge planes (the parts that do not are
/// [`record_violations`] and [`normal_equations`]).
pub(super) fn solve(
    pattern: &Pattern,
    faces: &[[u32; 3]],
    reg: &Regulariser,
    skin: Option<&[(DMat3, DVec3)]>,
    terms: &DistanceTerms,
    mut y: Vec<DVec3>,
    cfg: &InnerConfig,
) -> (Vec<DVec3>, SolveReport) {
    let n = pattern.n;
    let posed = |y: &[DVec3]| -> Vec<Vec3> {
        match skin {
            Some(s) => y.iter().zip(s).map(|(p, (a, t))| (*a * *p + *t).as_vec3()).collect(),
            None => y.iter().map(|p| p.as_vec3()).collect(),
        }
    };
    let mut mesh = TriMesh::new(posed(&y), faces.to_vec());
    let mut bvh = TriangleBvh::new(&mesh);
    let mut hinge = terms.hinge;
    let mut report = SolveReport::default();
    // Levenberg–Marquardt: the damping grows when no halving of a step descends.
    let mut lambda = cfg.damping as f64;
    let mut blocks = vec![[0.0f64; 9]; pattern.cols.len()];
    let mut values = vec![0.0f64; pattern.src.len()];
    let mut rhs = vec![0.0f64; 3 * n];
    // Per clothing target: the hinge planes that held it in the last solve (see HELD_PLANES).
    let mut held: Vec<Vec<Linearised>> = vec![Vec::new(); terms.targets.len()];
    // The last accepted iterate and its energy parts; halvings of the current step.
    let mut accepted: Option<(Vec<DVec3>, EnergyParts)> = None;
    let mut halvings = 0;
    let mut it = 0;
    // Clothing targets left out of the continuation (see `InnerConfig::out_outlier_mm`).
    let mut outlier = vec![false; terms.targets.len()];
    loop {
        let lin: Vec<Option<Linearised>> = (0..terms.targets.len())
            .into_par_iter()
            .map(|j| {
                let offset = if terms.labels[j] { terms.offset } else { 0.0 };
                match terms.ignored.is_some_and(|m| m[j]) {
                    true => None,
                    false => linearise(&bvh, &mesh, skin, terms.targets[j], offset),
                }
            })
            .collect();
        if accepted.is_none() && cfg.enforce_out {
            for ((o, l), &clothing) in outlier.iter_mut().zip(&lin).zip(terms.labels) {
                *o = clothing && l.as_ref().is_some_and(|l| l.residual < -(cfg.out_outlier_mm as f64));
            }
        }
        let parts = EnergyParts::new(pattern, reg, terms, &lin, &outlier, &y);
        // Monotone descent of the true energy: a step that raised it is halved (at most
        // MAX_HALVINGS times), which damps the closest-point switching of folded regions; if
        // even the smallest step raises it, the last accepted iterate is the answer.
        if let Some((prev, prev_parts)) = &accepted
            && parts.total(hinge) > prev_parts.total(hinge) + 1e-12 * prev_parts.total(hinge).abs()
        {
            if halvings >= MAX_HALVINGS {
                // No descent along this step: back to the accepted iterate with 100× the damping
                // (shorter, more gradient-like steps); give up past 10⁸ × the configured damping.
                y.clone_from(prev);
                mesh.positions = posed(&y);
                bvh.refit(&mesh.positions);
                halvings = 0;
                lambda *= 100.0;
                if lambda > cfg.damping as f64 * 1e8 || it >= cfg.iterations {
                    report.last_step_mm = 0.0;
                    break;
                }
                // Not a converged step: the iterate did not move because the step was undone.
                report.last_step_mm = f32::INFINITY;
                continue;
            }
            halvings += 1;
            let mut step = 0.0f64;
            for (p, q) in y.iter_mut().zip(prev) {
                *p = *q + (*p - *q) * 0.5;
                step = step.max((*p - *q).length());
            }
            report.last_step_mm = step as f32;
            mesh.positions = posed(&y);
            bvh.refit(&mesh.positions);
            continue;
        }
        halvings = 0;
        lambda = (lambda / 10.0).max(cfg.damping as f64);
        accepted = Some((y.clone(), parts));
        // E_out at the current iterate.
        let worst_continued = record_violations(&mut report, terms, &lin, &outlier, hinge);
        // Penalty continuation: grow w_out while E_out is violated (with `enforce_out`).
        let can_grow =
            cfg.enforce_out && worst_continued > cfg.out_tolerance_mm as f64 && hinge < cfg.out_max_weight as f64;
        if it > 0 && report.last_step_mm < cfg.tolerance_mm && !can_grow {
            report.converged = true;
            break;
        }
        if it >= cfg.iterations {
            break;
        }
        if can_grow && it > 0 {
            hinge = (hinge * cfg.out_growth as f64).min(cfg.out_max_weight as f64);
            report.out_weight = hinge as f32;
        }
        let (mut extra, active) =
            normal_equations(pattern, reg, terms, &lin, &held, &outlier, &y, lambda, hinge, &mut blocks, &mut rhs);
        let x = linear_solve(pattern, &blocks, &mut values, &rhs, &y, cfg, &mut report);
        let mut step = 0.0f64;
        for (a, p) in y.iter_mut().enumerate() {
            let new = DVec3::new(x[3 * a], x[3 * a + 1], x[3 * a + 2]);
            step = step.max((new - *p).length());
            *p = new;
        }
        // A hinge that is on and still violated on the linear model is holding its vertex.
        for (j, h) in held.iter_mut().enumerate() {
            h.clear();
            if let Some(l) = lin[j].as_ref().filter(|l| active[j] && l.eval(&y) < 0.0) {
                h.push(l.clone());
            }
            h.extend(extra[j].drain(..).filter(|e| e.eval(&y) < 0.0));
            h.truncate(HELD_PLANES);
        }
        it += 1;
        report.iterations = it;
        report.last_step_mm = step as f32;
        mesh.positions = posed(&y);
        bvh.refit(&mesh.positions);
    }
    (y, report)
}

/// The solution of one step's normal equations `H x = rhs` (`blocks` on `pattern`): by the sparse
/// Cholesky factorisation, or by conjugate gradients preconditioned with the inverse 3 × 3
/// diagonal blocks and started from the current iterate `y` (the step's solution is near it),
/// until the residual is under `cfg.cg_tolerance` × ‖rhs‖; a run that does not get there within
/// `cfg.cg_max_iterations` falls back to the factorisation (counted in the report). Every sum
/// is taken in a fixed order, so a solve does not depend on the number of threads.
fn linear_solve(
    pattern: &Pattern,
    blocks: &[[f64; 9]],
    values: &mut [f64],
    rhs: &[f64],
    y: &[DVec3],
    cfg: &InnerConfig,
    report: &mut SolveReport,
) -> Vec<f64> {
    let n3 = 3 * pattern.n;
    if cfg.linear_solver == LinearSolver::ConjugateGradient {
        let x0: Vec<f64> = y.iter().flat_map(|p| p.to_array()).collect();
        let (x, iterations) =
            conjugate_gradient(pattern, blocks, rhs, x0, cfg.cg_tolerance as f64, cfg.cg_max_iterations);
        report.linear_iterations += iterations;
        match x {
            Some(x) => return x,
            None => report.linear_fallbacks += 1,
        }
    }
    values.par_iter_mut().zip(&pattern.src).for_each(|(v, &s)| *v = blocks[s / 9][s % 9]);
    let sym = SymbolicSparseColMatRef::new_checked(n3, n3, &pattern.col_ptr, None, &pattern.row_idx);
    let llt = Llt::try_new_with_symbolic(pattern.symbolic().clone(), SparseColMatRef::new(sym, values), Side::Lower)
        .expect("inner-layer normal equations are positive definite");
    let mut x = rhs.to_vec();
    llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(&mut x, n3, 1));
    x
}

/// `Σ a_i b_i` over fixed chunks summed in order (the same value on any number of threads).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let parts: Vec<f64> =
        a.par_chunks(4096).zip(b.par_chunks(4096)).map(|(a, b)| a.iter().zip(b).map(|(x, y)| x * y).sum()).collect();
    parts.iter().sum()
}

/// Preconditioned conjugate gradients on `H x = rhs` from `x` (see [`linear_solve`]): the
/// solution when the residual reached `tolerance` × ‖rhs‖ within `max_iterations`, and the
/// iterations run.
fn conjugate_gradient(
    pattern: &Pattern,
    blocks: &[[f64; 9]],
    rhs: &[f64],
    mut x: Vec<f64>,
    tolerance: f64,
    max_iterations: usize,
) -> (Option<Vec<f64>>, usize) {
    let n3 = rhs.len();
    // Block-Jacobi preconditioner: the inverse of each vertex's 3 × 3 diagonal block.
    let inv: Vec<DMat3> =
        pattern.diag.par_iter().map(|&k| DMat3::from_cols_array(&blocks[k]).transpose().inverse()).collect();
    let precondition = |r: &[f64], z: &mut [f64]| {
        z.par_chunks_mut(3).zip(r.par_chunks(3)).zip(&inv).for_each(|((z, r), m)| {
            z.copy_from_slice(&(*m * DVec3::from_slice(r)).to_array());
        });
    };
    let mut r = vec![0.0; n3];
    pattern.block_mul(blocks, &x, &mut r);
    r.par_iter_mut().zip(rhs).for_each(|(r, b)| *r = b - *r);
    let goal = tolerance * dot(rhs, rhs).sqrt();
    let mut z = vec![0.0; n3];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut hp = vec![0.0; n3];
    for it in 0..=max_iterations {
        if dot(&r, &r).sqrt() <= goal {
            return (Some(x), it);
        }
        if it == max_iterations {
            break;
        }
        pattern.block_mul(blocks, &p, &mut hp);
        let alpha = rz / dot(&p, &hp);
        if !alpha.is_finite() {
            break;
        }
        x.par_iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
        r.par_iter_mut().zip(&hp).for_each(|(r, h)| *r -= alpha * h);
        precondition(&r, &mut z);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        p.par_iter_mut().zip(&z).for_each(|(p, z)| *p = z + beta * *p);
    }
    (None, max_iterations)
}

/// Records E_out's state at the current iterate in `report` (the worst violation, the violating
/// count, the visible targets' mean distance, the hinge weight); returns the worst violation of
/// the continued targets.
fn record_violations(
    report: &mut SolveReport,
    terms: &DistanceTerms,
    lin: &[Option<Linearised>],
    outlier: &[bool],
    hinge: f64,
) -> f64 {
    let (mut worst, mut worst_continued, mut violating, mut vis_sum, mut vis_n) =
        (0.0f64, 0.0f64, 0usize, 0.0f64, 0usize);
    for (j, (l, &clothing)) in lin.iter().zip(terms.labels).enumerate() {
        let Some(l) = l else { continue };
        if clothing {
            worst = worst.max(-l.residual);
            if continued(terms, l, outlier[j]) {
                worst_continued = worst_continued.max(-l.residual);
            }
            violating += (l.residual < -1e-3) as usize;
        } else {
            vis_sum += l.residual.abs();
            vis_n += 1;
        }
    }
    report.max_violation_mm = worst.max(0.0) as f32;
    report.violating = violating;
    report.visible_mean_mm = (vis_sum / vis_n.max(1) as f64) as f32;
    report.out_weight = hinge as f32;
    worst_continued
}

/// The normal equations of one Gauss–Newton step into `blocks` / `rhs`:
/// `(K ⊗ I + λ I + Σ w h hᵀ) Y = B + λ Y_cur − Σ w h c`. The terms: every target's current
/// closest point (clothing ones with the hinge on where violated, or held last time and still
/// within the band) plus, for clothing targets, the planes that held them last time on other
/// faces. Returns those planes per target and which clothing targets' hinges are on.
#[allow(clippy::too_many_arguments)]
fn normal_equations(
    pattern: &Pattern,
    reg: &Regulariser,
    terms: &DistanceTerms,
    lin: &[Option<Linearised>],
    held: &[Vec<Linearised>],
    outlier: &[bool],
    y: &[DVec3],
    lambda: f64,
    hinge: f64,
    blocks: &mut [[f64; 9]],
    rhs: &mut [f64],
) -> (Vec<Vec<Linearised>>, Vec<bool>) {
    let n = pattern.n;
    blocks.par_iter_mut().zip(&reg.k).for_each(|(blk, &k)| *blk = [k, 0.0, 0.0, 0.0, k, 0.0, 0.0, 0.0, k]);
    for a in 0..n {
        let blk = &mut blocks[pattern.diag[a]];
        blk[0] += lambda;
        blk[4] += lambda;
        blk[8] += lambda;
        let r = reg.b[a] + y[a] * lambda;
        rhs[3 * a..3 * a + 3].copy_from_slice(&r.to_array());
    }
    let mut extra: Vec<Vec<Linearised>> = vec![Vec::new(); terms.targets.len()];
    let mut active = vec![false; terms.targets.len()];
    for (j, (l, &clothing)) in lin.iter().zip(terms.labels).enumerate() {
        let Some(l) = l else { continue };
        if !clothing {
            add_term(pattern, blocks, rhs, l, terms.vis);
            continue;
        }
        let was = held[j].iter().any(|h| h.face == l.face);
        active[j] = l.residual < 0.0 || (was && l.residual < HINGE_BAND_MM);
        let w_out = if continued(terms, l, outlier[j]) { hinge } else { terms.hinge };
        add_term(pattern, blocks, rhs, l, terms.always + if active[j] { w_out } else { 0.0 });
        for h in held[j].iter().filter(|h| h.face != l.face) {
            if h.eval(y) < HINGE_BAND_MM {
                add_term(pattern, blocks, rhs, h, if continued(terms, h, outlier[j]) { hinge } else { terms.hinge });
                extra[j].push(h.clone());
            }
        }
    }
    (extra, active)
}

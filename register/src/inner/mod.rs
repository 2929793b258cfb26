//! Inner-layer shape estimation (supplementary §1.4, Eq. 1–8): the cross-frame inner-layer
//! template `V^t` from the fused rest-pose tracked surfaces, then one rest-pose inner layer
//! `V_i^In` per frame whose posed surface stays under the upper clothing.
//!
//! # Energies
//!
//! `d(v, S)` is the signed distance from a point to a closed surface, positive outside
//! ([`TriangleBvh::signed_distance`](geometry::spatial::TriangleBvh::signed_distance)); `s_j = 1` marks an upper-clothing vertex.
//!
//! Template (Eq. 1–4), unknown `X = V^t` (rest pose, the body topology):
//! ```text
//! E^t = w_out Σ s_j min{0, d(v_j, X)}²  +  w_fit Σ s_j d(v_j, X)²  +  w_vis Σ (1 − s_j) d(v_j, X)²
//!     + w_cpl ‖X − V‖²  +  w_lpl ‖L (X − V)‖²          (v_j ∈ V^Fu, V the whole-body template)
//! ```
//! The Laplacian term is, by default, on the *offset* `X − V` ([`LaplacianTarget::Offset`]): it
//! penalises large Laplacian values of the change, so the template keeps the detail of `V` (face,
//! fingers) and only its deformation is smooth. [`LaplacianTarget::Shape`] is the literal reading
//! "large Laplacian values of `V^t`", `w_lpl ‖L X‖²`, which with `w_lpl = 10000` against
//! `w_cpl = 500` also smooths `V`'s own detail (BENCHMARKS.md, "measurements behind the design"). `L` is the uniform ("umbrella") Laplacian of the topology,
//! `(L x)_i = mean_{N(i)} x − x_i`, dimensionless, so the paper's mm weights apply as they are.
//!
//! Per frame (Eq. 5–8), unknown `Y = V_i^In` (rest pose), posed by LBS `W(Y, θ_i)`:
//! ```text
//! E^I = w_out Σ s_j min{0, d(v_j, W(Y, θ_i)) − ε}²  +  w_vis Σ (1 − s_j) d(v_j, W(Y, θ_i))²
//!     + w_cpl Σ_{edges (a,b)} ‖(y_a − y_b) − (t_a − t_b)‖²     (v_j ∈ V̂_i, t = V^t)
//! ```
//! **Sign of ε.** Eq. 6 as printed reads `min{0, d + ε}²`, which with `d` positive outside
//! would only penalise clothing vertices *more than* ε inside the inner layer — the opposite of
//! the text ("a minimum distance of ε = 10 mm that any vertex in the upper clothing should keep
//! away from the inner-layer shape", "strictly inside the upper clothing"). We implement the
//! text: every clothing vertex must be at least ε outside, `min{0, d − ε}²`.
//!
//! # Solver
//!
//! Iteratively re-linearised sparse least squares (Gauss–Newton with a small Levenberg–Marquardt
//! damping toward the current iterate, so the fixed point is unbiased and the per-frame system
//! stays positive definite even when the data terms vanish and edge coupling leaves a free
//! translation). Each iteration finds every target vertex's closest point on the current surface
//! (a [`TriangleBvh`](geometry::spatial::TriangleBvh) over it: face and barycentrics `b`) and linearises the signed distance
//! with the closest point's barycentrics held fixed:
//! `d ≈ n · (v − Σ_k b_k (A_k y_k + t_k))`, where `A_k, t_k` are vertex k's blended skinning
//! transform (identity for the template) and `n` the unit direction from the closest point to
//! `v`, signed to point outward (the exact gradient of the distance; it equals the face normal
//! when the closest point is inside a face; the face normal is used when `v` lies on the
//! surface). The distance terms couple x, y and z through `n`, so the **full 3N × 3N** normal
//! equations are assembled (3 × 3 blocks on the coupling's sparsity pattern — the 2-ring of
//! `Lᵀ L` for the template, the 1-ring for the edge coupling, which contain every face's vertex
//! pairs) and solved by a sparse Cholesky factorisation (faer) or by conjugate gradients
//! ([`InnerConfig::linear_solver`]). The pattern and its symbolic factorisation (AMD ordering)
//! are computed once per template or once per sequence and reused by every iteration and frame.
//! The factor's fill-in makes the factorisation's work grow faster than the vertex count on a
//! surface mesh; conjugate gradients preconditioned by the vertices' 3 × 3 diagonal blocks and
//! started from the current iterate cost one sparse product per iteration, and their iteration
//! count is set by the system's conditioning — the coupling against the anchor, the damping and
//! the data terms — not by its size (a step that does not converge to
//! [`InnerConfig::cg_tolerance`] falls back to the factorisation). Iterations stop when no vertex moves more than
//! [`InnerConfig::tolerance_mm`].
//!
//! The hinges (E_out) are handled as an active set: a hinge is on where the current `d`
//! violates it, and stays on while its vertex is pinned within `HINGE_BAND_MM` (0.5 mm) of the bound
//! (otherwise second-order changes release a pinned vertex and it springs back). Planes that
//! held a vertex are remembered (up to `HELD_PLANES` = 3): above a concave valley (the spine's groove)
//! the closest point alternates between the two sides. A step that raises the true energy is
//! halved (at most `MAX_HALVINGS` = 6 times).
//!
//! # What the paper's weights do
//!
//! The energies are sums over ~13k vertices with lengths in mm, so per vertex `w_cpl = 500`
//! outweighs `w_out = 1` by 500×. For a clothing vertex that is `g` mm outside the template
//! and far from the region's boundary (where the Laplacian of a uniform shift vanishes), the
//! template moves toward it by `δ = w_fit g / (w_fit + w_cpl)` — 0.0012 mm for `g = 20`; a
//! clothing vertex `g` mm *inside* pushes it inward by only `δ = (w_out + w_fit) g /
//! (w_out + w_fit + w_cpl)`, 0.2 % of the violation (both held on a sphere by
//! `register/tests/inner.rs`). Per frame, a uniform inward offset `δ` of a region of curvature
//! radius `R` stretches each edge vector by about `δ h / R` (edge length `h`), so edge coupling
//! 500 against `w_out = 1` also leaves nearly all of an ε violation (BENCHMARKS.md, "measurements behind the design"). Hence with the
//! paper's weights literally applied the inner layer stays where `V` / `V^t` put it, and E_out
//! only nudges it. Note also that when `V` is the clothed single-layer surface, nothing in
//! Eq. 1–4 pulls `V^t` under the garment at any weight (E_out and E_fit are both satisfied on
//! the garment itself): the template lies under the clothing only as far as `V` does.
//!
//! **Anchor (not in the paper).** Edge coupling is a membrane: it keeps the shape of `V^t` but
//! not its place, so a push by E_out on a patch of the torso spreads over the whole region under
//! the clothing, anchored only where E_vis holds the visible skin. [`FrameWeights::anchor`]
//! adds `w_anc Σ_a ‖y_a − t_a‖²` (rest pose), which confines a push to a neighbourhood of about
//! `sqrt(w_cpl / w_anc)` edges (what it does on the default capture: BENCHMARKS.md, "measurements behind the design"). The
//! paper's value is 0 (the default here; the registration config sets 500).
//!
//! **Unobserved clothing (not in the paper).** Where no scan point lies near the registered
//! clothing layer (armpits, the inside of sleeves and elbows) its vertices were placed by the
//! non-rigid ICP's regulariser from the single-layer surface, whose skinning folds into the body
//! there, so they lie far from the true garment and mostly inside the true body's ε shell; pushed
//! by E_out they crushed the inner arms and flanks (BENCHMARKS.md, "measurements behind the design"). With [`InnerConfig::unobserved_mm`] they take no part in the solve;
//! [`keep_clear`] moves them out to ε afterwards (the clothing gives way where nothing
//! observed it), and with [`InnerConfig::clear_observed`] also the observed ones the solve left
//! closer than ε. [`InnerConfig::boundary_rings`] treats the clothing's boundary rings the same
//! way: the registration lays the hems, collar and cuffs where the single-layer surface meets
//! the skin, so E_out there pushed the visible skin at the garment's edge in by up to ε.
//!
//! [`InnerConfig::enforce_out`] (off by default) treats E_out as the constraint the text
//! describes: while the worst violation exceeds [`InnerConfig::out_tolerance_mm`], `w_out` is
//! multiplied by [`InnerConfig::out_growth`] each iteration (penalty continuation, capped at
//! [`InnerConfig::out_max_weight`]); every other weight keeps the paper's value. The
//! continuation applies to clothing vertices whose closest point is on the inner layer's own
//! clothing region; a clothing vertex against a visible part (garment touching an arm) keeps
//! the paper's `w_out`, so that observed skin is not pushed in (such contacts stay counted by
//! [`penetrating_vertices`]).

use geometry::lbs::skinning_transforms;
use geometry::mesh::TriMesh;
use geometry::rig::{Rig, SkinWeights};
use geometry::skeleton::{Pose, forward_kinematics};
use glam::{DMat3, DVec3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

mod clearance;
mod solver;

pub use clearance::{keep_clear, penetrating_vertices, within_epsilon};
use solver::{DistanceTerms, Pattern, Regulariser, solve};

/// Weights of the template energy, Eq. 1 (lengths in mm, sums over vertices).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TemplateWeights {
    /// Clothing vertices of `V^Fu` inside `V^t` (Eq. 2).
    pub out: f32,
    /// Clothing vertices of `V^Fu` far from `V^t` (Eq. 3); the paper requires `fit < out`.
    pub fit: f32,
    /// Non-clothing vertices of `V^Fu` on `V^t` (Eq. 4).
    pub vis: f32,
    /// `‖V^t − V‖²`, similarity to the whole-body template.
    pub cpl: f32,
    /// Laplacian term, see [`LaplacianTarget`].
    pub lpl: f32,
}

impl Default for TemplateWeights {
    fn default() -> Self {
        TemplateWeights { out: 1.0, fit: 0.03, vis: 1.0, cpl: 500.0, lpl: 10000.0 }
    }
}

/// Weights of the per-frame energy, Eq. 5.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FrameWeights {
    /// Clothing vertices of the tracked surface closer than ε to the posed inner layer (Eq. 6).
    pub out: f32,
    /// Non-clothing vertices of the tracked surface on the posed inner layer (Eq. 7).
    pub vis: f32,
    /// Edge vectors of `V_i^In` close to those of `V^t` (Eq. 8).
    pub cpl: f32,
    /// `‖V_i^In − V^t‖²` per vertex (not in the paper, 0 there): keeps an E_out push local (see
    /// the module notes).
    pub anchor: f32,
}

impl Default for FrameWeights {
    fn default() -> Self {
        FrameWeights { out: 1.0, vis: 1.0, cpl: 500.0, anchor: 0.0 }
    }
}

/// What the template's Laplacian term penalises.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum LaplacianTarget {
    /// `‖L (V^t − V)‖²`: a smooth change of the whole-body template, its detail kept.
    #[default]
    Offset,
    /// `‖L V^t‖²`: the template itself smooth (flattens the detail of `V` too).
    Shape,
}

/// How each Gauss–Newton step's sparse linear system (3N × 3N) is solved.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum LinearSolver {
    /// Sparse Cholesky factorisation (faer; the symbolic part once per pattern): work that grows
    /// faster than the vertex count (the factor's fill-in on a surface mesh).
    #[default]
    Cholesky,
    /// Conjugate gradients preconditioned by the vertices' 3 × 3 diagonal blocks, started from
    /// the current iterate: work linear in the vertex count per iteration, the iterations bound by
    /// the system's conditioning (the coupling against the anchor and damping), not its size.
    ConjugateGradient,
}

/// Configuration of inner-layer estimation (the `register.inner` section).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct InnerConfig {
    pub template: TemplateWeights,
    pub frame: FrameWeights,
    /// Least distance (mm) every posed clothing vertex keeps outside the posed inner layer.
    pub epsilon_mm: f32,
    pub laplacian: LaplacianTarget,
    /// Most Gauss–Newton iterations per solve.
    pub iterations: usize,
    /// A solve stops once no vertex moved more than this (mm) in an iteration.
    pub tolerance_mm: f32,
    /// Levenberg–Marquardt damping `λ ‖X − X_current‖²` per coordinate (does not bias the result;
    /// must be > 0 for the per-frame system to stay definite when the data terms vanish).
    pub damping: f32,
    /// Penalty continuation on `w_out` until no clothing vertex over the inner layer's clothing
    /// region violates E_out by more than `out_tolerance_mm` (off: the paper's weights
    /// literally). See the module notes.
    pub enforce_out: bool,
    pub out_tolerance_mm: f32,
    /// Factor on `w_out` per iteration while the violation exceeds the tolerance.
    pub out_growth: f32,
    /// Cap on the continued `w_out`.
    pub out_max_weight: f32,
    /// A clothing vertex violating its bound by more than this (mm) at the start is left out of
    /// the continuation (it keeps the paper's `w_out`): a garment pressed between two body
    /// parts, or misregistered, cannot be cleared without folding the inner layer, and pushing
    /// it with a growing weight makes the solve oscillate.
    pub out_outlier_mm: f32,
    /// With `enforce_out`, the per-frame bound is `ε + out_margin_mm`, so that the clearance
    /// left within the solver's tolerances still keeps ε.
    pub out_margin_mm: f32,
    /// A clothing vertex of the registered layer farther than this (mm) from every scan point is
    /// *unobserved* (an armpit, the inside of a sleeve: the non-rigid ICP's regulariser placed
    /// it, not the scan). Per frame it takes no part in E_out — it does not push the inner layer
    /// — and after the solve [`keep_clear`] moves it out to `ε + out_margin_mm` from the inner
    /// layer instead. 0 (the paper): every clothing vertex is observed.
    pub unobserved_mm: f32,
    /// After the solve, observed clothing vertices still closer than ε to the inner layer (the
    /// solve could not move it: visible skin under a hem, collar or cuff the registration laid
    /// on the skin; a vertex left out as an outlier) move out too, so that the two layers keep ε
    /// everywhere. Off (the paper): only E_out acts.
    pub clear_observed: bool,
    /// Clothing vertices fewer than this many edges from the clothing layer's boundary (hems,
    /// collar, cuffs) are treated like unobserved ones: the registration lays that boundary where
    /// the single-layer surface meets the skin, so E_out there would push visible skin in by ε.
    /// 0 (the paper): the boundary pushes like the rest.
    pub boundary_rings: usize,
    /// How each Gauss–Newton step's linear system is solved.
    pub linear_solver: LinearSolver,
    /// Conjugate gradients stop when the residual is under this × ‖right-hand side‖.
    pub cg_tolerance: f32,
    /// Conjugate-gradient iterations per step before the step falls back to the factorisation.
    pub cg_max_iterations: usize,
}

impl Default for InnerConfig {
    fn default() -> Self {
        InnerConfig {
            template: TemplateWeights::default(),
            frame: FrameWeights::default(),
            epsilon_mm: 10.0,
            laplacian: LaplacianTarget::Offset,
            iterations: 30,
            tolerance_mm: 0.05,
            damping: 1e-3,
            enforce_out: false,
            out_tolerance_mm: 0.05,
            out_growth: 100.0,
            out_max_weight: 1e6,
            out_outlier_mm: 20.0,
            out_margin_mm: 0.5,
            unobserved_mm: 0.0,
            clear_observed: false,
            boundary_rings: 0,
            linear_solver: LinearSolver::Cholesky,
            cg_tolerance: 1e-10,
            cg_max_iterations: 2000,
        }
    }
}

/// How a solve went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SolveReport {
    /// Gauss–Newton iterations run.
    pub iterations: usize,
    /// Whether the last step was below the tolerance (and, with `enforce_out`, the violation too).
    pub converged: bool,
    /// Largest vertex move of the last iteration, mm.
    pub last_step_mm: f32,
    /// Worst E_out violation at the result (mm): template `max(0, −d)`, frame `max(0, ε − d)`.
    pub max_violation_mm: f32,
    /// Clothing vertices violating E_out at the result by more than 1 µm.
    pub violating: usize,
    /// `w_out` in effect at the end (grows only with `enforce_out`).
    pub out_weight: f32,
    /// Mean |d| over the non-clothing (visible) target vertices at the result, mm.
    pub visible_mean_mm: f32,
    /// Conjugate-gradient iterations over all steps (0 with the Cholesky solver).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub linear_iterations: usize,
    /// Steps whose conjugate gradients did not converge and were solved by the factorisation.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub linear_fallbacks: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

/// Fuses rest-pose tracked surfaces (same topology) into `V^Fu`: the per-vertex mean of the
/// positions, and a per-vertex majority vote of the labels (a tie counts as clothing: the
/// "clothing outside the inner layer" requirement is the one that must not be missed).
///
/// # Panics
/// On no surfaces, or surfaces / labels of different lengths.
pub fn fuse_rest_surfaces(surfaces: &[Vec<Vec3>], labels: &[Vec<bool>]) -> (Vec<Vec3>, Vec<bool>) {
    assert!(!surfaces.is_empty(), "fuse_rest_surfaces: no surfaces");
    assert_eq!(
        surfaces.len(),
        labels.len(),
        "fuse_rest_surfaces: {} surfaces but {} label sets",
        surfaces.len(),
        labels.len()
    );
    let n = surfaces[0].len();
    for (i, (s, l)) in surfaces.iter().zip(labels).enumerate() {
        assert_eq!(s.len(), n, "fuse_rest_surfaces: surface {i} has {} vertices, surface 0 has {n}", s.len());
        assert_eq!(l.len(), n, "fuse_rest_surfaces: labels {i} have {} entries for {n} vertices", l.len());
    }
    let k = surfaces.len();
    let fused = (0..n)
        .into_par_iter()
        .map(|v| (surfaces.iter().map(|s| s[v].as_dvec3()).sum::<DVec3>() / k as f64).as_vec3())
        .collect();
    let votes = (0..n).map(|v| 2 * labels.iter().filter(|l| l[v]).count() >= k).collect();
    (fused, votes)
}

/// The inner-layer template `V^t` (Eq. 1–4) in the topology of `body_template` (`V`), from the
/// fused surface `V^Fu` and its labels (true = upper clothing), and the solve's report. Starts
/// from `V`.
///
/// # Panics
/// When `fused` or `fused_labels` does not have one entry per vertex of `body_template`.
pub fn inner_template(
    body_template: &TriMesh,
    fused: &[Vec3],
    fused_labels: &[bool],
    cfg: &InnerConfig,
) -> (Vec<Vec3>, SolveReport) {
    let n = body_template.num_vertices();
    assert_eq!(fused.len(), n, "inner_template: fused surface has {} vertices, template {n}", fused.len());
    assert_eq!(fused_labels.len(), n, "inner_template: {} labels for {n} vertices", fused_labels.len());
    let w = &cfg.template;
    // Coupling w_cpl I plus Laplacian w_lpl LᵀL, on the 2-ring pattern.
    let lap = body_template.uniform_laplacian();
    let mut pairs: Vec<Vec<u32>> = vec![Vec::new(); n];
    let rows: Vec<Vec<(u32, f64)>> = (0..n).map(|i| lap.row(i).map(|(c, v)| (c as u32, v)).collect()).collect();
    for row in &rows {
        for &(a, _) in row {
            pairs[a as usize].extend(row.iter().map(|&(b, _)| b));
        }
    }
    let pattern = Pattern::new(body_template, pairs);
    let mut k = vec![0.0; pattern.cols.len()];
    for row in &rows {
        for &(a, la) in row {
            for &(b, lb) in row {
                k[pattern.block(a as usize, b as usize)] += w.lpl as f64 * la * lb;
            }
        }
    }
    for a in 0..n {
        k[pattern.diag[a]] += w.cpl as f64;
    }
    let v: Vec<DVec3> = body_template.positions.iter().map(|p| p.as_dvec3()).collect();
    let b = match cfg.laplacian {
        LaplacianTarget::Offset => pattern.mul(&k, &v),
        LaplacianTarget::Shape => v.iter().map(|p| *p * w.cpl as f64).collect(),
    };
    let reg = Regulariser { k, b };
    let terms = DistanceTerms {
        targets: fused,
        labels: fused_labels,
        ignored: None,
        offset: 0.0,
        always: w.fit as f64,
        hinge: w.out as f64,
        vis: w.vis as f64,
    };
    let (x, report) = solve(&pattern, &body_template.faces, &reg, None, &terms, v, cfg);
    (x.iter().map(|p| p.as_vec3()).collect(), report)
}

/// The per-frame problem prepared once for a template `V^t` (pattern, symbolic factorisation,
/// edge coupling): [`solve`](Self::solve) it for any number of frames, from any thread.
pub struct FrameSolver {
    template: TriMesh,
    pattern: Pattern,
    reg: Regulariser,
    cfg: InnerConfig,
}

impl FrameSolver {
    pub fn new(template_t: &TriMesh, cfg: &InnerConfig) -> Self {
        let n = template_t.num_vertices();
        let edges = template_t.edges();
        let mut pairs: Vec<Vec<u32>> = vec![Vec::new(); n];
        for &[a, b] in &edges {
            pairs[a as usize].push(b);
            pairs[b as usize].push(a);
        }
        let pattern = Pattern::new(template_t, pairs);
        // w_cpl Σ_e ‖Δy_e − Δt_e‖² = w_cpl (Y − T)ᵀ G (Y − T), G the graph Laplacian (EᵀE).
        let w = cfg.frame.cpl as f64;
        let mut k = vec![0.0; pattern.cols.len()];
        for &[a, b] in &edges {
            let (a, b) = (a as usize, b as usize);
            k[pattern.diag[a]] += w;
            k[pattern.diag[b]] += w;
            k[pattern.block(a, b)] -= w;
            k[pattern.block(b, a)] -= w;
        }
        // w_anc ‖Y − T‖²: the diagonal (B = K T below then carries w_anc T).
        for a in 0..n {
            k[pattern.diag[a]] += cfg.frame.anchor as f64;
        }
        let t: Vec<DVec3> = template_t.positions.iter().map(|p| p.as_dvec3()).collect();
        let b = pattern.mul(&k, &t);
        FrameSolver { template: template_t.clone(), pattern, reg: Regulariser { k, b }, cfg: cfg.clone() }
    }

    /// Solves one frame from `init` (rest pose; `V^t` when `None`); `ignored` marks targets of
    /// `tracked_posed` that take no part (unobserved clothing vertices).
    ///
    /// # Panics
    /// When the tracked surface, labels, weights or `init` do not match the template's vertex
    /// count, or the pose the rig.
    pub fn solve(
        &self,
        rig: &Rig,
        weights: &SkinWeights,
        pose: &Pose,
        tracked_posed: &[Vec3],
        labels: &[bool],
        ignored: Option<&[bool]>,
        init: Option<&[Vec3]>,
    ) -> (Vec<Vec3>, SolveReport) {
        let n = self.template.num_vertices();
        assert_eq!(
            tracked_posed.len(),
            n,
            "FrameSolver::solve: tracked surface has {} vertices, template {n}",
            tracked_posed.len()
        );
        assert_eq!(labels.len(), n, "FrameSolver::solve: {} labels for {n} vertices", labels.len());
        if let Some(m) = ignored {
            assert_eq!(m.len(), n, "FrameSolver::solve: {} ignored flags for {n} vertices", m.len());
        }
        assert_eq!(
            weights.num_vertices(),
            n,
            "FrameSolver::solve: skinning weights for {} vertices, template has {n}",
            weights.num_vertices()
        );
        let start = init.unwrap_or(&self.template.positions);
        assert_eq!(start.len(), n, "FrameSolver::solve: initial shape has {} vertices, template {n}", start.len());
        let skin = blended_transforms(rig, weights, pose);
        let w = &self.cfg.frame;
        let terms = DistanceTerms {
            targets: tracked_posed,
            labels,
            ignored,
            offset: (self.cfg.epsilon_mm + if self.cfg.enforce_out { self.cfg.out_margin_mm } else { 0.0 }) as f64,
            always: 0.0,
            hinge: w.out as f64,
            vis: w.vis as f64,
        };
        let y0 = start.iter().map(|p| p.as_dvec3()).collect();
        let (y, report) = solve(&self.pattern, &self.template.faces, &self.reg, Some(&skin), &terms, y0, &self.cfg);
        (y.iter().map(|p| p.as_vec3()).collect(), report)
    }

    /// [`solve`](Self::solve) for every frame of a sequence (each from `V^t`, nothing ignored),
    /// frames in parallel (rayon); the sparsity pattern and its symbolic factorisation are shared.
    ///
    /// # Panics
    /// When `poses`, `tracked_posed` and `labels` differ in length, or a frame's sizes are wrong.
    pub fn solve_all(
        &self,
        rig: &Rig,
        weights: &SkinWeights,
        poses: &[Pose],
        tracked_posed: &[Vec<Vec3>],
        labels: &[Vec<bool>],
    ) -> Vec<(Vec<Vec3>, SolveReport)> {
        assert_eq!(
            poses.len(),
            tracked_posed.len(),
            "{} poses but {} tracked surfaces",
            poses.len(),
            tracked_posed.len()
        );
        assert_eq!(poses.len(), labels.len(), "{} poses but {} label sets", poses.len(), labels.len());
        poses
            .par_iter()
            .zip(tracked_posed)
            .zip(labels)
            .map(|((p, t), l)| self.solve(rig, weights, p, t, l, None, None))
            .collect()
    }
}

/// Per-vertex blended LBS transform `x ↦ A x + t` of a pose (f64), as in [`geometry::lbs::lbs`].
pub fn blended_transforms(rig: &Rig, weights: &SkinWeights, pose: &Pose) -> Vec<(DMat3, DVec3)> {
    let joints = skinning_transforms(rig, &forward_kinematics(rig, pose));
    (0..weights.num_vertices())
        .map(|v| {
            let mut m = DMat3::ZERO;
            let mut t = DVec3::ZERO;
            for (j, w) in weights.of(v) {
                let a = &joints[j];
                let r = DMat3::from_cols(
                    a.matrix3.x_axis.as_dvec3(),
                    a.matrix3.y_axis.as_dvec3(),
                    a.matrix3.z_axis.as_dvec3(),
                );
                m += (r - DMat3::IDENTITY) * w as f64;
                t += a.translation.as_dvec3() * w as f64;
            }
            (m + DMat3::IDENTITY, t)
        })
        .collect()
}

//! Inner-layer shape estimation (supplementary §1.4, Eq. 1–8): the cross-frame inner-layer
//! template `V^t` from the fused rest-pose tracked surfaces, then one rest-pose inner layer
//! `V_i^In` per frame whose posed surface stays under the upper clothing.
//!
//! # Energies
//!
//! `d(v, S)` is the signed distance from a point to a closed surface, positive outside
//! ([`TriangleBvh::signed_distance`]); `s_j = 1` marks an upper-clothing vertex.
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
//! `w_cpl = 500` also smooths `V`'s own detail (measured on the MakeHuman body with `V^Fu = V`:
//! vertices move 2.7 mm on average, up to 26 mm at the extremities). `L` is the uniform ("umbrella") Laplacian of the topology,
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
//! (a [`TriangleBvh`] over it: face and barycentrics `b`) and linearises the signed distance
//! with the closest point's barycentrics held fixed:
//! `d ≈ n · (v − Σ_k b_k (A_k y_k + t_k))`, where `A_k, t_k` are vertex k's blended skinning
//! transform (identity for the template) and `n` the unit direction from the closest point to
//! `v`, signed to point outward (the exact gradient of the distance; it equals the face normal
//! when the closest point is inside a face; the face normal is used when `v` lies on the
//! surface). The distance terms couple x, y and z through `n`, so the **full 3N × 3N** normal
//! equations are assembled (3 × 3 blocks on the coupling's sparsity pattern — the 2-ring of
//! `Lᵀ L` for the template, the 1-ring for the edge coupling, which contain every face's vertex
//! pairs) and solved by a sparse Cholesky factorisation (faer). The pattern and its symbolic
//! factorisation (AMD ordering) are computed once per template or once per sequence and reused
//! by every iteration and frame. Iterations stop when no vertex moves more than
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
//! (w_out + w_fit + w_cpl)`, 0.2 % of the violation (both measured on a sphere to 2 %). Per
//! frame, a uniform inward offset `δ` of a region of curvature radius `R` stretches each edge
//! vector by about `δ h / R` (edge length `h`), so edge coupling 500 against `w_out = 1` also
//! leaves nearly all of an ε violation (on the body, a template 3 mm too thick under a 22 mm
//! garment moved in by ~0.2 mm and all 1305 clothing vertices stayed within ε). Hence with the
//! paper's weights literally applied the inner layer stays where `V` / `V^t` put it, and E_out
//! only nudges it. Note also that when `V` is the clothed single-layer surface, nothing in
//! Eq. 1–4 pulls `V^t` under the garment at any weight (E_out and E_fit are both satisfied on
//! the garment itself): the template lies under the clothing only as far as `V` does.
//!
//! **Anchor (not in the paper).** Edge coupling is a membrane: it keeps the shape of `V^t` but
//! not its place, so a push by E_out on a patch of the torso spreads over the whole region under
//! the clothing, anchored only where E_vis holds the visible skin. [`FrameWeights::anchor`]
//! adds `w_anc Σ_a ‖y_a − t_a‖²` (rest pose), which confines a push to a neighbourhood of about
//! `sqrt(w_cpl / w_anc)` edges. Measured on the default capture (three frames, clothing
//! registered, ε held by `enforce_out`): without it the inner layer under the clothing ends
//! 3–4 mm farther from the ground truth than `V^t` posed; with `w_anc = 500` 0.5–0.7 mm, with
//! 1–3 clothing vertices per frame left inside ε. The paper's value is 0 (the default here; the
//! registration config sets 500).
//!
//! **Unobserved clothing (not in the paper).** Where no scan point lies near the registered
//! clothing layer (armpits, the inside of sleeves and elbows) its vertices were placed by the
//! non-rigid ICP's regulariser from the single-layer surface, whose skinning folds into the body
//! there; on the default capture they lie 6–13 mm from the true garment (observed ones ≈ 1 mm)
//! and most of them inside the true body's ε shell. Pushed by E_out they crushed the inner arms
//! and flanks by 5–10 mm. With [`InnerConfig::unobserved_mm`] they take no part in the solve;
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

use crate::lbs::skinning_transforms;
use crate::mesh::TriMesh;
use crate::rig::{Rig, SkinWeights};
use crate::skeleton::{Pose, forward_kinematics};
use crate::spatial::{TriangleBvh, push_outside};
use faer::Side;
use faer::prelude::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use glam::{DMat3, DVec3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Weights of the template energy, Eq. 1 (lengths in mm, sums over vertices).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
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
#[serde(default)]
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

/// Configuration of inner-layer estimation (the `register.inner` section).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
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
}

impl Default for InnerConfig {
    fn default() -> Self {
        InnerConfig {
            template: TemplateWeights::default(),
            frame: FrameWeights::default(),
            epsilon_mm: 10.0,
            laplacian: LaplacianTarget::Offset,
            iterations: 30,
            tolerance_mm: 0.01,
            damping: 1e-3,
            enforce_out: false,
            out_tolerance_mm: 0.05,
            out_growth: 10.0,
            out_max_weight: 1e6,
            out_outlier_mm: 20.0,
            out_margin_mm: 0.5,
            unobserved_mm: 0.0,
            clear_observed: false,
            boundary_rings: 0,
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
/// fused surface `V^Fu` and its labels (true = upper clothing). Starts from `V`.
pub fn inner_template(body_template: &TriMesh, fused: &[Vec3], fused_labels: &[bool], cfg: &InnerConfig) -> Vec<Vec3> {
    inner_template_report(body_template, fused, fused_labels, cfg).0
}

/// [`inner_template`] with the solve's report.
///
/// # Panics
/// When `fused` or `fused_labels` does not have one entry per vertex of `body_template`.
pub fn inner_template_report(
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

/// One frame's rest-pose inner layer `V_i^In` (Eq. 5–8): posed with `pose` by LBS it keeps every
/// clothing vertex of the posed tracked surface `tracked_posed` (`V̂_i`, labels true = clothing)
/// at least ε outside, matches the rest, and keeps the edge vectors of `template_t` (`V^t`).
pub fn inner_frame(
    template_t: &TriMesh,
    rig: &Rig,
    weights: &SkinWeights,
    pose: &Pose,
    tracked_posed: &[Vec3],
    labels: &[bool],
    cfg: &InnerConfig,
) -> Vec<Vec3> {
    FrameSolver::new(template_t, cfg).solve(rig, weights, pose, tracked_posed, labels, None, None).0
}

/// [`inner_frame`] for every frame, frames in parallel (rayon); the sparsity pattern and its
/// symbolic factorisation are shared.
///
/// # Panics
/// When `poses`, `tracked_posed` and `labels` differ in length, or a frame's sizes are wrong.
pub fn inner_frames(
    template_t: &TriMesh,
    rig: &Rig,
    weights: &SkinWeights,
    poses: &[Pose],
    tracked_posed: &[Vec<Vec3>],
    labels: &[Vec<bool>],
    cfg: &InnerConfig,
) -> Vec<Vec<Vec3>> {
    inner_frames_report(template_t, rig, weights, poses, tracked_posed, labels, cfg).into_iter().map(|r| r.0).collect()
}

/// [`inner_frames`] with each frame's report.
pub fn inner_frames_report(
    template_t: &TriMesh,
    rig: &Rig,
    weights: &SkinWeights,
    poses: &[Pose],
    tracked_posed: &[Vec<Vec3>],
    labels: &[Vec<bool>],
    cfg: &InnerConfig,
) -> Vec<(Vec<Vec3>, SolveReport)> {
    assert_eq!(
        poses.len(),
        tracked_posed.len(),
        "inner_frames: {} poses but {} tracked surfaces",
        poses.len(),
        tracked_posed.len()
    );
    assert_eq!(poses.len(), labels.len(), "inner_frames: {} poses but {} label sets", poses.len(), labels.len());
    let solver = FrameSolver::new(template_t, cfg);
    poses
        .par_iter()
        .zip(tracked_posed)
        .zip(labels)
        .map(|((p, t), l)| solver.solve(rig, weights, p, t, l, None, None))
        .collect()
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
            "inner_frame: tracked surface has {} vertices, template {n}",
            tracked_posed.len()
        );
        assert_eq!(labels.len(), n, "inner_frame: {} labels for {n} vertices", labels.len());
        if let Some(m) = ignored {
            assert_eq!(m.len(), n, "inner_frame: {} ignored flags for {n} vertices", m.len());
        }
        assert_eq!(
            weights.num_vertices(),
            n,
            "inner_frame: skinning weights for {} vertices, template has {n}",
            weights.num_vertices()
        );
        let start = init.unwrap_or(&self.template.positions);
        assert_eq!(start.len(), n, "inner_frame: initial shape has {} vertices, template {n}", start.len());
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
}

/// Counts the clothing vertices closer than `epsilon_mm` to `inner_posed` or inside it (signed
/// distance `< epsilon_mm`): the "penetrating vertices" metric.
pub fn penetrating_vertices(inner_posed: &TriMesh, clothing_vertices: &[Vec3], epsilon_mm: f32) -> usize {
    within_epsilon(inner_posed, clothing_vertices, epsilon_mm).into_iter().filter(|p| *p).count()
}

/// Per clothing vertex: closer than `epsilon_mm` to `inner_posed` or inside it (the vertices
/// [`penetrating_vertices`] counts).
pub fn within_epsilon(inner_posed: &TriMesh, clothing_vertices: &[Vec3], epsilon_mm: f32) -> Vec<bool> {
    let bvh = TriangleBvh::new(inner_posed);
    clothing_vertices.par_iter().map(|p| bvh.signed_distance(*p).is_none_or(|(d, _)| d < epsilon_mm)).collect()
}

/// Moves every `movable` clothing vertex closer than `epsilon_mm` to the posed inner layer (or
/// inside it) out to `epsilon_mm + margin_mm` from it ([`push_outside`], up to 32 projections;
/// where the layer pinches it — an arm against the torso, closer than 2ε — and they do not clear
/// it, to the nearest point that keeps the clearance, searched on rings of 2 mm); returns how
/// many moved.
/// The per-frame counterpart of E_out for clothing vertices no scan observed
/// ([`InnerConfig::unobserved_mm`]): there the inner layer stays and the clothing gives way.
pub fn keep_clear(
    inner_posed: &TriMesh,
    clothing: &mut [Vec3],
    movable: &[bool],
    epsilon_mm: f32,
    margin_mm: f32,
) -> usize {
    assert_eq!(clothing.len(), movable.len(), "keep_clear: {} vertices, {} flags", clothing.len(), movable.len());
    let bvh = TriangleBvh::new(inner_posed);
    let normals = inner_posed.face_normals();
    let clear = |q: Vec3| bvh.signed_distance(q).is_none_or(|(d, _)| d >= epsilon_mm);
    clothing
        .par_iter_mut()
        .zip(movable)
        .filter(|(p, m)| **m && !clear(**p))
        .map(|(p, _)| {
            let q = push_outside(&bvh, &normals, *p, epsilon_mm, margin_mm, KEEP_CLEAR_PUSHES, |_| {});
            // Pinched (an arm against the torso): the nearest point that keeps ε + margin.
            *p = if clear(q) { q } else { nearest_clear_point(&bvh, *p, epsilon_mm + margin_mm).unwrap_or(q) };
            1
        })
        .sum()
}

/// Pushes per vertex in [`keep_clear`] (folds need more than one).
const KEEP_CLEAR_PUSHES: usize = 32;

/// The point nearest `p` (on rings of 2 mm up to 100 mm, 64 directions each) at least
/// `clearance` outside the surface of `bvh`; `None` when there is none within reach.
fn nearest_clear_point(bvh: &TriangleBvh, p: Vec3, clearance: f32) -> Option<Vec3> {
    const DIRECTIONS: usize = 64;
    // Fibonacci sphere: nearly uniform unit directions.
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let dirs: Vec<Vec3> = (0..DIRECTIONS)
        .map(|k| {
            let y = 1.0 - 2.0 * (k as f32 + 0.5) / DIRECTIONS as f32;
            let r = (1.0 - y * y).sqrt();
            Vec3::new(r * (golden * k as f32).cos(), y, r * (golden * k as f32).sin())
        })
        .collect();
    (1..=50).map(|k| k as f32 * 2.0).find_map(|radius| {
        dirs.iter()
            .map(|d| p + *d * radius)
            .filter_map(|q| bvh.signed_distance(q).map(|(sd, _)| (sd, q)))
            .filter(|(sd, _)| *sd >= clearance)
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, q)| q)
    })
}

/// Per-vertex blended LBS transform `x ↦ A x + t` of a pose (f64), as in [`crate::lbs::lbs`].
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

/// Symmetric block sparsity of the 3N × 3N normal equations (3 × 3 blocks), the lower-triangle
/// CSC layout faer factorises, and its symbolic Cholesky factorisation.
struct Pattern {
    n: usize,
    /// Block row a holds blocks `row_start[a]..row_start[a + 1]`, columns `cols` ascending.
    row_start: Vec<usize>,
    cols: Vec<u32>,
    /// Block index of (a, a).
    diag: Vec<usize>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Scalar lower entry → `block * 9 + 3 q + p` (the block of (column vertex, row vertex)).
    src: Vec<usize>,
    symbolic: SymbolicLlt<usize>,
}

impl Pattern {
    /// `pairs[a]`: vertices coupled to a (made symmetric; the diagonal and every face's vertex
    /// pairs are added).
    fn new(mesh: &TriMesh, mut pairs: Vec<Vec<u32>>) -> Self {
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
        let sym = SymbolicSparseColMatRef::new_checked(3 * n, 3 * n, &col_ptr, None, &row_idx);
        let symbolic = SymbolicLlt::try_new(sym, Side::Lower).expect("symbolic Cholesky of the inner-layer system");
        Pattern { n, row_start, cols, diag, col_ptr, row_idx, src, symbolic }
    }

    fn block(&self, a: usize, b: usize) -> usize {
        let r = self.row_start[a]..self.row_start[a + 1];
        r.start + self.cols[r].binary_search(&(b as u32)).expect("pair in the sparsity pattern")
    }

    /// `K x` for a scalar matrix on the pattern (one value per block), applied per coordinate.
    fn mul(&self, k: &[f64], x: &[DVec3]) -> Vec<DVec3> {
        (0..self.n)
            .map(|a| (self.row_start[a]..self.row_start[a + 1]).map(|i| x[self.cols[i] as usize] * k[i]).sum())
            .collect()
    }
}

/// The quadratic part `Xᵀ (K ⊗ I₃) X − 2 Bᵀ X` (coupling and Laplacian), K on the pattern.
struct Regulariser {
    k: Vec<f64>,
    b: Vec<DVec3>,
}

/// The signed-distance terms: per target `always · (d − offset)²` plus `hinge · (d − offset)²`
/// where `d < offset` for clothing targets, `vis · d²` for the others.
struct DistanceTerms<'a> {
    targets: &'a [Vec3],
    labels: &'a [bool],
    /// Targets that take no part (see [`InnerConfig::unobserved_mm`]).
    ignored: Option<&'a [bool]>,
    offset: f64,
    always: f64,
    hinge: f64,
    vis: f64,
}

/// One linearised distance term: residual `c + Σ_k h_k · y_k` (`d − offset` to first order).
#[derive(Clone)]
struct Linearised {
    face: u32,
    corners: [u32; 3],
    h: [DVec3; 3],
    c: f64,
    /// The exactly measured `d − offset` at the current iterate.
    residual: f64,
}

impl Linearised {
    fn eval(&self, y: &[DVec3]) -> f64 {
        self.c + (0..3).map(|i| self.h[i].dot(y[self.corners[i] as usize])).sum::<f64>()
    }
}

/// Most halvings of one Gauss–Newton step by the descent check.
const MAX_HALVINGS: usize = 6;

/// The energy at an iterate, with the hinge part apart so that it can be re-weighted.
struct EnergyParts {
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
    fn new(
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

    fn total(&self, hinge_weight: f64) -> f64 {
        self.reg + self.plain + hinge_weight * self.hinge + self.hinge_fixed
    }
}

/// Whether a clothing target's hinge takes part in the `enforce_out` continuation: its closest
/// point lies on the inner layer's own clothing region (a face with a clothing corner — the
/// labels are per vertex of the shared topology). A clothing vertex against a visible part
/// (the garment touching an arm) keeps the paper's `w_out`, so the observed arm is not crushed.
fn continued(terms: &DistanceTerms, l: &Linearised, outlier: bool) -> bool {
    !outlier && l.corners.iter().any(|&k| terms.labels[k as usize])
}

/// A hinge that held a vertex (its linearised residual stayed negative: it was pushing) stays on
/// while the vertex is within this band (mm) above its offset, so that a vertex pinned at the
/// offset is not released by second-order changes of the closest point and sprung back.
const HINGE_BAND_MM: f64 = 0.5;

/// Hinge planes remembered per clothing target. Above a concave valley of the inner layer a
/// clothing vertex sits on the medial axis of the distance field, and its closest point
/// alternates between the two sides from one iteration to the next; constraining only the
/// current side zig-zags. A plane (face, barycentrics, normal) that held the vertex stays a
/// constraint while it still holds it.
const HELD_PLANES: usize = 3;

/// Adds `w (c + h·Y)²` to the normal equations (`H += w h hᵀ`, `rhs −= w h c`).
fn add_term(pattern: &Pattern, blocks: &mut [[f64; 9]], rhs: &mut [f64], l: &Linearised, w: f64) {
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
fn linearise(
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

fn solve(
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
        // Normal equations: (K ⊗ I + λ I + Σ w h hᵀ) Y = B + λ Y_cur − Σ w h c.
        blocks.par_iter_mut().zip(&reg.k).for_each(|(blk, &k)| *blk = [k, 0.0, 0.0, 0.0, k, 0.0, 0.0, 0.0, k]);
        for a in 0..n {
            let blk = &mut blocks[pattern.diag[a]];
            blk[0] += lambda;
            blk[4] += lambda;
            blk[8] += lambda;
            let r = reg.b[a] + y[a] * lambda;
            rhs[3 * a..3 * a + 3].copy_from_slice(&r.to_array());
        }
        // Terms of this iteration: every target's current closest point (clothing ones with the
        // hinge on where violated, or held last time and still within the band) plus, for
        // clothing targets, the planes that held them last time on other faces.
        let mut extra: Vec<Vec<Linearised>> = vec![Vec::new(); terms.targets.len()];
        let mut active = vec![false; terms.targets.len()];
        for (j, (l, &clothing)) in lin.iter().zip(terms.labels).enumerate() {
            let Some(l) = l else { continue };
            if !clothing {
                add_term(pattern, &mut blocks, &mut rhs, l, terms.vis);
                continue;
            }
            let was = held[j].iter().any(|h| h.face == l.face);
            active[j] = l.residual < 0.0 || (was && l.residual < HINGE_BAND_MM);
            let w_out = if continued(terms, l, outlier[j]) { hinge } else { terms.hinge };
            add_term(pattern, &mut blocks, &mut rhs, l, terms.always + if active[j] { w_out } else { 0.0 });
            for h in held[j].iter().filter(|h| h.face != l.face) {
                if h.eval(&y) < HINGE_BAND_MM {
                    add_term(
                        pattern,
                        &mut blocks,
                        &mut rhs,
                        h,
                        if continued(terms, h, outlier[j]) { hinge } else { terms.hinge },
                    );
                    extra[j].push(h.clone());
                }
            }
        }
        values.par_iter_mut().zip(&pattern.src).for_each(|(v, &s)| *v = blocks[s / 9][s % 9]);
        let sym = SymbolicSparseColMatRef::new_checked(3 * n, 3 * n, &pattern.col_ptr, None, &pattern.row_idx);
        let llt = Llt::try_new_with_symbolic(pattern.symbolic.clone(), SparseColMatRef::new(sym, &values), Side::Lower)
            .expect("inner-layer normal equations are positive definite");
        let mut x = rhs.clone();
        llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(&mut x, 3 * n, 1));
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

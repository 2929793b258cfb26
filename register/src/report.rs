//! The registration report (`report.json`, `report.md`): timings and layer penetration for every
//! capture, and for a synthetic capture every stage scored against its `gt/` (mm).

use crate::inner::SolveReport;
use crate::skeleton_fit::BoneEstimate;
use crate::{RegisterConfig, Registration};
use data::capture::{Capture, read_json, write_json};
use data::drift::DriftReference;
use data::error::{DataError, Result};
use data::registered::RegisteredSequence;
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::mesh::TriMesh;
use geometry::spatial::TriangleBvh;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use geometry::stats::Stat;

/// Fraction of vertices labelled as the ground truth, before and after the MRF.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SegmentationAccuracy {
    /// Undetermined vertices count as wrong.
    pub vote: f64,
    pub mrf: f64,
    /// Fraction of vertices the vote left undetermined.
    pub undetermined: f64,
}

/// Accuracy against the synthetic ground truth (absent for a real capture).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Accuracy {
    /// Tracked single-layer surface → ground-truth outer surface (garment, and the body where
    /// the garment does not cover it).
    pub single_layer_error_mm: Stat,
    pub segmentation_accuracy: SegmentationAccuracy,
    /// Registered clothing vertices → ground-truth garment surface.
    pub clothing_surface_error_mm: Stat,
    /// The ground-truth garment's boundary vertices (hem, cuffs, collar) → the registered clothing
    /// surface: how much of the garment's rim the layer leaves out.
    #[serde(default)]
    pub garment_rim_gap_mm: Stat,
    /// Registered clothing vertices → the ground-truth position of the same body-topology point
    /// (the garment vertex made from the same body vertex): the surface error plus the tangential
    /// drift that no surface distance sees (what texture alignment corrects). Over the registered
    /// vertices whose body vertex the ground-truth garment has.
    #[serde(default)]
    pub clothing_correspondence_error_mm: Stat,
    /// The same drift as the printed pattern sees it: texels of the ground-truth garment texture
    /// between where each registered vertex unwraps the garment and where it should
    /// ([`data::drift`]).
    #[serde(default)]
    pub clothing_texture_drift_texels: Stat,
    /// Inner layer vs ground-truth body, per vertex, where the garment covers the body.
    pub inner_under_clothing_error_mm: Stat,
    /// The same elsewhere.
    pub inner_visible_error_mm: Stat,
    /// Baseline: the tracked single-layer surface used as the inner layer, under the clothing.
    pub single_layer_as_inner_under_clothing_mm: Stat,
    /// Baseline: the tracked single-layer surface vs the body where it is visible (per-vertex
    /// drift of the tracking, which bounds the inner layer's per-vertex accuracy).
    pub single_layer_vs_visible_body_mm: Stat,
    /// Rest joint positions of the registration's rig vs the ground-truth rig: mean and worst
    /// (with `skeleton` off, the template rig's error).
    pub rig_joint_error_mm: Stat,
    pub rig_joint_max_error_mm: f64,
    /// Per frame: mean clothing surface error and mean inner error under the clothing.
    pub per_frame_clothing_mean_mm: Vec<f64>,
    pub per_frame_inner_under_clothing_mean_mm: Vec<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegistrationReport {
    pub units: String,
    pub frames: usize,
    pub first_frame: usize,
    /// Capture frame the clothing template was cut from (absent: shared templates).
    pub template_frame: Option<usize>,
    /// The registration the templates were read from (`--templates`).
    pub templates_from: Option<std::path::PathBuf>,
    pub body_vertices: usize,
    pub clothing_vertices: usize,
    /// Summed over frames: clothing vertices closer than ε to the inner layer, or inside it.
    pub penetrating_vertices: usize,
    pub per_frame_penetrating_vertices: Vec<usize>,
    /// Summed over frames: clothing vertices closer than ε to the inner layer as its solve left
    /// it, before the clothing gave way (`inner.unobserved_mm`, `inner.clear_observed`).
    pub solved_penetrating_vertices: usize,
    /// Per frame: unobserved clothing vertices, those closer than ε after the solve, those moved.
    pub per_frame_clearance: Vec<crate::ClearanceCounts>,
    /// Per frame: vertices labelled clothing that the rim trim left out of the clothing
    /// registration's region (`clothing.rim_rings`).
    #[serde(default)]
    pub per_frame_rim_trimmed: Vec<usize>,
    /// Per frame: the clothing layer's boundary's mean outward move after the ICP (mm,
    /// `clothing.extend_max_mm`).
    #[serde(default)]
    pub per_frame_rim_extension_mm: Vec<f32>,
    /// Per frame: the clothing layer's mean residual against the views' outlines before the
    /// silhouette fit (mm, positive: inside; `clothing.silhouette_passes`).
    #[serde(default)]
    pub per_frame_silhouette_residual_mm: Vec<f32>,
    /// Stage 0: shape-target weights fitted to the measured bone lengths (empty: not run).
    #[serde(default)]
    pub body_shape: Vec<(String, f32)>,
    /// Bones measured from the keypoints (those `applied` changed the rig).
    pub bones: Vec<BoneEstimate>,
    /// The shape-space fit of the whole-body template: target name → weight, and the mean
    /// distance to the fused surface where it is not clothing (mm).
    pub shape_weights: Option<Vec<(String, f32)>>,
    pub shape_fit_visible_mean_mm: Option<f32>,
    /// Inner-layer solves: the template's, and per frame (iterations, worst E_out violation).
    pub inner_template_solve: SolveReport,
    pub inner_frame_solves: Vec<SolveReport>,
    pub epsilon_mm: f32,
    pub seconds_per_frame: f64,
    /// Seconds per stage (whole sequence).
    pub stage_seconds: Vec<(String, f64)>,
    /// Present for synthetic captures (those with `gt/`).
    #[serde(flatten)]
    pub accuracy: Option<Accuracy>,
}

impl RegistrationReport {
    pub fn new(capture: &Capture, body: &BodyModel, reg: &Registration, cfg: &RegisterConfig) -> Result<Self> {
        let gt_dir = capture.root.join("gt");
        let accuracy = if gt_dir.join("registration.json").is_file() {
            Some(accuracy(capture, &RegisteredSequence::open_header(&gt_dir)?, body, reg)?)
        } else {
            None
        };
        let total: f64 = reg.stage_seconds_total();
        let penetrating = reg.penetrating_vertices(&body.mesh.faces, cfg.inner.epsilon_mm);
        Ok(RegistrationReport {
            units: "mm".into(),
            frames: reg.frames.len(),
            first_frame: reg.frames[0],
            template_frame: reg.template_frame.map(|t| reg.frames[t]),
            templates_from: reg.templates_from.clone(),
            body_vertices: body.mesh.num_vertices(),
            clothing_vertices: reg.clothing_template.mesh.num_vertices(),
            penetrating_vertices: penetrating.iter().sum(),
            per_frame_penetrating_vertices: penetrating,
            solved_penetrating_vertices: reg.clearance.iter().map(|c| c.solved_penetrating).sum(),
            per_frame_clearance: reg.clearance.clone(),
            per_frame_rim_trimmed: reg
                .labels
                .iter()
                .zip(&reg.regions)
                .map(|(l, r)| l.iter().zip(r).filter(|(l, r)| **l && !**r).count())
                .collect(),
            per_frame_rim_extension_mm: reg.rim_extension_mm.clone(),
            per_frame_silhouette_residual_mm: reg.silhouette_residual_mm.clone(),
            body_shape: reg.body_shape.clone(),
            bones: reg.bones.clone(),
            shape_weights: reg
                .shape_fit
                .as_ref()
                .map(|f| cfg.shape_targets.iter().cloned().zip(f.weights.iter().copied()).collect()),
            shape_fit_visible_mean_mm: reg.shape_fit.as_ref().map(|f| f.visible_mean_mm),
            inner_template_solve: reg.inner_template_solve,
            inner_frame_solves: reg.inner_solves.clone(),
            epsilon_mm: cfg.inner.epsilon_mm,
            seconds_per_frame: total / reg.frames.len() as f64,
            stage_seconds: reg.seconds.clone(),
            accuracy,
        })
    }

    /// `report.json` and `report.md` in `out`.
    pub fn write(&self, out: &Path) -> Result<()> {
        write_json(&out.join("report.json"), self)?;
        geometry::io::write_atomic(&out.join("report.md"), self.markdown().as_bytes())?;
        Ok(())
    }

    pub fn markdown(&self) -> String {
        let templates = match (&self.template_frame, &self.templates_from) {
            (Some(f), _) => format!("clothing template from frame {f}"),
            (None, Some(dir)) => format!("skeleton and templates from {}", dir.display()),
            (None, None) => "shared templates".to_string(),
        };
        let mut s = format!(
            "# Registration report\n\n{} frames from capture frame {}; {templates}; \
             {} body / {} clothing vertices. Lengths in mm.\n\n",
            self.frames, self.first_frame, self.body_vertices, self.clothing_vertices
        );
        if let Some(a) = &self.accuracy {
            s += "| measure (vs ground truth) | mean | p95 | target |\n|---|---|---|---|\n";
            let row = |name: &str, st: &Stat, target: &str| {
                format!("| {name} | {:.2} | {:.2} | {target} |\n", st.mean, st.p95)
            };
            s += &row("single-layer surface → outer surface", &a.single_layer_error_mm, "");
            s += &row("clothing layer → garment surface", &a.clothing_surface_error_mm, "mean ≤ 3");
            s += &row("garment's rim (hem, cuffs, collar) → clothing layer", &a.garment_rim_gap_mm, "");
            s += &row(
                "clothing layer → same garment point (correspondence, with tangential drift)",
                &a.clothing_correspondence_error_mm,
                "",
            );
            s += &row(
                "clothing texture drift (texels of the ground-truth garment texture)",
                &a.clothing_texture_drift_texels,
                "",
            );
            s += &row("inner layer vs body, under clothing", &a.inner_under_clothing_error_mm, "mean ≤ 5");
            s += &row("inner layer vs body, elsewhere", &a.inner_visible_error_mm, "");
            s += &row(
                "(baseline) single layer as inner, under clothing",
                &a.single_layer_as_inner_under_clothing_mm,
                "",
            );
            s += &row("(baseline) single layer vs visible body, per vertex", &a.single_layer_vs_visible_body_mm, "");
            s += &format!(
                "\nRig joints vs the ground-truth rig: mean {:.2} mm, worst {:.2} mm.\n",
                a.rig_joint_error_mm.mean, a.rig_joint_max_error_mm
            );
            let g = &a.segmentation_accuracy;
            s += &format!(
                "\nSegmentation accuracy: vote {:.4} ({:.2} % undetermined), after the MRF {:.4}.\n",
                g.vote,
                100.0 * g.undetermined,
                g.mrf
            );
        } else {
            s += "No ground truth (`gt/`) in the capture: accuracy not scored.\n";
        }
        if !self.per_frame_rim_trimmed.is_empty() {
            let t = &self.per_frame_rim_trimmed;
            s += &format!(
                "\nRim trim: {:.1} vertices labelled clothing per frame left out of the clothing region (at most {}).\n",
                t.iter().sum::<usize>() as f64 / t.len() as f64,
                t.iter().max().unwrap_or(&0)
            );
        }
        if !self.per_frame_rim_extension_mm.is_empty() {
            let e = &self.per_frame_rim_extension_mm;
            s += &format!(
                "\nRim extension: the clothing boundary moved outward {:.1} mm per frame on average after the ICP.\n",
                e.iter().sum::<f32>() / e.len() as f32
            );
        }
        if !self.per_frame_silhouette_residual_mm.is_empty() {
            let e = &self.per_frame_silhouette_residual_mm;
            s += &format!(
                "\nSilhouette fit: the clothing layer lay {:.1} mm inside the views' outlines per frame on average before it (negative: outside).\n",
                e.iter().sum::<f32>() / e.len() as f32
            );
        }
        if !self.body_shape.is_empty() {
            let w: Vec<String> = self.body_shape.iter().map(|(n, w)| format!("{n} {w:.2}")).collect();
            s += &format!("\nBody shape from the bone lengths (stage 0): {}.\n", w.join(", "));
        }
        if !self.bones.is_empty() {
            s += "\n| bone (from keypoints) | template | measured | std. error | noise σ | frames | used |\n\
                  |---|---|---|---|---|---|---|\n";
            for b in &self.bones {
                s += &format!(
                    "| {} → {} | {:.1} | {:.1} | {:.2} | {:.1} | {} | {} |\n",
                    b.parent,
                    b.joint,
                    b.template_mm,
                    b.measured_mm,
                    b.stderr_mm,
                    b.noise_mm,
                    b.frames,
                    if b.applied { "yes" } else { "no" }
                );
            }
        }
        let sum = |f: fn(&crate::ClearanceCounts) -> usize| self.per_frame_clearance.iter().map(f).sum::<usize>();
        let (unobserved, observed, cleared) =
            (sum(|c| c.unobserved), sum(|c| c.observed_penetrating), sum(|c| c.cleared));
        s += &format!(
            "\nPenetrating clothing vertices (closer than ε = {} mm to the inner layer, or inside), all frames: {} (target 0). \
             After the inner-layer solve: {} ({observed} of them observed, off the boundary rings); then {cleared} clothing \
             vertices moved out to keep ε ({unobserved} unobserved by the scans).\n\n\
             | stage | seconds | per frame |\n|---|---|---|\n",
            self.epsilon_mm, self.penetrating_vertices, self.solved_penetrating_vertices
        );
        for (name, sec) in &self.stage_seconds {
            s += &format!("| {name} | {sec:.1} | {:.2} |\n", sec / self.frames as f64);
        }
        s += &format!("| **total** | | **{:.2}** |\n", self.seconds_per_frame);
        s
    }
}

impl Registration {
    fn stage_seconds_total(&self) -> f64 {
        self.seconds.iter().map(|(_, s)| s).sum()
    }
}

#[derive(Deserialize)]
struct SubjectJson {
    body_clothing_labels: Vec<u8>,
}

/// Scores `reg` against the ground-truth sequence of a synthetic capture.
fn accuracy(capture: &Capture, gt: &RegisteredSequence, body: &BodyModel, reg: &Registration) -> Result<Accuracy> {
    let subject_path = capture.root.join("gt/subject.json");
    let subject: SubjectJson = read_json(&subject_path)?;
    let nb = body.mesh.num_vertices();
    if gt.body.mesh.num_vertices() != nb || subject.body_clothing_labels.len() != nb {
        return Err(DataError::invalid(
            &subject_path,
            format!(
                "the ground-truth body has {} vertices ({} labels), the registration's {nb}",
                gt.body.mesh.num_vertices(),
                subject.body_clothing_labels.len()
            ),
        ));
    }
    let covered: Vec<bool> = subject.body_clothing_labels.iter().map(|&l| l != 0).collect();
    // The visible body: faces with no covered vertex.
    let visible_faces: Vec<bool> = body.mesh.faces.iter().map(|f| f.iter().all(|&v| !covered[v as usize])).collect();
    let gt_rim: Vec<u32> = gt.garment.mesh.boundary_loops().concat();
    let per_frame: Vec<Result<FrameScores>> = (0..reg.frames.len())
        .into_par_iter()
        .map(|i| {
            let f = reg.frames[i];
            let gt_body = TriMesh::new(gt.body_vertices(f)?, gt.body.mesh.faces.clone());
            let gt_garment = TriMesh::new(gt.garment_vertices(f)?, gt.garment.mesh.faces.clone());
            let garment_bvh = TriangleBvh::new(&gt_garment);
            let clothing_bvh =
                TriangleBvh::new(&TriMesh::new(reg.clothing[i].clone(), reg.clothing_template.mesh.faces.clone()));
            let visible = gt_body.submesh_by_faces(&visible_faces).mesh;
            let mut outer = gt_garment.clone();
            let off = outer.positions.len() as u32;
            outer.positions.extend(&visible.positions);
            outer.faces.extend(visible.faces.iter().map(|f| f.map(|v| v + off)));
            let outer_bvh = TriangleBvh::new(&outer);
            let dist = |bvh: &TriangleBvh, p: &[Vec3]| -> Vec<f32> {
                p.iter().map(|p| bvh.closest_point(*p).map_or(f32::INFINITY, |h| h.distance)).collect()
            };
            let (mut under, mut elsewhere, mut baseline, mut drift) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for v in 0..nb {
                let e = (reg.inner[i][v] - gt_body.positions[v]).length();
                if covered[v] {
                    under.push(e);
                    baseline.push((reg.tracking.tracked[i][v] - gt_body.positions[v]).length());
                } else {
                    elsewhere.push(e);
                    drift.push((reg.tracking.tracked[i][v] - gt_body.positions[v]).length());
                }
            }
            Ok(FrameScores {
                single: dist(&outer_bvh, &reg.tracking.tracked[i]),
                clothing: dist(&garment_bvh, &reg.clothing[i]),
                rim_gap: dist(
                    &clothing_bvh,
                    &gt_rim.iter().map(|&v| gt_garment.positions[v as usize]).collect::<Vec<_>>(),
                ),
                under,
                elsewhere,
                baseline,
                drift,
                vote: reg.votes[i].accuracy(&covered),
                undetermined: reg.votes[i].labels.iter().filter(|l| l.is_none()).count() as f64 / nb as f64,
                mrf: reg.labels[i].iter().zip(&covered).filter(|(a, b)| a == b).count() as f64 / nb as f64,
            })
        })
        .collect();
    let scores: Vec<FrameScores> = per_frame.into_iter().collect::<Result<_>>()?;
    let n = scores.len() as f64;
    let joint_errors: Vec<f32> = reg
        .rig
        .names
        .iter()
        .zip(&reg.rig.rest)
        .filter_map(|(name, p)| Some((gt.rig.rest[gt.rig.index(name)?] - *p).length()))
        .collect();
    let cat = |f: fn(&FrameScores) -> &Vec<f32>| {
        Stat::of(&scores.iter().flat_map(|s| f(s).iter().copied()).collect::<Vec<f32>>())
    };
    let reference = DriftReference::open(&capture.root)?
        .ok_or_else(|| DataError::invalid(&capture.root.join("gt"), "no ground-truth registration"))?;
    let clothing: Vec<(usize, Vec<Vec3>)> = reg.frames.iter().copied().zip(reg.clothing.iter().cloned()).collect();
    let drift = reference.score(&reg.clothing_template.to_body, &clothing)?;
    Ok(Accuracy {
        single_layer_error_mm: cat(|s| &s.single),
        segmentation_accuracy: SegmentationAccuracy {
            vote: scores.iter().map(|s| s.vote).sum::<f64>() / n,
            mrf: scores.iter().map(|s| s.mrf).sum::<f64>() / n,
            undetermined: scores.iter().map(|s| s.undetermined).sum::<f64>() / n,
        },
        clothing_surface_error_mm: cat(|s| &s.clothing),
        garment_rim_gap_mm: cat(|s| &s.rim_gap),
        clothing_correspondence_error_mm: drift.correspondence_error_mm,
        clothing_texture_drift_texels: drift.texture_drift_texels,
        inner_under_clothing_error_mm: cat(|s| &s.under),
        inner_visible_error_mm: cat(|s| &s.elsewhere),
        single_layer_as_inner_under_clothing_mm: cat(|s| &s.baseline),
        single_layer_vs_visible_body_mm: cat(|s| &s.drift),
        rig_joint_max_error_mm: joint_errors.iter().copied().fold(0.0f32, f32::max) as f64,
        rig_joint_error_mm: Stat::of(&joint_errors),
        per_frame_clothing_mean_mm: scores.iter().map(|s| Stat::of(&s.clothing).mean).collect(),
        per_frame_inner_under_clothing_mean_mm: scores.iter().map(|s| Stat::of(&s.under).mean).collect(),
    })
}

struct FrameScores {
    single: Vec<f32>,
    clothing: Vec<f32>,
    rim_gap: Vec<f32>,
    under: Vec<f32>,
    elsewhere: Vec<f32>,
    baseline: Vec<f32>,
    drift: Vec<f32>,
    vote: f64,
    undetermined: f64,
    mrf: f64,
}

//! The stages in order over a capture folder: the solvers of this crate's stage modules run over a capture's scans, 3-D keypoints, cameras and part-label images,
//! written as a [`RegisteredSequence`] (the layout the dataset builder reads) with per-frame
//! labels, the tracked single-layer surfaces and a report. Lengths in millimetres throughout.
//!
//! ```text
//! REGISTERED/
//!   (the registered-sequence layout of `data::registered`, plus)
//!   register.json          the resolved RegisterConfig
//!   tracked/<frame>.ply    stage 1: tracked single-layer surface (body topology), mm
//!   labels/<frame>.json    stage 2: per body vertex, vote (1 outer, 0 inner, -1 undetermined) and MRF label
//!   inner_template.obj     stage 6: V^t, rest pose, mm
//!   report.json, report.md timings, penetration and, for synthetic captures, accuracy vs gt/
//! ```

use data::capture::{Capture, frame_name, write_json};
use data::error::{DataError, Result};
use data::registered::{RegisteredSequence, Template};
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::lbs::{inverse_lbs, pose_vertices, skinning_transforms};
use geometry::mesh::TriMesh;
use geometry::obj::write_obj;
use geometry::ply::write_ply;
use crate::body_shape::{BoneLength, fit_bone_lengths};
use crate::clothing::{
    ClothingTemplate, biharmonic_init, boundary_aware_nicp, clothing_template, target_region,
};
use crate::inner::{
    FrameSolver, SolveReport, fuse_rest_surfaces, inner_template_report, keep_clear, penetrating_vertices,
    within_epsilon,
};
use crate::segmentation::{LabelView, VoteResult, segment};
use crate::shape_prior::{ShapeFit, ShapeSpace};
use crate::skeleton_fit::{BoneEstimate, follow_rig, personalise_rig};
use crate::tracking::{FrameObservation, TrackingResult, track_sequence, track_sequence_with_rest};
use geometry::rig::Rig;
use geometry::skeleton::{Pose, axis_angle_to_mat3, forward_kinematics};
use geometry::spatial::PointKdTree;
use geometry::targets::Target;
use rayon::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use crate::config::{RegisterConfig, WholeBody};
use crate::shared;
use crate::shared::SharedTemplates;

/// `progress(stage, done, total)`.
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// Everything the stages produce, in memory (the registered frames in `frames` order).
pub struct Registration {
    /// Capture frame of each registered frame.
    pub frames: Vec<usize>,
    /// The body rig with the bone lengths measured from the keypoints (the template's when
    /// `skeleton.enabled` is off): every pose below is of this rig.
    pub rig: Rig,
    /// Stage 0's shape-target weights (empty when it did not run).
    pub body_shape: Vec<(String, f32)>,
    /// Bones measured from the keypoints (those `applied` changed `rig`).
    pub bones: Vec<BoneEstimate>,
    pub tracking: TrackingResult,
    pub votes: Vec<VoteResult>,
    pub labels: Vec<Vec<bool>>,
    /// Registered frame the clothing template was cut from (`None`: the templates were shared).
    pub template_frame: Option<usize>,
    /// Where the shared templates came from (`--templates`).
    pub templates_from: Option<std::path::PathBuf>,
    pub clothing_template: ClothingTemplate,
    /// Posed clothing layer per frame (template topology).
    pub clothing: Vec<Vec<Vec3>>,
    /// Per frame: how the clothing layer was kept ε from the inner layer.
    pub clearance: Vec<ClearanceCounts>,
    /// The shape-space fit of the whole-body template (with `WholeBody::ShapeSpace`).
    pub shape_fit: Option<ShapeFit>,
    /// `V^t`, rest pose (body topology).
    pub inner_template: Vec<Vec3>,
    /// How the template solve went.
    pub inner_template_solve: SolveReport,
    /// Posed inner layer per frame (body topology).
    pub inner: Vec<Vec<Vec3>>,
    /// How each frame's inner-layer solve went.
    pub inner_solves: Vec<SolveReport>,
    /// Seconds per stage, in order.
    pub seconds: Vec<(String, f64)>,
}

/// One frame's clothing vertices: unobserved ones (`inner.unobserved_mm`), those closer than ε
/// to the inner layer as the solve left it (all; those that pushed: observed, off the boundary
/// rings), and those then moved out to keep ε.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClearanceCounts {
    pub unobserved: usize,
    pub solved_penetrating: usize,
    pub observed_penetrating: usize,
    pub cleared: usize,
}

/// The shape space of `cfg.shape_targets` on `body`'s vertices, from the targets in `dir`, with
/// each target's displacement of the rig's joints (the rig `rig` re-read on the shaped mesh).
pub fn shape_space(body: &BodyModel, dir: &Path, rig: &Path, cfg: &RegisterConfig) -> Result<ShapeSpace> {
    let (mut basis, mut joints) = (Vec::new(), Vec::new());
    for name in &cfg.shape_targets {
        let path = dir.join(format!("{name}.target.gz"));
        let t = Target::read(&path)?;
        let mut shaped = body.source.clone();
        t.apply(&mut shaped.positions, 1.0).map_err(|m| DataError::invalid(&path, m))?;
        let moved = Rig::load(rig, &shaped, 1.0)?;
        joints.push(moved.rest.iter().zip(&body.rig.rest).map(|(a, b)| *a - *b).collect());
        basis.push(
            body.vertex_to_source
                .iter()
                .map(|&s| shaped.positions[s as usize] - body.source.positions[s as usize])
                .collect(),
        );
    }
    Ok(ShapeSpace { mean: body.mesh.positions.clone(), basis, names: cfg.shape_targets.clone(), joints })
}

/// Stage 0 (`crate::body_shape`): the target weights that fit the bone lengths the
/// keypoints measure, and the template's rig and rest shape with them; the template itself
/// without a shape space (or with `body_shape.enabled` off). Returns the shaped rig, the shaped
/// rest shape (mm) and the weights by target name. `keypoints[frame][joint]` as in
/// `personalise_rig` (bones need `skeleton.min_frames` frames).
pub fn body_shape(
    body: &BodyModel,
    shape: Option<&ShapeSpace>,
    keypoints: &[&[Option<Vec3>]],
    cfg: &RegisterConfig,
) -> (Rig, Vec<Vec3>, Vec<(String, f32)>) {
    let Some(space) = shape.filter(|s| cfg.body_shape.enabled && !s.joints.is_empty()) else {
        return (body.rig.clone(), body.mesh.positions.clone(), Vec::new());
    };
    let measure = crate::skeleton_fit::SkeletonConfig { enabled: true, ..cfg.skeleton.clone() };
    let (_, measured) = personalise_rig(&body.rig, keypoints, &measure);
    let bones: Vec<BoneLength> = measured
        .iter()
        .filter_map(|b| {
            Some(BoneLength {
                joint: body.rig.index(&b.joint)?,
                parent: body.rig.index(&b.parent)?,
                length_mm: b.measured_mm,
                stderr_mm: b.stderr_mm,
            })
        })
        .collect();
    let w = fit_bone_lengths(&body.rig.rest, &space.joints, &bones, &cfg.body_shape);
    let rig = Rig { rest: space.shaped_joints(&body.rig.rest, &w), ..body.rig.clone() };
    (rig, space.shaped(&w), space.names.iter().cloned().zip(w).collect())
}

/// Runs every stage on the capture frames `frames` with `body` as the whole-body template
/// (`shape` its shape space, needed with `WholeBody::ShapeSpace`). With `shared`, the skeleton,
/// rest shape, clothing template and `V^t` are another part's (see [`shared`]) and only the
/// per-frame stages run.
pub fn register(
    capture: &Capture,
    body: &BodyModel,
    shape: Option<&ShapeSpace>,
    cfg: &RegisterConfig,
    frames: &[usize],
    shared: Option<&SharedTemplates>,
    progress: Progress,
) -> Result<Registration> {
    let capture_json = capture.root.join("capture.json");
    if frames.is_empty() {
        return Err(DataError::invalid(&capture.root, "no frames to register"));
    }
    if let Some(&f) = frames.iter().find(|&&f| f >= capture.meta.num_frames) {
        return Err(DataError::invalid(
            &capture_json,
            format!("frame {f} is past the capture's {} frames", capture.meta.num_frames),
        ));
    }
    let mut seg_cfg = cfg.segmentation.clone();
    if let Some((&label, _)) = capture.meta.labels.iter().find(|(_, n)| n.as_str() == "upper_clothing") {
        seg_cfg.outer_label = label;
    }
    let mut seconds = Vec::new();
    let mut clock = Instant::now();
    let mut lap = |name: &str, seconds: &mut Vec<(String, f64)>| {
        seconds.push((name.to_string(), clock.elapsed().as_secs_f64()));
        clock = Instant::now();
    };

    // Observations: fused scans and the 3-D keypoints of the rig's joints (matched by name).
    let joint_of_keypoint: Vec<Option<usize>> =
        body.rig.names.iter().map(|n| capture.meta.keypoint_names.iter().position(|k| k == n)).collect();
    if joint_of_keypoint.iter().all(Option::is_none) {
        return Err(DataError::invalid(
            &capture_json,
            format!("no keypoint is named like a joint of the body rig ({}, …)", body.rig.names[0]),
        ));
    }
    let loaded: Vec<Result<(geometry::ply::PlyData, Vec<Option<Vec3>>)>> =
        per_frame("load", frames.len(), progress, |i| {
            let scan = capture.read_scan(frames[i])?;
            let k3 = capture.read_keypoints3d(frames[i])?;
            let kp = joint_of_keypoint.iter().map(|k| k.map(|k| k3[k]).filter(|p| p.is_finite())).collect();
            Ok((scan, kp))
        });
    let loaded: Vec<_> = loaded.into_iter().collect::<Result<_>>()?;
    let observations: Vec<FrameObservation> = loaded
        .iter()
        .map(|(s, kp)| FrameObservation {
            scan_points: &s.positions,
            scan_normals: s.normals.as_deref(),
            joint_keypoints: kp,
        })
        .collect();
    lap("load", &mut seconds);

    // Stage 1: the skeleton personalised from the keypoints (the template carried with it), then
    // single-layer tracking.
    let faces = &body.mesh.faces;
    // `carried`: the body template (shaped by stage 0) carried with the personalised skeleton.
    let mut body_shape_weights = Vec::new();
    let (rig, bones, carried, tracking) = match shared {
        Some(t) => {
            let rest = TriMesh::new(t.rest.clone(), faces.clone());
            let tracking =
                track_sequence_with_rest(&t.rig, &body.weights, &rest, &observations, &cfg.tracking, progress);
            (t.rig.clone(), Vec::new(), None, tracking)
        }
        None => {
            let keypoints: Vec<&[Option<Vec3>]> = loaded.iter().map(|(_, kp)| kp.as_slice()).collect();
            let (shaped_rig, shaped, weights) = body_shape(body, shape, &keypoints, cfg);
            body_shape_weights = weights;
            let (rig, bones) = personalise_rig(&shaped_rig, &keypoints, &cfg.skeleton);
            let carried = TriMesh::new(follow_rig(&shaped, &body.weights, &shaped_rig, &rig), faces.clone());
            let tracking = track_sequence(&rig, &body.weights, &carried, &observations, &cfg.tracking, progress);
            (rig, bones, Some(carried.positions), tracking)
        }
    };
    drop(observations);
    drop(loaded);
    lap("tracking", &mut seconds);
    let transforms: Vec<_> =
        tracking.poses.iter().map(|p| skinning_transforms(&rig, &forward_kinematics(&rig, p))).collect();

    // Stage 2: mesh segmentation per frame (vote + MRF).
    check_cameras_see_the_subject(capture, &tracking.tracked[0])?;
    let segmented: Vec<Result<(VoteResult, Vec<bool>)>> = per_frame("segmentation", frames.len(), progress, |i| {
        let f = frames[i];
        let images = (0..capture.cameras.len())
            .map(|c| {
                let im = capture.read_segmentation(c, f)?;
                let cam = &capture.cameras[c];
                if im.width != cam.width as usize || im.height != cam.height as usize {
                    return Err(DataError::invalid(
                        &capture.segmentation_path(c, f),
                        format!("{}×{} labels for a {}×{} camera", im.width, im.height, cam.width, cam.height),
                    ));
                }
                Ok(im)
            })
            .collect::<Result<Vec<_>>>()?;
        let views: Vec<LabelView> =
            capture.cameras.iter().zip(&images).map(|(camera, im)| LabelView { camera, labels: &im.data }).collect();
        let mesh = TriMesh::new(tracking.tracked[i].clone(), faces.clone());
        Ok(segment(&mesh, &views, &seg_cfg))
    });
    let (votes, labels): (Vec<VoteResult>, Vec<Vec<bool>>) =
        segmented.into_iter().collect::<Result<Vec<_>>>()?.into_iter().unzip();
    lap("segmentation", &mut seconds);

    // Stage 3: the clothing template from one frame, unposed (or the shared one).
    let (template, template_frame) = match shared {
        Some(t) => (t.clothing.clone(), None),
        None => {
            let (template, frame) =
                cut_clothing_template(capture, body, cfg, frames, &tracking, &transforms, &labels, &seg_cfg)?;
            (template, Some(frame))
        }
    };
    lap("clothing template", &mut seconds);

    // Stages 4–5 per frame: biharmonic initialisation, then boundary-aware non-rigid ICP.
    let clothing: Vec<Vec<Vec3>> = per_frame("clothing", frames.len(), progress, |i| {
        let tracked = TriMesh::new(tracking.tracked[i].clone(), faces.clone());
        let (target, loops) = target_region(&tracked, &labels[i]);
        let init = pose_vertices(&rig, &template.weights, &template.mesh.positions, &tracking.poses[i]);
        if target.mesh.faces.is_empty() {
            init
        } else {
            let init = biharmonic_init(&init, &template, &target.mesh, &loops);
            boundary_aware_nicp(&init, &template, &target.mesh, &loops, &cfg.clothing)
        }
    });
    lap("clothing registration", &mut seconds);

    // Stage 6: inner-layer template from the fused rest-pose surfaces of evenly spaced frames,
    // coupled to the whole-body template: stage 1's personalised rest shape, or the body
    // template refitted in its shape space (about the template carried with the skeleton) to
    // the fused surface where it is not clothing. Or the shared one.
    progress("inner template", 0, 1);
    let (shape_fit, inner_template, inner_template_solve) = match (shared, carried) {
        (Some(t), _) => (None, t.inner_template.clone(), SolveReport::default()),
        (None, carried) => {
            let mean = carried.expect("estimated with the skeleton");
            inner_layer_template(body, shape, cfg, &tracking, &transforms, &labels, mean, &capture.root)?
        }
    };
    progress("inner template", 1, 1);
    lap("inner template", &mut seconds);

    // Stage 7 per frame. The clothing vertices of the whole-body surface V̂_i are those of the
    // registered clothing layer (its vertices map to body vertices), so the ε clearance is kept
    // from the mesh that is rendered above the inner layer. Those no scan observed and those on
    // the clothing's boundary rings do not push; the clothing gives way afterwards (see
    // `crate::inner`, "Unobserved clothing").
    let in_template = {
        let mut m = vec![false; body.mesh.num_vertices()];
        template.to_body.iter().for_each(|&b| m[b as usize] = true);
        m
    };
    let solver = FrameSolver::new(&TriMesh::new(inner_template.clone(), faces.clone()), &cfg.inner);
    let unobserved_mm = cfg.inner.unobserved_mm;
    let near_boundary = boundary_rings(&template, cfg.inner.boundary_rings);
    let solved: Vec<Result<_>> = per_frame("inner layer", frames.len(), progress, |i| {
        let mut surface = tracking.tracked[i].clone();
        for (t, &b) in template.to_body.iter().enumerate() {
            surface[b as usize] = clothing[i][t];
        }
        let s: Vec<bool> = labels[i].iter().zip(&in_template).map(|(l, t)| *l || *t).collect();
        // Clothing vertices no scan point observed.
        let unobserved: Vec<bool> = if unobserved_mm > 0.0 {
            let scan = capture.read_scan(frames[i])?;
            let kd = PointKdTree::new(&scan.positions);
            clothing[i].iter().map(|p| kd.nearest(*p).is_none_or(|(_, d)| d > unobserved_mm)).collect()
        } else {
            vec![false; clothing[i].len()]
        };
        // They and the boundary's rings push nothing; they give way afterwards.
        let free: Vec<bool> = unobserved.iter().zip(&near_boundary).map(|(u, b)| *u || *b).collect();
        let mut ignored = vec![false; surface.len()];
        template.to_body.iter().zip(&free).for_each(|(&b, &u)| ignored[b as usize] = u);
        let (rest, report) = solver.solve(&rig, &body.weights, &tracking.poses[i], &surface, &s, Some(&ignored), None);
        let inner = pose_vertices(&rig, &body.weights, &rest, &tracking.poses[i]);
        let posed = TriMesh::new(inner.clone(), faces.clone());
        let (eps, margin) = (cfg.inner.epsilon_mm, cfg.inner.out_margin_mm);
        let close = within_epsilon(&posed, &clothing[i], eps);
        let solved_penetrating = close.iter().filter(|c| **c).count();
        let observed_penetrating = close.iter().zip(&free).filter(|(c, f)| **c && !**f).count();
        let movable = if cfg.inner.clear_observed { vec![true; free.len()] } else { free };
        let mut layer = clothing[i].clone();
        let cleared = keep_clear(&posed, &mut layer, &movable, eps, margin);
        let unobserved = unobserved.iter().filter(|u| **u).count();
        let counts = ClearanceCounts { unobserved, solved_penetrating, observed_penetrating, cleared };
        Ok((inner, report, layer, counts))
    });
    let mut inner = Vec::with_capacity(frames.len());
    let mut inner_solves = Vec::with_capacity(frames.len());
    let mut clearance = Vec::with_capacity(frames.len());
    let mut clothing = clothing;
    for (i, r) in solved.into_iter().enumerate() {
        let (layer, report, moved, counts) = r?;
        inner.push(layer);
        inner_solves.push(report);
        clothing[i] = moved;
        clearance.push(counts);
    }
    lap("inner layer", &mut seconds);

    Ok(Registration {
        frames: frames.to_vec(),
        rig,
        body_shape: body_shape_weights,
        bones,
        tracking,
        votes,
        labels,
        template_frame,
        templates_from: shared.map(|t| t.source.clone()),
        clothing_template: template,
        clothing,
        clearance,
        shape_fit,
        inner_template,
        inner_template_solve,
        inner,
        inner_solves,
        seconds,
    })
}

/// Stage 3 from the labels of the chosen frame: the template and the registered frame it is from.
#[allow(clippy::too_many_arguments)]
fn cut_clothing_template(
    capture: &Capture,
    body: &BodyModel,
    cfg: &RegisterConfig,
    frames: &[usize],
    tracking: &TrackingResult,
    transforms: &[Vec<glam::Affine3A>],
    labels: &[Vec<bool>],
    seg_cfg: &crate::segmentation::SegmentationConfig,
) -> Result<(ClothingTemplate, usize)> {
    let template_frame = match cfg.template_frame {
        Some(t) if t >= frames.len() => {
            return Err(DataError::invalid(
                &capture.root,
                format!("template_frame {t} is past the {} registered frames", frames.len()),
            ));
        }
        Some(t) => t,
        None => nearest_rest_pose(&tracking.poses),
    };
    let rest_surface = inverse_lbs(&tracking.tracked[template_frame], &body.weights, &transforms[template_frame]);
    let template = clothing_template(&rest_surface, &body.mesh.faces, &body.uv, &body.weights, &labels[template_frame]);
    if template.mesh.faces.is_empty() {
        return Err(DataError::invalid(
            &capture.segmentation_path(0, frames[template_frame]),
            format!(
                "no upper clothing (label {}) found on the tracked surface of frame {}",
                seg_cfg.outer_label,
                frame_name(frames[template_frame])
            ),
        ));
    }
    Ok((template, template_frame))
}

/// Stage 6: the shape-space fit (with `WholeBody::ShapeSpace`, about `mean`), `V^t` and its solve.
#[allow(clippy::too_many_arguments)]
fn inner_layer_template(
    body: &BodyModel,
    shape: Option<&ShapeSpace>,
    cfg: &RegisterConfig,
    tracking: &TrackingResult,
    transforms: &[Vec<glam::Affine3A>],
    labels: &[Vec<bool>],
    mean: Vec<Vec3>,
    capture_root: &Path,
) -> Result<(Option<ShapeFit>, Vec<Vec3>, SolveReport)> {
    let n = tracking.tracked.len();
    let k = cfg.inner_template_frames.min(n);
    let sampled: Vec<usize> = (0..k).map(|j| (j * n) / k).collect();
    let rest_surfaces: Vec<Vec<Vec3>> =
        sampled.par_iter().map(|&i| inverse_lbs(&tracking.tracked[i], &body.weights, &transforms[i])).collect();
    let sampled_labels: Vec<Vec<bool>> = sampled.iter().map(|&i| labels[i].clone()).collect();
    let (fused, fused_labels) = fuse_rest_surfaces(&rest_surfaces, &sampled_labels);
    let shape_fit = match (cfg.whole_body, shape) {
        (WholeBody::Tracked, _) => None,
        (WholeBody::ShapeSpace, Some(space)) => {
            let space = ShapeSpace { mean, ..space.clone() };
            let visible: Vec<bool> = fused_labels.iter().map(|c| !c).collect();
            Some(space.fit(&fused, &visible, &cfg.shape_fit))
        }
        (WholeBody::ShapeSpace, None) => {
            return Err(DataError::invalid(
                capture_root,
                "whole_body = \"shape_space\" needs the body's shape targets",
            ));
        }
    };
    let whole_body = TriMesh::new(
        shape_fit.as_ref().map_or_else(|| tracking.rest.clone(), |f| f.shape.clone()),
        body.mesh.faces.clone(),
    );
    let (inner_template, inner_template_solve) = inner_template_report(&whole_body, &fused, &fused_labels, &cfg.inner);
    Ok((shape_fit, inner_template, inner_template_solve))
}

/// `f(i)` for every registered frame `i < n` in parallel, reporting `progress(stage, done, n)`.
fn per_frame<T: Send>(stage: &str, n: usize, progress: Progress, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let done = AtomicUsize::new(0);
    progress(stage, 0, n);
    (0..n)
        .into_par_iter()
        .map(|i| {
            let x = f(i);
            progress(stage, done.fetch_add(1, Ordering::Relaxed) + 1, n);
            x
        })
        .collect()
}

/// Per clothing-template vertex: fewer than `rings` edges from the template's boundary loops.
fn boundary_rings(template: &ClothingTemplate, rings: usize) -> Vec<bool> {
    let n = template.mesh.num_vertices();
    let neighbours = template.mesh.neighbours();
    let mut ring = vec![usize::MAX; n];
    let mut front: Vec<usize> = template.boundary_loops.iter().flatten().map(|&v| v as usize).collect();
    front.iter().for_each(|&v| ring[v] = 0);
    for r in 1..rings {
        front = front
            .iter()
            .flat_map(|&v| neighbours[v].iter().map(|&u| u as usize))
            .filter(|&u| ring[u] == usize::MAX)
            .collect();
        front.iter().for_each(|&u| ring[u] = r);
    }
    ring.iter().map(|&r| r < rings).collect()
}

/// A camera that sees none of the subject would cast no vote: almost always a calibration error.
fn check_cameras_see_the_subject(capture: &Capture, surface: &[Vec3]) -> Result<()> {
    for cam in &capture.cameras {
        let seen = surface.iter().filter(|p| cam.project(**p).is_some_and(|(px, _)| cam.in_image(px))).count();
        if seen == 0 {
            return Err(DataError::invalid(
                &capture.root.join("cameras.json"),
                format!("camera '{}' sees none of the tracked subject (check its calibration)", cam.name),
            ));
        }
    }
    Ok(())
}

/// The frame whose non-root joint rotations are nearest the rest pose (sum of squared angles).
fn nearest_rest_pose(poses: &[Pose]) -> usize {
    let cost = |p: &Pose| -> f32 {
        p.rotations
            .iter()
            .skip(1)
            .map(|r| axis_angle_to_mat3(*r).to_cols_array())
            .map(|m| 3.0 - m[0] - m[4] - m[8])
            .sum()
    };
    (0..poses.len()).min_by(|&a, &b| cost(&poses[a]).total_cmp(&cost(&poses[b]))).unwrap_or(0)
}

impl Registration {
    /// Writes the registered sequence (the dataset builder's input), labels, tracked surfaces,
    /// `V^t` and the config under `out`; every file atomically.
    pub fn write(&self, body: &BodyModel, cfg: &RegisterConfig, out: &Path, progress: Progress) -> Result<()> {
        write_json(&out.join("register.json"), cfg)?;
        write_ply(&out.join(shared::TRACKED_REST), &self.tracking.rest, None, &body.mesh.faces)?;
        let t = &self.clothing_template;
        let seq = RegisteredSequence {
            root: out.to_path_buf(),
            rig: self.rig.clone(),
            body: Template {
                mesh: TriMesh::new(self.inner_template.clone(), body.mesh.faces.clone()),
                uv: body.uv.clone(),
            },
            body_weights: body.weights.clone(),
            garment: Template { mesh: t.mesh.clone(), uv: t.uv.clone() },
            garment_weights: t.weights.clone(),
            garment_to_body: t.to_body.clone(),
            poses: self.tracking.poses.clone(),
            capture_frames: self.frames.clone(),
        };
        seq.write_header(out)?;
        write_obj(
            &out.join("inner_template.obj"),
            &self.inner_template,
            &body.mesh.faces,
            Some((&body.uv.uvs, &body.uv.face_uvs)),
        )?;
        per_frame("write", self.frames.len(), progress, |i| -> Result<()> {
            let inner = TriMesh::new(self.inner[i].clone(), body.mesh.faces.clone());
            let clothing = TriMesh::new(self.clothing[i].clone(), t.mesh.faces.clone());
            RegisteredSequence::write_frame(out, i, &inner, &clothing)?;
            write_ply(
                &out.join("tracked").join(format!("{}.ply", frame_name(i))),
                &self.tracking.tracked[i],
                None,
                &body.mesh.faces,
            )?;
            let vote: Vec<i8> = self.votes[i].labels.iter().map(|l| l.map_or(-1, i8::from)).collect();
            let mrf: Vec<u8> = self.labels[i].iter().map(|&l| u8::from(l)).collect();
            write_json(
                &out.join("labels").join(format!("{}.json", frame_name(i))),
                &serde_json::json!({ "capture_frame": self.frames[i], "vote": vote, "mrf": mrf }),
            )?;
            Ok(())
        })
        .into_iter()
        .collect()
    }

    /// Per frame, the clothing vertices closer than `epsilon_mm` to the posed inner layer, or
    /// inside it.
    pub fn penetrating_vertices(&self, faces: &[[u32; 3]], epsilon_mm: f32) -> Vec<usize> {
        (0..self.frames.len())
            .into_par_iter()
            .map(|i| {
                penetrating_vertices(
                    &TriMesh::new(self.inner[i].clone(), faces.to_vec()),
                    &self.clothing[i],
                    epsilon_mm,
                )
            })
            .collect()
    }
}

//! Stage 6 (the inner-layer template `V^t`) and stage 7 (the inner layer of every frame, and
//! the clothing kept ε above it).

use super::{ClearanceCounts, Inputs, per_frame};
use crate::clothing::ClothingTemplate;
use crate::config::WholeBody;
use crate::inner::{FrameSolver, SolveReport, fuse_rest_surfaces, inner_template, keep_clear, within_epsilon};
use crate::shape_prior::{ShapeFit, ShapeSpace};
use crate::tracking::TrackingResult;
use data::error::{DataError, Result};
use geometry::Vec3;
use geometry::lbs::{inverse_lbs, pose_vertices};
use geometry::mesh::TriMesh;
use geometry::rig::Rig;
use geometry::spatial::PointKdTree;
use rayon::prelude::*;

/// Stage 6: the shape-space fit (with `WholeBody::ShapeSpace`, about `mean`), `V^t` and its solve.
pub fn inner_layer_template(
    inputs: &Inputs,
    tracking: &TrackingResult,
    transforms: &[Vec<glam::Affine3A>],
    labels: &[Vec<bool>],
    mean: Vec<Vec3>,
) -> Result<(Option<ShapeFit>, Vec<Vec3>, SolveReport)> {
    let Inputs { body, shape, cfg, .. } = *inputs;
    let capture_root = &inputs.capture.root;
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
    let (inner_template, inner_template_solve) = inner_template(&whole_body, &fused, &fused_labels, &cfg.inner);
    Ok((shape_fit, inner_template, inner_template_solve))
}

/// What stage 7 produces, per registered frame.
pub struct InnerFrames {
    /// Posed inner layer (body topology).
    pub inner: Vec<Vec<Vec3>>,
    pub solves: Vec<SolveReport>,
    /// The clothing layer after it was kept ε from the inner layer.
    pub clothing: Vec<Vec<Vec3>>,
    pub clearance: Vec<ClearanceCounts>,
}

/// Stage 7 per frame. The clothing vertices of the whole-body surface V̂_i are those of the
/// registered clothing layer (its vertices map to body vertices), so the ε clearance is kept
/// from the mesh that is rendered above the inner layer. Those no scan observed and those on
/// the clothing's boundary rings do not push, nor do the vertices labelled clothing that the
/// clothing layer leaves uncovered; the clothing gives way afterwards (see
/// `crate::inner`, "Unobserved clothing").
pub fn inner_frames(
    inputs: &Inputs,
    rig: &Rig,
    tracking: &TrackingResult,
    labels: &[Vec<bool>],
    template: &ClothingTemplate,
    clothing: Vec<Vec<Vec3>>,
    inner_template: &[Vec3],
) -> Result<InnerFrames> {
    let Inputs { capture, body, cfg, frames, progress, .. } = *inputs;
    let faces = &body.mesh.faces;
    let in_template = {
        let mut m = vec![false; body.mesh.num_vertices()];
        template.to_body.iter().for_each(|&b| m[b as usize] = true);
        m
    };
    let solver = FrameSolver::new(&TriMesh::new(inner_template.to_vec(), faces.clone()), &cfg.inner);
    let unobserved_mm = cfg.inner.unobserved_mm;
    let near_boundary = boundary_rings(template, cfg.inner.boundary_rings);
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
        // So do the vertices labelled clothing that the clothing layer does not cover: the
        // single-layer surface where it ramps down under the garment's rim (the rim trim).
        let mut ignored: Vec<bool> = labels[i].iter().zip(&in_template).map(|(l, t)| *l && !*t).collect();
        template.to_body.iter().zip(&free).for_each(|(&b, &u)| ignored[b as usize] = u);
        let (rest, report) = solver.solve(rig, &body.weights, &tracking.poses[i], &surface, &s, Some(&ignored), None);
        let inner = pose_vertices(rig, &body.weights, &rest, &tracking.poses[i]);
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
    let mut out = InnerFrames {
        inner: Vec::with_capacity(frames.len()),
        solves: Vec::with_capacity(frames.len()),
        clothing,
        clearance: Vec::with_capacity(frames.len()),
    };
    for (i, r) in solved.into_iter().enumerate() {
        let (layer, report, moved, counts) = r?;
        out.inner.push(layer);
        out.solves.push(report);
        out.clothing[i] = moved;
        out.clearance.push(counts);
    }
    Ok(out)
}

/// Per clothing-template vertex: fewer than `rings` edges from the template's boundary loops.
fn boundary_rings(template: &ClothingTemplate, rings: usize) -> Vec<bool> {
    let boundary: Vec<u32> = template.boundary_loops.concat();
    geometry::mesh::edge_distance(&template.mesh.neighbours(), &boundary).iter().map(|&r| r < rings).collect()
}

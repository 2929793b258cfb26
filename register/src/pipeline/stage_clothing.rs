//! Stage 2 (mesh segmentation per frame), stage 3 (the clothing template) and stages 4–5 (the
//! clothing registered per frame).

use super::{Inputs, Observations, per_frame};
use crate::clothing::{
    ClothingTemplate, RimDepths, SurfaceEvidence, biharmonic_init, boundary_aware_nicp, clothing_template, extend_rims,
    fit_silhouettes, peel_rims, rim_depths, surface_evidence, target_region,
};
use crate::segmentation::{LabelView, SegmentationConfig, VoteResult, segment};
use crate::tracking::TrackingResult;
use data::capture::{Capture, frame_name};
use data::error::{DataError, Result};
use data::image::Image8;
use geometry::Vec3;
use geometry::lbs::{inverse_lbs, pose_vertices};
use geometry::mesh::TriMesh;
use geometry::rig::Rig;
use geometry::skeleton::{Pose, axis_angle_to_mat3};

/// What stage 2 produces, per registered frame.
pub struct Segmented {
    pub votes: Vec<VoteResult>,
    /// Per body vertex: clothing (the MRF's label).
    pub labels: Vec<Vec<bool>>,
}

/// Stage 2: every frame's tracked surface labelled by the capture's part-label images (vote +
/// MRF), the clothing label being the capture's `upper_clothing` where it names one.
pub fn segment_frames(inputs: &Inputs, cfg: &SegmentationConfig, tracking: &TrackingResult) -> Result<Segmented> {
    let Inputs { capture, body, frames, progress, .. } = *inputs;
    check_cameras_see_the_subject(capture, &tracking.tracked[0])?;
    let segmented: Vec<Result<(VoteResult, Vec<bool>)>> = per_frame("segmentation", frames.len(), progress, |i| {
        let images = read_label_images(capture, frames[i])?;
        let views = label_views(capture, &images);
        let mesh = TriMesh::new(tracking.tracked[i].clone(), body.mesh.faces.clone());
        Ok(segment(&mesh, &views, cfg))
    });
    let (votes, labels) = segmented.into_iter().collect::<Result<Vec<_>>>()?.into_iter().unzip();
    Ok(Segmented { votes, labels })
}

/// Per frame: the region the clothing registration takes (template and targets) — the
/// segmentation's clothing labels trimmed at the garment's rim where the tracked surface ramps
/// down under it, one decision per boundary loop for the sequence (`clothing.rim_rings`; see
/// `crate::clothing::trim_rims`) — and that decision: made over these frames, or `shared`'s
/// (another part's, with its templates; no evidence gathered then).
pub fn garment_regions(
    inputs: &Inputs,
    seg_cfg: &SegmentationConfig,
    tracking: &TrackingResult,
    observed: &Observations,
    labels: &[Vec<bool>],
    shared: Option<&RimDepths>,
) -> Result<(Vec<Vec<bool>>, RimDepths)> {
    let Inputs { capture, body, cfg, frames, progress, .. } = *inputs;
    let rings = cfg.clothing.rim_rings;
    let depths = match shared {
        _ if rings == 0 => RimDepths::new(),
        Some(d) => d.clone(),
        None => {
            let evidence = per_frame("rim", labels.len(), progress, |i| -> Result<SurfaceEvidence> {
                let images = read_label_images(capture, frames[i])?;
                let views = label_views(capture, &images);
                let mesh = TriMesh::new(tracking.tracked[i].clone(), body.mesh.faces.clone());
                Ok(surface_evidence(&mesh, &views, &observed.scans[i].positions, seg_cfg, &cfg.clothing))
            })
            .into_iter()
            .collect::<Result<Vec<_>>>()?;
            rim_depths(&body.mesh.faces, &body.weights, labels, &evidence, rings)
        }
    };
    Ok((peel_rims(&body.mesh.faces, &body.weights, labels, &depths, rings), depths))
}

/// Stage 3 from the clothing region of the chosen frame (`regions`, see [`garment_regions`]):
/// the template and the registered frame it is from. `garment_lag`: per frame, how far the body
/// pose refit found the garment from its rest place on the body (mm), if it ran.
pub fn cut_clothing_template(
    inputs: &Inputs,
    tracking: &TrackingResult,
    transforms: &[Vec<glam::Affine3A>],
    regions: &[Vec<bool>],
    garment_lag: Option<&[f32]>,
    seg_cfg: &SegmentationConfig,
) -> Result<(ClothingTemplate, usize)> {
    let Inputs { capture, body, cfg, frames, .. } = *inputs;
    let template_frame = match cfg.template_frame {
        Some(t) if t >= frames.len() => {
            return Err(DataError::invalid(
                &capture.root,
                format!("template_frame {t} is past the {} registered frames", frames.len()),
            ));
        }
        Some(t) => t,
        None => template_frame_choice(&tracking.poses, garment_lag, cfg.template_lag_quantile),
    };
    let rest_surface = inverse_lbs(&tracking.tracked[template_frame], &body.weights, &transforms[template_frame]);
    let template =
        clothing_template(&rest_surface, &body.mesh.faces, &body.uv, &body.weights, &regions[template_frame]);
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

/// One frame's registered clothing layer.
#[derive(Default)]
pub struct ClothingFrame {
    /// Template topology, posed (mm).
    pub positions: Vec<Vec3>,
    /// The boundary's mean outward move after the ICP (mm).
    pub rim_extension_mm: f32,
    /// The silhouette fit's mean residual before its first move (mm, positive: the layer inside
    /// the views' outlines).
    pub silhouette_residual_mm: f32,
}

/// Stages 4–5 per frame: the clothing template posed, biharmonic initialisation onto the frame's
/// clothing region (`regions`, see [`garment_regions`]), boundary-aware non-rigid ICP, then the
/// boundary extended to where the views see the garment end (`crate::clothing::extend_rims`,
/// against the frame's scan and label images) and the outline fitted to the label images'
/// (`crate::clothing::fit_silhouettes`).
pub fn register_clothing(
    inputs: &Inputs,
    seg_cfg: &SegmentationConfig,
    rig: &Rig,
    template: &ClothingTemplate,
    tracking: &TrackingResult,
    observed: &Observations,
    regions: &[Vec<bool>],
) -> Result<Vec<ClothingFrame>> {
    let Inputs { capture, body, cfg, frames, progress, .. } = *inputs;
    per_frame("clothing", regions.len(), progress, |i| {
        let tracked = TriMesh::new(tracking.tracked[i].clone(), body.mesh.faces.clone());
        let (target, loops) = target_region(&tracked, &regions[i]);
        let init = pose_vertices(rig, &template.weights, &template.mesh.positions, &tracking.poses[i]);
        if target.mesh.faces.is_empty() {
            return Ok(ClothingFrame { positions: init, ..Default::default() });
        }
        let init = biharmonic_init(&init, template, &target.mesh, &loops);
        let fitted = boundary_aware_nicp(&init, template, &target.mesh, &loops, &cfg.clothing);
        if cfg.clothing.extend_max_mm <= 0.0 && cfg.clothing.silhouette_passes == 0 {
            return Ok(ClothingFrame { positions: fitted, ..Default::default() });
        }
        let images = read_label_images(capture, frames[i])?;
        let views = label_views(capture, &images);
        let ext = extend_rims(
            &fitted,
            &template.mesh.faces,
            &template.boundary_loops,
            &views,
            &observed.scans[i].positions,
            seg_cfg,
            &cfg.clothing,
        );
        let rim_extension_mm = ext.mean_reach_mm();
        if cfg.clothing.silhouette_passes == 0 {
            return Ok(ClothingFrame { positions: ext.positions, rim_extension_mm, ..Default::default() });
        }
        let fit = fit_silhouettes(
            &ext.positions,
            &template.mesh.faces,
            &template.boundary_loops,
            &off_region(&tracked, &regions[i]),
            &views,
            seg_cfg,
            &cfg.clothing,
        );
        Ok(ClothingFrame { positions: fit.positions, rim_extension_mm, silhouette_residual_mm: fit.first_residual_mm })
    })
    .into_iter()
    .collect()
}

/// The faces of the tracked surface with no vertex in the clothing `region`: the rest of the
/// subject, as the silhouette fit draws it beside the layer.
fn off_region(tracked: &TriMesh, region: &[bool]) -> TriMesh {
    let faces = tracked.faces.iter().filter(|f| f.iter().all(|&v| !region[v as usize])).copied().collect();
    TriMesh::new(tracked.positions.clone(), faces)
}

/// Every camera's part-label image of capture frame `f`, checked against the camera's size.
fn read_label_images(capture: &Capture, f: usize) -> Result<Vec<Image8>> {
    (0..capture.cameras.len())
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
        .collect()
}

/// Every camera with its part-label image.
fn label_views<'a>(capture: &'a Capture, images: &'a [Image8]) -> Vec<LabelView<'a>> {
    capture.cameras.iter().zip(images).map(|(camera, im)| LabelView { camera, labels: &im.data }).collect()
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

/// The clothing template's frame: the frame whose non-root joint rotations are nearest the rest
/// pose (sum of `2 (1 − cos θ)`; where unposing distorts the garment least), among the frames whose garment lag is at most the `quantile` of
/// the sequence's (all frames without lags): a template cut where the garment has slid over the
/// body starts its vertices from the wrong places on the garment, and every frame inherits that.
fn template_frame_choice(poses: &[Pose], garment_lag: Option<&[f32]>, quantile: f32) -> usize {
    let cost = |p: &Pose| -> f32 {
        p.rotations
            .iter()
            .skip(1)
            .map(|r| axis_angle_to_mat3(*r).to_cols_array())
            .map(|m| 3.0 - m[0] - m[4] - m[8])
            .sum()
    };
    let bound = garment_lag.filter(|l| l.len() == poses.len() && !l.is_empty()).map(|lag| {
        let mut sorted = lag.to_vec();
        sorted.sort_by(f32::total_cmp);
        let k = ((quantile.clamp(0.0, 1.0) * sorted.len() as f32).ceil() as usize).clamp(1, sorted.len());
        (lag, sorted[k - 1])
    });
    (0..poses.len())
        .filter(|&i| bound.is_none_or(|(lag, b)| lag[i] <= b))
        .min_by(|&a, &b| cost(&poses[a]).total_cmp(&cost(&poses[b])))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Poses of two joints bent by the given angles (radians) about x.
    fn pose(bend: f32) -> Pose {
        let mut p = Pose::rest(2);
        p.rotations[1] = Vec3::new(bend, 0.0, 0.0);
        p
    }

    #[test]
    fn the_template_frame_is_nearest_the_rest_pose_among_the_frames_whose_garment_sits_in_place() {
        let poses: Vec<Pose> = [0.5, 0.1, 0.3, 0.05, 0.4].map(pose).to_vec();
        // Without lags: the least bent frame.
        assert_eq!(template_frame_choice(&poses, None, 0.5), 3);
        // Frame 3's garment has slid (30 mm): the median lag is 6, so frames 1 (5 mm), 2 (4) and
        // 4 (6) qualify, and frame 1 is the nearest the rest pose of them.
        let lag = [8.0, 5.0, 4.0, 30.0, 6.0];
        assert_eq!(template_frame_choice(&poses, Some(&lag), 0.5), 1);
        // Quantile 1 lets every frame in; 0 only the least displaced one.
        assert_eq!(template_frame_choice(&poses, Some(&lag), 1.0), 3);
        assert_eq!(template_frame_choice(&poses, Some(&lag), 0.0), 2);
        // Lags of another length (a refit that did not run on these frames) are ignored.
        assert_eq!(template_frame_choice(&poses, Some(&lag[..2]), 0.5), 3);
    }
}

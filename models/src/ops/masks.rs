//! Spatially localised conditioning masks (seed §2.2.1 "Input conditioning": the tiled pose and
//! face vectors are "processed by a spatially localized masking operation", after Bagautdinov et
//! al. 2021 §3.3). Plain host data computed from the geometry crate's UV mapping and skinning
//! weights; the decoders hold them as constant tensors rebuilt at init (never saved in records).
//!
//! For pose parameter `p` (component `p mod 3` of the local axis-angle of joint `1 + p / 3`, the
//! pose vector of [`geometry::skeleton::Pose::pose_vector`]):
//! 1. a texel of the mapping's raster is on when its triangle has a vertex skinned to that joint
//!    with weight `> weight_threshold`;
//! 2. the texel mask is dilated by `round(dilation · R)` texels (square structuring element,
//!    `R` = raster width, so `dilation` is a fraction of the UV square and the result does not
//!    depend on the raster resolution);
//! 3. it is resized to the `G × G` grid by area averaging (`R` must be a multiple of `G`) and
//!    thresholded: a cell is on when more than `cell_threshold` of its texels are on; if that
//!    leaves nothing (a region smaller than a cell), the cells with the largest fraction stay on,
//!    so no parameter loses its conditioning.
//!
//! The face keypoint parameters all share one mask: the union of the `face_joints` regions (the
//! head), computed the same way. Grid rows follow the UV maps' convention (row 0 = top, v = 1).

use crate::error::MaskError;
use geometry::rig::{Rig, SkinWeights};
use geometry::uv::{NO_FACE, UvMapping};

/// `[model.masks]`: how the per-parameter UV masks of the body's conditioning are built.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaskConfig {
    /// Skinning weight above which a vertex belongs to a joint's region.
    pub weight_threshold: f64,
    /// Dilation radius as a fraction of the UV square's width.
    pub dilation: f64,
    /// Fraction of a grid cell's texels that must be on for the cell to be on.
    pub cell_threshold: f64,
    /// Joints whose regions make the face keypoints' mask (the head).
    pub face_joints: Vec<String>,
}

/// Per-parameter binary masks on the conditioning grid, row-major `[P, G, G]` and `[F, G, G]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditioningMasks {
    /// Conditioning grid size `G`.
    pub grid: usize,
    /// Pose parameters `P`.
    pub pose_dim: usize,
    /// Face keypoint parameters `F`.
    pub face_dim: usize,
    /// Pose masks, row-major `[P, G, G]`, 1 on and 0 off.
    pub pose: Vec<f32>,
    /// Face masks, row-major `[F, G, G]` (one shared mask repeated), 1 on and 0 off.
    pub face: Vec<f32>,
}

impl ConditioningMasks {
    /// Masks of every pose parameter of `rig` (`pose_dim` must be `3 (J − 1)`) and of `face_dim`
    /// face parameters, from a UV mapping whose raster width is a multiple of `grid`.
    pub fn from_skinning(
        mapping: &UvMapping,
        weights: &SkinWeights,
        rig: &Rig,
        pose_dim: usize,
        face_dim: usize,
        grid: usize,
        config: &MaskConfig,
    ) -> Result<ConditioningMasks, MaskError> {
        let r = &mapping.raster;
        if r.width != r.height {
            return Err(MaskError(format!("the UV raster is {}×{}, not square", r.width, r.height)));
        }
        if grid == 0 || !r.width.is_multiple_of(grid) {
            return Err(MaskError(format!(
                "the UV raster width {} is not a multiple of the grid size {grid}",
                r.width
            )));
        }
        if pose_dim != 3 * (rig.len().saturating_sub(1)) {
            return Err(MaskError(format!(
                "pose_dim is {pose_dim} but the rig has {} joints (pose vector of {} values)",
                rig.len(),
                3 * rig.len().saturating_sub(1)
            )));
        }
        if weights.num_vertices() != mapping.num_vertices {
            return Err(MaskError(format!(
                "the skinning weights cover {} vertices, the UV mapping {}",
                weights.num_vertices(),
                mapping.num_vertices
            )));
        }
        let dense = weights.dense(rig.len());
        let nj = rig.len();
        let mut pose = Vec::with_capacity(pose_dim * grid * grid);
        for j in 1..nj {
            let m = region_mask(mapping, &dense, nj, &[j], grid, config).ok_or_else(|| {
                MaskError(format!("joint '{}' skins no texel above the weight threshold", rig.names[j]))
            })?;
            for _ in 0..3 {
                pose.extend_from_slice(&m);
            }
        }
        let mut face_joints = Vec::new();
        for name in &config.face_joints {
            face_joints
                .push(rig.index(name).ok_or_else(|| MaskError(format!("face joint '{name}' is not in the rig")))?);
        }
        if face_joints.is_empty() {
            return Err(MaskError("no face joints".into()));
        }
        let head = region_mask(mapping, &dense, nj, &face_joints, grid, config)
            .ok_or_else(|| MaskError(format!("the face joints {:?} skin no texel", config.face_joints)))?;
        let face = (0..face_dim).flat_map(|_| head.iter().copied()).collect();
        Ok(ConditioningMasks { grid, pose_dim, face_dim, pose, face })
    }

    /// Mask of one pose parameter, `[G, G]` row-major.
    pub fn pose_mask(&self, p: usize) -> &[f32] {
        let n = self.grid * self.grid;
        &self.pose[p * n..(p + 1) * n]
    }
}

/// Texel mask of the triangles with a vertex skinned to any of `joints` above the threshold.
pub fn texel_region(
    mapping: &UvMapping,
    dense: &[f32],
    num_joints: usize,
    joints: &[usize],
    threshold: f64,
) -> Vec<bool> {
    let r = &mapping.raster;
    r.texel_face
        .iter()
        .map(|&f| {
            f != NO_FACE
                && mapping.faces[f as usize]
                    .iter()
                    .any(|&v| joints.iter().any(|&j| dense[v as usize * num_joints + j] as f64 > threshold))
        })
        .collect()
}

/// Square dilation of an `n × n` mask by `radius` texels (separable: rows, then columns).
pub fn dilate(mask: &[bool], n: usize, radius: usize) -> Vec<bool> {
    if radius == 0 {
        return mask.to_vec();
    }
    let mut rows = vec![false; n * n];
    for y in 0..n {
        for x in 0..n {
            let (lo, hi) = (x.saturating_sub(radius), (x + radius).min(n - 1));
            rows[y * n + x] = (lo..=hi).any(|xx| mask[y * n + xx]);
        }
    }
    let mut out = vec![false; n * n];
    for y in 0..n {
        let (lo, hi) = (y.saturating_sub(radius), (y + radius).min(n - 1));
        for x in 0..n {
            out[y * n + x] = (lo..=hi).any(|yy| rows[yy * n + x]);
        }
    }
    out
}

/// Fraction of on texels in each cell of a `grid × grid` partition of an `n × n` mask.
pub fn cell_fractions(mask: &[bool], n: usize, grid: usize) -> Vec<f64> {
    let c = n / grid;
    let mut count = vec![0usize; grid * grid];
    for y in 0..n {
        for x in 0..n {
            if mask[y * n + x] {
                count[(y / c) * grid + x / c] += 1;
            }
        }
    }
    count.into_iter().map(|k| k as f64 / (c * c) as f64).collect()
}

/// Steps 1–3 of the module doc for one region; `None` when no texel is on.
fn region_mask(
    mapping: &UvMapping,
    dense: &[f32],
    num_joints: usize,
    joints: &[usize],
    grid: usize,
    config: &MaskConfig,
) -> Option<Vec<f32>> {
    let n = mapping.raster.width;
    let texels = texel_region(mapping, dense, num_joints, joints, config.weight_threshold);
    if !texels.iter().any(|&t| t) {
        return None;
    }
    let radius = (config.dilation * n as f64).round() as usize;
    let frac = cell_fractions(&dilate(&texels, n, radius), n, grid);
    let mut on: Vec<f32> = frac.iter().map(|&f| if f > config.cell_threshold { 1.0 } else { 0.0 }).collect();
    if on.iter().all(|&x| x == 0.0) {
        let best = frac.iter().cloned().fold(0.0, f64::max);
        on = frac.iter().map(|&f| if f == best { 1.0 } else { 0.0 }).collect();
    }
    Some(on)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilation_of_a_single_texel_is_a_square() {
        let n = 7;
        let mut m = vec![false; n * n];
        m[3 * n + 3] = true;
        let d = dilate(&m, n, 2);
        for y in 0..n {
            for x in 0..n {
                let inside = (1..=5).contains(&x) && (1..=5).contains(&y);
                assert_eq!(d[y * n + x], inside, "({x}, {y})");
            }
        }
        // Clipped at the border.
        let mut m = vec![false; n * n];
        m[0] = true;
        assert_eq!(dilate(&m, n, 1).iter().filter(|&&b| b).count(), 4);
    }

    #[test]
    fn cell_fractions_count_texels() {
        // 4×4 mask, 2×2 grid: top-left cell has 3 of 4 on, bottom-right 1 of 4.
        let mut m = vec![false; 16];
        for i in [0, 1, 4, 15] {
            m[i] = true;
        }
        assert_eq!(cell_fractions(&m, 4, 2), vec![0.75, 0.0, 0.0, 0.25]);
    }
}

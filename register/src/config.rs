//! The registration config (`configs/register.toml`): one section per stage of this crate's
//! modules, plus the choices the seed leaves to the operator. Every section is serde with
//! `deny_unknown_fields` and its defaults in `Default` (the committed file states them, held by
//! a test).

use crate::body_shape::BodyShapeConfig;
use crate::clothing::ClothingConfig;
use crate::inner::{FrameWeights, InnerConfig};
use crate::segmentation::SegmentationConfig;
use crate::shape_prior::ShapeFitConfig;
use crate::skeleton_fit::SkeletonConfig;
use crate::tracking::TrackingConfig;
use data::error::{DataError, Result};
use geometry::config::ConfigError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Every stage's settings (a file holds every key, written or inherited by `extends`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RegisterConfig {
    /// Registered frame (0 = the first frame registered) whose upper-clothing region becomes the
    /// clothing template (seed §1.3: "we manually select one frame"). Absent: the frame whose
    /// tracked pose is nearest the rest pose, where unposing distorts the garment least.
    pub template_frame: Option<usize>,
    /// Absent `template_frame`: only the frames whose garment the body-pose refit
    /// (`tracking.garment_refit`) found at most this quantile of the sequence's distances from its
    /// rest place on the body are candidates (the project's addition: a template cut from a frame
    /// where the garment rode 31 mm up the body doubled the middle segment's correspondence error;
    /// BENCHMARKS.md). 1: every frame.
    pub template_lag_quantile: f32,
    /// Frames, evenly spaced, fused into the inner-layer template (seed §1.4: 30).
    pub inner_template_frames: usize,
    /// Stage 0 (the project's, before §1.2's personalised skeleton): the shape targets fitted to
    /// the measured bone lengths (needs `whole_body = "shape_space"`'s targets).
    pub body_shape: BodyShapeConfig,
    /// Stage 1 (§1.2): the personalised skeleton, then the tracking.
    pub skeleton: SkeletonConfig,
    pub tracking: TrackingConfig,
    /// Stage 2 (§1.3, mesh segmentation).
    pub segmentation: SegmentationConfig,
    /// Stages 4–5 (§1.3, deformation initialisation and boundary-aware non-rigid ICP).
    pub clothing: ClothingConfig,
    /// Stages 6–7 (§1.4).
    pub inner: InnerConfig,
    /// The whole-body template that the inner-layer template is coupled to (§1.4, Eq. 4).
    pub whole_body: WholeBody,
    /// MakeHuman targets (in the assets' `makehuman/targets/`) spanning the shape space of
    /// `whole_body = "shape_space"`.
    pub shape_targets: Vec<String>,
    pub shape_fit: ShapeFitConfig,
}

/// What `V` of the coupling term `w_cpl ‖V^t − V‖²` is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WholeBody {
    /// The personalised rest shape of the single-layer tracking (§1.2): clothed where the
    /// subject is clothed, so `V^t` stays near the clothing and only E_out pushes it under.
    Tracked,
    /// The body template refitted in MakeHuman's shape space to the fused surface where it is
    /// not clothing (`crate::shape_prior`): a body shape under the clothing.
    #[default]
    ShapeSpace,
}

/// The MakeHuman shape targets committed in `data/assets/makehuman/targets/`.
pub const DEFAULT_SHAPE_TARGETS: [&str; 7] = [
    "universal-male-young-averagemuscle-maxweight",
    "universal-male-young-averagemuscle-minweight",
    "universal-male-young-maxmuscle-averageweight",
    "male-young-averagemuscle-averageweight-maxheight",
    "male-young-averagemuscle-averageweight-minheight",
    "measure-shoulder-dist-incr",
    "stomach-pregnant-incr",
];

impl Default for RegisterConfig {
    fn default() -> Self {
        RegisterConfig {
            template_frame: None,
            template_lag_quantile: 0.5,
            inner_template_frames: 30,
            body_shape: BodyShapeConfig::default(),
            skeleton: SkeletonConfig::default(),
            tracking: TrackingConfig::default(),
            segmentation: SegmentationConfig::default(),
            clothing: ClothingConfig::default(),
            // The paper's weights, with E_out treated as the constraint the text describes (see
            // `crate::inner`: with the weights alone the inner layer barely moves).
            // A per-vertex anchor to V^t keeps that push local (not in the paper, see there).
            // Clothing vertices no scan point is within 6 mm of (most observed ones have one
            // within 4 mm; the scans' point spacing is 5.4 mm) and those on the clothing's
            // boundary rings (laid where the garment meets the skin) do not push; they keep ε by
            // moving out instead, as do observed ones the solve left closer.
            inner: InnerConfig {
                enforce_out: true,
                unobserved_mm: 6.0,
                clear_observed: true,
                boundary_rings: 2,
                frame: FrameWeights { anchor: 500.0, ..FrameWeights::default() },
                ..InnerConfig::default()
            },
            whole_body: WholeBody::default(),
            shape_targets: DEFAULT_SHAPE_TARGETS.iter().map(|s| s.to_string()).collect(),
            shape_fit: ShapeFitConfig::default(),
        }
    }
}

impl RegisterConfig {
    /// The bundled `configs/register.toml` (every key: the defaults), the base a registration
    /// config names with `extends = "register.toml"`.
    pub const BUNDLED: data::config_file::Bundled =
        data::config_file::Bundled { name: "register.toml", text: include_str!("../../configs/register.toml") };

    pub fn load(path: &Path) -> Result<RegisterConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates under the config policy (`data::config_file`: every key written or
    /// inherited by `extends`); a key that no stage knows is an error naming it and its line
    /// (every section denies unknown fields).
    pub fn from_toml(text: &str, path: &Path) -> Result<RegisterConfig> {
        let cfg = data::config_file::read(text, path, &Self::BUNDLED, &RegisterConfig::default(), &[])?;
        cfg.validate().map_err(|m| DataError::invalid(path, m.to_string()))?;
        Ok(cfg)
    }

    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        if !(0.0..=1.0).contains(&self.template_lag_quantile) {
            return Err(ConfigError::invalid(
                "template_lag_quantile",
                format!("must be in [0, 1], got {}", self.template_lag_quantile),
            ));
        }
        if self.inner_template_frames == 0 {
            return Err(ConfigError::invalid("inner_template_frames", "must be ≥ 1"));
        }
        if self.segmentation.min_views == 0 {
            return Err(ConfigError::invalid("segmentation.min_views", "must be ≥ 1"));
        }
        let positive = [
            ("inner.epsilon_mm", self.inner.epsilon_mm),
            ("inner.cg_tolerance", self.inner.cg_tolerance),
            ("clothing.max_match_distance_mm", self.clothing.max_match_distance_mm),
            ("clothing.extend_step_mm", self.clothing.extend_step_mm),
            ("clothing.silhouette_search_px", self.clothing.silhouette_search_px),
            ("tracking.pose_max_distance_mm", self.tracking.pose_max_distance_mm),
            ("tracking.offset_max_distance_mm", self.tracking.offset_max_distance_mm),
            ("body_shape.min_stderr_mm", self.body_shape.min_stderr_mm),
        ];
        for (k, v) in positive {
            geometry::config::positive(k, v)?;
        }
        let weights = [
            ("inner.template.out", self.inner.template.out),
            ("inner.template.fit", self.inner.template.fit),
            ("inner.template.vis", self.inner.template.vis),
            ("inner.template.cpl", self.inner.template.cpl),
            ("inner.template.lpl", self.inner.template.lpl),
            ("inner.frame.out", self.inner.frame.out),
            ("inner.frame.vis", self.inner.frame.vis),
            ("inner.frame.cpl", self.inner.frame.cpl),
            ("inner.frame.anchor", self.inner.frame.anchor),
            ("inner.unobserved_mm", self.inner.unobserved_mm),
            ("clothing.icp_weight", self.clothing.icp_weight),
            ("clothing.laplacian_weight", self.clothing.laplacian_weight),
            ("clothing.boundary_weight", self.clothing.boundary_weight),
            ("clothing.extend_max_mm", self.clothing.extend_max_mm),
            ("clothing.silhouette_max_cos", self.clothing.silhouette_max_cos),
            ("clothing.silhouette_max_mm", self.clothing.silhouette_max_mm),
            ("clothing.silhouette_decay", self.clothing.silhouette_decay),
            ("clothing.silhouette_min_z", self.clothing.silhouette_min_z),
            ("body_shape.ridge", self.body_shape.ridge),
        ];
        for (k, v) in weights {
            geometry::config::non_negative(k, v)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn committed_config_parses_and_typos_are_named() {
        let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/register.toml"));
        let cfg = RegisterConfig::load(p).unwrap();
        // The committed file states the defaults: one place for each value.
        let (file, default) =
            (serde_json::to_value(&cfg).unwrap(), serde_json::to_value(RegisterConfig::default()).unwrap());
        assert_eq!(file, default, "configs/register.toml differs from RegisterConfig::default()");
        assert_eq!(cfg.inner_template_frames, 30);
        // The seed's weights (§1.4).
        assert_eq!(
            [cfg.inner.template.out, cfg.inner.template.fit, cfg.inner.template.vis, cfg.inner.template.cpl],
            [1.0, 0.03, 1.0, 500.0]
        );
        assert_eq!(cfg.inner.template.lpl, 10000.0);
        assert_eq!([cfg.inner.frame.out, cfg.inner.frame.vis, cfg.inner.frame.cpl], [1.0, 1.0, 500.0]);
        assert_eq!(cfg.inner.epsilon_mm, 10.0);
        let err = RegisterConfig::from_toml("[inner.template]\ncpll = 3.0\n", p).unwrap_err().to_string();
        assert!(err.contains("unknown field `cpll`") && err.contains("line 2"), "{err}");
        for text in ["templat_frame = 3\n", "[trackin]\npose_iterations = 3\n", "[tracking]\npose_iteration = 3\n"] {
            let err = RegisterConfig::from_toml(text, p).unwrap_err().to_string();
            assert!(err.contains("unknown field") && err.contains("register.toml"), "{text}: {err}");
        }
        // Values are checked in a file that extends the bundled one (every key written or inherited).
        let ext = |t: &str| format!("extends = \"register.toml\"\n{t}");
        let err = RegisterConfig::from_toml(&ext("inner_template_frames = 0\n"), p).unwrap_err().to_string();
        assert!(
            err.contains("config key `inner_template_frames`: must be ≥ 1") && err.contains("register.toml"),
            "{err}"
        );
        let err = RegisterConfig::from_toml(&ext("[inner]\nepsilon_mm = -1.0\n"), p).unwrap_err().to_string();
        assert!(err.contains("config key `inner.epsilon_mm`: must be > 0"), "{err}");
        let err = RegisterConfig::from_toml(&ext("template_lag_quantile = 1.5\n"), p).unwrap_err().to_string();
        assert!(
            err.contains("config key `template_lag_quantile`: must be in [0, 1]") && err.contains("register.toml"),
            "{err}"
        );
    }
}

//! `configs/demo.toml`: what `twolayer demo` runs with — the clip's frames, the configs of its
//! stages, the dataset's sizes and split, the presets of the plain and the quality demo, the
//! renders, the animated clip and `--full`'s sliding correction. A preset: every key is required.

use data::frames::FrameRange;
use geometry::config::{ConfigError, non_negative, positive};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The demo's settings (see `configs/demo.toml` for each key's meaning). Lengths in mm.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    /// Frames of the committed clip at 30 fps (`--frames` overrides).
    pub frames: String,
    /// The synthetic capture's config.
    pub synth: PathBuf,
    /// The registration's config.
    pub register: PathBuf,
    pub dataset: DemoDataset,
    pub plain: DemoPreset,
    pub quality: DemoPreset,
    pub render: DemoRender,
    pub animate: DemoAnimate,
    pub full: DemoFull,
}

/// `[dataset]`: the UV dataset's sizes and split (the texture size is the preset's).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemoDataset {
    pub geometry_size: usize,
    pub ao_size: usize,
    /// Every n-th capture camera's photos are unwrapped; the others are novel views.
    pub camera_stride: usize,
    /// The last fraction of the frames held out.
    pub validation_fraction: f32,
}

/// `[plain]`, `[quality]`: a training config, and the texture size and clothing UV layout its
/// dataset is unwrapped with.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemoPreset {
    pub config: PathBuf,
    pub texture_size: usize,
    /// The clothing layer's UV layout in the dataset (`dataset --clothing-uv`).
    pub clothing_uv: data::dataset::ClothingUv,
}

/// `[render]`: the renders of the held-out frames into every capture camera.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemoRender {
    /// Every n-th held-out frame.
    pub frame_step: usize,
    /// Eq. 4's depth falloff c (mm).
    pub depth_falloff_mm: f64,
}

/// `[animate]`: the pose-driven animation and its export.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemoAnimate {
    /// Frames of the committed clip at 30 fps.
    pub clip: String,
}

/// `[full]`: `--full`'s appearance stages.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DemoFull {
    /// The sliding correction's smoothness after `align`.
    pub slide_smoothness: f64,
}

impl DemoConfig {
    /// The config of a TOML text (`path` names it in errors).
    pub fn from_toml(text: &str, path: &Path) -> anyhow::Result<DemoConfig> {
        let c: DemoConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.message()))?;
        c.validate().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(c)
    }

    /// Checks every value, naming the key of the first it refuses.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (k, s) in [("frames", &self.frames), ("animate.clip", &self.animate.clip)] {
            s.parse::<FrameRange>().map_err(|e| ConfigError::invalid(k, e))?;
        }
        for (k, s) in [
            ("dataset.geometry_size", self.dataset.geometry_size),
            ("dataset.ao_size", self.dataset.ao_size),
            ("plain.texture_size", self.plain.texture_size),
            ("quality.texture_size", self.quality.texture_size),
        ] {
            if !s.is_power_of_two() || s < 8 {
                return Err(ConfigError::invalid(k, format!("must be a power of two ≥ 8, got {s}")));
            }
        }
        for (k, n) in
            [("dataset.camera_stride", self.dataset.camera_stride), ("render.frame_step", self.render.frame_step)]
        {
            if n == 0 {
                return Err(ConfigError::invalid(k, "must be ≥ 1"));
            }
        }
        let f = self.dataset.validation_fraction;
        if !(f > 0.0 && f < 1.0) {
            return Err(ConfigError::invalid("dataset.validation_fraction", format!("must be in (0, 1), got {f}")));
        }
        positive("render.depth_falloff_mm", self.render.depth_falloff_mm)?;
        non_negative("full.slide_smoothness", self.full.slide_smoothness)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BUNDLED: &str = include_str!("../../../configs/demo.toml");

    #[test]
    fn a_bad_value_or_a_missing_key_names_the_key_and_the_file() {
        let p = Path::new("demo.toml");
        let c = DemoConfig::from_toml(BUNDLED, p).unwrap();
        assert_eq!((c.plain.texture_size, c.quality.texture_size, c.dataset.camera_stride), (64, 256, 3));
        let e = DemoConfig::from_toml(&BUNDLED.replace("camera_stride = 3", "camera_stride = 0"), p).unwrap_err();
        assert!(e.to_string().contains("demo.toml") && e.to_string().contains("`dataset.camera_stride`"), "{e}");
        let e = DemoConfig::from_toml(&BUNDLED.replace("texture_size = 256", "texture_size = 200"), p).unwrap_err();
        assert!(e.to_string().contains("`quality.texture_size`: must be a power of two"), "{e}");
        let e = DemoConfig::from_toml(&BUNDLED.replace("clip = \"300..360\"", "clip = \"360..300\""), p).unwrap_err();
        assert!(e.to_string().contains("`animate.clip`"), "{e}");
        let e =
            DemoConfig::from_toml(&BUNDLED.replacen("clothing_uv = \"", "clothing_uv = \"filled", 1), p).unwrap_err();
        assert!(e.to_string().contains("demo.toml") && e.to_string().contains("`template` or `fill`"), "{e}");
        let e = DemoConfig::from_toml(&BUNDLED.replace("frame_step = 5", ""), p).unwrap_err();
        assert!(e.to_string().contains("frame_step"), "{e}");
        let e = DemoConfig::from_toml(&BUNDLED.replace("frame_step = 5", "frame_step = 5\nframe_stepp = 2"), p)
            .unwrap_err();
        assert!(e.to_string().contains("frame_stepp"), "{e}");
    }
}

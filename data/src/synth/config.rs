//! `configs/synth.toml`: every knob of the synthetic capture; the file holds every key, and a
//! config of one's own inherits the keys it does not set (`extends = "synth.toml"`,
//! `data::config_file`). Lengths in millimetres, times in seconds.

use crate::config_file::Bundled;
use crate::error::{DataError, Result};
use geometry::config::ConfigError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    pub seed: u64,
    pub motion: MotionConfig,
    pub subject: SubjectConfig,
    pub garment: GarmentConfig,
    pub dynamics: DynamicsConfig,
    pub cameras: CameraConfig,
    pub render: RenderConfig,
    pub scan: ScanConfig,
    pub detector: DetectorConfig,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// BVH clip; empty = the committed CMU 01_01.
    pub bvh: Option<PathBuf>,
    /// Capture rate the clip is resampled to.
    pub fps: f32,
    /// Frames of the resampled clip, `A..B[:STEP]`.
    pub frames: String,
    /// Remove the root's horizontal translation so the subject stays inside the camera dome
    /// (the vertical motion, all rotations and therefore the jumps stay).
    pub in_place: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SubjectConfig {
    /// Shape targets (file stem in `data/assets/makehuman/targets/`) → weight.
    pub shape: BTreeMap<String, f32>,
    /// Face units (file stem in `data/assets/faceunits/`) animated by smooth random weights.
    pub expression_units: Vec<String>,
    pub expression_max_weight: f32,
    /// Period range of the random expression oscillations.
    pub expression_period_s: [f32; 2],
    /// Number of face landmarks (keypoints) taken from the face units.
    pub face_landmarks: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct GarmentConfig {
    /// Offset of the garment outside the tights' surface.
    pub looseness_mm: f32,
    /// Body vertices farther than this from the tights are not under the tights' top.
    pub max_tights_distance_mm: f32,
    /// Hem: this far above the Hips joint.
    pub hem_above_hips_mm: f32,
    /// Neckline: this far below the Neck joint.
    pub neckline_below_neck_mm: f32,
    /// Sleeve end as a fraction of the forearm from the elbow (1 = at the wrist).
    pub sleeve_end: f32,
    /// Laplacian smoothing passes over the garment's offset field.
    pub smoothing_passes: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DynamicsConfig {
    /// Spring constant per unit mass pulling each garment vertex to its skinned target, 1/s².
    pub stiffness: f32,
    /// Velocity damping, 1/s.
    pub damping: f32,
    /// Integration sub-steps per captured frame.
    pub substeps: usize,
    /// Minimum distance kept between garment vertices and the body surface.
    pub min_clearance_mm: f32,
    /// Frames of the resampled clip before the first captured one over which the garment is
    /// simulated unrecorded, so that a capture starting mid-motion starts with the garment's lag
    /// built up as a real garment's would be (never the clip's frame 0, which CMU's conversions
    /// hold as a T-pose reference); 0: the garment starts at rest on the first captured frame.
    pub preroll_frames: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// (height above the target, radius) per ring, mm.
    pub rings: Vec<[f32; 2]>,
    pub per_ring: usize,
    pub width: u32,
    pub height: u32,
    pub vertical_fov_deg: f32,
    /// Height of the point all cameras look at (mm, rest-pose body coordinates).
    pub target_height_mm: f32,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Size of the procedural body and garment textures (square).
    pub texture_size: usize,
    /// Hemisphere rays per vertex for ambient occlusion.
    pub ao_rays: usize,
    pub ao_distance_mm: f32,
    /// Direction the light comes from (world, normalised at use).
    pub light_direction: [f32; 3],
    pub ambient: f32,
    /// Blinn–Phong specular weight ks in [0, 1]: a white highlight `ks · max(0, n·h)^shininess`
    /// (h = normalize(light + view)) added to the diffuse shade; 0 turns it off.
    pub specular: f32,
    /// Blinn–Phong exponent (> 0): larger is a smaller, sharper highlight.
    pub shininess: f32,
    /// The garment's printed pattern (`texture::garment_texture`).
    pub garment_print: GarmentPrint,
    /// Colour samples per pixel side (1–8): each photo pixel averages `n × n` samples of linear
    /// colour, as a camera's pixel integrates over its area; 1 is one sample at the pixel centre
    /// (aliased edges). Labels, keypoints and scans keep the one centre sample.
    pub supersample: usize,
}

/// The printed pattern of the synthetic garment, in its UV space.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum GarmentPrint {
    /// Horizontal stripes and a grid of dots on a plain red shirt: the dots cover 13 % of the
    /// garment and the stripes say nothing along themselves.
    Stripes,
    /// A four-colour patchwork of blobs (~60 mm) with dots over it: edges in every direction
    /// everywhere on the garment.
    Patchwork,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ScanConfig {
    /// Gaussian noise along each camera ray, σ.
    pub noise_mm: f32,
    /// Fused points are merged per voxel of this size.
    pub voxel_mm: f32,
    /// Use every n-th pixel of each depth map.
    pub pixel_stride: usize,
    /// Points on surfaces seen at grazing angles (cos below this) are dropped, as stereo fails there.
    pub min_view_cos: f32,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// 3D keypoint noise σ.
    pub keypoint_3d_noise_mm: f32,
    /// 2D keypoint noise σ.
    pub keypoint_2d_noise_px: f32,
    /// Probability that a visible 2D keypoint is dropped.
    pub keypoint_dropout: f32,
    /// Pixels this close to a label boundary may take a neighbour's label...
    pub label_noise_band_px: usize,
    /// ...with this probability.
    pub label_flip_probability: f32,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seed: 2021,
            motion: MotionConfig::default(),
            subject: SubjectConfig::default(),
            garment: GarmentConfig::default(),
            dynamics: DynamicsConfig::default(),
            cameras: CameraConfig::default(),
            render: RenderConfig::default(),
            scan: ScanConfig::default(),
            detector: DetectorConfig::default(),
        }
    }
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig { bvh: None, fps: 30.0, frames: "1..121".into(), in_place: true }
    }
}

impl Default for SubjectConfig {
    fn default() -> Self {
        SubjectConfig {
            shape: BTreeMap::from([
                ("universal-male-young-averagemuscle-maxweight".to_string(), 0.3),
                ("measure-shoulder-dist-incr".to_string(), 0.4),
            ]),
            expression_units: [
                "jawOpen",
                "mouthSmileLeft",
                "mouthSmileRight",
                "browInnerUp",
                "eyeBlinkLeft",
                "eyeBlinkRight",
                "mouthPucker",
                "cheekPuff",
            ]
            .map(String::from)
            .to_vec(),
            expression_max_weight: 0.8,
            expression_period_s: [1.5, 5.0],
            face_landmarks: 20,
        }
    }
}

impl Default for GarmentConfig {
    fn default() -> Self {
        GarmentConfig {
            looseness_mm: 15.0,
            max_tights_distance_mm: 30.0,
            hem_above_hips_mm: 30.0,
            neckline_below_neck_mm: 20.0,
            sleeve_end: 0.7,
            smoothing_passes: 10,
        }
    }
}

impl Default for DynamicsConfig {
    fn default() -> Self {
        // ≈ 5 Hz natural frequency (√k / 2π), damping ratio c / (2√k) ≈ 0.32.
        DynamicsConfig { stiffness: 1000.0, damping: 20.0, substeps: 8, min_clearance_mm: 10.0, preroll_frames: 30 }
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            rings: vec![[-500.0, 2600.0], [200.0, 2600.0], [900.0, 2400.0]],
            per_ring: 8,
            width: 256,
            height: 256,
            vertical_fov_deg: 42.0,
            target_height_mm: 100.0,
        }
    }
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            texture_size: 512,
            ao_rays: 24,
            ao_distance_mm: 300.0,
            light_direction: [0.3, 1.0, 0.6],
            ambient: 0.35,
            specular: 0.25,
            shininess: 32.0,
            garment_print: GarmentPrint::Stripes,
            supersample: 1,
        }
    }
}

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig { noise_mm: 1.0, voxel_mm: 8.0, pixel_stride: 1, min_view_cos: 0.2 }
    }
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            keypoint_3d_noise_mm: 5.0,
            keypoint_2d_noise_px: 1.0,
            keypoint_dropout: 0.05,
            label_noise_band_px: 1,
            label_flip_probability: 0.3,
        }
    }
}

impl SynthConfig {
    /// The bundled `configs/synth.toml` (every key: the defaults), the base a synth config names
    /// with `extends = "synth.toml"`.
    pub const BUNDLED: Bundled = Bundled { name: "synth.toml", text: include_str!("../../../configs/synth.toml") };

    /// Parses and validates the file at `path` of `text`: `extends` resolved, every key written
    /// or inherited (`data::config_file`), each value checked naming its key.
    pub fn from_toml(text: &str, path: &Path) -> Result<SynthConfig> {
        let c = crate::config_file::read(text, path, &Self::BUNDLED, &SynthConfig::default(), &["subject.shape"])?;
        c.validate().map_err(|m| DataError::invalid(path, m.to_string()))?;
        Ok(c)
    }

    pub fn load(path: &Path) -> Result<SynthConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// Every value checked, with the key named.
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        use geometry::config::{non_negative as nonneg, positive as pos};
        let prob = |k: &str, v: f32| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(ConfigError::invalid(k, format!("must be in [0, 1], got {v}")))
            }
        };
        pos("motion.fps", self.motion.fps)?;
        self.motion
            .frames
            .parse::<crate::frames::FrameRange>()
            .map_err(|m| ConfigError::invalid("motion.frames", m))?;
        pos("garment.looseness_mm", self.garment.looseness_mm)?;
        pos("garment.max_tights_distance_mm", self.garment.max_tights_distance_mm)?;
        if !(0.1..=1.0).contains(&self.garment.sleeve_end) {
            return Err(ConfigError::invalid(
                "garment.sleeve_end",
                format!("must be in [0.1, 1], got {}", self.garment.sleeve_end),
            ));
        }
        pos("dynamics.stiffness", self.dynamics.stiffness)?;
        nonneg("dynamics.damping", self.dynamics.damping)?;
        nonneg("dynamics.min_clearance_mm", self.dynamics.min_clearance_mm)?;
        if self.dynamics.substeps == 0 {
            return Err(ConfigError::invalid("dynamics.substeps", "must be ≥ 1"));
        }
        // Semi-implicit Euler is stable for ω·dt < 2.
        let dt = 1.0 / (self.motion.fps * self.dynamics.substeps as f32);
        if self.dynamics.stiffness.sqrt() * dt >= 1.0 {
            return Err(ConfigError::invalid(
                "dynamics.substeps",
                format!("too few for stiffness {} at {} fps", self.dynamics.stiffness, self.motion.fps),
            ));
        }
        if self.cameras.rings.is_empty() || self.cameras.per_ring == 0 {
            return Err(ConfigError::invalid(
                "cameras.per_ring",
                "cameras.rings and cameras.per_ring must give at least one camera",
            ));
        }
        for r in &self.cameras.rings {
            pos("cameras.rings radius", r[1])?;
        }
        if self.cameras.width < 8 || self.cameras.height < 8 {
            return Err(ConfigError::invalid(
                "cameras.width",
                format!("cameras.width/height must be ≥ 8, got {}×{}", self.cameras.width, self.cameras.height),
            ));
        }
        if !(1.0..170.0).contains(&self.cameras.vertical_fov_deg) {
            return Err(ConfigError::invalid(
                "cameras.vertical_fov_deg",
                format!("must be in [1, 170), got {}", self.cameras.vertical_fov_deg),
            ));
        }
        if self.render.texture_size < 16 {
            return Err(ConfigError::invalid(
                "render.texture_size",
                format!("must be ≥ 16, got {}", self.render.texture_size),
            ));
        }
        if self.render.ao_rays == 0 {
            return Err(ConfigError::invalid("render.ao_rays", "must be ≥ 1"));
        }
        pos("render.ao_distance_mm", self.render.ao_distance_mm)?;
        prob("render.ambient", self.render.ambient)?;
        prob("render.specular", self.render.specular)?;
        pos("render.shininess", self.render.shininess)?;
        if !(1..=8).contains(&self.render.supersample) {
            return Err(ConfigError::invalid(
                "render.supersample",
                format!("must be in 1..=8, got {}", self.render.supersample),
            ));
        }
        nonneg("scan.noise_mm", self.scan.noise_mm)?;
        pos("scan.voxel_mm", self.scan.voxel_mm)?;
        if self.scan.pixel_stride == 0 {
            return Err(ConfigError::invalid("scan.pixel_stride", "must be ≥ 1"));
        }
        prob("scan.min_view_cos", self.scan.min_view_cos)?;
        nonneg("detector.keypoint_3d_noise_mm", self.detector.keypoint_3d_noise_mm)?;
        nonneg("detector.keypoint_2d_noise_px", self.detector.keypoint_2d_noise_px)?;
        prob("detector.keypoint_dropout", self.detector.keypoint_dropout)?;
        prob("detector.label_flip_probability", self.detector.label_flip_probability)?;
        prob("subject.expression_max_weight", self.subject.expression_max_weight)?;
        let [a, b] = self.subject.expression_period_s;
        if !(a > 0.0 && b >= a) {
            return Err(ConfigError::invalid(
                "subject.expression_period_s",
                format!("must be [min, max] with 0 < min ≤ max, got [{a}, {b}]"),
            ));
        }
        if self.subject.face_landmarks == 0 {
            return Err(ConfigError::invalid("subject.face_landmarks", "must be ≥ 1"));
        }
        Ok(())
    }

    /// Number of cameras.
    pub fn num_cameras(&self) -> usize {
        self.cameras.rings.len() * self.cameras.per_ring
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> std::result::Result<SynthConfig, String> {
        let text = format!("extends = \"synth.toml\"\n{text}");
        SynthConfig::from_toml(&text, Path::new("my.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn the_committed_config_is_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/synth.toml");
        let c = SynthConfig::load(&path).unwrap();
        assert_eq!(c, SynthConfig::default());
        assert_eq!((c.render.specular, c.render.shininess), (0.25, 32.0));
    }

    #[test]
    fn specular_keys_are_range_checked_and_unknown_keys_rejected() {
        // Every key written or inherited: a file without `extends` that leaves one out is refused
        // naming it (the keys are compared with the defaults').
        let e = SynthConfig::from_toml("seed = 1\n", Path::new("my.toml")).unwrap_err().to_string();
        assert!(
            e.contains("my.toml: config key `cameras`: missing, and ") && e.contains("extends = \"synth.toml\""),
            "{e}"
        );
        let c = parse("[render]\nspecular = 0.0\nshininess = 5.5\n").unwrap();
        assert_eq!((c.render.specular, c.render.shininess), (0.0, 5.5));
        assert_eq!(parse("[render]\nspecular = 1.0\n").unwrap().render.specular, 1.0);
        for (text, want) in [
            ("[render]\nspecular = 1.5\n", "config key `render.specular`: must be in [0, 1], got 1.5"),
            ("[render]\nspecular = -0.1\n", "config key `render.specular`: must be in [0, 1], got -0.1"),
            ("[render]\nspecular = nan\n", "config key `render.specular`: must be in [0, 1], got NaN"),
            ("[render]\nshininess = 0.0\n", "config key `render.shininess`: must be > 0, got 0"),
            ("[render]\nshininess = -3.0\n", "config key `render.shininess`: must be > 0, got -3"),
            ("[render]\nshininess = inf\n", "config key `render.shininess`: must be > 0, got inf"),
            ("[render]\nspecularity = 0.5\n", "unknown field `specularity`"),
            (
                "[motion]\nframes = \"5..2\"\n",
                "config key `motion.frames`: frames must look like A..B or A..B:STEP, got '5..2'",
            ),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains("my.toml") && e.contains(want), "{text:?}: {e}");
        }
    }
}

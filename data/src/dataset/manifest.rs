//! `DATASET/manifest.json`: what a UV dataset holds and how it was made.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub const FORMAT: &str = "twolayer-uv-dataset";

/// The two layers, in the order every per-layer list uses.
pub const LAYERS: [&str; 2] = ["body", "clothing"];

/// The one layer of a single-layer dataset: the tracked clothed surface in body topology (the
/// baseline of Bagautdinov et al. 2021 that the paper compares with).
pub const SINGLE_LAYER: &str = "single";

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LayerInfo {
    pub vertices: usize,
    pub faces: usize,
    /// Per-channel standard deviation of the mean-subtracted geometry UV maps (mm).
    pub geometry_std: [f32; 3],
    /// How far the geometry UV map at the dataset's size puts the vertices from where they are
    /// (unposed, training frames): the error a decoder that reproduced every map exactly would
    /// still make. Absent in datasets built before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry_floor_mm: Option<GeometryFloor>,
    /// Per-channel mean and standard deviation of the mean-view textures (0…255).
    pub texture_mean: [f32; 3],
    pub texture_std: [f32; 3],
}

/// Distances between vertices and their reading from a UV map (mm).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct GeometryFloor {
    pub mean: f32,
    pub rms: f32,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub units: String,
    /// Source capture and where the two-layer meshes came from ("ground truth" or a registration).
    pub capture: String,
    pub registered: String,
    /// Capture frames in the dataset (file `frames/<frame>.safetensors`).
    pub frames: Vec<usize>,
    pub train_frames: Vec<usize>,
    pub validation_frames: Vec<usize>,
    /// Capture cameras whose unwrapped textures are stored, in tensor order.
    pub cameras: Vec<String>,
    pub geometry_size: usize,
    pub texture_size: usize,
    pub ao_size: usize,
    pub pose_dim: usize,
    pub face_dim: usize,
    pub num_joints: usize,
    pub layers: BTreeMap<String, LayerInfo>,
    /// The clothing layer's UV layout (`template` in datasets built before it was recorded).
    #[serde(default)]
    pub clothing_uv: ClothingUv,
    /// sha256 of the inputs the dataset depends on (templates, registration, capture metadata).
    pub hashes: BTreeMap<String, String>,
    /// How each per-frame tensor is laid out (name → description).
    pub tensors: BTreeMap<String, String>,
}

impl Manifest {
    /// The layers' names in tensor order: [`LAYERS`], or [`SINGLE_LAYER`] alone.
    pub fn layer_names(&self) -> Vec<&'static str> {
        if self.is_single_layer() { vec![SINGLE_LAYER] } else { LAYERS.to_vec() }
    }

    pub fn is_single_layer(&self) -> bool {
        self.layers.contains_key(SINGLE_LAYER)
    }
}

/// Descriptions of the per-frame tensors, written into the manifest for readers.
pub fn tensor_docs(l: &str) -> Vec<(String, String)> {
    vec![
        (
            format!("{l}.geometry"),
            "[3, G, G] f32: unposed (inverse LBS), mean-subtracted vertex positions in UV space, mm".into(),
        ),
        (format!("{l}.vertices"), "[V, 3] f32: unposed, mean-subtracted vertices (the geometry target), mm".into()),
        (
            format!("{l}.texture_mean"),
            "[3, T, T] u8: visibility-weighted mean over cameras of the unwrapped textures (encoder input)".into(),
        ),
        (format!("{l}.texture"), "[C, 3, T, T] u8: texture unwrapped from each camera's image".into()),
        (format!("{l}.visibility"), "[C, T, T] u8: 1 where the texel is seen by that camera".into()),
        (
            format!("{l}.view_dir"),
            "[C, 3, T, T] f16: unit ray from the camera centre to the texel's surface point, in the root joint's frame"
                .into(),
        ),
        (format!("{l}.ao"), "[1, A, A] f32: ambient occlusion in [0, 1] from every layer (ray cast), 1 = open".into()),
    ]
}

/// The clothing layer's UV layout in the dataset. The clothing template is cut from the body, so
/// its UVs are the body atlas's restricted to the garment: one chart on about a fifth of the
/// square (MakeHuman's atlas). Every map of the clothing layer (geometry, texture, AO, the
/// decoders' outputs) has the square's size, so the rest of its texels are never used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClothingUv {
    /// The registration's clothing template UVs as they are.
    #[default]
    Template,
    /// Stretched, each axis on its own, so that the chart's box fills the map but for a margin of
    /// [`FILL_MARGIN_TEXELS`](crate::dataset::FILL_MARGIN_TEXELS) geometry-map texels
    /// ([`geometry::uv::UvLayout::filled`]). The dataset's copy of the registration carries the
    /// new UVs, so training, rendering, animation and export read the same layout.
    Fill,
}

impl std::str::FromStr for ClothingUv {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "template" => Ok(ClothingUv::Template),
            "fill" => Ok(ClothingUv::Fill),
            _ => Err(format!("clothing UV layout '{s}' is not one of: template, fill")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clothing_uv_layouts_parse_by_name() {
        assert_eq!("fill".parse::<ClothingUv>(), Ok(ClothingUv::Fill));
        assert_eq!("template".parse::<ClothingUv>(), Ok(ClothingUv::Template));
        assert_eq!(
            "filled".parse::<ClothingUv>().unwrap_err(),
            "clothing UV layout 'filled' is not one of: template, fill"
        );
    }
}

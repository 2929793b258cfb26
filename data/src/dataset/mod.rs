//! The two-layer UV dataset (seed §2.2.1): for each frame and layer, the unposed mean-subtracted
//! geometry UV map, per-camera unwrapped textures with visibility and view directions, the
//! mean-view texture and the ambient-occlusion map; plus the pose and face keypoint vectors.
//!
//! ```text
//! DATASET/
//!   manifest.json                 sizes, frames, cameras, splits, normalisation, hashes
//!   constants.safetensors         body.mean / clothing.mean [V, 3] (mm), uv masks
//!   registration/                 copy of the templates, rig and weights (RegisteredSequence header)
//!   frames/<frame>.safetensors    per frame: <layer>.* tensors (see manifest "tensors"),
//!                                 pose [P], face [F], root_rotation [3, 3], joint_transforms [J, 3, 4]
//! ```

pub mod build;
pub mod manifest;

pub use build::{DatasetLayers, DatasetOptions, FILL_MARGIN_TEXELS, build_dataset};
pub use manifest::{ClothingUv, LAYERS, Manifest, SINGLE_LAYER};

use crate::capture::frame_name;
use crate::error::{DataError, Result};
use crate::registered::RegisteredSequence;
use crate::tensors::{TensorMap, read_tensors};
use std::path::{Path, PathBuf};

/// An opened UV dataset.
#[derive(Clone, Debug)]
pub struct UvDataset {
    pub root: PathBuf,
    pub manifest: Manifest,
    pub constants: TensorMap,
    /// Templates, rig, weights and poses (the registration it was built from).
    pub registration: RegisteredSequence,
}

impl UvDataset {
    pub fn open(root: &Path) -> Result<UvDataset> {
        let mp = root.join("manifest.json");
        let text = std::fs::read_to_string(&mp).map_err(|e| DataError::io(&mp, e))?;
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|e| DataError::invalid(&mp, format!("invalid manifest: {e}")))?;
        if manifest.format != manifest::FORMAT {
            return Err(DataError::invalid(&mp, format!("format '{}' is not '{}'", manifest.format, manifest::FORMAT)));
        }
        let constants = read_tensors(&root.join("constants.safetensors"))?;
        let registration = RegisteredSequence::open_header(&root.join("registration"))?;
        for &f in &manifest.frames {
            let p = Self::frame_path_in(root, f);
            if !p.is_file() {
                return Err(DataError::invalid(&p, "frame file listed in manifest.json is missing"));
            }
            crate::tensors::check_header(&p)?;
        }
        Ok(UvDataset { root: root.to_path_buf(), manifest, constants, registration })
    }

    fn frame_path_in(root: &Path, frame: usize) -> PathBuf {
        root.join("frames").join(format!("{}.safetensors", frame_name(frame)))
    }

    pub fn frame_path(&self, frame: usize) -> PathBuf {
        Self::frame_path_in(&self.root, frame)
    }

    pub fn read_frame(&self, frame: usize) -> Result<TensorMap> {
        read_tensors(&self.frame_path(frame))
    }
}

//! The committed real assets (`data/assets/`, fetched by `scripts/fetch-assets.sh`).

use std::path::PathBuf;

/// Where the committed assets live: `$TWOLAYER_ASSETS` if set, else this crate's `assets/`.
pub fn assets_dir() -> PathBuf {
    std::env::var_os("TWOLAYER_ASSETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/assets")))
}

/// Paths of the default assets.
#[derive(Clone, Debug)]
pub struct AssetPaths {
    /// MakeHuman hm08 base mesh (decimetres, y up, facing +z, character's left = +x).
    pub base_obj: PathBuf,
    pub rig: PathBuf,
    pub weights: PathBuf,
    /// CMU 01_01 (120 fps).
    pub bvh: PathBuf,
    pub segmentation_png: PathBuf,
    pub segmentation_yaml: PathBuf,
    pub faceunits_dir: PathBuf,
    pub targets_dir: PathBuf,
}

impl Default for AssetPaths {
    fn default() -> Self {
        let d = assets_dir();
        AssetPaths {
            base_obj: d.join("makehuman/base.obj"),
            rig: d.join("makehuman/rigs/rig.cmu_mb.json"),
            weights: d.join("makehuman/rigs/weights.cmu_mb.json"),
            bvh: d.join("cmu/01_01.bvh"),
            segmentation_png: d.join("segmentation/body_parts_segmentation.png"),
            segmentation_yaml: d.join("segmentation/body_parts_segmentation.yaml"),
            faceunits_dir: d.join("faceunits"),
            targets_dir: d.join("makehuman/targets"),
        }
    }
}

impl AssetPaths {
    /// The default body model.
    pub fn body(&self) -> geometry::Result<geometry::body::BodyModel> {
        geometry::body::BodyModel::load(&self.base_obj, &self.rig, &self.weights)
    }
}

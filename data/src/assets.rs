//! The committed real assets (`data/assets/`, fetched by `scripts/fetch-assets.sh`).

use std::path::PathBuf;

/// Where the committed assets live: `$TWOLAYER_ASSETS` if set; else the first folder holding the
/// MakeHuman base mesh among `assets/` and `../share/twolayer/assets/` beside the executable (a
/// copy that travels with a binary moved to another folder or machine), this crate's `assets/`
/// (where the build found them) and `data/assets/` under the working directory. With none present
/// it is the build's path, whose absence the readers then name.
pub fn assets_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("TWOLAYER_ASSETS") {
        return PathBuf::from(dir);
    }
    let built = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/assets"));
    let exe_dir = std::env::current_exe().ok().and_then(|e| e.parent().map(|p| p.to_path_buf()));
    let beside = exe_dir.iter().flat_map(|d| [d.join("assets"), d.join("../share/twolayer/assets")]);
    let candidates: Vec<PathBuf> = beside.chain([built.clone(), PathBuf::from("data/assets")]).collect();
    candidates.into_iter().find(|d| d.join("makehuman/base.obj").is_file()).unwrap_or(built)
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

//! What the benches share: the real MakeHuman body and the clothing stand-in of
//! `models::synthetic` (the body's vertices skinned mostly to the torso and upper arms).

use geometry::body::BodyModel;
use models::synthetic::StandInClothing;
use std::path::Path;

pub struct Assets {
    pub body: BodyModel,
    #[allow(dead_code)] // the render bench's
    pub clothing: StandInClothing,
}

pub fn assets() -> Assets {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/assets/makehuman");
    let body = BodyModel::load(
        &root.join("base.obj"),
        &root.join("rigs/rig.cmu_mb.json"),
        &root.join("rigs/weights.cmu_mb.json"),
    )
    .expect("body assets");
    let clothing = StandInClothing::new(&body).expect("clothing stand-in");
    Assets { body, clothing }
}

//! Shared by the integration tests: the committed real assets.
#![allow(dead_code)]

use geometry::body::BodyModel;
use geometry::bvh::Bvh;
use std::path::PathBuf;

pub fn asset(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/assets")).join(rel)
}

pub fn body() -> BodyModel {
    BodyModel::load(
        &asset("makehuman/base.obj"),
        &asset("makehuman/rigs/rig.cmu_mb.json"),
        &asset("makehuman/rigs/weights.cmu_mb.json"),
    )
    .expect("committed body assets load")
}

pub fn bvh() -> Bvh {
    Bvh::read(&asset("cmu/01_01.bvh")).expect("committed BVH parses")
}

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

/// One step of SplitMix64: the tests' small deterministic generator (the crate has no `rand`).
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

//! `geometry`: the Burn-free ground floor of twolayer. Meshes, the MakeHuman rig and skinning
//! weights, CMU BVH motion and its retargeting, forward kinematics, linear blend skinning and its
//! inverse, mesh operators and UV-space maps. All lengths are millimetres.

pub mod body;
pub mod bvh;
pub mod camera;
pub mod config;
pub mod error;
pub mod gltf;
pub mod io;
pub mod lbs;
pub mod mesh;
pub mod obj;
pub mod ply;
pub mod raster;
pub mod retarget;
pub mod rig;
pub mod rng;
pub mod skeleton;
pub mod sparse;
pub mod spatial;
pub mod stats;
pub mod targets;
pub mod units;
pub mod uv;

pub use error::{GeometryError, Result};
pub use glam::{Mat3, Vec2, Vec3};

//! Units: everything inside twolayer is in **millimetres**. These are the conversions used at the
//! boundaries (MakeHuman assets are in decimetres; CMU BVH in its own units, scaled by leg length).

/// MakeHuman `base.obj`, its joint cubes and its shape targets are in decimetres.
pub const MM_PER_DM: f32 = 100.0;

//! Operations on tensors and meshes: UV → vertices, LBS, Laplacian, masks, resizing, the renderer, the fused Flex kernels.

pub mod cpu_adamw;
pub mod cpu_conv;
pub mod cpu_gather;
pub mod cpu_resize;
pub mod from_uv;
pub mod laplacian;
pub mod layer_geometry;
pub mod lbs;
pub mod masks;
pub mod render;
pub mod resize;

//! Two-layer registration (supplementary §1.2–1.4), one module per stage. Pure geometry: the
//! capture's files are read by the `data` crate, which runs the stages in order.

pub mod clothing;
pub mod inner;
pub mod segmentation;
pub mod shape_prior;
pub mod skeleton_fit;
pub mod tracking;

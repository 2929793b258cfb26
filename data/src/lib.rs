//! `data`: files on disk — the committed assets, captures (real or synthetic) and the UV
//! datasets built from them. Knows no networks. Lengths in millimetres.

pub mod assets;
pub mod capture;
pub mod config_file;
pub mod dataset;
pub mod drift;
pub mod error;
pub mod frames;
pub mod hash;
pub mod image;
pub mod lock;
pub mod registered;
pub mod shard;
pub mod slide;
pub mod staging;
pub mod synth;
pub mod tensors;
pub mod unwrap;

pub use assets::AssetPaths;
pub use error::{DataError, Result};

//! `data`: files on disk — the committed assets, captures and UV datasets. Knows no networks.

pub mod assets;

pub use assets::AssetPaths;

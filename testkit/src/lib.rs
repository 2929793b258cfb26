//! What the workspace's tests share, and nothing a user's build links (every crate takes it as a
//! dev-dependency): the synthetic captures the tests make, sized to run in seconds
//! ([`CapturePreset`]), with the folder copy ([`copy_dir`]) and the project's random generator
//! ([`Rng`]) the tests use.

pub use geometry::io::copy_dir;
pub use geometry::rng::Rng;

use data::synth::config::SynthConfig;
use std::path::{Path, PathBuf};

/// The sizes at which the tests synthesise a capture of the bundled clip (the default synthetic
/// subject, garment, motion and detector otherwise). Lengths are millimetres, sizes pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CapturePreset {
    /// 3 cameras (one per ring) at 32², 64² textures, 4 ambient-occlusion rays: that a stage runs.
    Micro,
    /// 3 cameras at 64², 128² textures, 8 rays: a dataset and a training run in seconds.
    Tiny,
    /// 12 cameras (four per ring) at 160², 128² textures, 8 rays: enough views to register.
    Preview,
}

impl CapturePreset {
    /// Cameras per ring, image side, texture side, ambient-occlusion rays.
    fn sizes(self) -> (usize, u32, usize, usize) {
        match self {
            CapturePreset::Micro => (1, 32, 64, 4),
            CapturePreset::Tiny => (1, 64, 128, 8),
            CapturePreset::Preview => (4, 160, 128, 8),
        }
    }

    /// The synthetic capture's config of `frames` (`A..B[:STEP]` of the clip at 30 fps).
    pub fn config(self, frames: &str) -> SynthConfig {
        let (per_ring, side, texture, rays) = self.sizes();
        let mut c = SynthConfig::default();
        c.motion.frames = frames.into();
        c.cameras.per_ring = per_ring;
        (c.cameras.width, c.cameras.height) = (side, side);
        (c.render.texture_size, c.render.ao_rays) = (texture, rays);
        c
    }

    /// The same as a `twolayer synth --config` file (the keys the preset changes).
    pub fn toml(self, frames: &str) -> String {
        let (per_ring, side, texture, rays) = self.sizes();
        format!(
            "extends = \"synth.toml\"\n[motion]\nframes = \"{frames}\"\n[cameras]\nper_ring = {per_ring}\nwidth = {side}\nheight = {side}\n\
             [render]\ntexture_size = {texture}\nao_rays = {rays}\n"
        )
    }
}

/// `c` synthesised into `dir/capture` with the bundled assets; the capture's folder.
pub fn synthesize(c: &SynthConfig, dir: &Path) -> PathBuf {
    let capture = dir.join("capture");
    data::synth::synthesize(c, &data::AssetPaths::default(), &capture, &|_, _| {}).expect("synthetic capture");
    capture
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_presets_file_reads_back_as_its_config() {
        for p in [CapturePreset::Micro, CapturePreset::Tiny, CapturePreset::Preview] {
            let read = SynthConfig::from_toml(&p.toml("20..36"), Path::new("preset.toml")).unwrap();
            assert_eq!(read, p.config("20..36"), "{p:?}");
        }
        assert_eq!(CapturePreset::Preview.config("1..5").cameras.per_ring * 3, 12);
    }
}

//! The ceiling of `twolayer render` on a synthetic capture: the true geometry of both layers with
//! their true per-camera textures (`data::synth::appearance`) drawn by the avatar's renderer
//! (`models::render`, the same antialiasing and Eq. 4 compositing). No avatar drawn by this
//! renderer with `size`² textures can score above it; far under ~35 dB at a large `size`, the
//! renderer and the capture's image model disagree.

use crate::run::error::TrainError;
use burn::tensor::{Device, Tensor, TensorData};
use data::capture::Capture;
use data::synth::appearance::TrueAppearance;
use geometry::camera::Camera;
use models::render::{LayerScene, RenderMesh, Rendered, Renderer, RendererConfig};

/// The ground truth of a synthetic capture drawn by the avatar's renderer: both layers' true
/// geometry with their true per-camera textures at `size`² texels.
pub struct Ceiling {
    truth: TrueAppearance,
    meshes: [RenderMesh; 2],
    /// The texels inside each true UV layout, `[1, 1, S, S]`.
    masks: [Tensor<4>; 2],
    renderer: Renderer,
}

impl Ceiling {
    /// `None` for a capture without ground truth.
    pub fn open(
        capture: &Capture,
        size: usize,
        renderer: &RendererConfig,
        device: &Device,
    ) -> Result<Option<Ceiling>, TrainError> {
        let Some(truth) = TrueAppearance::open(capture, size)? else { return Ok(None) };
        let t = [&truth.truth.body, &truth.truth.garment];
        let meshes = t.map(|t| RenderMesh::new(t.mesh.num_vertices(), &t.mesh.faces, &t.uv));
        let masks = [0, 1].map(|l| {
            let v: Vec<f32> = truth.mappings[l].raster.coverage().iter().map(|&c| c as u8 as f32).collect();
            Tensor::<4>::from_data(TensorData::new(v, [1, 1, size, size]), device)
        });
        Ok(Some(Ceiling { truth, meshes, masks, renderer: renderer.init() }))
    }

    /// Capture frame `cf` drawn into `cameras`.
    pub fn render(&self, cf: usize, cameras: &[Camera], device: &Device) -> Result<Rendered, TrainError> {
        let frame = self.truth.frame(cf, cameras)?;
        let (b, s) = (cameras.len(), self.truth.size);
        let scene = |l: usize| {
            let p: Vec<f32> = frame.meshes[l].positions.iter().flat_map(|v| v.to_array()).collect();
            let n = frame.meshes[l].positions.len();
            let vertices = Tensor::<3>::from_data(TensorData::new(p, [1, n, 3]), device).expand([b, n, 3]);
            let texture = Tensor::<4>::from_data(TensorData::new(frame.textures[l].clone(), [b, 3, s, s]), device);
            LayerScene { mesh: &self.meshes[l], vertices, texture, texel_mask: Some(self.masks[l].clone()) }
        };
        Ok(self.renderer.render(cameras, &scene(0), Some(&scene(1))))
    }
}

//! The trained avatar seen by cameras: decoding one frame for a batch of views and drawing both
//! layers with [`models::render`]. Shared by `twolayer render` and `twolayer animate`.
//!
//! Per frame the geometry is decoded once (it does not depend on the view) and posed by LBS;
//! then, per camera, the view rays are computed like the dataset's (per texel, the ray from the
//! camera centre to the decoded posed surface, in the root joint's frame) and the shadow input
//! from the ambient occlusion of the decoded geometry (both layers occluding, the dataset
//! builder's default 24 rays within 300 mm); the decoders give each view its final texture
//! `denorm(texture + residual) × shadow`, drawn on the texels inside the UV layout.

use crate::context::AvatarContext;
use crate::trainer::TrainError;
use burn::tensor::{Device, Tensor, TensorData};
use data::dataset::{DatasetOptions, LAYERS, UvDataset};
use geometry::Vec3;
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::spatial::{TriangleBvh, ambient_occlusion};
use geometry::uv::{UvMapping, UvRaster, to_uv};
use glam::Mat3;
use models::avatar::{AvatarOutput, TwoLayerAvatar};
use models::render::{LayerScene, RenderMesh, Rendered, Renderer, RendererConfig, host_vertices};

/// Per texel of a `T × T` raster, the unit ray from the camera centre to the posed surface, in
/// the root joint's frame (`root_t` = the root's world rotation transposed): `[3, T, T]` planar,
/// zero on uncovered texels (as the dataset's view directions).
pub fn view_rays(raster: &UvRaster, faces: &[[u32; 3]], posed: &[Vec3], root_t: Mat3, camera: &Camera) -> Vec<f32> {
    let n = raster.width * raster.height;
    let mut out = vec![0.0; 3 * n];
    let eye = camera.centre();
    for i in 0..n {
        let f = raster.texel_face[i];
        if f == geometry::uv::NO_FACE {
            continue;
        }
        let (fv, b) = (faces[f as usize], raster.texel_bary[i]);
        let p: Vec3 = (0..3).map(|k| posed[fv[k] as usize] * b[k]).sum();
        let d = root_t * (p - eye).normalize();
        for k in 0..3 {
            out[k * n + i] = d[k];
        }
    }
    out
}

/// One frame decoded for a batch of views: the decoder outputs (final textures per view) and both
/// layers' posed vertices `[B, V, 3]` (mm).
pub struct DecodedViews {
    pub output: AvatarOutput,
    pub posed: [Tensor<3>; 2],
}

/// The constants of a dataset's two layers for decoding and drawing views.
pub struct AvatarViews {
    faces: [Vec<[u32; 3]>; 2],
    /// At the texture and at the AO size.
    rasters: [UvMapping; 2],
    ao_maps: [UvMapping; 2],
    pub meshes: [RenderMesh; 2],
    /// The texels inside each UV layout, `[1, 1, T, T]`.
    pub uv_masks: [Tensor<4>; 2],
    pub renderer: Renderer,
}

impl AvatarViews {
    pub fn new(ds: &UvDataset, renderer: &RendererConfig, device: &Device) -> Result<AvatarViews, TrainError> {
        let m = &ds.manifest;
        let templates = [&ds.registration.body, &ds.registration.garment];
        let mapping = |li: usize, s: usize| {
            let t = templates[li];
            UvMapping::new(&t.mesh.faces, t.mesh.num_vertices(), &t.uv, s, s)
        };
        let uv_masks = LAYERS.map(|l| {
            let bytes = &ds.constants[&format!("{l}.texture_mask")].bytes;
            let v: Vec<f32> = bytes.iter().map(|&b| (b != 0) as u8 as f32).collect();
            Tensor::<4>::from_data(TensorData::new(v, [1, 1, m.texture_size, m.texture_size]), device)
        });
        Ok(AvatarViews {
            faces: templates.map(|t| t.mesh.faces.clone()),
            rasters: [mapping(0, m.texture_size)?, mapping(1, m.texture_size)?],
            ao_maps: [mapping(0, m.ao_size)?, mapping(1, m.ao_size)?],
            meshes: templates.map(|t| RenderMesh::new(t.mesh.num_vertices(), &t.mesh.faces, &t.uv)),
            uv_masks,
            renderer: renderer.init(),
        })
    }

    /// Decodes one frame for `cameras`: `pose [1, P]`, `face [1, F]`, latents with batch 1,
    /// `transforms [1, J, 3, 4]`, `root_t` the root joint's world rotation transposed.
    #[allow(clippy::too_many_arguments)]
    pub fn decode(
        &self,
        model: &TwoLayerAvatar,
        ctx: &AvatarContext,
        pose: Tensor<2>,
        face: Tensor<2>,
        body_latent: Option<Tensor<4>>,
        clothing_latent: Tensor<4>,
        transforms: Tensor<4>,
        root_t: Mat3,
        cameras: &[Camera],
    ) -> DecodedViews {
        let device = pose.device();
        let b = cameras.len();
        let t = self.rasters[0].raster.width;
        // Geometry does not depend on the view: decode it once (rays are only an input of the
        // view-dependent branch).
        let rays0 = Tensor::<4>::zeros([1, 3, t, t], &device);
        let first = model.decoder.forward(
            pose.clone(),
            face.clone(),
            body_latent.clone(),
            clothing_latent.clone(),
            rays0.clone(),
            rays0,
        );
        let pose_layer = |li: usize, g: Tensor<4>| {
            let lg = &ctx.geometry[li];
            lg.lbs.forward(lg.unposed(g), transforms.clone())
        };
        let posed = [pose_layer(0, first.body.geometry), pose_layer(1, first.clothing.geometry)];
        let meshes: Vec<TriMesh> =
            (0..2).map(|li| TriMesh::new(host_vertices(&posed[li]).remove(0), self.faces[li].clone())).collect();
        let bvhs = [TriangleBvh::new(&meshes[0]), TriangleBvh::new(&meshes[1])];
        let opts = DatasetOptions::default();
        let [(rb, ab), (rc, ac)] = [0, 1].map(|li| {
            let raster = &self.rasters[li].raster;
            let rays: Vec<f32> = cameras
                .iter()
                .flat_map(|c| view_rays(raster, &self.faces[li], &meshes[li].positions, root_t, c))
                .collect();
            let normals = meshes[li].vertex_normals();
            let occluders = [&bvhs[0], &bvhs[1]];
            let ao =
                ambient_occlusion(&occluders, &meshes[li].positions, &normals, opts.ao_rays, opts.ao_distance_mm, 0.5);
            let map = to_uv(&self.ao_maps[li], &ao, 1);
            let a = self.ao_maps[li].raster.width;
            let ao: Vec<f32> = (0..b).flat_map(|_| map.data.iter().copied()).collect();
            (
                Tensor::<4>::from_data(TensorData::new(rays, [b, 3, t, t]), &device),
                Tensor::<4>::from_data(TensorData::new(ao, [b, 1, a, a]), &device),
            )
        });
        let expand2 = |x: Tensor<2>| {
            let [_, n] = x.dims();
            x.expand([b, n])
        };
        let expand4 = |x: Tensor<4>| {
            let [_, c, h, w] = x.dims();
            x.expand([b, c, h, w])
        };
        let output = model.decode(
            expand2(pose),
            expand2(face),
            body_latent.map(expand4),
            expand4(clothing_latent),
            [rb, rc],
            [ab, ac],
        );
        let expand3 = |x: Tensor<3>| {
            let [_, v, _] = x.dims();
            x.expand([b, v, 3])
        };
        DecodedViews { output, posed: posed.map(expand3) }
    }

    /// A layer to draw with its texture on the texels of `mask` (default: the UV layout's).
    pub fn scene(&self, li: usize, vertices: Tensor<3>, texture: Tensor<4>, mask: Option<Tensor<4>>) -> LayerScene<'_> {
        let texel_mask = Some(mask.unwrap_or_else(|| self.uv_masks[li].clone()));
        LayerScene { mesh: &self.meshes[li], vertices, texture, texel_mask }
    }

    /// Both decoded layers drawn into `cameras` (the ones they were decoded for).
    pub fn render(&self, cameras: &[Camera], views: &DecodedViews) -> Rendered {
        let body = self.scene(0, views.posed[0].clone(), views.output.body.final_texture.clone(), None);
        let clothing = self.scene(1, views.posed[1].clone(), views.output.clothing.final_texture.clone(), None);
        self.renderer.render(cameras, &body, Some(&clothing))
    }
}

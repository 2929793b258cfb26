//! The trained avatar seen by cameras: decoding one frame for a batch of views and drawing both
//! layers with [`models::render`] — or the single-layer baseline's one layer. Shared by
//! `twolayer render`, `animate` and `compare`.
//!
//! Per frame the geometry is decoded once (it does not depend on the view) and posed by LBS;
//! then, per camera, the view rays are computed like the dataset's (per texel, the ray from the
//! camera centre to the decoded posed surface, in the root joint's frame) and the shadow input
//! from the ambient occlusion of the decoded geometry (every layer occluding, the dataset
//! builder's default 24 rays within 300 mm, ray-cast at the vertices the AO map reads only); the decoders give each view its final texture
//! `denorm(texture + residual) × shadow`, drawn on the texels inside the UV layout.

use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use burn::tensor::{Device, Tensor, TensorData};
use data::capture::Capture;
use data::dataset::{DatasetOptions, UvDataset};
use geometry::Vec3;
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::spatial::{TriangleBvh, ambient_occlusion};
use geometry::uv::{UvMapping, UvRaster, to_uv};
use glam::Mat3;
use models::avatar::{AvatarOutput, LayerOutput, TwoLayerAvatar};
use models::render::{LayerScene, RenderMesh, Rendered, Renderer, RendererConfig, host_vertices};
use models::single_layer::SingleLayerAvatar;
use models::two_layer::TwoLayerDecoder;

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
    /// Both layers' decoder outputs, batched over the views (each view's final texture).
    pub output: AvatarOutput,
    /// Posed vertices `[B, V, 3]` (mm) of the body and the clothing.
    pub posed: [Tensor<3>; 2],
    /// Milliseconds of [`AvatarViews::decode`]'s steps: the geometry decode with LBS, the view
    /// rays and AO of the posed layers, the view-dependent decode.
    pub stage_ms: [f64; 3],
}

/// The constants of a dataset's layers (two, or the single layer) for decoding and drawing views.
pub struct AvatarViews {
    faces: Vec<Vec<[u32; 3]>>,
    /// At the texture and at the AO size.
    rasters: Vec<UvMapping>,
    ao_maps: Vec<UvMapping>,
    /// Per layer the vertices the AO map reads: the ambient occlusion is ray-cast at these only.
    ao_vertices: Vec<Vec<u32>>,
    /// Per layer the ray-cast tree of the last decoded surface, refitted to the next one (the
    /// topology is the template's; a refit is exact for rays and O(n), a rebuild O(n log n)).
    occluders: std::sync::Mutex<Vec<TriangleBvh>>,
    /// Rays per vertex of the ambient occlusion (the dataset builder's default unless set).
    pub ao_rays: usize,
    /// Per layer, the template mesh to draw.
    pub meshes: Vec<RenderMesh>,
    /// The texels inside each UV layout, `[1, 1, T, T]`.
    pub uv_masks: Vec<Tensor<4>>,
    /// The renderer that draws the layers.
    pub renderer: Renderer,
}

impl AvatarViews {
    /// The dataset's layers' constants on `device`, drawn with `renderer`.
    pub fn new(ds: &UvDataset, renderer: &RendererConfig, device: &Device) -> Result<AvatarViews, TrainError> {
        let m = &ds.manifest;
        let names = m.layer_names();
        // The single layer has the body's topology and UVs.
        let templates: Vec<_> =
            [&ds.registration.body, &ds.registration.garment].into_iter().take(names.len()).collect();
        let mapping = |s: usize| {
            templates
                .iter()
                .map(|t| UvMapping::new(&t.mesh.faces, t.mesh.num_vertices(), &t.uv, s, s))
                .collect::<Result<Vec<_>, _>>()
        };
        let uv_masks = names
            .iter()
            .map(|l| {
                let bytes = &ds.constants[&format!("{l}.texture_mask")].bytes;
                let v: Vec<f32> = bytes.iter().map(|&b| (b != 0) as u8 as f32).collect();
                Tensor::<4>::from_data(TensorData::new(v, [1, 1, m.texture_size, m.texture_size]), device)
            })
            .collect();
        let ao_maps = mapping(m.ao_size)?;
        Ok(AvatarViews {
            faces: templates.iter().map(|t| t.mesh.faces.clone()).collect(),
            rasters: mapping(m.texture_size)?,
            ao_vertices: ao_maps.iter().map(UvMapping::read_vertices).collect(),
            occluders: std::sync::Mutex::new(Vec::new()),
            ao_rays: DatasetOptions::default().ao_rays,
            ao_maps,
            meshes: templates.iter().map(|t| RenderMesh::new(t.mesh.num_vertices(), &t.mesh.faces, &t.uv)).collect(),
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
        let b = cameras.len();
        // The view-independent part (geometry, mean-view texture) once for all views; the rays
        // need the posed geometry, and only the view-dependent part runs per view.
        let clock = std::time::Instant::now();
        let features = model.decoder.view_independent(pose, face, body_latent, clothing_latent);
        let pose_layer = |li: usize, g: Tensor<4>| {
            let lg = &ctx.geometry[li];
            lg.lbs.forward(lg.unposed(g), transforms.clone())
        };
        let [body, clothing] = TwoLayerDecoder::geometry(&features);
        let posed = [pose_layer(0, body), pose_layer(1, clothing)];
        let geometry_ms = clock.elapsed().as_secs_f64() * 1e3;
        let [(rb, ab), (rc, ac)]: [_; 2] = self.view_inputs(&posed, root_t, cameras).try_into().expect("two layers");
        let inputs_ms = clock.elapsed().as_secs_f64() * 1e3 - geometry_ms;
        let output = model.decode_features(features.iter().map(|f| f.repeat(b)).collect(), [rb, rc], [ab, ac]);
        let posed = posed.map(|p| expand3(p, b));
        let total_ms = clock.elapsed().as_secs_f64() * 1e3;
        DecodedViews { output, posed, stage_ms: [geometry_ms, inputs_ms, total_ms - geometry_ms - inputs_ms] }
    }

    /// Per layer of the posed surfaces `[1, V, 3]`, each camera's view rays `[B, 3, T, T]` and
    /// the AO map `[B, 1, A, A]` (every layer occluding).
    fn view_inputs(&self, posed: &[Tensor<3>], root_t: Mat3, cameras: &[Camera]) -> Vec<(Tensor<4>, Tensor<4>)> {
        let device = posed[0].device();
        let (b, t) = (cameras.len(), self.rasters[0].raster.width);
        let meshes: Vec<TriMesh> = (0..posed.len())
            .map(|li| TriMesh::new(host_vertices(&posed[li]).remove(0), self.faces[li].clone()))
            .collect();
        let mut bvhs = self.occluders.lock().expect("occluder lock");
        if bvhs.len() == meshes.len() {
            bvhs.iter_mut().zip(&meshes).for_each(|(b, m)| b.refit_boxes(&m.positions));
        } else {
            *bvhs = meshes.iter().map(TriangleBvh::new).collect();
        }
        // The outer layer's tree first: a ray from the body under the garment ends there sooner
        // (any order gives the same answer).
        let occluders: Vec<&TriangleBvh> = bvhs.iter().rev().collect();
        let opts = DatasetOptions::default();
        (0..posed.len())
            .map(|li| {
                let raster = &self.rasters[li].raster;
                let rays: Vec<f32> = cameras
                    .iter()
                    .flat_map(|c| view_rays(raster, &self.faces[li], &meshes[li].positions, root_t, c))
                    .collect();
                // The AO of a vertex depends on its position and normal only: ray-cast at the
                // vertices the AO map reads, the map is the one of every vertex's AO.
                let normals = meshes[li].vertex_normals();
                let read = &self.ao_vertices[li];
                let at = |v: &[Vec3]| read.iter().map(|&i| v[i as usize]).collect::<Vec<_>>();
                let (points, normals) = (at(&meshes[li].positions), at(&normals));
                let occlusion =
                    ambient_occlusion(&occluders, &points, &normals, self.ao_rays, opts.ao_distance_mm, 0.5);
                let mut ao = vec![0.0f32; meshes[li].positions.len()];
                for (&i, a) in read.iter().zip(occlusion) {
                    ao[i as usize] = a;
                }
                let map = to_uv(&self.ao_maps[li], &ao, 1);
                let a = self.ao_maps[li].raster.width;
                let ao: Vec<f32> = (0..b).flat_map(|_| map.data.iter().copied()).collect();
                (
                    Tensor::<4>::from_data(TensorData::new(rays, [b, 3, t, t]), &device),
                    Tensor::<4>::from_data(TensorData::new(ao, [b, 1, a, a]), &device),
                )
            })
            .collect()
    }

    /// The single-layer baseline's frame decoded for `cameras` from latent `z` (`[1, C, s, s]`)
    /// and drawn: its posed surface `[B, V, 3]`, its output per view, the render.
    #[allow(clippy::too_many_arguments)]
    pub fn render_single_layer(
        &self,
        model: &SingleLayerAvatar,
        ctx: &AvatarContext,
        pose: Tensor<2>,
        face: Tensor<2>,
        z: Tensor<4>,
        transforms: Tensor<4>,
        root_t: Mat3,
        cameras: &[Camera],
    ) -> (Tensor<3>, LayerOutput, Rendered) {
        let (b, t) = (cameras.len(), self.rasters[0].raster.width);
        let device = pose.device();
        let zeros = |s: usize, c: usize| Tensor::<4>::zeros([1, c, s, s], &device);
        let first =
            model.decode(pose.clone(), face.clone(), z.clone(), zeros(t, 3), zeros(self.ao_maps[0].raster.width, 1));
        let lg = &ctx.geometry[0];
        let posed = lg.lbs.forward(lg.unposed(first.decoded.geometry), transforms);
        let (rays, ao) = self.view_inputs(std::slice::from_ref(&posed), root_t, cameras).remove(0);
        let out = model.decode(expand2(pose, b), expand2(face, b), expand4(z, b), rays, ao);
        let posed = expand3(posed, b);
        let rendered =
            self.renderer.render(cameras, &self.scene(0, posed.clone(), out.final_texture.clone(), None), None);
        (posed, out, rendered)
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

fn expand2(x: Tensor<2>, b: usize) -> Tensor<2> {
    let [_, n] = x.dims();
    x.expand([b, n])
}

fn expand3(x: Tensor<3>, b: usize) -> Tensor<3> {
    let [_, v, _] = x.dims();
    x.expand([b, v, 3])
}

fn expand4(x: Tensor<4>, b: usize) -> Tensor<4> {
    let [_, c, h, w] = x.dims();
    x.expand([b, c, h, w])
}

/// The capture must be the one the dataset was built from: same cameras.json (sha256).
pub(crate) fn check_capture(ds: &UvDataset, capture: &Capture) -> Result<(), TrainError> {
    let path = capture.root.join("cameras.json");
    let ours = data::hash::sha256_file(&path)?;
    match ds.manifest.hashes.get("cameras.json") {
        Some(h) if *h != ours => Err(TrainError::invalid(
            &path,
            format!(
                "does not match the dataset {} (its cameras.json had sha256 {h}, this one {ours})",
                ds.root.display()
            ),
        )),
        _ => Ok(()),
    }
}

//! What the networks need from a UV dataset, built once per run: the per-layer geometry
//! constants (UV → vertices, mean shape, LBS weights, Laplacian) and the conditioning masks, plus
//! the mapping from a data batch to the networks' inputs and targets. A single-layer dataset
//! (the baseline's) has one layer, in body topology; the config must say `layers = "single"`.

use crate::run::batcher::{AvatarBatch, Shapes};
use crate::run::config::TrainingConfig;
use burn::tensor::{Device, Tensor, TensorData};
use data::dataset::UvDataset;
use geometry::Vec3;
use geometry::uv::UvMapping;
use models::avatar::{AvatarInput, LayerInput, LayerTargets, TextureNormalisation, TwoLayerAvatar};
use models::config::Layer;
use models::layer_geometry::LayerGeometry;
use models::masks::ConditioningMasks;
use models::single_layer::SingleLayerAvatar;

/// A dataset that does not fit the run's config (layers, map sizes, pose or face length), or
/// constants that cannot be built from it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ContextError(pub String);

/// UV raster size the conditioning masks are computed at.
pub const MASK_RASTER: usize = 128;

/// The per-run constants the networks need from a UV dataset: per-layer geometry, conditioning
/// masks, tensor sizes and texture statistics.
pub struct AvatarContext {
    /// Body, clothing (or the single layer).
    pub geometry: Vec<LayerGeometry>,
    /// The spatially localised pose and face conditioning masks, from the body's skinning weights.
    pub masks: ConditioningMasks,
    /// The dataset's tensor sizes.
    pub shapes: Shapes,
    /// Per layer: mean unposed vertices (mm), host copy.
    pub means: Vec<Vec<Vec3>>,
    /// Per layer: the dataset's texture statistics.
    pub textures: Vec<TextureNormalisation>,
}

impl AvatarContext {
    /// Checks that the dataset fits the config and builds the constants on `device`.
    pub fn new(cfg: &TrainingConfig, ds: &UvDataset, device: &Device) -> Result<AvatarContext, ContextError> {
        let m = &ds.manifest;
        let c = &cfg.model;
        let root = ds.root.display();
        let bad = |msg: String| ContextError(format!("dataset {root} does not fit the config: {msg}"));
        match (m.is_single_layer(), c.is_single_layer()) {
            (true, false) => return Err(bad("it is a single-layer dataset (the baseline's), the model two-layer (train it with configs/single-layer.toml)".into())),
            (false, true) => return Err(bad("the model is single-layer (model.layers = \"single\"), the dataset two-layer (build it with `twolayer dataset --single-layer`)".into())),
            _ => {}
        }
        for (name, layer) in [("body", Layer::Body), ("clothing", Layer::Clothing)] {
            let (uv, tex) = (c.uv_size(layer), c.texture_size(layer));
            if m.geometry_size != uv || m.texture_size != tex {
                return Err(bad(format!(
                    "model.{name}.uv_size / texture_size are {uv} / {tex}, the dataset's geometry / texture maps are {}² / {}² (rebuild it with --geometry-size {uv} --texture-size {tex})",
                    m.geometry_size, m.texture_size
                )));
            }
        }
        if m.ao_size != c.shadow.ao_size {
            return Err(bad(format!(
                "model.shadow.ao_size is {}, the dataset's AO maps are {}²",
                c.shadow.ao_size, m.ao_size
            )));
        }
        if m.pose_dim != c.pose_dim || m.face_dim != c.face_dim {
            return Err(bad(format!(
                "model pose_dim / face_dim are {} / {}, the dataset's are {} / {}",
                c.pose_dim, c.face_dim, m.pose_dim, m.face_dim
            )));
        }
        let reg = &ds.registration;
        let names = m.layer_names();
        // The single layer is the tracked surface: body topology, UVs and skinning.
        let templates = [(&reg.body, &reg.body_weights), (&reg.garment, &reg.garment_weights)];
        let mut geometry = Vec::new();
        let mut means = Vec::new();
        for (li, (t, w)) in templates.into_iter().take(names.len()).enumerate() {
            let mapping = UvMapping::new(&t.mesh.faces, t.mesh.num_vertices(), &t.uv, m.geometry_size, m.geometry_size)
                .map_err(|e| ContextError(e.to_string()))?;
            let mean: Vec<Vec3> = ds.constants[&format!("{}.mean", names[li])]
                .to_f32()
                .chunks(3)
                .map(|c| Vec3::new(c[0], c[1], c[2]))
                .collect();
            geometry.push(LayerGeometry::new(&t.mesh, &mapping, &mean, w, reg.rig.len(), device));
            means.push(mean);
        }
        // Masks are computed on a finer UV raster than small decoders use, so that small parts
        // (hands) cover texels; it is a multiple of every power-of-two grid up to its size.
        let raster = MASK_RASTER.max(m.geometry_size);
        let body = &reg.body;
        let mask_mapping = UvMapping::new(&body.mesh.faces, body.mesh.num_vertices(), &body.uv, raster, raster)
            .map_err(|e| ContextError(e.to_string()))?;
        let masks = ConditioningMasks::from_skinning(
            &mask_mapping,
            &reg.body_weights,
            &reg.rig,
            c.pose_dim,
            c.face_dim,
            c.grid_size,
            &c.masks,
        )
        .map_err(|e| ContextError(e.to_string()))?;
        let shapes = Shapes::of(m);
        let textures = names
            .iter()
            .map(|l| TextureNormalisation::new(m.layers[*l].texture_mean, m.layers[*l].texture_std))
            .collect();
        Ok(AvatarContext { geometry, masks, shapes, means, textures })
    }

    /// A freshly initialised avatar of the config, with this dataset's texture statistics.
    pub fn init_avatar(&self, cfg: &TrainingConfig, device: &Device) -> Result<TwoLayerAvatar, ContextError> {
        let model = cfg.model.avatar().init(&self.masks, device).map_err(|e| ContextError(e.to_string()))?;
        Ok(model.with_texture_statistics([self.textures[0], self.textures[1]]))
    }

    /// A freshly initialised single-layer avatar (the baseline) with this dataset's statistics.
    pub fn init_single_layer(&self, cfg: &TrainingConfig, device: &Device) -> SingleLayerAvatar {
        cfg.model.single_layer_avatar().init(&self.masks, device).with_texture_statistics(self.textures[0])
    }

    /// One layer's network input: the encoder's geometry and mean-view texture, the sample
    /// camera's view rays, the AO map.
    pub fn layer_input(l: &crate::run::batcher::LayerBatch) -> LayerInput {
        LayerInput {
            geometry: l.geometry.clone(),
            texture: l.texture_mean.clone(),
            rays: l.view_dir.clone(),
            ao: l.ao.clone(),
        }
    }

    /// The networks' inputs for a batch: pose, face, and per layer the encoder's geometry and
    /// mean-view texture, the sample camera's view rays and the AO map.
    pub fn input(batch: &AvatarBatch) -> AvatarInput {
        AvatarInput {
            pose: batch.pose.clone(),
            face: batch.face.clone(),
            body: Self::layer_input(batch.body()),
            clothing: Self::layer_input(batch.clothing()),
        }
    }

    /// Targets: unposed vertices (the dataset stores them mean-subtracted; the mean is added back
    /// because [`LayerGeometry::unposed`] predicts absolute unposed positions), and the sample
    /// camera's unwrapped texture and visibility; one per layer of the batch.
    pub fn targets(&self, batch: &AvatarBatch) -> Vec<LayerTargets> {
        let layer = |l: &crate::run::batcher::LayerBatch, g: &LayerGeometry| LayerTargets {
            vertices: l.vertices.clone() + g.mean.clone().unsqueeze_dim(0),
            texture: l.texture.clone(),
            visible: l.visibility.clone(),
        };
        batch.layers.iter().zip(&self.geometry).map(|(l, g)| layer(l, g)).collect()
    }
}

/// A host `[n]` vector as a tensor.
pub fn vector(v: Vec<f32>, device: &Device) -> Tensor<1> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

//! Weights for every tool: a trained network as `model.safetensors` beside its burnpack record
//! (`model.bpk`, which only Burn reads), in every checkpoint and every temporal-CNN folder.
//!
//! Names are the networks' module paths as Burn's store collects them (field names joined by
//! `.`, a `Vec`'s entries by index: `decoder.trunks.0.ups.1.block.conv_a.v`), so they are as
//! stable as the networks' field names; docs/weights.md lists them. Every tensor is `F32`.
//! Besides the parameters the file holds the constants a network needs to run, under the same
//! kind of path: the body conditioning's UV masks (`decoder.body.pose.mask`, `[P, G, G]`) and
//! the dataset's texture statistics (`body_texture.mean`, `body_texture.std`, `[3]`, 0–255).
//! Metadata (`__metadata__`): `twolayer.kind` (`two-layer`, `single-layer`, `temporal-cnn`),
//! `twolayer.network` (the network config as JSON, e.g. `TwoLayerAvatarConfig`), and
//! `twolayer.weights_version` ([`VERSION`]). The file is written atomically.

use crate::run::error::TrainError;
use burn::module::Module;
use burn::store::ModuleSnapshot;
use burn::tensor::Tensor;
use data::tensors::{HostTensor, TensorMap, write_tensors_with_metadata};
use models::avatar::{TextureNormalisation, TwoLayerAvatar};
use models::single_layer::SingleLayerAvatar;
use models::tcn::TemporalCnn;
use safetensors::Dtype;
use std::collections::HashMap;
use std::path::Path;

/// The file's name in a checkpoint or temporal-CNN folder.
pub const FILE: &str = "model.safetensors";
/// Version of the layout above (metadata `twolayer.weights_version`).
pub const VERSION: &str = "1";

/// A network that can be written as [`FILE`]: its kind and the constants it runs with.
pub trait Exportable: Module {
    /// `twolayer.kind` in the metadata.
    const KIND: &'static str;
    /// The non-parameter tensors, each under its module path: `(name, shape, values)`.
    fn constants(&self) -> Vec<(String, Vec<usize>, Vec<f32>)>;
}

/// A tensor's name, shape and values (f32) on the host.
pub(crate) fn tensor<const D: usize>(name: &str, t: &Tensor<D>) -> (String, Vec<usize>, Vec<f32>) {
    let values: Vec<f32> = t.clone().into_data().convert::<f32>().try_into_vec().expect("an f32 tensor");
    (name.to_string(), t.dims().to_vec(), values)
}

fn statistics(prefix: &str, s: &TextureNormalisation) -> [(String, Vec<usize>, Vec<f32>); 2] {
    [(format!("{prefix}.mean"), vec![3], s.mean.to_vec()), (format!("{prefix}.std"), vec![3], s.std.to_vec())]
}

impl Exportable for TwoLayerAvatar {
    const KIND: &'static str = "two-layer";
    fn constants(&self) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let body = &self.decoder.body;
        let mut c =
            vec![tensor("decoder.body.pose.mask", &body.pose.mask), tensor("decoder.body.face.mask", &body.face.mask)];
        c.extend(statistics("body_texture", &self.body_texture));
        c.extend(statistics("clothing_texture", &self.clothing_texture));
        c
    }
}

impl Exportable for SingleLayerAvatar {
    const KIND: &'static str = "single-layer";
    fn constants(&self) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let conditioning = &self.network.decoder.conditioning;
        let mut c = vec![
            tensor("network.decoder.conditioning.pose.mask", &conditioning.pose.mask),
            tensor("network.decoder.conditioning.face.mask", &conditioning.face.mask),
        ];
        c.extend(statistics("texture", &self.texture));
        c
    }
}

impl Exportable for TemporalCnn {
    const KIND: &'static str = "temporal-cnn";
    fn constants(&self) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        Vec::new()
    }
}

/// Writes `model`'s parameters and constants to `path` (atomically) with `network` (the
/// network config as JSON) in the metadata.
pub fn save<M: Exportable>(model: &M, network: &str, path: &Path) -> Result<(), TrainError> {
    let invalid = |m: String| TrainError::invalid(path, m);
    let mut tensors = TensorMap::new();
    for t in model.collect(None, None, false) {
        if t.dtype != burn::tensor::DType::F32 {
            return Err(invalid(format!("{} is {:?}: only f32 weights are exported", t.name, t.dtype)));
        }
        let bytes = t.to_bytes().map_err(|e| invalid(format!("{}: {e}", t.name)))?;
        tensors
            .insert(t.name.clone(), HostTensor { dtype: Dtype::F32, shape: t.shape.to_vec(), bytes: bytes.to_vec() });
    }
    for (name, shape, values) in model.constants() {
        if tensors.insert(name.clone(), HostTensor::f32(&shape, &values)).is_some() {
            return Err(invalid(format!("constant {name} has a parameter's name")));
        }
    }
    let metadata = HashMap::from([
        ("twolayer.kind".to_string(), M::KIND.to_string()),
        ("twolayer.network".to_string(), network.to_string()),
        ("twolayer.weights_version".to_string(), VERSION.to_string()),
    ]);
    Ok(write_tensors_with_metadata(path, &tensors, Some(metadata))?)
}

/// The network config JSON of a Burn config (what [`save`] records).
pub fn network_json(config: &impl burn::config::Config) -> String {
    serde_json::to_string(config).expect("configs serialise")
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use models::masks::ConditioningMasks;
    use models::tcn::TemporalCnnConfig;
    use safetensors::SafeTensors;
    use std::collections::{BTreeMap, BTreeSet};
    use std::path::PathBuf;

    /// A file's tensor names with list indices as `N` and each convolution's three as `{v,g,bias}`.
    fn patterns(path: &Path) -> BTreeSet<String> {
        let bytes = std::fs::read(path).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        st.names()
            .iter()
            .map(|n| {
                let n = n
                    .split('.')
                    .map(|p| if p.parse::<usize>().is_ok() { "N" } else { p })
                    .collect::<Vec<_>>()
                    .join(".");
                match n.rsplit_once('.') {
                    Some((head, "v" | "g" | "bias")) => format!("{head}.{{v,g,bias}}"),
                    _ => n,
                }
            })
            .collect()
    }

    #[test]
    fn the_documented_names_are_the_exported_ones() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
        let doc = std::fs::read_to_string(root.join("docs/weights.md")).unwrap();
        let block = doc.split("```text\n").nth(1).unwrap().split("```").next().unwrap();
        let mut documented: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for section in block.split("\n\n") {
            let mut lines = section.lines();
            let kind = lines.next().unwrap().to_string();
            documented.insert(kind, lines.map(str::to_string).collect());
        }
        let device = Device::flex();
        let dir = tempfile::tempdir().unwrap();
        let load = |name: &str| crate::run::config::TrainingConfig::load(&root.join("configs").join(name)).unwrap();
        let masks = |m: &models::config::ModelConfig| ConditioningMasks {
            grid: m.grid_size,
            pose_dim: m.pose_dim,
            face_dim: m.face_dim,
            pose: vec![1.0; m.pose_dim * m.grid_size * m.grid_size],
            face: vec![1.0; m.face_dim * m.grid_size * m.grid_size],
        };
        let mut exported: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        let mut add = |kind: &str, path: PathBuf| exported.entry(kind.into()).or_default().extend(patterns(&path));
        // Two layers: with a body latent (tiny, its encoder), with a texture branch (quality).
        for (name, latent) in [("tiny.toml", true), ("quality.toml", false)] {
            let mut cfg = load(name).model;
            cfg.body.use_latent = latent;
            let avatar = cfg.avatar().init(&masks(&cfg), &device).unwrap();
            let path = dir.path().join(format!("{name}.safetensors"));
            save(&avatar, &network_json(&cfg.avatar()), &path).unwrap();
            add("two-layer", path);
        }
        let cfg = load("single-layer.toml").model;
        let single = cfg.single_layer_avatar().init(&masks(&cfg), &device);
        let path = dir.path().join("single.safetensors");
        save(&single, &network_json(&cfg.single_layer_avatar()), &path).unwrap();
        add("single-layer", path);
        let path = dir.path().join("tcn.safetensors");
        save(&cfg.tcn().init(&device), &network_json(&cfg.tcn()), &path).unwrap();
        add("temporal-cnn", path);
        assert_eq!(exported, documented, "docs/weights.md lists other names than the networks export");
    }

    #[test]
    fn a_temporal_cnn_is_written_with_every_parameter_under_its_module_path() {
        let device = Device::flex();
        let cfg = TemporalCnnConfig::new(6, vec![8, 8, 4], 1, 2).with_seed(3);
        let tcn = cfg.init(&device);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(FILE);
        save(&tcn, &network_json(&cfg), &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        // Three blocks of three convolutions of (v, g, bias).
        assert_eq!(st.len(), 27);
        let v = st.tensor("blocks.1.conv_b.v").unwrap();
        assert_eq!(v.shape(), &[8, 8, 3]);
        let want: Vec<f32> = tcn.blocks[1].conv_b.v.val().into_data().try_into_vec().unwrap();
        let got: Vec<f32> = v.data().chunks(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
        assert_eq!(got, want);
        assert_eq!(st.tensor("blocks.2.skip.bias").unwrap().shape(), &[4, 1]);
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let meta = meta.metadata().clone().unwrap();
        assert_eq!(meta["twolayer.kind"], "temporal-cnn");
        let back: TemporalCnnConfig = serde_json::from_str(&meta["twolayer.network"]).unwrap();
        assert_eq!(back, cfg);
    }
}

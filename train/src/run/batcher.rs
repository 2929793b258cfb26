//! Burn `Dataset` and `Batcher` over a UV dataset (`data::dataset`, which knows no Burn):
//! (frame, camera) samples for the two-layer networks (or the single-layer baseline's one layer:
//! the layers are the manifest's, [`data::dataset::Manifest::layer_names`]), and the windows of the L most recent pose
//! vectors that the temporal CNN reads.
//!
//! Textures are normalised per channel with the manifest's statistics, `(x − mean) / std`;
//! geometry stays in millimetres (the networks scale it), visibility is 0/1.

use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::{Dataset, DatasetError};
use burn::tensor::{Device, Tensor, TensorData};
use data::dataset::UvDataset;
use data::error::DataError;
use data::tensors::TensorMap;
use std::sync::{Arc, Mutex};

/// Which frames of the manifest's split.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// The manifest's training frames.
    Train,
    /// The manifest's held-out validation frames.
    Validation,
    /// Every frame of the dataset.
    All,
}

/// One layer of one (frame, camera) sample, on the host.
#[derive(Clone, Debug)]
pub struct LayerItem {
    /// Geometry map `[3, G, G]`, flattened: unposed, mean-subtracted vertex positions in UV space
    /// (mm).
    pub geometry: Vec<f32>,
    /// Unposed, mean-subtracted vertices `[V, 3]` (mm), the geometry target.
    pub vertices: Vec<f32>,
    /// The visibility-weighted mean over cameras of the unwrapped textures `[3, T, T]`, normalised
    /// (the encoder's input).
    pub texture_mean: Vec<f32>,
    /// The sample camera's unwrapped texture `[3, T, T]`, normalised.
    pub texture: Vec<f32>,
    /// The sample camera's visibility `[1, T, T]`: 1 where the texel is seen, else 0.
    pub visibility: Vec<f32>,
    /// The sample camera's view rays `[3, T, T]`: unit rays from the camera centre to each texel's
    /// surface point, in the root joint's frame.
    pub view_dir: Vec<f32>,
    /// Ambient-occlusion map `[1, A, A]` in [0, 1] (1 = open), cast from every layer.
    pub ao: Vec<f32>,
}

/// One (frame, camera) sample, on the host, as [`AvatarDataset`] reads it.
#[derive(Clone, Debug)]
pub struct TwoLayerItem {
    /// Dataset (registration) frame.
    pub frame: usize,
    /// Index into the manifest's cameras.
    pub camera: usize,
    /// The manifest's layers in order: body, clothing (or the single layer).
    pub layers: Vec<LayerItem>,
    /// The frame's pose vector `[P]`: local axis-angle rotations (rad) of the non-root joints.
    pub pose: Vec<f32>,
    /// The frame's face keypoints `[F]` in the head joint's frame minus their mean over frames
    /// (mm).
    pub face: Vec<f32>,
    /// The frame's LBS transforms `[J, 3, 4]` (`[R | t]`, mm).
    pub joint_transforms: Vec<f32>,
}

/// Sizes the batcher needs to shape tensors.
#[derive(Clone, Debug)]
pub struct Shapes {
    /// Geometry map side G (texels).
    pub geometry: usize,
    /// Texture map side T (texels).
    pub texture: usize,
    /// Ambient-occlusion map side A (texels).
    pub ao: usize,
    /// Per layer (the manifest's order).
    pub vertices: Vec<usize>,
    /// Pose vector length P.
    pub pose: usize,
    /// Face vector length F.
    pub face: usize,
    /// Joints J of the rig.
    pub joints: usize,
}

impl Shapes {
    /// The sizes of a dataset's manifest.
    pub fn of(m: &data::dataset::Manifest) -> Shapes {
        Shapes {
            geometry: m.geometry_size,
            texture: m.texture_size,
            ao: m.ao_size,
            vertices: m.layer_names().iter().map(|l| m.layers[*l].vertices).collect(),
            pose: m.pose_dim,
            face: m.face_dim,
            joints: m.num_joints,
        }
    }
}

/// (frame, camera) samples of one split; the last frame read is cached (samples of a frame are
/// consecutive in the item order).
pub struct AvatarDataset {
    ds: Arc<UvDataset>,
    items: Vec<(usize, usize)>,
    cache: Mutex<Option<(usize, Arc<TensorMap>)>>,
}

impl AvatarDataset {
    /// The (frame, camera) samples of `split`'s frames, every camera of each frame in turn.
    pub fn new(ds: Arc<UvDataset>, split: Split) -> Self {
        let m = &ds.manifest;
        let frames = match split {
            Split::Train => &m.train_frames,
            Split::Validation => &m.validation_frames,
            Split::All => &m.frames,
        };
        let items = frames.iter().flat_map(|&f| (0..m.cameras.len()).map(move |c| (f, c))).collect();
        AvatarDataset { ds, items, cache: Mutex::new(None) }
    }

    /// The tensor sizes of the dataset's manifest.
    pub fn shapes(&self) -> Shapes {
        Shapes::of(&self.ds.manifest)
    }

    /// The (frame, camera) of each item.
    pub fn items(&self) -> &[(usize, usize)] {
        &self.items
    }

    /// Per frame, the index of its first camera's item (one sample per frame).
    pub fn first_camera_items(&self) -> std::collections::HashMap<usize, usize> {
        (0..self.items.len()).filter(|&i| self.items[i].1 == 0).map(|i| (self.items[i].0, i)).collect()
    }

    fn frame(&self, f: usize) -> Result<Arc<TensorMap>, DataError> {
        let mut c = self.cache.lock().expect("cache lock");
        if let Some((cf, t)) = c.as_ref()
            && *cf == f
        {
            return Ok(t.clone());
        }
        let t = Arc::new(self.ds.read_frame(f)?);
        *c = Some((f, t.clone()));
        Ok(t)
    }

    fn item(&self, index: usize) -> Result<TwoLayerItem, DataError> {
        let (frame, camera) = self.items[index];
        let t = self.frame(frame)?;
        let m = &self.ds.manifest;
        let path = self.ds.frame_path(frame);
        let get =
            |name: &str| t.get(name).ok_or_else(|| DataError::invalid(&path, format!("tensor '{name}' is missing")));
        let per = m.texture_size * m.texture_size;
        let layer = |l: &str| -> Result<LayerItem, DataError> {
            let info = &m.layers[l];
            let norm = |v: Vec<f32>| -> Vec<f32> {
                v.iter()
                    .enumerate()
                    .map(|(i, &x)| (x - info.texture_mean[i / per]) / info.texture_std[i / per].max(1e-3))
                    .collect()
            };
            let cam = |name: &str, ch: usize| -> Result<Vec<f32>, DataError> {
                Ok(get(&format!("{l}.{name}"))?.to_f32()[camera * ch * per..(camera + 1) * ch * per].to_vec())
            };
            Ok(LayerItem {
                geometry: get(&format!("{l}.geometry"))?.to_f32(),
                vertices: get(&format!("{l}.vertices"))?.to_f32(),
                texture_mean: norm(get(&format!("{l}.texture_mean"))?.to_f32()),
                texture: norm(cam("texture", 3)?),
                visibility: cam("visibility", 1)?,
                view_dir: cam("view_dir", 3)?,
                ao: get(&format!("{l}.ao"))?.to_f32(),
            })
        };
        Ok(TwoLayerItem {
            frame,
            camera,
            layers: m.layer_names().into_iter().map(layer).collect::<Result<_, _>>()?,
            pose: get("pose")?.to_f32(),
            face: get("face")?.to_f32(),
            joint_transforms: get("joint_transforms")?.to_f32(),
        })
    }
}

impl Dataset<TwoLayerItem> for AvatarDataset {
    fn get(&self, index: usize) -> Result<TwoLayerItem, DatasetError> {
        self.item(index).map_err(DatasetError::new)
    }
    fn len(&self) -> usize {
        self.items.len()
    }
}

/// One layer of a batch.
#[derive(Clone, Debug)]
pub struct LayerBatch {
    /// [B, 3, G, G] mm.
    pub geometry: Tensor<4>,
    /// [B, V, 3] mm (unposed, mean subtracted).
    pub vertices: Tensor<3>,
    /// [B, 3, T, T] normalised.
    pub texture_mean: Tensor<4>,
    /// [B, 3, T, T] normalised: the sample camera's unwrapped texture.
    pub texture: Tensor<4>,
    /// [B, 1, T, T] 0/1.
    pub visibility: Tensor<4>,
    /// [B, 3, T, T] unit rays in the root frame.
    pub view_dir: Tensor<4>,
    /// [B, 1, A, A] in [0, 1].
    pub ao: Tensor<4>,
}

/// A batch of (frame, camera) samples: per layer (two, or the single-layer baseline's one) its
/// maps, and each frame's pose, face and skinning transforms.
#[derive(Clone, Debug)]
pub struct AvatarBatch {
    /// Dataset (registration) frame of each sample.
    pub frames: Vec<usize>,
    /// Index into the manifest's cameras of each sample.
    pub cameras: Vec<usize>,
    /// Body, clothing — or the single layer alone.
    pub layers: Vec<LayerBatch>,
    /// [B, P].
    pub pose: Tensor<2>,
    /// [B, F].
    pub face: Tensor<2>,
    /// [B, J, 3, 4].
    pub joint_transforms: Tensor<4>,
}

/// Stacks samples of an [`AvatarDataset`] into an [`AvatarBatch`] on a device.
#[derive(Clone, Debug)]
pub struct AvatarBatcher {
    /// The tensor sizes of the dataset.
    pub shapes: Shapes,
}

fn stack<const D: usize>(items: impl Iterator<Item = Vec<f32>>, shape: [usize; D], device: &Device) -> Tensor<D> {
    let data: Vec<f32> = items.flatten().collect();
    Tensor::from_data(TensorData::new(data, shape), device)
}

impl Batcher<TwoLayerItem, AvatarBatch> for AvatarBatcher {
    fn batch(&self, items: Vec<TwoLayerItem>, device: &Device) -> AvatarBatch {
        let s = &self.shapes;
        let b = items.len();
        let (g, t, a) = (s.geometry, s.texture, s.ao);
        let layer = |li: usize| {
            let pick = |f: fn(&LayerItem) -> &Vec<f32>| items.iter().map(move |it| f(&it.layers[li]).clone());
            LayerBatch {
                geometry: stack(pick(|l| &l.geometry), [b, 3, g, g], device),
                vertices: stack(pick(|l| &l.vertices), [b, s.vertices[li], 3], device),
                texture_mean: stack(pick(|l| &l.texture_mean), [b, 3, t, t], device),
                texture: stack(pick(|l| &l.texture), [b, 3, t, t], device),
                visibility: stack(pick(|l| &l.visibility), [b, 1, t, t], device),
                view_dir: stack(pick(|l| &l.view_dir), [b, 3, t, t], device),
                ao: stack(pick(|l| &l.ao), [b, 1, a, a], device),
            }
        };
        AvatarBatch {
            frames: items.iter().map(|i| i.frame).collect(),
            cameras: items.iter().map(|i| i.camera).collect(),
            layers: (0..s.vertices.len()).map(layer).collect(),
            pose: stack(items.iter().map(|i| i.pose.clone()), [b, s.pose], device),
            face: stack(items.iter().map(|i| i.face.clone()), [b, s.face], device),
            joint_transforms: stack(items.iter().map(|i| i.joint_transforms.clone()), [b, s.joints, 3, 4], device),
        }
    }
}

impl AvatarBatch {
    /// The inner layer (the first layer: the single layer of a single-layer batch).
    pub fn body(&self) -> &LayerBatch {
        &self.layers[0]
    }

    /// The clothing layer; a two-layer batch's (the trainers check the dataset's kind on open).
    pub fn clothing(&self) -> &LayerBatch {
        self.layers.get(1).expect("a two-layer batch")
    }
}

/// The window of the `window` most recent pose vectors ending at position `t` of `poses`
/// (oldest first); before the first frame, the first pose repeats. `[window × P]`.
pub fn pose_window(poses: &[Vec<f32>], t: usize, window: usize) -> Vec<f32> {
    (0..window).flat_map(|k| poses[(t + k + 1).saturating_sub(window)].clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_windows_look_back_and_repeat_the_first_frame() {
        let poses: Vec<Vec<f32>> = (0..5).map(|f| vec![f as f32, 10.0 + f as f32]).collect();
        assert_eq!(pose_window(&poses, 3, 3), vec![1.0, 11.0, 2.0, 12.0, 3.0, 13.0]);
        assert_eq!(pose_window(&poses, 0, 3), vec![0.0, 10.0, 0.0, 10.0, 0.0, 10.0]);
        assert_eq!(pose_window(&poses, 4, 1), vec![4.0, 14.0]);
    }
}

//! Decoded geometry back to vertices, differentiably: the Burn counterpart of
//! [`geometry::uv::from_uv`]. Each vertex reads the texels and weights the geometry crate's
//! [`UvMapping`] precomputed (bilinear over covered texels at each of its UV coordinates, seam
//! duplicates averaged). Stored as constant tensors padded to `K` samples per vertex (padding
//! reads texel 0 with weight 0): a gather of `V·K` texels, a weighted sum over `K`. Gradients
//! flow back to the UV map (the gather's backward is a scatter-add).

use crate::cpu_gather::{GatherTable, weighted_gather};
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};
use geometry::uv::UvMapping;
use std::sync::Arc;

/// A decoded UV map → per-vertex values, as constant padded gathers of the mapping's texel samples.
#[derive(Module, Debug)]
pub struct UvToVertices {
    /// `[V · K]` texel indices (row-major texel order, as the mapping's raster).
    pub index: Tensor<1, Int>,
    /// `[V, K]` weights.
    pub weight: Tensor<2>,
    /// Vertices `V`.
    pub num_vertices: usize,
    /// Samples per vertex `K` (the largest count; shorter lists padded with weight 0).
    pub samples: usize,
    /// Side of the square UV map `S` the mapping was built for.
    pub size: usize,
    /// The same samples as one weighted gather, for Flex ([`crate::cpu_gather`]).
    #[module(skip)]
    pub table: Arc<GatherTable>,
}

impl UvToVertices {
    /// The gather of `mapping`'s texel samples (square maps only).
    pub fn new(mapping: &UvMapping, device: &Device) -> UvToVertices {
        let v = mapping.num_vertices;
        let k = (0..v).map(|i| mapping.sample_offsets[i + 1] - mapping.sample_offsets[i]).max().unwrap_or(0).max(1);
        let mut index = vec![0i64; v * k];
        let mut weight = vec![0.0f32; v * k];
        for i in 0..v {
            for (j, s) in (mapping.sample_offsets[i]..mapping.sample_offsets[i + 1]).enumerate() {
                index[i * k + j] = mapping.sample_index[s] as i64;
                weight[i * k + j] = mapping.sample_weight[s];
            }
        }
        assert_eq!(mapping.raster.width, mapping.raster.height, "UvToVertices: square maps only");
        let texels = mapping.raster.width * mapping.raster.height;
        let table = GatherTable::new(v, k, texels, index.iter().map(|&i| i as u32).collect(), weight.clone());
        UvToVertices {
            table: Arc::new(table),
            index: Tensor::from_data(TensorData::new(index, [v * k]), device),
            weight: Tensor::from_data(TensorData::new(weight, [v, k]), device),
            num_vertices: v,
            samples: k,
            size: mapping.raster.width,
        }
    }

    /// `[B, C, S, S]` UV map → `[B, V, C]` vertex values.
    pub fn forward(&self, map: Tensor<4>) -> Tensor<3> {
        let [b, c, h, w] = map.dims();
        assert_eq!((h, w), (self.size, self.size), "UvToVertices: map is {h}×{w}, mapping {}", self.size);
        let v = self.num_vertices;
        if crate::cpu_conv::available(&map.device()) {
            return weighted_gather(map.reshape([b * c, h * w, 1]), &self.table).reshape([b, c, v]).swap_dims(1, 2);
        }
        self.forward_composed(map)
    }

    /// [`forward`](Self::forward) composed of Burn ops (other backends; the reference of the
    /// fused gather's tests).
    pub fn forward_composed(&self, map: Tensor<4>) -> Tensor<3> {
        let [b, c, h, w] = map.dims();
        let (v, k) = (self.num_vertices, self.samples);
        let texels = map.reshape([b, c, h * w]).select(2, self.index.clone()).reshape([b, c, v, k]);
        let values = (texels * self.weight.clone().reshape([1, 1, v, k])).sum_dim(3).reshape([b, c, v]);
        values.swap_dims(1, 2)
    }
}

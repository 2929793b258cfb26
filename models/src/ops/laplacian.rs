//! The uniform mesh Laplacian as a constant sparse operator, for the Laplacian term of Eq. (1)
//! and (2): `(L x)_i = mean_{j ∈ N(i)} x_j − x_i` over the one-ring of
//! [`geometry::mesh::TriMesh::neighbours`] (the same operator as
//! `TriMesh::uniform_laplacian`; isolated vertices give 0). Stored as a neighbour gather padded
//! to the largest degree (padding reads vertex 0 with weight 0) and a mean.

use crate::cpu_gather::{GatherTable, weighted_gather};
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};
use geometry::mesh::TriMesh;
use std::sync::Arc;

/// The uniform mesh Laplacian `(L x)_i = mean_{j ∈ N(i)} x_j − x_i` as a constant padded gather.
#[derive(Module, Debug)]
pub struct UniformLaplacian {
    /// `[V · K]` neighbour indices.
    pub index: Tensor<1, Int>,
    /// `[V, K]`: `1 / deg(i)` for real neighbours, 0 for padding.
    pub weight: Tensor<2>,
    /// `[V]`: 1 for vertices with neighbours, 0 for isolated ones.
    pub connected: Tensor<1>,
    /// Vertices `V`.
    pub num_vertices: usize,
    /// Neighbours per vertex `K` (the largest degree).
    pub degree: usize,
    /// The same operator as one weighted gather (neighbours at `1 / deg`, the vertex itself at
    /// −1), for Flex ([`crate::cpu_gather`]).
    #[module(skip)]
    pub table: Arc<GatherTable>,
}

impl UniformLaplacian {
    /// The Laplacian of `mesh`'s one-ring neighbourhoods.
    pub fn new(mesh: &TriMesh, device: &Device) -> UniformLaplacian {
        Self::from_neighbours(&mesh.neighbours(), device)
    }

    /// The Laplacian from each vertex's neighbour list.
    pub fn from_neighbours(neighbours: &[Vec<u32>], device: &Device) -> UniformLaplacian {
        let v = neighbours.len();
        let k = neighbours.iter().map(|n| n.len()).max().unwrap_or(0).max(1);
        let mut index = vec![0i64; v * k];
        let mut weight = vec![0.0f32; v * k];
        for (i, n) in neighbours.iter().enumerate() {
            for (j, &nb) in n.iter().enumerate() {
                index[i * k + j] = nb as i64;
                weight[i * k + j] = 1.0 / n.len() as f32;
            }
        }
        let connected: Vec<f32> = neighbours.iter().map(|n| if n.is_empty() { 0.0 } else { 1.0 }).collect();
        let (mut ti, mut tw) = (Vec::with_capacity(v * (k + 1)), Vec::with_capacity(v * (k + 1)));
        for i in 0..v {
            ti.extend(index[i * k..(i + 1) * k].iter().map(|&j| j as u32));
            tw.extend_from_slice(&weight[i * k..(i + 1) * k]);
            ti.push(i as u32);
            tw.push(-connected[i]);
        }
        UniformLaplacian {
            table: Arc::new(GatherTable::new(v, k + 1, v, ti, tw)),
            index: Tensor::from_data(TensorData::new(index, [v * k]), device),
            weight: Tensor::from_data(TensorData::new(weight, [v, k]), device),
            connected: Tensor::from_data(TensorData::new(connected, [v]), device),
            num_vertices: v,
            degree: k,
        }
    }

    /// `[B, V, 3] → [B, V, 3]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        if crate::cpu_conv::available(&x.device()) {
            return weighted_gather(x, &self.table);
        }
        self.forward_composed(x)
    }

    /// [`forward`](Self::forward) composed of Burn ops (other backends; the reference of the
    /// fused gather's tests).
    pub fn forward_composed(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, v, c] = x.dims();
        let k = self.degree;
        let nb = x.clone().select(1, self.index.clone()).reshape([b, v, k, c]);
        let mean = (nb * self.weight.clone().reshape([1, v, k, 1])).sum_dim(2).reshape([b, v, c]);
        mean - x * self.connected.clone().reshape([1, v, 1])
    }
}

//! One layer's decoded geometry map → vertices: [`UvToVertices`] (differentiable `from_uv`), plus
//! the layer's mean shape (a constant `[V, 3]`, mm, unposed: the network predicts the geometry
//! with the mean subtracted, seed §2.2.1 "Geometry"), then [`Lbs`] to the frame's pose. Also
//! holds the layer's [`UniformLaplacian`] for the loss. All constants, rebuilt from the geometry
//! crate's data; nothing here is trained or saved.

use crate::from_uv::UvToVertices;
use crate::laplacian::UniformLaplacian;
use crate::lbs::Lbs;
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use geometry::Vec3;
use geometry::mesh::TriMesh;
use geometry::rig::SkinWeights;
use geometry::uv::UvMapping;

/// One layer's constants from geometry map to vertices: UV → vertices, mean shape, LBS, Laplacian.
#[derive(Module, Debug)]
pub struct LayerGeometry {
    /// UV map → per-vertex offsets.
    pub from_uv: UvToVertices,
    /// `[V, 3]` mean unposed vertices, mm.
    pub mean: Tensor<2>,
    /// Skinning of the unposed vertices.
    pub lbs: Lbs,
    /// The layer's uniform Laplacian (for the loss).
    pub laplacian: UniformLaplacian,
}

impl LayerGeometry {
    /// `mesh`: the layer's topology (its faces give the Laplacian); `mapping`: its UV mapping at
    /// the decoder's UV size; `mean`: mean unposed vertices (mm); `weights`: the layer's skinning
    /// weights over `num_joints` joints.
    pub fn new(
        mesh: &TriMesh,
        mapping: &UvMapping,
        mean: &[Vec3],
        weights: &SkinWeights,
        num_joints: usize,
        device: &Device,
    ) -> LayerGeometry {
        let v = mesh.num_vertices();
        assert!(
            mapping.num_vertices == v && mean.len() == v && weights.num_vertices() == v,
            "LayerGeometry: mesh {v}, mapping {}, mean {}, weights {} vertices",
            mapping.num_vertices,
            mean.len(),
            weights.num_vertices()
        );
        let flat: Vec<f32> = mean.iter().flat_map(|p| p.to_array()).collect();
        LayerGeometry {
            from_uv: UvToVertices::new(mapping, device),
            mean: Tensor::from_data(TensorData::new(flat, [v, 3]), device),
            lbs: Lbs::new(weights, num_joints, device),
            laplacian: UniformLaplacian::new(mesh, device),
        }
    }

    /// Geometry map `[B, 3, S, S]` (mean subtracted, mm) → unposed vertices `[B, V, 3]`.
    pub fn unposed(&self, geometry: Tensor<4>) -> Tensor<3> {
        self.from_uv.forward(geometry) + self.mean.clone().unsqueeze_dim(0)
    }

    /// Geometry map → posed vertices `[B, V, 3]` with skinning transforms `[B, J, 3, 4]`.
    pub fn posed(&self, geometry: Tensor<4>, transforms: Tensor<4>) -> Tensor<3> {
        self.lbs.forward(self.unposed(geometry), transforms)
    }
}

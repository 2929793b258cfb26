//! Differentiable linear blend skinning (seed Fig. 4: decoded geometry is unposed; "LBS and
//! inverse LBS are omitted in the figure"): `v' = Σ_j w_j (R_j v + t_j)` with per-sample joint
//! skinning transforms `[B, J, 3, 4]` (rows of `[R | t]`, as
//! [`geometry::lbs::skinning_transforms`] gives them: `v ↦ R_j (v − p_j) + x_j`, so
//! `t_j = x_j − R_j p_j`) and the skinning weights as a constant dense `[V, J]` matrix. The
//! per-vertex blended transform is one matmul `W · T`.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use geometry::rig::SkinWeights;
use glam::Affine3A;

/// Linear blend skinning with constant skinning weights.
#[derive(Module, Debug)]
pub struct Lbs {
    /// Dense `[V, J]` weights.
    pub weights: Tensor<2>,
}

impl Lbs {
    /// Skinning of `weights` over `num_joints` joints.
    pub fn new(weights: &SkinWeights, num_joints: usize, device: &Device) -> Lbs {
        let v = weights.num_vertices();
        Lbs { weights: Tensor::from_data(TensorData::new(weights.dense(num_joints), [v, num_joints]), device) }
    }

    /// `rest: [B, V, 3]` (mm), `transforms: [B, J, 3, 4]` → posed `[B, V, 3]`.
    pub fn forward(&self, rest: Tensor<3>, transforms: Tensor<4>) -> Tensor<3> {
        let [b, v, _] = rest.dims();
        let j = transforms.dims()[1];
        let blended =
            self.weights.clone().unsqueeze_dim::<3>(0).expand([b, v, j]).matmul(transforms.reshape([b, j, 12]));
        let m = blended.reshape([b, v, 3, 4]);
        let r = m.clone().narrow(3, 0, 3);
        let t = m.narrow(3, 3, 1).reshape([b, v, 3]);
        (r * rest.unsqueeze_dim::<4>(2)).sum_dim(3).reshape([b, v, 3]) + t
    }
}

/// Skinning transforms of a batch of frames as a `[B, J, 3, 4]` tensor.
pub fn transforms_tensor(frames: &[Vec<Affine3A>], device: &Device) -> Tensor<4> {
    let b = frames.len();
    let j = frames.first().map_or(0, |f| f.len());
    let mut data = Vec::with_capacity(b * j * 12);
    for f in frames {
        assert_eq!(f.len(), j, "transforms_tensor: frames with different joint counts");
        for a in f {
            let m = a.matrix3;
            let t = a.translation;
            // Row r: [m[0][r], m[1][r], m[2][r], t[r]] (glam matrices are column-major).
            for r in 0..3 {
                data.extend_from_slice(&[m.x_axis[r], m.y_axis[r], m.z_axis[r], t[r]]);
            }
        }
    }
    Tensor::from_data(TensorData::new(data, [b, j, 3, 4]), device)
}

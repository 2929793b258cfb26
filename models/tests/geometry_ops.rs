//! The differentiable geometry operators against the geometry crate's CPU versions on the real
//! MakeHuman body (13,380 vertices): `from_uv`, linear blend skinning, the uniform Laplacian.

mod common;

use burn::tensor::{Device, Tensor, TensorData};
use common::{body, body_mapping, clothing, clothing_mapping, values};
use geometry::Vec3;
use geometry::lbs::{lbs, skinning_transforms};
use geometry::rig::SkinWeights;
use geometry::skeleton::{Pose, forward_kinematics};
use geometry::uv::{from_uv, to_uv_vec3};
use models::from_uv::UvToVertices;
use models::laplacian::UniformLaplacian;
use models::layer_geometry::LayerGeometry;
use models::lbs::{Lbs, transforms_tensor};
use models::rng::Rng;

fn vec3s(t: Tensor<3>) -> Vec<Vec3> {
    values(t).chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
}

fn max_dist(a: &[Vec3], b: &[Vec3]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (*x - *y).abs().max_element()).fold(0.0, f32::max)
}

/// A UV map `[1, 3, S, S]` from geometry's texel-major `UvMap`.
fn map_tensor(map: &geometry::uv::UvMap, device: &Device) -> Tensor<4> {
    let (s, c) = (map.width, map.channels);
    let mut chw = vec![0.0f32; c * s * s];
    for t in 0..s * s {
        for k in 0..c {
            chw[k * s * s + t] = map.data[t * c + k];
        }
    }
    Tensor::from_data(TensorData::new(chw, [1, c, s, s]), device)
}

fn pose(num_joints: usize, seed: u64) -> Pose {
    let mut rng = Rng::new(seed);
    Pose {
        translation: Vec3::new(12.0, -30.0, 45.0),
        rotations: (0..num_joints)
            .map(|_| Vec3::new(rng.normal() as f32, rng.normal() as f32, rng.normal() as f32) * 0.4)
            .collect(),
    }
}

#[test]
fn from_uv_matches_geometry_on_the_real_body() {
    let device = Device::flex();
    let b = body();
    for size in [64, 256] {
        let mapping = body_mapping(size);
        let map = to_uv_vec3(&mapping, &b.mesh.positions);
        let cpu = from_uv(&mapping, &map);
        let cpu: Vec<Vec3> = cpu.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect();
        let op = UvToVertices::new(&mapping, &device);
        let burn = vec3s(op.forward(map_tensor(&map, &device)));
        let d = max_dist(&cpu, &burn);
        println!(
            "from_uv at {size}²: {} vertices, ≤ {} samples each, max |Burn − CPU| = {d:.2e} mm",
            burn.len(),
            op.samples
        );
        assert!(d <= 1e-3, "{d} mm");
    }
}

#[test]
fn lbs_matches_geometry_on_the_real_body() {
    let device = Device::flex();
    let b = body();
    let frames: Vec<Pose> = (0..2).map(|i| pose(b.rig.len(), 40 + i)).collect();
    let transforms: Vec<_> =
        frames.iter().map(|p| skinning_transforms(&b.rig, &forward_kinematics(&b.rig, p))).collect();
    let lbs_op = Lbs::new(&b.weights, b.rig.len(), &device);
    let rest: Vec<f32> = b.mesh.positions.iter().flat_map(|p| p.to_array()).collect();
    let v = b.mesh.num_vertices();
    let rest_t = Tensor::<2>::from_data(TensorData::new(rest, [v, 3]), &device).unsqueeze_dim::<3>(0).repeat_dim(0, 2);
    let posed = lbs_op.forward(rest_t, transforms_tensor(&transforms, &device));
    let posed = vec3s(posed);
    let mut worst = 0.0f32;
    let mut moved = 0.0f32;
    for (i, t) in transforms.iter().enumerate() {
        let cpu = lbs(&b.mesh.positions, &b.weights, t);
        worst = worst.max(max_dist(&cpu, &posed[i * v..(i + 1) * v]));
        moved = moved.max(max_dist(&cpu, &b.mesh.positions));
    }
    println!("LBS of 2 random poses (vertices move up to {moved:.0} mm): max |Burn − CPU| = {worst:.2e} mm");
    assert!(moved > 100.0, "the test poses must move the body");
    assert!(worst <= 5e-3, "{worst} mm");
}

/// Decoded geometry → vertices end to end on the clothing stand-in: mean-subtracted map →
/// `from_uv` + mean → LBS, against the CPU chain.
#[test]
fn layer_geometry_matches_the_cpu_chain_on_a_sub_mesh() {
    let device = Device::flex();
    let b = body();
    let models::synthetic::StandInClothing { sub, weights, .. } = clothing();
    let mapping = clothing_mapping(128);
    // Offsets: a smooth field over the rest shape (mm).
    let offsets: Vec<Vec3> = sub
        .mesh
        .positions
        .iter()
        .map(|p| Vec3::new((p.y * 0.01).sin() * 8.0, (p.x * 0.02).cos() * 5.0, p.z * 0.01))
        .collect();
    let mean: Vec<Vec3> = sub.mesh.positions.iter().map(|p| *p * 0.98).collect();
    let map = to_uv_vec3(&mapping, &offsets);
    let p = pose(b.rig.len(), 7);
    let t = skinning_transforms(&b.rig, &forward_kinematics(&b.rig, &p));
    let cpu_rest: Vec<Vec3> =
        from_uv(&mapping, &map).chunks(3).zip(&mean).map(|(c, m)| Vec3::new(c[0], c[1], c[2]) + *m).collect();
    let cpu = lbs(&cpu_rest, weights, &t);
    let geo = LayerGeometry::new(&sub.mesh, &mapping, &mean, weights, b.rig.len(), &device);
    let burn = vec3s(geo.posed(map_tensor(&map, &device), transforms_tensor(&[t], &device)));
    let d = max_dist(&cpu, &burn);
    println!("clothing stand-in ({} vertices) map → posed vertices: max |Burn − CPU| = {d:.2e} mm", burn.len());
    assert!(d <= 5e-3, "{d} mm");
}

#[test]
fn uniform_laplacian_matches_geometry() {
    let device = Device::flex();
    let b = body();
    let lap = UniformLaplacian::new(&b.mesh, &device);
    let flat: Vec<f64> = b.mesh.positions.iter().flat_map(|p| p.to_array().map(|x| x as f64)).collect();
    let cpu = b.mesh.uniform_laplacian().mul_interleaved(&flat, 3);
    let v = b.mesh.num_vertices();
    let x =
        Tensor::<3>::from_data(TensorData::new(flat.iter().map(|&x| x as f32).collect::<Vec<_>>(), [1, v, 3]), &device);
    let burn = values(lap.forward(x));
    let d = cpu.iter().zip(&burn).map(|(a, b)| (*a as f32 - b).abs()).fold(0.0, f32::max);
    println!("uniform Laplacian of the body: max degree {}, max |Burn − CPU| = {d:.2e} mm", lap.degree);
    assert!(d <= 1e-3, "{d}");
    // An isolated vertex gives 0 (as geometry's operator).
    let lap = UniformLaplacian::from_neighbours(&[vec![1], vec![0], vec![]], &device);
    let x = Tensor::<3>::from_data(
        TensorData::new(vec![0.0f32, 0.0, 0.0, 2.0, 4.0, 6.0, 5.0, 5.0, 5.0], [1, 3, 3]),
        &device,
    );
    assert_eq!(values(lap.forward(x)), vec![2.0, 4.0, 6.0, -2.0, -4.0, -6.0, 0.0, 0.0, 0.0]);
}

#[test]
fn skin_weights_dense_rows_sum_to_one() {
    // The constant LBS matrix is geometry's dense weights: rows sum to 1.
    let b = body();
    let w: &SkinWeights = &b.weights;
    let d = w.dense(b.rig.len());
    let worst = d.chunks(b.rig.len()).map(|r| (r.iter().sum::<f32>() - 1.0).abs()).fold(0.0, f32::max);
    assert!(worst < 1e-5, "{worst}");
}

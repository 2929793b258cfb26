//! The renderer on wgpu (a real GPU, or Mesa's lavapipe on CPU-only machines) agrees with flex:
//! image, coverage and the gradients to vertices and texture of a two-layer scene. Built only with
//! `--features wgpu`: `apt-get install mesa-vulkan-drivers && cargo test -p twolayer-models
//! --features wgpu --test render_wgpu`.
#![cfg(feature = "wgpu")]

use burn::tensor::{Device, DeviceKind, Tensor, TensorData};
use geometry::camera::Camera;
use geometry::uv::UvLayout;
use geometry::{Vec2, Vec3};
use models::render::{LayerScene, RenderMesh, RendererConfig};

const T: usize = 16;

fn quad(centre: Vec3, half: f32, tilt: f32) -> Vec<f32> {
    let ex = Vec3::new(tilt.cos(), 0.0, -tilt.sin());
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .flat_map(|&(a, b)| (centre + ex * (a * half) + Vec3::Y * (b * half)).to_array())
        .collect()
}

/// Image, coverage, vertex and texture gradients of `Σ w · image` on `device`.
fn run(device: &Device) -> Vec<Vec<f32>> {
    let ad = device.clone().autodiff();
    let uv = UvLayout { uvs: vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y], face_uvs: vec![[0, 1, 2], [0, 2, 3]] };
    let mesh = RenderMesh::new(4, &[[0, 1, 2], [0, 2, 3]], &uv);
    let cam = Camera::look_at("c", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, 24, 24, 40.0);
    let tex: Vec<f32> = (0..3 * T * T).map(|i| ((i * 31 % 17) as f32) / 17.0).collect();
    let texture = || Tensor::<4>::from_data(TensorData::new(tex.clone(), [1, 3, T, T]), &ad).require_grad();
    let verts = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [1, 4, 3]), &ad).require_grad();
    let (vb, vc) =
        (verts(quad(Vec3::new(5.0, -3.0, -8.0), 150.0, 0.3)), verts(quad(Vec3::new(-10.0, 4.0, 0.0), 90.0, -0.4)));
    let (tb, tc) = (texture(), texture());
    let r = RendererConfig::new().init().render(
        &[cam],
        &LayerScene { mesh: &mesh, vertices: vb.clone(), texture: tb.clone(), texel_mask: None },
        Some(&LayerScene { mesh: &mesh, vertices: vc.clone(), texture: tc.clone(), texel_mask: None }),
    );
    let w: Vec<f32> = (0..3 * 24 * 24).map(|i| 1.0 + (i % 7) as f32 / 7.0).collect();
    let w = Tensor::<4>::from_data(TensorData::new(w, [1, 3, 24, 24]), &ad);
    let grads = (r.image.clone() * w).sum().backward();
    let host = |t: Tensor<4>| t.into_data().try_into_vec::<f32>().unwrap();
    let host3 = |t: Tensor<3>| t.into_data().try_into_vec::<f32>().unwrap();
    vec![
        host(r.image),
        host(r.coverage),
        host3(vb.grad(&grads).unwrap()),
        host3(vc.grad(&grads).unwrap()),
        host(tb.grad(&grads).unwrap()),
        host(tc.grad(&grads).unwrap()),
    ]
}

#[test]
fn wgpu_renders_like_flex() {
    let flex = run(&Device::flex());
    let wgpu = run(&Device::wgpu(DeviceKind::DefaultDevice));
    for (k, name) in
        ["image", "coverage", "body vertex grad", "clothing vertex grad", "body texel grad", "clothing texel grad"]
            .iter()
            .enumerate()
    {
        let scale = flex[k].iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = flex[k].iter().zip(&wgpu[k]).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        println!("{name}: largest difference {worst:.2e} (of values up to {scale:.3})");
        assert!(worst <= 1e-4 * scale.max(1.0), "{name}: flex and wgpu differ by {worst} (scale {scale})");
    }
}

//! The differentiable two-layer renderer ([`models::render`]) on the real meshes: the MakeHuman
//! body (13,380 vertices) and an upper-body clothing layer (its torso and upper-arm sub-mesh
//! pushed out 15 mm along the normals), random 256² textures, `--batch` cameras (default 4) on a
//! ring 2.6 m from the subject, at 256² and 1024². Cases per size: the host visibility alone
//! (rasterisation and antialiasing pairs), the forward render (visibility + Burn shading +
//! compositing), and forward + backward of a mean-image loss (gradients to both layers'
//! vertices and textures). Prints a Markdown table of ms per image (minimum over `--iters`
//! iterations after one warm-up).
//!
//! `cargo bench -p twolayer-models --bench render [-- --iters N --batch B --device flex|wgpu]`
//! (`wgpu` needs `--features wgpu`).

use burn::tensor::{Device, Tensor, TensorData};
use geometry::Vec3;
use geometry::camera::Camera;
use models::render::visibility::visibility;
use models::render::{LayerScene, RenderMesh, RendererConfig, host_vertices};
use models::rng::Rng;
use std::time::Instant;

mod common;

struct Args {
    iters: usize,
    batch: usize,
    device: String,
}

fn args() -> Args {
    let mut a = Args { iters: 5, batch: 4, device: "flex".into() };
    let v: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < v.len() {
        match v[i].as_str() {
            "--iters" => a.iters = v[i + 1].parse().expect("--iters N"),
            "--batch" => a.batch = v[i + 1].parse().expect("--batch B"),
            "--device" => a.device = v[i + 1].clone(),
            "--bench" => {
                i += 1;
                continue;
            }
            other => panic!("unknown argument {other}"),
        }
        i += 2;
    }
    a
}

fn device(name: &str) -> Device {
    match name {
        "flex" => Device::flex(),
        #[cfg(feature = "wgpu")]
        "wgpu" => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
        other => panic!("device {other} is not built in (flex, or wgpu with --features wgpu)"),
    }
}

/// Minimum wall time (ms) of `f` over `iters` runs after one warm-up.
fn time(iters: usize, mut f: impl FnMut()) -> f64 {
    f();
    (0..iters)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let a = args();
    let device = device(&a.device);
    let assets = common::assets();
    let body = &assets.body;
    let (sub, layout) = (&assets.clothing.sub, &assets.clothing.layout);
    let normals = sub.mesh.vertex_normals();
    let cloth: Vec<Vec3> = sub.mesh.positions.iter().zip(&normals).map(|(&p, &n)| p + n * 15.0).collect();
    let meshes = [
        RenderMesh::new(body.mesh.num_vertices(), &body.mesh.faces, &body.uv),
        RenderMesh::new(cloth.len(), &sub.mesh.faces, layout),
    ];
    let positions = [body.mesh.positions.clone(), cloth];
    let centre = body.mesh.positions.iter().copied().sum::<Vec3>() / body.mesh.num_vertices() as f32;
    let b = a.batch;
    let mut rng = Rng::new(7);
    let textures: Vec<Tensor<4>> = (0..2)
        .map(|_| {
            let v: Vec<f32> = rng.normal_vec(b * 3 * 256 * 256).into_iter().map(|x| 128.0 + 40.0 * x).collect();
            Tensor::from_data(TensorData::new(v, [b, 3, 256, 256]), &device)
        })
        .collect();
    let verts = |li: usize, device: &Device| {
        let p = &positions[li];
        let flat: Vec<f32> = (0..b).flat_map(|_| p.iter().flat_map(|v| v.to_array())).collect();
        Tensor::<3>::from_data(TensorData::new(flat, [b, p.len(), 3]), device)
    };
    let renderer = RendererConfig::new().init();
    println!(
        "Two-layer render, batch {b}, device {} ({} + {} vertices), ms per image (min of {} iterations):\n",
        a.device,
        positions[0].len(),
        positions[1].len(),
        a.iters
    );
    println!("| image | visibility (host) | forward | forward + backward | covered pixels (body + clothing) |");
    println!("|---|---|---|---|---|");
    for size in [256u32, 1024] {
        let cameras: Vec<Camera> = (0..b)
            .map(|k| {
                let t = k as f32 / b as f32 * std::f32::consts::TAU;
                let eye = centre + Vec3::new(2600.0 * t.sin(), 200.0, 2600.0 * t.cos());
                Camera::look_at(format!("c{k}"), eye, centre, Vec3::Y, size, size, 40.0)
            })
            .collect();
        let host: Vec<Vec<Vec<Vec3>>> = (0..2).map(|li| host_vertices(&verts(li, &device))).collect();
        let mut covered = [0usize; 2];
        let vis_ms = time(a.iters, || {
            for li in 0..2 {
                covered[li] = visibility(&meshes[li], &cameras, &host[li], true).face.len();
            }
        });
        let scene = |li: usize, v: Tensor<3>, t: Tensor<4>| LayerScene {
            mesh: &meshes[li],
            vertices: v,
            texture: t,
            texel_mask: None,
        };
        let fwd_ms = time(a.iters, || {
            let r = renderer.render(
                &cameras,
                &scene(0, verts(0, &device), textures[0].clone()),
                Some(&scene(1, verts(1, &device), textures[1].clone())),
            );
            let _: f32 = r.image.mean().into_scalar();
        });
        let ad = device.clone().autodiff();
        let bwd_ms = time(a.iters, || {
            let v = [verts(0, &ad).require_grad(), verts(1, &ad).require_grad()];
            let t = [0, 1].map(|li| Tensor::<4>::from_data(textures[li].to_data(), &ad).require_grad());
            let r = renderer.render(
                &cameras,
                &scene(0, v[0].clone(), t[0].clone()),
                Some(&scene(1, v[1].clone(), t[1].clone())),
            );
            let grads = r.image.mean().backward();
            let g = v[0].grad(&grads).expect("vertex gradient");
            let _: f32 = g.abs().sum().into_scalar();
        });
        let per = |ms: f64| ms / b as f64;
        println!(
            "| {size}² | {:.1} | {:.1} | {:.1} | {:.0} + {:.0} |",
            per(vis_ms),
            per(fwd_ms),
            per(bwd_ms),
            covered[0] as f64 / b as f64,
            covered[1] as f64 / b as f64
        );
    }
}

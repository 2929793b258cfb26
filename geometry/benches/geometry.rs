//! `cargo bench -p twolayer-geometry`: prints a table of the kinematic body model's costs on the
//! real 13,380-vertex MakeHuman body and CMU 01_01.

use geometry::body::BodyModel;
use geometry::bvh::Bvh;
use geometry::lbs::pose_vertices_batch;
use geometry::retarget::{JointMap, Retarget};
use geometry::uv::{UvMapping, rasterize, to_uv_vec3};
use std::path::PathBuf;
use std::time::Instant;

fn asset(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../data/assets")).join(rel)
}

/// Median wall time of `runs` calls, in milliseconds.
fn time_ms<T>(runs: usize, mut f: impl FnMut() -> T) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            std::hint::black_box(f());
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() {
    let body = BodyModel::load(
        &asset("makehuman/base.obj"),
        &asset("makehuman/rigs/rig.cmu_mb.json"),
        &asset("makehuman/rigs/weights.cmu_mb.json"),
    )
    .unwrap();
    let bvh = Bvh::read(&asset("cmu/01_01.bvh")).unwrap();
    let rt = Retarget::new(&body.rig, &bvh, &JointMap::cmu_mb(), &asset("cmu/01_01.bvh")).unwrap();
    let frames: Vec<usize> = (0..1000).collect();
    let threads = rayon::current_num_threads();
    println!("| case | median | per item |");
    println!("|---|---|---|");
    let ms = time_ms(5, || rt.poses(&body.rig, &bvh, &frames));
    println!("| retarget 1,000 BVH frames | {ms:.1} ms | {:.1} µs/frame |", ms);
    let poses = rt.poses(&body.rig, &bvh, &frames);
    let ms = time_ms(5, || pose_vertices_batch(&body.rig, &body.weights, &body.mesh.positions, &poses));
    println!("| LBS 13,380 vertices × 1,000 frames ({threads} threads) | {ms:.1} ms | {:.3} ms/frame |", ms / 1000.0);
    for res in [256usize, 1024] {
        let ms = time_ms(9, || rasterize(&body.uv, res, res));
        println!("| UV rasterise {res}² (26,756 triangles) | {ms:.2} ms | |");
        let ms = time_ms(9, || UvMapping::new(&body.mesh.faces, body.mesh.num_vertices(), &body.uv, res, res).unwrap());
        println!("| UvMapping::new {res}² (raster + vertex samples) | {ms:.2} ms | |");
        let m = UvMapping::new(&body.mesh.faces, body.mesh.num_vertices(), &body.uv, res, res).unwrap();
        let ms = time_ms(9, || to_uv_vec3(&m, &body.mesh.positions));
        println!("| to_uv {res}² (3 channels) | {ms:.2} ms | |");
    }
}

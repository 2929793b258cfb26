//! Mesh segmentation (registration stage 2) against known answers: the max-flow solver against a
//! brute-force minimum cut, the MRF on a noisy two-region sphere, and the multi-view vote on a
//! sphere seen by a ring of cameras with label images rendered from face labels.

#[path = "../../geometry/tests/common/mod.rs"]
mod common;

use geometry::rng::Rng;

use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::raster::{NO_HIT, rasterize};
use glam::Vec3;
use register::segmentation::{LabelView, SegmentationConfig, VoteResult, min_cut, mrf_labels, segment, vote};
use std::time::Instant;

/// The cut value of a partition (true = source side), by the definition of [`min_cut`].
fn cut_value(side: &[bool], src: &[f64], snk: &[f64], edges: &[(u32, u32, f64)]) -> f64 {
    let mut c = 0.0;
    for v in 0..side.len() {
        c += if side[v] { snk[v] } else { src[v] };
    }
    for &(u, v, w) in edges {
        if side[u as usize] && !side[v as usize] {
            c += w;
        }
    }
    c
}

#[test]
fn min_cut_equals_brute_force_on_random_graphs() {
    let mut rng = Rng::new(7);
    let mut worst = 0.0f64;
    let mut nontrivial = 0;
    for g in 0..200 {
        let n = 1 + rng.below(10);
        // A mix of zero, integer and real capacities, sparse and dense graphs.
        let cap = |rng: &mut Rng| match rng.below(4) {
            0 => 0.0,
            1 => rng.below(5) as f64,
            _ => rng.uniform() * 3.0,
        };
        let src: Vec<f64> = (0..n).map(|_| cap(&mut rng)).collect();
        let snk: Vec<f64> = (0..n).map(|_| cap(&mut rng)).collect();
        let m = if n > 1 { rng.below(3 * n + 1) } else { 0 };
        let edges: Vec<(u32, u32, f64)> = (0..m)
            .map(|_| {
                let u = rng.below(n) as u32;
                let mut v = rng.below(n) as u32;
                if v == u {
                    v = (u + 1) % n as u32;
                }
                (u, v, cap(&mut rng))
            })
            .collect();
        let (value, side) = min_cut(n, &src, &snk, &edges);
        let best = (0..1u32 << n)
            .map(|mask| {
                let s: Vec<bool> = (0..n).map(|v| mask >> v & 1 == 1).collect();
                cut_value(&s, &src, &snk, &edges)
            })
            .fold(f64::INFINITY, f64::min);
        let own = cut_value(&side, &src, &snk, &edges);
        assert!((value - best).abs() <= 1e-9, "graph {g}: min_cut {value} vs brute force {best}");
        assert!((own - value).abs() <= 1e-9, "graph {g}: partition cuts {own}, reported {value}");
        worst = worst.max((value - best).abs());
        nontrivial += (side.iter().any(|&s| s) && side.iter().any(|&s| !s)) as usize;
    }
    println!("min_cut vs brute force: 200 graphs (≤ 10 nodes), worst |Δ| = {worst:.2e}, {nontrivial} with both sides");
    assert!(nontrivial > 20);
}

#[test]
fn min_cut_on_a_long_chain_and_a_grid() {
    // A chain s → 0 → 1 → … → n−1 → t: the cut is the weakest link.
    let n = 20_000;
    let mut src = vec![0.0; n];
    let mut snk = vec![0.0; n];
    src[0] = 10.0;
    snk[n - 1] = 10.0;
    let edges: Vec<(u32, u32, f64)> =
        (0..n - 1).map(|i| (i as u32, i as u32 + 1, if i == 12_345 { 0.5 } else { 1.0 + (i % 7) as f64 })).collect();
    let (v, side) = min_cut(n, &src, &snk, &edges);
    assert!((v - 0.5).abs() < 1e-12, "{v}");
    assert!(side[..=12_345].iter().all(|&s| s) && side[12_346..].iter().all(|&s| !s));
    // A 100 × 100 grid, left column tied to the source, right column to the sink, unit edges both
    // ways: the minimum cut is a vertical line of 100 edges.
    let w = 100;
    let id = |x: usize, y: usize| (y * w + x) as u32;
    let mut src = vec![0.0; w * w];
    let mut snk = vec![0.0; w * w];
    let mut edges = Vec::new();
    for y in 0..w {
        src[id(0, y) as usize] = 1e3;
        snk[id(w - 1, y) as usize] = 1e3;
        for x in 0..w {
            if x + 1 < w {
                edges.push((id(x, y), id(x + 1, y), 1.0));
                edges.push((id(x + 1, y), id(x, y), 1.0));
            }
            if y + 1 < w {
                edges.push((id(x, y), id(x, y + 1), 1.0));
                edges.push((id(x, y + 1), id(x, y), 1.0));
            }
        }
    }
    let t = Instant::now();
    let (v, _) = min_cut(w * w, &src, &snk, &edges);
    println!("min_cut on a 100×100 grid: {v} in {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    assert!((v - 100.0).abs() < 1e-9, "{v}");
}

#[test]
fn mrf_recovers_a_noisy_two_region_sphere() {
    let mesh = TriMesh::icosphere(Vec3::ZERO, 100.0, 4);
    let n = mesh.num_vertices();
    let truth: Vec<bool> = mesh.positions.iter().map(|p| p.y > 0.0).collect();
    let mut rng = Rng::new(2021);
    // Undetermined: a contiguous patch straddling the boundary (an "armpit", ~5 %) and ~10 % of
    // the vertices at random; they get 0–2 votes. The others get 3–8 votes, each flipped with
    // probability 0.2.
    let centre = Vec3::new(1.0, 0.0, 0.0);
    let patch: Vec<bool> = mesh.positions.iter().map(|p| p.normalize().dot(centre) > 0.9).collect();
    let mut outer = vec![0u32; n];
    let mut views = vec![0u32; n];
    for v in 0..n {
        let undetermined = patch[v] || rng.uniform() < 0.10;
        let k = if undetermined { rng.below(3) } else { 3 + rng.below(6) } as u32;
        views[v] = k;
        for _ in 0..k {
            let flip = rng.uniform() < 0.2;
            outer[v] += (truth[v] != flip) as u32;
        }
    }
    let cfg = SegmentationConfig::default();
    let votes = VoteResult::from_counts(outer, views, cfg.min_views);
    let undetermined = votes.labels.iter().filter(|l| l.is_none()).count() as f64 / n as f64;
    let raw = votes.accuracy(&truth);
    let t = Instant::now();
    let labels = mrf_labels(&mesh, &votes, &cfg);
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let acc = labels.iter().zip(&truth).filter(|(a, b)| a == b).count() as f64 / n as f64;
    let in_patch: Vec<usize> = (0..n).filter(|&v| patch[v]).collect();
    let patch_acc = in_patch.iter().filter(|&&v| labels[v] == truth[v]).count() as f64 / in_patch.len() as f64;
    println!(
        "MRF on icosphere(4), {n} vertices: {:.1} % undetermined ({} in the patch), vote accuracy {:.2} %, \
         MRF accuracy {:.2} % (patch {:.1} %), {ms:.1} ms",
        undetermined * 100.0,
        in_patch.len(),
        raw * 100.0,
        acc * 100.0,
        patch_acc * 100.0
    );
    assert!(raw < 0.85, "raw vote accuracy {raw}");
    assert!(acc > 0.97, "MRF accuracy {acc}");
    assert!(patch_acc > 0.9, "patch accuracy {patch_acc}");
    // Without smoothness the MRF is the vote (inner where undetermined or tied).
    let plain = mrf_labels(&mesh, &votes, &SegmentationConfig { smoothness: 0.0, ..cfg.clone() });
    for (v, &l) in plain.iter().enumerate() {
        assert_eq!(l, votes.labels[v] == Some(true), "vertex {v}");
    }
    // With a huge smoothness one label wins everywhere.
    let stiff = mrf_labels(&mesh, &votes, &SegmentationConfig { smoothness: 1e4, ..cfg });
    assert!(stiff.iter().all(|&l| l == stiff[0]));
}

/// Face label by centroid height: 1 (upper clothing) above `hi`, 2 (pants) in between, 3 (skin)
/// below `lo`.
fn face_labels(mesh: &TriMesh, lo: f32, hi: f32) -> Vec<u8> {
    mesh.faces
        .iter()
        .map(|f| {
            let y = f.iter().map(|&i| mesh.positions[i as usize].y).sum::<f32>() / 3.0;
            if y > hi {
                1
            } else if y > lo {
                2
            } else {
                3
            }
        })
        .collect()
}

/// Label image of a mesh with per-face labels: the label of the visible face, 0 where empty.
fn render_labels(camera: &Camera, mesh: &TriMesh, labels: &[u8]) -> Vec<u8> {
    let frags = rasterize(camera, &[mesh], false);
    frags.face.iter().map(|&f| if f == NO_HIT { 0 } else { labels[f as usize] }).collect()
}

fn ring(count: usize, radius: f32, height: f32, size: u32) -> Vec<Camera> {
    (0..count)
        .map(|k| {
            let a = k as f32 / count as f32 * std::f32::consts::TAU;
            let eye = Vec3::new(radius * a.cos(), height, radius * a.sin());
            Camera::look_at(format!("cam{k}"), eye, Vec3::ZERO, Vec3::Y, size, size, 45.0)
        })
        .collect()
}

#[test]
fn vote_on_a_sphere_seen_by_eight_cameras() {
    let r = 200.0;
    let mesh = TriMesh::icosphere(Vec3::ZERO, r, 4);
    let n = mesh.num_vertices();
    let flabels = face_labels(&mesh, -50.0, 60.0);
    let cams = ring(8, 800.0, 0.0, 256);
    let images: Vec<Vec<u8>> = cams.iter().map(|c| render_labels(c, &mesh, &flabels)).collect();
    // A ninth camera whose image is all background, and a tenth that looks away: neither votes.
    let blind = Camera::look_at("blind", Vec3::new(0.0, 0.0, 900.0), Vec3::new(0.0, 0.0, 0.0), Vec3::Y, 64, 64, 45.0);
    let away = Camera::look_at("away", Vec3::new(0.0, 900.0, 0.0), Vec3::new(0.0, 2000.0, 0.0), Vec3::Z, 64, 64, 45.0);
    let empty = vec![0u8; 64 * 64];
    let stripes: Vec<u8> = (0..64 * 64).map(|i| (i % 3) as u8 + 1).collect();
    let mut views: Vec<LabelView> = cams.iter().zip(&images).map(|(c, l)| LabelView { camera: c, labels: l }).collect();
    views.push(LabelView { camera: &blind, labels: &empty });
    views.push(LabelView { camera: &away, labels: &stripes });
    let cfg = SegmentationConfig::default();
    let t = Instant::now();
    let votes = vote(&mesh, &views, &cfg);
    let ms = t.elapsed().as_secs_f64() * 1e3;

    // Reference per vertex: the label of its faces where they all agree, and the number of
    // cameras it faces clearly (cosine ≥ min_view_cos + 0.03) or possibly (≥ min_view_cos − 0.03;
    // the mesh's vertex normals are within 1.5° of the radial direction).
    let mut vlabel: Vec<Option<u8>> = vec![None; n];
    let mut mixed = vec![false; n];
    for (f, &l) in mesh.faces.iter().zip(&flabels) {
        for &i in f {
            let i = i as usize;
            match vlabel[i] {
                None => vlabel[i] = Some(l),
                Some(o) if o != l => mixed[i] = true,
                _ => {}
            }
        }
    }
    let (mut checked_some, mut checked_none, mut skipped_mixed, mut skipped_grazing) = (0, 0, 0, 0);
    for v in 0..n {
        let p = mesh.positions[v];
        let nrm = p.normalize();
        let cos: Vec<f32> = cams.iter().map(|c| nrm.dot((c.centre() - p).normalize())).collect();
        let clear = cos.iter().filter(|&&c| c >= cfg.min_view_cos + 0.03).count();
        let possible = cos.iter().filter(|&&c| c >= cfg.min_view_cos - 0.03).count();
        if possible < cfg.min_views {
            assert_eq!(votes.labels[v], None, "vertex {v} at {p} faces {possible} cameras");
            assert!(votes.views[v] < cfg.min_views as u32);
            checked_none += 1;
        } else if clear == possible && !mixed[v] {
            assert_eq!(votes.views[v] as usize, clear, "vertex {v} at {p}");
            let outer = vlabel[v] == Some(1);
            assert_eq!(votes.outer_votes[v], if outer { clear as u32 } else { 0 }, "vertex {v} at {p}");
            assert_eq!(votes.labels[v], Some(outer), "vertex {v} at {p}");
            checked_some += 1;
        } else if mixed[v] {
            skipped_mixed += 1;
        } else {
            skipped_grazing += 1;
        }
    }
    println!(
        "vote on icosphere(4), {n} vertices, 8 + 2 cameras: {checked_some} labelled vertices checked, \
         {checked_none} undetermined checked, skipped {skipped_mixed} on a label boundary and \
         {skipped_grazing} near the grazing limit; {ms:.1} ms"
    );
    assert!(checked_some > n / 3 && checked_none > n / 10, "{checked_some} / {checked_none}");
    assert!(skipped_mixed + skipped_grazing < n / 3);

    // End to end with label noise (12 % of the pixels replaced by a random label): the MRF fills
    // the undetermined poles and cleans the noise.
    let mut rng = Rng::new(99);
    let noisy: Vec<Vec<u8>> = images
        .iter()
        .map(|img| {
            img.iter().map(|&l| if l != 0 && rng.uniform() < 0.12 { 1 + rng.below(3) as u8 } else { l }).collect()
        })
        .collect();
    let views: Vec<LabelView> = cams.iter().zip(&noisy).map(|(c, l)| LabelView { camera: c, labels: l }).collect();
    let (votes, labels) = segment(&mesh, &views, &cfg);
    let truth: Vec<bool> = mesh.positions.iter().map(|p| p.y > 60.0).collect();
    // Vertices within half an edge of the label boundary are ambiguous by construction.
    let clear: Vec<usize> = (0..n).filter(|&v| !mixed[v]).collect();
    let acc =
        |l: &dyn Fn(usize) -> bool| clear.iter().filter(|&&v| l(v) == truth[v]).count() as f64 / clear.len() as f64;
    let raw = acc(&|v| votes.labels[v] == Some(true));
    let raw_det = votes.labels.iter().zip(&truth).filter(|(l, t)| **l == Some(**t)).count() as f64
        / votes.labels.iter().filter(|l| l.is_some()).count() as f64;
    let mrf = acc(&|v| labels[v]);
    println!(
        "segment with 12 % label noise: vote {:.1} % of all vertices ({:.1} % of the determined), MRF {:.1} %",
        raw * 100.0,
        raw_det * 100.0,
        mrf * 100.0
    );
    assert!(mrf > 0.97, "MRF accuracy {mrf}");
    assert!(mrf > raw + 0.1);
}

#[test]
fn config_defaults_fill_missing_fields() {
    let c: SegmentationConfig = serde_json::from_str(r#"{"smoothness": 2.0}"#).unwrap();
    assert_eq!(c, SegmentationConfig { smoothness: 2.0, ..SegmentationConfig::default() });
    assert_eq!((c.min_views, c.outer_label, c.background_label), (3, 1, 0));
}

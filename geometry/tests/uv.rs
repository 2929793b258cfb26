//! UV rasterisation and UV-space maps on the real MakeHuman body and on analytic cases.

use geometry::obj::{NO_UV, ObjMesh};
use geometry::uv::{
    NO_FACE, UvLayout, UvMap, UvMapping, from_uv, from_uv_vec3, rasterize, to_uv, to_uv_vec3, write_png,
};
use geometry::{Vec2, Vec3};
use std::path::Path;
use std::sync::OnceLock;
use std::time::Instant;

const BASE_OBJ: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/assets/makehuman/base.obj");
const BODY_VERTICES: usize = 13380;

struct Body {
    /// Millimetres.
    positions: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    layout: UvLayout,
}

fn body() -> &'static Body {
    static BODY: OnceLock<Body> = OnceLock::new();
    BODY.get_or_init(|| {
        let obj = ObjMesh::read(Path::new(BASE_OBJ)).expect("read base.obj");
        let g = obj.group("body").expect("group body");
        let faces: Vec<[u32; 3]> = g.faces.iter().map(|&f| obj.faces[f]).collect();
        let face_uvs: Vec<[u32; 3]> = g.faces.iter().map(|&f| obj.face_uvs[f]).collect();
        assert!(face_uvs.iter().all(|t| !t.contains(&NO_UV)), "body faces without UVs");
        // The body uses exactly the vertices 0..13380, a contiguous prefix.
        let mut used = vec![false; obj.positions.len()];
        faces.iter().flatten().for_each(|&v| used[v as usize] = true);
        let n_used = used.iter().filter(|&&u| u).count();
        let max = *faces.iter().flatten().max().unwrap() as usize;
        assert_eq!((n_used, max + 1), (BODY_VERTICES, BODY_VERTICES), "body vertices are not 0..{BODY_VERTICES}");
        let positions = obj.positions[..BODY_VERTICES].iter().map(|&p| p * 100.0).collect();
        Body { positions, faces, layout: UvLayout { uvs: obj.uvs.clone(), face_uvs } }
    })
}

/// Corners of a UV triangle in texel coordinates (x right, y down), f64.
fn texel_corners(layout: &UvLayout, f: usize, w: usize, h: usize) -> [[f64; 2]; 3] {
    layout.face_uvs[f].map(|t| {
        let uv = layout.uvs[t as usize];
        [uv.x as f64 * w as f64, (1.0 - uv.y as f64) * h as f64]
    })
}

#[test]
fn body_is_a_contiguous_vertex_prefix_with_uvs_in_the_unit_square() {
    let b = body();
    assert_eq!(b.positions.len(), BODY_VERTICES);
    println!("body: {} triangles, {} vertices", b.faces.len(), b.positions.len());
    for t in b.layout.face_uvs.iter().flatten() {
        let uv = b.layout.uvs[*t as usize];
        assert!((0.0..=1.0).contains(&uv.x) && (0.0..=1.0).contains(&uv.y), "uv {uv} outside [0,1]²");
    }
    // Millimetres: a MakeHuman base body is roughly 1.5–2 m tall.
    let (lo, hi) = b.positions.iter().fold((Vec3::MAX, Vec3::MIN), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let height = hi.y - lo.y;
    assert!((1400.0..2100.0).contains(&height), "body height {height} mm");
}

#[test]
fn body_coverage_matches_brute_force_at_1024() {
    let b = body();
    let (w, h) = (1024usize, 1024usize);
    let t0 = Instant::now();
    let raster = rasterize(&b.layout, w, h);
    let t_raster = t0.elapsed();
    let t0 = Instant::now();
    let mapping = UvMapping::new(&b.faces, BODY_VERTICES, &b.layout, w, h).expect("mapping");
    let t_mapping = t0.elapsed();
    println!(
        "rasterize 1024² of {} triangles: {:.1} ms; UvMapping::new: {:.1} ms",
        b.faces.len(),
        t_raster.as_secs_f64() * 1e3,
        t_mapping.as_secs_f64() * 1e3
    );
    assert_eq!(raster.texel_face, mapping.raster.texel_face);

    // Independent brute force: every texel centre in each triangle's bounding box, f64 point-in-triangle.
    const EPS: f64 = 1e-3; // texels: closer than this to an edge line counts as "on the edge"
    let mut inside = vec![0u32; w * h];
    let mut on_edge = vec![0u32; w * h];
    let mut owner = vec![NO_FACE; w * h];
    let mut area_sum = 0.0f64;
    let mut degenerate = 0;
    for f in 0..b.faces.len() {
        let c = texel_corners(&b.layout, f, w, h);
        let area2 = (c[1][0] - c[0][0]) * (c[2][1] - c[0][1]) - (c[1][1] - c[0][1]) * (c[2][0] - c[0][0]);
        area_sum += area2.abs() / 2.0;
        if area2 == 0.0 {
            degenerate += 1;
            continue;
        }
        let s = area2.signum();
        let xmin = c.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
        let xmax = c.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
        let ymin = c.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        let ymax = c.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
        let x0 = ((xmin - 0.5).floor().max(0.0)) as usize;
        let x1 = ((xmax - 0.5).ceil().min(w as f64 - 1.0)) as usize;
        let y0 = ((ymin - 0.5).floor().max(0.0)) as usize;
        let y1 = ((ymax - 0.5).ceil().min(h as f64 - 1.0)) as usize;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let p = [x as f64 + 0.5, y as f64 + 0.5];
                let mut all_in = true;
                let mut any_out = false;
                for i in 0..3 {
                    let (a, e) = (c[(i + 1) % 3], c[(i + 2) % 3]);
                    let (dx, dy) = (e[0] - a[0], e[1] - a[1]);
                    let dist = s * (dx * (p[1] - a[1]) - dy * (p[0] - a[0])) / (dx * dx + dy * dy).sqrt();
                    if dist <= EPS {
                        all_in = false;
                    }
                    if dist < -EPS {
                        any_out = true;
                    }
                }
                let i = y * w + x;
                if all_in {
                    inside[i] += 1;
                    owner[i] = f as u32;
                } else if !any_out {
                    on_edge[i] += 1;
                }
            }
        }
    }

    let covered = mapping.coverage();
    let n_covered = covered.iter().filter(|&&c| c).count();
    let n_inside = inside.iter().filter(|&&n| n >= 1).count();
    let n_overlap = inside.iter().filter(|&&n| n >= 2).count();
    let max_count = *inside.iter().max().unwrap();
    let edge_only: Vec<usize> = (0..w * h).filter(|&i| inside[i] == 0 && on_edge[i] > 0).collect();
    let edge_only_covered = edge_only.iter().filter(|&&i| covered[i]).count();
    let missed = (0..w * h).filter(|&i| inside[i] >= 1 && !covered[i]).count();
    let extra = (0..w * h).filter(|&i| inside[i] == 0 && on_edge[i] == 0 && covered[i]).count();
    let wrong_owner = (0..w * h).filter(|&i| inside[i] == 1 && mapping.raster.texel_face[i] != owner[i]).count();
    let expected_area = area_sum;
    println!(
        "coverage 1024²: covered {n_covered}, strictly inside ≥1: {n_inside}, overlapping (≥2): {n_overlap} (max count {max_count}), \
         centres only on edges: {} of which covered {edge_only_covered}; missed {missed}, extra {extra}, wrong owner {wrong_owner}; \
         degenerate triangles {degenerate}; UV area × 1024² = {expected_area:.1} (covered/area − 1 = {:+.4} %)",
        edge_only.len(),
        (n_covered as f64 / expected_area - 1.0) * 100.0
    );
    assert_eq!(missed, 0, "texels strictly inside a triangle but not covered");
    assert_eq!(extra, 0, "covered texels outside every triangle");
    assert_eq!(n_overlap, 0, "the body UV layout overlaps at {n_overlap} texel centres");
    assert_eq!(max_count, 1);
    assert_eq!(wrong_owner, 0, "texel owned by a different triangle than brute force finds");
    // Only centres (near-)exactly on edges are left to the fill rule, and they are few.
    assert!(edge_only.len() < n_covered / 100, "{} centres on edges", edge_only.len());
    assert!(
        (n_covered as f64 - expected_area).abs() <= 0.015 * expected_area,
        "covered {n_covered} vs UV area {expected_area:.0} texels"
    );

    // Barycentrics reproduce the texel centre from the triangle's UV corners.
    let mut max_dev = 0.0f64;
    for (i, &f) in mapping.raster.texel_face.iter().enumerate() {
        if f == NO_FACE {
            continue;
        }
        let bary = mapping.raster.texel_bary[i];
        assert!(bary.iter().all(|&l| (-1e-6..=1.0 + 1e-6).contains(&l)), "barycentrics {bary:?}");
        assert!((bary.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        let c = texel_corners(&b.layout, f as usize, w, h);
        let p = [0, 1].map(|k| (0..3).map(|j| bary[j] as f64 * c[j][k]).sum::<f64>());
        let (x, y) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        max_dev = max_dev.max((p[0] - x).abs()).max((p[1] - y).abs());
    }
    println!("barycentric reconstruction of texel centres: max deviation {max_dev:.2e} texel");
    assert!(max_dev < 1e-3, "{max_dev}");

    // Every vertex of the body has samples whose weights sum to 1.
    for v in 0..BODY_VERTICES {
        let r = mapping.sample_offsets[v]..mapping.sample_offsets[v + 1];
        assert!(!r.is_empty(), "vertex {v} has no samples");
        let s: f32 = mapping.sample_weight[r.clone()].iter().sum();
        assert!((s - 1.0).abs() < 1e-5, "vertex {v}: weights sum to {s}");
        assert!(mapping.sample_index[r].iter().all(|&t| covered[t as usize]));
    }
}

fn round_trip(res: usize) -> (f64, f64) {
    let b = body();
    let mapping = UvMapping::new(&b.faces, BODY_VERTICES, &b.layout, res, res).expect("mapping");
    let map = to_uv_vec3(&mapping, &b.positions);
    let back = from_uv_vec3(&mapping, &map);
    let errs: Vec<f64> = back.iter().zip(&b.positions).map(|(a, p)| (*a - *p).length() as f64).collect();
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let (worst, max) = errs.iter().enumerate().fold((0, 0.0), |m, (i, &e)| if e > m.1 { (i, e) } else { m });
    let mut sorted = errs.clone();
    sorted.sort_by(f64::total_cmp);
    // Vertices on a UV chart boundary (an edge of the UV layout used by one triangle) vs the rest.
    let mut edges = std::collections::HashMap::new();
    for (p, t) in b.faces.iter().zip(&b.layout.face_uvs) {
        for k in 0..3 {
            let key = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
            edges.entry(key).or_insert((0, [p[k], p[(k + 1) % 3]])).0 += 1;
        }
    }
    let mut boundary = vec![false; BODY_VERTICES];
    for (n, [a, c]) in edges.values() {
        if *n == 1 {
            boundary[*a as usize] = true;
            boundary[*c as usize] = true;
        }
    }
    let stats = |sel: bool| {
        let e: Vec<f64> = errs.iter().zip(&boundary).filter(|(_, b)| **b == sel).map(|(e, _)| *e).collect();
        (e.len(), e.iter().sum::<f64>() / e.len().max(1) as f64, e.iter().cloned().fold(0.0, f64::max))
    };
    let (nb, mb, xb) = stats(true);
    let (ni, mi, xi) = stats(false);
    println!(
        "round trip {res}²: mean {mean:.4} mm, p99 {:.3} mm, max {max:.3} mm (vertex {worst}); \
         {nb} chart-boundary vertices mean {mb:.3} max {xb:.3}; {ni} interior mean {mi:.3} max {xi:.3}",
        sorted[sorted.len() * 99 / 100]
    );
    (mean, max)
}

#[test]
fn body_positions_round_trip_through_uv_space() {
    let (mean256, max256) = round_trip(256);
    let (mean1024, max1024) = round_trip(1024);
    // Bounds: the values measured when this test was written plus a margin.
    // Measured: 256² mean 0.745 mm, max 8.35 mm; 1024² mean 0.150 mm, max 1.48 mm.
    assert!(mean256 < 0.9, "mean at 256²: {mean256} mm");
    assert!(max256 < 10.0, "max at 256²: {max256} mm");
    assert!(mean1024 < 0.2, "mean at 1024²: {mean1024} mm");
    assert!(max1024 < 2.0, "max at 1024²: {max1024} mm");
    assert!(mean1024 < mean256 / 4.0 && max1024 < max256, "1024² is not better than 256²");
}

/// A unit square as two triangles sharing the diagonal, wound differently, with vertex values of
/// f(u, v) = 3u − 2v + 1.
fn unit_square() -> (Vec<[u32; 3]>, UvLayout, Vec<f32>) {
    let uvs = vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)];
    // Triangle 0 counter-clockwise in UV, triangle 1 clockwise.
    let face_uvs = vec![[0, 1, 2], [3, 2, 0]];
    let faces_pos: Vec<[u32; 3]> = vec![[0, 1, 2], [3, 2, 0]];
    let values = uvs.iter().map(|t| 3.0 * t.x - 2.0 * t.y + 1.0).collect();
    (faces_pos, UvLayout { uvs, face_uvs }, values)
}

#[test]
fn unit_square_linear_attribute_exact_in_uv_and_at_interior_vertices() {
    let (faces, layout, values) = unit_square();
    let (w, h) = (64, 64);
    let raster = rasterize(&layout, w, h);
    // Exactly once: every texel covered by one of the two triangles (the diagonal passes through
    // the centres x == y, which must go to exactly one of them).
    assert!(raster.texel_face.iter().all(|&f| f != NO_FACE), "uncovered texels");
    let on_diag: Vec<u32> = (0..w).map(|x| raster.texel_face[(h - 1 - x) * w + x]).collect();
    assert!(on_diag.iter().all(|&f| f == on_diag[0]), "diagonal centres split between triangles: {on_diag:?}");
    let n0 = raster.texel_face.iter().filter(|&&f| f == 0).count();
    let n1 = raster.texel_face.iter().filter(|&&f| f == 1).count();
    println!("unit square 64²: triangle 0 {n0} texels, triangle 1 {n1}, diagonal owned by {}", on_diag[0]);
    assert_eq!(n0 + n1, w * h);
    assert_eq!(n0.min(n1), (w * h - w) / 2);

    let mapping = UvMapping::new(&faces, 4, &layout, w, h).unwrap();
    let map = to_uv(&mapping, &values, 1);
    assert_eq!((map.width, map.height, map.channels), (w, h, 1));
    assert!(map.mask.iter().all(|&m| m));
    for y in 0..h {
        for x in 0..w {
            let (u, v) = ((x as f32 + 0.5) / w as f32, 1.0 - (y as f32 + 0.5) / h as f32);
            let f = 3.0 * u - 2.0 * v + 1.0;
            let got = map.data[y * w + x];
            assert!((got - f).abs() < 1e-5, "texel ({x},{y}): {got} vs {f}");
        }
    }
    // from_uv at the square's corners: they lie half a texel outside the hull of texel centres,
    // so of each corner's four bilinear texels only the corner texel is covered and the vertex
    // reads f at that texel's centre (the specified renormalisation has no linear extrapolation).
    let back = from_uv(&mapping, &map);
    for (v, &b) in back.iter().enumerate() {
        let t = layout.uvs[v];
        let (x, y) = ((t.x * w as f32).clamp(0.5, w as f32 - 0.5), ((1.0 - t.y) * h as f32).clamp(0.5, h as f32 - 0.5));
        let (u_c, v_c) = (x / w as f32, 1.0 - y / h as f32);
        let f_c = 3.0 * u_c - 2.0 * v_c + 1.0;
        println!(
            "unit square corner vertex {v}: from_uv {b:.6}, exact {:.6}, f at nearest texel centre {f_c:.6}",
            values[v]
        );
        assert!((b - f_c).abs() < 1e-5, "vertex {v}: {b} vs {f_c}");
        assert!((b - values[v]).abs() <= 5.0 * 0.5 / w as f32 + 1e-5);
    }

    // Vertices whose four surrounding texels are covered get their exact value: the unit square
    // as an 8×8 grid of quads (128 triangles), vertices at texel corners.
    let n = 8usize;
    let gv = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let grid_uvs: Vec<Vec2> =
        (0..=n).flat_map(|j| (0..=n).map(move |i| Vec2::new(i as f32 / n as f32, j as f32 / n as f32))).collect();
    let mut grid_faces = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (gv(i, j), gv(i + 1, j), gv(i + 1, j + 1), gv(i, j + 1));
            grid_faces.push([a, b, c]);
            grid_faces.push(if (i + j) % 2 == 0 { [a, c, d] } else { [d, c, a] }); // mixed windings
        }
    }
    let grid_layout = UvLayout { uvs: grid_uvs.clone(), face_uvs: grid_faces.clone() };
    let grid_values: Vec<f32> = grid_uvs.iter().map(|t| 3.0 * t.x - 2.0 * t.y + 1.0).collect();
    let gm = UvMapping::new(&grid_faces, grid_uvs.len(), &grid_layout, w, h).unwrap();
    assert!(gm.coverage().iter().all(|&c| c));
    let gmap = to_uv(&gm, &grid_values, 1);
    let mut max_tex = 0.0f32;
    for y in 0..h {
        for x in 0..w {
            let (u, v) = ((x as f32 + 0.5) / w as f32, 1.0 - (y as f32 + 0.5) / h as f32);
            max_tex = max_tex.max((gmap.data[y * w + x] - (3.0 * u - 2.0 * v + 1.0)).abs());
        }
    }
    assert!(max_tex < 1e-5, "grid to_uv error {max_tex}");
    let gback = from_uv(&gm, &gmap);
    let mut max_interior = 0.0f32;
    for j in 1..n {
        for i in 1..n {
            let v = gv(i, j) as usize;
            max_interior = max_interior.max((gback[v] - grid_values[v]).abs());
        }
    }
    println!(
        "8×8 grid at 64²: to_uv max error {max_tex:.2e}, from_uv max error at interior vertices {max_interior:.2e}"
    );
    assert!(max_interior < 1e-4, "{max_interior}");

    // Two channels; a vertex used by no face reads 0.
    let values2: Vec<f32> = values.iter().flat_map(|&f| [f, -2.0 * f]).chain([7.0, 7.0]).collect();
    let mapping5 = UvMapping::new(&faces, 5, &layout, w, h).unwrap();
    assert_eq!(mapping5.sample_offsets[4], mapping5.sample_offsets[5]);
    let back2 = from_uv(&mapping5, &to_uv(&mapping5, &values2, 2));
    for v in 0..4 {
        assert!((back2[2 * v] - back[v]).abs() < 1e-5 && (back2[2 * v + 1] + 2.0 * back[v]).abs() < 1e-5);
    }
    assert_eq!(&back2[8..], &[0.0, 0.0]);
}

#[test]
fn fan_around_a_texel_centre_covers_it_once_and_degenerates_are_skipped() {
    // Four triangles around the centre of texel (2, 1) of an 4×4 map (u = 0.625, v = 0.625),
    // mixed windings, plus a degenerate triangle along a diagonal.
    let c = Vec2::new(0.625, 0.625);
    let uvs = vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0), c];
    let face_uvs = vec![[0, 1, 4], [2, 1, 4], [2, 3, 4], [0, 4, 3], [0, 4, 2]];
    let layout = UvLayout { uvs, face_uvs };
    for res in [4usize, 8, 40] {
        let raster = rasterize(&layout, res, res);
        assert!(raster.texel_face.iter().all(|&f| f != NO_FACE && f != 4), "{res}²: {:?}", raster.texel_face);
    }
    // Overlap goes to the lowest-index triangle.
    let twice = UvLayout { uvs: layout.uvs.clone(), face_uvs: vec![[0, 1, 2], [2, 1, 0]] };
    assert!(rasterize(&twice, 16, 16).texel_face.iter().all(|&f| f == 0 || f == NO_FACE));
}

#[test]
fn mapping_errors_name_the_vertex_without_covered_texels() {
    // A big triangle and a tiny far-away one (no texel centre inside, nothing within 3 texels).
    let uvs = vec![
        Vec2::new(0.0, 0.0),
        Vec2::new(0.5, 0.0),
        Vec2::new(0.0, 0.5),
        Vec2::new(0.9, 0.9),
        Vec2::new(0.9001, 0.9),
        Vec2::new(0.9, 0.9001),
    ];
    let layout = UvLayout { uvs, face_uvs: vec![[0, 1, 2], [3, 4, 5]] };
    let faces = vec![[0, 1, 2], [3, 4, 5]];
    let e = UvMapping::new(&faces, 6, &layout, 64, 64).unwrap_err().to_string();
    assert!(e.contains("vertex 3") && e.contains("no covered texel"), "{e}");
    let e = UvMapping::new(&faces[..1], 6, &layout, 64, 64).unwrap_err().to_string();
    assert!(e.contains("1 faces but 2"), "{e}");
    let bad = UvLayout { uvs: layout.uvs.clone(), face_uvs: vec![[0, 1, NO_UV]] };
    assert!(UvMapping::new(&faces[..1], 6, &bad, 64, 64).is_err());
    assert!(
        UvMapping::new(&[[0, 1, 9]], 6, &UvLayout { uvs: layout.uvs.clone(), face_uvs: vec![[0, 1, 2]] }, 64, 64)
            .is_err()
    );
}

#[test]
fn write_png_decodes_with_black_uncovered_pixels() {
    let b = body();
    let (w, h) = (128usize, 96usize);
    let mapping = UvMapping::new(&b.faces, BODY_VERTICES, &b.layout, w, h).expect("mapping");
    let dir = tempfile::tempdir().unwrap();
    let maps = [
        (to_uv_vec3(&mapping, &b.positions), 3usize, "positions.png"),
        (to_uv(&mapping, &b.positions.iter().map(|p| p.y).collect::<Vec<_>>(), 1), 1, "height.png"),
    ];
    for (map, colors, name) in maps {
        let path = dir.path().join("sub").join(name);
        write_png(&map, &path).unwrap();
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0u8; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width as usize, info.height as usize), (w, h));
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        assert_eq!(info.color_type, if colors == 3 { png::ColorType::Rgb } else { png::ColorType::Grayscale });
        let px = &buf[..info.buffer_size()];
        assert_eq!(px.len(), w * h * colors);
        let mut lit = 0;
        for i in 0..w * h {
            let p = &px[i * colors..(i + 1) * colors];
            if !map.mask[i] {
                assert!(p.iter().all(|&c| c == 0), "uncovered pixel {i} is {p:?}");
            } else if p.iter().any(|&c| c > 0) {
                lit += 1;
            }
        }
        let n_cov = map.mask.iter().filter(|&&m| m).count();
        // Normalised min..max: the full range is used and most covered pixels are not black.
        for k in 0..colors {
            let vals = (0..w * h).filter(|&i| map.mask[i]).map(|i| px[i * colors + k]);
            let (lo, hi) = vals.fold((255u8, 0u8), |(lo, hi), c| (lo.min(c), hi.max(c)));
            assert_eq!((lo, hi), (0, 255), "{name} channel {k}");
        }
        assert!(lit > n_cov * 9 / 10, "{name}: {lit} of {n_cov} covered pixels lit");
        // Row 0 is the top of the image (v = 1): the map's row 0 is the PNG's first row.
        assert_eq!(map.mask.len(), w * h);
    }
    // A 2-channel map writes its first channel as gray; 0 channels is an error.
    let m2 = UvMap { width: 2, height: 1, channels: 2, data: vec![1.0, 5.0, 3.0, 6.0], mask: vec![true, true] };
    let p2 = dir.path().join("two.png");
    write_png(&m2, &p2).unwrap();
    let mut r = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p2).unwrap())).read_info().unwrap();
    let mut buf = vec![0u8; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Grayscale);
    assert_eq!(&buf[..2], &[0, 255]);
    let m0 = UvMap { width: 2, height: 1, channels: 0, data: vec![], mask: vec![true, true] };
    assert!(write_png(&m0, &dir.path().join("zero.png")).is_err());
}

/// At the AO map's 32², the body's map reads only some of its vertices: set every other vertex
/// to NaN and the map is the same, bit for bit; each vertex it lists is read by some texel.
#[test]
fn a_map_reads_only_the_vertices_it_lists() {
    let b = body();
    let mapping = UvMapping::new(&b.faces, b.positions.len(), &b.layout, 32, 32).unwrap();
    let read = mapping.read_vertices();
    assert!(read.windows(2).all(|w| w[0] < w[1]));
    println!("32²: {} of {} vertices read", read.len(), b.positions.len());
    assert!(read.len() < b.positions.len() / 2, "{} of {}", read.len(), b.positions.len());
    let values: Vec<f32> = b.positions.iter().map(|p| p.x + 2.0 * p.y - p.z).collect();
    let mut only = vec![f32::NAN; values.len()];
    for &v in &read {
        only[v as usize] = values[v as usize];
    }
    let (full, partial) = (to_uv(&mapping, &values, 1), to_uv(&mapping, &only, 1));
    assert!(full.data.iter().zip(&partial.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    // Each listed vertex matters: perturbing it changes the map.
    for &v in read.iter().step_by(97) {
        let mut moved = values.clone();
        moved[v as usize] += 1000.0;
        assert_ne!(to_uv(&mapping, &moved, 1).data, full.data, "vertex {v}");
    }
}

#[test]
fn a_filled_layout_maps_its_charts_box_onto_the_margins_and_keeps_the_triangles() {
    // Two triangles on [0.2, 0.6] × [0.5, 0.7] (0.08 of the square) and a uv no face uses.
    let layout = UvLayout {
        uvs: vec![
            Vec2::new(0.2, 0.5),
            Vec2::new(0.6, 0.5),
            Vec2::new(0.6, 0.7),
            Vec2::new(0.2, 0.7),
            Vec2::new(0.9, 0.9),
        ],
        face_uvs: vec![[0, 1, 2], [0, 2, 3]],
    };
    let filled = layout.filled(0.05);
    let expect =
        [(0.05, 0.05), (0.95, 0.05), (0.95, 0.95), (0.05, 0.95), (0.05 + 0.7 / 0.4 * 0.9, 0.05 + 0.4 / 0.2 * 0.9)];
    for (p, (u, v)) in filled.uvs.iter().zip(expect) {
        assert!((p.x - u).abs() < 1e-6 && (p.y - v).abs() < 1e-6, "{p} vs ({u}, {v})");
    }
    assert_eq!(filled.face_uvs, layout.face_uvs);
    // The chart's texels at 64²: 0.08 → 0.81 of the map (the exact counts of the centres inside).
    let covered = |l: &UvLayout| rasterize(l, 64, 64).coverage().iter().filter(|&&c| c).count();
    assert_eq!(covered(&layout), 25 * 13);
    assert_eq!(covered(&filled), 58 * 58);
    // Filling twice is filling once; an axis the faces do not span is left as it is.
    let again = filled.filled(0.05);
    assert!(again.uvs.iter().zip(&filled.uvs).take(4).all(|(a, b)| (*a - *b).length() < 1e-6));
    let flat = UvLayout {
        uvs: vec![Vec2::new(0.1, 0.3), Vec2::new(0.5, 0.3), Vec2::new(0.3, 0.3)],
        face_uvs: vec![[0, 1, 2]],
    };
    let f = flat.filled(0.1);
    assert!(f.uvs.iter().all(|p| p.y == 0.3) && (f.uvs[0].x - 0.1).abs() < 1e-6 && (f.uvs[1].x - 0.9).abs() < 1e-6);
}

//! The differentiable renderer against independent references: a textured, tilted quad against
//! the analytic image (ray–plane intersection, perspective-exact UVs), antialiased coverage
//! against a triangle's analytic area, gradients against central finite differences (vertices at
//! interior and at silhouette pixels, texels), and the two-layer compositing against Eq. 4's
//! reading (module doc of `models::render`).

use burn::tensor::{Device, Tensor, TensorData};
use geometry::camera::Camera;
use geometry::uv::UvLayout;
use geometry::{Vec2, Vec3};
use models::render::{LayerScene, RenderMesh, RendererConfig};

const T: usize = 32;

fn camera(w: u32, h: u32) -> Camera {
    Camera::look_at("c", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, w, h, 40.0)
}

/// A texture `[1, 3, T, T]` holding `f(u, v)` at the texel centres (row 0 at the top: v = 1).
fn texture(f: impl Fn(f32, f32) -> [f32; 3], device: &Device) -> Tensor<4> {
    let mut data = vec![0.0f32; 3 * T * T];
    for y in 0..T {
        for x in 0..T {
            let (u, v) = ((x as f32 + 0.5) / T as f32, 1.0 - (y as f32 + 0.5) / T as f32);
            let c = f(u, v);
            for k in 0..3 {
                data[k * T * T + y * T + x] = c[k];
            }
        }
    }
    Tensor::from_data(TensorData::new(data, [1, 3, T, T]), device)
}

/// A quad of side `2·half` (mm) centred at `centre`, turned by `tilt` radians about the y axis;
/// UV (0, 0) at its lower left, (1, 1) at its upper right. Returns the mesh, its corners and the
/// quad's in-plane axes.
fn quad(centre: Vec3, half: f32, tilt: f32) -> (RenderMesh, Vec<Vec3>, Vec3, Vec3) {
    let ex = Vec3::new(tilt.cos(), 0.0, -tilt.sin());
    let ey = Vec3::Y;
    let p = vec![
        centre - ex * half - ey * half,
        centre + ex * half - ey * half,
        centre + ex * half + ey * half,
        centre - ex * half + ey * half,
    ];
    let faces = [[0, 1, 2], [0, 2, 3]];
    let uv = UvLayout { uvs: vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y], face_uvs: vec![[0, 1, 2], [0, 2, 3]] };
    (RenderMesh::new(4, &faces, &uv), p, ex, ey)
}

fn vertices(p: &[Vec3], device: &Device) -> Tensor<3> {
    let flat: Vec<f32> = p.iter().flat_map(|v| v.to_array()).collect();
    Tensor::from_data(TensorData::new(flat, [1, p.len(), 3]), device)
}

fn host(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

#[test]
fn tilted_textured_quad_matches_the_analytic_image() {
    let device = Device::flex();
    let cam = camera(48, 40);
    let half = 250.0;
    let (mesh, p, ex, ey) = quad(Vec3::new(10.0, -5.0, 0.0), half, 0.9);
    let tex = texture(|u, v| [u, v, 0.5], &device);
    let r = RendererConfig::new().with_antialias(false).init();
    let out = r.render(
        std::slice::from_ref(&cam),
        &LayerScene { mesh: &mesh, vertices: vertices(&p, &device), texture: tex, texel_mask: None },
        None,
    );
    let img = host(out.image);
    let cov = host(out.coverage);
    let (w, h) = (48, 40);
    let (lo, hi) = (0.5 / T as f32, 1.0 - 0.5 / T as f32);
    let (mut checked, mut worst, mut mismatched, mut perspective) = (0, 0.0f32, 0, 0.0f32);
    let n = ex.cross(ey);
    let origin = p[0];
    // Screen-affine (not perspective-correct) interpolation would differ from the truth by this much.
    let s0 = cam.project(p[0]).unwrap().0;
    let s1 = cam.project(p[1]).unwrap().0;
    for y in 0..h {
        for x in 0..w {
            let px = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let dir = cam.pixel_ray(px);
            let c = cam.centre();
            let s = (origin - c).dot(n) / dir.dot(n);
            let hit = c + dir * s;
            let (u, v) = ((hit - origin).dot(ex) / (2.0 * half), (hit - origin).dot(ey) / (2.0 * half));
            let inside = (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v);
            let covered = cov[y * w + x] > 0.5;
            // Centres within 1e-3 of the outline may go either way.
            let near_edge = [u, 1.0 - u, v, 1.0 - v].iter().any(|d| d.abs() < 1e-3);
            if inside != covered && !near_edge {
                mismatched += 1;
            }
            if inside && covered {
                checked += 1;
                let i = y * w + x;
                worst = worst.max((img[i] - u.clamp(lo, hi)).abs());
                worst = worst.max((img[w * h + i] - v.clamp(lo, hi)).abs());
                worst = worst.max((img[2 * w * h + i] - 0.5).abs());
                if (lo..hi).contains(&v) {
                    let affine = (px.x - s0.x) / (s1.x - s0.x);
                    perspective = perspective.max((affine - u).abs());
                }
            }
        }
    }
    println!("{checked} pixels, worst error {worst:.2e}, affine interpolation would be off by {perspective:.3}");
    assert!(checked > 300, "only {checked} pixels covered");
    assert_eq!(mismatched, 0, "coverage differs from the analytic quad at {mismatched} pixels");
    assert!(perspective > 0.02, "the tilt is too small to test perspective correction ({perspective})");
    assert!(worst < 2e-4, "worst colour error {worst}");
}

#[test]
fn masked_texels_do_not_bleed_into_the_valid_ones() {
    // The right half of the texture is outside the UV layout (mask 0) and holds garbage.
    let device = Device::flex();
    let cam = camera(48, 48);
    let half = 300.0;
    let (mesh, p, ex, _) = quad(Vec3::ZERO, half, 0.0);
    let tex = texture(|u, _| if u < 0.5 { [u, 0.0, 0.0] } else { [100.0, 100.0, 100.0] }, &device);
    let m: Vec<f32> = (0..T * T).map(|i| if i % T < T / 2 { 1.0 } else { 0.0 }).collect();
    let mask = Tensor::<4>::from_data(TensorData::new(m, [1, 1, T, T]), &device);
    let r = RendererConfig::new().with_antialias(false).init();
    let scene = LayerScene { mesh: &mesh, vertices: vertices(&p, &device), texture: tex, texel_mask: Some(mask) };
    let img = host(r.render_layer(std::slice::from_ref(&cam), &scene).colour);
    let cov = host(r.render_layer(std::slice::from_ref(&cam), &scene).coverage);
    let (lo, last_valid) = (0.5 / T as f32, (T as f32 / 2.0 - 0.5) / T as f32);
    let (mut left, mut right) = (0, 0);
    for y in 0..48 {
        for x in 0..48 {
            let i = y * 48 + x;
            if cov[i] < 0.5 {
                continue;
            }
            let dir = cam.pixel_ray(Vec2::new(x as f32 + 0.5, y as f32 + 0.5));
            let hit = cam.centre() + dir * (cam.centre().z / -dir.z);
            let u = (hit - p[0]).dot(ex) / (2.0 * half);
            if u < 0.5 {
                // Up to the border the valid texels alone: the ramp, held at the last valid texel.
                assert!((img[i] - u.clamp(lo, last_valid)).abs() < 1e-4, "u {u}: {}", img[i]);
                left += 1;
            } else if u > (T as f32 / 2.0 + 0.5) / T as f32 + 1e-3 {
                // No valid texel among the four: nothing.
                assert!(img[i].abs() < 1e-6, "u {u}: {}", img[i]);
                right += 1;
            }
        }
    }
    assert!(left > 100 && right > 100, "{left} / {right} pixels");
}

/// Twice the signed area of a polygon clipped to the pixel square, by Sutherland–Hodgman.
fn pixel_overlap(tri: &[Vec2; 3], x: f32, y: f32) -> f32 {
    let mut poly: Vec<Vec2> = tri.to_vec();
    let planes = [(Vec2::X, x), (-Vec2::X, -(x + 1.0)), (Vec2::Y, y), (-Vec2::Y, -(y + 1.0))];
    for (n, d) in planes {
        let mut next = Vec::new();
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let (da, db) = (a.dot(n) - d, b.dot(n) - d);
            if da >= 0.0 {
                next.push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                next.push(a + (b - a) * (da / (da - db)));
            }
        }
        poly = next;
        if poly.is_empty() {
            return 0.0;
        }
    }
    let mut area = 0.0;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        area += a.x * b.y - a.y * b.x;
    }
    area.abs() / 2.0
}

#[test]
fn antialiased_coverage_follows_the_exact_pixel_coverage() {
    let device = Device::flex();
    let cam = camera(40, 40);
    // A triangle facing the camera (z = 0 plane): its screen image is an exact similarity.
    let p = vec![Vec3::new(-93.1, -71.7, 0.0), Vec3::new(104.3, -40.2, 0.0), Vec3::new(-20.6, 98.8, 0.0)];
    let uv = UvLayout { uvs: vec![Vec2::ZERO, Vec2::X, Vec2::Y], face_uvs: vec![[0, 1, 2]] };
    let mesh = RenderMesh::new(3, &[[0, 1, 2]], &uv);
    let tex = texture(|_, _| [1.0, 1.0, 1.0], &device);
    let scene = LayerScene { mesh: &mesh, vertices: vertices(&p, &device), texture: tex, texel_mask: None };
    let s: Vec<Vec2> = p.iter().map(|&v| cam.project(v).unwrap().0).collect();
    let tri = [s[0], s[1], s[2]];
    let area = ((s[1] - s[0]).perp_dot(s[2] - s[0]) / 2.0).abs();
    let mut err = [0.0f32; 2];
    let mut total = [0.0f32; 2];
    for (k, aa) in [false, true].into_iter().enumerate() {
        let cov = host(
            RendererConfig::new().with_antialias(aa).init().render_layer(std::slice::from_ref(&cam), &scene).coverage,
        );
        for y in 0..40 {
            for x in 0..40 {
                let exact = pixel_overlap(&tri, x as f32, y as f32);
                err[k] += (cov[y * 40 + x] - exact).abs();
                total[k] += cov[y * 40 + x];
            }
        }
    }
    println!(
        "area {area:.2} px²; hard coverage {:.2} (L1 error {:.2}), antialiased {:.2} (L1 {:.2})",
        total[0], err[0], total[1], err[1]
    );
    assert!((total[1] - area).abs() < 0.01 * area, "antialiased area {} vs {area}", total[1]);
    assert!(err[1] < 0.25 * err[0], "antialiasing should cut the per-pixel coverage error by 4: {err:?}");
}

#[test]
fn supersampled_coverage_is_the_mean_of_its_samples_and_follows_the_exact_coverage() {
    let device = Device::flex();
    let cam = camera(40, 40);
    let p = vec![Vec3::new(-93.1, -71.7, 0.0), Vec3::new(104.3, -40.2, 0.0), Vec3::new(-20.6, 98.8, 0.0)];
    let uv = UvLayout { uvs: vec![Vec2::ZERO, Vec2::X, Vec2::Y], face_uvs: vec![[0, 1, 2]] };
    let mesh = RenderMesh::new(3, &[[0, 1, 2]], &uv);
    let tex = texture(|u, v| [200.0 * u, 200.0 * v, 50.0], &device);
    let scene = LayerScene { mesh: &mesh, vertices: vertices(&p, &device), texture: tex, texel_mask: None };
    let s: Vec<Vec2> = p.iter().map(|&v| cam.project(v).unwrap().0).collect();
    let tri = [s[0], s[1], s[2]];
    let error = |aa: bool, n: usize| -> (f32, Tensor<4>) {
        let r = RendererConfig::new().with_antialias(aa).with_supersample(n).init().render(
            std::slice::from_ref(&cam),
            &scene,
            None,
        );
        let cov = host(r.coverage.clone());
        assert_eq!(r.image.dims(), [1, 3, 40, 40]);
        let e = (0..40 * 40).map(|i| (cov[i] - pixel_overlap(&tri, (i % 40) as f32, (i / 40) as f32)).abs()).sum();
        (e, r.image)
    };
    let (hard, _) = error(false, 1);
    let (hard4, image4) = error(false, 4);
    let (aa, _) = error(true, 1);
    let (aa3, _) = error(true, 3);
    println!("coverage L1 error: hard {hard:.2}, hard ×4² {hard4:.2}, antialiased {aa:.2}, antialiased ×3² {aa3:.2}");
    assert!(hard4 < 0.4 * hard, "16 samples per pixel should cut the hard coverage error: {hard4} vs {hard}");
    assert!(aa3 < aa, "supersampling the antialiased render: {aa3} vs {aa}");
    // Each pixel is the mean of the finer render's 4 × 4 block.
    let fine = RendererConfig::new().with_antialias(false).init().render(&[cam.finer(4)], &scene, None).image;
    let (f, c) = (host(fine), host(image4));
    for (y, x) in [(20, 20), (5, 30), (33, 12)] {
        for k in 0..3 {
            let mean: f32 =
                (0..16).map(|j| f[k * 160 * 160 + (4 * y + j / 4) * 160 + 4 * x + j % 4]).sum::<f32>() / 16.0;
            assert!((c[k * 1600 + y * 40 + x] - mean).abs() < 1e-3, "pixel ({x}, {y}) channel {k}");
        }
    }
}

/// A scene with a silhouette over a second surface: a small tilted quad in front of a larger one,
/// both in one layer, with a smooth texture.
fn scene(device: &Device) -> (RenderMesh, Vec<Vec3>, Tensor<4>) {
    let (_, a, _, _) = quad(Vec3::new(7.0, 3.0, 60.0), 200.0, 0.5);
    let (_, b, _, _) = quad(Vec3::new(-4.0, -2.0, -40.0), 300.0, -0.3);
    let p: Vec<Vec3> = a.into_iter().chain(b).collect();
    let faces = [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
    let uvs = vec![
        Vec2::new(0.1, 0.1),
        Vec2::new(0.45, 0.1),
        Vec2::new(0.45, 0.45),
        Vec2::new(0.1, 0.45),
        Vec2::new(0.5, 0.5),
        Vec2::new(0.95, 0.5),
        Vec2::new(0.95, 0.95),
        Vec2::new(0.5, 0.95),
    ];
    let uv = UvLayout { uvs, face_uvs: faces.to_vec() };
    let tex =
        texture(|u, v| [0.5 + 0.4 * (9.0 * u).sin(), 0.5 + 0.4 * (7.0 * v + 2.0 * u).cos(), 0.3 + 0.5 * u * v], device);
    (RenderMesh::new(8, &faces, &uv), p, tex)
}

/// `Σ weight · image` of the scene with the given vertices and texture.
fn loss(verts: Tensor<3>, tex: Tensor<4>, mesh: &RenderMesh, weight: &Tensor<4>, coverage: bool) -> Tensor<1> {
    let r = RendererConfig::new().init();
    let out = r.render_layer(&[camera(32, 32)], &LayerScene { mesh, vertices: verts, texture: tex, texel_mask: None });
    let x = if coverage { out.coverage } else { out.colour };
    (x * weight.clone()).sum()
}

fn hard_coverage(p: &[Vec3], mesh: &RenderMesh) -> Vec<u32> {
    let tri = geometry::mesh::TriMesh::new(p.to_vec(), mesh.faces.clone());
    geometry::raster::rasterize(&camera(32, 32), &[&tri], false).face
}

/// Pixels whose 4-neighbourhood shows one triangle (interior), or two different ones (silhouette).
fn pixel_classes(p: &[Vec3], mesh: &RenderMesh) -> (Vec<f32>, Vec<f32>) {
    let f = hard_coverage(p, mesh);
    let (mut interior, mut silhouette) = (vec![0.0; 32 * 32], vec![0.0; 32 * 32]);
    for y in 1..31 {
        for x in 1..31 {
            let i = y * 32 + x;
            let around = [f[i - 1], f[i + 1], f[i - 32], f[i + 32]];
            let surface = |a: u32| if a == u32::MAX { 9 } else { a / 2 };
            if f[i] != u32::MAX && around.iter().all(|&a| a == f[i]) {
                interior[i] = 1.0;
            } else if around.iter().any(|&a| surface(a) != surface(f[i])) {
                silhouette[i] = 1.0;
            }
        }
    }
    (interior, silhouette)
}

fn check_vertex_gradients(which: &str, coverage: bool, pick: impl Fn(&[f32], &[f32]) -> Vec<f32>) {
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let (mesh, p, tex) = scene(&device);
    let (interior, silhouette) = pixel_classes(&p, &mesh);
    let mask = pick(&interior, &silhouette);
    assert!(mask.iter().sum::<f32>() > 20.0, "{which}: too few pixels");
    // Per-pixel weights vary so that the loss is not a symmetric sum.
    let channels = if coverage { 1 } else { 3 };
    let wdata: Vec<f32> =
        (0..channels * 32 * 32).map(|i| mask[i % 1024] * (1.0 + 0.5 * ((i * 37 % 11) as f32 / 11.0))).collect();
    let weight = Tensor::<4>::from_data(TensorData::new(wdata.clone(), [1, channels, 32, 32]), &ad);
    let v = vertices(&p, &ad).require_grad();
    let l = loss(v.clone(), tex.clone(), &mesh, &weight, coverage);
    let grads = l.backward();
    let g: Vec<f32> = v.grad(&grads).unwrap().into_data().try_into_vec::<f32>().unwrap();
    let weight = Tensor::<4>::from_data(TensorData::new(wdata, [1, channels, 32, 32]), &device);
    let h = 0.05f32;
    let (mut compared, mut worst, mut largest) = (0, 0.0f32, 0.0f32);
    for vi in 0..8 {
        for k in 0..2 {
            let shifted = |d: f32| {
                let mut q = p.clone();
                q[vi][k] += d;
                q
            };
            let (plus, minus) = (shifted(h), shifted(-h));
            if hard_coverage(&plus, &mesh) != hard_coverage(&minus, &mesh) {
                continue; // a pixel centre crossed an edge: the finite difference is not a derivative
            }
            let f = |q: &[Vec3]| loss(vertices(q, &device), tex.clone(), &mesh, &weight, coverage).into_scalar::<f32>();
            let fd = (f(&plus) - f(&minus)) / (2.0 * h);
            let ad = g[vi * 3 + k];
            compared += 1;
            largest = largest.max(fd.abs());
            worst = worst.max((fd - ad).abs());
            println!("{which}: vertex {vi} axis {k}: autodiff {ad:.5}, finite difference {fd:.5}");
        }
    }
    assert!(compared >= 10, "{which}: only {compared} coordinates compared");
    assert!(largest > 1e-3, "{which}: no gradient at all ({largest})");
    // Float noise of the finite difference is ~1e-3 of the largest derivative here.
    assert!(worst < 0.02 * largest, "{which}: largest error {worst} for derivatives up to {largest}");
}

#[test]
fn vertex_gradients_at_interior_pixels_match_finite_differences() {
    check_vertex_gradients("interior colour", false, |interior, _| interior.to_vec());
}

#[test]
fn vertex_gradients_at_silhouette_pixels_match_finite_differences() {
    // The hard mask has no gradient: this one exists only through the antialiasing.
    check_vertex_gradients("silhouette coverage", true, |_, silhouette| silhouette.to_vec());
    check_vertex_gradients("silhouette colour", false, |_, silhouette| silhouette.to_vec());
}

#[test]
fn texel_gradients_match_finite_differences() {
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let (mesh, p, tex) = scene(&device);
    let wdata: Vec<f32> = (0..3 * 32 * 32).map(|i| ((i * 13 % 7) as f32 - 3.0) / 3.0).collect();
    let weight = Tensor::<4>::from_data(TensorData::new(wdata.clone(), [1, 3, 32, 32]), &ad);
    let t = Tensor::<4>::from_data(tex.to_data(), &ad).require_grad();
    let l = loss(vertices(&p, &ad), t.clone(), &mesh, &weight, false);
    let g: Vec<f32> = t.grad(&l.backward()).unwrap().into_data().try_into_vec::<f32>().unwrap();
    let weight = Tensor::<4>::from_data(TensorData::new(wdata, [1, 3, 32, 32]), &device);
    let base: Vec<f32> = host(tex.clone());
    let mut nonzero = 0;
    for &i in &[20 * T + 8, T * T + 24 * T + 10, 2 * T * T + 5 * T + 20, 10 * T + 25, T * T, 2 * T * T + 26 * T + 12] {
        let f = |d: f32| {
            let mut b = base.clone();
            b[i] += d;
            let t = Tensor::<4>::from_data(TensorData::new(b, [1, 3, T, T]), &device);
            loss(vertices(&p, &device), t, &mesh, &weight, false).into_scalar::<f32>()
        };
        let fd = (f(0.05) - f(-0.05)) / 0.1;
        println!("texel {i}: autodiff {:.5}, finite difference {fd:.5}", g[i]);
        assert!((fd - g[i]).abs() < 1e-3 + 0.01 * fd.abs(), "texel {i}: autodiff {} vs {fd}", g[i]);
        nonzero += (fd.abs() > 1e-2) as usize;
    }
    assert!(nonzero >= 3, "only {nonzero} texels are seen");
}

/// Two screen-facing quads in separate layers, constant colours: body blue at depth `body_z`
/// (world z; the camera looks down −z from z = 1000), clothing red at z = 0.
fn two_layers(body_z: f32, falloff: f64) -> Vec<f32> {
    let device = Device::flex();
    let (cm, cp, _, _) = quad(Vec3::ZERO, 100.0, 0.0);
    let (bm, bp, _, _) = quad(Vec3::new(0.0, 0.0, body_z), 200.0, 0.0);
    let r = RendererConfig::new().with_depth_falloff_mm(falloff).init();
    let cl = LayerScene {
        mesh: &cm,
        vertices: vertices(&cp, &device),
        texture: texture(|_, _| [1.0, 0.0, 0.0], &device),
        texel_mask: None,
    };
    let bd = LayerScene {
        mesh: &bm,
        vertices: vertices(&bp, &device),
        texture: texture(|_, _| [0.0, 0.0, 1.0], &device),
        texel_mask: None,
    };
    host(r.render(&[camera(32, 32)], &bd, Some(&cl)).image)
}

#[test]
fn clothing_far_in_front_hides_the_body() {
    let img = two_layers(-100.0, 10.0);
    let c = 16 * 32 + 16;
    assert!((img[c] - 1.0).abs() < 1e-4 && img[2 * 1024 + c] < 1e-4, "centre {} {}", img[c], img[2 * 1024 + c]);
    // Outside the clothing's outline the body shows, fully.
    let e = 16 * 32 + 22;
    assert!(img[e] < 1e-6 && (img[2 * 1024 + e] - 1.0).abs() < 1e-6);
}

#[test]
fn a_body_pushed_through_the_clothing_shows_through_smoothly() {
    let c = 16 * 32 + 16;
    let mut last = 1.0;
    for dz in [-40.0f32, -20.0, -10.0, -5.0, 0.0, 5.0, 10.0, 20.0, 40.0] {
        let img = two_layers(dz, 10.0);
        // Depths are camera z: the body's is larger by −dz.
        let expected = 1.0 / (1.0 + (dz / 10.0).exp());
        let red = img[c];
        assert!((red - expected).abs() < 1e-4, "body at {dz} mm: clothing share {red}, expected {expected}");
        assert!((red + img[2 * 1024 + c] - 1.0).abs() < 1e-5, "shares do not sum to one");
        assert!(red <= last + 1e-6, "not monotone at {dz}");
        last = red;
    }
    // The falloff is a config value: a sharper one approaches a z-buffer.
    assert!(two_layers(-5.0, 1.0)[c] > 0.99);
}

/// A textured sphere (spherical UVs, the wrap seam split per face) for the inverse-rendering test.
fn textured_sphere(radius: f32) -> (geometry::mesh::TriMesh, RenderMesh) {
    let sphere = geometry::mesh::TriMesh::icosphere(Vec3::ZERO, radius, 3);
    let angle = |p: Vec3| {
        let d = p.normalize();
        Vec2::new(0.5 + d.z.atan2(d.x) / std::f32::consts::TAU, 0.5 + d.y.asin() / std::f32::consts::PI)
    };
    let mut uvs = Vec::new();
    let mut face_uvs = Vec::new();
    for f in &sphere.faces {
        let mut c = f.map(|v| angle(sphere.positions[v as usize]));
        // A face across the seam (u jumps by ~1) takes the far side's u + 1.
        let max = c.iter().map(|c| c.x).fold(f32::MIN, f32::max);
        for uv in &mut c {
            if max - uv.x > 0.5 {
                uv.x += 1.0;
            }
        }
        let base = uvs.len() as u32;
        uvs.extend(c.map(|uv| Vec2::new(uv.x * 0.5, uv.y)));
        face_uvs.push([base, base + 1, base + 2]);
    }
    let layout = UvLayout { uvs, face_uvs };
    let mesh = RenderMesh::new(sphere.num_vertices(), &sphere.faces, &layout);
    (sphere, mesh)
}

/// Three 48² cameras around the origin at 0.9 m, for the inverse-rendering tests.
fn ring_cameras() -> Vec<Camera> {
    (0..3)
        .map(|k| {
            let a = k as f32 * 2.1;
            Camera::look_at("c", Vec3::new(900.0 * a.sin(), 150.0, 900.0 * a.cos()), Vec3::ZERO, Vec3::Y, 48, 48, 40.0)
        })
        .collect()
}

#[derive(burn::module::Module, Debug)]
struct Offset {
    t: burn::module::Param<Tensor<3>>,
}

#[test]
fn inverse_rendering_recovers_a_displacement_from_images() {
    use burn::module::{Module, Param};
    use burn::optim::{AdamWConfig, GradientsParams};
    let device = Device::flex().autodiff();
    let (sphere, mesh) = textured_sphere(150.0);
    let tex = texture(|u, v| [0.5 + 0.4 * (25.0 * u).sin(), 0.5 + 0.4 * (9.0 * v).cos(), 0.5], &device);
    let cams = ring_cameras();
    let r = RendererConfig::new().init();
    let truth = Vec3::new(9.0, -6.0, 7.0);
    let base: Vec<Vec3> = sphere.positions.clone();
    let n = base.len();
    let batch = |p: &[Vec3], d: &Device| {
        let flat: Vec<f32> = (0..3).flat_map(|_| p.iter().flat_map(|v| v.to_array())).collect();
        Tensor::<3>::from_data(TensorData::new(flat, [3, n, 3]), d)
    };
    let moved: Vec<Vec3> = base.iter().map(|&p| p + truth).collect();
    let tex3 = tex.clone().expand([3, 3, T, T]);
    let target = r.render(
        &cams,
        &LayerScene { mesh: &mesh, vertices: batch(&moved, &device), texture: tex3.clone(), texel_mask: None },
        None,
    );
    let (target_image, target_mask) = (target.image.detach(), target.coverage.detach());
    let mut model = Offset { t: Param::from_tensor(Tensor::zeros([1, 1, 3], &device)) };
    let mut optim = AdamWConfig::new().with_weight_decay(0.0).with_epsilon(1e-8).init();
    let start = base.iter().map(|_| truth.length()).sum::<f32>() / n as f32;
    for _ in 0..80 {
        let v = batch(&base, &device) + model.t.val();
        let out =
            r.render(&cams, &LayerScene { mesh: &mesh, vertices: v, texture: tex3.clone(), texel_mask: None }, None);
        let loss = (out.image - target_image.clone()).abs().mean() + (out.coverage - target_mask.clone()).abs().mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1.0, model, grads);
    }
    let t: Vec<f32> = model.valid().t.val().into_data().try_into_vec().unwrap();
    let err = (Vec3::new(t[0], t[1], t[2]) - truth).length();
    println!("displacement {truth:?} mm: recovered {t:?}, error {start:.2} → {err:.3} mm");
    assert!(err < start / 5.0, "geometry error fell only from {start} to {err} mm");
}

#[derive(burn::module::Module, Debug)]
struct Angle {
    theta: burn::module::Param<Tensor<1>>,
}

/// Eq. 3 (the project's reading, `models::inverse_loss`) with the seed's weights, through the
/// two-layer renderer: a clothing sphere slid about the vertical axis over a body sphere — a
/// tangential drift that no silhouette and no surface distance sees, only the printed texture —
/// is slid back by optimising the angle from the photos.
#[test]
fn eq3_inverse_rendering_slides_a_drifted_clothing_layer_back() {
    use burn::module::{Module, Param};
    use burn::optim::{AdamWConfig, GradientsParams};
    use models::inverse_loss::{InverseRenderingWeights, LayerVertices, PhotoTargets, inverse_rendering_loss};
    let device = Device::flex().autodiff();
    let (body, body_mesh) = textured_sphere(150.0);
    let (cloth, cloth_mesh) = textured_sphere(165.0);
    // 0–255 units, like the photos.
    let skin = texture(|_, _| [200.0, 150.0, 120.0], &device);
    let print = texture(|u, v| [128.0 + 100.0 * (40.0 * u).sin(), 128.0 + 100.0 * (11.0 * v).cos(), 90.0], &device);
    let cams = ring_cameras();
    let r = RendererConfig::new().init();
    let b = cams.len();
    let stack = |p: &[Vec3]| {
        let n = p.len();
        let flat: Vec<f32> = (0..b).flat_map(|_| p.iter().flat_map(|v| v.to_array())).collect();
        Tensor::<3>::from_data(TensorData::new(flat, [b, n, 3]), &device)
    };
    let spin = |p: &[Vec3], a: f32| p.iter().map(|&v| glam::Quat::from_rotation_y(a) * v).collect::<Vec<_>>();
    let truth = 0.09f32; // 14.9 mm along the equator
    let (skin3, print3) = (skin.expand([b, 3, T, T]), print.expand([b, 3, T, T]));
    let scene = |mesh, vertices, texture| LayerScene { mesh, vertices, texture, texel_mask: None };
    let photo = r.render(
        &cams,
        &scene(&body_mesh, stack(&body.positions), skin3.clone()),
        Some(&scene(&cloth_mesh, stack(&spin(&cloth.positions, truth)), print3.clone())),
    );
    let targets = PhotoTargets {
        photo: photo.image.detach(),
        subject: photo.coverage.clone().detach(),
        clothing: photo.layers[1].coverage.clone().detach(),
    };
    let w = InverseRenderingWeights::new(10.0, 1000.0, 0.001, 100.0, 1.0);
    let laplacian = models::laplacian::UniformLaplacian::new(&cloth, &device);
    // The registration is the drifted start (θ = 0), as a registration that slid would be.
    let registered = stack(&cloth.positions);
    let n = cloth.num_vertices();
    let xz: Vec<f32> = (0..b).flat_map(|_| cloth.positions.iter().flat_map(|p| [p.x, p.z])).collect();
    let ys: Vec<f32> = (0..b).flat_map(|_| cloth.positions.iter().map(|p| p.y)).collect();
    let x =
        Tensor::<3>::from_data(TensorData::new(xz.iter().step_by(2).copied().collect::<Vec<_>>(), [b, n, 1]), &device);
    let z = Tensor::<3>::from_data(
        TensorData::new(xz.iter().skip(1).step_by(2).copied().collect::<Vec<_>>(), [b, n, 1]),
        &device,
    );
    let y = Tensor::<3>::from_data(TensorData::new(ys, [b, n, 1]), &device);
    let mut model = Angle { theta: Param::from_tensor(Tensor::zeros([1], &device)) };
    let mut optim = AdamWConfig::new().with_weight_decay(0.0).with_epsilon(1e-8).init();
    for _ in 0..60 {
        // y-rotation by θ: x' = x cos θ + z sin θ, z' = −x sin θ + z cos θ.
        let t = model.theta.val().reshape([1, 1, 1]);
        let (c, s) = (t.clone().cos(), t.sin());
        let v = Tensor::cat(
            vec![x.clone() * c.clone() + z.clone() * s.clone(), y.clone(), z.clone() * c - x.clone() * s],
            2,
        );
        let out = r.render(
            &cams,
            &scene(&body_mesh, stack(&body.positions), skin3.clone()),
            Some(&scene(&cloth_mesh, v.clone(), print3.clone())),
        );
        let layers = [LayerVertices { laplacian: &laplacian, decoded: v, registered: registered.clone() }];
        let loss = inverse_rendering_loss(&out, &targets, &layers, None, &w);
        let grads = GradientsParams::from_grads(loss.total.backward(), &model);
        model = optim.step(0.01, model, grads);
    }
    let theta = model.valid().theta.val().into_scalar::<f32>();
    let drift = |a: f32| 165.0 * (a - truth).abs();
    println!("slid {truth} rad: recovered {theta}, equator drift {:.2} → {:.3} mm", drift(0.0), drift(theta));
    assert!(drift(theta) < drift(0.0) / 5.0, "drift fell only from {} to {} mm", drift(0.0), drift(theta));
}

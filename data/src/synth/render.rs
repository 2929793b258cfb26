//! Rendering one captured view of the two-layer subject with the project's CPU rasteriser:
//! RGB ((texture × (ambient + Lambert) + Blinn–Phong highlight) × ambient occlusion), the
//! part-segmentation image and keypoints.

use super::config::{DetectorConfig, RenderConfig};
use super::texture::Texture;
use crate::image::Image8;
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::raster::{Fragments, NO_HIT, rasterize};
use geometry::uv::UvLayout;
use geometry::{Vec2, Vec3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// One layer of the posed scene.
pub struct Layer<'a> {
    pub mesh: &'a TriMesh,
    pub uv: &'a UvLayout,
    pub normals: &'a [Vec3],
    /// Per-vertex ambient occlusion in [0, 1] (1 = open).
    pub ao: &'a [f32],
    pub texture: &'a Texture,
    /// Segmentation label of each face.
    pub face_labels: &'a [u8],
}

/// What one camera recorded.
pub struct View {
    pub rgb: Image8,
    /// Clean per-pixel labels (before detector-like corruption).
    pub labels: Image8,
    pub frags: Fragments,
}

/// Linear colour of a surface point with unit normal `n` (facing the viewer), unit directions
/// to the light and to the eye, texture colour `albedo` and ambient occlusion `ao`:
/// `(albedo · (ambient + (1 − ambient) · max(0, n·l)) + ks · max(0, n·h)^shininess) · ao` with
/// `h = normalize(l + v)`. The highlight is white (not tinted by the texture), view-dependent,
/// and absent where the surface faces away from the light (n·l ≤ 0).
pub fn shade(n: Vec3, light: Vec3, view: Vec3, albedo: Vec3, ao: f32, cfg: &RenderConfig) -> Vec3 {
    let nl = n.dot(light);
    let diffuse = cfg.ambient + (1.0 - cfg.ambient) * nl.max(0.0);
    let specular = if cfg.specular > 0.0 && nl > 0.0 {
        cfg.specular * n.dot((light + view).normalize_or_zero()).max(0.0).powf(cfg.shininess)
    } else {
        0.0
    };
    (albedo * diffuse + Vec3::splat(specular)) * ao
}

/// Linear colour (clamped to [0, 1]) of every pixel of `frags` seen from `eye`; black where
/// nothing is hit.
fn shade_fragments(frags: &Fragments, eye: Vec3, layers: &[Layer], cfg: &RenderConfig) -> Vec<Vec3> {
    let light = Vec3::from_array(cfg.light_direction).normalize();
    (0..frags.width * frags.height)
        .map(|i| {
            let m = frags.mesh[i];
            if m == NO_HIT {
                return Vec3::ZERO;
            }
            let l = &layers[m as usize];
            let (f, b) = (frags.face[i] as usize, frags.bary[i]);
            let face = l.mesh.faces[f];
            let tuv = l.uv.face_uvs[f];
            let uv: Vec2 = (0..3).map(|k| l.uv.uvs[tuv[k] as usize] * b[k]).sum();
            let mut n: Vec3 = (0..3).map(|k| l.normals[face[k] as usize] * b[k]).sum::<Vec3>().normalize_or_zero();
            let p: Vec3 = (0..3).map(|k| l.mesh.positions[face[k] as usize] * b[k]).sum();
            if n.dot(eye - p) < 0.0 {
                n = -n; // seen from behind (inside of a sleeve)
            }
            let ao: f32 = (0..3).map(|k| l.ao[face[k] as usize] * b[k]).sum();
            shade(n, light, (eye - p).normalize_or_zero(), l.texture.sample(uv), ao, cfg).clamp(Vec3::ZERO, Vec3::ONE)
        })
        .collect()
}

/// Renders the layers (body first, garment second) as seen by `camera`: the colour of each pixel
/// the mean of `cfg.supersample²` samples of linear colour over its area, then display gamma.
pub fn render_view(camera: &Camera, layers: &[Layer], cfg: &RenderConfig) -> View {
    let meshes: Vec<&TriMesh> = layers.iter().map(|l| l.mesh).collect();
    let frags = rasterize(camera, &meshes, false);
    let (w, h) = (frags.width, frags.height);
    let eye = camera.centre();
    let n = cfg.supersample.max(1);
    let linear = match n {
        1 => shade_fragments(&frags, eye, layers, cfg),
        _ => {
            let fine = shade_fragments(&rasterize(&camera.finer(n as u32), &meshes, false), eye, layers, cfg);
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let sum: Vec3 = (0..n * n).map(|k| fine[(y * n + k / n) * w * n + x * n + k % n]).sum();
                    sum / (n * n) as f32
                })
                .collect()
        }
    };
    let mut rgb = Image8::new(w, h, 3);
    let mut labels = Image8::new(w, h, 1);
    for i in 0..w * h {
        for k in 0..3 {
            // Display gamma.
            rgb.data[3 * i + k] = (linear[i][k].powf(1.0 / 2.2) * 255.0).round() as u8;
        }
        if frags.mesh[i] != NO_HIT {
            labels.data[i] = layers[frags.mesh[i] as usize].face_labels[frags.face[i] as usize];
        }
    }
    View { rgb, labels, frags }
}

/// Detector-like label noise: pixels within `band` of a label boundary take a neighbour's label
/// with the configured probability (the paper's segmentation is a learned detector).
pub fn corrupt_labels(labels: &Image8, cfg: &DetectorConfig, rng: &mut impl Rng) -> Image8 {
    let (w, h) = (labels.width, labels.height);
    let band = cfg.label_noise_band_px as isize;
    let mut out = labels.clone();
    if band == 0 || cfg.label_flip_probability == 0.0 {
        return out;
    }
    for y in 0..h as isize {
        for x in 0..w as isize {
            let me = labels.data[(y as usize) * w + x as usize];
            let mut other = None;
            'search: for dy in -band..=band {
                for dx in -band..=band {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && xx < w as isize && yy < h as isize {
                        let l = labels.data[yy as usize * w + xx as usize];
                        if l != me {
                            other = Some(l);
                            break 'search;
                        }
                    }
                }
            }
            if let Some(l) = other
                && rng.random::<f32>() < cfg.label_flip_probability
            {
                out.data[y as usize * w + x as usize] = l;
            }
        }
    }
    out
}

/// A 2-D keypoint: pixel position and whether the detector reports it.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct Keypoint2d {
    pub x: f32,
    pub y: f32,
    pub visible: bool,
}

/// Projects 3-D keypoints into a view. `surface[k]` says whether keypoint k lies on the surface
/// (a face landmark: visible when the depth buffer agrees within 15 mm) or inside the body
/// (a joint: visible when no surface lies more than 150 mm in front of it). Visible keypoints
/// get pixel noise and may be dropped, as a learned detector would.
pub fn keypoints_2d(
    camera: &Camera,
    frags: &Fragments,
    points: &[Vec3],
    surface: &[bool],
    cfg: &DetectorConfig,
    rng: &mut impl Rng,
) -> Vec<Keypoint2d> {
    let noise = Normal::new(0.0, cfg.keypoint_2d_noise_px.max(1e-9)).expect("σ > 0");
    points
        .iter()
        .zip(surface)
        .map(|(p, &on_surface)| {
            let Some((px, z)) = camera.project(*p) else { return Keypoint2d { x: -1.0, y: -1.0, visible: false } };
            let inside = px.x >= 0.0 && px.y >= 0.0 && px.x < frags.width as f32 && px.y < frags.height as f32;
            let mut visible = inside && {
                let i = px.y as usize * frags.width + px.x as usize;
                let d = frags.depth[i];
                if on_surface { (d - z).abs() < 15.0 } else { d > z - 150.0 }
            };
            if visible && rng.random::<f32>() < cfg.keypoint_dropout {
                visible = false;
            }
            let (nx, ny) = if visible { (noise.sample(rng), noise.sample(rng)) } else { (0.0, 0.0) };
            Keypoint2d { x: px.x + nx, y: px.y + ny, visible }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat, uniformly grey 4000 mm square in the plane z = 0, facing +z, with AO 0.8.
    struct Quad {
        mesh: TriMesh,
        uv: UvLayout,
        normals: Vec<Vec3>,
        ao: Vec<f32>,
        texture: Texture,
        labels: Vec<u8>,
    }

    const ALBEDO: f32 = 0.3;
    const AO: f32 = 0.8;

    fn quad() -> Quad {
        let s = 2000.0;
        let positions =
            vec![Vec3::new(-s, -s, 0.0), Vec3::new(s, -s, 0.0), Vec3::new(s, s, 0.0), Vec3::new(-s, s, 0.0)];
        let faces = vec![[0, 1, 2], [0, 2, 3]];
        Quad {
            uv: UvLayout {
                uvs: vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)],
                face_uvs: faces.clone(),
            },
            mesh: TriMesh::new(positions, faces),
            normals: vec![Vec3::Z; 4],
            ao: vec![AO; 4],
            texture: Texture { size: 8, data: vec![Vec3::splat(ALBEDO); 64] },
            labels: vec![1, 1],
        }
    }

    fn render(q: &Quad, cam: &Camera, cfg: &RenderConfig) -> View {
        let layer = Layer {
            mesh: &q.mesh,
            uv: &q.uv,
            normals: &q.normals,
            ao: &q.ao,
            texture: &q.texture,
            face_labels: &q.labels,
        };
        render_view(cam, &[layer], cfg)
    }

    /// 8-bit display value of the analytic Blinn–Phong colour at the plane point seen through
    /// pixel centre (x, y): computed here from the camera's pinhole model, not the renderer's.
    fn expected(cam: &Camera, x: usize, y: usize, light: Vec3, ambient: f32, ks: f32, shininess: f32) -> (f64, Vec3) {
        let d_cam = Vec3::new((x as f32 + 0.5 - cam.cx) / cam.fx, (y as f32 + 0.5 - cam.cy) / cam.fy, 1.0);
        let r = cam.rotation;
        // Rᵀ d: the rows of R are the camera axes in world coordinates.
        let d =
            (Vec3::from_array(r[0]) * d_cam.x + Vec3::from_array(r[1]) * d_cam.y + Vec3::from_array(r[2]) * d_cam.z)
                .as_dvec3();
        let eye = cam.centre().as_dvec3();
        let p = eye - d * (eye.z / d.z); // ray ∩ {z = 0}
        let (n, l) = (glam::DVec3::Z, light.as_dvec3().normalize());
        let v = (eye - p).normalize();
        let h = (l + v).normalize();
        let diffuse = ambient as f64 + (1.0 - ambient as f64) * n.dot(l).max(0.0);
        let spec = if n.dot(l) > 0.0 { ks as f64 * n.dot(h).max(0.0).powf(shininess as f64) } else { 0.0 };
        let c = (ALBEDO as f64 * diffuse + spec) * AO as f64;
        (c.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0, p.as_vec3())
    }

    fn cfg(ks: f32, shininess: f32) -> RenderConfig {
        RenderConfig { specular: ks, shininess, ambient: 0.35, ..RenderConfig::default() }
    }

    #[test]
    fn specular_matches_blinn_phong_on_a_flat_quad() {
        let q = quad();
        // Odd width: the target (the origin) projects onto the centre of pixel (16, 16).
        let cam = Camera::look_at("a", Vec3::new(400.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, 33, 33, 40.0);
        // The mirror of the view direction at the origin: there h = n and the highlight peaks.
        let light = Vec3::new(-400.0, 0.0, 1000.0);
        let (ks, shininess) = (0.4, 50.0);
        let c = RenderConfig { light_direction: light.to_array(), ..cfg(ks, shininess) };
        let view = render(&q, &cam, &c);
        let mut checked = 0;
        let mut spread = (f64::MAX, f64::MIN);
        for y in 0..33 {
            for x in 0..33 {
                let i = y * 33 + x;
                assert_ne!(view.frags.mesh[i], NO_HIT, "the quad fills the image");
                let (want, _) = expected(&cam, x, y, light, 0.35, ks, shininess);
                for k in 0..3 {
                    let got = view.rgb.data[3 * i + k] as f64;
                    assert!((got - want).abs() <= 0.6, "pixel ({x}, {y}): {got} vs Blinn–Phong {want:.2}");
                }
                spread = (spread.0.min(want), spread.1.max(want));
                checked += 1;
            }
        }
        assert_eq!(checked, 33 * 33);
        // The highlight peaks at the centre and falls off over the image (a flat diffuse plane
        // would be uniform): the exponent is exercised, not only the peak.
        assert!(spread.1 - spread.0 > 25.0, "display values span {spread:?}");
        let centre = view.rgb.data[3 * (16 * 33 + 16)] as f64;
        assert!((centre - spread.1).abs() <= 1.0);
        // The peak: ks added to the diffuse shade, times AO, then gamma.
        let nl = light.normalize().z as f64;
        let peak = ((0.3 * (0.35 + 0.65 * nl) + 0.4) * 0.8).powf(1.0 / 2.2) * 255.0;
        assert!((centre - peak).abs() <= 0.6, "centre {centre} vs {peak:.2}");
        // ks = 0 is the Lambert image; a light behind the surface gives ambient only, no highlight.
        let off = render(&q, &cam, &RenderConfig { light_direction: light.to_array(), ..cfg(0.0, shininess) });
        let lambert = ((0.3 * (0.35 + 0.65 * nl)) * 0.8).powf(1.0 / 2.2) * 255.0;
        assert!(off.rgb.data.iter().all(|&v| (v as f64 - lambert).abs() <= 0.6), "{lambert}");
        let behind = Vec3::new(0.9, 0.0, -0.1);
        let back = render(&q, &cam, &RenderConfig { light_direction: behind.to_array(), ..cfg(ks, 1.0) });
        let ambient_only = (0.3f64 * 0.35 * 0.8).powf(1.0 / 2.2) * 255.0;
        assert!(back.rgb.data.iter().all(|&v| (v as f64 - ambient_only).abs() <= 0.6), "{ambient_only}");
    }

    #[test]
    fn a_surface_point_looks_different_from_two_cameras_only_with_specular() {
        let q = quad();
        let light = Vec3::new(-0.2, 0.5, 1.0);
        // Both look at the origin, which lands on pixel centre (16, 16) of each.
        let cams = [
            Camera::look_at("a", Vec3::new(300.0, -700.0, 1000.0), Vec3::ZERO, Vec3::Y, 33, 33, 40.0),
            Camera::look_at("b", Vec3::new(-900.0, 300.0, 700.0), Vec3::ZERO, Vec3::Y, 33, 33, 40.0),
        ];
        let origin_colour = |c: &RenderConfig| -> Vec<u8> {
            cams.iter()
                .map(|cam| {
                    let (px, _) = cam.project(Vec3::ZERO).unwrap();
                    assert!((px - Vec2::splat(16.5)).length() < 1e-3, "{px}");
                    let (want, p) = expected(cam, 16, 16, light, c.ambient, c.specular, c.shininess);
                    assert!(p.length() < 1e-2, "pixel centre sees {p}");
                    let got = render(&q, cam, c).rgb.pixel(16, 16)[0];
                    assert!((got as f64 - want).abs() <= 0.6, "{}: {got} vs {want:.2}", cam.name);
                    got
                })
                .collect()
        };
        let base = RenderConfig { light_direction: light.to_array(), ..RenderConfig::default() };
        let lambert = origin_colour(&RenderConfig { specular: 0.0, ..base.clone() });
        assert_eq!(lambert[0], lambert[1], "diffuse shading does not depend on the view");
        let glossy = origin_colour(&base);
        println!("origin seen by two cameras: ks = 0 {lambert:?}, ks = {} {glossy:?}", base.specular);
        assert!(glossy[0].abs_diff(glossy[1]) >= 5, "{glossy:?}");
        assert!(glossy[0] > lambert[0] && glossy[1] >= lambert[1]);
    }
}

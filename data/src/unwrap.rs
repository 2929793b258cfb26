//! Unwrapping photos onto a layer's UV layout: the colour a camera sees at each texel's surface
//! point, where the point faces the camera and is the front-most surface there (within a depth
//! tolerance, mm). The dataset's per-view textures (`dataset::build`) and texture alignment's
//! photo texture ([`mean_texture`]) are made this way.

use crate::capture::Capture;
use crate::error::Result;
use crate::image::Image8;
use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::raster::{Fragments, rasterize};
use geometry::uv::{NO_FACE, UvMapping};
use geometry::{Vec2, Vec3};
use rayon::prelude::*;

/// Bilinear sample of an RGB image at a pixel position (pixel centres at +0.5).
pub fn sample_rgb(im: &Image8, px: Vec2) -> [f32; 3] {
    let x = (px.x - 0.5).clamp(0.0, (im.width - 1) as f32);
    let y = (px.y - 0.5).clamp(0.0, (im.height - 1) as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(im.width - 1), (y0 + 1).min(im.height - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let p = |x: usize, y: usize| im.data[(y * im.width + x) * 3 + k] as f32;
        let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
        let bot = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
        *o = top * (1.0 - fy) + bot * fy;
    }
    out
}

/// Per texel of `mapping`, the surface point and unit normal of the posed mesh (`positions`,
/// with vertex `normals`) it samples; `None` for texels outside the layout.
pub fn texel_points(mapping: &UvMapping, positions: &[Vec3], normals: &[Vec3]) -> Vec<Option<(Vec3, Vec3)>> {
    let raster = &mapping.raster;
    raster
        .texel_face
        .iter()
        .zip(&raster.texel_bary)
        .map(|(&face, b)| {
            if face == NO_FACE {
                return None;
            }
            let fv = mapping.faces[face as usize];
            let p: Vec3 = (0..3).map(|k| positions[fv[k] as usize] * b[k]).sum();
            let n: Vec3 = (0..3).map(|k| normals[fv[k] as usize] * b[k]).sum::<Vec3>().normalize_or_zero();
            Some((p, n))
        })
        .collect()
}

/// The colour `camera` sees at surface point `p` (normal `n`) of mesh `layer` of the scene
/// rasterised into `frags`, if it sees it.
pub fn seen_colour(
    p: Vec3,
    n: Vec3,
    layer: usize,
    camera: &Camera,
    image: &Image8,
    frags: &Fragments,
    tolerance_mm: f32,
) -> Option<[f32; 3]> {
    let eye = camera.centre();
    let (px, z) = camera.project(p)?;
    if px.x < 0.0 || px.y < 0.0 || px.x >= image.width as f32 || px.y >= image.height as f32 || n.dot(eye - p) <= 0.0 {
        return None;
    }
    let pi = px.y as usize * image.width + px.x as usize;
    if frags.mesh[pi] != layer as u32 || (frags.depth[pi] - z).abs() > tolerance_mm {
        return None;
    }
    Some(sample_rgb(image, px))
}

/// What `cameras` see at each texel of layer `layer` of one frame's scene (`meshes`, posed, mm;
/// `layer` among them): the planar `[3, T, T]` sum of the colours (0–255) and the number of views
/// that saw each texel.
pub fn frame_texture(
    capture: &Capture,
    cameras: &[usize],
    frame: usize,
    meshes: &[TriMesh],
    layer: usize,
    mapping: &UvMapping,
    tolerance_mm: f32,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let nt = mapping.raster.texel_face.len();
    let mesh = &meshes[layer];
    let points = texel_points(mapping, &mesh.positions, &mesh.vertex_normals());
    let refs: Vec<&TriMesh> = meshes.iter().collect();
    let (mut sum, mut count) = (vec![0.0f32; 3 * nt], vec![0.0f32; nt]);
    for &c in cameras {
        let cam = &capture.cameras[c];
        let image = capture.read_image(c, frame)?;
        let frags = rasterize(cam, &refs, false);
        for (i, pt) in points.iter().enumerate() {
            let Some((p, n)) = *pt else { continue };
            if let Some(rgb) = seen_colour(p, n, layer, cam, &image, &frags, tolerance_mm) {
                (0..3).for_each(|k| sum[k * nt + i] += rgb[k]);
                count[i] += 1.0;
            }
        }
    }
    Ok((sum, count))
}

/// Per vertex of layer `layer` of one frame's scene (`meshes`, posed, mm): whether some camera of
/// `cameras` sees it (facing it, front-most within `tolerance_mm`) — what a photo can say anything
/// about.
pub fn seen_vertices(
    capture: &Capture,
    cameras: &[usize],
    frame: usize,
    meshes: &[TriMesh],
    layer: usize,
    tolerance_mm: f32,
) -> Result<Vec<bool>> {
    let mesh = &meshes[layer];
    let normals = mesh.vertex_normals();
    let refs: Vec<&TriMesh> = meshes.iter().collect();
    let mut seen = vec![false; mesh.num_vertices()];
    for &c in cameras {
        let cam = &capture.cameras[c];
        let image = capture.read_image(c, frame)?;
        let frags = rasterize(cam, &refs, false);
        for (v, s) in seen.iter_mut().enumerate().filter(|(_, s)| !**s) {
            *s = seen_colour(mesh.positions[v], normals[v], layer, cam, &image, &frags, tolerance_mm).is_some();
        }
    }
    Ok(seen)
}

/// The mean over `frames` and `cameras` of what the photos show at each texel of layer `layer`:
/// `frames` are (capture frame, the posed meshes of the scene, `layer` among them); returns the
/// planar `[3, T, T]` mean colour (0–255, 0 where unseen) and the number of views that saw each
/// texel.
pub fn mean_texture(
    capture: &Capture,
    cameras: &[usize],
    frames: &[(usize, Vec<TriMesh>)],
    layer: usize,
    mapping: &UvMapping,
    tolerance_mm: f32,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let nt = mapping.raster.texel_face.len();
    let per_frame: Vec<Result<(Vec<f32>, Vec<f32>)>> = frames
        .par_iter()
        .map(|(cf, meshes)| frame_texture(capture, cameras, *cf, meshes, layer, mapping, tolerance_mm))
        .collect();
    let (mut sum, mut count) = (vec![0.0f32; 3 * nt], vec![0.0f32; nt]);
    for r in per_frame {
        let (s, c) = r?;
        sum.iter_mut().zip(&s).for_each(|(a, b)| *a += b);
        count.iter_mut().zip(&c).for_each(|(a, b)| *a += b);
    }
    for (i, &c) in count.iter().enumerate() {
        (0..3).for_each(|k| sum[k * nt + i] /= c.max(1.0));
    }
    Ok((sum, count))
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::uv::UvLayout;

    /// A 400 mm square in the plane z = `z`, facing +z, its UVs spanning [0, 1]².
    fn square(z: f32, half: f32) -> (TriMesh, UvLayout) {
        let c = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        let positions = c.iter().map(|&(x, y)| Vec3::new(x * half, y * half, z)).collect();
        let uvs = c.iter().map(|&(x, y)| Vec2::new((x + 1.0) / 2.0, (y + 1.0) / 2.0)).collect();
        let faces = vec![[0, 1, 2], [0, 2, 3]];
        (TriMesh::new(positions, faces.clone()), UvLayout { uvs, face_uvs: faces })
    }

    #[test]
    fn a_texel_shows_the_photo_where_its_point_projects_unless_something_is_in_front() {
        let (w, fov) = (128u32, 40.0f32);
        let cam = Camera::look_at("c", Vec3::new(0.0, 0.0, 1000.0), Vec3::ZERO, Vec3::Y, w, w, fov);
        // A photo whose red grows by 2 per pixel to the right, green by 2 per pixel down:
        // bilinear sampling reproduces the ramp exactly inside the image.
        let mut image = Image8 { width: 128, height: 128, channels: 3, data: vec![0; 128 * 128 * 3] };
        for y in 0..128 {
            for x in 0..128 {
                image.data[(y * 128 + x) * 3..][..3].copy_from_slice(&[(2 * x) as u8, (2 * y) as u8, 77]);
            }
        }
        let (mesh, layout) = square(0.0, 200.0);
        let (occluder, _) = square(500.0, 20.0);
        let mapping = UvMapping::new(&mesh.faces, 4, &layout, 32, 32).unwrap();
        let points = texel_points(&mapping, &mesh.positions, &mesh.vertex_normals());
        let frags = rasterize(&cam, &[&mesh, &occluder], false);
        let f = (w as f32 / 2.0) / (fov.to_radians() / 2.0).tan();
        let back = Camera::look_at("b", Vec3::new(0.0, 0.0, -1000.0), Vec3::ZERO, Vec3::Y, w, w, fov);
        let back_frags = rasterize(&back, &[&mesh], false);
        let (mut seen, mut hidden) = (0, 0);
        for (i, pt) in points.iter().enumerate() {
            let (p, n) = pt.expect("the square fills its UV layout");
            // The texel's point: u, v from its position in the texture (v up).
            let (tx, ty) = ((i % 32) as f32 + 0.5, (i / 32) as f32 + 0.5);
            let expect_p = Vec3::new((tx / 32.0 * 2.0 - 1.0) * 200.0, ((1.0 - ty / 32.0) * 2.0 - 1.0) * 200.0, 0.0);
            assert!((p - expect_p).length() < 1e-3 && (n - Vec3::Z).length() < 1e-6, "{p} vs {expect_p}");
            // Pixel position by the pinhole model: x right, y down, depth 1000 mm.
            let (px, py) = (64.0 + f * p.x / 1000.0, 64.0 - f * p.y / 1000.0);
            // The occluder (a 40 mm square at z = 500) hides |x|, |y| < 40 mm at z = 0 (the texel
            // centres are 12.5 mm apart, the nearest to that edge 3.75 mm from it).
            let behind = p.x.abs() < 40.0 && p.y.abs() < 40.0;
            match seen_colour(p, n, 0, &cam, &image, &frags, 8.0) {
                Some(c) => {
                    assert!(!behind, "texel {i} at {p} is behind the occluder");
                    assert!((c[0] - 2.0 * (px - 0.5)).abs() < 1e-2 && (c[1] - 2.0 * (py - 0.5)).abs() < 1e-2, "{c:?}");
                    assert_eq!(c[2], 77.0);
                    seen += 1;
                }
                None => {
                    assert!(behind, "texel {i} at {p} unseen");
                    hidden += 1;
                }
            }
            // Seen from behind, nothing is.
            assert!(seen_colour(p, n, 0, &back, &image, &back_frags, 8.0).is_none());
        }
        assert!(seen > 900 && hidden > 0, "{seen} seen, {hidden} hidden");
    }
}

//! `twolayer export`: the pose-driven avatar ([`PoseDrivenAvatar`]: a BVH clip, the temporal CNN) as
//! one glTF 2.0 binary — body and clothing as separate nodes, the animation as per-frame morph
//! targets ([`geometry::gltf`] says why) — and, for tools that want OBJ, per frame and layer an
//! OBJ + MTL + PNG texture.
//!
//! Textures: a file has no viewer to condition the texture on, so each frame's texture is the
//! decoder's final texture (mean-view texture + view residual, × shadow) averaged over
//! [`VIEWS`] cameras evenly around the subject. The decoder's view-independent output alone is
//! not the mean-view texture — training constrains only the sum, and the view branch carries
//! much of the colour (BENCHMARKS.md, "measurements behind the design"; averaging only the views a texel faces is not worth its
//! cost there). glTF has one texture per material, so the GLB holds the mean over the clip's frames;
//! the OBJ frames hold their own.
//! Texels outside the UV layout are filled from their nearest inside neighbours, so bilinear
//! lookups at chart borders do not bleed the background into the seams. Units: the OBJs are in
//! millimetres, the GLB in metres (glTF's).

use crate::drive::animate::{PoseClip, PoseDrivenAvatar, to_vec3};
use crate::run::error::TrainError;
use burn::tensor::{Device, Tensor};
use data::image::Image8;
use geometry::gltf::{GltfLayer, check_size, write_glb};
use geometry::obj::{write_mtl, write_textured_obj};
use std::path::{Path, PathBuf};

/// The layers' names: of the GLB's nodes and the OBJ files.
pub const LAYERS: [&str; 2] = ["body", "clothing"];

/// Views around the subject whose decoded textures are averaged into a frame's texture.
pub const VIEWS: usize = 8;

/// What `twolayer export` wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportSummary {
    /// Frames of the clip exported.
    pub frames: usize,
    /// The temporal CNN's pose window length L (frames).
    pub window: usize,
    /// The glTF binary written.
    pub glb: PathBuf,
    /// Size of the GLB (bytes).
    pub glb_bytes: u64,
    /// The per-frame OBJ + MTL + PNG files, when asked for.
    pub obj_dir: Option<PathBuf>,
    /// Wall-clock seconds of the export.
    pub seconds: f64,
}

/// `[1, 3, S, S]` (0–255) → its host values, channel-major.
fn host(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32")
}

/// An RGB image of a channel-major `[3, S, S]` texture whose texels outside `inside` are filled
/// by repeated 4-neighbour averaging of the filled ones (a dilation of the charts).
pub fn padded_texture(values: &[f32], inside: &[bool], size: usize) -> Image8 {
    let n = size * size;
    let mut filled = inside.to_vec();
    let mut rgb: Vec<[f32; 3]> = (0..n).map(|i| [values[i], values[n + i], values[2 * n + i]]).collect();
    for _ in 0..size {
        let before = filled.clone();
        let mut changed = false;
        for i in 0..n {
            if before[i] {
                continue;
            }
            let (x, y) = (i % size, i / size);
            let mut sum = [0.0f32; 3];
            let mut count = 0.0;
            let neighbours = [
                (x > 0).then(|| i - 1),
                (x + 1 < size).then(|| i + 1),
                (y > 0).then(|| i - size),
                (y + 1 < size).then(|| i + size),
            ];
            for j in neighbours.into_iter().flatten().filter(|&j| before[j]) {
                for k in 0..3 {
                    sum[k] += rgb[j][k];
                }
                count += 1.0;
            }
            if count > 0.0 {
                rgb[i] = sum.map(|v| v / count);
                filled[i] = true;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let mut im = Image8::new(size, size, 3);
    for (i, c) in rgb.iter().enumerate() {
        for k in 0..3 {
            im.data[3 * i + k] = c[k].round().clamp(0.0, 255.0) as u8;
        }
    }
    im
}

/// Writes `glb` (its folder must exist) and, with `obj_dir`, the per-frame OBJ files.
#[allow(clippy::too_many_arguments)]
pub fn export(
    run: &Path,
    drive: &PoseClip,
    glb: &Path,
    obj_dir: Option<&Path>,
    device: &Device,
    progress: &dyn Fn(usize, usize),
) -> Result<ExportSummary, TrainError> {
    let timer = std::time::Instant::now();
    let parent = glb.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(TrainError::invalid(glb, format!("the output's folder {} does not exist", parent.display())));
    }
    let driven = PoseDrivenAvatar::open(run, drive, device)?;
    let reg = &driven.ds.registration;
    let templates = [&reg.body, &reg.garment];
    let size = driven.ds.manifest.texture_size;
    let inside: Vec<Vec<bool>> =
        (0..2).map(|li| host(driven.views.uv_masks[li].clone()).iter().map(|&m| m > 0.5).collect()).collect();
    // A clip too long for one GLB is refused before it is decoded (PNGs of at most 3 bytes a texel).
    let png = vec![0u8; 3 * size * size];
    let sized: Vec<GltfLayer> = (0..2)
        .map(|li| GltfLayer {
            name: LAYERS[li],
            faces: &templates[li].mesh.faces,
            uv: &templates[li].uv,
            frames: &[],
            texture_png: &png,
            double_sided: li == 1,
        })
        .collect();
    check_size(&sized, driven.len()).map_err(|e| TrainError::invalid(glb, e.to_string()))?;
    if let Some(dir) = obj_dir {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    }
    let mut positions: [Vec<Vec<geometry::Vec3>>; 2] = [Vec::new(), Vec::new()];
    let mut mean_texture = [vec![0.0f32; 3 * size * size], vec![0.0f32; 3 * size * size]];
    for t in 0..driven.len() {
        let decoded = driven.decode_for(t, &driven.ring(t, VIEWS));
        let outputs = [&decoded.output.body, &decoded.output.clothing];
        for li in 0..2 {
            let vertices = to_vec3(decoded.posed[li].clone().narrow(0, 0, 1));
            // The ring's final textures averaged: the view-dependent part averaged out.
            let texture = host(outputs[li].final_texture.clone().mean_dim(0));
            for (m, v) in mean_texture[li].iter_mut().zip(&texture) {
                *m += v / driven.len() as f32;
            }
            if let Some(dir) = obj_dir {
                let name = format!("{}_{t:05}", LAYERS[li]);
                padded_texture(&texture, &inside[li], size).write(&dir.join(format!("{name}.png")))?;
                write_mtl(&dir.join(format!("{name}.mtl")), LAYERS[li], &format!("{name}.png"))?;
                let uv = &templates[li].uv;
                write_textured_obj(
                    &dir.join(format!("{name}.obj")),
                    &vertices,
                    &templates[li].mesh.faces,
                    (&uv.uvs, &uv.face_uvs),
                    &format!("{name}.mtl"),
                    LAYERS[li],
                )?;
            }
            positions[li].push(vertices);
        }
        progress(t + 1, driven.len());
    }
    let pngs: Vec<Vec<u8>> = (0..2).map(|li| padded_texture(&mean_texture[li], &inside[li], size).encode()).collect();
    let layers: Vec<GltfLayer> = (0..2)
        .map(|li| GltfLayer {
            name: LAYERS[li],
            faces: &templates[li].mesh.faces,
            uv: &templates[li].uv,
            frames: &positions[li],
            texture_png: &pngs[li],
            double_sided: li == 1,
        })
        .collect();
    write_glb(glb, &layers, drive.fps)?;
    Ok(ExportSummary {
        frames: driven.len(),
        window: driven.window,
        glb: glb.to_path_buf(),
        glb_bytes: std::fs::metadata(glb).map(|m| m.len()).unwrap_or(0),
        obj_dir: obj_dir.map(Path::to_path_buf),
        seconds: timer.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_fills_outside_texels_from_the_charts_and_keeps_inside_ones() {
        // 4×4, inside: the left column (value 100) and texel (3, 3) (value 200), channel-major.
        let size = 4;
        let mut inside = vec![false; 16];
        let mut v = vec![0.0f32; 48];
        for y in 0..4 {
            inside[y * 4] = true;
            for k in 0..3 {
                v[k * 16 + y * 4] = 100.0;
            }
        }
        inside[15] = true;
        for k in 0..3 {
            v[k * 16 + 15] = 200.0;
        }
        let im = padded_texture(&v, &inside, size);
        assert_eq!(im.pixel(0, 2), &[100, 100, 100]);
        assert_eq!(im.pixel(3, 3), &[200, 200, 200]);
        assert_eq!(im.pixel(1, 0), &[100, 100, 100]); // next to the column only
        assert_eq!(im.pixel(2, 3), &[200, 200, 200]); // first pass: next to (3, 3) only
        assert_eq!(im.pixel(2, 0), &[100, 100, 100]); // second pass, from (1, 0)
        assert_eq!(im.pixel(2, 2), &[167, 167, 167]); // second pass: (100 + 200 + 200) / 3
        assert!(im.data.iter().all(|&b| b >= 100));
    }
}

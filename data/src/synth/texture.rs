//! Procedural textures of the synthetic subject, in the body's UV space: skin with a smooth tone
//! variation, trousers on the legs, shoes on the feet, and a garment with a printed pattern (so
//! that texture misalignment shows and can be measured). Linear RGB in [0, 1].

use super::config::GarmentPrint;
use crate::error::{DataError, Result};
use crate::image::Image8;
use geometry::body::BodyModel;
use geometry::uv::{NO_FACE, UvLayout, rasterize};
use geometry::{Vec2, Vec3};
use std::collections::BTreeMap;
use std::path::Path;

/// A square RGB texture; texel (x, y) covers u ∈ [x/S, (x+1)/S], v ∈ [1 − (y+1)/S, 1 − y/S].
#[derive(Clone, Debug)]
pub struct Texture {
    pub size: usize,
    pub data: Vec<Vec3>,
}

impl Texture {
    /// Bilinear sample at a UV coordinate (v up), clamped at the borders.
    pub fn sample(&self, uv: Vec2) -> Vec3 {
        let s = self.size as f32;
        let x = (uv.x * s - 0.5).clamp(0.0, s - 1.0);
        let y = ((1.0 - uv.y) * s - 0.5).clamp(0.0, s - 1.0);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.size - 1), (y0 + 1).min(self.size - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let t = |x: usize, y: usize| self.data[y * self.size + x];
        t(x0, y0).lerp(t(x1, y0), fx).lerp(t(x0, y1).lerp(t(x1, y1), fx), fy)
    }

    /// A texture [`Texture::to_image`] wrote (square, 8-bit; back to 0–1).
    pub fn read(path: &Path) -> Result<Texture> {
        let im = Image8::read(path)?.into_rgb();
        if im.width != im.height {
            return Err(DataError::invalid(path, format!("a {}×{} texture is not square", im.width, im.height)));
        }
        let data = im.data.chunks(3).map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) / 255.0).collect();
        Ok(Texture { size: im.width, data })
    }

    pub fn to_image(&self) -> Image8 {
        let mut im = Image8::new(self.size, self.size, 3);
        for (i, c) in self.data.iter().enumerate() {
            for k in 0..3 {
                im.data[3 * i + k] = (c[k].clamp(0.0, 1.0) * 255.0).round() as u8;
            }
        }
        im
    }
}

/// Body parts of the MakeHuman UV segmentation (`body_parts_segmentation.png` + yaml).
#[derive(Clone, Debug)]
pub struct PartSegmentation {
    pub names: Vec<String>,
    colours: Vec<[u8; 3]>,
    image: Image8,
}

impl PartSegmentation {
    pub fn load(png: &Path, yaml: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(yaml).map_err(|e| DataError::io(yaml, e))?;
        let mut names = Vec::new();
        let mut colours = Vec::new();
        for line in text.lines().map(str::trim).filter(|l| l.contains('[')) {
            let (name, rest) =
                line.split_once(':').ok_or_else(|| DataError::invalid(yaml, format!("bad line '{line}'")))?;
            let nums: Vec<u8> = rest
                .trim()
                .trim_start_matches('[')
                .trim_end_matches(']')
                .split(',')
                .map(|s| s.trim().parse::<u8>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| DataError::invalid(yaml, format!("bad colour in '{line}'")))?;
            if nums.len() != 3 {
                return Err(DataError::invalid(yaml, format!("colour of '{name}' needs 3 values")));
            }
            names.push(name.trim().to_string());
            colours.push([nums[0], nums[1], nums[2]]);
        }
        let image = Image8::read(png)?;
        if image.channels < 3 {
            return Err(DataError::invalid(png, "the segmentation image must be RGB(A)"));
        }
        Ok(PartSegmentation { names, colours, image })
    }

    /// The part at a UV coordinate: the nearest listed colour of the pixel there.
    pub fn part_at(&self, uv: Vec2) -> usize {
        let x = ((uv.x * self.image.width as f32) as usize).min(self.image.width - 1);
        let y = (((1.0 - uv.y) * self.image.height as f32) as usize).min(self.image.height - 1);
        let p = self.image.pixel(x, y);
        let d = |c: &[u8; 3]| (0..3).map(|k| (c[k] as i32 - p[k] as i32).pow(2)).sum::<i32>();
        (0..self.colours.len()).min_by_key(|&i| d(&self.colours[i])).unwrap_or(0)
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

/// Smooth value noise in [0, 1] (a few octaves of hashed lattice values).
fn value_noise(p: Vec2, seed: u32) -> f32 {
    fn hash(x: i32, y: i32, s: u32) -> f32 {
        let mut h =
            (x as u32).wrapping_mul(374_761_393) ^ (y as u32).wrapping_mul(668_265_263) ^ s.wrapping_mul(2_246_822_519);
        h = (h ^ (h >> 13)).wrapping_mul(1_274_126_177);
        ((h ^ (h >> 16)) & 0xffff) as f32 / 65535.0
    }
    let mut total = 0.0;
    let mut amp = 0.5;
    let mut q = p;
    for o in 0..3 {
        let (x0, y0) = (q.x.floor() as i32, q.y.floor() as i32);
        let (fx, fy) = (q.x - x0 as f32, q.y - y0 as f32);
        let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
        let s = seed + o;
        let a = hash(x0, y0, s) + (hash(x0 + 1, y0, s) - hash(x0, y0, s)) * sx;
        let b = hash(x0, y0 + 1, s) + (hash(x0 + 1, y0 + 1, s) - hash(x0, y0 + 1, s)) * sx;
        total += amp * (a + (b - a) * sy);
        amp *= 0.5;
        q *= 2.0;
    }
    total / 0.875
}

/// Label of each body face for texturing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum SurfaceKind {
    Skin,
    Trousers,
    Shoes,
}

/// Which body faces are skin, trousers (below the hem line, off the feet) or shoes.
pub fn body_surface_kinds(body: &BodyModel, parts: &PartSegmentation, trouser_top_y: f32) -> Vec<SurfaceKind> {
    let feet: Vec<usize> = ["foot.L", "foot.R"].iter().filter_map(|n| parts.index(n)).collect();
    let hands: Vec<usize> = ["hand.L", "hand.R"].iter().filter_map(|n| parts.index(n)).collect();
    body.mesh
        .faces
        .iter()
        .zip(&body.uv.face_uvs)
        .map(|(f, t)| {
            let uv = t.iter().map(|&i| body.uv.uvs[i as usize]).sum::<Vec2>() / 3.0;
            let part = parts.part_at(uv);
            let y = f.iter().map(|&i| body.mesh.positions[i as usize].y).sum::<f32>() / 3.0;
            if feet.contains(&part) {
                SurfaceKind::Shoes
            } else if y < trouser_top_y && !hands.contains(&part) {
                SurfaceKind::Trousers
            } else {
                SurfaceKind::Skin
            }
        })
        .collect()
}

/// The body texture: skin tone with smooth variation, denim-like trousers, dark shoes.
pub fn body_texture(layout: &UvLayout, kinds: &[SurfaceKind], size: usize) -> Texture {
    let raster = rasterize(layout, size, size);
    let data = (0..size * size)
        .map(|i| {
            let (x, y) = (i % size, i / size);
            let p = Vec2::new(x as f32, y as f32) / size as f32;
            let n = value_noise(p * 24.0, 11);
            let kind = match raster.texel_face[i] {
                NO_FACE => SurfaceKind::Skin,
                f => kinds[f as usize],
            };
            match kind {
                SurfaceKind::Skin => Vec3::new(0.78, 0.58, 0.47) * (0.9 + 0.2 * n),
                SurfaceKind::Trousers => {
                    let weave = if (x + y) % 4 < 2 { 1.0 } else { 0.85 };
                    Vec3::new(0.16, 0.22, 0.38) * (0.85 + 0.3 * n) * weave
                }
                SurfaceKind::Shoes => Vec3::new(0.12, 0.1, 0.09) * (0.9 + 0.2 * n),
            }
        })
        .collect();
    Texture { size, data }
}

/// The garment texture in its UV space (a UV unit is ~1.3 m of garment): a red shirt with a
/// grid of dots over `print`'s ground (stripes, or a four-colour patchwork whose colour is the
/// sign pattern of two independent noises, so its edges run in every direction).
pub fn garment_texture(size: usize, print: GarmentPrint) -> Texture {
    let data = (0..size * size)
        .map(|i| {
            let p = Vec2::new((i % size) as f32 + 0.5, (i / size) as f32 + 0.5) / size as f32;
            let tone = 0.92 + 0.16 * value_noise(p * 16.0, 5);
            let red = Vec3::new(0.72, 0.16, 0.14) * tone;
            let cream = Vec3::new(0.92, 0.92, 0.9);
            let cell = (p * 20.0).fract() - Vec2::splat(0.5);
            if cell.length() < 0.2 {
                return Vec3::new(0.95, 0.85, 0.2);
            }
            match print {
                GarmentPrint::Stripes if (p.y * 40.0).fract() < 0.22 => cream,
                GarmentPrint::Stripes => red,
                GarmentPrint::Patchwork => {
                    match (value_noise(p * 22.0, 21) > 0.5, value_noise(p * 22.0 + Vec2::splat(7.3), 37) > 0.5) {
                        (false, false) => red,
                        (false, true) => cream,
                        (true, false) => Vec3::new(0.12, 0.16, 0.35) * tone,
                        (true, true) => Vec3::new(0.2, 0.45, 0.25) * tone,
                    }
                }
            }
        })
        .collect();
    Texture { size, data }
}

/// Names of the per-pixel labels of the capture's segmentation images.
pub fn capture_labels() -> BTreeMap<u8, &'static str> {
    BTreeMap::from([
        (0, "background"),
        (1, "upper_clothing"),
        (2, "skin"),
        (3, "lower_clothing"),
        (4, "head"),
        (5, "hand_left"),
        (6, "hand_right"),
        (7, "foot_left"),
        (8, "foot_right"),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Share of neighbouring texel pairs along x (`dx`) or y whose colours differ by more than
    /// the tone noise, neither of them a dot.
    fn edges(t: &Texture, dx: bool) -> f64 {
        let dot = Vec3::new(0.95, 0.85, 0.2);
        let s = t.size;
        let (mut n, mut changed) = (0, 0);
        for y in 0..s - 1 {
            for x in 0..s - 1 {
                let a = t.data[y * s + x];
                let b = if dx { t.data[y * s + x + 1] } else { t.data[(y + 1) * s + x] };
                if a == dot || b == dot {
                    continue;
                }
                n += 1;
                changed += ((a - b).length() > 0.2) as usize;
            }
        }
        changed as f64 / n as f64
    }

    #[test]
    fn stripes_change_along_v_only_and_the_patchwork_along_both() {
        let stripes = garment_texture(256, GarmentPrint::Stripes);
        let patchwork = garment_texture(256, GarmentPrint::Patchwork);
        assert_eq!(edges(&stripes, true), 0.0);
        assert!(edges(&stripes, false) > 0.1, "{}", edges(&stripes, false));
        for dx in [true, false] {
            let e = edges(&patchwork, dx);
            assert!(e > 0.02 && e < 0.3, "patchwork edges along {}: {e}", if dx { "x" } else { "y" });
        }
        // All four ground colours appear, none dominating.
        let red = patchwork.data.iter().filter(|c| c.x > 0.5 && c.y < 0.3).count() as f64 / (256.0 * 256.0);
        assert!(red > 0.1 && red < 0.5, "red share {red}");
    }
}

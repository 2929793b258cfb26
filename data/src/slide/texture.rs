//! Planar RGB textures: blur (separable Gaussian, masked) and bilinear sampling.

use geometry::Vec2;

/// A planar RGB texture (0–1) with the texels that hold a colour.
#[derive(Clone, Debug)]
pub struct Texture {
    pub size: usize,
    pub rgb: Vec<f32>,
    pub valid: Vec<bool>,
}

impl Texture {
    /// From planar sums (0–255) and per-texel view counts, as `unwrap` returns them.
    pub fn from_sums(size: usize, sum: &[f32], count: &[f32]) -> Texture {
        let n = size * size;
        let rgb = (0..3 * n).map(|i| sum[i] / count[i % n].max(1.0) / 255.0).collect();
        Texture { size, rgb, valid: count.iter().map(|&c| c > 0.0).collect() }
    }

    /// As an 8-bit RGB image (row 0 at the top, as the texture's texels), black where unseen.
    pub fn to_image(&self) -> crate::image::Image8 {
        let n = self.size * self.size;
        let mut im = crate::image::Image8::new(self.size, self.size, 3);
        for i in (0..n).filter(|&i| self.valid[i]) {
            (0..3).for_each(|c| im.data[i * 3 + c] = (self.rgb[c * n + i] * 255.0).round().clamp(0.0, 255.0) as u8);
        }
        im
    }

    /// Normalised Gaussian blur at σ (texels; 0 = none) minus, when `highpass` > 0, the same at
    /// σ = `highpass`; valid where the texture was.
    pub(super) fn filtered(&self, sigma: f32, highpass: f32) -> Texture {
        let mut rgb = blur(self, sigma);
        if highpass > 0.0 {
            rgb.iter_mut().zip(blur(self, highpass)).for_each(|(a, b)| *a -= b);
        }
        Texture { size: self.size, rgb, valid: self.valid.clone() }
    }
}

/// Normalised convolution of the valid texels with a Gaussian of σ texels (separable).
fn blur(t: &Texture, sigma: f32) -> Vec<f32> {
    let (s, n) = (t.size, t.size * t.size);
    if sigma <= 0.0 {
        return t.rgb.iter().enumerate().map(|(i, &v)| if t.valid[i % n] { v } else { 0.0 }).collect();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-r..=r).map(|k| (-(k * k) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; n];
        for y in 0..s {
            for x in 0..s {
                let mut acc = 0.0;
                for (j, w) in kernel.iter().enumerate() {
                    let o = j as isize - r;
                    let (xx, yy) = if horizontal { (x as isize + o, y as isize) } else { (x as isize, y as isize + o) };
                    if xx >= 0 && yy >= 0 && (xx as usize) < s && (yy as usize) < s {
                        acc += w * src[yy as usize * s + xx as usize];
                    }
                }
                out[y * s + x] = acc;
            }
        }
        out
    };
    let mask: Vec<f32> = t.valid.iter().map(|&v| v as u8 as f32).collect();
    let weight = pass(&pass(&mask, true), false);
    let mut out = vec![0.0f32; 3 * n];
    for c in 0..3 {
        let plane: Vec<f32> = (0..n).map(|i| t.rgb[c * n + i] * mask[i]).collect();
        let b = pass(&pass(&plane, true), false);
        for i in 0..n {
            out[c * n + i] = if weight[i] > 1e-6 { b[i] / weight[i] } else { 0.0 };
        }
    }
    out
}

/// A filtered reference with its gradients, sampled bilinearly in texel-centre coordinates
/// (texel (x, y)'s centre at (x, y), y down).
pub(super) struct Sampler {
    size: usize,
    value: Vec<f32>,
    grad: [Vec<f32>; 2],
    /// Texels whose value and central-difference gradient exist.
    ok: Vec<bool>,
}

impl Sampler {
    pub(super) fn new(t: &Texture) -> Sampler {
        let (s, n) = (t.size, t.size * t.size);
        let (mut gx, mut gy, mut ok) = (vec![0.0; 3 * n], vec![0.0; 3 * n], vec![false; n]);
        for y in 1..s.saturating_sub(1) {
            for x in 1..s - 1 {
                let i = y * s + x;
                if !(t.valid[i] && t.valid[i - 1] && t.valid[i + 1] && t.valid[i - s] && t.valid[i + s]) {
                    continue;
                }
                ok[i] = true;
                for c in 0..3 {
                    gx[c * n + i] = (t.rgb[c * n + i + 1] - t.rgb[c * n + i - 1]) / 2.0;
                    gy[c * n + i] = (t.rgb[c * n + i + s] - t.rgb[c * n + i - s]) / 2.0;
                }
            }
        }
        Sampler { size: s, value: t.rgb.clone(), grad: [gx, gy], ok }
    }

    /// Value and gradient per channel at `q`, if its four texels are usable.
    pub(super) fn sample(&self, q: Vec2) -> Option<[(f32, Vec2); 3]> {
        let (x0, y0) = (q.x.floor(), q.y.floor());
        if !(x0 >= 0.0 && y0 >= 0.0 && (x0 as usize) + 1 < self.size && (y0 as usize) + 1 < self.size) {
            return None;
        }
        let (fx, fy) = (q.x - x0, q.y - y0);
        let (s, n) = (self.size, self.size * self.size);
        let i = y0 as usize * s + x0 as usize;
        let corners =
            [(i, (1.0 - fx) * (1.0 - fy)), (i + 1, fx * (1.0 - fy)), (i + s, (1.0 - fx) * fy), (i + s + 1, fx * fy)];
        if corners.iter().any(|&(j, _)| !self.ok[j]) {
            return None;
        }
        let mut out = [(0.0, Vec2::ZERO); 3];
        for (c, o) in out.iter_mut().enumerate() {
            for &(j, w) in &corners {
                o.0 += w * self.value[c * n + j];
                o.1 += w * Vec2::new(self.grad[0][c * n + j], self.grad[1][c * n + j]);
            }
        }
        Some(out)
    }
}

/// `t` where it holds a colour, `fallback` elsewhere.
pub(super) fn with_fallback(t: &Texture, fallback: &Texture) -> Texture {
    let n = t.size * t.size;
    let mut out = fallback.clone();
    for i in (0..n).filter(|&i| t.valid[i]) {
        (0..3).for_each(|c| out.rgb[c * n + i] = t.rgb[c * n + i]);
        out.valid[i] = true;
    }
    out
}

/// The mean of textures over the frames that saw each texel.
pub fn mean_of(textures: &[Texture]) -> Texture {
    let size = textures[0].size;
    let n = size * size;
    let (mut sum, mut count) = (vec![0.0f32; 3 * n], vec![0.0f32; n]);
    for t in textures {
        for i in (0..n).filter(|&i| t.valid[i]) {
            (0..3).for_each(|c| sum[c * n + i] += t.rgb[c * n + i] * 255.0);
            count[i] += 1.0;
        }
    }
    Texture::from_sums(size, &sum, &count)
}

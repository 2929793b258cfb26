//! Image metrics of a render against a captured photo, inside a mask: PSNR and SSIM (Wang et al.
//! 2004) with scikit-image's conventions, so that numbers compare with the literature's:
//! Gaussian window σ = 1.5 truncated at 3.5 σ (11 taps), `C1 = (0.01 L)²`, `C2 = (0.03 L)²` with
//! `L = 255`, population (not sample) covariances, half-sample-symmetric ("reflect") borders, one
//! SSIM map per channel. `skimage.metrics.structural_similarity(a, b, channel_axis=2,
//! gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=255)` is the mean of
//! that map over the image cropped by 5 pixels; [`ssim`] here averages it over the mask instead.

/// An 8-bit RGB image as f64 planes, `[3][H·W]`.
fn planes(rgb: &[u8], n: usize) -> [Vec<f64>; 3] {
    [0, 1, 2].map(|k| (0..n).map(|i| rgb[3 * i + k] as f64).collect())
}

/// Peak signal-to-noise ratio (dB, peak 255) over the pixels where `mask` is set, all three
/// channels; `+inf` for identical images, NaN for an empty mask.
pub fn psnr(a: &[u8], b: &[u8], mask: &[bool]) -> f64 {
    assert_eq!(a.len(), b.len(), "psnr: images differ in size");
    assert_eq!(a.len(), 3 * mask.len(), "psnr: mask does not fit the images");
    let (mut se, mut n) = (0.0, 0usize);
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        for k in 0..3 {
            let d = a[3 * i + k] as f64 - b[3 * i + k] as f64;
            se += d * d;
        }
        n += 3;
    }
    if n == 0 {
        return f64::NAN;
    }
    10.0 * (255.0f64 * 255.0 / (se / n as f64)).log10()
}

const SIGMA: f64 = 1.5;
const RADIUS: usize = 5;

fn kernel() -> [f64; 2 * RADIUS + 1] {
    let mut k = [0.0; 2 * RADIUS + 1];
    for (i, v) in k.iter_mut().enumerate() {
        let x = i as f64 - RADIUS as f64;
        *v = (-x * x / (2.0 * SIGMA * SIGMA)).exp();
    }
    let s: f64 = k.iter().sum();
    k.map(|v| v / s)
}

/// Half-sample-symmetric index: `… b a | a b c … | c b …`.
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let period = 2 * n;
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - 1 - m }) as usize
}

/// Per position along an axis of length `n`, the reflected indices of its window.
fn taps(n: usize) -> Vec<[usize; 2 * RADIUS + 1]> {
    (0..n).map(|i| std::array::from_fn(|d| reflect(i as isize + d as isize - RADIUS as isize, n))).collect()
}

/// Separable Gaussian blur of a `w × h` plane.
fn blur(x: &[f64], w: usize, h: usize) -> Vec<f64> {
    let k = kernel();
    let (tx, ty) = (taps(w), taps(h));
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        let row = &x[y * w..(y + 1) * w];
        for (xx, t) in tx.iter().enumerate() {
            let mut acc = 0.0;
            for d in 0..k.len() {
                acc += k[d] * row[t[d]];
            }
            tmp[y * w + xx] = acc;
        }
    }
    let mut out = vec![0.0; w * h];
    for (y, t) in ty.iter().enumerate() {
        for d in 0..k.len() {
            let (kd, src) = (k[d], &tmp[t[d] * w..(t[d] + 1) * w]);
            for (o, s) in out[y * w..(y + 1) * w].iter_mut().zip(src) {
                *o += kd * s;
            }
        }
    }
    out
}

/// The SSIM map of two `w × h` RGB images, `[H·W]`, averaged over the channels.
pub fn ssim_map(a: &[u8], b: &[u8], w: usize, h: usize) -> Vec<f64> {
    assert_eq!(a.len(), 3 * w * h, "ssim: image a is not {w} × {h} RGB");
    assert_eq!(b.len(), 3 * w * h, "ssim: image b is not {w} × {h} RGB");
    let (c1, c2) = ((0.01f64 * 255.0).powi(2), (0.03f64 * 255.0).powi(2));
    let (pa, pb) = (planes(a, w * h), planes(b, w * h));
    let mut map = vec![0.0; w * h];
    for k in 0..3 {
        let (x, y) = (&pa[k], &pb[k]);
        let prod = |f: &dyn Fn(usize) -> f64| blur(&(0..w * h).map(f).collect::<Vec<_>>(), w, h);
        let (ux, uy) = (blur(x, w, h), blur(y, w, h));
        let uxx = prod(&|i| x[i] * x[i]);
        let uyy = prod(&|i| y[i] * y[i]);
        let uxy = prod(&|i| x[i] * y[i]);
        for i in 0..w * h {
            let (vx, vy, vxy) = (uxx[i] - ux[i] * ux[i], uyy[i] - uy[i] * uy[i], uxy[i] - ux[i] * uy[i]);
            let s = ((2.0 * ux[i] * uy[i] + c1) * (2.0 * vxy + c2))
                / ((ux[i] * ux[i] + uy[i] * uy[i] + c1) * (vx + vy + c2));
            map[i] += s / 3.0;
        }
    }
    map
}

/// Mean SSIM over the pixels where `mask` is set (NaN for an empty mask).
pub fn ssim(a: &[u8], b: &[u8], w: usize, h: usize, mask: &[bool]) -> f64 {
    assert_eq!(mask.len(), w * h, "ssim: mask does not fit the images");
    let map = ssim_map(a, b, w, h);
    let (s, n) = map.iter().zip(mask).filter(|(_, m)| **m).fold((0.0, 0usize), |(s, n), (v, _)| (s + v, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic test images: a smooth pattern and a noisy, shifted copy.
    fn pair(w: usize, h: usize) -> (Vec<u8>, Vec<u8>) {
        let mut a = vec![0u8; 3 * w * h];
        let mut b = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                for k in 0..3 {
                    let i = 3 * (y * w + x) + k;
                    let v = 128.0 + 90.0 * ((x as f64 * 0.3 + k as f64).sin() * (y as f64 * 0.2).cos());
                    a[i] = v.round() as u8;
                    let noise = ((i * 7919) % 41) as f64 - 20.0;
                    b[i] = (v + noise + 10.0).clamp(0.0, 255.0).round() as u8;
                }
            }
        }
        (a, b)
    }

    #[test]
    fn psnr_of_a_constant_offset() {
        let a = vec![100u8; 3 * 12];
        let b = vec![110u8; 3 * 12];
        let mask = vec![true; 12];
        assert!((psnr(&a, &b, &mask) - 10.0 * (255.0f64.powi(2) / 100.0).log10()).abs() < 1e-12);
        assert_eq!(psnr(&a, &a, &mask), f64::INFINITY);
        // Pixels outside the mask do not count.
        let mut c = a.clone();
        c[0] = 0;
        let mut m = mask.clone();
        m[0] = false;
        assert_eq!(psnr(&a, &c, &m), f64::INFINITY);
    }

    #[test]
    fn ssim_of_constant_images_is_the_luminance_term() {
        // No variance: SSIM = (2ab + C1) / (a² + b² + C1) everywhere.
        let (w, h) = (16, 16);
        let a = vec![80u8; 3 * w * h];
        let b = vec![120u8; 3 * w * h];
        let c1 = (0.01f64 * 255.0).powi(2);
        let expected = (2.0 * 80.0 * 120.0 + c1) / (80.0f64 * 80.0 + 120.0 * 120.0 + c1);
        let s = ssim(&a, &b, w, h, &vec![true; w * h]);
        assert!((s - expected).abs() < 1e-12, "{s} vs {expected}");
        assert!((ssim(&a, &a, w, h, &vec![true; w * h]) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ssim_matches_scikit_image() {
        // Reference: scikit-image 0.25 on the same images (scripts/ssim_reference.py):
        // structural_similarity(a, b, channel_axis=2, gaussian_weights=True, sigma=1.5,
        // use_sample_covariance=False, data_range=255), i.e. the map cropped by 5 pixels.
        let (w, h) = (40, 30);
        let (a, b) = pair(w, h);
        let map = ssim_map(&a, &b, w, h);
        let crop: Vec<f64> =
            (5..h - 5).flat_map(|y| (5..w - 5).map(move |x| (x, y))).map(|(x, y)| map[y * w + x]).collect();
        let mean = crop.iter().sum::<f64>() / crop.len() as f64;
        println!("mean SSIM (cropped) {mean:.10}");
        assert!((mean - SKIMAGE_REFERENCE).abs() < 1e-6, "{mean} vs scikit-image {SKIMAGE_REFERENCE}");
    }

    const SKIMAGE_REFERENCE: f64 = 0.858407961852;
}

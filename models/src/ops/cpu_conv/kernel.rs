//! The CPU kernels of the fused convolution, on plain `f32` slices (NCHW, contiguous):
//! `y = act(conv(x, W) + bias)` with an untied bias `[Co, Ho, Wo]` and `act` a LeakyReLU of
//! slope `slope` (`slope = 1` is the identity), and its backward. Each (sample, group) pair is
//! one task for rayon, worked through in bands of output rows whose im2col columns stay in the
//! L2 cache: forward, one GEMM per band (the `gemm` crate, as Flex's matmul), `[Co/g, C/g·k²] ×
//! [C/g·k², band]`; the weight gradient, SIMD dot products of the output gradient's rows with the
//! columns' rows (`gemm_nt`); the input gradient, for stride 1 a forward convolution of the
//! output gradient with the flipped kernel, else a GEMM and a col2im. 1×1 stride-1 layers use the
//! input itself as the columns. Stride-1 layers copy only the horizontal taps (`im2row`) and run
//! one GEMM per vertical tap on row offsets of that buffer: a `k`-th of im2col's copies. Thin
//! stride-1 layers on wide rows (at most 32 input channels per group, rows of 128 pixels or
//! more) are a direct convolution instead where the CPU has AVX-512 (`cpu_conv/direct.rs`): no
//! column buffer, no GEMM.

use super::direct;
use super::gemm::{gemm_nt, matmul};
pub use super::shape::ConvShape;
use rayon::prelude::*;
use std::cell::RefCell;

/// Multiply-adds the kernels have done since the last [`take_macs`] (forward: one convolution's
/// [`ConvShape::macs`]; backward: that again for each of the input and weight gradients asked
/// for), so a benchmark can put its convolutions' FLOP rate beside the GEMM peak.
static MACS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The multiply-adds counted since the last call (and resets the count).
pub fn take_macs() -> u64 {
    MACS.swap(0, std::sync::atomic::Ordering::Relaxed)
}

fn count_macs(n: u64) {
    MACS.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
}

thread_local! {
    /// Per-thread column buffers (reused between calls: no allocation per task).
    static COLS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    static GRAD_COLS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    static BAND: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

fn with_buffer<R>(
    key: &'static std::thread::LocalKey<RefCell<Vec<f32>>>,
    n: usize,
    f: impl FnOnce(&mut [f32]) -> R,
) -> R {
    key.with(|b| {
        let mut b = b.borrow_mut();
        if b.len() < n {
            b.resize(n, 0.0);
        }
        f(&mut b[..n])
    })
}

/// `n` zeros, written by the rayon pool (a large `vec![0.0; n]` is a single-threaded memset on
/// the calling thread, which runs Burn's graph while the pool waits).
pub(crate) fn zeroed(n: usize) -> Vec<f32> {
    let mut v: Vec<f32> = Vec::with_capacity(n);
    v.spare_capacity_mut()[..n].par_chunks_mut(1 << 15).for_each(|c| {
        for x in c {
            x.write(0.0);
        }
    });
    // SAFETY: the chunks cover the first n elements and every one was written above.
    unsafe { v.set_len(n) };
    v
}

/// `n` values, chunk by chunk in parallel: chunk `i` starts as a copy of `source(i)` (of the
/// chunk's length), then `update(i, chunk)` works on it — no zeroing pass first.
fn par_from<'a>(
    n: usize,
    chunk: usize,
    source: impl Fn(usize) -> &'a [f32] + Sync,
    update: impl Fn(usize, &mut [f32]) + Sync,
) -> Vec<f32> {
    let mut v: Vec<f32> = Vec::with_capacity(n);
    v.spare_capacity_mut()[..n].par_chunks_mut(chunk).enumerate().for_each(|(i, c)| {
        // `write_copy_of_slice` panics unless the source fills the whole chunk.
        update(i, c.write_copy_of_slice(source(i)));
    });
    // SAFETY: the chunks cover the first n elements and each was written in full above.
    unsafe { v.set_len(n) };
    v
}

/// The range of output columns `ox` whose input column `ox·s + dx − p` lies in `[0, w)`.
fn valid_range(s: &ConvShape, dx: usize, wo: usize) -> (usize, usize) {
    let (p, st, w) = (s.padding as isize, s.stride as isize, s.width as isize);
    let off = dx as isize - p;
    // ox·st + off ≥ 0  ⇔  ox ≥ ceil(−off / st);  ox·st + off < w  ⇔  ox < ceil((w − off) / st)
    let lo = if off >= 0 { 0 } else { ((-off) + st - 1) / st };
    let hi = if w - off <= 0 { 0 } else { (w - off + st - 1) / st };
    let lo = (lo.max(0) as usize).min(wo);
    (lo, (hi.max(0) as usize).clamp(lo, wo))
}

/// Output rows per band: the band's columns (`C/g · k²` rows × band pixels) fill about
/// 256 KB, so that they stay in the L2 cache between the im2col and the GEMM.
fn band_rows(s: &ConvShape) -> usize {
    let wo = s.out_width();
    ((65536 / s.rows()).max(wo) / wo).clamp(1, s.out_height())
}

/// One output row's values of horizontal tap `dx` from input row `iy` of a channel's `plane`
/// (zero outside the image; `(lo, hi)`: the output columns whose input column is inside).
fn column_row(s: &ConvShape, plane: &[f32], dst: &mut [f32], iy: isize, dx: usize, (lo, hi): (usize, usize)) {
    let (h, w, st) = (s.height, s.width, s.stride);
    if iy < 0 || iy >= h as isize || lo == hi {
        dst.fill(0.0);
        return;
    }
    let src = &plane[iy as usize * w..(iy as usize + 1) * w];
    dst[..lo].fill(0.0);
    dst[hi..].fill(0.0);
    let start = lo * st + dx - s.padding;
    if st == 1 {
        dst[lo..hi].copy_from_slice(&src[start..start + (hi - lo)]);
    } else {
        for (j, d) in dst[lo..hi].iter_mut().enumerate() {
            *d = src[start + j * st];
        }
    }
}

/// Output rows `oy0..oy1` of one group's input `[C/g, H, W]` → columns
/// `[C/g · k², (oy1 − oy0) · Wo]` (zero outside the image).
fn im2col(s: &ConvShape, x: &[f32], cols: &mut [f32], [oy0, oy1]: [usize; 2]) {
    let (k, h, w, st, p) = (s.kernel, s.height, s.width, s.stride, s.padding);
    let wo = s.out_width();
    let t = (oy1 - oy0) * wo;
    let ranges: Vec<(usize, usize)> = (0..k).map(|dx| valid_range(s, dx, wo)).collect();
    for c in 0..s.cig() {
        let plane = &x[c * h * w..(c + 1) * h * w];
        for dy in 0..k {
            for dx in 0..k {
                let row = &mut cols[((c * k + dy) * k + dx) * t..][..t];
                for oy in oy0..oy1 {
                    let dst = &mut row[(oy - oy0) * wo..(oy - oy0 + 1) * wo];
                    column_row(s, plane, dst, (oy * st + dy) as isize - p as isize, dx, ranges[dx]);
                }
            }
        }
    }
}

/// Whether the layer takes the row-tap path: stride 1 and a kernel wider than 1, so that the `k`
/// vertical taps of a band are the same rows of one buffer at `k` row offsets ([`im2row`]).
fn row_taps(s: &ConvShape) -> bool {
    s.stride == 1 && s.kernel > 1
}

/// Output rows per band on the row-tap path: the buffer (`C/g · k` rows × `band + k − 1` input
/// rows of `Wo`) fills about 256 KB, like [`band_rows`]' columns.
fn tap_band_rows(s: &ConvShape) -> usize {
    let wo = s.out_width();
    ((65536 / (s.cig() * s.kernel)).max(wo) / wo).saturating_sub(s.kernel - 1).clamp(1, s.out_height())
}

/// Bands of output rows on the row-tap path.
fn tap_bands(s: &ConvShape) -> impl Iterator<Item = [usize; 2]> {
    let (ho, br) = (s.out_height(), tap_band_rows(s));
    (0..ho).step_by(br).map(move |oy0| [oy0, (oy0 + br).min(ho)])
}

/// Stride 1: output rows `oy0..oy1` of one group's input `[C/g, H, W]` → the horizontal taps
/// only, `[C/g · k, (oy1 − oy0 + k − 1) · Wo]`: row `(c, dx)` holds input rows
/// `oy0 − p .. oy1 − p + k − 1` shifted by `dx − p` (zero outside the image). The im2col columns
/// of vertical tap `dy` are this buffer from offset `dy · Wo` on (a third of the copies at 3×3).
fn im2row(s: &ConvShape, x: &[f32], buf: &mut [f32], [oy0, oy1]: [usize; 2]) {
    let (k, h, w, p) = (s.kernel, s.height, s.width, s.padding);
    let wo = s.out_width();
    let rows = oy1 - oy0 + k - 1;
    let t = rows * wo;
    let ranges: Vec<(usize, usize)> = (0..k).map(|dx| valid_range(s, dx, wo)).collect();
    for c in 0..s.cig() {
        let plane = &x[c * h * w..(c + 1) * h * w];
        for dx in 0..k {
            let row = &mut buf[(c * k + dx) * t..][..t];
            for r in 0..rows {
                column_row(s, plane, &mut row[r * wo..(r + 1) * wo], (oy0 + r) as isize - p as isize, dx, ranges[dx]);
            }
        }
    }
}

/// The weight `[Co, C/g, k, k]` regrouped by vertical tap for [`im2row`]'s buffer:
/// `[k, Co, C/g · k]`, entry `(dy, o, c · k + dx)`.
fn by_vertical_tap(s: &ConvShape, w: &[f32]) -> Vec<f32> {
    let (k, co, cig) = (s.kernel, s.out_channels, s.cig());
    let mut out = vec![0.0f32; w.len()];
    for o in 0..co {
        for c in 0..cig {
            for dy in 0..k {
                for dx in 0..k {
                    out[((dy * co + o) * cig + c) * k + dx] = w[((o * cig + c) * k + dy) * k + dx];
                }
            }
        }
    }
    out
}

/// Adjoint of [`im2col`]: the columns of output rows `oy0..oy1` summed into one group's
/// `[C/g, H, W]`.
fn col2im(s: &ConvShape, cols: &[f32], x: &mut [f32], [oy0, oy1]: [usize; 2]) {
    let (k, h, w, st, p) = (s.kernel, s.height, s.width, s.stride, s.padding);
    let wo = s.out_width();
    let t = (oy1 - oy0) * wo;
    let ranges: Vec<(usize, usize)> = (0..k).map(|dx| valid_range(s, dx, wo)).collect();
    for c in 0..s.cig() {
        let plane = &mut x[c * h * w..(c + 1) * h * w];
        for dy in 0..k {
            for dx in 0..k {
                let row = &cols[((c * k + dy) * k + dx) * t..][..t];
                let (lo, hi) = ranges[dx];
                if lo == hi {
                    continue;
                }
                for oy in oy0..oy1 {
                    let iy = (oy * st + dy) as isize - p as isize;
                    if iy < 0 || iy >= h as isize {
                        continue;
                    }
                    let src = &row[(oy - oy0) * wo + lo..(oy - oy0) * wo + hi];
                    let dst = &mut plane[iy as usize * w..(iy as usize + 1) * w];
                    let start = lo * st + dx - p;
                    if st == 1 {
                        for (d, v) in dst[start..start + (hi - lo)].iter_mut().zip(src) {
                            *d += v;
                        }
                    } else {
                        for (j, v) in src.iter().enumerate() {
                            dst[start + j * st] += v;
                        }
                    }
                }
            }
        }
    }
}

/// Bands of output rows `[oy0, oy1)` covering the output.
fn bands(s: &ConvShape) -> impl Iterator<Item = [usize; 2]> {
    let (ho, br) = (s.out_height(), band_rows(s));
    (0..ho).step_by(br).map(move |oy0| [oy0, (oy0 + br).min(ho)])
}

/// `act(conv(x, w) + bias)`: `x [B, C, H, W]`, `w [Co, C/g, k, k]`, `bias [Co, Ho, Wo]` →
/// `[B, Co, Ho, Wo]`.
pub fn forward(s: &ConvShape, x: &[f32], w: &[f32], bias: &[f32], slope: f32) -> Vec<f32> {
    forward_with(s, x, w, Some(bias), slope)
}

/// [`forward`], the bias optional (`None`: zero).
fn forward_with(s: &ConvShape, x: &[f32], w: &[f32], bias: Option<&[f32]>, slope: f32) -> Vec<f32> {
    let (n, cog, rows, cig) = (s.n(), s.cog(), s.rows(), s.cig());
    let (g, hw, wo) = (s.groups, s.height * s.width, s.out_width());
    assert_eq!(x.len(), s.batch * s.channels * hw, "cpu_conv: input size");
    assert_eq!(w.len(), s.out_channels * rows, "cpu_conv: weight size");
    assert!(bias.is_none_or(|b| b.len() == s.out_channels * n), "cpu_conv: bias size");
    count_macs(s.macs());
    if direct::applies(s) {
        let wt: Vec<Vec<f32>> = (0..g).map(|gi| direct::by_tap(s, &w[gi * cog * rows..][..cog * rows])).collect();
        return direct::forward(s, x, &wt, bias, slope);
    }
    let zeros;
    let bias = match bias {
        Some(b) => b,
        None => {
            zeros = vec![0.0f32; s.out_channels * n];
            &zeros
        }
    };
    let wd = row_taps(s).then(|| by_vertical_tap(s, w));
    let bias_of = |t: usize| &bias[(t % g) * cog * n..][..cog * n];
    par_from(s.batch * s.out_channels * n, cog * n, bias_of, |t, dst| {
        let (b, gi) = (t / g, t % g);
        let xg = &x[(b * s.channels + gi * cig) * hw..][..cig * hw];
        let wg = &w[gi * cog * rows..][..cog * rows];
        if s.identity_cols() {
            matmul([cog, n, rows], dst, n, true, wg, [rows, 1], xg, [n, 1]);
        } else if let Some(wd) = wd.as_deref() {
            // One GEMM per vertical tap: [Co/g, C/g·k] × the buffer's rows from dy·Wo.
            let kr = cig * s.kernel;
            with_buffer(&COLS, kr * (tap_band_rows(s) + s.kernel - 1) * wo, |buf| {
                for [oy0, oy1] in tap_bands(s) {
                    let (px, t) = ((oy1 - oy0) * wo, (oy1 - oy0 + s.kernel - 1) * wo);
                    im2row(s, xg, buf, [oy0, oy1]);
                    for dy in 0..s.kernel {
                        let a = &wd[(dy * s.out_channels + gi * cog) * kr..][..cog * kr];
                        matmul([cog, px, kr], &mut dst[oy0 * wo..], n, true, a, [kr, 1], &buf[dy * wo..], [t, 1]);
                    }
                }
            });
        } else {
            with_buffer(&COLS, rows * band_rows(s) * wo, |cols| {
                for [oy0, oy1] in bands(s) {
                    let px = (oy1 - oy0) * wo;
                    im2col(s, xg, cols, [oy0, oy1]);
                    matmul([cog, px, rows], &mut dst[oy0 * wo..], n, true, wg, [rows, 1], cols, [px, 1]);
                }
            });
        }
        if slope != 1.0 {
            // Branch-free (the signs are data: a branch per value mispredicts), so it vectorises.
            for v in dst.iter_mut() {
                *v *= if *v < 0.0 { slope } else { 1.0 };
            }
        }
    })
}

/// Gradients of [`forward`]'s inputs (`None` where not asked for).
#[derive(Debug, Default)]
pub struct ConvGrads {
    /// Gradient of the input `x`, `[B, C, H, W]`.
    pub x: Option<Vec<f32>>,
    /// Gradient of the weight `W`, `[Co, C / groups, k, k]`.
    pub weight: Option<Vec<f32>>,
    /// Gradient of the untied bias, `[Co, Ho, Wo]`.
    pub bias: Option<Vec<f32>>,
}

/// Backward of [`forward`] given its output `out` (the activation's slope is read off the
/// output's sign, as `slope > 0`) and the output gradient; `need` = (x, weight, bias).
///
/// One function (~130 lines): the three gradients share each band's im2col columns, so they are
/// computed in one pass per (sample, group) task.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    s: &ConvShape,
    x: &[f32],
    w: &[f32],
    out: &[f32],
    grad_out: &[f32],
    slope: f32,
    [need_x, need_w, need_b]: [bool; 3],
) -> ConvGrads {
    let (n, cog, rows, cig) = (s.n(), s.cog(), s.rows(), s.cig());
    let (g, hw, co, wo) = (s.groups, s.height * s.width, s.out_channels, s.out_width());
    assert!(slope > 0.0, "cpu_conv: the backward reads the activation off the output's sign");
    count_macs(s.macs() * (need_x as u64 + need_w as u64));
    assert_eq!(out.len(), s.batch * co * n);
    assert_eq!(grad_out.len(), out.len());
    // Gradient before the activation.
    let gp = par_from(
        grad_out.len(),
        n,
        |i| &grad_out[i * n..][..n],
        |i, gc| {
            for (gv, &ov) in gc.iter_mut().zip(&out[i * n..][..n]) {
                *gv *= if ov <= 0.0 { slope } else { 1.0 };
            }
        },
    );
    let bias = need_b.then(|| {
        let mut gb = zeroed(co * n);
        gb.par_chunks_mut(n).enumerate().for_each(|(c, dst)| {
            for b in 0..s.batch {
                for (d, v) in dst.iter_mut().zip(&gp[(b * co + c) * n..][..n]) {
                    *d += v;
                }
            }
        });
        gb
    });
    if !need_x && !need_w {
        return ConvGrads { x: None, weight: None, bias };
    }
    // Stride 1 (not 1×1): the input gradient is itself a convolution, of the pre-activation
    // gradient with the flipped, transposed kernel (padding k − 1 − p), which the forward kernel
    // computes with a deeper GEMM (Co/g · k² instead of Co/g) and no col2im.
    let as_conv = need_x && s.stride == 1 && !s.identity_cols() && 2 * s.padding + 1 == s.kernel;
    let mut gx = (need_x && !as_conv).then(|| zeroed(s.batch * s.channels * hw));
    if as_conv {
        let k2 = s.kernel * s.kernel;
        let mut wt = vec![0.0f32; s.channels * cog * k2];
        for gi in 0..g {
            for o in 0..cog {
                for c in 0..cig {
                    for t in 0..k2 {
                        wt[((gi * cig + c) * cog + o) * k2 + k2 - 1 - t] = w[((gi * cog + o) * cig + c) * k2 + t];
                    }
                }
            }
        }
        let st = ConvShape::new(
            [s.batch, co, s.out_height(), wo],
            [s.channels, cog, s.kernel, s.kernel],
            1,
            s.kernel - 1 - s.padding,
            g,
        );
        gx = Some(forward_with(&st, &gp, &wt, None, 1.0));
    }
    let need_x = need_x && !as_conv;
    let gp = &gp;
    // One task per (sample, group): its weight-gradient part, and its slice of the input
    // gradient, band by band of output rows.
    let task = |t: usize, mut gxg: Option<&mut [f32]>| -> Option<Vec<f32>> {
        let (b, gi) = (t / g, t % g);
        let xg = &x[(b * s.channels + gi * cig) * hw..][..cig * hw];
        let wg = &w[gi * cog * rows..][..cog * rows];
        let gpg = &gp[(b * co + gi * cog) * n..][..cog * n];
        let mut gw = need_w.then(|| vec![0.0f32; cog * rows]);
        if s.identity_cols() {
            if let Some(gw) = gw.as_mut() {
                gemm_nt([cog, rows, n], gpg, n, xg, n, gw);
            }
            if let Some(gxg) = gxg {
                // Wᵀ [rows, Co/g] × gp [Co/g, N]
                matmul([rows, n, cog], gxg, n, false, wg, [1, rows], gpg, [n, 1]);
            }
            return gw;
        }
        if let (false, Some(gw)) = (need_x, gw.as_mut().filter(|_| direct::weight_applies(s))) {
            direct::weight_gradient(s, xg, gpg, gw);
            return Some(std::mem::take(gw));
        }
        if let (false, Some(gw)) = (need_x, gw.as_mut().filter(|_| row_taps(s))) {
            // Stride 1, the weight gradient only: per vertical tap dy, [Co/g, px] × the row-tap
            // buffer's rows from dy·Wo (transposed), into `[k, Co/g, C/g·k]`.
            let (k, kr) = (s.kernel, cig * s.kernel);
            let mut gd = vec![0.0f32; k * cog * kr];
            with_buffer(&COLS, kr * (tap_band_rows(s) + k - 1) * wo, |buf| {
                for [oy0, oy1] in tap_bands(s) {
                    let (px, t) = ((oy1 - oy0) * wo, (oy1 - oy0 + k - 1) * wo);
                    im2row(s, xg, buf, [oy0, oy1]);
                    with_buffer(&BAND, cog * px, |a| {
                        for (o, dst) in a.chunks_exact_mut(px).enumerate() {
                            dst.copy_from_slice(&gpg[oy0 * wo + o * n..][..px]);
                        }
                        for (dy, gdy) in gd.chunks_exact_mut(cog * kr).enumerate() {
                            gemm_nt([cog, kr, px], a, px, &buf[dy * wo..], t, gdy);
                        }
                    });
                }
            });
            for o in 0..cog {
                for c in 0..cig {
                    for dy in 0..k {
                        for dx in 0..k {
                            gw[((o * cig + c) * k + dy) * k + dx] = gd[((dy * cog + o) * cig + c) * k + dx];
                        }
                    }
                }
            }
            return Some(std::mem::take(gw));
        }
        let cap = rows * band_rows(s) * wo;
        with_buffer(&COLS, cap, |cols| {
            with_buffer(&GRAD_COLS, cap, |tmp| {
                for [oy0, oy1] in bands(s) {
                    let px = (oy1 - oy0) * wo;
                    let gband = &gpg[oy0 * wo..];
                    if let Some(gw) = gw.as_mut() {
                        // [Co/g, px] × colsᵀ [px, rows]; the band's output gradient, whose rows
                        // lie N floats apart, copied contiguous first (a 10 % faster step).
                        im2col(s, xg, cols, [oy0, oy1]);
                        with_buffer(&BAND, cog * px, |a| {
                            for (o, dst) in a.chunks_exact_mut(px).enumerate() {
                                dst.copy_from_slice(&gband[o * n..][..px]);
                            }
                            gemm_nt([cog, rows, px], a, px, cols, px, gw);
                        });
                    }
                    if let Some(gxg) = gxg.as_deref_mut() {
                        // Wᵀ [rows, Co/g] × gp [Co/g, px]: the band's columns' gradient.
                        matmul([rows, px, cog], tmp, px, false, wg, [1, rows], gband, [n, 1]);
                        col2im(s, tmp, gxg, [oy0, oy1]);
                    }
                }
            })
        });
        gw
    };
    let parts: Vec<Option<Vec<f32>>> = match gx.as_mut().filter(|_| need_x) {
        Some(gx) => gx.par_chunks_mut(cig * hw).enumerate().map(|(t, gxg)| task(t, Some(gxg))).collect(),
        None if need_w => (0..s.batch * g).into_par_iter().map(|t| task(t, None)).collect(),
        None => Vec::new(),
    };
    let weight = need_w.then(|| {
        let mut gw = vec![0.0f32; co * rows];
        for (t, part) in parts.iter().enumerate() {
            let dst = &mut gw[(t % g) * cog * rows..][..cog * rows];
            for (d, v) in dst.iter_mut().zip(part.as_ref().expect("weight part")) {
                *d += v;
            }
        }
        gw
    });
    ConvGrads { x: gx, weight, bias }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::cpu_conv::gemm::{gemm_nt_body, simd_gemm_nt_kernels};

    /// Deterministic values in [−1, 1) (a xorshift; the other Flex kernels' tests use it too).
    pub(crate) fn vals(n: usize, seed: u32) -> Vec<f32> {
        let mut z = seed.wrapping_mul(2654435761).wrapping_add(1);
        (0..n)
            .map(|_| {
                z ^= z << 13;
                z ^= z >> 17;
                z ^= z << 5;
                (z as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// The convolution as its definition: a sum over channels of the group and kernel taps.
    pub(crate) fn definition(s: &ConvShape, x: &[f32], w: &[f32], bias: &[f32], slope: f32) -> Vec<f32> {
        let (ho, wo, k, cig, cog) = (s.out_height(), s.out_width(), s.kernel, s.cig(), s.cog());
        let mut out = vec![0.0; s.batch * s.out_channels * ho * wo];
        for b in 0..s.batch {
            for o in 0..s.out_channels {
                let gi = o / cog;
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut acc = bias[(o * ho + oy) * wo + ox] as f64;
                        for c in 0..cig {
                            for dy in 0..k {
                                for dx in 0..k {
                                    let iy = (oy * s.stride + dy) as isize - s.padding as isize;
                                    let ix = (ox * s.stride + dx) as isize - s.padding as isize;
                                    if iy < 0 || ix < 0 || iy >= s.height as isize || ix >= s.width as isize {
                                        continue;
                                    }
                                    let xv = x[((b * s.channels + gi * cig + c) * s.height + iy as usize) * s.width
                                        + ix as usize];
                                    acc += (xv * w[((o * cig + c) * k + dy) * k + dx]) as f64;
                                }
                            }
                        }
                        let v = acc as f32;
                        out[((b * s.out_channels + o) * ho + oy) * wo + ox] = if v < 0.0 { v * slope } else { v };
                    }
                }
            }
        }
        out
    }

    #[test]
    fn multiply_adds_are_counted_per_output_tap() {
        // 2 samples, 6 channels in 2 groups, 4 outputs, 3×3, padding 1 on 5×5: every output
        // pixel of every output channel sums 3 channels × 9 taps.
        assert_eq!(ConvShape::new([2, 6, 5, 5], [4, 3, 3, 3], 1, 1, 2).macs(), 2 * 4 * 27 * 25);
        // Stride 2 without padding: 2×2 output pixels.
        assert_eq!(ConvShape::new([1, 1, 5, 5], [1, 1, 3, 3], 2, 0, 1).macs(), 9 * 4);
    }

    #[test]
    fn forward_equals_the_definition() {
        // (x dims, w dims, stride, padding, groups): odd and even sizes, strides, 1×1, groups.
        let cases = [
            ([2, 3, 7, 7], [4, 3, 3, 3], 1, 1, 1),
            ([1, 4, 8, 8], [6, 2, 3, 3], 2, 1, 2),
            ([2, 6, 5, 5], [3, 6, 1, 1], 1, 0, 1),
            ([2, 4, 6, 6], [4, 2, 1, 1], 2, 0, 2),
            ([1, 2, 9, 9], [2, 2, 5, 5], 2, 2, 1),
        ];
        for (i, (xd, wd, st, p, g)) in cases.into_iter().enumerate() {
            let s = ConvShape::new(xd, wd, st, p, g);
            let x = vals(xd.iter().product(), 1 + i as u32);
            let w = vals(wd.iter().product(), 11 + i as u32);
            let bias = vals(s.out_channels * s.n(), 21 + i as u32);
            for slope in [1.0, 0.2] {
                let (a, b) = (forward(&s, &x, &w, &bias, slope), definition(&s, &x, &w, &bias, slope));
                let e = a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
                assert!(e <= 1e-5, "case {i} slope {slope}: {e}");
            }
        }
    }

    /// The weight-gradient product (the dispatching one and every SIMD kernel the CPU has)
    /// against plain dot products, over block edges (m, n not multiples of 3 and 4), column
    /// tails (k mod 8, k mod 16) and two column passes (k > 1024).
    #[test]
    fn gemm_nt_equals_dot_products() {
        let mut kernels = simd_gemm_nt_kernels();
        kernels.push(("dispatch", gemm_nt));
        for (name, kernel) in kernels {
            for [m, n, k] in [[5, 7, 1030], [3, 4, 8], [1, 1, 3], [16, 144, 4096], [9, 6, 37]] {
                let (a, b) = (vals(m * k, 1), vals(n * k, 2));
                let mut fast = vec![0.5; m * n];
                kernel([m, n, k], &a, k, &b, k, &mut fast);
                let mut want = vec![0.5; m * n];
                gemm_nt_body([m, n, k], &a, k, &b, k, &mut want);
                let e = fast.iter().zip(&want).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
                assert!(e <= 1e-5 * (k as f32).sqrt(), "{name} {m}×{n}×{k}: {e}");
            }
        }
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        /// A convolution shape the kernels accept: groups, strides, paddings, 1×1 to 5×5, odd
        /// and even sizes, narrow and wide rows.
        fn shapes() -> impl Strategy<Value = ConvShape> {
            (1usize..=2, 1usize..=3, 1usize..=3, 1usize..=3, prop_oneof![Just(1usize), Just(3), Just(5)], 1usize..=2)
                .prop_flat_map(|(batch, groups, cig, cog, k, stride)| {
                    // Rows of 128 pixels and more take the direct path at stride 1 (AVX-512).
                    (
                        Just((batch, groups, cig, cog, k, stride)),
                        0..=k / 2 + 1,
                        1usize..=11,
                        prop_oneof![1usize..=11, 128usize..=150],
                    )
                })
                .prop_filter_map("too small for the kernel", |((b, g, cig, cog, k, st), p, h, w)| {
                    (h + 2 * p >= k && w + 2 * p >= k)
                        .then(|| ConvShape::new([b, g * cig, h, w], [g * cog, cig, k, k], st, p, g))
                })
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(64))]

            /// Every SIMD `a · bᵀ` against the scalar dot products over random sizes (block
            /// edges, column tails, more than one column pass), row strides and unaligned starts.
            #[test]
            fn gemm_nt_matches_the_scalar_reference(
                m in 0usize..20, n in 0usize..20, k in 0usize..2200,
                pad in (0usize..9, 0usize..9), offset in (0usize..8, 0usize..8), seed in 0u32..1000,
            ) {
                let (lda, ldb) = (k + pad.0, k + pad.1);
                let a = vals(offset.0 + m * lda, seed);
                let b = vals(offset.1 + n * ldb, seed + 1);
                let (a, b) = (&a[offset.0..], &b[offset.1..]);
                let mut want = vals(m * n, seed + 2);
                let start = want.clone();
                gemm_nt_body([m, n, k], a, lda, b, ldb, &mut want);
                for (name, kernel) in simd_gemm_nt_kernels() {
                    let mut fast = start.clone();
                    kernel([m, n, k], a, lda, b, ldb, &mut fast);
                    let e = fast.iter().zip(&want).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
                    prop_assert!(e <= 1e-5 * (k.max(1) as f32).sqrt(), "{name} {m}×{n}×{k} strides {lda}, {ldb}: {e}");
                }
            }

            /// The fused forward against the definition, with and without the LeakyReLU.
            #[test]
            fn forward_matches_the_definition(s in shapes(), seed in 0u32..1000, leaky in any::<bool>()) {
                let x = vals(s.batch * s.channels * s.height * s.width, seed);
                let w = vals(s.out_channels * s.cig() * s.kernel * s.kernel, seed + 1);
                let bias = vals(s.out_channels * s.n(), seed + 2);
                let slope = if leaky { 0.2 } else { 1.0 };
                let (a, b) = (forward(&s, &x, &w, &bias, slope), definition(&s, &x, &w, &bias, slope));
                let e = a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
                prop_assert!(e <= 1e-5 * (s.cig() * s.kernel * s.kernel) as f32, "{s:?}: {e}");
            }

            /// The backward is the adjoint of the (linear) forward for the input and the weight,
            /// and the bias gradient the output gradient summed over the batch.
            #[test]
            fn backward_is_the_adjoint_of_the_forward(s in shapes(), seed in 0u32..1000) {
                let x = vals(s.batch * s.channels * s.height * s.width, seed);
                let w = vals(s.out_channels * s.cig() * s.kernel * s.kernel, seed + 1);
                let zero = vec![0.0; s.out_channels * s.n()];
                let r = vals(s.batch * s.out_channels * s.n(), seed + 2);
                let (dx, dw) = (vals(x.len(), seed + 3), vals(w.len(), seed + 4));
                let y = forward(&s, &x, &w, &zero, 1.0);
                let g = backward(&s, &x, &w, &y, &r, 1.0, [true, true, true]);
                let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(p, q)| (p * q) as f64).sum::<f64>();
                let ly_x = dot(&r, &forward(&s, &dx, &w, &zero, 1.0));
                let ly_w = dot(&r, &forward(&s, &x, &dw, &zero, 1.0));
                let scale = (r.len() * s.cig() * s.kernel * s.kernel) as f64;
                prop_assert!((dot(g.x.as_ref().unwrap(), &dx) - ly_x).abs() <= 1e-5 * scale, "{s:?} input");
                prop_assert!((dot(g.weight.as_ref().unwrap(), &dw) - ly_w).abs() <= 1e-5 * scale, "{s:?} weight");
                let n = s.out_channels * s.n();
                let gb = g.bias.unwrap();
                for i in 0..n {
                    let want: f32 = (0..s.batch).map(|b| r[b * n + i]).sum();
                    prop_assert!((gb[i] - want).abs() <= 1e-5, "{s:?} bias");
                }
            }
        }
    }
}

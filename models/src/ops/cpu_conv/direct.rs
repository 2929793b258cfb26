//! A direct convolution for the thin stride-1 layers (a few channels over many pixels: the
//! 128² and 256² texture and view branches): no column buffer and no GEMM packing. Sixteen
//! output pixels of a row are one AVX-512 register; a block of up to eight output channels ×
//! two such registers accumulates in sixteen registers, each input vector is loaded once per
//! (channel, tap) and multiplied by the block's broadcast weights. Each input value is copied
//! once, into a ring of the current output row's zero-padded input rows.
//!
//! At 8–16 channels the im2row path copies each input value three times per layer and packs
//! the GEMM's operands for products only 8–16 rows tall; here the work is the multiply-adds.

use super::shape::ConvShape;
use std::sync::atomic::{AtomicBool, Ordering};

/// Output channels per register block.
const CB: usize = 8;
/// Sixteen-pixel registers per block.
const NX: usize = 2;

/// Whether thin layers take the direct path (process-wide; [`set_enabled`]).
static ENABLED: AtomicBool = AtomicBool::new(true);

/// Turns the direct path on or off from now on (benchmarks compare it with the GEMM path in
/// one process: `twolayer bench-step --conv fused-gemm`).
pub fn set_enabled(enabled: bool) {
    ENABLED.store(enabled, Ordering::Relaxed);
}

/// Output rows narrower than this take the GEMM path: at 64² and below the two paths are equal
/// within the bench's spread and the weight gradient's register blocks pass over too few pixels
/// (BENCHMARKS.md, "the direct convolution of the thin layers").
pub(super) const MIN_WIDTH: usize = 128;

/// Whether [`forward`] runs `s` on this CPU: AVX-512, stride 1, an odd kernel with "same"
/// padding, at most `MAX_CHANNELS` input channels per group and rows of at least [`MIN_WIDTH`]
/// pixels (and the path is enabled).
pub(super) fn applies(s: &ConvShape) -> bool {
    /// Above it the GEMM's cache blocking wins (each input vector would be reloaded per block
    /// of eight output channels from farther away).
    const MAX_CHANNELS: usize = 32;
    s.stride == 1
        && s.kernel % 2 == 1
        && 2 * s.padding + 1 == s.kernel
        && s.cig() <= MAX_CHANNELS
        && s.out_width() >= MIN_WIDTH
        && avx512()
        && ENABLED.load(Ordering::Relaxed)
}

fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx512f");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// The weight of one group `[Co/g, C/g, k, k]` as `[C/g, k, k, Co/g]`: a block's broadcast
/// weights of one (channel, tap) side by side.
pub(super) fn by_tap(s: &ConvShape, wg: &[f32]) -> Vec<f32> {
    let (cog, cig, k2) = (s.cog(), s.cig(), s.kernel * s.kernel);
    let mut out = vec![0.0f32; wg.len()];
    for o in 0..cog {
        for c in 0..cig {
            for t in 0..k2 {
                out[(c * k2 + t) * cog + o] = wg[(o * cig + c) * k2 + t];
            }
        }
    }
    out
}

/// `act(conv(x, W) + bias)` of the whole layer, `[B, Co, Ho, Wo]` (no bias: `None`), one
/// (sample, group) per rayon task, with `wt[g]` group g's weight by [`by_tap`]. Each output value
/// is written once, with its bias and activation, by the register block that sums it. Only
/// where [`applies`] says.
pub(super) fn forward(s: &ConvShape, x: &[f32], wt: &[Vec<f32>], bias: Option<&[f32]>, slope: f32) -> Vec<f32> {
    use rayon::prelude::*;
    let (g, cog, cig) = (s.groups, s.cog(), s.cig());
    let (hw, n) = (s.height * s.width, s.out_height() * s.out_width());
    assert!(applies(s), "cpu_conv::direct: {s:?} is not a direct layer on this CPU");
    assert_eq!(x.len(), s.batch * s.channels * hw, "cpu_conv::direct: input size");
    assert!(wt.len() == g && wt.iter().all(|w| w.len() == cog * cig * s.kernel * s.kernel), "cpu_conv::direct: weight");
    assert!(bias.is_none_or(|b| b.len() == s.out_channels * n), "cpu_conv::direct: bias size");
    let total = s.batch * s.out_channels * n;
    let mut out: Vec<f32> = Vec::with_capacity(total);
    out.spare_capacity_mut()[..total].par_chunks_mut(cog * n).enumerate().for_each(|(t, dst)| {
        let (b, gi) = (t / g, t % g);
        let xg = &x[(b * s.channels + gi * cig) * hw..][..cig * hw];
        let bg = bias.map(|b| &b[gi * cog * n..][..cog * n]);
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `applies` checked the CPU's AVX-512 and the shape; the sizes are asserted above
        // and `dst` holds this task's `Co/g · Ho · Wo` outputs.
        unsafe {
            rows_avx512(s, xg, &wt[gi], bg, slope, dst.as_mut_ptr().cast::<f32>())
        }
    });
    // SAFETY: the register blocks store every output pixel of every channel of every task once.
    unsafe { out.set_len(total) };
    out
}

/// Calls `block::<C>(…)` for a block of `C` output channels (`C ≤ CB`).
#[cfg(target_arch = "x86_64")]
macro_rules! by_width {
    ($c:expr, $f:ident, $args:tt) => {
        match $c {
            8 => $f::<8> $args,
            7 => $f::<7> $args,
            6 => $f::<6> $args,
            5 => $f::<5> $args,
            4 => $f::<4> $args,
            3 => $f::<3> $args,
            2 => $f::<2> $args,
            1 => $f::<1> $args,
            _ => unreachable!(),
        }
    };
}

/// Lanes a register block may read past the last output pixel (their sums are never stored).
const SLACK: usize = 16 * NX;

/// Input row `iy` of every channel of `xg [C/g, H, W]` into `dst [C/g, wp]`, each at offset
/// `p` (zeros when `iy` is outside the image; the padding and slack around it stay as they were,
/// zero).
fn padded_rows(s: &ConvShape, xg: &[f32], iy: isize, dst: &mut [f32]) {
    let (h, w, p) = (s.height, s.width, s.padding);
    let wp = dst.len() / s.cig();
    for (c, row) in dst.chunks_exact_mut(wp).enumerate() {
        match iy >= 0 && (iy as usize) < h {
            true => row[p..p + w].copy_from_slice(&xg[(c * h + iy as usize) * w..][..w]),
            false => row[p..p + w].fill(0.0),
        }
    }
}

/// Every output row, each row's segments of `NX · 16` pixels, each segment's blocks of output
/// channels. The `k` input rows of an output row, of every channel, are copied once into a
/// ring of zero-padded rows side by side (one new row per output row): read straight from the
/// planes, whose rows of one column lie a power of two apart at 128² and 256², the channels'
/// rows would evict each other from the caches' sets.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn rows_avx512(s: &ConvShape, xg: &[f32], wt: &[f32], bias: Option<&[f32]>, slope: f32, dst: *mut f32) {
    let (w, ho, wo, k, p) = (s.width, s.out_height(), s.out_width(), s.kernel, s.padding);
    let (cig, cog) = (s.cig(), s.cog());
    // Ring slot `(iy + p) mod k` holds input row iy of every channel: `[k, C/g, wp]`, the row's
    // pixel ix at `p + ix`, zeros around it.
    let wp = w + 2 * p + SLACK;
    let mut ring = vec![0.0f32; k * cig * wp];
    let fill = |ring: &mut [f32], iy: isize| {
        let slot = (iy + p as isize).rem_euclid(k as isize) as usize;
        padded_rows(s, xg, iy, &mut ring[slot * cig * wp..][..cig * wp]);
    };
    for iy in -(p as isize)..(k - 1 - p) as isize {
        fill(&mut ring, iy);
    }
    for oy in 0..ho {
        fill(&mut ring, (oy + k - 1) as isize - p as isize);
        let slots: Vec<usize> = (0..k).map(|dy| (oy + dy) % k).collect();
        for ox0 in (0..wo).step_by(16 * NX) {
            // The registers' output lanes inside the row.
            let out_mask: [u16; NX] = std::array::from_fn(|j| {
                let left = wo.saturating_sub(ox0 + 16 * j).min(16);
                ((1u32 << left) - 1) as u16
            });
            for o0 in (0..cog).step_by(CB) {
                let at = Block { oy, ox0, o0, wp };
                // SAFETY: loads stay within the ring (SLACK), stores within the row (out_mask).
                unsafe {
                    by_width!((cog - o0).min(CB), block, (s, &ring, &slots, wt, bias, slope, dst, &at, out_mask))
                };
            }
        }
    }
}

/// Where one register block lies: output row, first pixel, first output channel; the ring's
/// row length.
#[cfg(target_arch = "x86_64")]
struct Block {
    oy: usize,
    ox0: usize,
    o0: usize,
    wp: usize,
}

/// `C` output channels × `NX · 16` pixels of one output row: the sum over input channels and
/// taps of the ring's input vectors times the broadcast weights, plus the bias, through the
/// LeakyReLU (`v < 0 ? v · slope : v`, as the GEMM path), stored into `dst`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn block<const C: usize>(
    s: &ConvShape,
    ring: &[f32],
    slots: &[usize],
    wt: &[f32],
    bias: Option<&[f32]>,
    slope: f32,
    dst: *mut f32,
    at: &Block,
    out_mask: [u16; NX],
) {
    use std::arch::x86_64::*;
    let k = s.kernel;
    let (cig, cog) = (s.cig(), s.cog());
    let (wo, n) = (s.out_width(), s.out_height() * s.out_width());
    let mut acc = [[_mm512_setzero_ps(); NX]; C];
    for c in 0..cig {
        for (dy, &slot) in slots.iter().enumerate() {
            let row = ring[(slot * cig + c) * at.wp + at.ox0..][..16 * NX + k - 1].as_ptr();
            let wrow = &wt[((c * k + dy) * k) * cog + at.o0..][..(k - 1) * cog + C];
            for dx in 0..k {
                // SAFETY: the slice above holds the NX registers' pixels of every tap dx.
                let v: [__m512; NX] = std::array::from_fn(|j| unsafe { _mm512_loadu_ps(row.add(dx + 16 * j)) });
                let wv = &wrow[dx * cog..][..C];
                for o in 0..C {
                    let b = _mm512_set1_ps(wv[o]);
                    for j in 0..NX {
                        acc[o][j] = _mm512_fmadd_ps(v[j], b, acc[o][j]);
                    }
                }
            }
        }
    }
    let leaky = _mm512_set1_ps(slope);
    for o in 0..C {
        let at_px = (at.o0 + o) * n + at.oy * wo + at.ox0;
        let bias = bias.map(|b| b[at_px..].as_ptr());
        for j in 0..NX {
            // SAFETY: the output mask's lanes are pixels of this output row, in `bias` and `dst`.
            unsafe {
                let sum = match bias {
                    Some(b) => _mm512_add_ps(_mm512_maskz_loadu_ps(out_mask[j], b.add(16 * j)), acc[o][j]),
                    None => acc[o][j],
                };
                let negative = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(sum, _mm512_setzero_ps());
                let act = if slope == 1.0 { sum } else { _mm512_mask_mul_ps(sum, negative, sum, leaky) };
                _mm512_mask_storeu_ps(dst.add(at_px + 16 * j), out_mask[j], act);
            }
        }
    }
}

/// Whether [`weight_gradient`] runs `s`: a direct layer ([`applies`]) of 3×3 kernels.
pub(super) fn weight_applies(s: &ConvShape) -> bool {
    applies(s) && s.kernel == 3
}

/// Output rows per band of the weight gradient: the band's input rows (copied, padded) and its
/// output-gradient rows stay in the L2 cache while every register block passes over them.
const WEIGHT_BAND: usize = 8;

/// `gw [Co/g, C/g, 3, 3] += Σ_{oy, ox} gp[o, oy, ox] · x[c, oy + dy − 1, ox + dx − 1]` of one
/// (sample, group): `xg [C/g, H, W]`, the pre-activation output gradient `gpg [Co/g, Ho, Wo]`.
/// Sixteen pixels per register; a block of 4 output × 2 input channels × 3 horizontal taps of
/// one vertical tap keeps 24 sums in registers over a band of rows (10 loads per 24
/// multiply-adds), adding them to per-lane partial sums; the lanes are summed once at the end.
/// Only where [`weight_applies`] says.
pub(super) fn weight_gradient(s: &ConvShape, xg: &[f32], gpg: &[f32], gw: &mut [f32]) {
    let (cog, cig) = (s.cog(), s.cig());
    assert!(weight_applies(s), "cpu_conv::direct: {s:?} is not a direct 3×3 layer on this CPU");
    assert_eq!(xg.len(), cig * s.height * s.width, "cpu_conv::direct: input size");
    assert_eq!(gpg.len(), cog * s.out_height() * s.out_width(), "cpu_conv::direct: output gradient size");
    assert_eq!(gw.len(), cog * cig * 9, "cpu_conv::direct: weight gradient size");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `weight_applies` checked the CPU's AVX-512 and the shape; the sizes are asserted above.
    unsafe {
        weight_avx512(s, xg, gpg, gw)
    }
}

/// Output channels × input channels per weight-gradient register block.
const WO: usize = 4;
const WC: usize = 2;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn weight_avx512(s: &ConvShape, xg: &[f32], gpg: &[f32], gw: &mut [f32]) {
    let (w, ho, wo, p) = (s.width, s.out_height(), s.out_width(), s.padding);
    let (cig, cog) = (s.cig(), s.cog());
    let wp = w + 2 * p + SLACK;
    let vectors = wo.div_ceil(16);
    let masks: Vec<u16> = (0..vectors).map(|v| ((1u32 << (wo - 16 * v).min(16)) - 1) as u16).collect();
    // Per (o, c, dy, dx), sixteen lanes of partial sums.
    let mut lanes = vec![0.0f32; cog * cig * 9 * 16];
    // The band's input rows `oy0 − 1 .. oy1 + 1`, every channel: `[rows, C/g, wp]`, padded.
    let mut band = vec![0.0f32; (WEIGHT_BAND + 2) * cig * wp];
    for oy0 in (0..ho).step_by(WEIGHT_BAND) {
        let rows = (ho - oy0).min(WEIGHT_BAND);
        for r in 0..rows + 2 {
            let iy = (oy0 + r) as isize - p as isize;
            padded_rows(s, xg, iy, &mut band[r * cig * wp..][..cig * wp]);
        }
        let at = WeightBand { oy0, rows, wp, vectors, masks: &masks };
        for o0 in (0..cog).step_by(WO) {
            for c0 in (0..cig).step_by(WC) {
                for dy in 0..3 {
                    let blk = [o0, c0, dy];
                    // SAFETY: loads within the band (SLACK) and the gradient's rows (masks).
                    unsafe {
                        match ((cog - o0).min(WO), (cig - c0).min(WC)) {
                            (4, 2) => wblock::<4, 2>(s, &band, gpg, &mut lanes, &at, blk),
                            (4, 1) => wblock::<4, 1>(s, &band, gpg, &mut lanes, &at, blk),
                            (3, 2) => wblock::<3, 2>(s, &band, gpg, &mut lanes, &at, blk),
                            (3, 1) => wblock::<3, 1>(s, &band, gpg, &mut lanes, &at, blk),
                            (2, 2) => wblock::<2, 2>(s, &band, gpg, &mut lanes, &at, blk),
                            (2, 1) => wblock::<2, 1>(s, &band, gpg, &mut lanes, &at, blk),
                            (1, 2) => wblock::<1, 2>(s, &band, gpg, &mut lanes, &at, blk),
                            (1, 1) => wblock::<1, 1>(s, &band, gpg, &mut lanes, &at, blk),
                            _ => unreachable!(),
                        }
                    }
                }
            }
        }
    }
    for (g, l) in gw.iter_mut().zip(lanes.chunks_exact(16)) {
        *g += l.iter().map(|&v| v as f64).sum::<f64>() as f32;
    }
}

/// One band of the weight gradient: first output row, rows, the band buffer's row length,
/// sixteen-pixel vectors per row and their masks.
#[cfg(target_arch = "x86_64")]
struct WeightBand<'a> {
    oy0: usize,
    rows: usize,
    wp: usize,
    vectors: usize,
    masks: &'a [u16],
}

/// `O` output × `C` input channels × the 3 horizontal taps of vertical tap `dy`, over one band:
/// the products of output-gradient and input vectors summed in registers, then added to the
/// partial sums `lanes[(o, c, dy, dx)]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn wblock<const O: usize, const C: usize>(
    s: &ConvShape,
    band: &[f32],
    gpg: &[f32],
    lanes: &mut [f32],
    at: &WeightBand,
    [o0, c0, dy]: [usize; 3],
) {
    use std::arch::x86_64::*;
    let (cig, wo, n) = (s.cig(), s.out_width(), s.out_height() * s.out_width());
    let mut acc = [[[_mm512_setzero_ps(); 3]; C]; O];
    for r in 0..at.rows {
        let oy = at.oy0 + r;
        let g: [*const f32; O] = std::array::from_fn(|o| gpg[(o0 + o) * n + oy * wo..][..wo].as_ptr());
        let x: [*const f32; C] =
            std::array::from_fn(|c| band[((r + dy) * cig + c0 + c) * at.wp..][..16 * at.vectors + 2].as_ptr());
        for v in 0..at.vectors {
            let m = at.masks[v];
            // SAFETY: the mask keeps the gradient's loads in its row; the band rows hold
            // 16 · vectors + 2 values.
            let gv: [__m512; O] = std::array::from_fn(|o| unsafe { _mm512_maskz_loadu_ps(m, g[o].add(16 * v)) });
            for c in 0..C {
                for dx in 0..3 {
                    let xv = unsafe { _mm512_loadu_ps(x[c].add(16 * v + dx)) };
                    for o in 0..O {
                        acc[o][c][dx] = _mm512_fmadd_ps(gv[o], xv, acc[o][c][dx]);
                    }
                }
            }
        }
    }
    for o in 0..O {
        for c in 0..C {
            for dx in 0..3 {
                let l = lanes[((((o0 + o) * cig + c0 + c) * 3 + dy) * 3 + dx) * 16..][..16].as_mut_ptr();
                // SAFETY: `l` holds sixteen values.
                unsafe { _mm512_storeu_ps(l, _mm512_add_ps(_mm512_loadu_ps(l), acc[o][c][dx])) };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::kernel::tests::{definition, vals};
    use super::*;

    /// The direct layers against the definition (an f64 sum per output), with and without the
    /// LeakyReLU, over widths that are not multiples of 16 or 32, channel counts above and below
    /// a block of eight, 1×1, 3×3 and 5×5, and groups.
    #[test]
    fn direct_equals_the_definition() {
        if !avx512() {
            eprintln!("no AVX-512 on this CPU: the direct path never runs here");
            return;
        }
        for (i, (x, wd, g)) in [
            ([1, 16, 9, 128], [16, 16, 3, 3], 1),
            ([2, 3, 5, 133], [11, 3, 3, 3], 1),
            ([1, 8, 4, 129], [10, 4, 5, 5], 2),
            ([1, 5, 3, 140], [7, 5, 1, 1], 1),
            ([1, 2, 1, 150], [3, 2, 3, 3], 1),
        ]
        .into_iter()
        .enumerate()
        {
            let s = ConvShape::new(x, wd, 1, wd[2] / 2, g);
            assert!(applies(&s), "{s:?}");
            let xs = vals(x.iter().product(), 3 + i as u32);
            let ws = vals(wd.iter().product(), 5 + i as u32);
            let bias = vals(s.out_channels * s.out_height() * s.out_width(), 7 + i as u32);
            let per = ws.len() / g;
            let wt: Vec<Vec<f32>> = (0..g).map(|gi| by_tap(&s, &ws[gi * per..][..per])).collect();
            for slope in [1.0, 0.2] {
                let (got, want) = (forward(&s, &xs, &wt, Some(&bias), slope), definition(&s, &xs, &ws, &bias, slope));
                let e = got.iter().zip(&want).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
                assert!(e <= 1e-5 * (wd[1] * wd[2] * wd[3]) as f32, "case {i} slope {slope}: {e}");
            }
        }
    }

    /// The direct weight gradient against the definition (an f64 sum per weight), over widths
    /// that are not multiples of 16, band edges (heights not multiples of the band) and channel
    /// counts off the register blocks.
    #[test]
    fn direct_weight_gradient_equals_the_definition() {
        if !avx512() {
            return;
        }
        for (i, (x, co)) in
            [([16, 11, 128], 16), ([3, 9, 137], 5), ([5, 17, 129], 7), ([2, 1, 160], 3)].into_iter().enumerate()
        {
            let [cig, h, w] = x;
            let s = ConvShape::new([1, cig, h, w], [co, cig, 3, 3], 1, 1, 1);
            assert!(weight_applies(&s), "{s:?}");
            let xs = vals(cig * h * w, 13 + i as u32);
            let gp = vals(co * h * w, 17 + i as u32);
            let start = vals(co * cig * 9, 19 + i as u32);
            let mut got = start.clone();
            weight_gradient(&s, &xs, &gp, &mut got);
            for o in 0..co {
                for c in 0..cig {
                    for t in 0..9 {
                        let (dy, dx) = (t / 3, t % 3);
                        let mut want = start[(o * cig + c) * 9 + t] as f64;
                        for oy in 0..h {
                            for ox in 0..w {
                                let (iy, ix) = (oy as isize + dy as isize - 1, ox as isize + dx as isize - 1);
                                if iy >= 0 && ix >= 0 && iy < h as isize && ix < w as isize {
                                    want += (gp[(o * h + oy) * w + ox] * xs[(c * h + iy as usize) * w + ix as usize])
                                        as f64;
                                }
                            }
                        }
                        let e = (got[(o * cig + c) * 9 + t] as f64 - want).abs();
                        assert!(e <= 1e-4 * ((h * w) as f64).sqrt(), "case {i} ({o}, {c}, {t}): {e}");
                    }
                }
            }
        }
    }
}

//! The matrix products of the convolution kernels: a strided GEMM (the `gemm` crate, as Flex's
//! matmul) and `a · bᵀ` as AVX-512 or AVX2 dot products of rows (`gemm_nt`, the weight gradient).

use gemm::Parallelism;

/// `dst[m × n] = (accumulate ? dst : 0) + a[m × k] · b[k × n]`; `dst` row-major with row stride
/// `dst_rs`, `a` and `b` given by (row, column) strides.
#[allow(clippy::too_many_arguments)]
pub(super) fn matmul(
    [m, n, k]: [usize; 3],
    dst: &mut [f32],
    dst_rs: usize,
    accumulate: bool,
    a: &[f32],
    [a_rs, a_cs]: [usize; 2],
    b: &[f32],
    [b_rs, b_cs]: [usize; 2],
) {
    assert!(m == 0 || n == 0 || dst.len() >= (m - 1) * dst_rs + n);
    assert!(m == 0 || k == 0 || a.len() > (m - 1) * a_rs + (k - 1) * a_cs);
    assert!(n == 0 || k == 0 || b.len() > (k - 1) * b_rs + (n - 1) * b_cs);
    // SAFETY: the asserts bound every index gemm reads or writes; `dst` does not alias `a`, `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// The machine's single-precision GEMM rate, GFLOP/s: the best of `reps` products of two
/// `size × size` row-major matrices by the `gemm` crate (the library the kernels call) on the
/// rayon pool's threads — the peak the convolutions' rate is compared with.
pub fn sgemm_peak_gflops(size: usize, reps: usize) -> f64 {
    let a: Vec<f32> = (0..size * size).map(|i| ((i * 7919) % 1000) as f32 * 1e-3).collect();
    let b = a.clone();
    let mut dst = vec![0.0f32; size * size];
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let t = std::time::Instant::now();
        // SAFETY: the three buffers are `size × size`, row-major, and do not alias.
        unsafe {
            gemm::gemm(
                size,
                size,
                size,
                dst.as_mut_ptr(),
                1,
                size as isize,
                false,
                a.as_ptr(),
                1,
                size as isize,
                b.as_ptr(),
                1,
                size as isize,
                0.0f32,
                1.0f32,
                false,
                false,
                false,
                Parallelism::Rayon(rayon::current_num_threads()),
            );
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    std::hint::black_box(&dst);
    2.0 * (size as f64).powi(3) / best / 1e9
}

/// `dst [m × n] += a [m × k] · bᵀ` for `a` and `b [n × k]` row-major with row strides `lda`,
/// `ldb`: every output is a dot product of two contiguous rows. This is the weight gradient's
/// shape (`k` = output pixels, `m`, `n` = channels × taps), where a GEMM library would first
/// repack the large operand by a strided transpose costing more than the product.
pub(super) fn gemm_nt([m, n, k]: [usize; 3], a: &[f32], lda: usize, b: &[f32], ldb: usize, dst: &mut [f32]) {
    check_nt([m, n, k], a, lda, b, ldb, dst);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has the feature the function is compiled for.
        return unsafe { gemm_nt_avx512([m, n, k], a, lda, b, ldb, dst) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { gemm_nt_avx2([m, n, k], a, lda, b, ldb, dst) };
    }
    gemm_nt_body([m, n, k], a, lda, b, ldb, dst)
}

/// A [`gemm_nt`] kernel.
#[cfg(test)]
pub(super) type GemmNt = fn([usize; 3], &[f32], usize, &[f32], usize, &mut [f32]);

/// The SIMD [`gemm_nt`] kernels this CPU runs, by name (the tests hold each to the portable one).
#[cfg(test)]
pub(super) fn simd_gemm_nt_kernels() -> Vec<(&'static str, GemmNt)> {
    #[allow(unused_mut)]
    let mut kernels: Vec<(&'static str, GemmNt)> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the feature (checked above); the sizes are asserted inside.
            kernels.push(("avx512", |s, a, lda, b, ldb, d| unsafe { gemm_nt_avx512(s, a, lda, b, ldb, d) }));
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            kernels.push(("avx2", |s, a, lda, b, ldb, d| unsafe { gemm_nt_avx2(s, a, lda, b, ldb, d) }));
        }
    }
    kernels
}

/// Portable [`gemm_nt`]: one dot product per output.
pub(super) fn gemm_nt_body([m, n, k]: [usize; 3], a: &[f32], lda: usize, b: &[f32], ldb: usize, dst: &mut [f32]) {
    for i in 0..m {
        for j in 0..n {
            dst[i * n + j] += a[i * lda..][..k].iter().zip(&b[j * ldb..][..k]).map(|(x, y)| x * y).sum::<f32>();
        }
    }
}

/// Columns per pass, so that the rows of one pass stay in the L2 cache.
const KC: usize = 1024;

/// The operands' sizes [`gemm_nt`] and its SIMD kernels rely on (they index raw pointers).
fn check_nt([m, n, k]: [usize; 3], a: &[f32], lda: usize, b: &[f32], ldb: usize, dst: &[f32]) {
    assert!(m == 0 || n == 0 || k == 0 || (a.len() >= (m - 1) * lda + k && b.len() >= (n - 1) * ldb + k));
    assert!(dst.len() >= m * n && lda >= k && ldb >= k);
}

/// Calls `kernel::<R, C>(a, b, dst, at)` for the block shape `(R, C)` that `(rows, cols)` is.
macro_rules! dispatch {
    ($kernel:ident, $shape:expr, ($a:expr, $b:expr, $dst:expr, $at:expr); $(($r:literal, $c:literal)),* $(,)?) => {
        match $shape {
            // SAFETY: i + R ≤ m, j + C ≤ n, k0 + kc ≤ k (nt_blocks), sizes checked by check_nt.
            $(($r, $c) => unsafe { $kernel::<$r, $c>($a, $b, $dst, $at) },)*
            _ => unreachable!(),
        }
    };
}

/// The SIMD kernels' walk: passes of [`KC`] columns; in each, blocks of `size` rows of `b`
/// outermost (in the weight gradient `b` is the band's columns, hundreds of KB, and `a` the
/// output gradient, tens of KB: `b` is read once, `a` from L1/L2) and `size` rows of `a` inside.
/// `block([n, lda, ldb, i, j, k0, kc], rows, cols)` adds one block of `rows × cols` outputs.
fn nt_blocks(
    [m, n, k]: [usize; 3],
    [lda, ldb]: [usize; 2],
    size: usize,
    mut block: impl FnMut([usize; 7], usize, usize),
) {
    for k0 in (0..k).step_by(KC) {
        let kc = KC.min(k - k0);
        for j in (0..n).step_by(size) {
            for i in (0..m).step_by(size) {
                block([n, lda, ldb, i, j, k0, kc], (m - i).min(size), (n - j).min(size));
            }
        }
    }
}

/// AVX-512 [`gemm_nt`]: blocks of 4 rows of `a` × 4 rows of `b` in 16 accumulator registers
/// (of 32), sixteen columns per step and the last ones by a masked load, in passes of [`KC`]
/// columns.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn gemm_nt_avx512(
    [m, n, k]: [usize; 3],
    a: &[f32],
    lda: usize,
    b: &[f32],
    ldb: usize,
    dst: &mut [f32],
) {
    check_nt([m, n, k], a, lda, b, ldb, dst);
    nt_blocks([m, n, k], [lda, ldb], 4, |at, rows, cols| {
        dispatch!(nt_block512, (rows, cols), (a, b, dst, at);
            (4, 4),
            (4, 3),
            (4, 2),
            (4, 1),
            (3, 4),
            (3, 3),
            (3, 2),
            (3, 1),
            (2, 4),
            (2, 3),
            (2, 2),
            (2, 1),
            (1, 4),
            (1, 3),
            (1, 2),
            (1, 1)
        );
    });
}

/// `dst[i + r][j + c] += Σ_{p < kc} a[i + r][k0 + p] · b[j + c][k0 + p]` for `r < R`, `c < C`,
/// sixteen lanes at a time, the last `kc mod 16` by a masked load (no scalar tail).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn nt_block512<const R: usize, const C: usize>(a: &[f32], b: &[f32], dst: &mut [f32], at: [usize; 7]) {
    use std::arch::x86_64::*;
    let [n, lda, ldb, i, j, k0, kc] = at;
    let pa: [*const f32; R] = std::array::from_fn(|r| a[(i + r) * lda + k0..][..kc].as_ptr());
    let pb: [*const f32; C] = std::array::from_fn(|c| b[(j + c) * ldb + k0..][..kc].as_ptr());
    let mut acc = [[_mm512_setzero_ps(); C]; R];
    let kv = kc / 16 * 16;
    let mut p = 0;
    while p < kv {
        // SAFETY: p + 16 ≤ kc, and each row slice above holds kc values.
        let av: [__m512; R] = std::array::from_fn(|r| unsafe { _mm512_loadu_ps(pa[r].add(p)) });
        for c in 0..C {
            let bv = unsafe { _mm512_loadu_ps(pb[c].add(p)) };
            for r in 0..R {
                acc[r][c] = _mm512_fmadd_ps(av[r], bv, acc[r][c]);
            }
        }
        p += 16;
    }
    if kv < kc {
        let mask: __mmask16 = ((1u32 << (kc - kv)) - 1) as u16;
        // SAFETY: the mask keeps the loads within the kc values of each row.
        let av: [__m512; R] = std::array::from_fn(|r| unsafe { _mm512_maskz_loadu_ps(mask, pa[r].add(kv)) });
        for c in 0..C {
            let bv = unsafe { _mm512_maskz_loadu_ps(mask, pb[c].add(kv)) };
            for r in 0..R {
                acc[r][c] = _mm512_fmadd_ps(av[r], bv, acc[r][c]);
            }
        }
    }
    for r in 0..R {
        for c in 0..C {
            dst[(i + r) * n + j + c] += _mm512_reduce_add_ps(acc[r][c]);
        }
    }
}

/// AVX2 [`gemm_nt`]: blocks of 3 rows of `a` × 3 rows of `b` in 9 accumulator registers,
/// eight columns per step, in passes of [`KC`] columns.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gemm_nt_avx2(
    [m, n, k]: [usize; 3],
    a: &[f32],
    lda: usize,
    b: &[f32],
    ldb: usize,
    dst: &mut [f32],
) {
    check_nt([m, n, k], a, lda, b, ldb, dst);
    nt_blocks([m, n, k], [lda, ldb], 3, |at, rows, cols| {
        if (rows, cols) == (3, 3) {
            // SAFETY: as for the edge blocks below.
            unsafe { nt_block_3x3(a, b, dst, at) };
            return;
        }
        dispatch!(nt_block, (rows, cols), (a, b, dst, at); (3, 2), (3, 1), (2, 3), (2, 2), (2, 1), (1, 3), (1, 2), (1, 1));
    });
}

/// Horizontal sum of the eight lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn hsum(v: std::arch::x86_64::__m256) -> f32 {
    use std::arch::x86_64::*;
    let s4 = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    let s2 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
    _mm_cvtss_f32(_mm_add_ss(s2, _mm_shuffle_ps(s2, s2, 1)))
}

/// [`nt_block`] for 3 × 3, written out so that the nine accumulators and six row pointers stay
/// in registers (the generic version spills them, and 3 × 4 needs all sixteen AVX registers).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn nt_block_3x3(a: &[f32], b: &[f32], dst: &mut [f32], at: [usize; 7]) {
    use std::arch::x86_64::*;
    let [n, lda, ldb, i, j, k0, kc] = at;
    let row = |m: &[f32], r: usize, ld: usize| m[r * ld + k0..][..kc].as_ptr();
    let (a0, a1, a2) = (row(a, i, lda), row(a, i + 1, lda), row(a, i + 2, lda));
    let (b0, b1, b2) = (row(b, j, ldb), row(b, j + 1, ldb), row(b, j + 2, ldb));
    let z = _mm256_setzero_ps();
    let (mut c00, mut c01, mut c02, mut c10, mut c11, mut c12, mut c20, mut c21, mut c22) = (z, z, z, z, z, z, z, z, z);
    let kv = kc / 8 * 8;
    let mut p = 0;
    while p < kv {
        // SAFETY: p + 8 ≤ kc, and each row slice above holds kc values.
        unsafe {
            let (x0, x1, x2) = (_mm256_loadu_ps(a0.add(p)), _mm256_loadu_ps(a1.add(p)), _mm256_loadu_ps(a2.add(p)));
            let y = _mm256_loadu_ps(b0.add(p));
            c00 = _mm256_fmadd_ps(x0, y, c00);
            c10 = _mm256_fmadd_ps(x1, y, c10);
            c20 = _mm256_fmadd_ps(x2, y, c20);
            let y = _mm256_loadu_ps(b1.add(p));
            c01 = _mm256_fmadd_ps(x0, y, c01);
            c11 = _mm256_fmadd_ps(x1, y, c11);
            c21 = _mm256_fmadd_ps(x2, y, c21);
            let y = _mm256_loadu_ps(b2.add(p));
            c02 = _mm256_fmadd_ps(x0, y, c02);
            c12 = _mm256_fmadd_ps(x1, y, c12);
            c22 = _mm256_fmadd_ps(x2, y, c22);
        }
        p += 8;
    }
    let acc = [[c00, c01, c02], [c10, c11, c12], [c20, c21, c22]];
    let (pa, pb) = ([a0, a1, a2], [b0, b1, b2]);
    for r in 0..3 {
        for c in 0..3 {
            let mut sum = hsum(acc[r][c]);
            for q in kv..kc {
                sum += unsafe { *pa[r].add(q) * *pb[c].add(q) };
            }
            dst[(i + r) * n + j + c] += sum;
        }
    }
}

/// `dst[i + r][j + c] += Σ_{p < kc} a[i + r][k0 + p] · b[j + c][k0 + p]` for `r < R`, `c < C`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn nt_block<const R: usize, const C: usize>(a: &[f32], b: &[f32], dst: &mut [f32], at: [usize; 7]) {
    use std::arch::x86_64::*;
    let [n, lda, ldb, i, j, k0, kc] = at;
    let pa: [*const f32; R] = std::array::from_fn(|r| a[(i + r) * lda + k0..][..kc].as_ptr());
    let pb: [*const f32; C] = std::array::from_fn(|c| b[(j + c) * ldb + k0..][..kc].as_ptr());
    let mut acc = [[_mm256_setzero_ps(); C]; R];
    let kv = kc / 8 * 8;
    let mut p = 0;
    while p < kv {
        // SAFETY: p + 8 ≤ kc, and each row slice above holds kc values.
        let av: [__m256; R] = std::array::from_fn(|r| unsafe { _mm256_loadu_ps(pa[r].add(p)) });
        for c in 0..C {
            let bv = unsafe { _mm256_loadu_ps(pb[c].add(p)) };
            for r in 0..R {
                acc[r][c] = _mm256_fmadd_ps(av[r], bv, acc[r][c]);
            }
        }
        p += 8;
    }
    for r in 0..R {
        for c in 0..C {
            // The eight lanes, then the columns left over.
            let mut sum = hsum(acc[r][c]);
            for q in kv..kc {
                sum += unsafe { *pa[r].add(q) * *pb[c].add(q) };
            }
            dst[(i + r) * n + j + c] += sum;
        }
    }
}

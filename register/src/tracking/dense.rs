//! The pose fit's dense Gauss–Newton system: its normal equations, accumulated row by row,
//! and their Cholesky solve.

/// Normal equations `H δ = −g` and the energy at the linearisation point. `H` is row-major and
/// holds its lower triangle only (row ≥ column; the upper is zero): all [`cholesky_solve`] reads.
pub(super) struct NormalEquations {
    pub(super) h: Vec<f64>,
    pub(super) g: Vec<f64>,
    pub(super) energy: f64,
}

impl NormalEquations {
    pub(super) fn zero(n: usize) -> Self {
        NormalEquations { h: vec![0.0; n * n], g: vec![0.0; n], energy: 0.0 }
    }

    pub(super) fn merge(mut self, o: NormalEquations) -> Self {
        self.h.iter_mut().zip(&o.h).for_each(|(a, b)| *a += b);
        self.g.iter_mut().zip(&o.g).for_each(|(a, b)| *a += b);
        self.energy += o.energy;
        self
    }

    /// Adds `w (jᵀ δ + r)²` for a sparse row `j` given as (column, value), distinct columns.
    pub(super) fn add_row(&mut self, cols: &[(usize, f64)], r: f64, w: f64) {
        let n = self.g.len();
        for &(a, va) in cols {
            let wa = w * va;
            self.g[a] += wa * r;
            let row = &mut self.h[a * n..(a + 1) * n];
            for &(b, vb) in cols {
                if b <= a {
                    row[b] += wa * vb;
                }
            }
        }
        self.energy += w * r * r;
    }

    /// [`add_row`](Self::add_row) for a row made of blocks of three consecutive columns
    /// `(first column, values)`, in ascending order (the ICP rows: translation, each moving
    /// joint's rotation, the garment's translation): each block meets only the blocks before it
    /// and its own lower triangle, three columns at a time.
    pub(super) fn add_block_row(&mut self, blocks: &[(usize, [f64; 3])], r: f64, w: f64) {
        debug_assert!(blocks.windows(2).all(|b| b[0].0 + 3 <= b[1].0), "add_block_row: blocks overlap or descend");
        let n = self.g.len();
        for (i, &(a0, va)) in blocks.iter().enumerate() {
            for p in 0..3 {
                let a = a0 + p;
                let wa = w * va[p];
                self.g[a] += wa * r;
                let row = &mut self.h[a * n..(a + 1) * n];
                for &(b0, vb) in &blocks[..i] {
                    let dst = &mut row[b0..b0 + 3];
                    dst[0] += wa * vb[0];
                    dst[1] += wa * vb[1];
                    dst[2] += wa * vb[2];
                }
                for q in 0..=p {
                    row[a0 + q] += wa * va[q];
                }
            }
        }
        self.energy += w * r * r;
    }
}

/// In-place Cholesky solve of the dense SPD system `a x = b` (row-major n×n, only the lower
/// triangle read); false if `a` is not positive definite.
pub(super) fn cholesky_solve(a: &mut [f64], n: usize, b: &mut [f64]) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows of a small least-squares problem, accumulated either way, solve it like the dense
    /// `JᵀWJ δ = −JᵀW r` computed directly (the reference, full matrices).
    #[test]
    fn lower_triangle_normal_equations_solve_the_least_squares_problem() {
        let n = 9;
        // Rows of whole 3-column blocks (of three), some blocks left out.
        let rows: Vec<(Vec<(usize, f64)>, f64, f64)> = (0..40)
            .map(|i| {
                let cols: Vec<(usize, f64)> = (0..n)
                    .filter(|c| (i + c / 3) % 3 != 0)
                    .map(|c| (c, ((i * 7 + c * 13) % 11) as f64 - 5.0))
                    .collect();
                (cols, (i % 5) as f64 - 2.0, 1.0 + (i % 4) as f64)
            })
            .collect();
        let mut blocked = NormalEquations::zero(n);
        let mut general = NormalEquations::zero(n);
        let (mut h, mut g) = (vec![0.0; n * n], vec![0.0; n]);
        for (cols, r, w) in &rows {
            let blocks: Vec<(usize, [f64; 3])> = cols.chunks(3).map(|b| (b[0].0, [b[0].1, b[1].1, b[2].1])).collect();
            blocked.add_block_row(&blocks, *r, *w);
            let reversed: Vec<_> = cols.iter().rev().copied().collect();
            general.add_row(&reversed, *r, *w);
            for &(a, va) in cols {
                g[a] += w * va * r;
                for &(b, vb) in cols {
                    h[a * n + b] += w * va * vb;
                }
            }
        }
        for a in 0..n {
            for b in 0..n {
                let want = if b <= a { h[a * n + b] } else { 0.0 };
                assert_eq!(blocked.h[a * n + b], want, "({a}, {b})");
                assert_eq!(general.h[a * n + b], want, "({a}, {b})");
            }
        }
        assert_eq!(blocked.g, g);
        let mut x: Vec<f64> = g.iter().map(|v| -v).collect();
        assert!(cholesky_solve(&mut blocked.h.clone(), n, &mut x));
        // The full system's residual at the solution.
        for a in 0..n {
            let lhs: f64 = (0..n).map(|b| h[a * n + b] * x[b]).sum();
            assert!((lhs + g[a]).abs() < 1e-9 * (1.0 + g[a].abs()), "row {a}: {lhs} vs {}", -g[a]);
        }
    }
}

//! The pose fit's dense Gauss–Newton system: its normal equations, accumulated row by row,
//! and their Cholesky solve.

/// Normal equations `H δ = −g` (H row-major, full) and the energy at the linearisation point.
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

    /// Adds `w (jᵀ δ + r)²` for a sparse row `j` given as (column, value).
    pub(super) fn add_row(&mut self, cols: &[(usize, f64)], r: f64, w: f64) {
        let n = self.g.len();
        for &(a, va) in cols {
            self.g[a] += w * va * r;
            let row = &mut self.h[a * n..(a + 1) * n];
            for &(b, vb) in cols {
                row[b] += w * va * vb;
            }
        }
        self.energy += w * r * r;
    }
}

/// In-place Cholesky solve of the dense SPD system `a x = b` (row-major n×n); false if `a` is
/// not positive definite.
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

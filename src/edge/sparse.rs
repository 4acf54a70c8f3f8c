//! Compressed-row sparse matrices and a small dense Cholesky: the algebra under the
//! multigrid hierarchy of [`super::multigrid`].

/// A sparse matrix in compressed rows.
#[derive(Clone, Debug)]
pub struct Csr {
    pub n: usize,
    pub row_ptr: Vec<usize>,
    pub cols: Vec<usize>,
    pub vals: Vec<f64>,
}

impl Csr {
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(self.n) {
            let (a, b) = (self.row_ptr[i], self.row_ptr[i + 1]);
            let mut s = 0.0;
            for k in a..b {
                s += self.vals[k] * x[self.cols[k]];
            }
            *o = s;
        }
    }

    #[cfg(test)]
    pub(crate) fn diagonal(&self) -> Vec<f64> {
        (0..self.n)
            .map(|i| {
                (self.row_ptr[i]..self.row_ptr[i + 1])
                    .find(|&k| self.cols[k] == i)
                    .map_or(0.0, |k| self.vals[k])
            })
            .collect()
    }

    /// One Gauss–Seidel sweep for A x = b, forward or backward; rows with no positive
    /// diagonal are left alone.
    #[cfg(test)]
    pub(crate) fn gauss_seidel(&self, diag: &[f64], x: &mut [f64], b: &[f64], forward: bool) {
        let mut row = |i: usize| {
            let d = diag[i];
            if d <= 0.0 {
                return;
            }
            let mut s = b[i];
            for k in self.row_ptr[i]..self.row_ptr[i + 1] {
                s -= self.vals[k] * x[self.cols[k]];
            }
            x[i] += s / d;
        };
        if forward {
            (0..self.n).for_each(&mut row);
        } else {
            (0..self.n).rev().for_each(&mut row);
        }
    }
}

/// Dense Cholesky factor (lower, row-major) with a tiny pivot floor, so a numerically
/// semi-definite coarsest level still gives a usable (symmetric) preconditioner.
pub(crate) fn cholesky(mut m: Vec<f64>, n: usize) -> Vec<f64> {
    let scale = (0..n).map(|i| m[i * n + i].abs()).fold(0.0, f64::max);
    let floor = 1e-12 * scale.max(1e-300);
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        let d = d.max(floor).sqrt();
        m[j * n + j] = d;
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = s / d;
        }
        for k in j + 1..n {
            m[j * n + k] = 0.0;
        }
    }
    m
}

#[inline(always)]
pub(crate) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    // Lᵀ x = y by columns of Lᵀ, i.e. rows of L: contiguous reads (the column walk of the
    // textbook form strides by n), and an axpy that vectorises.
    for i in (0..n).rev() {
        let xi = b[i] / l[i * n + i];
        b[i] = xi;
        for (bk, &lik) in b[..i].iter_mut().zip(&l[i * n..i * n + i]) {
            *bk -= lik * xi;
        }
    }
}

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

    pub(crate) fn transpose(&self, ncols: usize) -> Csr {
        let mut count = vec![0usize; ncols + 1];
        for &c in &self.cols {
            count[c + 1] += 1;
        }
        for i in 0..ncols {
            count[i + 1] += count[i];
        }
        let mut next = count.clone();
        let mut cols = vec![0; self.cols.len()];
        let mut vals = vec![0.0; self.vals.len()];
        for i in 0..self.n {
            for k in self.row_ptr[i]..self.row_ptr[i + 1] {
                let c = self.cols[k];
                cols[next[c]] = i;
                vals[next[c]] = self.vals[k];
                next[c] += 1;
            }
        }
        Csr {
            n: ncols,
            row_ptr: count,
            cols,
            vals,
        }
    }

    /// self (n × m) · other (m × k).
    pub(crate) fn multiply(&self, other: &Csr, k: usize) -> Csr {
        let mut acc = vec![0.0; k];
        let mut seen = vec![usize::MAX; k];
        let mut touched = Vec::new();
        let mut out = Csr {
            n: self.n,
            row_ptr: vec![0],
            cols: Vec::new(),
            vals: Vec::new(),
        };
        for i in 0..self.n {
            touched.clear();
            for a in self.row_ptr[i]..self.row_ptr[i + 1] {
                let (j, v) = (self.cols[a], self.vals[a]);
                for b in other.row_ptr[j]..other.row_ptr[j + 1] {
                    let c = other.cols[b];
                    if seen[c] != i {
                        seen[c] = i;
                        acc[c] = 0.0;
                        touched.push(c);
                    }
                    acc[c] += v * other.vals[b];
                }
            }
            touched.sort_unstable();
            for &c in &touched {
                out.cols.push(c);
                out.vals.push(acc[c]);
            }
            out.row_ptr.push(out.cols.len());
        }
        out
    }

    pub(crate) fn to_dense(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.n * self.n];
        for i in 0..self.n {
            for k in self.row_ptr[i]..self.row_ptr[i + 1] {
                m[i * self.n + self.cols[k]] += self.vals[k];
            }
        }
        m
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

pub(crate) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

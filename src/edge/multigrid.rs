//! Aggregation multigrid preconditioned conjugate gradient for symmetric stencil systems on a
//! pixel grid (the matting system of [`super::propagation`]).
//!
//! Why multigrid: the matting system (L + λD) is nearly singular (λ = 1e-3, constants and
//! locally affine functions of the guide cost almost nothing), so Jacobi-PCG needs thousands
//! of iterations. A V-cycle over 2×2 pixel aggregates with Galerkin coarse operators
//! (A_c = Pᵀ A P, P piecewise constant) removes the smooth error that CG is slow on, while
//! symmetric Gauss–Seidel removes the rough error; as a CG preconditioner it stays symmetric
//! positive definite, so the solve is exact up to the residual tolerance.

/// A symmetric operator on a `width × height` grid: pixel p couples to p + o for offsets o in
/// `[-radius, radius]²`. Vectors it acts on are padded by `radius` zero pixels on every side
/// (index `(y + radius) * padded_width + x + radius`), so the stencil needs no bounds checks.
#[derive(Clone, Debug)]
pub struct Stencil {
    pub width: usize,
    pub height: usize,
    pub radius: usize,
    /// `coeffs[(y * width + x) * taps + k]` = A(p, p + offset_k); zero where p + offset_k
    /// lies outside the grid.
    pub coeffs: Vec<f64>,
}

impl Stencil {
    pub fn new(width: usize, height: usize, radius: usize) -> Self {
        let taps = (2 * radius + 1).pow(2);
        Stencil {
            width,
            height,
            radius,
            coeffs: vec![0.0; width * height * taps],
        }
    }

    pub fn taps(&self) -> usize {
        (2 * self.radius + 1).pow(2)
    }

    /// Index of the centre tap (the diagonal entry).
    pub fn centre_tap(&self) -> usize {
        self.taps() / 2
    }

    pub fn padded_width(&self) -> usize {
        self.width + 2 * self.radius
    }

    pub fn padded_len(&self) -> usize {
        self.padded_width() * (self.height + 2 * self.radius)
    }

    /// Padded index of interior pixel (x, y).
    #[inline]
    pub fn pad_index(&self, x: usize, y: usize) -> usize {
        (y + self.radius) * self.padded_width() + x + self.radius
    }

    /// Tap index of offset (dx, dy).
    #[inline]
    pub fn tap(&self, dx: isize, dy: isize) -> usize {
        let s = 2 * self.radius as isize + 1;
        ((dy + self.radius as isize) * s + dx + self.radius as isize) as usize
    }

    /// Offsets of every tap in padded-vector index units.
    fn padded_offsets(&self) -> Vec<isize> {
        let r = self.radius as isize;
        let pw = self.padded_width() as isize;
        let mut offs = Vec::with_capacity(self.taps());
        for dy in -r..=r {
            for dx in -r..=r {
                offs.push(dy * pw + dx);
            }
        }
        offs
    }

    /// Add `value` to A(p, p) for interior pixel index `p = y * width + x`.
    pub fn add_diagonal(&mut self, p: usize, value: f64) {
        let taps = self.taps();
        let c = self.centre_tap();
        self.coeffs[p * taps + c] += value;
    }

    /// out = A x (padded vectors; the padding of `out` is left untouched).
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        let taps = self.taps();
        let offs = self.padded_offsets();
        for y in 0..self.height {
            let row = self.pad_index(0, y);
            for xi in 0..self.width {
                let p = row + xi;
                let c = &self.coeffs[(y * self.width + xi) * taps..][..taps];
                let mut s = 0.0;
                for (k, &o) in offs.iter().enumerate() {
                    s += c[k] * x[(p as isize + o) as usize];
                }
                out[p] = s;
            }
        }
    }

    /// One Gauss–Seidel sweep for A x = b, in lexicographic order (`forward`) or reversed.
    fn gauss_seidel(&self, x: &mut [f64], b: &[f64], offs: &[isize], forward: bool) {
        let taps = self.taps();
        let centre = self.centre_tap();
        let mut sweep = |y: usize, xi: usize| {
            let p = self.pad_index(xi, y);
            let c = &self.coeffs[(y * self.width + xi) * taps..][..taps];
            let mut s = b[p];
            for (k, &o) in offs.iter().enumerate() {
                if k != centre {
                    s -= c[k] * x[(p as isize + o) as usize];
                }
            }
            let d = c[centre];
            if d > 0.0 {
                x[p] = s / d;
            }
        };
        if forward {
            for y in 0..self.height {
                for xi in 0..self.width {
                    sweep(y, xi);
                }
            }
        } else {
            for y in (0..self.height).rev() {
                for xi in (0..self.width).rev() {
                    sweep(y, xi);
                }
            }
        }
    }

    /// Galerkin coarse operator Pᵀ A P for 2×2 aggregation (coarse radius 1 suffices for any
    /// fine radius ≤ 2, which is all this module builds).
    fn coarsen(&self) -> Stencil {
        assert!(self.radius <= 2);
        let cw = self.width.div_ceil(2);
        let ch = self.height.div_ceil(2);
        let mut coarse = Stencil::new(cw, ch, 1);
        let taps = self.taps();
        let r = self.radius as isize;
        for y in 0..self.height {
            for x in 0..self.width {
                let c = &self.coeffs[(y * self.width + x) * taps..][..taps];
                let (cx, cy) = ((x / 2) as isize, (y / 2) as isize);
                let cp = cy as usize * cw + cx as usize;
                for dy in -r..=r {
                    let qy = y as isize + dy;
                    if qy < 0 || qy >= self.height as isize {
                        continue;
                    }
                    for dx in -r..=r {
                        let qx = x as isize + dx;
                        if qx < 0 || qx >= self.width as isize {
                            continue;
                        }
                        let v = c[self.tap(dx, dy)];
                        if v != 0.0 {
                            let t = coarse.tap(qx / 2 - cx, qy / 2 - cy);
                            coarse.coeffs[cp * 9 + t] += v;
                        }
                    }
                }
            }
        }
        coarse
    }

    /// Dense copy of the operator (for the coarsest level), row-major n × n.
    fn to_dense(&self) -> Vec<f64> {
        let n = self.width * self.height;
        let mut m = vec![0.0; n * n];
        let taps = self.taps();
        let r = self.radius as isize;
        for y in 0..self.height {
            for x in 0..self.width {
                let p = y * self.width + x;
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (qx, qy) = (x as isize + dx, y as isize + dy);
                        if qx < 0
                            || qy < 0
                            || qx >= self.width as isize
                            || qy >= self.height as isize
                        {
                            continue;
                        }
                        let q = qy as usize * self.width + qx as usize;
                        m[p * n + q] += self.coeffs[p * taps + self.tap(dx, dy)];
                    }
                }
            }
        }
        m
    }
}

/// Dense Cholesky factor (lower, row-major) with a tiny pivot floor, so a numerically
/// semi-definite coarsest level still gives a usable (symmetric) preconditioner.
fn cholesky(mut m: Vec<f64>, n: usize) -> Vec<f64> {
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

fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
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

/// The multigrid hierarchy of one operator.
pub struct Hierarchy {
    levels: Vec<Stencil>,
    coarsest: Vec<f64>,
    /// Scale of the coarse-grid correction: unsmoothed aggregation under-corrects smooth
    /// error, and a factor above 1 restores much of the lost convergence (it keeps the
    /// V-cycle symmetric).
    correction_scale: f64,
}

/// Largest coarsest level solved densely.
const COARSEST_UNKNOWNS: usize = 200;

impl Hierarchy {
    pub fn new(fine: Stencil) -> Self {
        let mut levels = vec![fine];
        while {
            let l = levels.last().unwrap();
            l.width * l.height > COARSEST_UNKNOWNS && (l.width > 1 || l.height > 1)
        } {
            let c = levels.last().unwrap().coarsen();
            levels.push(c);
        }
        let last = levels.last().unwrap();
        let n = last.width * last.height;
        let coarsest = cholesky(last.to_dense(), n);
        Hierarchy {
            levels,
            coarsest,
            correction_scale: 1.6,
        }
    }

    pub fn fine(&self) -> &Stencil {
        &self.levels[0]
    }

    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// x = M⁻¹ b, one symmetric V-cycle from a zero start.
    fn vcycle(&self, level: usize, b: &[f64], x: &mut [f64]) {
        let a = &self.levels[level];
        x.iter_mut().for_each(|v| *v = 0.0);
        if level + 1 == self.levels.len() {
            let n = a.width * a.height;
            let mut rhs: Vec<f64> = (0..n)
                .map(|p| b[a.pad_index(p % a.width, p / a.width)])
                .collect();
            cholesky_solve(&self.coarsest, n, &mut rhs);
            for (p, v) in rhs.into_iter().enumerate() {
                x[a.pad_index(p % a.width, p / a.width)] = v;
            }
            return;
        }
        let offs = a.padded_offsets();
        a.gauss_seidel(x, b, &offs, true);
        let mut ax = vec![0.0; a.padded_len()];
        a.apply(x, &mut ax);
        let c = &self.levels[level + 1];
        let mut bc = vec![0.0; c.padded_len()];
        for y in 0..a.height {
            for xi in 0..a.width {
                let p = a.pad_index(xi, y);
                bc[c.pad_index(xi / 2, y / 2)] += b[p] - ax[p];
            }
        }
        let mut xc = vec![0.0; c.padded_len()];
        self.vcycle(level + 1, &bc, &mut xc);
        for y in 0..a.height {
            for xi in 0..a.width {
                x[a.pad_index(xi, y)] += self.correction_scale * xc[c.pad_index(xi / 2, y / 2)];
            }
        }
        a.gauss_seidel(x, b, &offs, false);
    }
}

/// How a solve went: for debug logs and tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveStats {
    pub iterations: usize,
    /// ‖b − A x‖ / ‖b‖ at the end.
    pub relative_residual: f64,
    pub converged: bool,
    pub levels: usize,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solve A x = b (padded vectors) by multigrid-preconditioned CG from the start `x`, until
/// ‖b − A x‖ ≤ `tolerance`·‖b‖ or `max_iterations`.
pub fn pcg(
    h: &Hierarchy,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
) -> SolveStats {
    let a = h.fine();
    let len = a.padded_len();
    let bnorm = dot(b, b).sqrt();
    let mut stats = SolveStats {
        iterations: 0,
        relative_residual: 0.0,
        converged: true,
        levels: h.depth(),
    };
    if bnorm == 0.0 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return stats;
    }
    let mut r = vec![0.0; len];
    a.apply(x, &mut r);
    for (ri, bi) in r.iter_mut().zip(b) {
        *ri = bi - *ri;
    }
    let mut z = vec![0.0; len];
    let mut q = vec![0.0; len];
    h.vcycle(0, &r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut rnorm = dot(&r, &r).sqrt();
    while rnorm > tolerance * bnorm && stats.iterations < max_iterations {
        a.apply(&p, &mut q);
        let pq = dot(&p, &q);
        if pq <= 0.0 || !pq.is_finite() {
            break;
        }
        let alpha = rz / pq;
        for i in 0..len {
            x[i] += alpha * p[i];
            r[i] -= alpha * q[i];
        }
        rnorm = dot(&r, &r).sqrt();
        stats.iterations += 1;
        if rnorm <= tolerance * bnorm {
            break;
        }
        h.vcycle(0, &r, &mut z);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..len {
            p[i] = z[i] + beta * p[i];
        }
    }
    stats.relative_residual = rnorm / bnorm;
    stats.converged = rnorm <= tolerance * bnorm;
    stats
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 5-point Poisson plus a small mass term on a few pixels: a badly conditioned SPD system.
    fn poisson(w: usize, h: usize) -> Stencil {
        let mut s = Stencil::new(w, h, 2);
        let taps = s.taps();
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                for (dx, dy) in [(1isize, 0isize), (-1, 0), (0, 1), (0, -1)] {
                    let (qx, qy) = (x as isize + dx, y as isize + dy);
                    if qx >= 0 && qy >= 0 && qx < w as isize && qy < h as isize {
                        let t = s.tap(dx, dy);
                        s.coeffs[p * taps + t] -= 1.0;
                        s.add_diagonal(p, 1.0);
                    }
                }
            }
        }
        s.add_diagonal(0, 1e-3);
        s.add_diagonal(w * h - 1, 1e-3);
        s
    }

    #[test]
    fn galerkin_coarsening_preserves_the_energy_of_piecewise_constant_vectors() {
        let fine = poisson(9, 7);
        let coarse = fine.coarsen();
        // xᵀ A_c x must equal (P x)ᵀ A (P x).
        let xc: Vec<f64> = (0..coarse.padded_len())
            .map(|i| ((i * 7) % 5) as f64)
            .collect();
        let mut xc_clean = vec![0.0; coarse.padded_len()];
        let mut xf = vec![0.0; fine.padded_len()];
        for y in 0..fine.height {
            for x in 0..fine.width {
                let v = xc[coarse.pad_index(x / 2, y / 2)];
                xf[fine.pad_index(x, y)] = v;
                xc_clean[coarse.pad_index(x / 2, y / 2)] = v;
            }
        }
        let mut af = vec![0.0; fine.padded_len()];
        fine.apply(&xf, &mut af);
        let mut ac = vec![0.0; coarse.padded_len()];
        coarse.apply(&xc_clean, &mut ac);
        let ef = dot(&xf, &af);
        let ec = dot(&xc_clean, &ac);
        assert!((ef - ec).abs() < 1e-9 * ef.abs().max(1.0), "{ef} vs {ec}");
    }

    #[test]
    fn pcg_reaches_its_tolerance_on_a_nearly_singular_system() {
        let (w, h) = (64, 48);
        let a = poisson(w, h);
        let hier = Hierarchy::new(a.clone());
        let mut b = vec![0.0; a.padded_len()];
        b[a.pad_index(3, 5)] = 1.0;
        b[a.pad_index(60, 40)] = -0.5;
        let mut x = vec![0.0; a.padded_len()];
        let stats = pcg(&hier, &b, &mut x, 1e-8, 500);
        assert!(stats.converged, "{stats:?}");
        // Independently recompute the residual.
        let mut ax = vec![0.0; a.padded_len()];
        a.apply(&x, &mut ax);
        let res: f64 = ax
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(res <= 1.01e-8 * dot(&b, &b).sqrt(), "residual {res}");
        assert!(stats.iterations < 100, "{stats:?}");
    }

    #[test]
    fn dense_cholesky_solves() {
        let m = vec![4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let l = cholesky(m.clone(), 3);
        let mut b = vec![1.0, 2.0, 3.0];
        cholesky_solve(&l, 3, &mut b);
        for i in 0..3 {
            let s: f64 = (0..3).map(|j| m[i * 3 + j] * b[j]).sum();
            assert!((s - [1.0, 2.0, 3.0][i]).abs() < 1e-12);
        }
    }
}

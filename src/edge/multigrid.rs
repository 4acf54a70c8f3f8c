//! Aggregation multigrid preconditioned conjugate gradient for the matting system of
//! [`super::propagation`].
//!
//! Why multigrid: the matting system (L + λD) is nearly singular (λ = 1e-3; constants and
//! locally affine functions of the guide cost almost nothing under L), so Jacobi-PCG needs
//! thousands of iterations. The preconditioner is one symmetric V-cycle of aggregation
//! multigrid: 3×3 node aggregates, a tentative prolongator that carries the near-null
//! vectors [1, guide] (orthonormalised per aggregate, as in smoothed aggregation — so the
//! coarse levels represent "a + b·I" exactly, the modes plain constant aggregation misses),
//! Galerkin coarse operators A_c = Pᵀ A P, symmetric Gauss–Seidel smoothing and a dense
//! Cholesky solve on the coarsest level. It is symmetric positive definite, so CG stays
//! exact up to its residual tolerance.

pub use super::sparse::Csr;
use super::sparse::{cholesky, cholesky_solve};

/// A symmetric operator on a `width × height` grid: pixel p couples to p + o for offsets o in
/// `[-radius, radius]²` (used to assemble the matting Laplacian).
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

    /// Tap index of offset (dx, dy).
    #[inline]
    pub fn tap(&self, dx: isize, dy: isize) -> usize {
        let s = 2 * self.radius as isize + 1;
        ((dy + self.radius as isize) * s + dx + self.radius as isize) as usize
    }

    /// Add `value` to A(p, p) for interior pixel index `p = y * width + x`.
    pub fn add_diagonal(&mut self, p: usize, value: f64) {
        let taps = self.taps();
        let c = self.centre_tap();
        self.coeffs[p * taps + c] += value;
    }

    /// (A x)_p for pixel p = (x, y) of an unpadded vector; the interior takes a fast path
    /// over contiguous rows, the border checks bounds.
    #[inline]
    fn row_dot(&self, v: &[f64], px: usize, py: usize) -> f64 {
        let (w, h, r) = (self.width, self.height, self.radius);
        let side = 2 * r + 1;
        let p = py * w + px;
        let c = &self.coeffs[p * side * side..][..side * side];
        let mut s = 0.0;
        if r == 2 && px >= 2 && py >= 2 && px + 2 < w && py + 2 < h {
            // The matting stencil's interior: fixed-size rows the compiler can unroll.
            let c: &[f64; 25] = c.try_into().expect("25 taps");
            for ky in 0..5 {
                let base = (py + ky - 2) * w + px - 2;
                let vs: &[f64; 5] = v[base..base + 5].try_into().expect("5 values");
                let cs = &c[ky * 5..ky * 5 + 5];
                s += cs[0] * vs[0] + cs[1] * vs[1] + cs[2] * vs[2] + cs[3] * vs[3] + cs[4] * vs[4];
            }
        } else if px >= r && py >= r && px + r < w && py + r < h {
            for ky in 0..side {
                let base = (py + ky - r) * w + px - r;
                let vs = &v[base..base + side];
                let cs = &c[ky * side..(ky + 1) * side];
                s += cs.iter().zip(vs).map(|(a, b)| a * b).sum::<f64>();
            }
        } else {
            for ky in 0..side {
                let qy = py as isize + ky as isize - r as isize;
                if qy < 0 || qy >= h as isize {
                    continue;
                }
                for kx in 0..side {
                    let qx = px as isize + kx as isize - r as isize;
                    if qx < 0 || qx >= w as isize {
                        continue;
                    }
                    s += c[ky * side + kx] * v[qy as usize * w + qx as usize];
                }
            }
        }
        s
    }

    /// out = A x over unpadded pixel vectors.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        for py in 0..self.height {
            for px in 0..self.width {
                out[py * self.width + px] = self.row_dot(x, px, py);
            }
        }
    }

    /// One Gauss–Seidel sweep for A x = b, lexicographic or reversed.
    fn gauss_seidel(&self, x: &mut [f64], b: &[f64], forward: bool) {
        let taps = self.taps();
        let centre = self.centre_tap();
        let mut visit = |px: usize, py: usize| {
            let p = py * self.width + px;
            let d = self.coeffs[p * taps + centre];
            if d > 0.0 {
                let residual = b[p] - self.row_dot(x, px, py);
                x[p] += residual / d;
            }
        };
        if forward {
            for py in 0..self.height {
                for px in 0..self.width {
                    visit(px, py);
                }
            }
        } else {
            for py in (0..self.height).rev() {
                for px in (0..self.width).rev() {
                    visit(px, py);
                }
            }
        }
    }

    /// The operator as a CSR matrix over pixels `y * width + x` (unpadded).
    pub fn to_csr(&self) -> Csr {
        let n = self.width * self.height;
        let taps = self.taps();
        let r = self.radius as isize;
        let mut m = Csr {
            n,
            row_ptr: Vec::with_capacity(n + 1),
            cols: Vec::with_capacity(n * taps),
            vals: Vec::with_capacity(n * taps),
        };
        m.row_ptr.push(0);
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
                        let v = self.coeffs[p * taps + self.tap(dx, dy)];
                        if v != 0.0 || (dx == 0 && dy == 0) {
                            m.cols.push(qy as usize * self.width + qx as usize);
                            m.vals.push(v);
                        }
                    }
                }
                m.row_ptr.push(m.cols.len());
            }
        }
        m
    }
}

/// One level of the hierarchy: its operator over `nodes_w × nodes_h` nodes of `dofs` unknowns
/// each (unknown `node * dofs + d`), and the near-null vectors it must represent.
struct Level {
    a: Csr,
    diag: Vec<f64>,
    nodes_w: usize,
    nodes_h: usize,
    dofs: usize,
    /// Near-null vectors, each of length `a.n`.
    near_null: Vec<Vec<f64>>,
}

/// Nodes per aggregate side.
const AGGREGATE: usize = 3;
/// Largest coarsest level solved densely (unknowns).
const COARSEST_UNKNOWNS: usize = 400;

/// Tentative prolongator over 3×3 node aggregates: per aggregate, the near-null vectors
/// restricted to it, orthonormalised (Gram–Schmidt); their coefficients become the coarse
/// near-null vectors. A dependent vector (e.g. a flat guide) gets a zero column.
fn tentative(level: &Level) -> (Csr, Vec<Vec<f64>>, usize, usize) {
    let (w, h, dofs) = (level.nodes_w, level.nodes_h, level.dofs);
    let (cw, ch) = (w.div_ceil(AGGREGATE), h.div_ceil(AGGREGATE));
    let nv = level.near_null.len();
    let nc = cw * ch * nv;
    // Rows of P: for each fine unknown, its nv entries in its aggregate's columns.
    let mut p_vals = vec![0.0; level.a.n * nv];
    let mut coarse_null = vec![vec![0.0; nc]; nv];
    let mut members = Vec::new();
    for cy in 0..ch {
        for cx in 0..cw {
            members.clear();
            for y in cy * AGGREGATE..((cy + 1) * AGGREGATE).min(h) {
                for x in cx * AGGREGATE..((cx + 1) * AGGREGATE).min(w) {
                    for d in 0..dofs {
                        members.push((y * w + x) * dofs + d);
                    }
                }
            }
            let agg = cy * cw + cx;
            let mut q: Vec<Vec<f64>> = Vec::with_capacity(nv);
            for (j, v) in level.near_null.iter().enumerate() {
                let mut col: Vec<f64> = members.iter().map(|&i| v[i]).collect();
                let norm0 = col.iter().map(|c| c * c).sum::<f64>().sqrt();
                for (i, qi) in q.iter().enumerate() {
                    let r: f64 = qi.iter().zip(&col).map(|(a, b)| a * b).sum();
                    coarse_null[j][agg * nv + i] = r;
                    col.iter_mut().zip(qi).for_each(|(c, a)| *c -= r * a);
                }
                let norm = col.iter().map(|c| c * c).sum::<f64>().sqrt();
                if norm > 1e-6 * norm0.max(1e-300) {
                    col.iter_mut().for_each(|c| *c /= norm);
                    coarse_null[j][agg * nv + j] = norm;
                } else {
                    col.iter_mut().for_each(|c| *c = 0.0);
                }
                q.push(col);
            }
            for (m, &i) in members.iter().enumerate() {
                for (j, qj) in q.iter().enumerate() {
                    p_vals[i * nv + j] = qj[m];
                }
            }
        }
    }
    let mut p = Csr {
        n: level.a.n,
        row_ptr: vec![0],
        cols: Vec::with_capacity(level.a.n * nv),
        vals: Vec::with_capacity(level.a.n * nv),
    };
    for i in 0..level.a.n {
        let node = i / dofs;
        let agg = (node / w / AGGREGATE) * cw + (node % w) / AGGREGATE;
        for j in 0..nv {
            p.cols.push(agg * nv + j);
            p.vals.push(p_vals[i * nv + j]);
        }
        p.row_ptr.push(p.cols.len());
    }
    (p, coarse_null, cw, ch)
}

/// The multigrid hierarchy of one operator.
pub struct Hierarchy {
    /// The finest operator in stencil form: the same matrix as `levels[0].a`, applied
    /// without column indices (half the memory traffic of CSR on the level that dominates).
    fine_stencil: Option<Stencil>,
    levels: Vec<Level>,
    prolong: Vec<Csr>,
    restrict: Vec<Csr>,
    coarsest: Vec<f64>,
    /// 1 = V-cycle, 2 = W-cycle.
    cycle_index: usize,
    /// Scale of the coarse correction (keeps the cycle symmetric).
    correction_scale: f64,
}

impl Hierarchy {
    /// Hierarchy of `a` (over a `width × height` pixel grid), built to represent the
    /// `near_null` vectors (e.g. the constant and the guide) on every level.
    pub fn new(a: Csr, width: usize, height: usize, near_null: Vec<Vec<f64>>) -> Self {
        Self::build(a, None, width, height, near_null)
    }

    /// Hierarchy of a stencil operator (its finest level is applied in stencil form).
    pub fn from_stencil(a: Stencil, near_null: Vec<Vec<f64>>) -> Self {
        let (w, h) = (a.width, a.height);
        Self::build(a.to_csr(), Some(a), w, h, near_null)
    }

    fn build(
        a: Csr,
        fine_stencil: Option<Stencil>,
        width: usize,
        height: usize,
        near_null: Vec<Vec<f64>>,
    ) -> Self {
        let diag = a.diagonal();
        let mut levels = vec![Level {
            a,
            diag,
            nodes_w: width,
            nodes_h: height,
            dofs: 1,
            near_null,
        }];
        let mut prolong = Vec::new();
        let mut restrict = Vec::new();
        loop {
            let l = levels.last().unwrap();
            if l.a.n <= COARSEST_UNKNOWNS || (l.nodes_w == 1 && l.nodes_h == 1) {
                break;
            }
            let (p, coarse_null, cw, ch) = tentative(l);
            let nc = cw * ch * l.near_null.len();
            let pt = p.transpose(nc);
            let mut ac = pt.multiply(&l.a.multiply(&p, nc), nc);
            // Zero columns of P (dependent near-null vectors) leave empty coarse rows: pin
            // them to the identity so the level stays definite.
            let mut diag = ac.diagonal();
            // (A row with no stored diagonal is empty; its right-hand side is always 0.)
            for (i, d) in diag.iter_mut().enumerate() {
                if *d <= 0.0 {
                    let mut row = ac.row_ptr[i]..ac.row_ptr[i + 1];
                    if let Some(k) = row.find(|&k| ac.cols[k] == i) {
                        ac.vals[k] = 1.0;
                    }
                    *d = 1.0;
                }
            }
            let dofs = coarse_null.len();
            levels.push(Level {
                a: ac,
                diag,
                nodes_w: cw,
                nodes_h: ch,
                dofs,
                near_null: coarse_null,
            });
            prolong.push(p);
            restrict.push(pt);
        }
        let last = &levels.last().unwrap().a;
        let coarsest = cholesky(last.to_dense(), last.n);
        if fine_stencil.is_some() {
            // The stencil replaces the finest CSR matrix; keep only its size.
            let n = levels[0].a.n;
            levels[0].a = Csr {
                n,
                row_ptr: Vec::new(),
                cols: Vec::new(),
                vals: Vec::new(),
            };
        }
        Hierarchy {
            fine_stencil,
            levels,
            prolong,
            restrict,
            coarsest,
            // Measured on a 180×180 photograph crop (ZS sparse map, tolerance 1e-3): V-cycle
            // 44 iterations, V-cycle with correction ×1.5 32, W-cycle 26 at the same cost.
            cycle_index: 2,
            correction_scale: 1.0,
        }
    }

    /// y = A x on the finest level.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        match &self.fine_stencil {
            Some(s) => s.apply(x, out),
            None => self.levels[0].a.apply(x, out),
        }
    }

    pub fn unknowns(&self) -> usize {
        self.levels[0].a.n
    }

    fn smooth(&self, level: usize, x: &mut [f64], b: &[f64], forward: bool) {
        match (&self.fine_stencil, level) {
            (Some(s), 0) => s.gauss_seidel(x, b, forward),
            _ => {
                let l = &self.levels[level];
                l.a.gauss_seidel(&l.diag, x, b, forward)
            }
        }
    }

    fn apply_level(&self, level: usize, x: &[f64], out: &mut [f64]) {
        if level == 0 {
            self.apply(x, out)
        } else {
            self.levels[level].a.apply(x, out)
        }
    }

    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// x = M⁻¹ b, one symmetric V-cycle from a zero start.
    fn vcycle(&self, level: usize, b: &[f64], x: &mut [f64]) {
        let l = &self.levels[level];
        if level + 1 == self.levels.len() {
            x.copy_from_slice(b);
            cholesky_solve(&self.coarsest, l.a.n, x);
            return;
        }
        x.iter_mut().for_each(|v| *v = 0.0);
        self.smooth(level, x, b, true);
        let mut r = vec![0.0; l.a.n];
        self.apply_level(level, x, &mut r);
        r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
        let rt = &self.restrict[level];
        let mut bc = vec![0.0; rt.n];
        rt.apply(&r, &mut bc);
        let mut xc = vec![0.0; rt.n];
        self.vcycle(level + 1, &bc, &mut xc);
        if self.cycle_index > 1 && level + 2 < self.levels.len() {
            // W-cycle: a second coarse pass on what the first left.
            let c = &self.levels[level + 1].a;
            let mut rc = vec![0.0; c.n];
            c.apply(&xc, &mut rc);
            rc.iter_mut().zip(&bc).for_each(|(ri, bi)| *ri = bi - *ri);
            let mut dc = vec![0.0; c.n];
            self.vcycle(level + 1, &rc, &mut dc);
            xc.iter_mut().zip(&dc).for_each(|(a, d)| *a += d);
        }
        let p = &self.prolong[level];
        p.apply(&xc, &mut r);
        let scale = self.correction_scale;
        x.iter_mut().zip(&r).for_each(|(xi, ci)| *xi += scale * ci);
        self.smooth(level, x, b, false);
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

/// Solve A x = b by multigrid-preconditioned CG from the start `x`, until
/// ‖b − A x‖ ≤ `tolerance`·‖b‖ or `max_iterations`.
pub fn pcg(
    h: &Hierarchy,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
) -> SolveStats {
    let len = h.unknowns();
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
    h.apply(x, &mut r);
    r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
    let mut z = vec![0.0; len];
    let mut q = vec![0.0; len];
    h.vcycle(0, &r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut rnorm = dot(&r, &r).sqrt();
    while rnorm > tolerance * bnorm && stats.iterations < max_iterations {
        h.apply(&p, &mut q);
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

    /// 5-point Poisson plus a small mass term on two pixels: a badly conditioned SPD system.
    fn poisson(w: usize, h: usize) -> Csr {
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
        s.to_csr()
    }

    #[test]
    fn galerkin_operator_matches_the_energy_of_prolongated_vectors() {
        let (w, h) = (40, 37);
        let a = poisson(w, h);
        let ramp: Vec<f64> = (0..w * h).map(|p| (p % w) as f64 / w as f64).collect();
        let hier = Hierarchy::new(a.clone(), w, h, vec![vec![1.0; w * h], ramp]);
        let (p, ac) = (&hier.prolong[0], &hier.levels[1].a);
        // Coarse unknowns whose P column is zero (a ramp constant over a one-column
        // aggregate) are pinned to the identity: leave them out of the comparison.
        let live: Vec<bool> = {
            let pt = &hier.restrict[0];
            (0..ac.n)
                .map(|c| {
                    pt.vals[pt.row_ptr[c]..pt.row_ptr[c + 1]]
                        .iter()
                        .any(|&v| v != 0.0)
                })
                .collect()
        };
        assert!(live.iter().filter(|&&l| l).count() > ac.n / 2);
        let xc: Vec<f64> = (0..ac.n)
            .map(|i| {
                if live[i] {
                    ((i * 7) % 5) as f64 - 2.0
                } else {
                    0.0
                }
            })
            .collect();
        let mut xf = vec![0.0; a.n];
        p.apply(&xc, &mut xf);
        let mut af = vec![0.0; a.n];
        a.apply(&xf, &mut af);
        let mut acx = vec![0.0; ac.n];
        ac.apply(&xc, &mut acx);
        let (ef, ec) = (dot(&xf, &af), dot(&xc, &acx));
        assert!((ef - ec).abs() < 1e-9 * ef.abs().max(1.0), "{ef} vs {ec}");
        // P has orthonormal columns per aggregate: Pᵀ P = I.
        let ptp = hier.restrict[0].multiply(p, ac.n);
        for (i, &is_live) in live.iter().enumerate() {
            for k in ptp.row_ptr[i]..ptp.row_ptr[i + 1] {
                let want = if ptp.cols[k] == i && is_live {
                    1.0
                } else {
                    0.0
                };
                assert!((ptp.vals[k] - want).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn pcg_reaches_its_tolerance_on_a_nearly_singular_system() {
        let (w, h) = (64, 48);
        let a = poisson(w, h);
        let hier = Hierarchy::new(a.clone(), w, h, vec![vec![1.0; w * h]]);
        let mut b = vec![0.0; a.n];
        b[5 * w + 3] = 1.0;
        b[40 * w + 60] = -0.5;
        let mut x = vec![0.0; a.n];
        let stats = pcg(&hier, &b, &mut x, 1e-8, 500);
        assert!(stats.converged, "{stats:?}");
        assert!(stats.levels >= 2, "{stats:?}");
        // Independently recompute the residual.
        let mut ax = vec![0.0; a.n];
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
    fn stencil_and_csr_forms_agree() {
        let (w, h) = (9, 7);
        let mut s = Stencil::new(w, h, 2);
        for (i, c) in s.coeffs.iter_mut().enumerate() {
            *c = ((i * 37) % 11) as f64 - 5.0;
        }
        let csr = s.to_csr();
        let x: Vec<f64> = (0..w * h).map(|i| (i as f64 * 0.37).sin()).collect();
        let (mut a, mut b) = (vec![0.0; w * h], vec![0.0; w * h]);
        s.apply(&x, &mut a);
        csr.apply(&x, &mut b);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-12);
        }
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

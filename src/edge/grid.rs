//! Block-stencil operators on node grids, the storage every level of [`super::multigrid`]
//! works on: node (x, y) carries `dofs` unknowns and couples to the nodes within `radius`.
//!
//! Why this layout: coefficients and vectors are padded planes (structure of arrays, one
//! plane per tap and dof pair, a zero halo of `radius` nodes), so an operator row pass is a
//! few branch-free, vectorisable multiply-adds over contiguous rows, instead of a gathered
//! dot product per unknown. Gauss–Seidel keeps its lexicographic order: per row, the
//! couplings to other rows are gathered in one vectorised pass, and only the in-row ones
//! stay sequential.

use std::ops::{Add, AddAssign, Div, Mul, Sub};

/// The float types a level is stored in (f64 for the CG operator, f32 in the preconditioner).
pub trait Real:
    Copy
    + Default
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + AddAssign
    + Send
    + Sync
    + 'static
{
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
}

impl Real for f32 {
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
}

impl Real for f64 {
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
}

/// A block-stencil operator: A(node·di, (node + offset_t)·dj) for taps t over
/// `[-radius, radius]²`.
#[derive(Clone, Debug)]
pub struct GridOperator<T> {
    pub nodes_w: usize,
    pub nodes_h: usize,
    pub dofs: usize,
    pub radius: usize,
    /// Padded plane width and height (`nodes + 2·radius`).
    pub pw: usize,
    pub ph: usize,
    /// `coeffs[((tap · dofs + di) · dofs + dj) · plane + padded(node)]`; zero in the halo and
    /// wherever the neighbour lies outside the grid.
    pub coeffs: Vec<T>,
}

impl<T: Real> GridOperator<T> {
    pub fn new(nodes_w: usize, nodes_h: usize, dofs: usize, radius: usize) -> Self {
        let (pw, ph) = (nodes_w + 2 * radius, nodes_h + 2 * radius);
        let taps = (2 * radius + 1).pow(2);
        GridOperator {
            nodes_w,
            nodes_h,
            dofs,
            radius,
            pw,
            ph,
            coeffs: vec![T::default(); taps * dofs * dofs * pw * ph],
        }
    }

    pub fn taps(&self) -> usize {
        (2 * self.radius + 1).pow(2)
    }

    pub fn centre_tap(&self) -> usize {
        self.taps() / 2
    }

    /// Length of one padded plane.
    pub fn plane(&self) -> usize {
        self.pw * self.ph
    }

    /// Length of a padded vector (`dofs` planes).
    pub fn vector_len(&self) -> usize {
        self.dofs * self.plane()
    }

    /// Unknowns (nodes × dofs).
    pub fn unknowns(&self) -> usize {
        self.nodes_w * self.nodes_h * self.dofs
    }

    /// Padded index of node (x, y).
    #[inline]
    pub fn padded(&self, x: usize, y: usize) -> usize {
        (y + self.radius) * self.pw + x + self.radius
    }

    /// (dx, dy) of tap t.
    #[inline]
    pub fn offset(&self, t: usize) -> (isize, isize) {
        let side = 2 * self.radius + 1;
        let r = self.radius as isize;
        ((t % side) as isize - r, (t / side) as isize - r)
    }

    /// Start of the coefficient plane of (tap, di, dj).
    #[inline]
    pub fn plane_start(&self, t: usize, di: usize, dj: usize) -> usize {
        ((t * self.dofs + di) * self.dofs + dj) * self.plane()
    }

    /// Where A(node·di, (node + offset_t)·dj) is read from, for the padded index p of
    /// node. The operator is symmetric, so lower couplings (earlier taps, earlier dofs of the
    /// centre) are read from the neighbour's upper plane: exactly symmetric, and a pass
    /// streams half the coefficients (the mirrored reads hit rows still in cache).
    #[inline]
    pub fn coef_index(&self, t: usize, di: usize, dj: usize, p: usize) -> usize {
        let centre = self.centre_tap();
        if t < centre || (t == centre && dj < di) {
            let (dx, dy) = self.offset(t);
            let q = (p as isize + dy * self.pw as isize + dx) as usize;
            self.plane_start(self.taps() - 1 - t, dj, di) + q
        } else {
            self.plane_start(t, di, dj) + p
        }
    }

    /// [`Self::coef_index`] minus p (the index is p plus a constant per coupling).
    #[inline]
    pub fn coef_base(&self, t: usize, di: usize, dj: usize) -> usize {
        let p0 = self.padded(0, 0) + self.radius * (self.pw + 1);
        self.coef_index(t, di, dj, p0) - p0
    }

    /// A(node·di, (node + offset_t)·dj).
    #[inline]
    pub fn get(&self, t: usize, di: usize, dj: usize, x: usize, y: usize) -> T {
        self.coeffs[self.coef_index(t, di, dj, self.padded(x, y))]
    }

    #[inline]
    pub fn add(&mut self, t: usize, di: usize, dj: usize, x: usize, y: usize, v: T) {
        let i = self.plane_start(t, di, dj) + self.padded(x, y);
        self.coeffs[i] += v;
    }

    /// The same operator in another float type.
    pub fn convert<U: Real>(&self) -> GridOperator<U> {
        GridOperator {
            nodes_w: self.nodes_w,
            nodes_h: self.nodes_h,
            dofs: self.dofs,
            radius: self.radius,
            pw: self.pw,
            ph: self.ph,
            coeffs: self
                .coeffs
                .iter()
                .map(|&c| U::from_f64(c.to_f64()))
                .collect(),
        }
    }

    /// Padded vector from an unpadded node-major one (`node · dofs + d`).
    pub fn pad<U: Real>(&self, v: &[f64]) -> Vec<U> {
        let mut out = vec![U::default(); self.vector_len()];
        self.pad_into(v, &mut out);
        out
    }

    /// [`Self::pad`] into an existing padded vector.
    pub fn pad_into<U: Real>(&self, v: &[f64], out: &mut [U]) {
        let plane = self.plane();
        for y in 0..self.nodes_h {
            for x in 0..self.nodes_w {
                for d in 0..self.dofs {
                    out[d * plane + self.padded(x, y)] =
                        U::from_f64(v[(y * self.nodes_w + x) * self.dofs + d]);
                }
            }
        }
    }

    /// Inverse of [`Self::pad`].
    pub fn unpad<U: Real>(&self, v: &[U], out: &mut [f64]) {
        let plane = self.plane();
        for y in 0..self.nodes_h {
            for x in 0..self.nodes_w {
                for d in 0..self.dofs {
                    out[(y * self.nodes_w + x) * self.dofs + d] =
                        v[d * plane + self.padded(x, y)].to_f64();
                }
            }
        }
    }

    /// Σ over the couplings (dx, dy, di, dj) accepted by `taken` of A·x, for row y of dof di, added to
    /// `acc` (length nodes_w). Accumulates in the vector type `A`.
    #[inline]
    fn accumulate_row<A: Real, V: Real + Into<A>>(
        &self,
        x: &[V],
        y: usize,
        di: usize,
        taken: impl Fn(isize, isize, usize, usize) -> bool,
        acc: &mut [A],
    ) where
        T: Into<A>,
    {
        let plane = self.plane();
        let row = self.padded(0, y);
        let w = self.nodes_w;
        for t in 0..self.taps() {
            let (dx, dy) = self.offset(t);
            let shifted = (row as isize + dy * self.pw as isize + dx) as usize;
            for dj in 0..self.dofs {
                if !taken(dx, dy, di, dj) {
                    continue;
                }
                let c = &self.coeffs[self.coef_index(t, di, dj, row)..][..w];
                let v = &x[dj * plane + shifted..][..w];
                for ((a, &ci), &vi) in acc.iter_mut().zip(c).zip(v) {
                    *a += ci.into() * vi.into();
                }
            }
        }
    }

    /// out = A x over padded vectors (the halo of `out` is left zero).
    pub fn apply<A: Real>(&self, x: &[A], out: &mut [A])
    where
        T: Into<A>,
    {
        let plane = self.plane();
        let w = self.nodes_w;
        let mut acc = vec![A::default(); w];
        out.iter_mut().for_each(|o| *o = A::default());
        for di in 0..self.dofs {
            for y in 0..self.nodes_h {
                acc.iter_mut().for_each(|a| *a = A::default());
                self.accumulate_row(x, y, di, |_, _, _, _| true, &mut acc);
                let start = di * plane + self.padded(0, y);
                out[start..start + w].copy_from_slice(&acc);
            }
        }
    }

    /// out = A x over unpadded node-major vectors.
    pub fn apply_unpadded(&self, x: &[f64], out: &mut [f64])
    where
        T: Into<f64>,
    {
        let xp = self.pad::<f64>(x);
        let mut op = vec![0.0; self.vector_len()];
        self.apply(&xp, &mut op);
        self.unpad(&op, out);
    }

    /// 1 / A(u, u) per unknown (padded, 0 where the diagonal is not positive: such rows are
    /// left alone by Gauss–Seidel).
    pub fn inverse_diagonal(&self) -> Vec<T> {
        let plane = self.plane();
        let c = self.centre_tap();
        let mut inv = vec![T::default(); self.vector_len()];
        for d in 0..self.dofs {
            for y in 0..self.nodes_h {
                for x in 0..self.nodes_w {
                    let p = self.padded(x, y);
                    let a = self.coeffs[self.plane_start(c, d, d) + p];
                    if a > T::default() {
                        inv[d * plane + p] = T::from_f64(1.0) / a;
                    }
                }
            }
        }
        inv
    }

    /// One Gauss–Seidel sweep for A x = b in node-major lexicographic order (node, then
    /// dof), or exactly reversed; `inv_diag` from [`Self::inverse_diagonal`].
    pub fn gauss_seidel(&self, inv_diag: &[T], x: &mut [T], b: &[T], forward: bool) {
        let (w, h, dofs) = (self.nodes_w, self.nodes_h, self.dofs);
        let plane = self.plane();
        // Per dof: b minus the couplings to other rows (gathered row-wise, vectorised).
        let mut s = vec![T::default(); w * dofs];
        // The in-row couplings of dof di: (dx, coefficient plane start, dj).
        let in_row: Vec<Vec<(isize, usize, usize)>> = (0..dofs)
            .map(|di| {
                (0..self.taps())
                    .filter(|&t| self.offset(t).1 == 0)
                    .flat_map(|t| {
                        (0..dofs).map(move |dj| (self.offset(t).0, self.coef_base(t, di, dj), dj))
                    })
                    .collect()
            })
            .collect();
        for step in 0..h {
            let y = if forward { step } else { h - 1 - step };
            let row = self.padded(0, y);
            for di in 0..dofs {
                let acc = &mut s[di * w..(di + 1) * w];
                acc.iter_mut().for_each(|a| *a = T::default());
                self.accumulate_row(x, y, di, |_, dy, _, _| dy != 0, acc);
                let b_row = &b[di * plane + row..][..w];
                acc.iter_mut().zip(b_row).for_each(|(a, &bv)| *a = bv - *a);
            }
            for k in 0..w {
                let xi = if forward { k } else { w - 1 - k };
                let p = row + xi;
                for m in 0..dofs {
                    let di = if forward { m } else { dofs - 1 - m };
                    let inv = inv_diag[di * plane + p];
                    if inv == T::default() {
                        continue;
                    }
                    let mut t = s[di * w + xi];
                    for &(dx, start, dj) in &in_row[di] {
                        let q = (p as isize + dx) as usize;
                        t = t - self.coeffs[start + p] * x[dj * plane + q];
                    }
                    x[di * plane + p] += t * inv;
                }
            }
        }
    }

    /// A forward Gauss–Seidel sweep from x = 0, and the residual r = b − A x it leaves.
    ///
    /// Why: from a zero start the unknowns after the current one are still zero, so the
    /// sweep needs only the lower couplings, and its residual only the upper ones
    /// (r_u = (t_u − A_uu x_u) − Σ_{v>u} A_uv x_v, where t_u is what the sweep solved for):
    /// together one operator pass instead of two.
    pub fn forward_sweep_from_zero(&self, inv_diag: &[T], b: &[T], x: &mut [T], r: &mut [T]) {
        let (w, h, dofs) = (self.nodes_w, self.nodes_h, self.dofs);
        let plane = self.plane();
        x.iter_mut().for_each(|v| *v = T::default());
        r.iter_mut().for_each(|v| *v = T::default());
        let mut s = vec![T::default(); w * dofs];
        let centre = self.centre_tap();
        // In-row lower couplings of dof di: left neighbours, and earlier dofs of the node.
        let lower: Vec<Vec<(isize, usize, usize)>> = (0..dofs)
            .map(|di| {
                (0..self.taps())
                    .filter(|&t| self.offset(t).1 == 0)
                    .flat_map(|t| {
                        let dx = self.offset(t).0;
                        (0..dofs)
                            .filter(move |&dj| dx < 0 || (dx == 0 && dj < di))
                            .map(move |dj| (dx, self.coef_base(t, di, dj), dj))
                    })
                    .collect()
            })
            .collect();
        for y in 0..h {
            let row = self.padded(0, y);
            for di in 0..dofs {
                let acc = &mut s[di * w..(di + 1) * w];
                acc.iter_mut().for_each(|a| *a = T::default());
                self.accumulate_row(x, y, di, |_, dy, _, _| dy < 0, acc);
                let b_row = &b[di * plane + row..][..w];
                acc.iter_mut().zip(b_row).for_each(|(a, &bv)| *a = bv - *a);
            }
            for xi in 0..w {
                let p = row + xi;
                for di in 0..dofs {
                    let mut t = s[di * w + xi];
                    for &(dx, start, dj) in &lower[di] {
                        let q = (p as isize + dx) as usize;
                        t = t - self.coeffs[start + p] * x[dj * plane + q];
                    }
                    let u = di * plane + p;
                    let xu = t * inv_diag[u];
                    x[u] = xu;
                    r[u] = t - self.coeffs[self.coef_base(centre, di, di) + p] * xu;
                }
            }
        }
        let mut acc = vec![T::default(); w];
        for y in 0..h {
            let row = self.padded(0, y);
            for di in 0..dofs {
                acc.iter_mut().for_each(|a| *a = T::default());
                self.accumulate_row(
                    x,
                    y,
                    di,
                    |dx, dy, di, dj| dy > 0 || (dy == 0 && (dx > 0 || (dx == 0 && dj > di))),
                    &mut acc,
                );
                let r_row = &mut r[di * plane + row..][..w];
                r_row
                    .iter_mut()
                    .zip(&acc)
                    .for_each(|(ri, &a)| *ri = *ri - a);
            }
        }
    }

    /// Dense matrix over unpadded node-major unknowns (for the coarsest level).
    pub fn to_dense(&self) -> Vec<f64> {
        let n = self.unknowns();
        let (w, h, dofs) = (self.nodes_w, self.nodes_h, self.dofs);
        let mut m = vec![0.0; n * n];
        for y in 0..h {
            for x in 0..w {
                for t in 0..self.taps() {
                    let (dx, dy) = self.offset(t);
                    let (qx, qy) = (x as isize + dx, y as isize + dy);
                    if qx < 0 || qy < 0 || qx >= w as isize || qy >= h as isize {
                        continue;
                    }
                    let q = qy as usize * w + qx as usize;
                    for di in 0..dofs {
                        for dj in 0..dofs {
                            let u = (y * w + x) * dofs + di;
                            m[u * n + q * dofs + dj] += self.get(t, di, dj, x, y).to_f64();
                        }
                    }
                }
            }
        }
        m
    }
}

/// The tentative prolongator from a level to its 3×3-aggregate coarse level: each fine
/// unknown (node, d) is a combination of its aggregate's `coarse_dofs` unknowns.
pub struct Transfer {
    pub fine_w: usize,
    pub fine_h: usize,
    pub fine_dofs: usize,
    pub coarse_w: usize,
    pub coarse_h: usize,
    pub coarse_dofs: usize,
    /// `vals[(node · fine_dofs + d) · coarse_dofs + j]` (unpadded fine numbering).
    pub vals: Vec<f64>,
    pub vals32: Vec<f32>,
}

/// Nodes per aggregate side.
pub const AGGREGATE: usize = 3;

/// Vectors of a level: `fine` (padded, radius `fine_r`) ↔ coarse (padded, radius 1).
impl Transfer {
    /// bc = Pᵀ r.
    pub fn restrict<T: Real>(
        &self,
        vals: &[T],
        fine: &GridOperator<T>,
        r: &[T],
        coarse: &GridOperator<T>,
        bc: &mut [T],
    ) {
        bc.iter_mut().for_each(|v| *v = T::default());
        let (fp, cp) = (fine.plane(), coarse.plane());
        let (fd, cd) = (self.fine_dofs, self.coarse_dofs);
        for y in 0..self.fine_h {
            for x in 0..self.fine_w {
                let agg = coarse.padded(x / AGGREGATE, y / AGGREGATE);
                let p = fine.padded(x, y);
                let node = y * self.fine_w + x;
                for d in 0..fd {
                    let rv = r[d * fp + p];
                    let row = &vals[(node * fd + d) * cd..][..cd];
                    for (j, &v) in row.iter().enumerate() {
                        bc[j * cp + agg] += v * rv;
                    }
                }
            }
        }
    }

    /// x += P xc.
    pub fn prolong_add<T: Real>(
        &self,
        vals: &[T],
        coarse: &GridOperator<T>,
        xc: &[T],
        fine: &GridOperator<T>,
        x: &mut [T],
    ) {
        let (fp, cp) = (fine.plane(), coarse.plane());
        let (fd, cd) = (self.fine_dofs, self.coarse_dofs);
        for y in 0..self.fine_h {
            for x_ in 0..self.fine_w {
                let agg = coarse.padded(x_ / AGGREGATE, y / AGGREGATE);
                let p = fine.padded(x_, y);
                let node = y * self.fine_w + x_;
                for d in 0..fd {
                    let row = &vals[(node * fd + d) * cd..][..cd];
                    let mut s = T::default();
                    for (j, &v) in row.iter().enumerate() {
                        s += v * xc[j * cp + agg];
                    }
                    x[d * fp + p] += s;
                }
            }
        }
    }

    /// The Galerkin coarse operator Pᵀ A P (radius 1: a fine radius ≤ 3 reaches at most
    /// the neighbouring aggregates). Coarse unknowns whose P column is zero (a dependent
    /// near-null vector) get an identity row so the level stays definite.
    pub fn galerkin(&self, a: &GridOperator<f64>) -> GridOperator<f64> {
        assert!(a.radius <= AGGREGATE);
        let (fw, fh, fd, cd) = (self.fine_w, self.fine_h, self.fine_dofs, self.coarse_dofs);
        let mut ac = GridOperator::<f64>::new(self.coarse_w, self.coarse_h, cd, 1);
        // Every coupling (dx, dy, di, dj) with where its coefficient sits relative to p;
        // couplings to nodes outside the grid are stored as zero, so no bounds checks.
        let couplings: Vec<(isize, isize, usize, usize, usize)> = (0..a.taps())
            .flat_map(|t| {
                let (dx, dy) = a.offset(t);
                (0..fd).flat_map(move |di| {
                    (0..fd).map(move |dj| (dx, dy, di, dj, a.coef_base(t, di, dj)))
                })
            })
            .collect();
        // One aggregate row at a time, coupling by coupling along whole fine rows: every
        // coefficient plane is streamed, not gathered node by node.
        let cw = self.coarse_w;
        let block = 9 * cd * cd;
        let mut row_acc = vec![0.0; cw * block];
        for cy in 0..self.coarse_h {
            row_acc.iter_mut().for_each(|v| *v = 0.0);
            for y in cy * AGGREGATE..((cy + 1) * AGGREGATE).min(fh) {
                let p0 = a.padded(0, y);
                for &(dx, dy, di, dj, base) in &couplings {
                    let plane = &a.coeffs[base + p0..][..fw];
                    let qy = y as isize + dy;
                    if qy < 0 || qy >= fh as isize {
                        continue;
                    }
                    let qy = qy as usize;
                    let crow = (qy / AGGREGATE + 1 - cy) * 3;
                    for (x, &c) in plane.iter().enumerate() {
                        if c == 0.0 {
                            continue;
                        }
                        let qx = (x as isize + dx) as usize;
                        let cx = x / AGGREGATE;
                        let ctap = crow + qx / AGGREGATE + 1 - cx;
                        let pi = &self.vals[((y * fw + x) * fd + di) * cd..][..cd];
                        let qj = &self.vals[((qy * fw + qx) * fd + dj) * cd..][..cd];
                        let local = &mut row_acc[cx * block..][..block];
                        for (i, &pv) in pi.iter().enumerate() {
                            let cp = c * pv;
                            let out = &mut local[(ctap * cd + i) * cd..][..cd];
                            for (l, &qv) in out.iter_mut().zip(qj) {
                                *l += cp * qv;
                            }
                        }
                    }
                }
            }
            for cx in 0..cw {
                let local = &row_acc[cx * block..][..block];
                for t in 0..9 {
                    for i in 0..cd {
                        for j in 0..cd {
                            let v = local[(t * cd + i) * cd + j];
                            if v != 0.0 {
                                ac.add(t, i, j, cx, cy, v);
                            }
                        }
                    }
                }
                for i in 0..cd {
                    let k = ac.plane_start(4, i, i) + ac.padded(cx, cy);
                    if ac.coeffs[k] <= 0.0 {
                        ac.coeffs[k] = 1.0;
                    }
                }
            }
        }
        ac
    }
}

//! Block-stencil operators on node grids, the storage every level of [`super::multigrid`]
//! works on: node (x, y) carries `dofs` unknowns and couples to the nodes within `radius`.
//!
//! Why this layout: coefficients and vectors are padded planes (structure of arrays, one
//! plane per upper tap and dof pair, a zero halo of `radius` nodes), so an operator row pass
//! is a few branch-free, vectorisable multiply-adds over contiguous rows, instead of a
//! gathered dot product per unknown. Gauss–Seidel keeps its lexicographic order: per row, the
//! couplings to other rows are gathered in one vectorised pass, and only the in-row ones
//! stay sequential (on pixel and two-dof levels, with the latest unknowns in registers).

use std::ops::{Add, AddAssign, Div, Mul, Sub};

/// Gauss–Seidel's update of one unknown: t / A_uu, or its old value where the diagonal is
/// not positive (`inv` = 0, see [`GridOperator::inverse_diagonal`]).
#[inline(always)]
fn relax<T: Real>(t: T, inv: T, old: T) -> T {
    if inv == T::default() {
        old
    } else {
        t * inv
    }
}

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
    /// `coeffs[(((tap − centre) · dofs + di) · dofs + dj) · plane + padded(node)]` for the
    /// upper taps only (tap ≥ centre): the operator is symmetric and every lower coupling is
    /// read from its mirror ([`Self::coef_index`]), so storing it would only double what a
    /// clone, a conversion or a pass touches. Zero in the halo and wherever the neighbour
    /// lies outside the grid.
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
            coeffs: vec![T::default(); (taps - taps / 2) * dofs * dofs * pw * ph],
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

    /// Start of the coefficient plane of (tap, di, dj), an upper tap (t ≥ centre).
    #[inline]
    pub fn plane_start(&self, t: usize, di: usize, dj: usize) -> usize {
        debug_assert!(t >= self.centre_tap());
        (((t - self.centre_tap()) * self.dofs + di) * self.dofs + dj) * self.plane()
    }

    /// Whether (t, di, dj) is a lower coupling, stored only as its mirror.
    #[inline]
    fn is_lower(&self, t: usize, di: usize, dj: usize) -> bool {
        let centre = self.centre_tap();
        t < centre || (t == centre && dj < di)
    }

    /// Where A(node·di, (node + offset_t)·dj) is read from, for the padded index p of
    /// node. The operator is symmetric, so lower couplings (earlier taps, earlier dofs of the
    /// centre) are read from the neighbour's upper plane: exactly symmetric, and a pass
    /// streams half the coefficients (the mirrored reads hit rows still in cache).
    #[inline]
    pub fn coef_index(&self, t: usize, di: usize, dj: usize, p: usize) -> usize {
        if self.is_lower(t, di, dj) {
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

    /// Add v to A(node·di, (node + offset_t)·dj). A lower coupling is not stored (its
    /// mirror is): adding to it does nothing, so a symmetric operator may be built by
    /// adding every entry.
    #[inline]
    pub fn add(&mut self, t: usize, di: usize, dj: usize, x: usize, y: usize, v: T) {
        if self.is_lower(t, di, dj) {
            return;
        }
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

    /// The couplings (dx, dy, di, dj) of dof `di` accepted by `taken`, as a row pass reads
    /// them: (coefficient index minus the node's padded index, the neighbour unknown's
    /// padded index minus the node's). Built once per pass, not per row: the tap
    /// arithmetic costs more than a short coarse row.
    fn row_couplings(
        &self,
        di: usize,
        taken: impl Fn(isize, isize, usize, usize) -> bool,
    ) -> Vec<(usize, isize)> {
        let plane = self.plane() as isize;
        let mut list = Vec::new();
        for t in 0..self.taps() {
            let (dx, dy) = self.offset(t);
            for dj in 0..self.dofs {
                if taken(dx, dy, di, dj) {
                    let offset = dj as isize * plane + dy * self.pw as isize + dx;
                    list.push((self.coef_base(t, di, dj), offset));
                }
            }
        }
        list
    }

    /// acc = Σ over `couplings` (from [`Self::row_couplings`]) of A·x for the padded row
    /// that starts at `row` (acc: length nodes_w), summed in the vector type `A`, coupling by
    /// coupling in list order.
    ///
    /// Why blocks of nodes: a block's sums stay in registers across all couplings, so a
    /// coupling costs two loads per node, not two loads plus a load and a store of the sum.
    #[inline(always)]
    fn row_sum<A: Real, V: Real + Into<A>>(
        &self,
        x: &[V],
        row: usize,
        couplings: &[(usize, isize)],
        acc: &mut [A],
    ) where
        T: Into<A>,
    {
        const BLOCK: usize = 32;
        let w = self.nodes_w;
        let mut start = 0;
        while start + BLOCK <= w {
            let mut sum = [A::default(); BLOCK];
            for &(coef, offset) in couplings {
                let c: &[T; BLOCK] = self.coeffs[coef + row + start..][..BLOCK]
                    .try_into()
                    .expect("a block");
                let v: &[V; BLOCK] = x[(row as isize + offset) as usize + start..][..BLOCK]
                    .try_into()
                    .expect("a block");
                for k in 0..BLOCK {
                    sum[k] += c[k].into() * v[k].into();
                }
            }
            acc[start..start + BLOCK].copy_from_slice(&sum);
            start += BLOCK;
        }
        let rest = w - start;
        let tail = &mut acc[start..w];
        tail.iter_mut().for_each(|a| *a = A::default());
        for &(coef, offset) in couplings {
            let c = &self.coeffs[coef + row + start..][..rest];
            let v = &x[(row as isize + offset) as usize + start..][..rest];
            for ((a, &ci), &vi) in tail.iter_mut().zip(c).zip(v) {
                *a += ci.into() * vi.into();
            }
        }
    }

    /// out = A x over padded vectors (the halo of `out` is left zero).
    pub fn apply<A: Real>(&self, x: &[A], out: &mut [A])
    where
        T: Into<A>,
    {
        crate::simd::dispatch(|| self.apply_kernel(x, out))
    }

    #[inline(always)]
    fn apply_kernel<A: Real>(&self, x: &[A], out: &mut [A])
    where
        T: Into<A>,
    {
        let plane = self.plane();
        let w = self.nodes_w;
        let mut acc = vec![A::default(); w];
        out.iter_mut().for_each(|o| *o = A::default());
        for di in 0..self.dofs {
            let all = self.row_couplings(di, |_, _, _, _| true);
            for y in 0..self.nodes_h {
                self.row_sum(x, self.padded(0, y), &all, &mut acc);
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
        crate::simd::dispatch(|| self.gauss_seidel_kernel(inv_diag, x, b, forward))
    }

    #[inline(always)]
    fn gauss_seidel_kernel(&self, inv_diag: &[T], x: &mut [T], b: &[T], forward: bool) {
        let (w, h, dofs) = (self.nodes_w, self.nodes_h, self.dofs);
        let plane = self.plane();
        // Whether the in-row coupling (dx, dj) of dof di reaches an unknown this sweep has
        // already updated when it reaches (node, di).
        let done = move |dx: isize, di: usize, dj: usize| {
            if forward {
                dx < 0 || (dx == 0 && dj < di)
            } else {
                dx > 0 || (dx == 0 && dj > di)
            }
        };
        // Per dof: b minus every coupling whose unknown is not updated before this one — the
        // other rows and the pending in-row ones, still old values — gathered row-wise and
        // vectorised; only the done in-row couplings stay in the sequential loop.
        let mut s = vec![T::default(); w * dofs];
        // The done in-row couplings of dof di: (coefficient plane start, offset of the
        // neighbour's unknown from the padded index of the node).
        let in_row: Vec<Vec<(usize, isize)>> = (0..dofs)
            .map(|di| self.row_couplings(di, |dx, dy, di, dj| dy == 0 && done(dx, di, dj)))
            .collect();
        let gathered: Vec<Vec<(usize, isize)>> = (0..dofs)
            .map(|di| {
                self.row_couplings(di, |dx, dy, di, dj| {
                    dy != 0 || !(done(dx, di, dj) || (dx == 0 && dj == di))
                })
            })
            .collect();
        let pixel_pair = self.pixel_pair(&in_row[0], if forward { -2 } else { 1 });
        let block_planes = self.block_planes(&in_row, forward);
        for step in 0..h {
            let y = if forward { step } else { h - 1 - step };
            let row = self.padded(0, y);
            for di in 0..dofs {
                let acc = &mut s[di * w..(di + 1) * w];
                self.row_sum(x, row, &gathered[di], acc);
                let b_row = &b[di * plane + row..][..w];
                acc.iter_mut().zip(b_row).for_each(|(a, &bv)| *a = bv - *a);
            }
            if let Some(pair) = pixel_pair {
                self.pixel_row_sweep(pair, &inv_diag[row..][..w], &s, x, row, forward);
                continue;
            }
            if let Some(planes) = block_planes {
                self.block_row_sweep(planes, inv_diag, &s, x, row, forward);
                continue;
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
                    for &(start, offset) in &in_row[di] {
                        t = t - self.coeffs[start + p] * x[(p as isize + offset) as usize];
                    }
                    x[di * plane + p] = t * inv;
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
        crate::simd::dispatch(|| self.forward_sweep_kernel(inv_diag, b, x, r))
    }

    #[inline(always)]
    fn forward_sweep_kernel(&self, inv_diag: &[T], b: &[T], x: &mut [T], r: &mut [T]) {
        let (w, h, dofs) = (self.nodes_w, self.nodes_h, self.dofs);
        let plane = self.plane();
        x.iter_mut().for_each(|v| *v = T::default());
        r.iter_mut().for_each(|v| *v = T::default());
        let mut s = vec![T::default(); w * dofs];
        let centre = self.centre_tap();
        // In-row lower couplings of dof di: left neighbours, and earlier dofs of the node.
        let lower: Vec<Vec<(usize, isize)>> = (0..dofs)
            .map(|di| {
                self.row_couplings(di, |dx, dy, di, dj| {
                    dy == 0 && (dx < 0 || (dx == 0 && dj < di))
                })
            })
            .collect();
        let diagonal: Vec<usize> = (0..dofs).map(|d| self.coef_base(centre, d, d)).collect();
        let above: Vec<Vec<(usize, isize)>> = (0..dofs)
            .map(|di| self.row_couplings(di, |_, dy, _, _| dy < 0))
            .collect();
        let upper: Vec<Vec<(usize, isize)>> = (0..dofs)
            .map(|di| {
                self.row_couplings(di, |dx, dy, di, dj| {
                    dy > 0 || (dy == 0 && (dx > 0 || (dx == 0 && dj > di)))
                })
            })
            .collect();
        let pixel_pair = self.pixel_pair(&lower[0], -2);
        let block_planes = self.block_planes(&lower, true);
        for y in 0..h {
            let row = self.padded(0, y);
            for di in 0..dofs {
                let acc = &mut s[di * w..(di + 1) * w];
                self.row_sum(x, row, &above[di], acc);
                let b_row = &b[di * plane + row..][..w];
                acc.iter_mut().zip(b_row).for_each(|(a, &bv)| *a = bv - *a);
            }
            if let Some(pair) = pixel_pair {
                self.pixel_row_sweep_from_zero(pair, inv_diag, diagonal[0], &s, x, r, row);
                continue;
            }
            if let Some(planes) = block_planes {
                let diagonal = (diagonal[0], diagonal[1]);
                self.block_row_sweep_from_zero(planes, inv_diag, diagonal, &s, x, r, row);
                continue;
            }
            for xi in 0..w {
                let p = row + xi;
                for di in 0..dofs {
                    let mut t = s[di * w + xi];
                    for &(coef, offset) in &lower[di] {
                        t = t - self.coeffs[coef + p] * x[(p as isize + offset) as usize];
                    }
                    let u = di * plane + p;
                    let xu = t * inv_diag[u];
                    x[u] = xu;
                    r[u] = t - self.coeffs[diagonal[di] + p] * xu;
                }
            }
        }
        let mut acc = vec![T::default(); w];
        for y in 0..h {
            let row = self.padded(0, y);
            for di in 0..dofs {
                self.row_sum(x, row, &upper[di], &mut acc);
                let r_row = &mut r[di * plane + row..][..w];
                r_row
                    .iter_mut()
                    .zip(&acc)
                    .for_each(|(ri, &a)| *ri = *ri - a);
            }
        }
    }

    /// The coefficient plane starts (a, b) of a pixel level's two sequential in-row
    /// couplings, when `couplings` is exactly the pair at offsets (first, first + 1): the
    /// left neighbours −2, −1 of a forward sweep, or the right ones +1, +2 of a backward
    /// one. None on block levels and other radii: they take the general loop.
    fn pixel_pair(&self, couplings: &[(usize, isize)], first: isize) -> Option<(usize, usize)> {
        match couplings {
            [(a, oa), (b, ob)] if self.dofs == 1 && *oa == first && *ob == first + 1 => {
                Some((*a, *b))
            }
            _ => None,
        }
    }

    /// The sequential part of a pixel-level Gauss–Seidel row (see [`Self::pixel_pair`]):
    /// x_k = (s_k − a_k·x_far − b_k·x_near) / A_kk, in the general loop's order of
    /// operations, with the two latest unknowns carried in registers. Why: the general loop
    /// reloads them from memory just after storing them, a store-to-load round trip on the
    /// sweep's critical path.
    #[inline(always)]
    fn pixel_row_sweep(
        &self,
        (a, b): (usize, usize),
        inv: &[T],
        s: &[T],
        x: &mut [T],
        row: usize,
        forward: bool,
    ) {
        let w = self.nodes_w;
        let (ca, cb) = (&self.coeffs[a + row..][..w], &self.coeffs[b + row..][..w]);
        if forward {
            let (mut far, mut near) = (x[row - 2], x[row - 1]);
            let xr = &mut x[row..][..w];
            for k in 0..w {
                let v = relax(s[k] - ca[k] * far - cb[k] * near, inv[k], xr[k]);
                xr[k] = v;
                (far, near) = (near, v);
            }
        } else {
            // Offsets +1 (a) then +2 (b).
            let (mut near, mut far) = (x[row + w], x[row + w + 1]);
            let xr = &mut x[row..][..w];
            for k in (0..w).rev() {
                let v = relax(s[k] - ca[k] * near - cb[k] * far, inv[k], xr[k]);
                xr[k] = v;
                (far, near) = (near, v);
            }
        }
    }

    /// [`Self::pixel_row_sweep`] for the forward sweep from zero: also r = t − A_kk x_k.
    #[inline(always)]
    fn pixel_row_sweep_from_zero(
        &self,
        (a, b): (usize, usize),
        inv_diag: &[T],
        diagonal: usize,
        s: &[T],
        x: &mut [T],
        r: &mut [T],
        row: usize,
    ) {
        let w = self.nodes_w;
        let (ca, cb) = (&self.coeffs[a + row..][..w], &self.coeffs[b + row..][..w]);
        let (inv, diag) = (&inv_diag[row..][..w], &self.coeffs[diagonal + row..][..w]);
        let (mut far, mut near) = (x[row - 2], x[row - 1]);
        let (xr, rr) = (&mut x[row..][..w], &mut r[row..][..w]);
        for k in 0..w {
            let t = s[k] - ca[k] * far - cb[k] * near;
            let v = t * inv[k];
            xr[k] = v;
            rr[k] = t - diag[k] * v;
            (far, near) = (near, v);
        }
    }

    /// The coefficient plane starts of a two-dof radius-1 level's sequential in-row
    /// couplings, when they are the ones every such level has. Forward: dof 0 couples to the
    /// left node's (0, 1), dof 1 to the left node's (0, 1) and its own node's 0. Backward
    /// (dof 1 first): dof 1 to the right node's (0, 1), dof 0 to its own node's 1 and the
    /// right node's (0, 1). In the order the general loop subtracts them.
    fn block_planes(&self, in_row: &[Vec<(usize, isize)>], forward: bool) -> Option<[usize; 5]> {
        if self.dofs != 2 || self.radius != 1 {
            return None;
        }
        let plane = self.plane() as isize;
        let offsets = |d: usize| in_row[d].iter().map(|&(_, o)| o).collect::<Vec<_>>();
        let start = |d: usize, i: usize| in_row[d][i].0;
        if forward && offsets(0) == [-1, plane - 1] && offsets(1) == [-1, plane - 1, 0] {
            Some([
                start(0, 0),
                start(0, 1),
                start(1, 0),
                start(1, 1),
                start(1, 2),
            ])
        } else if !forward && offsets(1) == [1, plane + 1] && offsets(0) == [plane, 1, plane + 1] {
            Some([
                start(1, 0),
                start(1, 1),
                start(0, 0),
                start(0, 1),
                start(0, 2),
            ])
        } else {
            None
        }
    }

    /// The sequential part of a Gauss–Seidel row on a two-dof level (see
    /// [`Self::block_planes`]), the latest unknowns carried in registers, in the general
    /// loop's order of operations: why as for [`Self::pixel_row_sweep`].
    #[inline(always)]
    fn block_row_sweep(
        &self,
        c: [usize; 5],
        inv_diag: &[T],
        s: &[T],
        x: &mut [T],
        row: usize,
        forward: bool,
    ) {
        let (w, plane) = (self.nodes_w, self.plane());
        let coef = |i: usize| &self.coeffs[c[i] + row..][..w];
        let (c0, c1, c2, c3, c4) = (coef(0), coef(1), coef(2), coef(3), coef(4));
        let (inv0, inv1) = (&inv_diag[row..][..w], &inv_diag[plane + row..][..w]);
        let (s0, s1) = (&s[..w], &s[w..2 * w]);
        let (dof0, dof1) = x.split_at_mut(plane);
        if forward {
            let (mut left0, mut left1) = (dof0[row - 1], dof1[row - 1]);
            let (x0, x1) = (&mut dof0[row..][..w], &mut dof1[row..][..w]);
            for k in 0..w {
                let v0 = relax(s0[k] - c0[k] * left0 - c1[k] * left1, inv0[k], x0[k]);
                x0[k] = v0;
                let v1 = relax(
                    s1[k] - c2[k] * left0 - c3[k] * left1 - c4[k] * v0,
                    inv1[k],
                    x1[k],
                );
                x1[k] = v1;
                (left0, left1) = (v0, v1);
            }
        } else {
            let (mut right0, mut right1) = (dof0[row + w], dof1[row + w]);
            let (x0, x1) = (&mut dof0[row..][..w], &mut dof1[row..][..w]);
            for k in (0..w).rev() {
                let v1 = relax(s1[k] - c0[k] * right0 - c1[k] * right1, inv1[k], x1[k]);
                x1[k] = v1;
                let v0 = relax(
                    s0[k] - c2[k] * v1 - c3[k] * right0 - c4[k] * right1,
                    inv0[k],
                    x0[k],
                );
                x0[k] = v0;
                (right0, right1) = (v0, v1);
            }
        }
    }

    /// [`Self::block_row_sweep`] forward from zero: also r = t − A_uu x_u.
    #[inline(always)]
    fn block_row_sweep_from_zero(
        &self,
        c: [usize; 5],
        inv_diag: &[T],
        (d0, d1): (usize, usize),
        s: &[T],
        x: &mut [T],
        r: &mut [T],
        row: usize,
    ) {
        let (w, plane) = (self.nodes_w, self.plane());
        let coef = |i: usize| &self.coeffs[i + row..][..w];
        let (c0, c1, c2, c3, c4) = (coef(c[0]), coef(c[1]), coef(c[2]), coef(c[3]), coef(c[4]));
        let (diag0, diag1) = (coef(d0), coef(d1));
        let (inv0, inv1) = (&inv_diag[row..][..w], &inv_diag[plane + row..][..w]);
        let (s0, s1) = (&s[..w], &s[w..2 * w]);
        let (dof0, dof1) = x.split_at_mut(plane);
        let (res0, res1) = r.split_at_mut(plane);
        let (mut left0, mut left1) = (dof0[row - 1], dof1[row - 1]);
        let (x0, x1) = (&mut dof0[row..][..w], &mut dof1[row..][..w]);
        let (r0, r1) = (&mut res0[row..][..w], &mut res1[row..][..w]);
        for k in 0..w {
            let t0 = s0[k] - c0[k] * left0 - c1[k] * left1;
            let v0 = t0 * inv0[k];
            x0[k] = v0;
            r0[k] = t0 - diag0[k] * v0;
            let t1 = s1[k] - c2[k] * left0 - c3[k] * left1 - c4[k] * v0;
            let v1 = t1 * inv1[k];
            x1[k] = v1;
            r1[k] = t1 - diag1[k] * v1;
            (left0, left1) = (v0, v1);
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

/// The tentative prolongator from a level to its aggregate coarse level: each fine
/// unknown (node, d) is a combination of its aggregate's `coarse_dofs` unknowns.
#[derive(Clone, Debug)]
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
    /// Nodes per aggregate side (2 or 3).
    pub aggregate: usize,
    /// `columns[x]` = x / aggregate, tabulated once: an integer division per node costs more
    /// than the arithmetic around it, in passes that run every cycle.
    pub columns: Vec<usize>,
}

/// Vectors of a level: `fine` (padded, radius `fine_r`) ↔ coarse (padded, radius 1).
impl Transfer {
    /// The aggregate column of every fine column.
    fn coarse_columns(&self) -> &[usize] {
        &self.columns
    }

    /// (fine, coarse) dofs per node: the constants `FD`, `CD` where given (non-zero), so the
    /// loops over them unroll.
    #[inline(always)]
    fn dof_counts<const FD: usize, const CD: usize>(&self) -> (usize, usize) {
        (
            if FD > 0 { FD } else { self.fine_dofs },
            if CD > 0 { CD } else { self.coarse_dofs },
        )
    }

    /// bc = Pᵀ r.
    pub fn restrict<T: Real>(
        &self,
        vals: &[T],
        fine: &GridOperator<T>,
        r: &[T],
        coarse: &GridOperator<T>,
        bc: &mut [T],
    ) {
        // Monomorphised on the dof counts and aggregate sides every hierarchy has (pixels →
        // 2 dofs over 3×3, then 2 dofs over 2×2): loops of length 1–3 with run-time bounds
        // cost more than their arithmetic.
        match (self.fine_dofs, self.coarse_dofs, self.aggregate) {
            (1, 2, 3) => self.restrict_dofs::<T, 1, 2, 3>(vals, fine, r, coarse, bc),
            (2, 2, 2) => self.restrict_dofs::<T, 2, 2, 2>(vals, fine, r, coarse, bc),
            _ => self.restrict_dofs::<T, 0, 0, 0>(vals, fine, r, coarse, bc),
        }
    }

    /// [`Self::restrict`] for `FD` fine and `CD` coarse dofs per node and aggregates of side
    /// `AGG` (0: read at run time). Aggregate by aggregate, the coarse sums in registers:
    /// accumulating in `bc` node by node chains every add through a store and a reload.
    fn restrict_dofs<T: Real, const FD: usize, const CD: usize, const AGG: usize>(
        &self,
        vals: &[T],
        fine: &GridOperator<T>,
        r: &[T],
        coarse: &GridOperator<T>,
        bc: &mut [T],
    ) {
        bc.iter_mut().for_each(|v| *v = T::default());
        let (fp, cp) = (fine.plane(), coarse.plane());
        let (fd, cd) = self.dof_counts::<FD, CD>();
        let agg = if AGG > 0 { AGG } else { self.aggregate };
        let (fw, cw) = (self.fine_w, coarse.nodes_w);
        let node_vals = fd * cd;
        let full = fw / agg;
        for y in 0..self.fine_h {
            let coarse_row = coarse.padded(0, y / agg);
            let fine_row = fine.padded(0, y);
            let row_vals = &vals[y * fw * node_vals..][..fw * node_vals];
            for d in 0..fd {
                let rr = &r[d * fp + fine_row..][..fw];
                // Per coarse dof j, the running sums of this row's aggregates, in the order
                // of the plain form: dof d's nodes left to right, then the next dof.
                let mut add = |cx: usize, nodes: std::ops::Range<usize>| {
                    for j in 0..cd {
                        let o = &mut bc[j * cp + coarse_row + cx];
                        let mut sum = *o;
                        for x in nodes.clone() {
                            sum += row_vals[(x * fd + d) * cd + j] * rr[x];
                        }
                        *o = sum;
                    }
                };
                for cx in 0..full {
                    add(cx, cx * agg..cx * agg + agg);
                }
                if full < cw {
                    add(full, full * agg..fw);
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
        match (self.fine_dofs, self.coarse_dofs, self.aggregate) {
            (1, 2, 3) => self.prolong_add_dofs::<T, 1, 2, 3>(vals, coarse, xc, fine, x),
            (2, 2, 2) => self.prolong_add_dofs::<T, 2, 2, 2>(vals, coarse, xc, fine, x),
            _ => self.prolong_add_dofs::<T, 0, 0, 0>(vals, coarse, xc, fine, x),
        }
    }

    /// [`Self::prolong_add`] monomorphised as [`Self::restrict_dofs`]: per aggregate its
    /// coarse values read once, each fine node's sum in a register.
    fn prolong_add_dofs<T: Real, const FD: usize, const CD: usize, const AGG: usize>(
        &self,
        vals: &[T],
        coarse: &GridOperator<T>,
        xc: &[T],
        fine: &GridOperator<T>,
        x: &mut [T],
    ) {
        let (fp, cp) = (fine.plane(), coarse.plane());
        let (fd, cd) = self.dof_counts::<FD, CD>();
        let agg = if AGG > 0 { AGG } else { self.aggregate };
        let (fw, cw) = (self.fine_w, coarse.nodes_w);
        let full = fw / agg;
        for y in 0..self.fine_h {
            let coarse_row = coarse.padded(0, y / agg);
            let fine_row = fine.padded(0, y);
            let row_vals = &vals[y * fw * fd * cd..][..fw * fd * cd];
            for d in 0..fd {
                let out = &mut x[d * fp + fine_row..][..fw];
                let mut add = |cx: usize, nodes: std::ops::Range<usize>| {
                    for i in nodes {
                        let mut sum = out[i];
                        for j in 0..cd {
                            sum += row_vals[(i * fd + d) * cd + j] * xc[j * cp + coarse_row + cx];
                        }
                        out[i] = sum;
                    }
                };
                for cx in 0..full {
                    add(cx, cx * agg..cx * agg + agg);
                }
                if full < cw {
                    add(full, full * agg..fw);
                }
            }
        }
    }

    /// The Galerkin coarse operator Pᵀ A P (radius 1: a fine radius ≤ 3 reaches at most
    /// the neighbouring aggregates). Unknowns whose P column is zero are left with an empty
    /// row: see [`GridOperator::pin_empty_unknowns`].
    pub fn galerkin(&self, a: &GridOperator<f64>) -> GridOperator<f64> {
        match (self.fine_dofs, self.coarse_dofs) {
            (1, 2) => self.galerkin_dofs::<1, 2>(a),
            (2, 2) => self.galerkin_dofs::<2, 2>(a),
            _ => self.galerkin_dofs::<0, 0>(a),
        }
    }

    /// [`Self::galerkin`] for `FD` fine and `CD` coarse dofs per node (0: read at run time).
    fn galerkin_dofs<const FD: usize, const CD: usize>(
        &self,
        a: &GridOperator<f64>,
    ) -> GridOperator<f64> {
        assert!(a.radius <= self.aggregate);
        let (fd, cd) = self.dof_counts::<FD, CD>();
        let (fw, fh) = (self.fine_w, self.fine_h);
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
        let cols = self.coarse_columns();
        for cy in 0..self.coarse_h {
            row_acc.iter_mut().for_each(|v| *v = 0.0);
            for y in cy * self.aggregate..((cy + 1) * self.aggregate).min(fh) {
                let p0 = a.padded(0, y);
                for &(dx, dy, di, dj, base) in &couplings {
                    let plane = &a.coeffs[base + p0..][..fw];
                    let qy = y as isize + dy;
                    if qy < 0 || qy >= fh as isize {
                        continue;
                    }
                    let qy = qy as usize;
                    let crow = (qy / self.aggregate + 1 - cy) * 3;
                    let node_vals = fd * cd;
                    let vy = &self.vals[y * fw * node_vals..][..fw * node_vals];
                    let vq = &self.vals[qy * fw * node_vals..][..fw * node_vals];
                    for (x, &c) in plane.iter().enumerate() {
                        if c == 0.0 {
                            continue;
                        }
                        let qx = (x as isize + dx) as usize;
                        let cx = cols[x];
                        let ctap = crow + cols[qx] + 1 - cx;
                        if ctap < 4 {
                            // A lower coarse coupling: only its mirror is stored.
                            continue;
                        }
                        let pi = &vy[(x * fd + di) * cd..][..cd];
                        let qj = &vq[(qx * fd + dj) * cd..][..cd];
                        let out = &mut row_acc[(cx * 9 + ctap) * cd * cd..][..cd * cd];
                        for i in 0..cd {
                            let cp = c * pi[i];
                            for l in 0..cd {
                                out[i * cd + l] += cp * qj[l];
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
            }
        }
        ac
    }

    /// Pᵀ D P for a block-diagonal D on the fine level (`blocks[node · fd² + d · fd + e]`):
    /// block-diagonal on the coarse level, each aggregate's `cd × cd` block.
    pub fn restrict_blocks(&self, blocks: &[f64]) -> Vec<f64> {
        let (fd, cd) = (self.fine_dofs, self.coarse_dofs);
        let mut out = vec![0.0; self.coarse_w * self.coarse_h * cd * cd];
        for y in 0..self.fine_h {
            for x in 0..self.fine_w {
                let node = y * self.fine_w + x;
                let block = &blocks[node * fd * fd..][..fd * fd];
                if block.iter().all(|&v| v == 0.0) {
                    continue;
                }
                let agg = (y / self.aggregate) * self.coarse_w + x / self.aggregate;
                let target = &mut out[agg * cd * cd..][..cd * cd];
                for d in 0..fd {
                    let pd = &self.vals[(node * fd + d) * cd..][..cd];
                    for e in 0..fd {
                        let v = block[d * fd + e];
                        if v == 0.0 {
                            continue;
                        }
                        let pe = &self.vals[(node * fd + e) * cd..][..cd];
                        for i in 0..cd {
                            for j in 0..cd {
                                target[i * cd + j] += pd[i] * v * pe[j];
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

impl GridOperator<f64> {
    /// Add the block-diagonal `blocks` (`node · dofs² + di · dofs + dj`) to the centre tap.
    pub fn add_blocks(&mut self, blocks: &[f64]) {
        let (d, centre) = (self.dofs, self.centre_tap());
        for y in 0..self.nodes_h {
            for x in 0..self.nodes_w {
                let block = &blocks[(y * self.nodes_w + x) * d * d..][..d * d];
                for i in 0..d {
                    for j in 0..d {
                        if block[i * d + j] != 0.0 {
                            self.add(centre, i, j, x, y, block[i * d + j]);
                        }
                    }
                }
            }
        }
    }

    /// Coarse unknowns whose prolongator column is zero (a dependent near-null vector) have
    /// an empty row: give them the identity so the level stays definite.
    pub fn pin_empty_unknowns(&mut self) {
        let centre = self.centre_tap();
        for i in 0..self.dofs {
            for y in 0..self.nodes_h {
                for x in 0..self.nodes_w {
                    let k = self.plane_start(centre, i, i) + self.padded(x, y);
                    if self.coeffs[k] <= 0.0 {
                        self.coeffs[k] = 1.0;
                    }
                }
            }
        }
    }
}

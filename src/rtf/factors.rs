//! Factor types, leaf parameter layout, and the assembly of the Gaussian system A d = l as a
//! matrix-free stencil (docs/DESIGN.md §5: E = Σ_F ½ d_Fᵀ Q d_F − d_Fᵀ W b_F, A = Σ Q_F,
//! l = Σ W b_F).
//!
//! Leaf parameters of a unary type: `[w_0 … w_{B-1}, q]`; of a pairwise type (variables p and
//! q = p + offset): `[w_p(0..B), w_q(0..B), a, c, e]` with Q = [[a, c], [c, e]].

use crate::plane::Plane;

/// The factor types of a connectivity: type 0 is unary, the rest pairwise with offsets.
#[derive(Clone, Debug, PartialEq)]
pub struct FactorLayout {
    /// (dx, dy) of every type; (0, 0) for the unary type 0.
    pub offsets: Vec<(i32, i32)>,
    /// Number of basis maps m: unary B = 1 + m, pairwise B = 1 + 2m.
    pub basis_maps: usize,
}

impl FactorLayout {
    /// Offsets of a c×c window preceding the centre in raster order (5×5: the 12 of
    /// docs/DESIGN.md §5).
    pub fn new(connectivity: usize, basis_maps: usize) -> FactorLayout {
        let h = (connectivity / 2) as i32;
        let mut offsets = vec![(0, 0)];
        for dy in -h..=0 {
            for dx in -h..=h {
                if dy < 0 || dx < 0 {
                    offsets.push((dx, dy));
                }
            }
        }
        FactorLayout {
            offsets,
            basis_maps,
        }
    }

    pub fn types(&self) -> usize {
        self.offsets.len()
    }

    pub fn is_unary(&self, t: usize) -> bool {
        t == 0
    }

    pub fn basis_dim(&self, t: usize) -> usize {
        if t == 0 {
            1 + self.basis_maps
        } else {
            1 + 2 * self.basis_maps
        }
    }

    /// Parameters per leaf of type t.
    pub fn param_dim(&self, t: usize) -> usize {
        let b = self.basis_dim(t);
        if t == 0 {
            b + 1
        } else {
            2 * b + 3
        }
    }

    /// Initial leaf parameters: unary predicts `mean` with q = 1, pairwise couples weakly.
    pub fn initial_params(&self, t: usize, mean: f32, lambda_min: f32) -> Vec<f32> {
        let mut p = vec![0.0; self.param_dim(t)];
        if t == 0 {
            p[0] = mean;
            *p.last_mut().unwrap() = 1.0;
        } else {
            let n = p.len();
            p[n - 3] = 0.01 + lambda_min;
            p[n - 2] = -0.01;
            p[n - 1] = 0.01 + lambda_min;
        }
        p
    }
}

/// Keep the Q block of a leaf within the eigenvalue bounds (symmetric by construction).
pub fn project_leaf(params: &mut [f32], unary: bool, lo: f32, hi: f32) {
    let n = params.len();
    if unary {
        params[n - 1] = params[n - 1].clamp(lo, hi);
    } else {
        let (a, c, e) = project_2x2(params[n - 3], params[n - 2], params[n - 1], lo, hi);
        params[n - 3] = a;
        params[n - 2] = c;
        params[n - 1] = e;
    }
}

/// Closed-form eigenvalue clamp of the symmetric 2×2 [[a, c], [c, e]].
pub fn project_2x2(a: f32, c: f32, e: f32, lo: f32, hi: f32) -> (f32, f32, f32) {
    let (a, c, e) = (a as f64, c as f64, e as f64);
    let (lo, hi) = (lo as f64, hi as f64);
    let m = 0.5 * (a + e);
    let d = 0.5 * (a - e);
    let r = (d * d + c * c).sqrt();
    let l1 = (m + r).clamp(lo, hi);
    let l2 = (m - r).clamp(lo, hi);
    if r <= 1e-30 {
        return (l1 as f32, 0.0, l1 as f32);
    }
    let (cos2, sin2) = (d / r, c / r);
    let mean = 0.5 * (l1 + l2);
    let half = 0.5 * (l1 - l2);
    (
        (mean + half * cos2) as f32,
        (half * sin2) as f32,
        (mean - half * cos2) as f32,
    )
}

/// Eigenvalues of the Q block of a leaf (one for unary), computed in f64. The f32 storage of
/// [[a, c], [c, e]] itself perturbs them by up to ~1e-7·(|a| + |c| + |e|).
pub fn leaf_eigenvalues(params: &[f32], unary: bool) -> Vec<f64> {
    let n = params.len();
    if unary {
        return vec![params[n - 1] as f64];
    }
    let (a, c, e) = (
        params[n - 3] as f64,
        params[n - 2] as f64,
        params[n - 1] as f64,
    );
    let m = 0.5 * (a + e);
    let r = (0.25 * (a - e) * (a - e) + c * c).sqrt();
    vec![m - r, m + r]
}

/// Per-image view of the inputs the factors need: the basis maps and the leaf of every factor.
pub struct FactorInputs<'a> {
    pub width: usize,
    pub height: usize,
    pub basis_maps: &'a [Plane],
    /// leaf index per pixel for every type (pairwise: factor anchored at its first pixel p).
    pub leaves: &'a [Vec<super::tree::LeafIndex>],
}

/// Valid anchor range of a pairwise offset: pixels p with p + (dx, dy) inside the image.
#[inline]
pub fn anchor_range(dx: i32, dy: i32, w: usize, h: usize) -> (usize, usize, usize, usize) {
    let x0 = (-dx).max(0) as usize;
    let x1 = (w as i32 - dx.max(0)).max(0) as usize;
    let y0 = (-dy).max(0) as usize;
    let y1 = (h as i32 - dy.max(0)).max(0) as usize;
    (x0, x1.max(x0), y0, y1.max(y0))
}

/// The assembled system of one image: diagonal, one coupling plane per pairwise type, and l.
pub struct System {
    pub width: usize,
    pub height: usize,
    pub diag: Vec<f32>,
    /// Coupling between p and p + offset, stored at p (0 where the factor does not exist).
    pub coupling: Vec<Vec<f32>>,
    pub offsets: Vec<(i32, i32)>,
    pub rhs: Vec<f32>,
}

/// Basis value k of the unary factor at p.
#[inline]
fn basis_unary(maps: &[Plane], k: usize, p: usize) -> f32 {
    if k == 0 {
        1.0
    } else {
        maps[k - 1].data[p]
    }
}

/// Basis value k of the pairwise factor (p, q): [1, M(p)…, M(q)…].
#[inline]
fn basis_pair(maps: &[Plane], k: usize, p: usize, q: usize) -> f32 {
    let m = maps.len();
    if k == 0 {
        1.0
    } else if k <= m {
        maps[k - 1].data[p]
    } else {
        maps[k - 1 - m].data[q]
    }
}

/// Assemble A and l of one image from the leaf parameters (`params[t]`: leaves × param_dim).
pub fn assemble(layout: &FactorLayout, inputs: &FactorInputs, params: &[Vec<f32>]) -> System {
    let maps: Vec<&[f32]> = inputs.basis_maps.iter().map(|m| &m.data[..]).collect();
    // The basis-map count as a constant: the per-pixel basis loops unroll.
    match maps.len() {
        0 => assemble_with::<0>(layout, inputs, params, &maps),
        1 => assemble_with::<1>(layout, inputs, params, &maps),
        2 => assemble_with::<2>(layout, inputs, params, &maps),
        3 => assemble_with::<3>(layout, inputs, params, &maps),
        4 => assemble_with::<4>(layout, inputs, params, &maps),
        5 => assemble_with::<5>(layout, inputs, params, &maps),
        6 => assemble_with::<6>(layout, inputs, params, &maps),
        m => panic!("{m} basis maps (at most 6 are supported)"),
    }
}

/// [`assemble`] with `M` basis maps, rows in parallel. Every element gathers its terms in the
/// order a plain loop over anchors p, type by type, would add them (its unary factor, then per
/// pairwise type its part as the anchor p, then its part as the partner q of the anchor
/// before it), so the result is bit-for-bit that loop's and does not depend on the threads.
fn assemble_with<const M: usize>(
    layout: &FactorLayout,
    inputs: &FactorInputs,
    params: &[Vec<f32>],
    maps: &[&[f32]],
) -> System {
    use rayon::prelude::*;
    let (w, h) = (inputs.width, inputs.height);
    let n = w * h;
    let maps: &[&[f32]; M] = maps.try_into().expect("M basis maps");
    assert_eq!(layout.basis_maps, M);
    let types = layout.types();
    let mut diag = vec![0.0f32; n];
    let mut rhs = vec![0.0f32; n];
    let mut coupling: Vec<Vec<f32>> = (1..types).map(|_| vec![0.0f32; n]).collect();
    // Each task writes one row of every coupling plane: disjoint ranges of the buffers.
    struct Rows(Vec<*mut f32>);
    // SAFETY: the pointers are only used to write disjoint rows (one task per row).
    unsafe impl Sync for Rows {}
    let planes = Rows(coupling.iter_mut().map(|c| c.as_mut_ptr()).collect());
    let planes = &planes;
    diag.par_chunks_mut(w.max(1))
        .zip(rhs.par_chunks_mut(w.max(1)))
        .enumerate()
        .for_each(|(y, (d, r))| {
            // unary; basis and parameter counts as constants: no bounds checks on leaf entries.
            {
                let (bd, pd) = (1 + M, 2 + M);
                let pr = &params[0];
                let row = y * w;
                for (x, (&leaf_index, (d, r))) in inputs.leaves[0][row..row + w]
                    .iter()
                    .zip(d.iter_mut().zip(r.iter_mut()))
                    .enumerate()
                {
                    let p = row + x;
                    let leaf = &pr[leaf_index as usize * pd..][..pd];
                    *d += leaf[bd];
                    let mut s = leaf[0];
                    for j in 0..M {
                        s += leaf[1 + j] * maps[j][p];
                    }
                    *r += s;
                }
            }
            let bd = 1 + 2 * M;
            let pd = 2 * bd + 3;
            for t in 1..types {
                let (dx, dy) = layout.offsets[t];
                debug_assert!(dy < 0 || (dy == 0 && dx < 0), "offsets point backwards");
                let pr = &params[t];
                let lv = &inputs.leaves[t];
                let shift = dy as isize * w as isize + dx as isize;
                let (x0, x1, y0, y1) = anchor_range(dx, dy, w, h);
                // This row's elements as the anchor p of the factor (p, p + offset).
                if (y0..y1).contains(&y) {
                    // SAFETY: row y of plane t − 1 (w·h long), written by this task only.
                    let c =
                        unsafe { std::slice::from_raw_parts_mut(planes.0[t - 1].add(y * w), w) };
                    for x in x0..x1 {
                        let p = y * w + x;
                        let q = (p as isize + shift) as usize;
                        let leaf = &pr[lv[p] as usize * pd..][..pd];
                        d[x] += leaf[2 * bd];
                        c[x] = leaf[2 * bd + 1];
                        let mut sp = leaf[0];
                        for j in 0..M {
                            let (mp, mq) = (maps[j][p], maps[j][q]);
                            sp += leaf[1 + j] * mp + leaf[1 + M + j] * mq;
                        }
                        r[x] += sp;
                    }
                }
                // ... and as the partner q of the anchor p = q − offset.
                let ya = y as isize - dy as isize;
                if ya >= y0 as isize && ya < y1 as isize {
                    let (qx0, qx1) = (
                        (x0 as isize + dx as isize) as usize,
                        (x1 as isize + dx as isize) as usize,
                    );
                    for x in qx0..qx1 {
                        let q = y * w + x;
                        let p = (q as isize - shift) as usize;
                        let leaf = &pr[lv[p] as usize * pd..][..pd];
                        d[x] += leaf[2 * bd + 2];
                        let mut sq = leaf[bd];
                        for j in 0..M {
                            let (mp, mq) = (maps[j][p], maps[j][q]);
                            sq += leaf[bd + 1 + j] * mp + leaf[bd + 1 + M + j] * mq;
                        }
                        r[x] += sq;
                    }
                }
            }
        });
    System {
        width: w,
        height: h,
        diag,
        coupling,
        offsets: layout.offsets[1..].to_vec(),
        rhs,
    }
}

/// Rows of `out` one task of [`System::apply`] computes: enough work to outweigh the task.
const APPLY_BAND_ELEMENTS: usize = 1 << 14;

impl System {
    /// out = A x (the 25-point stencil for 5×5 connectivity), in bands of rows in parallel.
    ///
    /// Every element gathers its terms (its diagonal, then per pairwise type its coupling as
    /// the anchor p and as the partner q), so the bands are independent and each element's sum
    /// is formed in the same order however the rows are split.
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        use rayon::prelude::*;
        let w = self.width.max(1);
        let band = APPLY_BAND_ELEMENTS.div_ceil(w) * w;
        out.par_chunks_mut(band).enumerate().for_each(|(b, chunk)| {
            let first_row = b * band / w;
            for (i, row) in chunk.chunks_mut(w).enumerate() {
                self.apply_row(x, first_row + i, row);
            }
        });
    }

    /// Row y of A x.
    fn apply_row(&self, x: &[f32], y: usize, out: &mut [f32]) {
        let (w, h) = (self.width, self.height);
        let row = y * w;
        for ((o, &d), &xv) in out.iter_mut().zip(&self.diag[row..row + w]).zip(&x[row..]) {
            *o = d * xv;
        }
        for (c, &(dx, dy)) in self.coupling.iter().zip(&self.offsets) {
            let (x0, x1, y0, y1) = anchor_range(dx, dy, w, h);
            let shift = dy as isize * w as isize + dx as isize;
            let len = x1 - x0;
            // As the anchor p of the factor (p, p + offset): out[p] += c[p] x[q].
            if (y0..y1).contains(&y) {
                let p0 = row + x0;
                let q0 = (p0 as isize + shift) as usize;
                let (cr, xq) = (&c[p0..p0 + len], &x[q0..q0 + len]);
                for ((o, &cv), &xv) in out[x0..x1].iter_mut().zip(cr).zip(xq) {
                    *o += cv * xv;
                }
            }
            // As the partner q of the anchor p = q − offset: out[q] += c[p] x[p].
            let ya = y as isize - dy as isize;
            if ya >= y0 as isize && ya < y1 as isize {
                let qx0 = (x0 as isize + dx as isize) as usize;
                let p0 = (row as isize + qx0 as isize - shift) as usize;
                let (cr, xp) = (&c[p0..p0 + len], &x[p0..p0 + len]);
                for ((o, &cv), &xv) in out[qx0..qx0 + len].iter_mut().zip(cr).zip(xp) {
                    *o += cv * xv;
                }
            }
        }
    }
}

/// Accumulate ∂ℓ/∂θ of one image into `grad[t]` (leaves × param_dim, f64) from the solution μ
/// and the adjoint λ: ∂ℓ/∂W_F += λ_F b_Fᵀ, ∂ℓ/∂Q_F += −sym(λ_F μ_Fᵀ).
///
/// Each term is the f32 product [`factor_gradient`] forms, added in f64 factor by factor in
/// raster order, so the sums are that loop's bit for bit.
pub fn accumulate_gradient(
    layout: &FactorLayout,
    inputs: &FactorInputs,
    mu: &[f32],
    lambda: &[f32],
    grad: &mut [Vec<f64>],
) {
    let maps: Vec<&[f32]> = inputs.basis_maps.iter().map(|m| &m.data[..]).collect();
    // The basis-map count as a constant, as in `assemble`: the per-factor loops unroll.
    match maps.len() {
        0 => accumulate_with::<0>(layout, inputs, mu, lambda, grad, &maps),
        1 => accumulate_with::<1>(layout, inputs, mu, lambda, grad, &maps),
        2 => accumulate_with::<2>(layout, inputs, mu, lambda, grad, &maps),
        3 => accumulate_with::<3>(layout, inputs, mu, lambda, grad, &maps),
        4 => accumulate_with::<4>(layout, inputs, mu, lambda, grad, &maps),
        5 => accumulate_with::<5>(layout, inputs, mu, lambda, grad, &maps),
        6 => accumulate_with::<6>(layout, inputs, mu, lambda, grad, &maps),
        m => panic!("{m} basis maps (at most 6 are supported)"),
    }
}

fn accumulate_with<const M: usize>(
    layout: &FactorLayout,
    inputs: &FactorInputs,
    mu: &[f32],
    lambda: &[f32],
    grad: &mut [Vec<f64>],
    maps: &[&[f32]],
) {
    let (w, h) = (inputs.width, inputs.height);
    let maps: &[&[f32]; M] = maps.try_into().expect("M basis maps");
    assert_eq!(layout.basis_maps, M);
    // Unary: [λ, λ·M_j…, −λμ].
    {
        let pd = 2 + M;
        let g = &mut grad[0];
        for (p, &leaf) in inputs.leaves[0][..w * h].iter().enumerate() {
            let lp = lambda[p];
            let row = &mut g[leaf as usize * pd..][..pd];
            row[0] += lp as f64;
            for j in 0..M {
                row[1 + j] += (lp * maps[j][p]) as f64;
            }
            row[1 + M] += (-lp * mu[p]) as f64;
        }
    }
    // Pairwise (p, q): [λ_p b, λ_q b, −λ_p μ_p, −(λ_p μ_q + λ_q μ_p), −λ_q μ_q], b = [1, M(p)…, M(q)…].
    let bd = 1 + 2 * M;
    let pd = 2 * bd + 3;
    for t in 1..layout.types() {
        let g = &mut grad[t];
        let lv = &inputs.leaves[t];
        let (dx, dy) = layout.offsets[t];
        let (x0, x1, y0, y1) = anchor_range(dx, dy, w, h);
        let shift = dy as isize * w as isize + dx as isize;
        for y in y0..y1 {
            for x in x0..x1 {
                let p = y * w + x;
                let q = (p as isize + shift) as usize;
                let (lp, lq) = (lambda[p], lambda[q]);
                let (mp, mq) = (mu[p], mu[q]);
                let row = &mut g[lv[p] as usize * pd..][..pd];
                row[0] += lp as f64;
                row[bd] += lq as f64;
                for j in 0..M {
                    let (bp, bq) = (maps[j][p], maps[j][q]);
                    row[1 + j] += (lp * bp) as f64;
                    row[1 + M + j] += (lp * bq) as f64;
                    row[bd + 1 + j] += (lq * bp) as f64;
                    row[bd + 1 + M + j] += (lq * bq) as f64;
                }
                row[2 * bd] += (-lp * mp) as f64;
                row[2 * bd + 1] += (-(lp * mq + lq * mp)) as f64;
                row[2 * bd + 2] += (-lq * mq) as f64;
            }
        }
    }
}

/// The gradient contribution of one factor (anchored at p, second variable q) to its leaf.
#[inline]
pub fn factor_gradient(
    layout: &FactorLayout,
    t: usize,
    maps: &[Plane],
    mu: &[f32],
    lambda: &[f32],
    p: usize,
    q: usize,
    out: &mut [f32],
) {
    let bd = layout.basis_dim(t);
    if t == 0 {
        let lp = lambda[p];
        for k in 0..bd {
            out[k] = lp * basis_unary(maps, k, p);
        }
        out[bd] = -lp * mu[p];
    } else {
        let (lp, lq) = (lambda[p], lambda[q]);
        for k in 0..bd {
            let b = basis_pair(maps, k, p, q);
            out[k] = lp * b;
            out[bd + k] = lq * b;
        }
        out[2 * bd] = -lp * mu[p];
        out[2 * bd + 1] = -(lp * mu[q] + lq * mu[p]);
        out[2 * bd + 2] = -lq * mu[q];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connectivity_five_has_the_spec_offsets() {
        let l = FactorLayout::new(5, 0);
        assert_eq!(l.types(), 13);
        assert_eq!(l.offsets[1], (-2, -2));
        assert_eq!(l.offsets[12], (-1, 0));
        assert_eq!(FactorLayout::new(3, 0).types(), 5);
        assert_eq!(FactorLayout::new(7, 0).types(), 25);
        assert_eq!(FactorLayout::new(1, 0).types(), 1);
    }

    #[test]
    fn projection_clamps_eigenvalues_and_keeps_inner_ones() {
        for &(a, c, e) in &[
            (1.0f32, -1.0f32, 1.0f32),
            (5e3, 0.0, -2.0),
            (0.3, 0.1, 0.7),
            (-1.0, 3.0, 2.0),
        ] {
            let (a2, c2, e2) = project_2x2(a, c, e, 1e-3, 1e3);
            let ev = leaf_eigenvalues(&[a2, c2, e2], false);
            let slack = 2.4e-7 * (a2.abs() + c2.abs() + e2.abs()) as f64;
            assert!(ev[0] >= 1e-3 - slack && ev[1] <= 1e3 + slack, "{ev:?}");
        }
        let (a2, c2, e2) = project_2x2(0.3, 0.1, 0.7, 1e-3, 1e3);
        assert!((a2 - 0.3).abs() < 1e-6 && (c2 - 0.1).abs() < 1e-6 && (e2 - 0.7).abs() < 1e-6);
    }

    /// Per type, `leaves` leaves of parameters 0.1·(i + t + 3·leaf), projected to valid
    /// eigenvalues.
    fn projected_params(layout: &FactorLayout, leaves: usize) -> Vec<Vec<f32>> {
        (0..layout.types())
            .map(|t| {
                (0..leaves)
                    .flat_map(|leaf| {
                        let mut p: Vec<f32> = (0..layout.param_dim(t))
                            .map(|i| 0.1 * (i + t + 3 * leaf) as f32)
                            .collect();
                        project_leaf(&mut p, t == 0, 1e-3, 1e3);
                        p
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn stencil_matches_dense_quadratic_form() {
        // A x computed by the stencil equals the gradient of Σ ½ x_Fᵀ Q x_F.
        let layout = FactorLayout::new(5, 1);
        let (w, h) = (6, 5);
        let n = w * h;
        let maps = vec![Plane::from_fn(w, h, |x, y| (x * 3 + y) as f32 * 0.1)];
        let leaves: Vec<Vec<crate::rtf::tree::LeafIndex>> =
            (0..layout.types()).map(|_| vec![0; n]).collect();
        let params = projected_params(&layout, 1);
        let inputs = FactorInputs {
            width: w,
            height: h,
            basis_maps: &maps,
            leaves: &leaves,
        };
        let sys = assemble(&layout, &inputs, &params);
        let x: Vec<f32> = (0..n).map(|i| ((i * 7) % 5) as f32 - 2.0).collect();
        let mut ax = vec![0.0; n];
        sys.apply(&x, &mut ax);
        let mut dense = vec![0.0f32; n];
        for p in 0..n {
            dense[p] += params[0][layout.basis_dim(0)] * x[p];
        }
        for t in 1..layout.types() {
            let (dx, dy) = layout.offsets[t];
            let bd = layout.basis_dim(t);
            let (a, c, e) = (
                params[t][2 * bd],
                params[t][2 * bd + 1],
                params[t][2 * bd + 2],
            );
            for y in 0..h as i32 {
                for xx in 0..w as i32 {
                    let (qx, qy) = (xx + dx, y + dy);
                    if qx < 0 || qy < 0 || qx >= w as i32 || qy >= h as i32 {
                        continue;
                    }
                    let p = (y as usize) * w + xx as usize;
                    let q = qy as usize * w + qx as usize;
                    dense[p] += a * x[p] + c * x[q];
                    dense[q] += c * x[p] + e * x[q];
                }
            }
        }
        for i in 0..n {
            assert!(
                (dense[i] - ax[i]).abs() < 1e-4,
                "{i}: {} vs {}",
                dense[i],
                ax[i]
            );
        }
    }

    #[test]
    fn the_product_and_the_solve_are_the_same_bits_on_one_thread_or_four() {
        // Large enough for several bands of rows and parallel CG updates.
        let layout = FactorLayout::new(5, 1);
        let (w, h) = (301, 230);
        let n = w * h;
        let maps = vec![Plane::from_fn(w, h, |x, y| {
            ((x * 3 + y * 5) % 13) as f32 * 0.3
        })];
        let leaves: Vec<Vec<crate::rtf::tree::LeafIndex>> = (0..layout.types())
            .map(|t| {
                (0..n)
                    .map(|p| ((p * (t + 2)) % 5 < 2) as crate::rtf::tree::LeafIndex)
                    .collect()
            })
            .collect();
        let params = projected_params(&layout, 2);
        let inputs = FactorInputs {
            width: w,
            height: h,
            basis_maps: &maps,
            leaves: &leaves,
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let sys = assemble(&layout, &inputs, &params);
                let x: Vec<f32> = (0..n).map(|i| ((i * 7) % 5) as f32 - 2.0).collect();
                let mut ax = vec![0.0; n];
                sys.apply(&x, &mut ax);
                let mut solution = vec![0.0; n];
                let stats = crate::rtf::solve::pcg(&sys, &sys.rhs, &mut solution, 1e-6, 500);
                assert!(stats.iterations > 1 && stats.relative_residual <= 1e-6);
                let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                (bits(&ax), bits(&solution))
            })
        };
        assert!(
            run(1) == run(4),
            "the stencil product or the solve depends on the threads"
        );
    }
}

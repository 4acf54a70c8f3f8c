//! Aggregation multigrid preconditioned conjugate gradient for the matting system of
//! [`super::propagation`].
//!
//! Why multigrid: the matting system (L + λD) is nearly singular (λ = 1e-3; constants and
//! locally affine functions of the guide cost almost nothing under L), so Jacobi-PCG needs
//! thousands of iterations. The preconditioner is one symmetric W-cycle of aggregation
//! multigrid: 3×3 pixel aggregates, then 2×2 node aggregates, a tentative prolongator that
//! carries the near-null vectors [1, guide] (orthonormalised per aggregate, as in smoothed
//! aggregation — so the coarse levels represent "a + b·I" exactly, the modes plain constant
//! aggregation misses), Galerkin coarse operators A_c = Pᵀ A P, symmetric Gauss–Seidel
//! smoothing, an over-correcting coarse step and a dense Cholesky solve on the coarsest
//! level. It is symmetric, and CG restarts with the plain (definite) cycle should the
//! over-correction ever break it down, so CG stays exact up to its residual tolerance.
//!
//! Cost: every level is a padded block stencil ([`super::grid`]) whose row passes run with
//! AVX2 where the CPU has it (`crate::simd`); the preconditioner runs in f32 (CG's own
//! vectors, dot products and operator stay f64, so the reported residual is the true one,
//! and CG uses the flexible β to absorb the preconditioner's rounding). Per CG iteration the
//! finest level costs about three operator passes: the pre-sweep from zero with its residual
//! (one pass), the post-sweep, and CG's f64 product. Systems that differ only by their
//! diagonal share the transfers and Galerkin products ([`OperatorLevels`]).
//!
use super::grid::{GridOperator, Transfer};
pub use super::sparse::Csr;
use super::sparse::{cholesky, cholesky_solve};
pub use super::stencil::Stencil;

/// Aggregate side of the transfer below `level`: 3×3 pixels, then 2×2 coarse nodes.
///
/// Why: the coarse levels' coarsening limits convergence more than the finest one does, and
/// 2×2 everywhere costs more per cycle than it saves in iterations (docs/RESULTS.md).
fn aggregate_side(level: usize) -> usize {
    if level == 0 {
        3
    } else {
        2
    }
}

/// Largest coarsest level solved densely (unknowns).
const COARSEST_UNKNOWNS: usize = 400;

/// Tentative prolongator over 3×3 node aggregates: per aggregate, the near-null vectors
/// restricted to it, orthonormalised (Gram–Schmidt); their coefficients become the coarse
/// near-null vectors. A dependent vector (e.g. a flat guide) gets a zero column.
fn tentative(
    level: &GridOperator<f64>,
    near_null: &[Vec<f64>],
    aggregate: usize,
) -> (Transfer, Vec<Vec<f64>>) {
    let (w, h, dofs) = (level.nodes_w, level.nodes_h, level.dofs);
    let (cw, ch) = (w.div_ceil(aggregate), h.div_ceil(aggregate));
    let nv = near_null.len();
    let nc = cw * ch * nv;
    // Rows of P: for each fine unknown, its nv entries in its aggregate's columns.
    let mut p_vals = vec![0.0; level.unknowns() * nv];
    let mut coarse_null = vec![vec![0.0; nc]; nv];
    let mut members = Vec::new();
    for cy in 0..ch {
        for cx in 0..cw {
            members.clear();
            for y in cy * aggregate..((cy + 1) * aggregate).min(h) {
                for x in cx * aggregate..((cx + 1) * aggregate).min(w) {
                    for d in 0..dofs {
                        members.push((y * w + x) * dofs + d);
                    }
                }
            }
            let agg = cy * cw + cx;
            let mut q: Vec<Vec<f64>> = Vec::with_capacity(nv);
            for (j, v) in near_null.iter().enumerate() {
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
    let transfer = Transfer {
        fine_w: w,
        fine_h: h,
        fine_dofs: dofs,
        coarse_w: cw,
        coarse_h: ch,
        coarse_dofs: nv,
        vals32: p_vals.iter().map(|&v| v as f32).collect(),
        vals: p_vals,
        aggregate,
        columns: (0..w).map(|x| x / aggregate).collect(),
    };
    (transfer, coarse_null)
}

/// One level of the preconditioner: its operator in single precision (the preconditioner
/// need not be exact; half the memory traffic of f64) and the inverse diagonal.
struct Level {
    op: GridOperator<f32>,
    inv_diag: Vec<f32>,
}

impl Level {
    fn new(op: &GridOperator<f64>) -> Self {
        let op = op.convert::<f32>();
        Level {
            inv_diag: op.inverse_diagonal(),
            op,
        }
    }
}

/// What a hierarchy keeps of an operator A independent of a diagonal added to it: the
/// transfers and the Galerkin products of A on every level. Why: the Zhuo–Sim and
/// variance-ratio systems are L + λD with the same matting Laplacian L and different edge
/// masks D, and the Galerkin products are most of a hierarchy's setup.
pub struct OperatorLevels {
    fine: GridOperator<f64>,
    /// `transfers[l]`: level l → l + 1.
    transfers: Vec<Transfer>,
    /// The Galerkin operators of levels 1, 2, … (unknowns of empty columns not yet pinned).
    coarse: Vec<GridOperator<f64>>,
}

impl OperatorLevels {
    /// Levels of a pixel-level operator, built to represent the `near_null` vectors (e.g. the
    /// constant and the guide, unpadded pixel vectors) on every level.
    pub fn new(fine: GridOperator<f64>, near_null: Vec<Vec<f64>>) -> Self {
        let mut transfers = Vec::new();
        let mut coarse: Vec<GridOperator<f64>> = Vec::new();
        let mut near_null = near_null;
        loop {
            let l = coarse.last().unwrap_or(&fine);
            if l.unknowns() <= COARSEST_UNKNOWNS || (l.nodes_w == 1 && l.nodes_h == 1) {
                break;
            }
            let (transfer, coarse_null) = tentative(l, &near_null, aggregate_side(transfers.len()));
            let ac = transfer.galerkin(l);
            transfers.push(transfer);
            coarse.push(ac);
            near_null = coarse_null;
        }
        OperatorLevels {
            fine,
            transfers,
            coarse,
        }
    }

    /// The finest operator (without any mass).
    pub fn fine(&self) -> &GridOperator<f64> {
        &self.fine
    }
}

/// The multigrid hierarchy of one operator.
pub struct Hierarchy {
    /// The finest operator in double precision: the CG operator, so the reported residual
    /// is the true one.
    fine: GridOperator<f64>,
    levels: Vec<Level>,
    /// `transfers[l]`: level l → l + 1.
    transfers: Vec<Transfer>,
    /// Dense Cholesky factor of the coarsest level.
    coarsest: Vec<f64>,
    /// 1 = V-cycle, 2 = W-cycle.
    cycle_index: usize,
    /// Scale of the coarse correction (a constant, so the cycle stays symmetric).
    correction_scale: f32,
}

impl Hierarchy {
    /// Hierarchy of a stencil operator, built to represent the `near_null` vectors (e.g. the
    /// constant and the guide, unpadded pixel vectors) on every level.
    pub fn from_stencil(a: Stencil, near_null: Vec<Vec<f64>>) -> Self {
        Self::from_grid(a.to_grid(), near_null)
    }

    /// Hierarchy of a pixel-level grid operator (one dof per node).
    pub fn from_grid(fine: GridOperator<f64>, near_null: Vec<Vec<f64>>) -> Self {
        Self::with_mass(&OperatorLevels::new(fine, near_null), &[])
    }

    /// Hierarchy of A + diag(`mass`) (one value per pixel; empty: none), A the operator of
    /// `ops`: the diagonal is restricted level by level (Pᵀ D P is block-diagonal), so the
    /// Galerkin products of A are shared by every mass.
    pub fn with_mass(ops: &OperatorLevels, mass: &[f64]) -> Self {
        let mut fine = ops.fine.clone();
        let mut blocks = if mass.is_empty() {
            vec![0.0; fine.unknowns()]
        } else {
            mass.to_vec()
        };
        fine.add_blocks(&blocks);
        let mut levels = vec![Level::new(&fine)];
        let mut last: Option<GridOperator<f64>> = None;
        for (transfer, coarse) in ops.transfers.iter().zip(&ops.coarse) {
            blocks = transfer.restrict_blocks(&blocks);
            let mut op = coarse.clone();
            op.add_blocks(&blocks);
            op.pin_empty_unknowns();
            levels.push(Level::new(&op));
            last = Some(op);
        }
        let last = last.as_ref().unwrap_or(&fine);
        let coarsest = cholesky(last.to_dense(), last.unknowns());
        let transfers = ops.transfers.clone();
        Hierarchy {
            fine,
            levels,
            transfers,
            coarsest,
            // A W-cycle converges in fewer iterations than a V-cycle at the same cost.
            cycle_index: 2,
            // Over-correction: the piecewise-affine coarse space undershoots smooth errors;
            // 1.5 is the largest factor that keeps the maps' error negligible.
            correction_scale: 1.5,
        }
    }

    /// y = A x on the finest level (padded vectors, double precision).
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        self.fine.apply(x, out)
    }

    pub fn unknowns(&self) -> usize {
        self.fine.unknowns()
    }

    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// Scratch vectors for [`Self::precondition`], allocated once per solve (fresh large
    /// allocations per cycle cost page faults).
    fn workspace(&self) -> Workspace {
        let zeros = |n: usize| vec![0.0f32; n];
        let levels = self
            .levels
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let n = l.op.vector_len();
                let nc = self.levels.get(i + 1).map_or(0, |c| c.op.vector_len());
                Scratch {
                    r: zeros(n),
                    bc: zeros(nc),
                    xc: zeros(nc),
                    rc: zeros(nc),
                    dc: zeros(nc),
                    dense: vec![0.0; l.op.unknowns()],
                }
            })
            .collect();
        let n = self.fine.vector_len();
        Workspace {
            levels,
            b: zeros(n),
            x: zeros(n),
        }
    }

    /// x = M⁻¹ b over padded vectors of `level`, one symmetric cycle from a zero start;
    /// `ws[0]` is this level's scratch.
    fn vcycle(&self, level: usize, b: &[f32], x: &mut [f32], ws: &mut [Scratch], scale: f32) {
        let l = &self.levels[level];
        let (mine, deeper) = ws.split_first_mut().expect("one scratch per level");
        if level + 1 == self.levels.len() {
            let v = &mut mine.dense;
            l.op.unpad(b, v);
            crate::simd::dispatch(|| cholesky_solve(&self.coarsest, v.len(), v));
            l.op.pad_into(v, x);
            return;
        }
        let Scratch {
            r, bc, xc, rc, dc, ..
        } = mine;
        l.op.forward_sweep_from_zero(&l.inv_diag, b, x, r);
        let t = &self.transfers[level];
        let c = &self.levels[level + 1].op;
        t.restrict(&t.vals32, &l.op, r, c, bc);
        self.vcycle(level + 1, bc, xc, deeper, scale);
        if self.cycle_index > 1 && level + 2 < self.levels.len() {
            // W-cycle: a second coarse pass on what the first left.
            c.apply(xc, rc);
            rc.iter_mut()
                .zip(bc.iter())
                .for_each(|(ri, &bi)| *ri = bi - *ri);
            self.vcycle(level + 1, rc, dc, deeper, scale);
            xc.iter_mut().zip(dc.iter()).for_each(|(a, d)| *a += d);
        }
        xc.iter_mut().for_each(|v| *v *= scale);
        t.prolong_add(&t.vals32, c, xc, &l.op, x);
        l.op.gauss_seidel(&l.inv_diag, x, b, false);
    }

    /// z = M⁻¹ r on the finest level (padded double-precision vectors).
    fn precondition(&self, r: &[f64], z: &mut [f64], ws: &mut Workspace, scale: f32) {
        ws.b.iter_mut().zip(r).for_each(|(b, &v)| *b = v as f32);
        self.vcycle(0, &ws.b, &mut ws.x, &mut ws.levels, scale);
        z.iter_mut()
            .zip(&ws.x)
            .for_each(|(zi, &xi)| *zi = xi as f64);
    }
}

/// Per-level scratch of one cycle: the level's residual, and the coarse vectors it hands
/// down.
struct Scratch {
    r: Vec<f32>,
    bc: Vec<f32>,
    xc: Vec<f32>,
    rc: Vec<f32>,
    dc: Vec<f32>,
    /// Unpadded unknowns (the coarsest level's dense solve).
    dense: Vec<f64>,
}

struct Workspace {
    levels: Vec<Scratch>,
    b: Vec<f32>,
    x: Vec<f32>,
}

/// How a solve went: for debug logs and tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveStats {
    pub iterations: usize,
    /// ‖b − A x‖ / ‖b‖ at the end.
    pub relative_residual: f64,
    pub converged: bool,
    pub levels: usize,
    /// CG broke down with the over-correcting cycle and restarted with the plain one.
    pub restarted: bool,
}

/// a · b, in eight interleaved partial sums: one running sum is a chain of dependent adds
/// that no compiler may reorder, and CG takes four of these per iteration.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    const LANES: usize = 8;
    let (a_blocks, b_blocks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f64 = a_blocks
        .remainder()
        .iter()
        .zip(b_blocks.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut sums = [0.0; LANES];
    for (x, y) in a_blocks.zip(b_blocks) {
        for k in 0..LANES {
            sums[k] += x[k] * y[k];
        }
    }
    sums.iter().sum::<f64>() + tail
}

/// The matting system with its multigrid cycle, as the shared CG loop sees it (padded vectors).
struct Cycled<'a> {
    h: &'a Hierarchy,
    ws: Workspace,
    scale: f32,
}

impl crate::cg::System<f64> for Cycled<'_> {
    fn apply(&mut self, x: &[f64], out: &mut [f64]) {
        self.h.apply(x, out);
    }
    fn precondition(&mut self, r: &[f64], z: &mut [f64]) {
        self.h.precondition(r, z, &mut self.ws, self.scale);
    }
    fn dot(&self, a: &[f64], b: &[f64]) -> f64 {
        dot(a, b)
    }
    fn flexible(&self) -> bool {
        true
    }
    fn fall_back(&mut self) -> bool {
        // The over-correcting cycle is not definite on every operator (measured on none of our
        // images, but possible): restart with the plain cycle, which is.
        if self.scale == 1.0 {
            return false;
        }
        self.scale = 1.0;
        true
    }
}

/// Solve A x = b (unpadded pixel vectors) by multigrid-preconditioned CG from the start `x`,
/// until ‖b − A x‖ ≤ `tolerance`·‖b‖ or `max_iterations`. The β of flexible CG
/// (Polak–Ribière) keeps it robust to the single-precision preconditioner's rounding.
pub fn pcg(
    h: &Hierarchy,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
) -> SolveStats {
    let fine = &h.fine;
    let bp = fine.pad::<f64>(b);
    let mut xp = fine.pad::<f64>(x);
    let mut sys = Cycled {
        h,
        ws: h.workspace(),
        scale: h.correction_scale,
    };
    let solved = crate::cg::solve(&mut sys, &bp, &mut xp, tolerance, max_iterations);
    fine.unpad(&xp, x);
    SolveStats {
        iterations: solved.iterations,
        relative_residual: solved.relative_residual,
        converged: solved.converged,
        levels: h.depth(),
        restarted: solved.restarted,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 5-point Poisson plus a small mass term on two pixels: a badly conditioned SPD system.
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

    /// Make a stencil symmetric: each lower coupling copies its mirrored upper one.
    fn symmetrise(s: &mut Stencil) {
        let (w, h, taps) = (s.width as isize, s.height as isize, s.taps());
        for y in 0..h {
            for x in 0..w {
                for t in taps / 2 + 1..taps {
                    let (dx, dy) = ((t % 5) as isize - 2, (t / 5) as isize - 2);
                    let (qx, qy) = (x + dx, y + dy);
                    if qx >= 0 && qy >= 0 && qx < w && qy < h {
                        let v = s.coeffs[(y * w + x) as usize * taps + t];
                        s.coeffs[(qy * w + qx) as usize * taps + taps - 1 - t] = v;
                    }
                }
            }
        }
    }

    #[test]
    fn galerkin_operator_matches_the_energy_of_prolongated_vectors() {
        let (w, h) = (40, 37);
        let fine = poisson(w, h).to_grid();
        let ramp: Vec<f64> = (0..w * h).map(|p| (p % w) as f64 / w as f64).collect();
        let (t, _) = tentative(&fine, &[vec![1.0; w * h], ramp], 3);
        let ac = t.galerkin(&fine);
        let nc = ac.unknowns();
        // Coarse unknowns whose P column is zero (a ramp constant over a one-column
        // aggregate) are pinned to the identity: leave them out of the comparison.
        let (cw, nv) = (t.coarse_w, t.coarse_dofs);
        let agg_of = |node: usize| ((node / w) / 3) * cw + (node % w) / 3;
        let mut ptp = vec![0.0; nc * nv];
        for node in 0..w * h {
            let row = &t.vals[node * nv..][..nv];
            for i in 0..nv {
                for j in 0..nv {
                    ptp[(agg_of(node) * nv + i) * nv + j] += row[i] * row[j];
                }
            }
        }
        let live: Vec<bool> = (0..nc).map(|u| ptp[u * nv + u % nv] > 0.5).collect();
        assert!(live.iter().filter(|&&l| l).count() > nc / 2);
        // P has orthonormal columns per aggregate: Pᵀ P = I on the live unknowns.
        for u in 0..nc {
            for j in 0..nv {
                let want = if j == u % nv && live[u] { 1.0 } else { 0.0 };
                let other_live = live[u - u % nv + j];
                if live[u] && other_live || want == 1.0 {
                    assert!((ptp[u * nv + j] - want).abs() < 1e-9, "{u} {j}");
                }
            }
        }
        let xc_unpadded: Vec<f64> = (0..nc)
            .map(|i| {
                if live[i] {
                    ((i * 7) % 5) as f64 - 2.0
                } else {
                    0.0
                }
            })
            .collect();
        let xc = ac.pad::<f64>(&xc_unpadded);
        let mut xf = vec![0.0; fine.vector_len()];
        t.prolong_add(&t.vals, &ac, &xc, &fine, &mut xf);
        let mut af = vec![0.0; xf.len()];
        fine.apply(&xf, &mut af);
        let mut acx = vec![0.0; xc.len()];
        ac.apply(&xc, &mut acx);
        let (ef, ec) = (dot(&xf, &af), dot(&xc, &acx));
        assert!((ef - ec).abs() < 1e-9 * ef.abs().max(1.0), "{ef} vs {ec}");
        // Restriction is the transpose of prolongation: ⟨Pᵀ f, xc⟩ = ⟨f, P xc⟩.
        let f: Vec<f64> = (0..xf.len()).map(|i| ((i * 13) % 7) as f64 - 3.0).collect();
        let f = fine.pad::<f64>(&{
            let mut u = vec![0.0; w * h];
            fine.unpad(&f, &mut u);
            u
        });
        let mut rf = vec![0.0; xc.len()];
        t.restrict(&t.vals, &fine, &f, &ac, &mut rf);
        assert!((dot(&rf, &xc) - dot(&f, &xf)).abs() < 1e-9 * dot(&f, &xf).abs().max(1.0));
    }

    #[test]
    fn the_sweep_from_zero_equals_a_plain_sweep_and_its_residual() {
        let fine = poisson(13, 10).to_grid();
        let ramp: Vec<f64> = (0..130).map(|p| (p % 13) as f64 / 13.0).collect();
        let (t, _) = tentative(&fine, &[vec![1.0; 130], ramp], 3);
        // Both block sizes: the pixel level and a two-dof coarse level.
        for op in [fine.clone(), t.galerkin(&fine)] {
            let n = op.unknowns();
            let b = op.pad::<f64>(&(0..n).map(|i| (i as f64 * 0.9).sin()).collect::<Vec<_>>());
            let inv = op.inverse_diagonal();
            let mut x1 = vec![0.0; b.len()];
            op.gauss_seidel(&inv, &mut x1, &b, true);
            let mut r1 = vec![0.0; b.len()];
            op.apply(&x1, &mut r1);
            r1.iter_mut().zip(&b).for_each(|(r, b)| *r = b - *r);
            let (mut x2, mut r2) = (vec![1.0; b.len()], vec![1.0; b.len()]);
            op.forward_sweep_from_zero(&inv, &b, &mut x2, &mut r2);
            for i in 0..b.len() {
                assert!((x1[i] - x2[i]).abs() < 1e-12, "x {i}");
                assert!(
                    (r1[i] - r2[i]).abs() < 1e-12,
                    "r {i}: {} vs {}",
                    r1[i],
                    r2[i]
                );
            }
        }
    }

    #[test]
    fn grid_gauss_seidel_matches_the_csr_sweep() {
        let (w, h) = (11, 8);
        let mut s = poisson(w, h);
        for (i, c) in s.coeffs.iter_mut().enumerate() {
            *c += ((i * 37) % 11) as f64 * 0.01;
        }
        symmetrise(&mut s);
        let csr = s.to_csr();
        let g = s.to_grid();
        let b: Vec<f64> = (0..w * h).map(|i| (i as f64 * 0.7).cos()).collect();
        for forward in [true, false] {
            let mut x1: Vec<f64> = (0..w * h).map(|i| (i as f64 * 0.3).sin()).collect();
            let mut x2 = g.pad::<f64>(&x1);
            csr.gauss_seidel(&csr.diagonal(), &mut x1, &b, forward);
            g.gauss_seidel(&g.inverse_diagonal(), &mut x2, &g.pad::<f64>(&b), forward);
            let mut back = vec![0.0; w * h];
            g.unpad(&x2, &mut back);
            for (p, q) in x1.iter().zip(&back) {
                assert!((p - q).abs() < 1e-12, "{p} vs {q}");
            }
        }
    }

    #[test]
    fn block_level_gauss_seidel_matches_a_dense_sweep_both_ways() {
        // A two-dof radius-1 level: the sweeps take the block path with unknowns carried in
        // registers; the reference is the textbook sweep over the dense matrix.
        let (w, h) = (16, 13);
        let fine = poisson(w, h).to_grid();
        let ramp: Vec<f64> = (0..w * h).map(|p| ((p * 7) % 11) as f64 / 11.0).collect();
        let (t, _) = tentative(&fine, &[vec![1.0; w * h], ramp], 3);
        let mut op = t.galerkin(&fine);
        op.pin_empty_unknowns();
        assert_eq!((op.dofs, op.radius), (2, 1));
        let n = op.unknowns();
        let dense = op.to_dense();
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).cos()).collect();
        let x0: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).sin()).collect();
        let inv = op.inverse_diagonal();
        for forward in [true, false] {
            let mut want = x0.clone();
            for step in 0..n {
                let u = if forward { step } else { n - 1 - step };
                let off: f64 = (0..n)
                    .filter(|&v| v != u)
                    .map(|v| dense[u * n + v] * want[v])
                    .sum();
                want[u] = (b[u] - off) / dense[u * n + u];
            }
            let mut got = op.pad::<f64>(&x0);
            op.gauss_seidel(&inv, &mut got, &op.pad::<f64>(&b), forward);
            let mut back = vec![0.0; n];
            op.unpad(&got, &mut back);
            for (u, (g, e)) in back.iter().zip(&want).enumerate() {
                assert!(
                    (g - e).abs() < 1e-9 * (1.0 + e.abs()),
                    "{forward} {u}: {g} vs {e}"
                );
            }
        }
    }

    #[test]
    fn pcg_reaches_its_tolerance_on_a_nearly_singular_system() {
        let (w, h) = (64, 48);
        let s = poisson(w, h);
        let a = s.to_csr();
        let hier = Hierarchy::from_stencil(s, vec![vec![1.0; w * h]]);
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
    fn a_breakdown_of_the_over_correcting_cycle_restarts_with_the_plain_one() {
        // Four levels, so the W-cycle's second coarse pass (2M − MAM) can lose definiteness.
        let (w, h) = (150, 120);
        let s = poisson(w, h);
        let mut hier = Hierarchy::from_stencil(s, vec![vec![1.0; w * h]]);
        assert!(hier.depth() >= 4);
        // Far too strong a correction: the cycle is no longer definite.
        hier.correction_scale = 4.0;
        let mut b = vec![0.0; w * h];
        b[5 * w + 3] = 1.0;
        b[40 * w + 60] = -0.5;
        let mut x = vec![0.0; w * h];
        let stats = pcg(&hier, &b, &mut x, 1e-8, 500);
        assert!(stats.restarted && stats.converged, "{stats:?}");
        hier.correction_scale = 1.0;
        let mut plain = vec![0.0; w * h];
        let reference = pcg(&hier, &b, &mut plain, 1e-8, 500);
        assert!(!reference.restarted && reference.converged, "{reference:?}");
    }

    #[test]
    fn stencil_and_csr_forms_agree() {
        let (w, h) = (9, 7);
        let mut s = Stencil::new(w, h, 2);
        for (i, c) in s.coeffs.iter_mut().enumerate() {
            *c = ((i * 37) % 11) as f64 - 5.0;
        }
        symmetrise(&mut s);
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

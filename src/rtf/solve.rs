//! Jacobi-preconditioned conjugate gradient on the assembled stencil (docs/DESIGN.md §5), by
//! the shared loop of [`crate::cg`].

use super::factors::System;

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveStats {
    pub iterations: usize,
    /// ‖b − A x‖ / ‖b‖ at the end.
    pub relative_residual: f64,
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    // Four partial sums in f64: exact enough and deterministic.
    let mut s = [0.0f64; 4];
    let chunks = a.len() / 4;
    for i in 0..chunks {
        for j in 0..4 {
            s[j] += a[4 * i + j] as f64 * b[4 * i + j] as f64;
        }
    }
    let mut t = (s[0] + s[1]) + (s[2] + s[3]);
    for i in 4 * chunks..a.len() {
        t += a[i] as f64 * b[i] as f64;
    }
    t
}

/// The assembled stencil with its Jacobi preconditioner, as the shared CG loop sees it.
struct Jacobi<'a> {
    sys: &'a System,
    inv_diag: Vec<f32>,
}

impl crate::cg::System<f32> for Jacobi<'_> {
    fn apply(&mut self, x: &[f32], out: &mut [f32]) {
        self.sys.apply(x, out);
    }
    fn precondition(&mut self, r: &[f32], z: &mut [f32]) {
        use rayon::prelude::*;
        const CHUNK: usize = 1 << 15;
        z.par_chunks_mut(CHUNK)
            .zip(r.par_chunks(CHUNK).zip(self.inv_diag.par_chunks(CHUNK)))
            .for_each(|(z, (r, m))| {
                for ((zi, &ri), &mi) in z.iter_mut().zip(r).zip(m) {
                    *zi = ri * mi;
                }
            });
    }
    fn dot(&self, a: &[f32], b: &[f32]) -> f64 {
        dot(a, b)
    }
}

/// Solve A x = b from the warm start in `x`, to ‖r‖ ≤ tol ‖b‖ or `max_iterations`.
pub fn pcg(sys: &System, b: &[f32], x: &mut [f32], tol: f32, max_iterations: usize) -> SolveStats {
    let mut jacobi = Jacobi {
        sys,
        inv_diag: sys.diag.iter().map(|&d| 1.0 / d).collect(),
    };
    let solved = crate::cg::solve(&mut jacobi, b, x, tol as f64, max_iterations);
    SolveStats {
        iterations: solved.iterations,
        relative_residual: solved.relative_residual,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plane::Plane;
    use crate::rtf::factors::{assemble, project_leaf, FactorInputs, FactorLayout};

    #[test]
    fn cg_reaches_its_tolerance_on_a_coupled_system() {
        let layout = FactorLayout::new(5, 0);
        let (w, h) = (40, 30);
        let n = w * h;
        // Two leaves per type, strongly coupled pairwise factors (smoothness ≫ data term).
        let leaves: Vec<Vec<crate::rtf::tree::LeafIndex>> = (0..layout.types())
            .map(|t| (0..n).map(|p| ((p * (t + 3)) % 7 < 3) as _).collect())
            .collect();
        let params: Vec<Vec<f32>> = (0..layout.types())
            .map(|t| {
                let mut v = Vec::new();
                for leaf in 0..2 {
                    let mut p = vec![0.0; layout.param_dim(t)];
                    let m = p.len();
                    if t == 0 {
                        p[0] = 1.0 + leaf as f32;
                        p[m - 1] = 0.05;
                    } else {
                        p[0] = 0.1 * leaf as f32;
                        p[m - 3] = 2.0;
                        p[m - 2] = -1.99;
                        p[m - 1] = 2.0;
                    }
                    project_leaf(&mut p, t == 0, 1e-3, 1e3);
                    v.extend(p);
                }
                v
            })
            .collect();
        let maps: Vec<Plane> = Vec::new();
        let inputs = FactorInputs {
            width: w,
            height: h,
            basis_maps: &maps,
            leaves: &leaves,
        };
        let sys = assemble(&layout, &inputs, &params);
        let mut x = vec![0.0f32; n];
        let stats = pcg(&sys, &sys.rhs, &mut x, 1e-6, 5000);
        assert!(stats.relative_residual <= 1e-6, "{stats:?}");
        assert!(stats.iterations > 1);
        // Independent residual check. The recurrence residual reaches 1e-6; the true one of
        // the f32 iterate on this deliberately ill-conditioned system is limited by f32
        // rounding of A x (|A||x| ≫ |b|), hence the looser bound.
        let mut ax = vec![0.0; n];
        sys.apply(&x, &mut ax);
        let res: f64 = ax
            .iter()
            .zip(&sys.rhs)
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        let bn: f64 = sys
            .rhs
            .iter()
            .map(|b| (*b as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(res / bn < 2e-4, "{}", res / bn);
        // A warm start at the solution needs no iteration.
        let again = pcg(&sys, &sys.rhs, &mut x, 1e-3, 5000);
        assert_eq!(again.iterations, 0);
    }
}

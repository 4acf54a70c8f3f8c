//! Jacobi-preconditioned conjugate gradient on the assembled stencil (docs/DESIGN.md §5).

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

/// Solve A x = b from the warm start in `x`, to ‖r‖ ≤ tol ‖b‖ or `max_iterations`.
pub fn pcg(sys: &System, b: &[f32], x: &mut [f32], tol: f32, max_iterations: usize) -> SolveStats {
    let n = b.len();
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return SolveStats {
            iterations: 0,
            relative_residual: 0.0,
        };
    }
    let inv_diag: Vec<f32> = sys.diag.iter().map(|&d| 1.0 / d).collect();
    let mut r = vec![0.0f32; n];
    sys.apply(x, &mut r);
    for i in 0..n {
        r[i] = b[i] - r[i];
    }
    let target = tol as f64 * bnorm;
    let mut rnorm = dot(&r, &r).sqrt();
    if rnorm <= target {
        return SolveStats {
            iterations: 0,
            relative_residual: rnorm / bnorm,
        };
    }
    let mut z: Vec<f32> = r.iter().zip(&inv_diag).map(|(a, b)| a * b).collect();
    let mut p = z.clone();
    let mut ap = vec![0.0f32; n];
    let mut rz = dot(&r, &z);
    let mut it = 0;
    while it < max_iterations {
        it += 1;
        sys.apply(&p, &mut ap);
        let pap = dot(&p, &ap);
        if pap <= 0.0 {
            break;
        }
        let alpha = (rz / pap) as f32;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        rnorm = dot(&r, &r).sqrt();
        if rnorm <= target {
            break;
        }
        for i in 0..n {
            z[i] = r[i] * inv_diag[i];
        }
        let rz_new = dot(&r, &z);
        let beta = (rz_new / rz) as f32;
        rz = rz_new;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    SolveStats {
        iterations: it,
        relative_residual: rnorm / bnorm,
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
        let leaves: Vec<Vec<u32>> = (0..layout.types())
            .map(|t| (0..n).map(|p| ((p * (t + 3)) % 7 < 3) as u32).collect())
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

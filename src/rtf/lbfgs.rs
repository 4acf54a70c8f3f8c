//! A compact projected L-BFGS: two-loop recursion, projection onto the feasible set after each
//! step, backtracking (Armijo) line search that only accepts decreases — so the loss never
//! rises, which the growth rounds rely on.

/// Minimise `f` from `x` for at most `iterations` steps; `f` returns (value, gradient);
/// `project` maps a point onto the feasible set; `start`, when known, is `f` at the (feasible)
/// `x`. Returns the final value.
pub fn minimize(
    x: &mut Vec<f64>,
    iterations: usize,
    memory: usize,
    start: Option<(f64, Vec<f64>)>,
    mut f: impl FnMut(&[f64]) -> (f64, Vec<f64>),
    project: impl Fn(&mut [f64]),
) -> f64 {
    let (mut fx, mut g) = match start {
        Some(s) => s,
        None => {
            project(x);
            f(x)
        }
    };
    let mut hist: Vec<(Vec<f64>, Vec<f64>, f64)> = Vec::new(); // (s, y, 1/sᵀy)
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
    let mut k = 0;
    while k < iterations {
        let gnorm = dot(&g, &g).sqrt();
        if gnorm == 0.0 || !fx.is_finite() {
            break;
        }
        // Two-loop recursion: d = −H g.
        let mut q = g.clone();
        let mut alphas = Vec::with_capacity(hist.len());
        for (s, y, rho) in hist.iter().rev() {
            let a = rho * dot(s, &q);
            q.iter_mut().zip(y).for_each(|(qi, yi)| *qi -= a * yi);
            alphas.push(a);
        }
        let gamma = hist
            .last()
            .map(|(s, y, _)| dot(s, y) / dot(y, y))
            .unwrap_or(1.0 / gnorm);
        q.iter_mut().for_each(|v| *v *= gamma);
        for ((s, y, rho), a) in hist.iter().zip(alphas.iter().rev()) {
            let b = rho * dot(y, &q);
            q.iter_mut().zip(s).for_each(|(qi, si)| *qi += (a - b) * si);
        }
        let mut d: Vec<f64> = q.iter().map(|v| -v).collect();
        if dot(&d, &g) >= 0.0 {
            hist.clear();
            d = g.iter().map(|v| -v / gnorm).collect();
        }
        // Backtracking on the projected path.
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            let mut xn: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + step * b).collect();
            project(&mut xn);
            let moved: f64 = dot(
                &g,
                &xn.iter()
                    .zip(x.iter())
                    .map(|(a, b)| a - b)
                    .collect::<Vec<_>>(),
            );
            if xn == *x {
                break;
            }
            let (fnew, gnew) = f(&xn);
            if fnew.is_finite() && fnew < fx && fnew <= fx + 1e-4 * moved.min(0.0) {
                accepted = Some((xn, fnew, gnew));
                break;
            }
            step *= 0.5;
        }
        let Some((xn, fnew, gnew)) = accepted else {
            if hist.is_empty() {
                break;
            }
            hist.clear();
            k += 1;
            continue;
        };
        let s: Vec<f64> = xn.iter().zip(x.iter()).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gnew.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        if sy > 1e-12 * dot(&s, &s).sqrt() * dot(&y, &y).sqrt() && sy > 0.0 {
            if hist.len() == memory.max(1) {
                hist.remove(0);
            }
            hist.push((s, y, 1.0 / sy));
        }
        *x = xn;
        fx = fnew;
        g = gnew;
        k += 1;
    }
    fx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_bounded_rosenbrock() {
        let f = |x: &[f64]| {
            let (a, b) = (x[0], x[1]);
            let v = (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2);
            let g = vec![
                -2.0 * (1.0 - a) - 400.0 * a * (b - a * a),
                200.0 * (b - a * a),
            ];
            (v, g)
        };
        let mut x = vec![-1.2, 1.0];
        let v = minimize(&mut x, 200, 8, None, f, |_| {});
        assert!(v < 1e-8, "{v} at {x:?}");
        // With the bound b ≤ 0.5 the optimum moves onto the bound.
        let mut x = vec![-1.2, 0.0];
        let v = minimize(&mut x, 300, 8, None, f, |x| x[1] = x[1].min(0.5));
        assert!(x[1] <= 0.5 && (x[1] - 0.5).abs() < 1e-3, "{x:?} {v}");
    }
}

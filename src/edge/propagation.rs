//! Propagation of sparse edge estimates to a full map (DESIGN.md §4), shared by the three
//! edge-based estimators: Levin et al.'s matting Laplacian L of a grey guide (3×3 windows),
//! then (L + λD) d = λ D ŝ with D the diagonal edge mask, solved by multigrid-preconditioned
//! CG ([`super::multigrid`]).
//!
//! Set `DME_EDGE_DEBUG=1` to print every solve's iterations, residual and times to stderr;
//! the same figures are returned as [`SolveStats`].
//!
//! Iteration counts and the maps' distance to a tight solve: docs/RESULTS.md (edge maps).

use super::grid::GridOperator;
pub use super::multigrid::SolveStats;
use super::multigrid::{pcg, Hierarchy, OperatorLevels, Stencil};
use crate::plane::Plane;

/// Estimates known only at some pixels: `values` is meaningful where `mask` is set.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseMap {
    pub values: Plane,
    pub mask: Vec<bool>,
}

impl SparseMap {
    pub fn empty(width: usize, height: usize) -> Self {
        SparseMap {
            values: Plane::new(width, height),
            mask: vec![false; width * height],
        }
    }

    pub fn count(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    pub fn set(&mut self, p: usize, value: f32) {
        self.values.data[p] = value;
        self.mask[p] = true;
    }

    /// Mean of the known values (None when there are none).
    pub fn mean(&self) -> Option<f64> {
        let (mut s, mut n) = (0.0, 0usize);
        for (v, &m) in self.values.data.iter().zip(&self.mask) {
            if m {
                s += *v as f64;
                n += 1;
            }
        }
        (n > 0).then(|| s / n as f64)
    }
}

/// Settings of the propagation (part of [`super::EdgeConfig`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PropagationSettings {
    pub epsilon: f64,
    pub lambda: f64,
    pub tolerance: f64,
    pub max_iterations: usize,
}

/// Levin et al.'s matting Laplacian of `guide` (values in [0, 1]) over all 3×3 windows that fit
/// inside the image, as a radius-2 stencil, assembled window by window — the plain form, kept
/// as the reference of [`matting_laplacian_grid`], which the solver uses:
/// L_ij = Σ_{k: i,j ∈ w_k} δ_ij − (1 + (I_i − μ_k)(I_j − μ_k) / (σ_k² + ε/9)) / 9.
pub fn matting_laplacian(guide: &Plane, epsilon: f64) -> Stencil {
    let (w, h) = (guide.width, guide.height);
    let mut s = Stencil::new(w, h, 2);
    if w < 3 || h < 3 {
        return s;
    }
    let taps = s.taps();
    let mut vals = [0f64; 9];
    let mut idx = [(0usize, 0usize); 9];
    for cy in 1..h - 1 {
        for cx in 1..w - 1 {
            let mut k = 0;
            for dy in 0..3 {
                for dx in 0..3 {
                    let (x, y) = (cx + dx - 1, cy + dy - 1);
                    vals[k] = guide.get(x, y) as f64;
                    idx[k] = (x, y);
                    k += 1;
                }
            }
            let mean = vals.iter().sum::<f64>() / 9.0;
            let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 9.0;
            let inv = 1.0 / (var + epsilon / 9.0);
            for i in 0..9 {
                let (xi, yi) = idx[i];
                let row = (yi * w + xi) * taps;
                let di = vals[i] - mean;
                for j in 0..9 {
                    let (xj, yj) = idx[j];
                    let delta = if i == j { 1.0 } else { 0.0 };
                    let v = delta - (1.0 + di * (vals[j] - mean) * inv) / 9.0;
                    let t = s.tap(xj as isize - xi as isize, yj as isize - yi as isize);
                    s.coeffs[row + t] += v;
                }
            }
        }
    }
    s
}

/// [`matting_laplacian`] straight into the solver's padded planes, row by row: per window
/// its mean and 1/(σ² + ε/9) once, then for every upper coupling (dx, dy) the sum over the
/// windows holding both pixels, vectorised along the row. Why: the per-window scatter of
/// 81 entries, then the copy into planes, cost a tenth of a whole edge map.
pub fn matting_laplacian_grid(guide: &Plane, epsilon: f64) -> GridOperator<f64> {
    crate::simd::dispatch(|| matting_laplacian_grid_kernel(guide, epsilon))
}

#[inline(always)]
fn matting_laplacian_grid_kernel(guide: &Plane, epsilon: f64) -> GridOperator<f64> {
    let (w, h) = (guide.width, guide.height);
    let mut g = GridOperator::<f64>::new(w, h, 1, 2);
    if w < 3 || h < 3 {
        return g;
    }
    let img: Vec<f64> = guide.data.iter().map(|&v| v as f64).collect();
    // Window statistics at every valid centre (1 ≤ x ≤ w − 2, 1 ≤ y ≤ h − 2), summed in the
    // same order as the reference assembly.
    let mut mean = vec![0.0; w * h];
    let mut inv = vec![0.0; w * h];
    for cy in 1..h - 1 {
        for cx in 1..w - 1 {
            let mut vals = [0f64; 9];
            for dy in 0..3 {
                for dx in 0..3 {
                    vals[dy * 3 + dx] = img[(cy + dy - 1) * w + cx + dx - 1];
                }
            }
            let m = vals.iter().sum::<f64>() / 9.0;
            let var = vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / 9.0;
            mean[cy * w + cx] = m;
            inv[cy * w + cx] = 1.0 / (var + epsilon / 9.0);
        }
    }
    let centre = g.centre_tap();
    for t in centre..g.taps() {
        let (dx, dy) = g.offset(t);
        let delta = if t == centre { 1.0 } else { 0.0 };
        for y in 0..h {
            let qy = y as isize + dy;
            if qy >= h as isize {
                continue;
            }
            let qy = qy as usize;
            let row_start = g.plane_start(t, 0, 0) + g.padded(0, y);
            let out = &mut g.coeffs[row_start..][..w];
            let here = &img[y * w..][..w];
            let there_row = &img[qy * w..][..w];
            // Window centres holding (x, y) and (x + dx, qy): rows within 1 of both.
            for cy in qy.max(1) - 1..=(y + 1).min(h - 2) {
                if cy < qy.saturating_sub(1) || cy == 0 {
                    continue;
                }
                let m_row = &mean[cy * w..][..w];
                let i_row = &inv[cy * w..][..w];
                for ox in dx.max(0) - 1..=dx.min(0) + 1 {
                    // Centre column x + ox in [1, w − 2]; then x + dx is inside too.
                    let x0 = (1 - ox).max(0) as usize;
                    let x1 = (w as isize - 2 - ox).min(w as isize - 1);
                    if x1 < x0 as isize {
                        continue;
                    }
                    let n = x1 as usize + 1 - x0;
                    let c0 = (x0 as isize + ox) as usize;
                    let j0 = (x0 as isize + dx) as usize;
                    let cells = out[x0..][..n]
                        .iter_mut()
                        .zip(&here[x0..][..n])
                        .zip(&there_row[j0..][..n])
                        .zip(m_row[c0..][..n].iter().zip(&i_row[c0..][..n]));
                    for (((o, &a), &b), (&mu, &iv)) in cells {
                        *o += delta - (1.0 + (a - mu) * (b - mu) * iv) / 9.0;
                    }
                }
            }
        }
    }
    g
}

/// The matting Laplacian of one guide with its multigrid hierarchy, reusable for several
/// sparse maps (Zhuo–Sim and variance ratio share the input image as guide).
pub struct MattingSystem {
    /// L with its transfers and Galerkin products, shared by every edge mask D.
    levels: OperatorLevels,
}

impl MattingSystem {
    pub fn new(guide: &Plane, epsilon: f64) -> Self {
        let laplacian = matting_laplacian_grid(guide, epsilon);
        // The coarse levels must represent what L leaves (almost) free: a + b·guide.
        let near_null = vec![
            vec![1.0; guide.len()],
            guide.data.iter().map(|&v| v as f64).collect(),
        ];
        MattingSystem {
            levels: OperatorLevels::new(laplacian, near_null),
        }
    }

    /// Solve (L + λD) d = λ D ŝ. Where nothing is known the map is constant (`fallback`);
    /// where the guide is too small for a 3×3 window, the mean of the known values.
    pub fn propagate(
        &self,
        sparse: &SparseMap,
        settings: &PropagationSettings,
        fallback: f32,
    ) -> (Plane, SolveStats) {
        self.propagate_from(sparse, settings, fallback, None)
    }

    /// [`Self::propagate`] with CG started from `start` (a map of a similar system, e.g. the
    /// same estimates propagated along another guide) instead of the mean of the estimates.
    pub fn propagate_from(
        &self,
        sparse: &SparseMap,
        settings: &PropagationSettings,
        fallback: f32,
        start: Option<&Plane>,
    ) -> (Plane, SolveStats) {
        let (w, h) = (self.levels.fine().nodes_w, self.levels.fine().nodes_h);
        assert_eq!((sparse.values.width, sparse.values.height), (w, h));
        let trivial = SolveStats {
            iterations: 0,
            relative_residual: 0.0,
            converged: true,
            levels: 0,
            restarted: false,
        };
        let Some(mean) = sparse.mean() else {
            return (Plane::filled(w, h, fallback), trivial);
        };
        if w < 3 || h < 3 {
            return (Plane::filled(w, h, mean as f32), trivial);
        }
        let mut mass = vec![0.0; w * h];
        let mut b = vec![0.0; w * h];
        for (p, &known) in sparse.mask.iter().enumerate() {
            if known {
                mass[p] = settings.lambda;
                b[p] = settings.lambda * sparse.values.data[p] as f64;
            }
        }
        let setup_start = std::time::Instant::now();
        let hierarchy = Hierarchy::with_mass(&self.levels, &mass);
        let setup = setup_start.elapsed();
        let solve_start = std::time::Instant::now();
        // Constants are (almost) free under L: the mean is a start close to the answer far
        // from the edges.
        let mut x: Vec<f64> = match start {
            Some(s) => s.data.iter().map(|&v| v as f64).collect(),
            None => vec![mean; w * h],
        };
        let stats = pcg(
            &hierarchy,
            &b,
            &mut x,
            settings.tolerance,
            settings.max_iterations,
        );
        if std::env::var_os("DME_EDGE_DEBUG").is_some() {
            eprintln!(
                "edge propagation {w}x{h}: {} known, {} iterations, relative residual {:.2e}, \
                 {} levels, setup {:.1?}, solve {:.1?}{}",
                sparse.count(),
                stats.iterations,
                stats.relative_residual,
                stats.levels,
                setup,
                solve_start.elapsed(),
                match (stats.converged, stats.restarted) {
                    (true, false) => "",
                    (true, true) => " (restarted with the plain cycle)",
                    (false, _) => " (NOT converged)",
                }
            );
        }
        let map = Plane::from_fn(w, h, |xi, y| {
            let v = x[y * w + xi] as f32;
            if v.is_finite() {
                v
            } else {
                mean as f32
            }
        });
        (map, stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> PropagationSettings {
        PropagationSettings {
            epsilon: 1e-7,
            lambda: 1e-3,
            tolerance: 1e-6,
            max_iterations: 1000,
        }
    }

    #[test]
    fn the_row_wise_assembly_equals_the_window_scatter() {
        for &(w, h) in &[(3, 3), (4, 7), (9, 5), (23, 17)] {
            let g = Plane::from_fn(w, h, |x, y| ((x * 37 + y * 91) % 17) as f32 / 17.0);
            let reference = matting_laplacian(&g, 1e-7).to_grid();
            let fast = matting_laplacian_grid(&g, 1e-7);
            for y in 0..h {
                for x in 0..w {
                    for t in 0..reference.taps() {
                        let (a, b) = (reference.get(t, 0, 0, x, y), fast.get(t, 0, 0, x, y));
                        assert!(
                            (a - b).abs() <= 1e-9 * (1.0 + a.abs()),
                            "{w}x{h} ({x}, {y}) tap {t}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn laplacian_rows_sum_to_zero_and_it_is_symmetric() {
        let g = Plane::from_fn(12, 9, |x, y| ((x * 37 + y * 91) % 17) as f32 / 17.0);
        let l = matting_laplacian(&g, 1e-7);
        let taps = l.taps();
        for y in 0..9isize {
            for x in 0..12isize {
                let p = (y * 12 + x) as usize;
                let row = &l.coeffs[p * taps..(p + 1) * taps];
                let sum: f64 = row.iter().sum();
                assert!(sum.abs() < 1e-6, "row sum {sum}");
                for dy in -2..=2isize {
                    for dx in -2..=2isize {
                        let (qx, qy) = (x + dx, y + dy);
                        if qx < 0 || qy < 0 || qx >= 12 || qy >= 9 {
                            continue;
                        }
                        let q = (qy * 12 + qx) as usize;
                        let a = row[l.tap(dx, dy)];
                        let b = l.coeffs[q * taps + l.tap(-dx, -dy)];
                        assert!((a - b).abs() < 1e-9 * (1.0 + a.abs()));
                    }
                }
            }
        }
    }

    #[test]
    fn reproduces_a_smooth_map_from_a_sparse_mask_and_reaches_its_residual() {
        let (w, h) = (64, 56);
        // The maps the matting prior leaves free are the locally affine functions of the
        // guide: a smooth target d = a + b·I must come back exactly from a sparse lattice.
        let guide = Plane::from_fn(w, h, |x, y| {
            0.5 + 0.3 * ((x as f32 * 0.15).sin() * (y as f32 * 0.1).cos())
        });
        let truth = |x: usize, y: usize| 1.0 + 2.0 * guide.get(x, y);
        let mut sparse = SparseMap::empty(w, h);
        for y in (0..h).step_by(5) {
            for x in (0..w).step_by(5) {
                sparse.set(y * w + x, truth(x, y));
            }
        }
        let sys = MattingSystem::new(&guide, 1e-7);
        let (map, stats) = sys.propagate(&sparse, &settings(), 0.0);
        assert!(
            stats.converged && stats.relative_residual <= 1e-6,
            "{stats:?}"
        );
        // The solve is exact enough: a far tighter tolerance moves the map by < 1e-3.
        let tight = PropagationSettings {
            tolerance: 1e-12,
            ..settings()
        };
        let (exact, _) = sys.propagate(&sparse, &tight, 0.0);
        let solver_error = map
            .data
            .iter()
            .zip(&exact.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(solver_error < 1e-3, "solver error {solver_error}");
        // The model itself (λ = 1e-3 against ε = 1e-7) shrinks the slope a little: the map
        // stays within 5 % of the target's range (1.2).
        let mut worst = 0f32;
        for y in 0..h {
            for x in 0..w {
                worst = worst.max((map.get(x, y) - truth(x, y)).abs());
            }
        }
        assert!(worst < 0.06, "max error {worst}, {stats:?}");
    }

    #[test]
    fn no_known_values_give_the_fallback_and_a_single_one_a_constant() {
        let g = Plane::filled(20, 10, 0.3);
        let sys = MattingSystem::new(&g, 1e-7);
        let (m, _) = sys.propagate(&SparseMap::empty(20, 10), &settings(), 2.5);
        assert!(m.data.iter().all(|&v| v == 2.5));
        let mut one = SparseMap::empty(20, 10);
        one.set(37, 1.7);
        let (m, stats) = sys.propagate(&one, &settings(), 2.5);
        assert!(stats.converged, "{stats:?}");
        assert!(
            m.data.iter().all(|&v| (v - 1.7).abs() < 1e-3),
            "{:?}",
            m.min_max()
        );
    }
}

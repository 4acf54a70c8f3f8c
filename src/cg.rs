//! Preconditioned conjugate gradient: the one loop behind the RTF's solves (DESIGN.md §5), the
//! matting propagation's multigrid solve (§4) and the deconvolution's IRLS passes (§7).
//!
//! A [`System`] brings its operator, its preconditioner and its inner product; the loop is the
//! same for all. Scalars (α, β, norms) are f64; a lane of f32 takes α and β rounded to f32, as
//! the vector update is done in the lane's own precision.

/// One element of a CG vector: a value, or several values solved together (colour channels).
pub trait Lane: Copy + Send + Sync {
    /// self + a · p, in the lane's precision.
    fn add_scaled(self, a: f64, p: Self) -> Self;
    /// self − o.
    fn minus(self, o: Self) -> Self;
    /// The zero lane.
    fn zero() -> Self;
}

impl Lane for f32 {
    #[inline]
    fn add_scaled(self, a: f64, p: f32) -> f32 {
        self + a as f32 * p
    }
    #[inline]
    fn minus(self, o: f32) -> f32 {
        self - o
    }
    fn zero() -> f32 {
        0.0
    }
}

impl Lane for f64 {
    #[inline]
    fn add_scaled(self, a: f64, p: f64) -> f64 {
        self + a * p
    }
    #[inline]
    fn minus(self, o: f64) -> f64 {
        self - o
    }
    fn zero() -> f64 {
        0.0
    }
}

impl<const C: usize> Lane for [f32; C] {
    #[inline]
    fn add_scaled(self, a: f64, p: [f32; C]) -> [f32; C] {
        let a = a as f32;
        std::array::from_fn(|c| self[c] + a * p[c])
    }
    #[inline]
    fn minus(self, o: [f32; C]) -> [f32; C] {
        std::array::from_fn(|c| self[c] - o[c])
    }
    fn zero() -> [f32; C] {
        [0.0; C]
    }
}

/// A symmetric positive definite system A x = b as CG sees it.
pub trait System<L: Lane> {
    /// out = A x (with whatever scratch space the system keeps).
    fn apply(&mut self, x: &[L], out: &mut [L]);
    /// z = M⁻¹ r.
    fn precondition(&mut self, r: &[L], z: &mut [L]);
    /// The inner product, accumulated in f64 in an order of the system's choosing.
    fn dot(&self, a: &[L], b: &[L]) -> f64;
    /// Flexible CG (Polak–Ribière β, clamped at 0): robust to a preconditioner that is not
    /// exactly symmetric, such as a single-precision multigrid cycle.
    fn flexible(&self) -> bool {
        false
    }
    /// CG broke down (a non-positive curvature or ⟨r, z⟩): switch to a safer preconditioner
    /// and return true to restart from the current iterate, or false to stop.
    fn fall_back(&mut self) -> bool {
        false
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solved {
    pub iterations: usize,
    /// ‖b − A x‖ / ‖b‖ at the end (0 for b = 0).
    pub relative_residual: f64,
    pub converged: bool,
    /// [`System::fall_back`] was taken.
    pub restarted: bool,
}

/// Solve A x = b from the warm start in `x`, until ‖b − A x‖ ≤ `tolerance`·‖b‖ or
/// `max_iterations` updates. b = 0 gives x = 0.
pub fn solve<L: Lane, S: System<L>>(
    sys: &mut S,
    b: &[L],
    x: &mut [L],
    tolerance: f64,
    max_iterations: usize,
) -> Solved {
    let n = b.len();
    let bnorm = sys.dot(b, b).sqrt();
    let mut out = Solved {
        iterations: 0,
        relative_residual: 0.0,
        converged: true,
        restarted: false,
    };
    if bnorm == 0.0 {
        x.iter_mut().for_each(|v| *v = L::zero());
        return out;
    }
    let target = tolerance * bnorm;
    let mut r = vec![L::zero(); n];
    sys.apply(x, &mut r);
    for (ri, &bi) in r.iter_mut().zip(b) {
        *ri = bi.minus(*ri);
    }
    let mut rnorm = sys.dot(&r, &r).sqrt();
    let mut z = vec![L::zero(); n];
    let mut q = vec![L::zero(); n];
    let flexible = sys.flexible();
    let mut r_prev = if flexible { r.clone() } else { Vec::new() };
    sys.precondition(&r, &mut z);
    let mut p = z.clone();
    let mut rz = sys.dot(&r, &z);
    while rnorm > target && out.iterations < max_iterations {
        sys.apply(&p, &mut q);
        let pq = sys.dot(&p, &q);
        if pq <= 0.0 || !pq.is_finite() || rz <= 0.0 || !rz.is_finite() {
            if sys.fall_back() {
                out.restarted = true;
                sys.precondition(&r, &mut z);
                p.copy_from_slice(&z);
                rz = sys.dot(&r, &z);
                continue;
            }
            break;
        }
        let alpha = rz / pq;
        if flexible {
            r_prev.copy_from_slice(&r);
        }
        step(x, &mut r, &p, &q, alpha);
        out.iterations += 1;
        rnorm = sys.dot(&r, &r).sqrt();
        if rnorm <= target {
            break;
        }
        sys.precondition(&r, &mut z);
        let rz_new = sys.dot(&r, &z);
        let beta = if flexible {
            ((rz_new - sys.dot(&z, &r_prev)) / rz).max(0.0)
        } else {
            rz_new / rz
        };
        rz = rz_new;
        new_direction(&mut p, &z, beta);
    }
    out.relative_residual = rnorm / bnorm;
    out.converged = rnorm <= target;
    out
}

/// Elements per task of the vector updates: below twice it, one thread does the whole vector.
const UPDATE_CHUNK: usize = 1 << 15;

/// x += α p and r −= α q, element by element (in parallel for long vectors: each element on
/// its own, so the result does not depend on the split).
fn step<L: Lane>(x: &mut [L], r: &mut [L], p: &[L], q: &[L], alpha: f64) {
    use rayon::prelude::*;
    let run = |x: &mut [L], r: &mut [L], p: &[L], q: &[L]| {
        for (((x, r), &p), &q) in x.iter_mut().zip(r.iter_mut()).zip(p).zip(q) {
            *x = x.add_scaled(alpha, p);
            *r = r.add_scaled(-alpha, q);
        }
    };
    if x.len() < 2 * UPDATE_CHUNK {
        return run(x, r, p, q);
    }
    x.par_chunks_mut(UPDATE_CHUNK)
        .zip(r.par_chunks_mut(UPDATE_CHUNK))
        .zip(p.par_chunks(UPDATE_CHUNK).zip(q.par_chunks(UPDATE_CHUNK)))
        .for_each(|((x, r), (p, q))| run(x, r, p, q));
}

/// p = z + β p, element by element, as [`step`].
fn new_direction<L: Lane>(p: &mut [L], z: &[L], beta: f64) {
    use rayon::prelude::*;
    let run = |p: &mut [L], z: &[L]| {
        for (p, &z) in p.iter_mut().zip(z) {
            *p = z.add_scaled(beta, *p);
        }
    };
    if p.len() < 2 * UPDATE_CHUNK {
        return run(p, z);
    }
    p.par_chunks_mut(UPDATE_CHUNK)
        .zip(z.par_chunks(UPDATE_CHUNK))
        .for_each(|(p, z)| run(p, z));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 1-D Laplacian plus a diagonal shift, Jacobi-preconditioned.
    struct Chain {
        shift: f64,
        inv_diag: f64,
    }

    impl System<f64> for Chain {
        fn apply(&mut self, x: &[f64], out: &mut [f64]) {
            let n = x.len();
            for i in 0..n {
                let left = if i > 0 { x[i - 1] } else { 0.0 };
                let right = if i + 1 < n { x[i + 1] } else { 0.0 };
                out[i] = (2.0 + self.shift) * x[i] - left - right;
            }
        }
        fn precondition(&mut self, r: &[f64], z: &mut [f64]) {
            for (zi, &ri) in z.iter_mut().zip(r) {
                *zi = ri * self.inv_diag;
            }
        }
        fn dot(&self, a: &[f64], b: &[f64]) -> f64 {
            a.iter().zip(b).map(|(x, y)| x * y).sum()
        }
    }

    #[test]
    fn reaches_its_tolerance_and_a_zero_rhs_gives_zero() {
        let mut sys = Chain {
            shift: 0.01,
            inv_diag: 1.0 / 2.01,
        };
        let b: Vec<f64> = (0..200).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
        let mut x = vec![0.0; 200];
        let s = solve(&mut sys, &b, &mut x, 1e-10, 1000);
        assert!(s.converged && s.relative_residual <= 1e-10, "{s:?}");
        let mut ax = vec![0.0; 200];
        sys.apply(&x, &mut ax);
        let err = ax
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-7, "{err}");
        let mut x = vec![1.0; 200];
        let s = solve(&mut sys, &vec![0.0; 200], &mut x, 1e-10, 1000);
        assert_eq!(s.iterations, 0);
        assert!(x.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn flexible_cg_solves_the_same_system() {
        struct Flexible(Chain);
        impl System<f64> for Flexible {
            fn apply(&mut self, x: &[f64], out: &mut [f64]) {
                self.0.apply(x, out)
            }
            fn precondition(&mut self, r: &[f64], z: &mut [f64]) {
                self.0.precondition(r, z)
            }
            fn dot(&self, a: &[f64], b: &[f64]) -> f64 {
                self.0.dot(a, b)
            }
            fn flexible(&self) -> bool {
                true
            }
        }
        let mut sys = Flexible(Chain {
            shift: 0.1,
            inv_diag: 1.0 / 2.1,
        });
        let b: Vec<f64> = (0..64).map(|i| (i as f64 * 0.3).sin()).collect();
        let mut x = vec![0.0; 64];
        let s = solve(&mut sys, &b, &mut x, 1e-9, 500);
        assert!(s.converged, "{s:?}");
    }
}

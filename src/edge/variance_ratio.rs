//! Variance-ratio edge estimator — a RECONSTRUCTION. The paper's [20] estimates defocus "by
//! analyzing the ratio of the variances of the first- and second-order gradients"; that
//! source was not identified, so this module builds the estimator from the idea alone
//! (DESIGN.md §4), and is not a faithful port of any published code.
//!
//! For a step of height A blurred by a Gaussian of total scale s, f′ = A·g_s and f″ = A·g_s′,
//! so ∫f′² / ∫f″² = 2s². Measured with Gaussian-derivative filters of scale σ_d, s² = σ² + σ_d².
//! At each edge pixel both squared derivatives are taken along the gradient direction and
//! summed under a Gaussian window of sd σ_w laid along that direction. A finite window
//! weights the tails of f″² less than those of f′², which biases the plain ratio; for a
//! Gaussian window the weighted ratio is exactly ρ = 2s² + s⁴/σ_w², which we invert:
//! s² = σ_w²(sqrt(1 + ρ/σ_w²) − 1) (without it the estimate reads high, by ~37 % at
//! σ = 3 with σ_w = 2.5). `variance_window_correction = false` gives the plain ρ/2 of DESIGN.md §4.

use super::filters::{bilinear, Gradient, Hessian};
use super::noise::{derivative_gain, EdgeNoise};
use super::propagation::SparseMap;
use super::EdgeConfig;
use crate::plane::Plane;

/// σ from the windowed ratio ρ = Σw f′² / Σw f″², for derivative scale `sigma_d` and window
/// sd `sigma_w` (None for a non-finite ratio); clipped to [0, `sigma_max`].
pub fn sigma_from_variance_ratio(
    rho: f64,
    sigma_d: f64,
    sigma_w: f64,
    window_correction: bool,
    sigma_max: f64,
) -> Option<f64> {
    if !rho.is_finite() || rho <= 0.0 {
        return None;
    }
    let s2 = if window_correction {
        sigma_w * sigma_w * ((1.0 + rho / (sigma_w * sigma_w)).sqrt() - 1.0)
    } else {
        rho / 2.0
    };
    Some((s2 - sigma_d * sigma_d).max(0.0).sqrt().min(sigma_max))
}

/// Under noise a second derivative that the noise buries is taken as at most this share of
/// the noise's energy: the edge then reads as blurred as that bound allows, not sharp.
const BURIED_SECOND: f64 = 0.25;

/// The sparse σ map at `edges`. `gradient` must be at `cfg.variance_derivative_sigma`. With
/// `noise`, both windowed energies are less the energy the noise is expected to add to them
/// (the second derivative's is the larger by far, so noise reads as sharpness).
pub fn sparse_sigma(
    image: &Plane,
    gradient: &Gradient,
    edges: &[bool],
    noise: Option<&EdgeNoise>,
    cfg: &EdgeConfig,
) -> SparseMap {
    let gains = (
        derivative_gain(cfg.variance_derivative_sigma, 1),
        derivative_gain(cfg.variance_derivative_sigma, 2),
    );
    let hessian = Hessian::new(image, cfg.variance_derivative_sigma);
    let (w, h) = (image.width, image.height);
    let sw = cfg.variance_window_sigma;
    let half = (3.0 * sw).ceil() as isize;
    let window: Vec<(f32, f32)> = (-half..=half)
        .map(|k| (k as f32, (-(k * k) as f64 / (2.0 * sw * sw)).exp() as f32))
        .collect();
    let window_sum: f64 = window.iter().map(|&(_, wk)| wk as f64).sum();
    let mut sparse = SparseMap::empty(w, h);
    for (p, &is_edge) in edges.iter().enumerate() {
        if !is_edge {
            continue;
        }
        let (gx, gy) = (gradient.dx.data[p], gradient.dy.data[p]);
        let m = gx.hypot(gy);
        if m <= 0.0 {
            continue;
        }
        let (nx, ny) = (gx / m, gy / m);
        let (x, y) = ((p % w) as f32, (p / w) as f32);
        let (mut first, mut second) = (0f64, 0f64);
        for &(k, wk) in &window {
            let (sx, sy) = (x + k * nx, y + k * ny);
            let d1 = nx * bilinear(&gradient.dx, sx, sy) + ny * bilinear(&gradient.dy, sx, sy);
            let d2 = nx * nx * bilinear(&hessian.dxx, sx, sy)
                + 2.0 * nx * ny * bilinear(&hessian.dxy, sx, sy)
                + ny * ny * bilinear(&hessian.dyy, sx, sy);
            first += (wk * d1 * d1) as f64;
            second += (wk * d2 * d2) as f64;
        }
        if let Some(n) = noise {
            let v = n.variance(p) as f64 * window_sum;
            first -= gains.0 * v;
            if first <= 0.0 {
                continue;
            }
            second = (second - gains.1 * v).max(BURIED_SECOND * gains.1 * v);
        }
        if second <= 0.0 {
            continue;
        }
        if let Some(s) = sigma_from_variance_ratio(
            first / second,
            cfg.variance_derivative_sigma,
            sw,
            cfg.variance_window_correction,
            cfg.sigma_max,
        ) {
            sparse.set(p, s as f32);
        }
    }
    sparse
}

#[cfg(test)]
mod tests {
    use super::super::canny::canny;
    use super::super::zhuo_sim::tests::blurred_step;
    use super::*;

    #[test]
    fn recovers_the_sigma_of_a_blurred_step_within_ten_percent() {
        let cfg = EdgeConfig::default();
        for sigma in [1.0, 1.5, 2.0, 3.0] {
            let img = blurred_step(64, 24, 32.0, sigma);
            let g = Gradient::new(&img, cfg.variance_derivative_sigma);
            let edges = canny(&g, cfg.canny_high_threshold, cfg.canny_low_ratio, None);
            let sparse = sparse_sigma(&img, &g, &edges, None, &cfg);
            assert!(
                sparse.count() >= 20,
                "σ {sigma}: {} estimates",
                sparse.count()
            );
            for p in (0..64 * 24).filter(|&p| sparse.mask[p]) {
                let est = sparse.values.data[p] as f64;
                assert!((est - sigma).abs() <= 0.1 * sigma, "σ {sigma}: got {est}");
            }
        }
    }

    #[test]
    fn window_correction_inverts_the_windowed_ratio() {
        let (sd, sw) = (1.0, 2.5);
        for sigma in [0.5f64, 1.5, 3.0] {
            let s2 = sigma * sigma + sd * sd;
            let rho = 2.0 * s2 + s2 * s2 / (sw * sw);
            let got = sigma_from_variance_ratio(rho, sd, sw, true, 10.0).unwrap();
            assert!((got - sigma).abs() < 1e-9, "{got}");
            // Without the correction the same ratio reads too high.
            assert!(sigma_from_variance_ratio(rho, sd, sw, false, 10.0).unwrap() > sigma);
        }
        assert_eq!(sigma_from_variance_ratio(f64::NAN, sd, sw, true, 3.3), None);
    }
}

//! Zhuo & Sim 2011 (the paper's [21]), as DESIGN.md §4 pins it: the ratio of Gaussian-derivative
//! gradient magnitudes at two scales at Canny edges gives the edge's blur σ, a sparse joint
//! bilateral filter removes outliers, and the matting propagation fills the map.
//!
//! Sign convention, checked numerically in the tests: for a step blurred by a Gaussian of σ,
//! |∇_s I| at the edge is A / sqrt(2π(σ² + s²)), so R = |∇_σ1| / |∇_σ2| =
//! sqrt((σ² + σ2²)/(σ² + σ1²)) ∈ (1, σ2/σ1] for σ1 < σ2, and
//! σ = sqrt((R²σ1² − σ2²)/(1 − R²)) is the edge's own blur.

use super::filters::Gradient;
use super::noise::{gradient_energy_gain, EdgeNoise};
use super::propagation::SparseMap;
use super::EdgeConfig;
use crate::plane::Plane;

/// σ of the blur from the gradient-magnitude ratio R = |∇_σ1| / |∇_σ2|, or None where R is
/// outside (r_min, σ2/σ1]; clipped at `sigma_max`.
pub fn sigma_from_ratio(
    ratio: f64,
    sigma1: f64,
    sigma2: f64,
    ratio_min: f64,
    sigma_max: f64,
) -> Option<f64> {
    if !(ratio > ratio_min && ratio <= sigma2 / sigma1) {
        return None;
    }
    let r2 = ratio * ratio;
    let s2 = (r2 * sigma1 * sigma1 - sigma2 * sigma2) / (1.0 - r2);
    Some(s2.max(0.0).sqrt().min(sigma_max))
}

/// The sparse σ map at the edge pixels `edges`, before the bilateral filter.
/// `grad_small` must be the gradient at σ1 (`cfg.gradient_sigma_small`). With `noise`, the
/// ratio is of the magnitudes the edge would have without it: each squared magnitude less the
/// energy the noise adds at its scale (more at σ1 than at σ2, so noise reads as sharpness).
pub fn sparse_sigma(
    image: &Plane,
    grad_small: &Gradient,
    edges: &[bool],
    noise: Option<&EdgeNoise>,
    cfg: &EdgeConfig,
) -> SparseMap {
    let grad_large = Gradient::new(image, cfg.gradient_sigma_large);
    let gains = (
        gradient_energy_gain(cfg.gradient_sigma_small),
        gradient_energy_gain(cfg.gradient_sigma_large),
    );
    let (w, h) = (image.width, image.height);
    let mut sparse = SparseMap::empty(w, h);
    for (p, &is_edge) in edges.iter().enumerate() {
        if !is_edge {
            continue;
        }
        let ratio = match noise {
            Some(n) => {
                let v = n.variance(p) as f64;
                let e1 = energy(grad_small, p) - gains.0 * v;
                let e2 = energy(&grad_large, p) - gains.1 * v;
                if e1 <= 0.0 || e2 <= 0.0 {
                    continue;
                }
                (e1 / e2).sqrt()
            }
            None => {
                let m1 = grad_small.dx.data[p].hypot(grad_small.dy.data[p]) as f64;
                let m2 = grad_large.dx.data[p].hypot(grad_large.dy.data[p]) as f64;
                if m2 <= 0.0 {
                    continue;
                }
                m1 / m2
            }
        };
        if let Some(s) = sigma_from_ratio(
            ratio,
            cfg.gradient_sigma_small,
            cfg.gradient_sigma_large,
            cfg.ratio_min,
            cfg.sigma_max,
        ) {
            sparse.set(p, s as f32);
        }
    }
    sparse
}

/// |∇|² at pixel index `p`.
fn energy(g: &Gradient, p: usize) -> f64 {
    let (x, y) = (g.dx.data[p] as f64, g.dy.data[p] as f64);
    x * x + y * y
}

/// Joint bilateral filter of the known values of `sparse`, among themselves only: each known
/// pixel becomes the weighted mean of the known pixels within 3 spatial sd, weighted by
/// spatial distance and by guide similarity.
pub fn sparse_bilateral(
    sparse: &SparseMap,
    guide: &Plane,
    spatial_sigma: f64,
    range_sigma: f64,
) -> SparseMap {
    let (w, h) = (guide.width, guide.height);
    let rad = (3.0 * spatial_sigma).ceil() as isize;
    let side = (2 * rad + 1) as usize;
    let mut spatial = vec![0f32; side * side];
    for dy in -rad..=rad {
        for dx in -rad..=rad {
            let d2 = (dx * dx + dy * dy) as f64;
            spatial[((dy + rad) as usize) * side + (dx + rad) as usize] =
                (-d2 / (2.0 * spatial_sigma * spatial_sigma)).exp() as f32;
        }
    }
    // Range weights tabulated on |ΔI| ∈ [0, 1] (guides are in [0, 1]).
    const BINS: usize = 1024;
    let range: Vec<f32> = (0..=BINS)
        .map(|i| {
            let d = i as f64 / BINS as f64;
            (-d * d / (2.0 * range_sigma * range_sigma)).exp() as f32
        })
        .collect();
    // The known columns of every row, ascending: the window visits only those (a few per
    // cent of its pixels), in the same order as a scan of the whole window.
    let known: Vec<Vec<isize>> = (0..h)
        .map(|y| {
            (0..w)
                .filter(|&x| sparse.mask[y * w + x])
                .map(|x| x as isize)
                .collect()
        })
        .collect();
    let mut out = sparse.clone();
    for y in 0..h as isize {
        for &x in &known[y as usize] {
            let p = y as usize * w + x as usize;
            let gp = guide.data[p];
            let (mut num, mut den) = (0f32, 0f32);
            for qy in (y - rad).max(0)..=(y + rad).min(h as isize - 1) {
                let srow = ((qy - y + rad) as usize) * side;
                let row = &known[qy as usize];
                let first = row.partition_point(|&k| k < x - rad);
                for &qx in row[first..].iter().take_while(|&&k| k <= x + rad) {
                    let q = qy as usize * w + qx as usize;
                    let diff = ((guide.data[q] - gp).abs().min(1.0) * BINS as f32) as usize;
                    let wgt = spatial[srow + (qx - x + rad) as usize] * range[diff];
                    num += wgt * sparse.values.data[q];
                    den += wgt;
                }
            }
            if den > 0.0 {
                out.values.data[p] = num / den;
            }
        }
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::canny::canny;
    use super::*;

    /// A vertical step through pixel centre `x0`, blurred by an exact Gaussian of `sigma`
    /// (sampled erf), on a mid-grey background.
    pub(crate) fn blurred_step(w: usize, h: usize, x0: f64, sigma: f64) -> Plane {
        Plane::from_fn(w, h, |x, _| {
            let t = (x as f64 - x0) / (sigma * std::f64::consts::SQRT_2);
            (0.25 + 0.5 * 0.5 * (1.0 + erf(t))) as f32
        })
    }

    /// Abramowitz–Stegun 7.1.26 is too coarse here; use the series/continued fraction pair.
    pub(crate) fn erf(x: f64) -> f64 {
        // erf via the complementary function's continued fraction for |x| > 2.5, series below.
        let ax = x.abs();
        let v = if ax < 2.5 {
            let mut sum = ax;
            let mut term = ax;
            let x2 = ax * ax;
            let mut n = 0.0;
            loop {
                n += 1.0;
                term *= -x2 / n;
                let add = term / (2.0 * n + 1.0);
                sum += add;
                if add.abs() < 1e-17 {
                    break;
                }
            }
            2.0 / std::f64::consts::PI.sqrt() * sum
        } else {
            // Lentz continued fraction for erfc.
            let mut f = ax;
            for k in (1..60).rev() {
                f = ax + (k as f64 / 2.0) / f;
            }
            1.0 - (-ax * ax).exp() / (std::f64::consts::PI.sqrt() * f)
        };
        v.copysign(x)
    }

    #[test]
    fn erf_matches_known_values() {
        assert!((erf(0.5) - 0.520_499_877_813_046_5).abs() < 1e-12);
        assert!((erf(-1.0) + 0.842_700_792_949_714_9).abs() < 1e-12);
        assert!((erf(3.0) - 0.999_977_909_503_001_4).abs() < 1e-12);
    }

    #[test]
    fn recovers_the_sigma_of_a_blurred_step_within_ten_percent() {
        let cfg = EdgeConfig::default();
        for sigma in [1.0, 1.5, 2.0] {
            let img = blurred_step(48, 24, 24.0, sigma);
            let g1 = Gradient::new(&img, cfg.gradient_sigma_small);
            let edges = canny(&g1, cfg.canny_high_threshold, cfg.canny_low_ratio, None);
            let sparse = sparse_sigma(&img, &g1, &edges, None, &cfg);
            assert!(
                sparse.count() >= 20,
                "σ {sigma}: {} edge estimates",
                sparse.count()
            );
            for y in 0..24 {
                for x in 0..48 {
                    let p = y * 48 + x;
                    if sparse.mask[p] {
                        assert_eq!(x, 24, "edge off the step");
                        let est = sparse.values.data[p] as f64;
                        assert!((est - sigma).abs() <= 0.1 * sigma, "σ {sigma}: got {est}");
                    }
                }
            }
        }
    }

    #[test]
    fn ratio_formula_inverts_the_model_and_rejects_out_of_range_ratios() {
        let (s1, s2) = (1.0f64, 1.5f64);
        for sigma in [0.3, 1.0, 2.5] {
            let r = ((sigma * sigma + s2 * s2) / (sigma * sigma + s1 * s1)).sqrt();
            let got = sigma_from_ratio(r, s1, s2, 1.01, 3.3).unwrap();
            assert!((got - sigma).abs() < 1e-9);
        }
        assert_eq!(sigma_from_ratio(1.005, s1, s2, 1.01, 3.3), None);
        assert_eq!(sigma_from_ratio(1.6, s1, s2, 1.01, 3.3), None);
        assert_eq!(sigma_from_ratio(1.02, s1, s2, 1.01, 3.3), Some(3.3));
    }

    #[test]
    fn bilateral_filter_pulls_an_outlier_towards_its_neighbours() {
        let guide = Plane::filled(20, 20, 0.5);
        let mut sparse = SparseMap::empty(20, 20);
        for x in 0..20 {
            sparse.set(10 * 20 + x, if x == 10 { 3.0 } else { 1.0 });
        }
        let f = sparse_bilateral(&sparse, &guide, 5.0, 0.33);
        assert!(f.values.get(10, 10) < 1.3, "{}", f.values.get(10, 10));
        assert_eq!(f.count(), 20);
        assert!(!f.mask[0]);
    }
}

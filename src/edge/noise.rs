//! The image noise as the edge estimators see it (DESIGN.md §4, "Noise"). A camera's noise
//! adds to every derivative an energy of its own, largest at the finest scale, so a blurred
//! edge under noise reads sharp (its fine-scale gradient and its second derivative grow) and
//! noise alone makes edges. Each estimator subtracts the energy the noise is expected to add,
//! and Canny keeps only edges that rise clearly above it.

use super::filters::gaussian_taps;
use crate::plane::Plane;

/// Canny keeps no edge whose gradient magnitude is under this many times the noise's RMS
/// gradient there: pure noise passes it at about one pixel in 10⁴ (|∇n|² is exponential).
pub const EDGE_SNR: f32 = 3.0;

/// The white-noise variance of the analysed image at every pixel.
#[derive(Clone, Debug)]
pub struct EdgeNoise {
    variance: Plane,
}

impl EdgeNoise {
    /// From a per-pixel variance plane (of the image the edges are measured on).
    pub fn new(variance: Plane) -> Self {
        EdgeNoise { variance }
    }

    /// The noise the likelihood settings `cfg` describe for `image` (measured unless `cfg`
    /// holds it already), per pixel ([`crate::likelihood::pixel_noise_variance`]).
    pub fn of(
        image: &Plane,
        cfg: &crate::likelihood::LikelihoodConfig,
        quant: Option<&crate::likelihood::nlf::Quantisation>,
    ) -> Self {
        EdgeNoise::new(crate::likelihood::pixel_noise_variance(image, cfg, quant))
    }

    /// The variance at pixel index `p`.
    #[inline]
    pub fn variance(&self, p: usize) -> f32 {
        self.variance.data[p]
    }

    /// Per pixel, the gradient magnitude below which an edge at `sigma` is noise
    /// ([`EDGE_SNR`] times the noise's RMS gradient magnitude there).
    pub fn edge_floor(&self, sigma: f64) -> Plane {
        let gain = gradient_energy_gain(sigma) as f32;
        self.variance.map(|v| EDGE_SNR * (gain * v).sqrt())
    }
}

/// E|∇_σ n|² for white noise n of unit variance: both components of the Gaussian-derivative
/// gradient at scale σ, each Σ g′² · Σ g² over its separable taps.
pub fn gradient_energy_gain(sigma: f64) -> f64 {
    2.0 * derivative_gain(sigma, 1)
}

/// The variance a derivative filter of `order` (1 or 2) along one axis at scale σ, smoothed
/// across by the Gaussian of σ, gives white noise of unit variance. The continuous filters
/// are isotropic, so the same holds, nearly, for derivatives along any direction.
pub fn derivative_gain(sigma: f64, order: u8) -> f64 {
    let energy = |t: &[f32]| t.iter().map(|&v| v as f64 * v as f64).sum::<f64>();
    energy(&gaussian_taps(sigma, order)) * energy(&gaussian_taps(sigma, 0))
}

#[cfg(test)]
mod tests {
    use super::super::canny::canny;
    use super::super::filters::Gradient;
    use super::super::zhuo_sim::tests::blurred_step;
    use super::super::{variance_ratio, zhuo_sim, EdgeConfig};
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn with_noise(img: &Plane, sd: f32, seed: u64) -> Plane {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Plane::from_fn(img.width, img.height, |x, y| {
            let z: f32 = StandardNormal.sample(&mut rng);
            img.get(x, y) + sd * z
        })
    }

    #[test]
    fn noise_alone_makes_no_edges_above_its_floor() {
        let sd = 0.02;
        let img = with_noise(&Plane::filled(128, 128, 0.5), sd, 1);
        let g = Gradient::new(&img, 1.0);
        let noise = EdgeNoise::new(Plane::filled(128, 128, sd * sd));
        let count = |e: Vec<bool>| e.iter().filter(|&&b| b).count();
        let plain = count(canny(&g, 0.1, 0.4, None));
        let floored = count(canny(&g, 0.1, 0.4, Some(&noise.edge_floor(1.0))));
        assert!(plain > 2000, "noise alone reads as {plain} edge pixels");
        assert!(
            floored < 20,
            "{floored} edge pixels above the noise's floor"
        );
    }

    /// The median of the sparse estimates, and how many there are.
    fn median(sparse: &super::super::propagation::SparseMap) -> (f64, usize) {
        let mut v: Vec<f64> = (0..sparse.mask.len())
            .filter(|&p| sparse.mask[p])
            .map(|p| sparse.values.data[p] as f64)
            .collect();
        v.sort_by(f64::total_cmp);
        (v.get(v.len() / 2).copied().unwrap_or(f64::NAN), v.len())
    }

    #[test]
    fn a_blurred_edge_under_noise_reads_its_blur_net_of_the_noise() {
        let cfg = EdgeConfig::default();
        let (sigma, sd) = (2.0, 0.04);
        let img = with_noise(&blurred_step(96, 96, 48.0, sigma), sd, 2);
        let noise = EdgeNoise::new(Plane::filled(96, 96, sd * sd));
        let g = Gradient::new(&img, 1.0);
        let edges = canny(&g, 0.1, 0.4, Some(&noise.edge_floor(1.0)));
        // Noise reads as sharpness; net of it the variance ratio reads the edge's own blur.
        let plain = median(&variance_ratio::sparse_sigma(&img, &g, &edges, None, &cfg));
        let net = median(&variance_ratio::sparse_sigma(
            &img,
            &g,
            &edges,
            Some(&noise),
            &cfg,
        ));
        assert!(net.1 >= 40, "{} estimates", net.1);
        assert!(
            plain.0 < 0.9 * sigma,
            "{} without the noise taken off",
            plain.0
        );
        assert!(
            (net.0 - sigma).abs() < 0.05 * sigma,
            "{} net of the noise",
            net.0
        );
        // Zhuo–Sim's ratio is taken where Canny found the fine gradient's maximum, where the
        // noise is at its largest too, so it gains less: but it does gain.
        let plain = median(&zhuo_sim::sparse_sigma(&img, &g, &edges, None, &cfg));
        let net = median(&zhuo_sim::sparse_sigma(
            &img,
            &g,
            &edges,
            Some(&noise),
            &cfg,
        ));
        assert!(net.0 > plain.0 + 0.02, "{} net, {} without", net.0, plain.0);
        assert!(net.0 < sigma, "{}", net.0);
    }

    #[test]
    fn the_gains_are_the_energies_white_noise_leaves_in_the_derivatives() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let sd = 0.05f32;
        let img = Plane::from_fn(256, 256, |_, _| {
            let z: f32 = StandardNormal.sample(&mut rng);
            0.5 + sd * z
        });
        for sigma in [1.0, 1.5] {
            let g = Gradient::new(&img, sigma);
            let inner = |p: &Plane| {
                let mut s = 0f64;
                let mut n = 0usize;
                for y in 16..240 {
                    for x in 16..240 {
                        s += p.get(x, y) as f64 * p.get(x, y) as f64;
                        n += 1;
                    }
                }
                s / n as f64
            };
            let measured = inner(&g.dx) + inner(&g.dy);
            let want = gradient_energy_gain(sigma) * (sd * sd) as f64;
            assert!(
                (measured / want - 1.0).abs() < 0.05,
                "σ {sigma}: {measured} vs {want}"
            );
        }
    }
}

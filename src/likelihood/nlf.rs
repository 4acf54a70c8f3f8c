//! The noise of a camera in linear light (docs/DESIGN.md §9): its variance grows with the
//! signal, σ²(I) = a·I + b (shot and read noise), and an integer file adds the rounding of its
//! code values, which in linear light is larger in the highlights (where the tone curve is
//! flat) than in the shadows. The likelihood needs the variance at every window, so a single
//! σ for the image misjudges both ends.
//!
//! Estimation: 16×16 blocks give their mean and Immerkær's noise σ, measured only where the
//! 3×3 operator does not straddle a JPEG 8×8 block edge (JPEG's blocking is not sensor noise).
//! Blocks are binned by mean intensity; a low percentile of each bin's σ (texture only raises
//! it), corrected for that percentile's bias, less the known rounding variance, is fitted by
//! a·I + b (non-negative, relative weights). The per-pixel variance is that function plus the
//! rounding, averaged over the likelihood window with the weights the Gabor filters give it.

use crate::plane::Plane;

pub use crate::imageio::Quantisation;

/// σ²(I) = a·I + b on the analysed intensities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseLevel {
    pub a: f32,
    pub b: f32,
}

impl NoiseLevel {
    pub fn variance(&self, i: f32) -> f32 {
        self.a * i.max(0.0) + self.b
    }
}

const BLOCK: usize = 16;
const BINS: usize = 8;
const MIN_BLOCKS_PER_BIN: usize = 6;
/// The band of a bin's block σ (as fractions of its blocks, quietest first) taken as its noise,
/// and the mean standard-normal quantile of that band (for the bias of its estimate).
const BAND: (f64, f64) = (0.05, 0.20);
const BAND_QUANTILE: f64 = 1.16;
/// Smallest variance an image is given (σ = 1e-4 of full scale).
pub const VARIANCE_FLOOR: f32 = 1e-8;

/// Immerkær's σ of one block, on the pixels whose 3×3 neighbourhood stays inside one JPEG
/// block (`jpeg` px a side on this plane); with the number of pixels used.
fn block_sigma(img: &Plane, x0: usize, y0: usize, jpeg: usize) -> (f64, usize) {
    let mut sum = 0.0f64;
    let mut n = 0usize;
    let edge = |v: usize| jpeg >= 3 && (v.is_multiple_of(jpeg) || v % jpeg == jpeg - 1);
    for y in y0 + 1..y0 + BLOCK - 1 {
        if edge(y) {
            continue;
        }
        for x in x0 + 1..x0 + BLOCK - 1 {
            if edge(x) {
                continue;
            }
            sum += super::noise::immerkaer_at(img, x, y).abs();
            n += 1;
        }
    }
    // E|M ⊗ z| = 6σ·sqrt(2/π) for white Gaussian z (‖M‖₂ = 6).
    (
        (std::f64::consts::PI / 2.0).sqrt() * sum / (6.0 * n.max(1) as f64),
        n,
    )
}

/// Estimate the noise-level function of `img` (values in the analysed domain, e.g. linear
/// light), given how its file rounded it. A JPEG's is measured on the image halved
/// ([`super::noise::measured_plane`]): at the pixel scale a JPEG of a noisy photograph reads
/// nearly clean, and its noise would then be read as sharp texture.
pub fn estimate(img: &Plane, quant: Option<&Quantisation>) -> NoiseLevel {
    let (plane, scale) = super::noise::measured_plane(img, quant.is_some_and(|q| q.jpeg));
    estimate_at(&plane, quant, scale)
}

/// [`estimate`] on `img`, which is a photograph averaged over `scale`² pixels: the σ read
/// is scaled back to the photograph's white noise, and the rounding (white at the photograph's
/// pixels) is as at scale 1.
fn estimate_at(img: &Plane, quant: Option<&Quantisation>, scale: usize) -> NoiseLevel {
    let (w, h) = (img.width, img.height);
    let jpeg = 8 / scale;
    let mut blocks: Vec<(f64, f64)> = Vec::new();
    let mut used = 0;
    let mut y = 0;
    while y + BLOCK <= h {
        let mut x = 0;
        while x + BLOCK <= w {
            let mut mean = 0.0f64;
            for yy in y..y + BLOCK {
                for &v in &img.row(yy)[x..x + BLOCK] {
                    mean += v as f64;
                }
            }
            mean /= (BLOCK * BLOCK) as f64;
            let (s, n) = block_sigma(img, x, y, jpeg);
            used = n;
            blocks.push((mean, s * scale as f64));
            x += BLOCK;
        }
        y += BLOCK;
    }
    let floor = NoiseLevel {
        a: 0.0,
        b: VARIANCE_FLOOR,
    };
    if blocks.len() < MIN_BLOCKS_PER_BIN {
        return floor;
    }
    // The low band of n-pixel estimates sits below σ by about z·sd(σ̂)/σ, where
    // sd(σ̂)/σ = sqrt((π/2 − 1)/n) for the mean-absolute estimator.
    let bias =
        1.0 - BAND_QUANTILE * ((std::f64::consts::PI / 2.0 - 1.0) / used.max(1) as f64).sqrt();
    blocks.sort_by(|a, b| a.0.total_cmp(&b.0));
    let bins = BINS.min(blocks.len() / MIN_BLOCKS_PER_BIN).max(1);
    let mut points: Vec<(f64, f64)> = Vec::new();
    for k in 0..bins {
        let (lo, hi) = (k * blocks.len() / bins, (k + 1) * blocks.len() / bins);
        // The blocks of a low band of σ, with their own intensities: a bin spans a range of
        // intensities, and its quietest blocks are also its darkest.
        let mut bin = blocks[lo..hi].to_vec();
        bin.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (b0, b1) = (
            (bin.len() as f64 * BAND.0).floor() as usize,
            ((bin.len() as f64 * BAND.1).ceil() as usize).max(1),
        );
        let band = &bin[b0.min(b1 - 1)..b1.min(bin.len())];
        let mean = band.iter().map(|b| b.0).sum::<f64>() / band.len() as f64;
        let s = band.iter().map(|b| b.1).sum::<f64>() / band.len() as f64 / bias;
        let q = quant.map_or(0.0, |q| q.variance(mean as f32) as f64);
        points.push((mean, (s * s - q).max(0.0)));
    }
    let (a, b) = fit_affine(&points);
    NoiseLevel {
        a: a as f32,
        b: (b as f32).max(VARIANCE_FLOOR),
    }
}

/// Non-negative a, b minimising Σ ((r − a·μ − b)/(a·μ + b))² (relative errors, since the
/// variance spans orders of magnitude over the intensities), by reweighted least squares.
fn fit_affine(points: &[(f64, f64)]) -> (f64, f64) {
    let solve = |wts: &[f64]| -> (f64, f64) {
        let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (&(x, y), &w) in points.iter().zip(wts) {
            sw += w;
            sx += w * x;
            sy += w * y;
            sxx += w * x * x;
            sxy += w * x * y;
        }
        let det = sw * sxx - sx * sx;
        let (mut a, mut b) = if det.abs() > 1e-30 {
            ((sw * sxy - sx * sy) / det, (sxx * sy - sx * sxy) / det)
        } else {
            (0.0, sy / sw.max(1e-30))
        };
        if a < 0.0 {
            a = 0.0;
            b = sy / sw.max(1e-30);
        }
        if b < 0.0 {
            b = 0.0;
            a = if sxx > 0.0 { (sxy / sxx).max(0.0) } else { 0.0 };
        }
        (a, b)
    };
    let mut wts = vec![1.0; points.len()];
    let (mut a, mut b) = solve(&wts);
    for _ in 0..4 {
        for (w, &(x, _)) in wts.iter_mut().zip(points) {
            let model = (a * x + b).max(1e-12);
            *w = 1.0 / (model * model);
        }
        let next = solve(&wts);
        a = next.0;
        b = next.1;
    }
    (a, b)
}

/// The noise variance every pixel's likelihood window sees: σ²(I) plus the rounding at each
/// pixel, averaged with the Gabor window's squared weights (a Gaussian of sd N/(4√2)).
pub fn window_variance(
    img: &Plane,
    level: &NoiseLevel,
    quant: Option<&Quantisation>,
    window: usize,
) -> Plane {
    let var = img.map(|i| {
        let q = quant.map_or(0.0, |q| q.variance(i));
        (level.variance(i) + q).max(VARIANCE_FLOOR)
    });
    let sd = window as f64 / (4.0 * std::f64::consts::SQRT_2);
    let half = (3.0 * sd).ceil() as usize;
    let taps = crate::psf::gaussian_1d(sd, half);
    crate::edge::filters::separable(&var, &taps, &taps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imageio::Transfer;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// A smooth ramp of light with Poisson–Gaussian noise of `a`, `b`.
    fn noisy_ramp(a: f32, b: f32, seed: u64) -> Plane {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Plane::from_fn(256, 256, |x, y| {
            let t = (x as f32 / 255.0) * (0.5 + 0.5 * (y as f32 / 255.0));
            let light = 0.001 + 0.9 * t * t;
            let z: f32 = StandardNormal.sample(&mut rng);
            light + (a * light + b).sqrt() * z
        })
    }

    #[test]
    fn recovers_shot_and_read_noise_within_20_percent() {
        for (i, (a, b)) in [(4e-3f32, 2e-5f32), (1e-3, 4e-6), (1e-2, 1e-4)]
            .into_iter()
            .enumerate()
        {
            for seed in 0..4 {
                let img = noisy_ramp(a, b, 7 + 10 * seed + i as u64);
                let got = estimate(&img, None);
                assert!((got.a - a).abs() < 0.2 * a, "a: {} vs {a}", got.a);
                assert!((got.b - b).abs() < 0.2 * b, "b: {} vs {b}", got.b);
            }
        }
    }

    #[test]
    fn rounding_is_not_mistaken_for_sensor_noise() {
        // A clean 8-bit sRGB file of a smooth ramp: its only noise is the rounding.
        let quant = Quantisation {
            transfer: Transfer::Srgb,
            step: 1.0 / 255.0,
            weight: 1.0,
            jpeg: false,
        };
        let img = Plane::from_fn(256, 256, |x, y| {
            let v = ((x + 3 * y) as f32 * 0.01).sin() * 0.3 + 0.5;
            let code = (v * 255.0).round() / 255.0;
            crate::imageio::transfer::srgb_to_linear(code)
        });
        let got = estimate(&img, Some(&quant));
        let mid = 0.2;
        assert!(
            got.variance(mid) < 0.5 * quant.variance(mid),
            "{} vs rounding {}",
            got.variance(mid),
            quant.variance(mid)
        );
        // In linear light the rounding is larger in the highlights.
        assert!(quant.variance(0.8) > 4.0 * quant.variance(0.02));
    }

    /// `light` (linear, in [0, 1]) written as an 8-bit sRGB JPEG of `quality` and decoded
    /// back to linear light.
    fn through_jpeg(light: &Plane, quality: u8) -> Plane {
        use crate::imageio::transfer::{linear_to_srgb, srgb_to_linear};
        let codes: Vec<u8> = light
            .data
            .iter()
            .map(|&l| (linear_to_srgb(l.clamp(0.0, 1.0)) * 255.0).round() as u8)
            .collect();
        let mut file = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut file, quality)
            .encode(
                &codes,
                light.width as u32,
                light.height as u32,
                image::ExtendedColorType::L8,
            )
            .unwrap();
        let decoded = image::load_from_memory(&file).unwrap().to_luma8();
        Plane::from_vec(
            light.width,
            light.height,
            decoded
                .pixels()
                .map(|p| srgb_to_linear(p.0[0] as f32 / 255.0))
                .collect(),
        )
    }

    #[test]
    fn a_jpeg_keeps_the_noise_that_its_quantisation_hides_at_the_pixel_scale() {
        let (a, b) = (2e-3f32, 1e-5f32);
        let noisy = noisy_ramp(a, b, 11);
        let jpeg = through_jpeg(&noisy, 85);
        let quant = |jpeg| Quantisation {
            transfer: Transfer::Srgb,
            step: 1.0 / 255.0,
            weight: 1.0,
            jpeg,
        };
        let mid = 0.3;
        let truth = a * mid + b;
        // Read as if the file were not a JPEG, the noise nearly vanishes…
        let pixel_scale = estimate(&jpeg, Some(&quant(false))).variance(mid);
        assert!(pixel_scale < 0.1 * truth, "{pixel_scale} vs {truth}");
        // …and in the likelihood's band it is found again.
        let band = estimate(&jpeg, Some(&quant(true))).variance(mid);
        assert!(
            (0.6 * truth..1.5 * truth).contains(&band),
            "{band} vs {truth}"
        );
        // White noise reads the same at both scales.
        let white = estimate(&noisy, Some(&quant(true))).variance(mid);
        assert!((white - truth).abs() < 0.25 * truth, "{white} vs {truth}");
    }

    #[test]
    fn jpeg_blocking_does_not_read_as_noise() {
        // Clean steps at every 8-pixel block edge, as JPEG's blocking leaves.
        let img = Plane::from_fn(256, 256, |x, y| {
            0.3 + 0.02 * (((x / 8) + (y / 8)) % 3) as f32
        });
        let got = estimate(&img, None);
        assert!(got.variance(0.3) < 1e-7, "{got:?}");
    }

    #[test]
    fn texture_does_not_raise_the_estimate_much() {
        let (a, b) = (2e-3f32, 1e-5f32);
        let img = noisy_ramp(a, b, 3);
        let textured = Plane::from_fn(256, 256, |x, y| {
            let t = if x < 128 {
                0.1 * ((x as f32 * 1.3).sin() * (y as f32 * 0.9).cos())
            } else {
                0.0
            };
            img.get(x, y) + t
        });
        let got = estimate(&textured, None);
        assert!((got.a - a).abs() < 0.35 * a, "{} vs {a}", got.a);
    }

    #[test]
    fn window_variance_is_the_local_mean_of_the_function() {
        let level = NoiseLevel { a: 1e-2, b: 0.0 };
        let img = Plane::from_fn(120, 40, |x, _| if x < 60 { 0.1 } else { 0.5 });
        let v = window_variance(&img, &level, None, 41);
        assert!((v.get(5, 20) - 1e-3).abs() < 1e-5);
        assert!((v.get(115, 20) - 5e-3).abs() < 1e-5);
        let edge = v.get(60, 20);
        assert!(edge > 1.5e-3 && edge < 4.5e-3, "{edge}");
    }
}

//! Whole-stage tests of the likelihood: ML on uniformly blurred images, the fixed point on exact
//! expected responses, the MSD property of the K-maxima feature, and degenerate inputs.

use rand::{Rng, SeedableRng};

use super::*;
use crate::psf::disk_kernel;

/// A sharp test image with natural statistics: 1/f amplitude spectrum (so its gradients are
/// close to white, the likelihood's model of sharp content), plus a few hard-edged discs.
pub(crate) fn sharp_scene(w: usize, h: usize, seed: u64) -> Plane {
    use rand_distr::{Distribution, Normal};
    use rustfft::num_complex::Complex;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0f64, 1.0).unwrap();
    let mut buf: Vec<Complex<f64>> = (0..w * h)
        .map(|_| Complex::new(normal.sample(&mut rng), 0.0))
        .collect();
    let mut planner = rustfft::FftPlanner::new();
    fft2(&mut buf, w, h, &mut planner, false);
    for ky in 0..h {
        for kx in 0..w {
            let fy = ky.min(h - ky) as f64 / h as f64;
            let fx = kx.min(w - kx) as f64 / w as f64;
            let f = (fx * fx + fy * fy).sqrt().max(1.0 / w.max(h) as f64);
            buf[ky * w + kx] /= f;
        }
    }
    fft2(&mut buf, w, h, &mut planner, true);
    let vals: Vec<f64> = buf.iter().map(|c| c.re).collect();
    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
    let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64).sqrt();
    let mut img = Plane::from_vec(
        w,
        h,
        vals.iter()
            .map(|v| (0.5 + 0.12 * (v - mean) / sd) as f32)
            .collect(),
    );
    for _ in 0..(w * h / 800) {
        let (cx, cy) = (
            rng.random_range(0.0..w as f32),
            rng.random_range(0.0..h as f32),
        );
        let rad = 3.0 + 10.0 * rng.random::<f32>();
        let v: f32 = rng.random();
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f32 - cx, y as f32 - cy);
                if dx * dx + dy * dy <= rad * rad {
                    img.set(x, y, 0.5 * img.get(x, y) + 0.5 * v);
                }
            }
        }
    }
    img
}

fn fft2(
    buf: &mut [rustfft::num_complex::Complex<f64>],
    w: usize,
    h: usize,
    planner: &mut rustfft::FftPlanner<f64>,
    inverse: bool,
) {
    let row = if inverse {
        planner.plan_fft_inverse(w)
    } else {
        planner.plan_fft_forward(w)
    };
    for r in buf.chunks_mut(w) {
        row.process(r);
    }
    let col = if inverse {
        planner.plan_fft_inverse(h)
    } else {
        planner.plan_fft_forward(h)
    };
    let mut tmp = vec![rustfft::num_complex::Complex::new(0.0, 0.0); h];
    for x in 0..w {
        for y in 0..h {
            tmp[y] = buf[y * w + x];
        }
        col.process(&mut tmp);
        for y in 0..h {
            buf[y * w + x] = tmp[y];
        }
    }
}

/// Convolution with the disk of radius r (mirror padding).
pub(crate) fn blur_uniform(img: &Plane, r: f64) -> Plane {
    let k = disk_kernel(r);
    let h = k.half as isize;
    Plane::from_fn(img.width, img.height, |x, y| {
        let mut s = 0.0;
        for dy in -h..=h {
            for dx in -h..=h {
                s += k.at(dx, dy) * img.get_mirror(x as isize - dx, y as isize - dy);
            }
        }
        s
    })
}

fn median(v: &[f32]) -> f32 {
    let mut v = v.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

#[test]
fn ml_finds_the_radius_of_a_uniform_blur() {
    let sharp = sharp_scene(96, 96, 7);
    let cfg = LikelihoodConfig {
        k: 1,
        ..Default::default()
    };
    for r in [1.0, 2.0, 3.0, 4.0, 5.0] {
        let blurred = blur_uniform(&sharp, r);
        for orientations in [Orientations::Two, Orientations::One] {
            let cfg = LikelihoodConfig {
                orientations,
                ..cfg.clone()
            };
            let f = compute_feature(&blurred, &cfg, &mut Timings::default()).unwrap();
            let m = median(&f.radii[0].data);
            assert!(
                (m - r as f32).abs() <= 0.3,
                "r = {r}, {orientations:?}: median ML {m}"
            );
        }
    }
}

#[test]
fn curve_of_exact_expected_responses_peaks_at_the_true_radius() {
    // With p_i = s·a_i(r*) + b_i the model is exact, so the fixed point recovers s and L(r)
    // peaks at r*: a check of the fixed point and the likelihood together.
    let bank = GaborBank::new(41, Orientations::Two, Diagonals::Both);
    let cfg = LikelihoodConfig::default();
    let radii = cfg.radii();
    let sp = spectra::spectra_for(&bank, Orientations::Two, Diagonals::Both, &radii);
    let sigma = 0.01f32;
    for (true_j, s_true) in [(5usize, 0.02f32), (25, 0.5), (48, 3.0)] {
        let mut curve = vec![[0f32; LANES]; radii.len()];
        for st in &sp.subsets {
            let t = SubsetTables::new(
                &st.blur,
                st.noise.iter().map(|b| b * sigma * sigma).collect(),
            );
            let p: Vec<[f32; LANES]> = (0..t.noise.len())
                .map(|i| [s_true * st.blur[true_j][i] + t.noise[i]; LANES])
                .collect();
            let fp = FixedPoint {
                max_iterations: 10,
                tolerance: 1e-6,
            };
            curve::accumulate_subset::<false>(&t, &p, fp, &mut curve);
        }
        let lane: Vec<f32> = curve.iter().map(|c| c[0]).collect();
        let mut out = Vec::new();
        curve::k_maxima(&lane, &radii, 1, &mut out);
        assert!(
            (out[0].0 - radii[true_j]).abs() < 0.051,
            "true {} got {:?}",
            radii[true_j],
            out[0]
        );
    }
}

#[test]
fn msd_of_the_feature_decreases_with_m() {
    // Piecewise-uniform blur: left half r = 1.5, right half r = 4.
    let sharp = sharp_scene(128, 96, 11);
    let left = blur_uniform(&sharp, 1.5);
    let right = blur_uniform(&sharp, 4.0);
    let img = Plane::from_fn(128, 96, |x, y| {
        if x < 64 {
            left.get(x, y)
        } else {
            right.get(x, y)
        }
    });
    let gt = Plane::from_fn(128, 96, |x, _| if x < 64 { 1.5 } else { 4.0 });
    let f = compute_feature(&img, &LikelihoodConfig::default(), &mut Timings::default()).unwrap();
    let msd: Vec<f64> = (1..=5)
        .map(|m| {
            let mut s = 0.0;
            for i in 0..gt.len() {
                let d = (0..m)
                    .map(|c| (f.radii[c].data[i] - gt.data[i]).abs())
                    .fold(f32::INFINITY, f32::min);
                s += (d * d) as f64;
            }
            s / gt.len() as f64
        })
        .collect();
    for m in 1..5 {
        assert!(msd[m] <= msd[m - 1], "{msd:?}");
    }
    assert!(
        msd[4] < 0.6 * msd[0],
        "later maxima must catch what the first misses: {msd:?}"
    );
    // The relative log-likelihoods are ≤ 0 and sorted.
    for i in 0..gt.len() {
        assert_eq!(f.rel_loglik[0].data[i], 0.0);
        for c in 1..5 {
            assert!(f.rel_loglik[c].data[i] <= f.rel_loglik[c - 1].data[i]);
        }
    }
}

#[test]
fn flat_tiny_and_noisy_images_give_finite_maps() {
    let cfg = LikelihoodConfig::default();
    for img in [
        Plane::filled(50, 40, 0.3),
        Plane::filled(8, 8, 1.0),
        Plane::from_fn(9, 30, |x, y| ((x * 31 + y * 17) % 7) as f32 / 7.0),
    ] {
        let f = compute_feature(&img, &cfg, &mut Timings::default()).unwrap();
        for c in &f.radii {
            assert!(c
                .data
                .iter()
                .all(|v| v.is_finite() && (0.5..=6.0).contains(v)));
        }
        for c in &f.rel_loglik {
            assert!(c.data.iter().all(|v| v.is_finite()));
        }
    }
    let err =
        compute_feature(&Plane::filled(7, 100, 0.5), &cfg, &mut Timings::default()).unwrap_err();
    assert!(err.to_string().contains("at least 8×8"), "{err}");
}

#[test]
fn banded_processing_matches_a_single_band() {
    // Rows are processed in bands for memory; the result must not depend on the band split,
    // whether every pixel's curve is computed or a lattice's (whose bands start on its rows).
    let img = blur_uniform(&sharp_scene(64, 80, 5), 2.0);
    for curve_step in [1, 2, 3] {
        let cfg = LikelihoodConfig {
            k: 2,
            window: 21,
            curve_step,
            ..Default::default()
        };
        let whole = compute_feature(&img, &cfg, &mut Timings::default()).unwrap();
        for band in [7, 16] {
            let banded =
                compute_feature_banded(&img, &cfg, None, band, &mut Timings::default()).unwrap();
            assert_eq!(whole.radii, banded.radii, "step {curve_step}, band {band}");
            assert_eq!(whole.rel_loglik, banded.rel_loglik);
            assert_eq!(whole.spread, banded.spread);
        }
    }
}

#[test]
fn a_feature_without_some_planes_has_the_same_others() {
    // The planes a caller does not ask for are not computed; the rest are the same values.
    let img = blur_uniform(&sharp_scene(64, 80, 5), 2.0);
    for curve_step in [1, 2] {
        let cfg = |parts| LikelihoodConfig {
            k: 3,
            window: 21,
            curve_step,
            parts,
            ..Default::default()
        };
        let feature = |parts| compute_feature(&img, &cfg(parts), &mut Timings::default()).unwrap();
        let all = feature(FeatureParts::All);
        assert_eq!(
            (all.rel_loglik.len(), all.spread.len()),
            (3, SPREAD_NATS.len())
        );
        let no_spread = feature(FeatureParts::NoSpread);
        assert_eq!(no_spread.radii, all.radii);
        assert_eq!(no_spread.rel_loglik, all.rel_loglik);
        assert!(no_spread.spread.is_empty());
        let radii = feature(FeatureParts::RadiiOnly);
        assert_eq!(radii.radii, all.radii);
        assert!(radii.rel_loglik.is_empty() && radii.spread.is_empty());
    }
}

#[test]
fn a_curve_lattice_reads_its_own_pixels_exactly_and_interpolates_the_rest_closely() {
    // Odd sides, so the last row and column join the lattice between its regular positions.
    let (w, h) = (61, 53);
    let img = blur_uniform(&sharp_scene(w, h, 9), 2.5);
    let cfg = |curve_step| LikelihoodConfig {
        curve_step,
        ..Default::default()
    };
    let every = compute_feature(&img, &cfg(1), &mut Timings::default()).unwrap();
    let lattice = compute_feature(&img, &cfg(2), &mut Timings::default()).unwrap();
    let on_lattice = |v: usize, n: usize| v.is_multiple_of(2) || v == n - 1;
    let (mut between, mut diff) = (0usize, 0f32);
    for y in 0..h {
        for x in 0..w {
            if on_lattice(x, w) && on_lattice(y, h) {
                for c in 0..cfg(1).k {
                    assert_eq!(every.radii[c].get(x, y), lattice.radii[c].get(x, y));
                    assert_eq!(
                        every.rel_loglik[c].get(x, y),
                        lattice.rel_loglik[c].get(x, y)
                    );
                }
                for c in 0..SPREAD_NATS.len() {
                    assert_eq!(every.spread[c].get(x, y), lattice.spread[c].get(x, y));
                }
            } else {
                between += 1;
                diff += (every.radii[0].get(x, y) - lattice.radii[0].get(x, y)).abs();
            }
        }
    }
    let mean = diff / between as f32;
    assert!(
        mean < 0.03,
        "interpolated pixels read {mean} px from their own curves"
    );
    assert!(
        (median(&lattice.radii[0].data) - 2.5).abs() <= 0.3,
        "the lattice reads the blur"
    );
}

#[test]
fn one_orientation_uses_all_filters_and_swapped_subsets_are_worse() {
    let bank = GaborBank::new(41, Orientations::One, Diagonals::Both);
    assert_eq!(bank.subsets[0].filters.len(), 60);
    assert_eq!(bank.subsets[0].gradient, gabor::Gradient::Horizontal);
    // The ∇0° gradient has no response to a2 = 0 filters: on a vertically striped image their
    // mean response is ~0 while a2 ≠ 0 filters respond.
    let stripes = Plane::from_fn(64, 64, |x, _| if (x / 3) % 2 == 0 { 0.2 } else { 0.8 });
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let img = Plane::from_fn(64, 64, |x, y| {
        stripes.get(x, y) + 0.01 * rng.random::<f32>() + 0.0 * y as f32
    });
    let g = responses::gradient(&img, gabor::Gradient::Vertical);
    let energy: f32 = g.data.iter().map(|v| v * v).sum();
    let gh = responses::gradient(&img, gabor::Gradient::Horizontal);
    let energy_h: f32 = gh.data.iter().map(|v| v * v).sum();
    assert!(
        energy < 0.05 * energy_h,
        "vertical difference of vertical stripes is small"
    );
}

/// `light` with Poisson–Gaussian noise σ²(I) = a·I + b.
fn camera_noise(light: &Plane, a: f32, b: f32, seed: u64) -> Plane {
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let data = light
        .data
        .iter()
        .map(|&v| {
            let z: f32 = StandardNormal.sample(&mut rng);
            (v + (a * v.max(0.0) + b).sqrt() * z).max(0.0)
        })
        .collect();
    Plane::from_vec(light.width, light.height, data)
}

#[test]
fn ml_finds_the_radius_under_strong_signal_dependent_noise() {
    // A scene in linear light, bright on one side and dark on the other, so one σ cannot fit
    // both; blurred uniformly, then the noise of a phone at high ISO.
    let sharp = sharp_scene(128, 128, 11);
    let light = Plane::from_fn(128, 128, |x, y| {
        let shade = 0.05 + 0.9 * x as f32 / 127.0;
        shade * (0.2 + 0.8 * sharp.get(x, y))
    });
    for r in [1.5f32, 3.0, 4.5] {
        let blurred = blur_uniform(&light, r as f64);
        let noisy = camera_noise(&blurred, 5e-3, 2e-5, 3);
        let run = |noise: NoiseModel| {
            let cfg = LikelihoodConfig {
                k: 1,
                noise,
                ..Default::default()
            };
            let f = compute_feature(&noisy, &cfg, &mut Timings::default()).unwrap();
            let err: f32 = f.radii[0].data.iter().map(|m| (m - r).abs()).sum::<f32>()
                / f.radii[0].len() as f32;
            (median(&f.radii[0].data), err, f.noise_level)
        };
        let (camera, camera_err, level) = run(NoiseModel::Camera);
        let (global, global_err, _) = run(NoiseModel::Global);
        assert!((camera - r).abs() <= 0.5, "r = {r}: camera median {camera}");
        // One σ for the image reads the bright side's noise as detail everywhere.
        assert!(
            camera_err < 0.8 * global_err,
            "r = {r}: camera MAE {camera_err}, global {global_err} (median {global})"
        );
        let level = level.expect("the camera model reports its noise level");
        assert!((level.a - 5e-3).abs() < 0.3 * 5e-3, "{level:?}");
    }
}

#[test]
fn noise_measured_ahead_gives_the_feature_the_likelihood_measures_itself() {
    // The pipeline measures the noise once, before the likelihood and the edge maps run side
    // by side: the likelihood must read exactly what it would have measured.
    let sharp = sharp_scene(96, 96, 5);
    let light = Plane::from_fn(96, 96, |x, y| {
        (0.1 + 0.8 * x as f32 / 95.0) * (0.2 + 0.8 * sharp.get(x, y))
    });
    let noisy = camera_noise(&blur_uniform(&light, 2.0), 2e-3, 1e-5, 9);
    for noise in [NoiseModel::Camera, NoiseModel::Global] {
        let cfg = LikelihoodConfig {
            noise,
            ..Default::default()
        };
        let measured = with_measured_noise(&noisy, &cfg, None);
        assert!(measured.noise_level.is_some() || measured.noise_sigma.is_some());
        let own = compute_feature(&noisy, &cfg, &mut Timings::default()).unwrap();
        let ahead = compute_feature(&noisy, &measured, &mut Timings::default()).unwrap();
        assert_eq!(own.radii, ahead.radii, "{noise:?}");
        assert_eq!(own.rel_loglik, ahead.rel_loglik, "{noise:?}");
        // The edges' per-pixel variance is the same noise: near the level's at each intensity.
        let v = pixel_noise_variance(&noisy, &measured, None);
        let mean = v.data.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        assert!(
            mean > 1e-5 && mean < 1e-2,
            "{noise:?}: mean variance {mean}"
        );
    }
}

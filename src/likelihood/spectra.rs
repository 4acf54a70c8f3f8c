//! Blur spectra a_i(r) = Σ_n |(h_r ⊗ f_i)[n]|² and unit-noise spectra Σ_n |(∇ ⊗ f_i)[n]|²,
//! tabulated once per (configuration) by Parseval on a zero-padded DFT grid large enough for
//! the full linear convolution, and cached for the life of the process.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::gabor::{GaborBank, Gradient};
use super::{Diagonals, Orientations};
use crate::psf::{disk_half_width, disk_kernel};

/// Spectra for one subset: `blur[j][i]` for radius j and filter i, `noise[i]` for σ_z = 1.
#[derive(Clone, Debug)]
pub struct SubsetSpectra {
    pub blur: Vec<Vec<f32>>,
    pub noise: Vec<f32>,
}

#[derive(Clone, Debug)]
pub struct Spectra {
    pub radii: Vec<f32>,
    pub subsets: Vec<SubsetSpectra>,
}

type Key = (usize, Orientations, Diagonals, Vec<u32>);

/// The cached table for a bank and a radius grid.
pub fn spectra_for(
    bank: &GaborBank,
    orientations: Orientations,
    diagonals: Diagonals,
    radii: &[f32],
) -> Arc<Spectra> {
    static CACHE: OnceLock<Mutex<HashMap<Key, Arc<Spectra>>>> = OnceLock::new();
    let key = (
        bank.window,
        orientations,
        diagonals,
        radii.iter().map(|r| r.to_bits()).collect(),
    );
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(s) = cache.lock().unwrap().get(&key) {
        return s.clone();
    }
    let s = Arc::new(tabulate(bank, radii));
    cache.lock().unwrap().insert(key, s.clone());
    s
}

/// Squared magnitude of the length-`p` DFT of the 1-D taps of frequency index `a`.
fn taps_power(bank: &GaborBank, a: i32, p: usize, planner: &mut FftPlanner<f64>) -> Vec<f64> {
    let (re, im) = bank.taps(a);
    let mut buf = vec![Complex::new(0.0, 0.0); p];
    for k in 0..re.len() {
        buf[k] = Complex::new(re[k] as f64, im[k] as f64);
    }
    planner.plan_fft_forward(p).process(&mut buf);
    buf.iter().map(|c| c.norm_sqr()).collect()
}

fn tabulate(bank: &GaborBank, radii: &[f32]) -> Spectra {
    let hmax = radii
        .iter()
        .map(|&r| disk_half_width(r as f64))
        .max()
        .unwrap_or(0);
    // Linear convolution of the window (N) with the disk (2·hmax+1) fits in p without wrap.
    let p = (bank.window + 2 * hmax + 2).next_multiple_of(8);
    let mut planner = FftPlanner::<f64>::new();
    let mut power: HashMap<i32, Vec<f64>> = HashMap::new();
    for f in &bank.filters {
        for a in [f.a1, f.a2] {
            power
                .entry(a)
                .or_insert_with(|| taps_power(bank, a, p, &mut planner));
        }
    }
    // |DFT|² of the difference [1, −1] along one axis: 2 − 2 cos(2πk/p).
    let diff: Vec<f64> = (0..p)
        .map(|k| 2.0 - 2.0 * (2.0 * std::f64::consts::PI * k as f64 / p as f64).cos())
        .collect();
    let pf = p as f64;

    // Per radius, |H_r|² on the p×p grid summed against the column taps' power: the inner sum
    // Σ_k2 |H_r|²[k1, k2]·|G_a2|²[k2] depends on a2 only, not on the filter's a1. Radii are
    // independent (one planner per task; plans are deterministic).
    let mut a2s: Vec<i32> = bank.filters.iter().map(|f| f.a2).collect();
    a2s.sort();
    a2s.dedup();
    let inner_sums: Vec<HashMap<i32, Vec<f64>>> = {
        use rayon::prelude::*;
        radii
            .par_iter()
            .map_init(FftPlanner::<f64>::new, |planner, &r| {
                let hp = disk_power_2d(r as f64, p, planner);
                a2s.iter()
                    .map(|&a2| {
                        let g2 = &power[&a2];
                        let inner = (0..p)
                            .map(|k1| {
                                let row = &hp[k1 * p..(k1 + 1) * p];
                                row.iter().zip(g2).map(|(h, g)| h * g).sum::<f64>()
                            })
                            .collect();
                        (a2, inner)
                    })
                    .collect()
            })
            .collect()
    };

    let subsets = bank
        .subsets
        .iter()
        .map(|subset| {
            let noise = subset
                .filters
                .iter()
                .map(|f| {
                    let (g1, g2) = (&power[&f.a1], &power[&f.a2]);
                    let (s1, s2) = match subset.gradient {
                        Gradient::Horizontal => (
                            g1.iter().sum::<f64>() / pf,
                            g2.iter().zip(&diff).map(|(g, d)| g * d).sum::<f64>() / pf,
                        ),
                        Gradient::Vertical => (
                            g1.iter().zip(&diff).map(|(g, d)| g * d).sum::<f64>() / pf,
                            g2.iter().sum::<f64>() / pf,
                        ),
                    };
                    (s1 * s2) as f32
                })
                .collect();
            let blur = inner_sums
                .iter()
                .map(|inner| {
                    subset
                        .filters
                        .iter()
                        .map(|f| {
                            let (g1, row_sums) = (&power[&f.a1], &inner[&f.a2]);
                            let mut total = 0.0;
                            for k1 in 0..p {
                                total += g1[k1] * row_sums[k1];
                            }
                            (total / (pf * pf)) as f32
                        })
                        .collect()
                })
                .collect();
            SubsetSpectra { blur, noise }
        })
        .collect();
    Spectra {
        radii: radii.to_vec(),
        subsets,
    }
}

/// |DFT|² of the disk kernel of radius r, zero-padded to p×p (row-major, k1 = row frequency).
fn disk_power_2d(r: f64, p: usize, planner: &mut FftPlanner<f64>) -> Vec<f64> {
    let k = disk_kernel(r);
    let s = k.size();
    let mut buf = vec![Complex::new(0.0, 0.0); p * p];
    for y in 0..s {
        for x in 0..s {
            buf[y * p + x] = Complex::new(k.weights[y * s + x] as f64, 0.0);
        }
    }
    let fft = planner.plan_fft_forward(p);
    for row in buf.chunks_mut(p) {
        fft.process(row);
    }
    let mut col = vec![Complex::new(0.0, 0.0); p];
    for x in 0..p {
        for y in 0..p {
            col[y] = buf[y * p + x];
        }
        fft.process(&mut col);
        for y in 0..p {
            buf[y * p + x] = col[y];
        }
    }
    buf.iter().map(|c| c.norm_sqr()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct spatial evaluation of Σ_n |(h ⊗ f)[n]|² for one filter.
    fn direct_blur(bank: &GaborBank, a1: i32, a2: i32, r: f64) -> f64 {
        let (r1, i1) = bank.taps(a1);
        let (r2, i2) = bank.taps(a2);
        let n = bank.window;
        let k = disk_kernel(r);
        let s = k.size();
        let m = n + s - 1;
        let mut total = 0.0;
        for oy in 0..m {
            for ox in 0..m {
                let (mut re, mut im) = (0.0f64, 0.0f64);
                for ky in 0..s {
                    for kx in 0..s {
                        let (fy, fx) = (oy as isize - ky as isize, ox as isize - kx as isize);
                        if fy < 0 || fx < 0 || fy >= n as isize || fx >= n as isize {
                            continue;
                        }
                        let (fy, fx) = (fy as usize, fx as usize);
                        let fr = r1[fy] as f64 * r2[fx] as f64 - i1[fy] as f64 * i2[fx] as f64;
                        let fi = r1[fy] as f64 * i2[fx] as f64 + i1[fy] as f64 * r2[fx] as f64;
                        let w = k.weights[ky * s + kx] as f64;
                        re += w * fr;
                        im += w * fi;
                    }
                }
                total += re * re + im * im;
            }
        }
        total
    }

    #[test]
    fn parseval_table_matches_direct_convolution() {
        let bank = GaborBank::new(21, Orientations::Two, Diagonals::Both);
        let radii = [0.5f32, 1.7, 3.0];
        let sp = tabulate(&bank, &radii);
        for (si, subset) in bank.subsets.iter().enumerate() {
            for (fi, f) in subset.filters.iter().enumerate().take(3) {
                for (j, &r) in radii.iter().enumerate() {
                    let want = direct_blur(&bank, f.a1, f.a2, r as f64);
                    let got = sp.subsets[si].blur[j][fi] as f64;
                    assert!(
                        (got - want).abs() < 1e-4 * want.max(1e-6),
                        "{f:?} r={r}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn blur_spectrum_decreases_with_radius_at_high_frequency() {
        let bank = GaborBank::new(41, Orientations::One, Diagonals::Both);
        let radii: Vec<f32> = (0..12).map(|i| 0.5 + 0.5 * i as f32).collect();
        let sp = tabulate(&bank, &radii);
        let fi = bank.subsets[0]
            .filters
            .iter()
            .position(|f| f.a1 == 0 && f.a2 == 10)
            .unwrap();
        let col: Vec<f32> = sp.subsets[0].blur.iter().map(|row| row[fi]).collect();
        assert!(col[0] > col[2] && col[2] > col[4], "{col:?}");
        // r = 0.5 is a delta: a_i equals the filter energy Σ|f|².
        let (re, im) = bank.taps(0);
        let (re2, im2) = bank.taps(10);
        let e1: f64 = re
            .iter()
            .zip(&im)
            .map(|(a, b)| (a * a + b * b) as f64)
            .sum();
        let e2: f64 = re2
            .iter()
            .zip(&im2)
            .map(|(a, b)| (a * a + b * b) as f64)
            .sum();
        assert!((col[0] as f64 - e1 * e2).abs() < 1e-3 * e1 * e2);
    }
}

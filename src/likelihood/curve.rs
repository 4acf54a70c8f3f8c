//! Per-pixel likelihood curve L(r) (SPEC §2) and its K highest local maxima (SPEC §3).
//!
//! Pixels are processed in chunks of `LANES` so every loop over a chunk vectorises; per radius
//! the latent gradient variance s is found by the fixed point of SPEC §2, warm-started from
//! the previous radius.

use super::responses::fmadd;

pub const LANES: usize = 16;
const S_FLOOR: f32 = 1e-12;
const LN_2PI: f32 = 1.837_877;

/// Spectra of one orientation subset for one image: `blur[j][i]`, `noise[i]` (σ_z² included).
pub struct SubsetTables<'a> {
    pub blur: &'a [Vec<f32>],
    pub noise: Vec<f32>,
}

/// Fixed-point settings.
#[derive(Clone, Copy, Debug)]
pub struct FixedPoint {
    pub max_iterations: usize,
    pub tolerance: f32,
}

/// ln x for positive normal x, vectorisable (no libm call): exponent from the bits, and
/// ln m = 2·atanh((m−1)/(m+1)) by its odd series on m ∈ [0.75, 1.5) (error < 1e-8).
#[inline(always)]
pub fn fast_ln(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > 1.5;
    m = if big { m * 0.5 } else { m };
    e += big as i32;
    let z = (m - 1.0) / (m + 1.0);
    let z2 = z * z;
    let series = 1.0 + z2 * (1.0 / 3.0 + z2 * (1.0 / 5.0 + z2 * (1.0 / 7.0 + z2 * (1.0 / 9.0))));
    e as f32 * std::f32::consts::LN_2 + 2.0 * z * series
}

/// Add L_∇(r) of one subset, for every radius, to `curve[j][lane]`.
/// `p[i]` holds the responses of filter i for the chunk's lanes.
#[inline(always)]
pub fn accumulate_subset<const FMA: bool>(
    tables: &SubsetTables,
    p: &[[f32; LANES]],
    fp: FixedPoint,
    curve: &mut [[f32; LANES]],
) {
    let n = p.len();
    let b = &tables.noise;
    // p − b, constant over radii.
    let mut pmb = vec![[0f32; LANES]; n];
    for i in 0..n {
        for l in 0..LANES {
            pmb[i][l] = p[i][l] - b[i];
        }
    }
    // s₀ = Σ(p − b)₊ / Σ a(r₀).
    let mut s = [0f32; LANES];
    let a0_sum: f32 = tables.blur[0].iter().sum();
    for row in &pmb {
        for l in 0..LANES {
            s[l] += row[l].max(0.0);
        }
    }
    for v in s.iter_mut() {
        *v = (*v / a0_sum).max(S_FLOOR);
    }
    let const_term = n as f32 * LN_2PI;
    for (j, a) in tables.blur.iter().enumerate() {
        let mut prev_step = [0f32; LANES];
        for _ in 0..fp.max_iterations {
            let mut num = [0f32; LANES];
            let mut den = [0f32; LANES];
            for i in 0..n {
                let (ai, bi) = (a[i], b[i]);
                for l in 0..LANES {
                    let v = fmadd::<FMA>(s[l], ai, bi);
                    let q = ai / (v * v);
                    num[l] = fmadd::<FMA>(q, pmb[i][l], num[l]);
                    den[l] = fmadd::<FMA>(q, ai, den[l]);
                }
            }
            let mut worst = 0f32;
            for l in 0..LANES {
                let target = (num[l] / den[l]).max(S_FLOOR);
                let ratio = target / s[l];
                // Safeguard: when the step reverses direction the plain iteration is
                // oscillating; take the geometric mean instead (damped in log s).
                let step = ratio - 1.0;
                let reversing = step * prev_step[l] < 0.0;
                let new = if reversing {
                    (s[l] * target).sqrt()
                } else {
                    target
                };
                prev_step[l] = step;
                worst = worst.max(((new - s[l]) / s[l]).abs());
                s[l] = new;
            }
            if worst < fp.tolerance {
                break;
            }
        }
        // L = Σ −½ ln(2π v) − p/(2v): one log per product of four variances.
        let mut inv_sum = [0f32; LANES];
        let mut log_sum = [0f32; LANES];
        let mut i = 0;
        while i < n {
            let end = (i + 4).min(n);
            let mut prod = [1f32; LANES];
            for k in i..end {
                let (ak, bk) = (a[k], b[k]);
                for l in 0..LANES {
                    let v = fmadd::<FMA>(s[l], ak, bk);
                    prod[l] *= v;
                    inv_sum[l] = fmadd::<FMA>(p[k][l], 1.0 / v, inv_sum[l]);
                }
            }
            for l in 0..LANES {
                log_sum[l] += fast_ln(prod[l]);
            }
            i = end;
        }
        for l in 0..LANES {
            curve[j][l] += -0.5 * (const_term + log_sum[l] + inv_sum[l]);
        }
    }
}

/// The K highest local maxima of a curve sampled at `radii` (uniform step), each refined by
/// 3-point parabolic interpolation and clamped to the grid's range, sorted by likelihood
/// descending; `(radius, log-likelihood)` pairs. With fewer than K maxima the lowest one is
/// repeated. A flat curve yields its first sample.
pub fn k_maxima(curve: &[f32], radii: &[f32], k: usize, out: &mut Vec<(f32, f32)>) {
    out.clear();
    let n = curve.len();
    let step = if n > 1 { radii[1] - radii[0] } else { 0.0 };
    let (lo, hi) = (radii[0], radii[n - 1]);
    for i in 0..n {
        let c = curve[i];
        let left_ok = i == 0 || c > curve[i - 1];
        let right_ok = i == n - 1 || c >= curve[i + 1];
        // An end point is a maximum when it exceeds its neighbour.
        let is_max = match (i == 0, i == n - 1) {
            (true, true) => true,
            (true, false) => c > curve[1],
            (false, true) => c > curve[n - 2],
            _ => left_ok && right_ok,
        };
        if !is_max {
            continue;
        }
        if i == 0 || i == n - 1 {
            out.push((radii[i], c));
            continue;
        }
        let (l, r) = (curve[i - 1], curve[i + 1]);
        let denom = l - 2.0 * c + r;
        let (delta, value) = if denom < 0.0 {
            let d = (0.5 * (l - r) / denom).clamp(-0.5, 0.5);
            (d, c - 0.25 * (l - r) * d)
        } else {
            (0.0, c)
        };
        out.push(((radii[i] + delta * step).clamp(lo, hi), value));
    }
    if out.is_empty() {
        // Flat or NaN-free plateau curve: take the first highest sample.
        let mut best = 0;
        for i in 1..n {
            if curve[i] > curve[best] {
                best = i;
            }
        }
        out.push((radii[best], curve[best]));
    }
    out.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.total_cmp(&b.0)));
    out.truncate(k);
    let last = *out.last().unwrap();
    while out.len() < k {
        out.push(last);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_ln_is_accurate() {
        for i in 0..2000 {
            let x = 1e-20f32 * 1.05f32.powi(i);
            if !x.is_normal() {
                continue;
            }
            let want = (x as f64).ln();
            let got = fast_ln(x) as f64;
            assert!(
                (got - want).abs() < 2e-6 * want.abs().max(1.0),
                "{x}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn maxima_are_refined_sorted_and_padded() {
        let radii: Vec<f32> = (0..11).map(|i| 0.5 + 0.5 * i as f32).collect();
        // Two peaks: a high one between samples 2 and 3, a lower one at 8.
        let curve: Vec<f32> = radii
            .iter()
            .map(|&r| (-(r - 1.7f32).powi(2)).exp() + 0.5 * (-(r - 4.5f32).powi(2) * 4.0).exp())
            .collect();
        let mut out = Vec::new();
        k_maxima(&curve, &radii, 4, &mut out);
        assert_eq!(out.len(), 4);
        assert!((out[0].0 - 1.7).abs() < 0.1, "{out:?}");
        assert!((out[1].0 - 4.5).abs() < 0.1, "{out:?}");
        assert!(out[0].1 > out[1].1);
        assert_eq!(out[2], out[1]);
        assert_eq!(out[3], out[1]);
    }

    #[test]
    fn end_points_count_when_they_exceed_their_neighbour() {
        let radii: Vec<f32> = (0..5).map(|i| 0.5 + i as f32).collect();
        let mut out = Vec::new();
        k_maxima(&[5.0, 4.0, 3.0, 2.0, 6.0], &radii, 2, &mut out);
        assert_eq!(out, vec![(4.5, 6.0), (0.5, 5.0)]);
        k_maxima(&[1.0; 5], &radii, 1, &mut out);
        assert_eq!(out, vec![(0.5, 1.0)]);
    }
}

/// AVX2 + FMA version of [`accumulate_subset`]: the same arithmetic, with the reciprocals of the
/// inner loops taken by `rcp` + one Newton step (≈ 1e-7 relative) instead of divisions, which
/// are the bottleneck of the portable version.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn accumulate_subset_avx2(
    tables: &SubsetTables,
    p: &[[f32; LANES]],
    fp: FixedPoint,
    curve: &mut [[f32; LANES]],
) {
    use std::arch::x86_64::*;
    const HALF: usize = LANES / 2;
    let n = p.len();
    let b = &tables.noise;
    let ld = |row: &[f32; LANES], h: usize| _mm256_loadu_ps(row.as_ptr().add(h * HALF));
    let rcp = |x: __m256| {
        let r = _mm256_rcp_ps(x);
        _mm256_mul_ps(r, _mm256_fnmadd_ps(x, r, _mm256_set1_ps(2.0)))
    };
    let mut pmb = vec![[0f32; LANES]; n];
    for i in 0..n {
        for l in 0..LANES {
            pmb[i][l] = p[i][l] - b[i];
        }
    }
    let a0_sum: f32 = tables.blur[0].iter().sum();
    let mut s = [_mm256_setzero_ps(); 2];
    for (h, sh) in s.iter_mut().enumerate() {
        let mut acc = _mm256_setzero_ps();
        for row in &pmb {
            acc = _mm256_add_ps(acc, _mm256_max_ps(ld(row, h), _mm256_setzero_ps()));
        }
        *sh = _mm256_max_ps(
            _mm256_div_ps(acc, _mm256_set1_ps(a0_sum)),
            _mm256_set1_ps(S_FLOOR),
        );
    }
    let floor = _mm256_set1_ps(S_FLOOR);
    let one = _mm256_set1_ps(1.0);
    let zero = _mm256_setzero_ps();
    let const_term = n as f32 * LN_2PI;
    for (j, a) in tables.blur.iter().enumerate() {
        let mut prev_step = [zero; 2];
        for _ in 0..fp.max_iterations {
            let mut num = [zero; 2];
            let mut den = [zero; 2];
            for i in 0..n {
                let ai = _mm256_set1_ps(a[i]);
                let bi = _mm256_set1_ps(b[i]);
                for h in 0..2 {
                    let v = _mm256_fmadd_ps(s[h], ai, bi);
                    let q = _mm256_mul_ps(ai, rcp(_mm256_mul_ps(v, v)));
                    num[h] = _mm256_fmadd_ps(q, ld(&pmb[i], h), num[h]);
                    den[h] = _mm256_fmadd_ps(q, ai, den[h]);
                }
            }
            let mut worst = zero;
            for h in 0..2 {
                let target = _mm256_max_ps(_mm256_div_ps(num[h], den[h]), floor);
                let ratio = _mm256_div_ps(target, s[h]);
                let step = _mm256_sub_ps(ratio, one);
                let reversing = _mm256_cmp_ps(_mm256_mul_ps(step, prev_step[h]), zero, _CMP_LT_OQ);
                let damped = _mm256_sqrt_ps(_mm256_mul_ps(s[h], target));
                let new = _mm256_blendv_ps(target, damped, reversing);
                prev_step[h] = step;
                let change = _mm256_div_ps(_mm256_sub_ps(new, s[h]), s[h]);
                let abs = _mm256_andnot_ps(_mm256_set1_ps(-0.0), change);
                worst = _mm256_max_ps(worst, abs);
                s[h] = new;
            }
            let mut w = [0f32; HALF];
            _mm256_storeu_ps(w.as_mut_ptr(), worst);
            if w.iter().all(|&c| c < fp.tolerance) {
                break;
            }
        }
        for h in 0..2 {
            let mut inv_sum = zero;
            let mut log_sum = zero;
            let mut i = 0;
            while i < n {
                let end = (i + 4).min(n);
                let mut prod = one;
                for k in i..end {
                    let v = _mm256_fmadd_ps(s[h], _mm256_set1_ps(a[k]), _mm256_set1_ps(b[k]));
                    prod = _mm256_mul_ps(prod, v);
                    inv_sum = _mm256_fmadd_ps(ld(&p[k], h), rcp(v), inv_sum);
                }
                log_sum = _mm256_add_ps(log_sum, ln_avx2(prod));
                i = end;
            }
            let total = _mm256_mul_ps(
                _mm256_set1_ps(-0.5),
                _mm256_add_ps(_mm256_add_ps(_mm256_set1_ps(const_term), log_sum), inv_sum),
            );
            let dst = curve[j].as_mut_ptr().add(h * HALF);
            _mm256_storeu_ps(dst, _mm256_add_ps(_mm256_loadu_ps(dst), total));
        }
    }
}

/// Vector [`fast_ln`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn ln_avx2(x: std::arch::x86_64::__m256) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let bits = _mm256_castps_si256(x);
    let e = _mm256_sub_epi32(
        _mm256_and_si256(_mm256_srli_epi32(bits, 23), _mm256_set1_epi32(0xff)),
        _mm256_set1_epi32(127),
    );
    let mut e = _mm256_cvtepi32_ps(e);
    let mut m = _mm256_castsi256_ps(_mm256_or_si256(
        _mm256_and_si256(bits, _mm256_set1_epi32(0x007f_ffff)),
        _mm256_set1_epi32(0x3f80_0000),
    ));
    let big = _mm256_cmp_ps(m, _mm256_set1_ps(1.5), _CMP_GT_OQ);
    m = _mm256_blendv_ps(m, _mm256_mul_ps(m, _mm256_set1_ps(0.5)), big);
    e = _mm256_add_ps(e, _mm256_and_ps(big, _mm256_set1_ps(1.0)));
    let one = _mm256_set1_ps(1.0);
    let z = _mm256_div_ps(_mm256_sub_ps(m, one), _mm256_add_ps(m, one));
    let z2 = _mm256_mul_ps(z, z);
    let mut series = _mm256_set1_ps(1.0 / 9.0);
    series = _mm256_fmadd_ps(series, z2, _mm256_set1_ps(1.0 / 7.0));
    series = _mm256_fmadd_ps(series, z2, _mm256_set1_ps(1.0 / 5.0));
    series = _mm256_fmadd_ps(series, z2, _mm256_set1_ps(1.0 / 3.0));
    series = _mm256_fmadd_ps(series, z2, one);
    let lnm = _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(2.0), z), series);
    _mm256_fmadd_ps(e, _mm256_set1_ps(std::f32::consts::LN_2), lnm)
}

#[cfg(all(test, target_arch = "x86_64"))]
mod avx2_tests {
    use super::*;

    #[test]
    fn avx2_kernel_matches_the_portable_one() {
        if !crate::simd::avx2_fma() {
            return;
        }
        let n = 20;
        let radii = 7;
        let blur: Vec<Vec<f32>> = (0..radii)
            .map(|j| {
                (0..n)
                    .map(|i| 50.0 / (1.0 + (j * i) as f32 * 0.3))
                    .collect()
            })
            .collect();
        let tables = SubsetTables {
            blur: &blur,
            noise: (0..n).map(|i| 1e-4 * (1 + i) as f32).collect(),
        };
        let p: Vec<[f32; LANES]> = (0..n)
            .map(|i| {
                std::array::from_fn(|l| {
                    0.01 + ((i * 7 + l * 13) % 17) as f32 * 0.3 / (1 + i) as f32
                })
            })
            .collect();
        let fp = FixedPoint {
            max_iterations: 10,
            tolerance: 1e-6,
        };
        let mut a = vec![[0f32; LANES]; radii];
        let mut b = vec![[0f32; LANES]; radii];
        accumulate_subset::<false>(&tables, &p, fp, &mut a);
        unsafe { accumulate_subset_avx2(&tables, &p, fp, &mut b) };
        for j in 0..radii {
            for l in 0..LANES {
                assert!(
                    (a[j][l] - b[j][l]).abs() < 1e-3 * a[j][l].abs().max(1.0),
                    "{j},{l}: {} vs {}",
                    a[j][l],
                    b[j][l]
                );
            }
        }
    }
}

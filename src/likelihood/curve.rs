//! Per-pixel likelihood curve L(r) (DESIGN.md §2) and its K highest local maxima (DESIGN.md §3).
//!
//! Pixels are processed in chunks of `LANES` so every loop over a chunk vectorises; per radius
//! the latent gradient variance s is found by the fixed point of DESIGN.md §2, warm-started from
//! the previous radius.

use super::responses::fmadd;

pub const LANES: usize = 16;
const S_FLOOR: f32 = 1e-12;
const LN_2PI: f32 = 1.837_877;

/// Spectra of one orientation subset for one image: `blur[j][i]`, `noise[i]` (σ_z² included),
/// and the same in units of the noise, which the one-update kernel works in.
pub struct SubsetTables<'a> {
    pub blur: &'a [Vec<f32>],
    pub noise: Vec<f32>,
    /// a_i(r_j) / b_i: with it every variance is v'_i = s·a'_i + 1 ≥ 1, so a product of a few
    /// of them neither underflows nor (below [`PRODUCT_CAP`]) overflows.
    pub scaled_blur: Vec<Vec<f32>>,
    /// 1 / b_i.
    pub inv_noise: Vec<f32>,
    /// n ln 2π + Σ ln b_i: the part of Σ ln(2π v_i) that the scaling takes out.
    pub log_const: f32,
}

impl<'a> SubsetTables<'a> {
    pub fn new(blur: &'a [Vec<f32>], noise: Vec<f32>) -> SubsetTables<'a> {
        // A zero noise spectrum (σ_z = 0 is floored before this, so only a degenerate filter)
        // must not divide by zero.
        let noise: Vec<f32> = noise
            .into_iter()
            .map(|b| b.max(f32::MIN_POSITIVE))
            .collect();
        let inv_noise: Vec<f32> = noise.iter().map(|b| 1.0 / b).collect();
        let scaled_blur = blur
            .iter()
            .map(|a| a.iter().zip(&inv_noise).map(|(a, ib)| a * ib).collect())
            .collect();
        let log_const = noise
            .iter()
            .map(|&b| LN_2PI as f64 + (b as f64).ln())
            .sum::<f64>() as f32;
        SubsetTables {
            blur,
            noise,
            scaled_blur,
            inv_noise,
            log_const,
        }
    }
}

/// Fixed-point settings.
#[derive(Clone, Copy, Debug)]
pub struct FixedPoint {
    pub max_iterations: usize,
    pub tolerance: f32,
}

impl FixedPoint {
    /// One update of s per radius takes [`accumulate_subset_one_update`], more the iterated
    /// kernel with its tolerance and safeguard.
    pub fn one_update(&self) -> bool {
        self.max_iterations <= 1
    }
}

/// Largest scaled variance a product of four takes as is (2^31): 4 × 31 bits stay below the
/// f32 exponent range. Only the log term sees the cap, only where s·a_i > 2·10⁹·b_i.
pub const PRODUCT_CAP: f32 = 2_147_483_648.0;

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
    if fp.one_update() {
        accumulate_subset_one_update::<FMA>(tables, p, curve)
    } else {
        accumulate_subset_iterated::<FMA>(tables, p, fp, curve)
    }
}

/// Split a positive normal float into its mantissa in [1, 2) and its biased exponent.
#[inline(always)]
fn split_exponent(x: f32) -> (f32, i32) {
    let bits = x.to_bits();
    (
        f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000),
        (bits >> 23) as i32,
    )
}

/// The one-update kernel: per radius one fixed-point update of s from the previous radius's,
/// then the likelihood at the updated s — the arithmetic of [`accumulate_subset_iterated`]
/// with one iteration, rearranged. In units of the noise (p′ = p/b, a′ = a/b, v′ = s·a′ + 1),
/// per filter, with w = 1/v′ and t = a′w: s⁺ = Σ t w (p′ − 1) / Σ t², and
/// L = −½ Σ (ln 2πb + ln v′ + p′w) at s⁺. The logs are taken of products of the scaled
/// variances (all ≥ 1) with their exponents carried as integers: one log per subset and
/// radius instead of one per four filters.
#[inline(always)]
pub fn accumulate_subset_one_update<const FMA: bool>(
    tables: &SubsetTables,
    p: &[[f32; LANES]],
    curve: &mut [[f32; LANES]],
) {
    let n = p.len();
    let mut ps = vec![[0f32; LANES]; n];
    let mut pm1 = vec![[0f32; LANES]; n];
    for i in 0..n {
        for l in 0..LANES {
            ps[i][l] = p[i][l] * tables.inv_noise[i];
            pm1[i][l] = ps[i][l] - 1.0;
        }
    }
    let mut s = initial_s(tables, p);
    for (j, a) in tables.scaled_blur.iter().enumerate() {
        let (mut num, mut den) = ([0f32; LANES], [0f32; LANES]);
        for i in 0..n {
            for l in 0..LANES {
                let w = 1.0 / fmadd::<FMA>(s[l], a[i], 1.0);
                let t = a[i] * w;
                num[l] = fmadd::<FMA>(t * w, pm1[i][l], num[l]);
                den[l] = fmadd::<FMA>(t, t, den[l]);
            }
        }
        for l in 0..LANES {
            s[l] = (num[l] / den[l]).max(S_FLOOR);
        }
        let mut inv_sum = [0f32; LANES];
        let mut prod = [1f32; LANES];
        let mut exps = [0i32; LANES];
        for i in 0..n {
            for l in 0..LANES {
                let v = fmadd::<FMA>(s[l], a[i], 1.0);
                inv_sum[l] = fmadd::<FMA>(ps[i][l], 1.0 / v, inv_sum[l]);
                prod[l] *= v.min(PRODUCT_CAP);
            }
            if i % 4 == 3 {
                for l in 0..LANES {
                    let (m, e) = split_exponent(prod[l]);
                    prod[l] = m;
                    exps[l] += e - 127;
                }
            }
        }
        for l in 0..LANES {
            let (m, e) = split_exponent(prod[l]);
            let log_sum = fast_ln(m) + (exps[l] + e - 127) as f32 * std::f32::consts::LN_2;
            curve[j][l] += -0.5 * (tables.log_const + log_sum + inv_sum[l]);
        }
    }
}

/// s₀ = Σ(p − b)₊ / Σ a(r₀), clamped.
#[inline(always)]
fn initial_s(tables: &SubsetTables, p: &[[f32; LANES]]) -> [f32; LANES] {
    let a0_sum: f32 = tables.blur[0].iter().sum();
    let mut s = [0f32; LANES];
    for (row, &b) in p.iter().zip(&tables.noise) {
        for l in 0..LANES {
            s[l] += (row[l] - b).max(0.0);
        }
    }
    for v in s.iter_mut() {
        *v = (*v / a0_sum).max(S_FLOOR);
    }
    s
}

/// The iterated kernel: up to `fp.max_iterations` fixed-point updates per radius, then the
/// likelihood at the final s, exactly (two passes over the filters per radius at least).
#[inline(always)]
pub fn accumulate_subset_iterated<const FMA: bool>(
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
    let mut consider = |i: usize| {
        let candidate = refined_maximum(curve, radii, i);
        // Keep the K best so far, in the final order: what sorting all maxima and keeping
        // the first K gives, without the sort.
        let better =
            |a: &(f32, f32), b: &(f32, f32)| b.1.total_cmp(&a.1).then(a.0.total_cmp(&b.0)).is_lt();
        if out.len() < k || better(&candidate, out.last().unwrap()) {
            let at = out.partition_point(|e| !better(&candidate, e));
            out.insert(at, candidate);
            out.truncate(k);
        }
    };
    // An end point is a maximum when it exceeds its neighbour.
    if n == 1 || curve[0] > curve[1] {
        consider(0);
    }
    // Interior maxima found 64 samples at a time as a bit mask, without a branch per sample:
    // a curve has few maxima, and a branch on each sample mispredicts on wiggly ones.
    let mut start = 1;
    while start + 1 < n {
        let end = (start + 64).min(n - 1);
        let mut bits = 0u64;
        for i in start..end {
            let is_max = (curve[i] > curve[i - 1]) & (curve[i] >= curve[i + 1]);
            bits |= (is_max as u64) << (i - start);
        }
        while bits != 0 {
            consider(start + bits.trailing_zeros() as usize);
            bits &= bits - 1;
        }
        start = end;
    }
    if n > 1 && curve[n - 1] > curve[n - 2] {
        consider(n - 1);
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
    let last = *out.last().unwrap();
    while out.len() < k {
        out.push(last);
    }
}

/// The maximum at sample `i` as (radius, log-likelihood): an end point as it is, an interior
/// one refined by the parabola through it and its neighbours (offset within half a step),
/// clamped to the grid's range.
fn refined_maximum(curve: &[f32], radii: &[f32], i: usize) -> (f32, f32) {
    let n = curve.len();
    let c = curve[i];
    if i == 0 || i == n - 1 {
        return (radii[i], c);
    }
    let step = radii[1] - radii[0];
    let (l, r) = (curve[i - 1], curve[i + 1]);
    let denom = l - 2.0 * c + r;
    let (delta, value) = if denom < 0.0 {
        let d = (0.5 * (l - r) / denom).clamp(-0.5, 0.5);
        (d, c - 0.25 * (l - r) * d)
    } else {
        (0.0, c)
    };
    (
        (radii[i] + delta * step).clamp(radii[0], radii[n - 1]),
        value,
    )
}

/// The span, in px, of the radii whose curve value reaches `floor`, the radius `peak` included:
/// wide where the likelihood cannot tell radii apart (flat texture, large blur, two
/// explanations far apart), narrow where it singles one out.
pub fn spread(curve: &[f32], radii: &[f32], peak: f32, floor: f32) -> f32 {
    spreads(curve, radii, peak, [floor])[0]
}

/// [`spread`] at several floors, in one scan from each end: a higher floor is first reached
/// no nearer the end than a lower one, so taking the floors in ascending order compares each
/// sample once.
pub fn spreads<const N: usize>(
    curve: &[f32],
    radii: &[f32],
    peak: f32,
    floors: [f32; N],
) -> [f32; N] {
    let n = curve.len().min(radii.len());
    let (mut lo, mut hi) = ([peak; N], [peak; N]);
    // A NaN floor is reached by no sample: its span stays 0.
    let mut order: [usize; N] = std::array::from_fn(|f| f);
    order.sort_unstable_by(|&a, &b| floors[a].total_cmp(&floors[b]));
    let ascending = || order.iter().copied().filter(|&f| !floors[f].is_nan());
    // False for a NaN sample, as for any sample below the floor.
    let reaches = |c: f32, floor: f32| c >= floor;
    let mut i = 0;
    for f in ascending() {
        while i < n && !reaches(curve[i], floors[f]) {
            i += 1;
        }
        if i == n {
            break;
        }
        lo[f] = radii[i].min(peak);
    }
    let mut j = n;
    for f in ascending() {
        while j > 0 && !reaches(curve[j - 1], floors[f]) {
            j -= 1;
        }
        if j == 0 {
            break;
        }
        hi[f] = radii[j - 1].max(peak);
    }
    std::array::from_fn(|f| hi[f] - lo[f])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain forms the fast [`k_maxima`] and [`spreads`] must equal: a branch per sample,
    /// every floor checked at every sample.
    fn k_maxima_plain(curve: &[f32], radii: &[f32], k: usize) -> Vec<(f32, f32)> {
        let n = curve.len();
        let mut all = Vec::new();
        for i in 0..n {
            let c = curve[i];
            let is_max = match (i == 0, i == n - 1) {
                (true, true) => true,
                (true, false) => c > curve[1],
                (false, true) => c > curve[n - 2],
                _ => c > curve[i - 1] && c >= curve[i + 1],
            };
            if is_max {
                all.push(refined_maximum(curve, radii, i));
            }
        }
        all.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.total_cmp(&b.0)));
        all.truncate(k);
        if all.is_empty() {
            let best = (1..n).fold(0, |b, i| if curve[i] > curve[b] { i } else { b });
            all.push((radii[best], curve[best]));
        }
        while all.len() < k {
            all.push(*all.last().unwrap());
        }
        all
    }

    fn spreads_plain<const N: usize>(
        curve: &[f32],
        radii: &[f32],
        peak: f32,
        floors: [f32; N],
    ) -> [f32; N] {
        std::array::from_fn(|f| {
            let reach: Vec<f32> = curve
                .iter()
                .zip(radii)
                .filter(|(&c, _)| c >= floors[f])
                .map(|(_, &r)| r)
                .collect();
            match (reach.first(), reach.last()) {
                (Some(&a), Some(&b)) => b.max(peak) - a.min(peak),
                _ => 0.0,
            }
        })
    }

    #[test]
    fn the_masked_scans_equal_the_plain_ones_on_wiggly_flat_and_nan_curves() {
        let mut state = 12345u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let mut out = Vec::new();
        for n in [1usize, 2, 3, 5, 56, 64, 65, 66, 130, 200] {
            let radii: Vec<f32> = (0..n).map(|i| 0.5 + 0.1 * i as f32).collect();
            for trial in 0..60 {
                // Coarse levels give ties and plateaus; a few NaNs where the curve breaks.
                let curve: Vec<f32> = (0..n)
                    .map(|_| match next() % 40 {
                        0 if trial % 3 == 0 => f32::NAN,
                        v => (v % 7) as f32 * 0.5 - (next() % 3) as f32,
                    })
                    .collect();
                for k in [1, 3, 5] {
                    k_maxima(&curve, &radii, k, &mut out);
                    let want = k_maxima_plain(&curve, &radii, k);
                    let same = out.len() == want.len()
                        && out.iter().zip(&want).all(|(a, b)| {
                            a.0.to_bits() == b.0.to_bits() && a.1.to_bits() == b.1.to_bits()
                        });
                    assert!(same, "n {n}, k {k}: {out:?} against {want:?}");
                }
                let peak = out[0].0;
                let best = out[0].1;
                for floors in [
                    [best - 2.0, best - 8.0, best - 32.0],
                    [best - 0.5, best, best + 1.0],
                    [f32::NAN, best - 1.0, -f32::NAN],
                ] {
                    let got = spreads(&curve, &radii, peak, floors);
                    let want = spreads_plain(&curve, &radii, peak, floors);
                    assert_eq!(got.map(f32::to_bits), want.map(f32::to_bits), "n {n}");
                }
            }
        }
    }

    #[test]
    fn spread_spans_every_radius_above_the_floor() {
        let radii = [0.5, 1.0, 1.5, 2.0, 2.5];
        let curve = [0.0, -5.0, -1.0, -9.0, -0.5];
        assert_eq!(spread(&curve, &radii, 0.5, -1.0), 2.0);
        assert_eq!(spread(&curve, &radii, 0.5, -0.1), 0.0);
        assert_eq!(
            spreads(&curve, &radii, 0.5, [-0.1, -1.0, -9.0]),
            [0.0, 2.0, 2.0]
        );
    }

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
    fn keeping_the_best_k_equals_sorting_all_maxima() {
        // Wiggly curves with many maxima and ties: the running top-K against a full sort.
        let radii: Vec<f32> = (0..56).map(|i| 0.5 + 0.1 * i as f32).collect();
        let mut out = Vec::new();
        for seed in 0..200u32 {
            let curve: Vec<f32> = (0..56u32)
                .map(|i| ((i * 7919 + seed * 104_729) % 23) as f32 * 0.5)
                .collect();
            for k in [1, 2, 5, 9] {
                k_maxima(&curve, &radii, k, &mut out);
                let mut all = Vec::new();
                k_maxima(&curve, &radii, 64, &mut all);
                let mut want: Vec<(f32, f32)> = all.clone();
                want.dedup();
                want.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.total_cmp(&b.0)));
                want.truncate(k);
                while want.len() < k {
                    want.push(*want.last().unwrap());
                }
                assert_eq!(out, want, "seed {seed}, k {k}");
            }
        }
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

/// AVX2 + FMA version of [`accumulate_subset`].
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
    if fp.one_update() {
        accumulate_subset_one_update_avx2(tables, p, curve)
    } else {
        accumulate_subset_iterated_avx2(tables, p, fp, curve)
    }
}

/// AVX2 + FMA version of [`accumulate_subset_one_update`]: the same arithmetic, with the
/// reciprocals taken by `rcp` + one Newton step (≈ 1e-7 relative) instead of divisions.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn accumulate_subset_one_update_avx2(
    tables: &SubsetTables,
    p: &[[f32; LANES]],
    curve: &mut [[f32; LANES]],
) {
    use std::arch::x86_64::*;
    const HALF: usize = LANES / 2;
    let n = p.len();
    let rcp = |x: __m256| {
        let r = _mm256_rcp_ps(x);
        _mm256_mul_ps(r, _mm256_fnmadd_ps(x, r, _mm256_set1_ps(2.0)))
    };
    let one = _mm256_set1_ps(1.0);
    let floor = _mm256_set1_ps(S_FLOOR);
    let cap = _mm256_set1_ps(PRODUCT_CAP);
    let mant_mask = _mm256_set1_epi32(0x007f_ffff);
    let one_bits = _mm256_set1_epi32(0x3f80_0000);
    let bias = _mm256_set1_epi32(127);
    // Mantissa in [1, 2) and unbiased exponent of a positive normal float.
    let split = |x: __m256| {
        let bits = _mm256_castps_si256(x);
        let m = _mm256_castsi256_ps(_mm256_or_si256(_mm256_and_si256(bits, mant_mask), one_bits));
        (m, _mm256_sub_epi32(_mm256_srli_epi32(bits, 23), bias))
    };
    // Per filter and half chunk: [p′, p′ − 1], contiguous for the inner loops.
    let mut rows: smallvec::SmallVec<[[[__m256; 2]; 2]; 64]> = smallvec::SmallVec::with_capacity(n);
    for (row, &ib) in p.iter().zip(&tables.inv_noise) {
        let half = |h: usize| {
            let ps = _mm256_mul_ps(
                _mm256_loadu_ps(row.as_ptr().add(h * HALF)),
                _mm256_set1_ps(ib),
            );
            [ps, _mm256_sub_ps(ps, one)]
        };
        rows.push([half(0), half(1)]);
    }
    let s0 = initial_s(tables, p);
    let mut s = [
        _mm256_loadu_ps(s0.as_ptr()),
        _mm256_loadu_ps(s0.as_ptr().add(HALF)),
    ];
    let log_const = _mm256_set1_ps(tables.log_const);
    for (j, a) in tables.scaled_blur.iter().enumerate() {
        assert!(a.len() >= n && rows.len() == n);
        // Both halves of the chunk in one loop: two independent chains per sum, and the
        // loop's own work shared by 16 lanes. (Indices are in range by the assert.)
        let (mut num, mut den) = ([_mm256_setzero_ps(); 2], [_mm256_setzero_ps(); 2]);
        for i in 0..n {
            let ai = _mm256_set1_ps(*a.get_unchecked(i));
            let row = rows.get_unchecked(i);
            for h in 0..2 {
                let w = rcp(_mm256_fmadd_ps(s[h], ai, one));
                let t = _mm256_mul_ps(ai, w);
                num[h] = _mm256_fmadd_ps(_mm256_mul_ps(t, w), row[h][1], num[h]);
                den[h] = _mm256_fmadd_ps(t, t, den[h]);
            }
        }
        for h in 0..2 {
            s[h] = _mm256_max_ps(_mm256_div_ps(num[h], den[h]), floor);
        }
        // The likelihood at the updated s.
        let mut inv_sum = [_mm256_setzero_ps(); 2];
        let mut exps = [_mm256_setzero_si256(); 2];
        let mut prod = [one; 2];
        let mut i = 0;
        while i < n {
            let end = (i + 4).min(n);
            for k in i..end {
                let ak = _mm256_set1_ps(*a.get_unchecked(k));
                let row = rows.get_unchecked(k);
                for h in 0..2 {
                    let v = _mm256_fmadd_ps(s[h], ak, one);
                    inv_sum[h] = _mm256_fmadd_ps(row[h][0], rcp(v), inv_sum[h]);
                    prod[h] = _mm256_mul_ps(prod[h], _mm256_min_ps(v, cap));
                }
            }
            // Carry the products' exponents as integers: four variances at a time.
            for h in 0..2 {
                let (m, e) = split(prod[h]);
                exps[h] = _mm256_add_epi32(exps[h], e);
                prod[h] = m;
            }
            i = end;
        }
        for h in 0..2 {
            let log_sum = _mm256_fmadd_ps(
                _mm256_cvtepi32_ps(exps[h]),
                _mm256_set1_ps(std::f32::consts::LN_2),
                ln_avx2(prod[h]),
            );
            let total = _mm256_mul_ps(
                _mm256_set1_ps(-0.5),
                _mm256_add_ps(_mm256_add_ps(log_const, log_sum), inv_sum[h]),
            );
            let dst = curve[j].as_mut_ptr().add(h * HALF);
            _mm256_storeu_ps(dst, _mm256_add_ps(_mm256_loadu_ps(dst), total));
        }
    }
}

/// AVX2 + FMA version of [`accumulate_subset_iterated`]: the same arithmetic, with the
/// reciprocals of the inner loops taken by `rcp` + one Newton step (≈ 1e-7 relative) instead
/// of divisions, which are the bottleneck of the portable version.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn accumulate_subset_iterated_avx2(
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
        let tables = SubsetTables::new(&blur, (0..n).map(|i| 1e-4 * (1 + i) as f32).collect());
        let p: Vec<[f32; LANES]> = (0..n)
            .map(|i| {
                std::array::from_fn(|l| {
                    0.01 + ((i * 7 + l * 13) % 17) as f32 * 0.3 / (1 + i) as f32
                })
            })
            .collect();
        // Both kernels: the one-update kernel and the iterated one.
        for max_iterations in [1, 10] {
            let fp = FixedPoint {
                max_iterations,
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
                        "{max_iterations}: {j},{l}: {} vs {}",
                        a[j][l],
                        b[j][l]
                    );
                }
            }
        }
    }

    #[test]
    fn the_one_update_kernel_follows_the_iterated_one() {
        // Realistic spectra, responses drawn from the model at several radii: the rearranged
        // kernel computes what the iterated one does with one update, up to rounding.
        use crate::likelihood::{gabor::GaborBank, spectra, Diagonals, Orientations};
        let bank = GaborBank::new(41, Orientations::Two, Diagonals::Both);
        let radii: Vec<f32> = (0..56).map(|i| 0.5 + 0.1 * i as f32).collect();
        let sp = spectra::spectra_for(&bank, Orientations::Two, Diagonals::Both, &radii);
        for sigma in [1e-3f32, 4e-3, 3e-2] {
            for st in &sp.subsets {
                let t = SubsetTables::new(
                    &st.blur,
                    st.noise.iter().map(|b| b * sigma * sigma).collect(),
                );
                let n = t.noise.len();
                // Lane l: true radius index 3 + 3l, gradient variance 0.001…0.1, with ±40 %
                // noise on every response.
                let p: Vec<[f32; LANES]> = (0..n)
                    .map(|i| {
                        std::array::from_fn(|l| {
                            let s = 0.001 * 10f32.powf(2.0 * l as f32 / LANES as f32);
                            let jitter = 1.0 + 0.4 * (((i * 31 + l * 17) % 13) as f32 / 6.0 - 1.0);
                            (s * st.blur[3 + 3 * l][i] + t.noise[i]) * jitter
                        })
                    })
                    .collect();
                let fp = FixedPoint {
                    max_iterations: 1,
                    tolerance: 1e-4,
                };
                let (mut fast, mut plain) = (
                    vec![[0f32; LANES]; radii.len()],
                    vec![[0f32; LANES]; radii.len()],
                );
                accumulate_subset_one_update::<false>(&t, &p, &mut fast);
                accumulate_subset_iterated::<false>(&t, &p, fp, &mut plain);
                for j in 0..radii.len() {
                    for l in 0..LANES {
                        let (a, b) = (fast[j][l], plain[j][l]);
                        assert!(
                            (a - b).abs() <= 2e-5 * a.abs().max(b.abs()).max(10.0),
                            "σ {sigma}, radius {j}, lane {l}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }
}

//! Filter responses p_i[n] = |(f_i ⊗ y^∇)[n]|² for a band of rows, by separable filtering:
//! every Gabor filter is g_{a1}[row] · g_{a2}[col], so one horizontal pass per distinct a2
//! (shared by all filters with that a2) and one vertical pass per filter give the exact
//! 2-D convolution with mirror padding. (DESIGN.md §2 suggests FFT; the separable passes compute
//! the same sums with ~10× less arithmetic at N = 41 and stream in bands, so no image-sized
//! spectrum is held; `tests::separable_equals_direct_2d` pins the equivalence.)

use crate::plane::{mirror_index, Plane};

use super::gabor::{GaborBank, Gradient, Subset};

/// The gradient of a luminance image with mirror padding: ∇0° = y[c] − y[c−1], ∇90° = y[r] − y[r−1].
pub fn gradient(img: &Plane, g: Gradient) -> Plane {
    let (w, h) = (img.width, img.height);
    let mut out = Plane::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let prev = match g {
                Gradient::Horizontal => img.get(mirror_index(x as isize - 1, w), y),
                Gradient::Vertical => img.get(x, mirror_index(y as isize - 1, h)),
            };
            out.data[y * w + x] = img.get(x, y) - prev;
        }
    }
    out
}

/// Taps and pass layout for one orientation subset.
#[derive(Clone, Debug)]
pub struct SubsetPlan {
    pub gradient: Gradient,
    /// Distinct column frequencies a2, with their 1-D taps (re, im).
    pub col_taps: Vec<(Vec<f32>, Vec<f32>)>,
    /// Per filter: index into `col_taps`, and its row taps (re, im).
    pub filters: Vec<(usize, Vec<f32>, Vec<f32>)>,
    /// The vertical passes: a filter, and the filter with the conjugate row taps and the same
    /// column taps when the subset has it (a1 and −a1): one pass computes both
    /// ([`vertical_power_pair`]).
    pub passes: Vec<(usize, Option<usize>)>,
}

impl SubsetPlan {
    pub fn new(bank: &GaborBank, subset: &Subset) -> SubsetPlan {
        let mut a2s: Vec<i32> = subset.filters.iter().map(|f| f.a2).collect();
        a2s.sort();
        a2s.dedup();
        let col_taps = a2s.iter().map(|&a| bank.taps(a)).collect();
        let filters: Vec<(usize, Vec<f32>, Vec<f32>)> = subset
            .filters
            .iter()
            .map(|f| {
                let (re, im) = bank.taps(f.a1);
                (a2s.binary_search(&f.a2).unwrap(), re, im)
            })
            .collect();
        let mut taken = vec![false; filters.len()];
        let mut passes = Vec::new();
        for f in 0..filters.len() {
            if taken[f] {
                continue;
            }
            taken[f] = true;
            let (col, tr, ti) = &filters[f];
            let partner = (f + 1..filters.len()).find(|&g| {
                let (cg, rg, ig) = &filters[g];
                !taken[g] && cg == col && rg == tr && ig.iter().zip(ti).all(|(a, b)| *a == -*b)
            });
            if let Some(g) = partner {
                taken[g] = true;
            }
            passes.push((f, partner));
        }
        SubsetPlan {
            gradient: subset.gradient,
            col_taps,
            filters,
            passes,
        }
    }
}

/// Horizontal-pass output for one band: per distinct a2, complex rows covering image rows
/// `[y0 − half, y1 + half)` (mirrored at the image borders).
pub struct BandPass {
    pub width: usize,
    pub rows: usize,
    pub re: Vec<Vec<f32>>,
    pub im: Vec<Vec<f32>>,
}

/// [`horizontal_column`] (every column when `columns` is `None`) or
/// [`horizontal_column_at`] (those columns only), compiled for AVX2 + FMA when `fma`
/// (detected by the caller). A trampoline of its own rather than [`crate::simd::dispatch`]:
/// through the shared one's closure the pass at the lattice's columns took 49 ms instead of
/// 36 ms (one thread, 360², docs/RESULTS.md §4.2), the maps byte for byte the same.
pub fn horizontal_column_dispatch(
    grad: &Plane,
    taps: &(Vec<f32>, Vec<f32>),
    half: usize,
    y0: usize,
    y1: usize,
    columns: Option<(&[usize], usize)>,
    fma: bool,
) -> (Vec<f32>, Vec<f32>) {
    #[inline(always)]
    fn run(
        grad: &Plane,
        taps: &(Vec<f32>, Vec<f32>),
        half: usize,
        y0: usize,
        y1: usize,
        columns: Option<(&[usize], usize)>,
    ) -> (Vec<f32>, Vec<f32>) {
        match columns {
            None => horizontal_column(grad, taps, half, y0, y1),
            Some((columns, step)) => horizontal_column_at(grad, taps, half, y0, y1, columns, step),
        }
    }
    #[cfg(target_arch = "x86_64")]
    if fma {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn fast(
            grad: &Plane,
            taps: &(Vec<f32>, Vec<f32>),
            half: usize,
            y0: usize,
            y1: usize,
            columns: Option<(&[usize], usize)>,
        ) -> (Vec<f32>, Vec<f32>) {
            run(grad, taps, half, y0, y1, columns)
        }
        // SAFETY: the caller detected AVX2 and FMA.
        return unsafe { fast(grad, taps, half, y0, y1, columns) };
    }
    let _ = fma;
    run(grad, taps, half, y0, y1, columns)
}

/// Columns per register block of the filter passes.
const BLOCK: usize = 16;

/// One tap of a block of columns' complex sums: s += g · src, column by column.
#[inline(always)]
fn add_tap(sre: &mut [f32; BLOCK], sim: &mut [f32; BLOCK], gr: f32, gi: f32, src: &[f32; BLOCK]) {
    for k in 0..BLOCK {
        sre[k] += gr * src[k];
        sim[k] += gi * src[k];
    }
}

/// Horizontal pass of `grad` for output rows `[y0, y1)` with the column taps of `plan`, one
/// distinct a2 after another (each is [`horizontal_column`]; they are independent, and the
/// likelihood runs them in parallel).
pub fn horizontal_pass(
    grad: &Plane,
    plan: &SubsetPlan,
    half: usize,
    y0: usize,
    y1: usize,
) -> BandPass {
    let (re, im) = plan
        .col_taps
        .iter()
        .map(|taps| horizontal_column(grad, taps, half, y0, y1))
        .unzip();
    BandPass {
        width: grad.width,
        rows: y1 - y0 + 2 * half,
        re,
        im,
    }
}

/// The complex horizontal pass of `grad` with one column frequency's taps (re, im), for output
/// rows `[y0, y1)` and `half` rows either side (mirrored at the image borders).
#[inline(always)]
pub fn horizontal_column(
    grad: &Plane,
    taps: &(Vec<f32>, Vec<f32>),
    half: usize,
    y0: usize,
    y1: usize,
) -> (Vec<f32>, Vec<f32>) {
    let w = grad.width;
    let rows = y1 - y0 + 2 * half;
    let n_taps = 2 * half + 1;
    let (tr, ti) = taps;
    let mut re = vec![0f32; rows * w];
    let mut im = vec![0f32; rows * w];
    let mut padded = vec![0f32; w + 2 * half];
    for r in 0..rows {
        let src_row = mirror_index(y0 as isize - half as isize + r as isize, grad.height);
        let src = grad.row(src_row);
        for (c, v) in padded.iter_mut().enumerate() {
            *v = src[mirror_index(c as isize - half as isize, w)];
        }
        let out_re = &mut re[r * w..(r + 1) * w];
        let out_im = &mut im[r * w..(r + 1) * w];
        // out[c] = Σ_t g[t]·padded[c + 2h − t], tap by tap in order. Blocks of columns
        // keep their sums in registers across all taps (a tap costs one load per column,
        // not three loads and two stores); the rest of the row takes the plain loop.
        let mut c0 = 0;
        while c0 + BLOCK <= w {
            let (mut sre, mut sim) = ([0f32; BLOCK], [0f32; BLOCK]);
            for t in 0..n_taps {
                let (gr, gi) = (tr[t], ti[t]);
                let src = padded[2 * half - t + c0..][..BLOCK]
                    .try_into()
                    .expect("a block");
                add_tap(&mut sre, &mut sim, gr, gi, src);
            }
            out_re[c0..c0 + BLOCK].copy_from_slice(&sre);
            out_im[c0..c0 + BLOCK].copy_from_slice(&sim);
            c0 += BLOCK;
        }
        let (out_re, out_im) = (&mut out_re[c0..], &mut out_im[c0..]);
        for t in 0..n_taps {
            let (gr, gi) = (tr[t], ti[t]);
            let src = &padded[2 * half - t + c0..2 * half - t + w];
            for ((o_re, o_im), &s) in out_re.iter_mut().zip(out_im.iter_mut()).zip(src) {
                *o_re += gr * s;
                *o_im += gi * s;
            }
        }
    }
    (re, im)
}

/// [`horizontal_column`] at `columns` only (rows `columns.len()` wide): the curve lattice's
/// columns, `0, step, 2·step, …` and then any others. Each output is the same sum, tap by tap
/// in the same order, as the full pass forms at its column, so the values are bit for bit
/// those of the full pass. The regular columns read the mirrored row split into its `step`
/// phases, so a block of them loads consecutive values per tap.
#[inline(always)]
pub fn horizontal_column_at(
    grad: &Plane,
    taps: &(Vec<f32>, Vec<f32>),
    half: usize,
    y0: usize,
    y1: usize,
    columns: &[usize],
    step: usize,
) -> (Vec<f32>, Vec<f32>) {
    let (w, step) = (grad.width, step.max(1));
    let m = columns.len();
    let rows = y1 - y0 + 2 * half;
    let n_taps = 2 * half + 1;
    let (tr, ti) = taps;
    // Columns 0, step, 2·step, …: the phase of tap t is (2h − t) mod step.
    let regular = columns
        .iter()
        .enumerate()
        .take_while(|&(j, &c)| c == j * step)
        .count();
    let mut re = vec![0f32; rows * m];
    let mut im = vec![0f32; rows * m];
    let padded_len = w + 2 * half;
    let phase_len = padded_len.div_ceil(step);
    let mut padded = vec![0f32; padded_len];
    let mut phases = vec![0f32; step * phase_len];
    for r in 0..rows {
        let src_row = mirror_index(y0 as isize - half as isize + r as isize, grad.height);
        let src = grad.row(src_row);
        for (c, v) in padded.iter_mut().enumerate() {
            *v = src[mirror_index(c as isize - half as isize, w)];
        }
        for (i, &v) in padded.iter().enumerate() {
            phases[(i % step) * phase_len + i / step] = v;
        }
        let out_re = &mut re[r * m..(r + 1) * m];
        let out_im = &mut im[r * m..(r + 1) * m];
        let mut j0 = 0;
        while j0 + BLOCK <= regular {
            let (mut sre, mut sim) = ([0f32; BLOCK], [0f32; BLOCK]);
            for t in 0..n_taps {
                let (gr, gi) = (tr[t], ti[t]);
                let lag = 2 * half - t;
                let start = (lag % step) * phase_len + j0 + lag / step;
                let src = phases[start..][..BLOCK].try_into().expect("a block");
                add_tap(&mut sre, &mut sim, gr, gi, src);
            }
            out_re[j0..j0 + BLOCK].copy_from_slice(&sre);
            out_im[j0..j0 + BLOCK].copy_from_slice(&sim);
            j0 += BLOCK;
        }
        for (j, &c) in columns.iter().enumerate().skip(j0) {
            let (mut sre, mut sim) = (0f32, 0f32);
            for t in 0..n_taps {
                let v = padded[c + 2 * half - t];
                sre += tr[t] * v;
                sim += ti[t] * v;
            }
            out_re[j] = sre;
            out_im[j] = sim;
        }
    }
    (re, im)
}

/// Vertical pass of one filter at band-local output row `r` (image row y0 + r): writes
/// |response|² into `out` (length = width).
#[inline(always)]
pub fn vertical_power<const FMA: bool>(
    pass: &BandPass,
    col: usize,
    tr: &[f32],
    ti: &[f32],
    r: usize,
    acc_re: &mut [f32],
    acc_im: &mut [f32],
    out: &mut [f32],
) {
    let w = pass.width;
    let taps = tr.len();
    acc_re.fill(0.0);
    acc_im.fill(0.0);
    let (pre, pim) = (&pass.re[col], &pass.im[col]);
    // Band-local source row for tap t: r + 2h − t, with 2h = taps − 1. Blocks of columns
    // with their sums in registers, as in `horizontal_pass`; the rest takes the plain loop.
    let mut x0 = 0;
    while x0 + BLOCK <= w {
        let (mut sum_re, mut sum_im) = ([0f32; BLOCK], [0f32; BLOCK]);
        for t in 0..taps {
            let row = r + taps - 1 - t;
            let sre: &[f32; BLOCK] = pre[row * w + x0..][..BLOCK].try_into().expect("a block");
            let sim: &[f32; BLOCK] = pim[row * w + x0..][..BLOCK].try_into().expect("a block");
            let (gr, gi) = (tr[t], ti[t]);
            for k in 0..BLOCK {
                sum_re[k] = fmadd::<FMA>(gr, sre[k], fmadd::<FMA>(-gi, sim[k], sum_re[k]));
                sum_im[k] = fmadd::<FMA>(gr, sim[k], fmadd::<FMA>(gi, sre[k], sum_im[k]));
            }
        }
        acc_re[x0..x0 + BLOCK].copy_from_slice(&sum_re);
        acc_im[x0..x0 + BLOCK].copy_from_slice(&sum_im);
        x0 += BLOCK;
    }
    for t in 0..taps {
        let row = r + taps - 1 - t;
        let sre = &pre[row * w..(row + 1) * w];
        let sim = &pim[row * w..(row + 1) * w];
        let (gr, gi) = (tr[t], ti[t]);
        for x in x0..w {
            acc_re[x] = fmadd::<FMA>(gr, sre[x], fmadd::<FMA>(-gi, sim[x], acc_re[x]));
            acc_im[x] = fmadd::<FMA>(gr, sim[x], fmadd::<FMA>(gi, sre[x], acc_im[x]));
        }
    }
    for x in 0..w {
        out[x] = fmadd::<FMA>(acc_re[x], acc_re[x], acc_im[x] * acc_im[x]);
    }
}

/// [`vertical_power`] of a filter with row taps (tr, ti) and of its partner with (tr, −ti), at
/// the cost of one: with A = Σ tr·re, B = Σ ti·im, C = Σ tr·im, D = Σ ti·re, the first
/// response is (A − B) + i(C + D), the second (A + B) + i(C − D).
#[inline(always)]
pub fn vertical_power_pair<const FMA: bool>(
    pass: &BandPass,
    col: usize,
    tr: &[f32],
    ti: &[f32],
    r: usize,
    acc: &mut [Vec<f32>; 4],
    out: &mut [f32],
    out_partner: &mut [f32],
) {
    let w = pass.width;
    let taps = tr.len();
    let (pre, pim) = (&pass.re[col], &pass.im[col]);
    let mut x0 = 0;
    while x0 + BLOCK <= w {
        let mut sums = [[0f32; BLOCK]; 4];
        for t in 0..taps {
            let row = r + taps - 1 - t;
            let sre: &[f32; BLOCK] = pre[row * w + x0..][..BLOCK].try_into().expect("a block");
            let sim: &[f32; BLOCK] = pim[row * w + x0..][..BLOCK].try_into().expect("a block");
            let (gr, gi) = (tr[t], ti[t]);
            for k in 0..BLOCK {
                sums[0][k] = fmadd::<FMA>(gr, sre[k], sums[0][k]);
                sums[1][k] = fmadd::<FMA>(gi, sim[k], sums[1][k]);
                sums[2][k] = fmadd::<FMA>(gr, sim[k], sums[2][k]);
                sums[3][k] = fmadd::<FMA>(gi, sre[k], sums[3][k]);
            }
        }
        for (a, s) in acc.iter_mut().zip(&sums) {
            a[x0..x0 + BLOCK].copy_from_slice(s);
        }
        x0 += BLOCK;
    }
    for a in acc.iter_mut() {
        a[x0..w].fill(0.0);
    }
    for t in 0..taps {
        let row = r + taps - 1 - t;
        let sre = &pre[row * w..(row + 1) * w];
        let sim = &pim[row * w..(row + 1) * w];
        let (gr, gi) = (tr[t], ti[t]);
        for x in x0..w {
            acc[0][x] = fmadd::<FMA>(gr, sre[x], acc[0][x]);
            acc[1][x] = fmadd::<FMA>(gi, sim[x], acc[1][x]);
            acc[2][x] = fmadd::<FMA>(gr, sim[x], acc[2][x]);
            acc[3][x] = fmadd::<FMA>(gi, sre[x], acc[3][x]);
        }
    }
    let [a, b, c, d] = acc;
    for x in 0..w {
        let (re, im) = (a[x] - b[x], c[x] + d[x]);
        out[x] = fmadd::<FMA>(re, re, im * im);
        let (re, im) = (a[x] + b[x], c[x] - d[x]);
        out_partner[x] = fmadd::<FMA>(re, re, im * im);
    }
}

#[inline(always)]
pub fn fmadd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Diagonals, Orientations};
    use super::*;

    #[test]
    fn the_pass_at_lattice_columns_is_the_full_pass_there_bit_for_bit() {
        let bank = GaborBank::new(41, Orientations::Two, Diagonals::Both);
        let plan = SubsetPlan::new(&bank, &bank.subsets[0]);
        let half = bank.half;
        // Widths below, at and past a block, and not a multiple of any step; the band's rows
        // reach past both image borders (mirrored).
        for &w in &[3usize, 16, 37, 70] {
            let img = Plane::from_fn(w, 29, |x, y| {
                ((x * 13 + y * 7) % 17) as f32 / 17.0 + 0.003 * (x * y) as f32
            });
            let grad = gradient(&img, bank.subsets[0].gradient);
            for step in 1..=4 {
                let mut columns: Vec<usize> = (0..w).step_by(step).collect();
                if columns.last() != Some(&(w - 1)) {
                    columns.push(w - 1);
                }
                for taps in &plan.col_taps {
                    let (re, im) = horizontal_column(&grad, taps, half, 3, 20);
                    let (sre, sim) = horizontal_column_at(&grad, taps, half, 3, 20, &columns, step);
                    let keep = |band: &[f32]| -> Vec<u32> {
                        band.chunks_exact(w)
                            .flat_map(|row| columns.iter().map(move |&x| row[x].to_bits()))
                            .collect()
                    };
                    let bits = |v: &[f32]| -> Vec<u32> { v.iter().map(|x| x.to_bits()).collect() };
                    assert_eq!(bits(&sre), keep(&re), "re, width {w}, step {step}");
                    assert_eq!(bits(&sim), keep(&im), "im, width {w}, step {step}");
                }
            }
        }
    }

    #[test]
    fn separable_equals_direct_2d() {
        let bank = GaborBank::new(11, Orientations::Two, Diagonals::Both);
        let img = Plane::from_fn(17, 13, |x, y| {
            ((x * 7 + y * 3) % 11) as f32 / 11.0 + 0.01 * (x * y) as f32
        });
        for subset in &bank.subsets {
            let plan = SubsetPlan::new(&bank, subset);
            let grad = gradient(&img, subset.gradient);
            let half = bank.half;
            let (y0, y1) = (3, 9);
            let pass = horizontal_pass(&grad, &plan, half, y0, y1);
            let w = img.width;
            let (mut ar, mut ai, mut out) = (vec![0.0; w], vec![0.0; w], vec![0.0; w]);
            // The paired pass gives what one pass per filter gives.
            let mut acc: [Vec<f32>; 4] = std::array::from_fn(|_| vec![0.0; w]);
            let (mut first, mut second) = (vec![0.0; w], vec![0.0; w]);
            let mut pairs = 0;
            for &(f, g) in &plan.passes {
                let Some(g) = g else { continue };
                pairs += 1;
                let (col, tr, ti) = &plan.filters[f];
                for r in 0..y1 - y0 {
                    vertical_power_pair::<false>(
                        &pass,
                        *col,
                        tr,
                        ti,
                        r,
                        &mut acc,
                        &mut first,
                        &mut second,
                    );
                    for (fi, got) in [(f, &first), (g, &second)] {
                        let (c, tr, ti) = &plan.filters[fi];
                        vertical_power::<false>(&pass, *c, tr, ti, r, &mut ar, &mut ai, &mut out);
                        for x in 0..w {
                            assert!((got[x] - out[x]).abs() <= 1e-5 * out[x].max(1e-3));
                        }
                    }
                }
            }
            assert!(pairs > 0);
            for (fi, f) in subset.filters.iter().enumerate() {
                let (col, tr, ti) = &plan.filters[fi];
                let (r1, i1) = bank.taps(f.a1);
                let (r2, i2) = bank.taps(f.a2);
                for r in 0..y1 - y0 {
                    vertical_power::<false>(&pass, *col, tr, ti, r, &mut ar, &mut ai, &mut out);
                    let y = (y0 + r) as isize;
                    for x in 0..w as isize {
                        let (mut sr, mut si) = (0f64, 0f64);
                        let h = half as isize;
                        for ky in -h..=h {
                            for kx in -h..=h {
                                let (fr, fi_) = (
                                    r1[(ky + h) as usize] as f64 * r2[(kx + h) as usize] as f64
                                        - i1[(ky + h) as usize] as f64
                                            * i2[(kx + h) as usize] as f64,
                                    r1[(ky + h) as usize] as f64 * i2[(kx + h) as usize] as f64
                                        + i1[(ky + h) as usize] as f64
                                            * r2[(kx + h) as usize] as f64,
                                );
                                let v = grad.get_mirror(x - kx, y - ky) as f64;
                                sr += fr * v;
                                si += fi_ * v;
                            }
                        }
                        let want = sr * sr + si * si;
                        let got = out[x as usize] as f64;
                        assert!(
                            (got - want).abs() < 1e-4 * want.max(1e-3),
                            "{f:?} ({x},{y}): {got} vs {want}"
                        );
                    }
                }
            }
        }
    }
}

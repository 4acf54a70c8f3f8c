//! Two-orientation localized-frequency likelihood (paper §3.1, DESIGN.md §2) and its K-maxima
//! feature (paper §3.2, DESIGN.md §3).

#[allow(missing_docs)]
pub mod curve;
#[allow(missing_docs)]
pub mod gabor;
#[allow(missing_docs)]
pub mod nlf;
#[allow(missing_docs)]
pub mod noise;
#[allow(missing_docs)]
pub mod responses;
#[allow(missing_docs)]
pub mod spectra;
#[cfg(test)]
mod tests;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{DmeError, Result};
use crate::plane::Plane;
use crate::timings::Timings;

use curve::{FixedPoint, SubsetTables, LANES};
use gabor::GaborBank;
use responses::{BandPass, SubsetPlan};

/// Gradient orientations used by the likelihood.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Orientations {
    /// ML_1ori: ∇0° with all filters.
    One,
    /// ∇0° with |a2| ≥ |a1| and ∇90° with |a1| ≥ |a2|.
    Two,
}

/// Where the diagonal filters (|a1| = |a2|) go in the two-orientation likelihood.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Diagonals {
    /// In both subsets (default).
    Both,
    /// ∇0° only.
    Split,
}

/// What the likelihood assumes of the image's noise (docs/DESIGN.md §2, §9).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseModel {
    /// One white-noise σ for the whole image (robustly estimated): the paper's model.
    Global,
    /// A camera's noise: a noise-level function σ²(I) = a·I + b of the intensity plus the
    /// file's rounding, estimated from the image and applied per window.
    Camera,
}

impl NoiseModel {
    /// What a configuration that does not say means: the paper's model, which every model
    /// file written before the camera's existed was trained with.
    fn unstated() -> NoiseModel {
        NoiseModel::Global
    }
}

impl std::str::FromStr for NoiseModel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "global" => Ok(NoiseModel::Global),
            "camera" => Ok(NoiseModel::Camera),
            other => Err(format!("unknown noise model '{other}' (global or camera)")),
        }
    }
}

/// Every tunable of the likelihood and its K-maxima feature (docs/DESIGN.md §2, §3).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LikelihoodConfig {
    /// Window size N (odd).
    pub window: usize,
    /// Number K of maxima in the feature.
    pub k: usize,
    /// Smallest radius of the grid, px.
    pub r_min: f32,
    /// Largest radius of the grid, px.
    pub r_max: f32,
    /// Step of the radius grid, px.
    pub r_step: f32,
    /// One or two gradient orientations.
    pub orientations: Orientations,
    /// Where the diagonal filters go with two orientations.
    pub diagonals: Diagonals,
    /// Noise σ_z on [0, 1] intensities, for every pixel; `None` = as `noise` says.
    pub noise_sigma: Option<f32>,
    /// The noise model when `noise_sigma` is not given.
    #[serde(default = "NoiseModel::unstated")]
    pub noise: NoiseModel,
    /// The camera noise level (a, b) to use instead of estimating it (tiles of one photograph
    /// share the whole photograph's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_level: Option<[f32; 2]>,
    /// Fixed-point iterations per radius at most, and the relative tolerance that stops them.
    pub max_iterations: usize,
    /// Relative change of the iterate that stops the fixed-point iterations.
    pub tolerance: f32,
    /// Keep only the radii planes, not the relative log-likelihoods and spreads (the ML map
    /// alone: at 50 MP those planes would hold 0.8 GB). Not part of a model.
    #[serde(skip)]
    pub radii_only: bool,
}

impl Default for LikelihoodConfig {
    fn default() -> Self {
        LikelihoodConfig {
            window: 41,
            k: 5,
            r_min: 0.5,
            r_max: 6.0,
            r_step: 0.1,
            orientations: Orientations::Two,
            diagonals: Diagonals::Both,
            noise_sigma: None,
            noise: NoiseModel::Camera,
            noise_level: None,
            // One update of the iterate, warm-started from the previous radius: L(r) is
            // stationary in s, so more iterations do not move the maxima (DESIGN.md §2).
            max_iterations: 1,
            tolerance: 1e-4,
            radii_only: false,
        }
    }
}

/// The K-maxima feature: per pixel, the radii of the K highest local maxima of L(r), sorted by
/// likelihood, and their log-likelihoods relative to the highest (≤ 0, a confidence).
#[derive(Clone, Debug)]
pub struct Feature {
    /// The K radii, highest maximum first.
    pub radii: Vec<Plane>,
    /// Log-likelihood of each maximum relative to the highest (≤ 0).
    pub rel_loglik: Vec<Plane>,
    /// The noise σ_z the likelihood used (1 with the camera model, whose variance is per
    /// pixel).
    pub noise_sigma: f32,
    /// The camera noise level (a, b) it used, with [`NoiseModel::Camera`].
    pub noise_level: Option<nlf::NoiseLevel>,
    /// Per pixel and per threshold of [`SPREAD_NATS`], the span in px of the radii whose
    /// log-likelihood lies within that many nats of the highest maximum: how sharply the curve
    /// singles out its answer (a confidence cue, docs/DESIGN.md §14).
    pub spread: Vec<Plane>,
}

/// Thresholds, in nats below the highest maximum, at which [`Feature::spread`] is measured.
pub const SPREAD_NATS: [f32; 3] = [2.0, 8.0, 32.0];

/// Window sizes N accepted (odd): beyond 201 the per-pixel cost grows without benefit.
pub const WINDOW_RANGE: (usize, usize) = (5, 201);
/// Radius grid steps accepted, px: finer than 0.01 only costs time.
pub const R_STEP_RANGE: (f32, f32) = (0.01, 1.0);

/// Smallest image side accepted; smaller images are refused (larger ones smaller than the
/// window are mirror-padded, as at every border).
pub const MIN_SIDE: usize = 8;

impl LikelihoodConfig {
    /// The radius grid r_min, r_min + step, …, r_max.
    pub fn radii(&self) -> Vec<f32> {
        let n = ((self.r_max - self.r_min) / self.r_step).round() as usize + 1;
        (0..n)
            .map(|i| (self.r_min + i as f32 * self.r_step).min(self.r_max))
            .collect()
    }

    /// Refuse settings out of range, saying which.
    pub fn validate(&self) -> Result<()> {
        let (lo, hi) = WINDOW_RANGE;
        if !(lo..=hi).contains(&self.window) || self.window.is_multiple_of(2) {
            return Err(DmeError::Config(format!(
                "window N = {} must be an odd number in {lo}-{hi}",
                self.window
            )));
        }
        let (slo, shi) = R_STEP_RANGE;
        let grid_ok = (slo..=shi).contains(&self.r_step)
            && self.r_min >= 0.5
            && self.r_max > self.r_min
            && self.r_max <= 64.0;
        if !grid_ok {
            return Err(DmeError::Config(format!(
                "radius grid {}..{} step {} must have 0.5 <= r_min < r_max <= 64 and a step \
                 in {slo}-{shi}",
                self.r_min, self.r_max, self.r_step
            )));
        }
        if !(1..=16).contains(&self.k) {
            return Err(DmeError::Config(format!("K = {} must be in 1-16", self.k)));
        }
        if !(1..=100).contains(&self.max_iterations) {
            return Err(DmeError::Config(format!(
                "max_iterations = {} must be in 1-100",
                self.max_iterations
            )));
        }
        if self.radii().len() < 2 {
            return Err(DmeError::Config(
                "the radius grid needs at least two radii".into(),
            ));
        }
        if let Some(s) = self.noise_sigma {
            if s.is_nan() || s < 0.0 || s.is_infinite() {
                return Err(DmeError::Config(format!(
                    "noise sigma {s} must be finite and >= 0"
                )));
            }
        }
        Ok(())
    }
}

/// Output pixels per band: bounds the memory of the horizontal pass for large images.
const BAND_PIXELS: usize = 1 << 20;

/// Compute the K-maxima feature of a luminance image (values in [0, 1]).
pub fn compute_feature(
    image: &Plane,
    cfg: &LikelihoodConfig,
    timings: &mut Timings,
) -> Result<Feature> {
    compute_feature_rounded(image, cfg, None, timings)
}

/// [`compute_feature`] of an image whose file rounded its values as `quant` says (the camera
/// noise model accounts for that rounding).
pub fn compute_feature_rounded(
    image: &Plane,
    cfg: &LikelihoodConfig,
    quant: Option<&nlf::Quantisation>,
    timings: &mut Timings,
) -> Result<Feature> {
    let band_rows = (BAND_PIXELS / image.width.max(1)).max(16);
    compute_feature_banded(image, cfg, quant, band_rows, timings)
}

/// The camera noise level of `image` as `cfg` would use it (`None` for the other models).
pub fn camera_noise_level(
    image: &Plane,
    cfg: &LikelihoodConfig,
    quant: Option<&nlf::Quantisation>,
) -> Option<nlf::NoiseLevel> {
    if cfg.noise_sigma.is_some() || cfg.noise != NoiseModel::Camera {
        return None;
    }
    Some(match cfg.noise_level {
        Some([a, b]) => nlf::NoiseLevel { a, b },
        None => nlf::estimate(image, quant),
    })
}

/// [`compute_feature_rounded`] with an explicit band height (rows processed together).
pub fn compute_feature_banded(
    image: &Plane,
    cfg: &LikelihoodConfig,
    quant: Option<&nlf::Quantisation>,
    band_rows: usize,
    timings: &mut Timings,
) -> Result<Feature> {
    cfg.validate()?;
    let (w, h) = (image.width, image.height);
    if w < MIN_SIDE || h < MIN_SIDE {
        return Err(DmeError::ImageSize {
            width: w,
            height: h,
            message: format!(
                "too small: the likelihood needs at least {MIN_SIDE}×{MIN_SIDE} pixels"
            ),
        });
    }
    // With the camera model the responses are divided by each window's noise variance, and
    // the tables are those of unit noise: the likelihood then differs from the per-pixel one
    // only by a constant per pixel, which moves neither its maxima nor their relative values.
    let level = timings.time("noise estimate", || camera_noise_level(image, cfg, quant));
    let inv_variance: Option<Plane> = level.map(|level| {
        timings.time("noise variance", || {
            nlf::window_variance(image, &level, quant, cfg.window).map(|v| 1.0 / v)
        })
    });
    let sigma = match (cfg.noise_sigma, &level) {
        (Some(s), _) => s.max(noise::FLOOR),
        (None, Some(_)) => 1.0,
        (None, None) => timings.time("noise estimate", || {
            noise::estimate_noise_sigma_of(image, quant.is_some_and(|q| q.jpeg))
        }),
    };
    let radii = cfg.radii();
    let bank = GaborBank::new(cfg.window, cfg.orientations, cfg.diagonals);
    let spectra = timings.time("spectra", || {
        spectra::spectra_for(&bank, cfg.orientations, cfg.diagonals, &radii)
    });
    let plans: Vec<SubsetPlan> = bank
        .subsets
        .iter()
        .map(|s| SubsetPlan::new(&bank, s))
        .collect();
    let tables: Vec<SubsetTables> = spectra
        .subsets
        .iter()
        .map(|s| SubsetTables::new(&s.blur, s.noise.iter().map(|b| b * sigma * sigma).collect()))
        .collect();
    let grads: Vec<Plane> = timings.time("gradients", || {
        plans
            .par_iter()
            .map(|p| responses::gradient(image, p.gradient))
            .collect()
    });
    let fp = FixedPoint {
        max_iterations: cfg.max_iterations.max(1),
        tolerance: cfg.tolerance,
    };
    let k = cfg.k;
    let mut radii_out = vec![Plane::new(w, h); k];
    let (rels, spreads) = if cfg.radii_only {
        (0, 0)
    } else {
        (k, SPREAD_NATS.len())
    };
    let mut rel_out = vec![Plane::new(w, h); rels];
    let mut spread_out = vec![Plane::new(w, h); spreads];
    let band_rows = band_rows.clamp(1, h);
    let use_fma = crate::simd::avx2_fma();
    let mut y0 = 0;
    while y0 < h {
        let y1 = (y0 + band_rows).min(h);
        let passes: Vec<BandPass> = timings.time("filter responses", || {
            // One task per (subset, column frequency): a dozen, not two.
            let jobs: Vec<(usize, usize)> = plans
                .iter()
                .enumerate()
                .flat_map(|(si, p)| (0..p.col_taps.len()).map(move |j| (si, j)))
                .collect();
            let mut columns = jobs
                .par_iter()
                .map(|&(si, j)| {
                    responses::horizontal_column_dispatch(
                        &grads[si],
                        &plans[si].col_taps[j],
                        bank.half,
                        y0,
                        y1,
                        use_fma,
                    )
                })
                .collect::<Vec<_>>()
                .into_iter();
            plans
                .iter()
                .map(|p| {
                    let (re, im) = columns.by_ref().take(p.col_taps.len()).unzip();
                    BandPass {
                        width: w,
                        rows: y1 - y0 + 2 * bank.half,
                        re,
                        im,
                    }
                })
                .collect()
        });
        let rows: Vec<RowFeature> = timings.time("likelihood curves", || {
            (0..y1 - y0)
                .into_par_iter()
                .map_init(
                    || RowScratch::new(w, &plans, radii.len()),
                    |scratch, r| {
                        let mut out = RowFeature::new(w, k);
                        let whiten = inv_variance.as_ref().map(|v| v.row(y0 + r));
                        #[cfg(target_arch = "x86_64")]
                        if use_fma {
                            // SAFETY: the CPU supports AVX2 and FMA (checked at run time).
                            unsafe {
                                row_feature_fma(
                                    &passes, &plans, &tables, &radii, fp, r, whiten, scratch,
                                    &mut out,
                                )
                            };
                            return out;
                        }
                        row_feature::<false>(
                            &passes, &plans, &tables, &radii, fp, r, whiten, scratch, &mut out,
                        );
                        out
                    },
                )
                .collect()
        });
        for (r, row) in rows.into_iter().enumerate() {
            let y = y0 + r;
            for (c, plane) in radii_out.iter_mut().enumerate() {
                plane
                    .row_mut(y)
                    .copy_from_slice(&row.radii[c * w..(c + 1) * w]);
            }
            for (c, plane) in rel_out.iter_mut().enumerate() {
                plane
                    .row_mut(y)
                    .copy_from_slice(&row.rel[c * w..(c + 1) * w]);
            }
            for (c, plane) in spread_out.iter_mut().enumerate() {
                plane
                    .row_mut(y)
                    .copy_from_slice(&row.spread[c * w..(c + 1) * w]);
            }
        }
        y0 = y1;
    }
    Ok(Feature {
        radii: radii_out,
        rel_loglik: rel_out,
        noise_sigma: sigma,
        noise_level: level,
        spread: spread_out,
    })
}

struct RowScratch {
    /// Responses per subset, per filter, per pixel.
    p: Vec<Vec<Vec<f32>>>,
    /// Sums of the vertical passes.
    acc: [Vec<f32>; 4],
    chunk_p: Vec<[f32; LANES]>,
    curve: Vec<[f32; LANES]>,
    lane_curve: Vec<f32>,
    maxima: Vec<(f32, f32)>,
}

impl RowScratch {
    fn new(w: usize, plans: &[SubsetPlan], n_radii: usize) -> RowScratch {
        let max_filters = plans.iter().map(|p| p.filters.len()).max().unwrap_or(0);
        RowScratch {
            p: plans
                .iter()
                .map(|p| vec![vec![0f32; w]; p.filters.len()])
                .collect(),
            acc: std::array::from_fn(|_| vec![0f32; w]),
            chunk_p: vec![[0f32; LANES]; max_filters],
            curve: vec![[0f32; LANES]; n_radii],
            lane_curve: vec![0f32; n_radii],
            maxima: Vec::new(),
        }
    }
}

/// K radii and K relative log-likelihoods for one image row, channel-major.
struct RowFeature {
    radii: Vec<f32>,
    rel: Vec<f32>,
    spread: Vec<f32>,
}

impl RowFeature {
    fn new(w: usize, k: usize) -> RowFeature {
        RowFeature {
            radii: vec![0f32; w * k],
            rel: vec![0f32; w * k],
            spread: vec![0f32; w * SPREAD_NATS.len()],
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_feature_fma(
    passes: &[BandPass],
    plans: &[SubsetPlan],
    tables: &[SubsetTables],
    radii: &[f32],
    fp: FixedPoint,
    r: usize,
    whiten: Option<&[f32]>,
    scratch: &mut RowScratch,
    out: &mut RowFeature,
) {
    row_feature::<true>(passes, plans, tables, radii, fp, r, whiten, scratch, out)
}

/// The feature of band-local row `r`: responses of every filter, then the curve and its maxima
/// for each chunk of pixels.
#[inline(always)]
fn row_feature<const FMA: bool>(
    passes: &[BandPass],
    plans: &[SubsetPlan],
    tables: &[SubsetTables],
    radii: &[f32],
    fp: FixedPoint,
    r: usize,
    whiten: Option<&[f32]>,
    scratch: &mut RowScratch,
    out: &mut RowFeature,
) {
    let w = passes[0].width;
    let k = out.radii.len() / w;
    for (si, plan) in plans.iter().enumerate() {
        for &(fi, partner) in &plan.passes {
            let (col, tr, ti) = &plan.filters[fi];
            match partner {
                Some(gi) => {
                    let (lo, hi) = scratch.p[si].split_at_mut(gi);
                    responses::vertical_power_pair::<FMA>(
                        &passes[si],
                        *col,
                        tr,
                        ti,
                        r,
                        &mut scratch.acc,
                        &mut lo[fi],
                        &mut hi[0],
                    );
                }
                None => {
                    let [acc_re, acc_im, ..] = &mut scratch.acc;
                    responses::vertical_power::<FMA>(
                        &passes[si],
                        *col,
                        tr,
                        ti,
                        r,
                        acc_re,
                        acc_im,
                        &mut scratch.p[si][fi],
                    )
                }
            }
        }
    }
    let mut x0 = 0;
    while x0 < w {
        let n_valid = LANES.min(w - x0);
        for c in scratch.curve.iter_mut() {
            *c = [0.0; LANES];
        }
        for (si, t) in tables.iter().enumerate() {
            let nf = scratch.p[si].len();
            for fi in 0..nf {
                let src = &scratch.p[si][fi];
                let dst = &mut scratch.chunk_p[fi];
                for l in 0..LANES {
                    // Lanes past the row's end repeat its last pixel; their results are dropped.
                    dst[l] = src[x0 + l.min(n_valid - 1)];
                }
                if let Some(inv) = whiten {
                    for l in 0..LANES {
                        dst[l] *= inv[x0 + l.min(n_valid - 1)];
                    }
                }
            }
            if FMA {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: FMA is only true when AVX2 and FMA were detected at run time.
                unsafe {
                    curve::accumulate_subset_avx2(t, &scratch.chunk_p[..nf], fp, &mut scratch.curve)
                };
                #[cfg(not(target_arch = "x86_64"))]
                curve::accumulate_subset::<FMA>(t, &scratch.chunk_p[..nf], fp, &mut scratch.curve);
            } else {
                curve::accumulate_subset::<FMA>(t, &scratch.chunk_p[..nf], fp, &mut scratch.curve);
            }
        }
        for l in 0..n_valid {
            for (j, c) in scratch.curve.iter().enumerate() {
                scratch.lane_curve[j] = c[l];
            }
            curve::k_maxima(&scratch.lane_curve, radii, k, &mut scratch.maxima);
            let best = scratch.maxima[0].1;
            for (c, &(rad, ll)) in scratch.maxima.iter().enumerate() {
                out.radii[c * w + x0 + l] = rad;
                out.rel[c * w + x0 + l] = ll - best;
            }
            let peak = scratch.maxima[0].0;
            for (c, nats) in SPREAD_NATS.iter().enumerate() {
                out.spread[c * w + x0 + l] =
                    curve::spread(&scratch.lane_curve, radii, peak, best - nats);
            }
        }
        x0 += LANES;
    }
}

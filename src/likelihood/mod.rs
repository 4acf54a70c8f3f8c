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
    /// Pixels between the curves computed, along rows and columns: 1 computes every pixel's
    /// curve; with more, the curves of the pixels between are interpolated bilinearly from
    /// those around them (DESIGN.md §2, "Curve lattice").
    #[serde(default = "LikelihoodConfig::every_pixel")]
    pub curve_step: usize,
    /// Which planes of the feature are made. Not part of a model.
    #[serde(skip)]
    pub parts: FeatureParts,
}

/// The planes a [`Feature`] holds besides its radii.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FeatureParts {
    /// Radii, relative log-likelihoods and spreads (the confidence cues read the spreads).
    #[default]
    All,
    /// Radii and relative log-likelihoods: what the RTF reads.
    NoSpread,
    /// Radii alone: the ML map (at 50 MP the other planes would hold 0.8 GB).
    RadiiOnly,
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
            // Curves two pixels apart, the rest interpolated: the curves vary over the 41-px
            // window, not from pixel to pixel, so the maps stay within ±0.005 px MAE at a third
            // of the cost (DESIGN.md §2).
            curve_step: 2,
            parts: FeatureParts::All,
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

/// Curve lattice steps accepted, px: past 4 the lattice is coarser than the curves vary.
pub const CURVE_STEP_RANGE: (usize, usize) = (1, 4);

/// Smallest image side accepted; smaller images are refused (larger ones smaller than the
/// window are mirror-padded, as at every border).
pub const MIN_SIDE: usize = 8;

impl LikelihoodConfig {
    /// What a configuration that does not give `curve_step` means: a curve at every pixel,
    /// as every model file written before the lattice existed was trained with.
    fn every_pixel() -> usize {
        1
    }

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
        if !(CURVE_STEP_RANGE.0..=CURVE_STEP_RANGE.1).contains(&self.curve_step) {
            return Err(DmeError::Config(format!(
                "curve step = {} must be in {}-{}",
                self.curve_step, CURVE_STEP_RANGE.0, CURVE_STEP_RANGE.1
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

/// `cfg` with the noise of `image` measured once: the camera level (a, b) or the single σ
/// filled in (a given level or σ stays), so that the stages reading the noise side by side
/// (the likelihood, the edge bases; every tile of one photograph) read the same.
pub fn with_measured_noise(
    image: &Plane,
    cfg: &LikelihoodConfig,
    quant: Option<&nlf::Quantisation>,
) -> LikelihoodConfig {
    let mut cfg = cfg.clone();
    if let Some(level) = camera_noise_level(image, &cfg, quant) {
        cfg.noise_level = Some([level.a, level.b]);
    } else if cfg.noise_sigma.is_none() {
        cfg.noise_sigma = Some(noise::estimate_noise_sigma_of(
            image,
            quant.is_some_and(|q| q.jpeg),
        ));
    }
    cfg
}

/// The white-noise variance at every pixel of `image` under `cfg`'s noise (measured by
/// [`with_measured_noise`] unless `cfg` already holds it): the camera level at the pixel's
/// local mean intensity (a Gaussian of sd 2 px, so the noise does not set its own level) plus
/// the file's rounding there, or σ² for the single-σ model.
pub fn pixel_noise_variance(
    image: &Plane,
    cfg: &LikelihoodConfig,
    quant: Option<&nlf::Quantisation>,
) -> Plane {
    let cfg = with_measured_noise(image, cfg, quant);
    match camera_noise_level(image, &cfg, quant) {
        Some(level) => {
            let taps = crate::psf::gaussian_1d(2.0, 6);
            crate::edge::filters::separable(image, &taps, &taps).map(|i| {
                let q = quant.map_or(0.0, |q| q.variance(i));
                (level.variance(i) + q).max(nlf::VARIANCE_FLOOR)
            })
        }
        None => {
            let sigma = cfg
                .noise_sigma
                .expect("measured noise without a camera level has a σ")
                .max(noise::FLOOR);
            Plane::filled(image.width, image.height, sigma * sigma)
        }
    }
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
    let (rels, spreads) = match cfg.parts {
        FeatureParts::All => (k, SPREAD_NATS.len()),
        FeatureParts::NoSpread => (k, 0),
        FeatureParts::RadiiOnly => (0, 0),
    };
    let mut rel_out = vec![Plane::new(w, h); rels];
    let mut spread_out = vec![Plane::new(w, h); spreads];
    let step = cfg.curve_step.max(1);
    // A band starts on a lattice row, so the lattice of a band ends where the next begins.
    let band_rows = band_rows.clamp(1, h).div_ceil(step) * step;
    let use_fma = crate::simd::avx2_fma();
    let ctx = CurveContext {
        plans: &plans,
        tables: &tables,
        fp,
    };
    let all_columns: Vec<usize> = (0..w).collect();
    let lattice_columns = lattice_positions(w, step);
    let lattice_index: Vec<usize> = (0..lattice_columns.len()).collect();
    let column_weights = lattice_weights(w, &lattice_columns);
    // The curves of the band's last lattice row, which the next band starts on.
    let mut carried: Option<(usize, Vec<f32>)> = None;
    let mut y0 = 0;
    while y0 < h {
        let y1 = (y0 + band_rows).min(h);
        // Rows of the band's lattice: y0, y0 + step, …, and the lattice row at or after the
        // band's last row.
        let last_lattice_row = if y1 < h { y1 } else { h - 1 };
        let lattice_rows: Vec<usize> = if step == 1 {
            Vec::new()
        } else {
            let mut rows: Vec<usize> = (y0..last_lattice_row).step_by(step).collect();
            rows.push(last_lattice_row);
            rows
        };
        let pass_end = if step == 1 { y1 } else { last_lattice_row + 1 };
        let pass_width = if step == 1 { w } else { lattice_columns.len() };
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
                    // The vertical passes only run at the lattice's columns.
                    let columns = (step > 1).then_some((&lattice_columns[..], step));
                    responses::horizontal_column_dispatch(
                        &grads[si],
                        &plans[si].col_taps[j],
                        bank.half,
                        y0,
                        pass_end,
                        columns,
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
                        width: pass_width,
                        rows: pass_end - y0 + 2 * bank.half,
                        re,
                        im,
                    }
                })
                .collect()
        });
        let new_scratch = || RowScratch::new(pass_width, &plans, radii.len());
        let rows: Vec<RowFeature> = if step == 1 {
            timings.time("likelihood curves", || {
                (0..y1 - y0)
                    .into_par_iter()
                    .map_init(new_scratch, |scratch, r| {
                        let whiten = inv_variance.as_ref().map(|v| v.row(y0 + r));
                        let mut out = RowFeature::new(w, k, rels > 0, spreads > 0);
                        row_curves(&ctx, &passes, r, &all_columns, whiten, scratch, |x, c| {
                            out.set(x, c, &radii, k)
                        });
                        out
                    })
                    .collect()
            })
        } else {
            let n_radii = radii.len();
            let computed: Vec<Vec<f32>> = timings.time("likelihood curves", || {
                lattice_rows
                    .par_iter()
                    .map_init(new_scratch, |scratch, &y| {
                        if let Some((cy, curves)) = &carried {
                            if *cy == y {
                                return curves.clone();
                            }
                        }
                        let whiten: Option<Vec<f32>> = inv_variance.as_ref().map(|v| {
                            let row = v.row(y);
                            lattice_columns.iter().map(|&x| row[x]).collect()
                        });
                        let mut curves = vec![0f32; lattice_columns.len() * n_radii];
                        row_curves(
                            &ctx,
                            &passes,
                            y - y0,
                            &lattice_index,
                            whiten.as_deref(),
                            scratch,
                            |i, c| curves[i * n_radii..(i + 1) * n_radii].copy_from_slice(c),
                        );
                        curves
                    })
                    .collect()
            });
            let rows = timings.time("likelihood maxima", || {
                (y0..y1)
                    .into_par_iter()
                    .map_init(
                        || (vec![0f32; n_radii], Vec::new()),
                        |(curve, between), y| {
                            let at = lattice_rows.partition_point(|&ly| ly <= y) - 1;
                            // The lattice's curves at row y: its own, or interpolated between
                            // the lattice rows either side; then along the row per pixel.
                            let row: &[f32] = if lattice_rows[at] == y {
                                &computed[at]
                            } else {
                                let (ya, yb) = (lattice_rows[at], lattice_rows[at + 1]);
                                let wy = (y - ya) as f32 / (yb - ya) as f32;
                                between.clear();
                                between.extend(
                                    computed[at]
                                        .iter()
                                        .zip(&computed[at + 1])
                                        .map(|(&a, &b)| a + wy * (b - a)),
                                );
                                between
                            };
                            let mut out = RowFeature::new(w, k, rels > 0, spreads > 0);
                            for (x, &(kx, wx)) in column_weights.iter().enumerate() {
                                let own = &row[kx * n_radii..(kx + 1) * n_radii];
                                if wx == 0.0 {
                                    out.set(x, own, &radii, k);
                                } else {
                                    let next = &row[(kx + 1) * n_radii..(kx + 2) * n_radii];
                                    for ((c, &a), &b) in curve.iter_mut().zip(own).zip(next) {
                                        *c = a + wx * (b - a);
                                    }
                                    out.set(x, curve, &radii, k);
                                }
                            }
                            out
                        },
                    )
                    .collect()
            });
            carried = (y1 < h).then(|| {
                let last = computed.len() - 1;
                (
                    lattice_rows[last],
                    computed.into_iter().nth(last).unwrap_or_default(),
                )
            });
            rows
        };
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

/// Positions of the curve lattice along a side of `n` pixels: every `step`-th, and the last.
fn lattice_positions(n: usize, step: usize) -> Vec<usize> {
    let mut at: Vec<usize> = (0..n).step_by(step.max(1)).collect();
    if at.last() != Some(&(n - 1)) {
        at.push(n - 1);
    }
    at
}

/// Per pixel along a side, the lattice position at or before it and its weight on the next.
fn lattice_weights(n: usize, lattice: &[usize]) -> Vec<(usize, f32)> {
    (0..n)
        .map(|x| {
            let k = lattice.partition_point(|&l| l <= x) - 1;
            if lattice[k] == x {
                (k, 0.0)
            } else {
                let (a, b) = (lattice[k], lattice[k + 1]);
                (k, (x - a) as f32 / (b - a) as f32)
            }
        })
        .collect()
}

/// What every row's curves need besides the row itself.
struct CurveContext<'a> {
    plans: &'a [SubsetPlan],
    tables: &'a [SubsetTables<'a>],
    fp: FixedPoint,
}

struct RowScratch {
    /// Responses per subset, per filter, per pixel.
    p: Vec<Vec<Vec<f32>>>,
    /// Sums of the vertical passes.
    acc: [Vec<f32>; 4],
    chunk_p: Vec<[f32; LANES]>,
    curve: Vec<[f32; LANES]>,
    lane_curve: Vec<f32>,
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
        }
    }
}

/// K radii, and when asked K relative log-likelihoods and the spreads, for one image row,
/// channel-major.
struct RowFeature {
    width: usize,
    radii: Vec<f32>,
    rel: Vec<f32>,
    spread: Vec<f32>,
    maxima: Vec<(f32, f32)>,
}

impl RowFeature {
    fn new(w: usize, k: usize, rel: bool, spread: bool) -> RowFeature {
        RowFeature {
            width: w,
            radii: vec![0f32; w * k],
            rel: if rel { vec![0f32; w * k] } else { Vec::new() },
            spread: if spread {
                vec![0f32; w * SPREAD_NATS.len()]
            } else {
                Vec::new()
            },
            maxima: Vec::with_capacity(k + 1),
        }
    }

    /// The feature of pixel `x` from its curve.
    #[inline]
    fn set(&mut self, x: usize, curve: &[f32], radii: &[f32], k: usize) {
        let w = self.width;
        curve::k_maxima(curve, radii, k, &mut self.maxima);
        let best = self.maxima[0].1;
        for (c, &(rad, _)) in self.maxima.iter().enumerate() {
            self.radii[c * w + x] = rad;
        }
        if !self.rel.is_empty() {
            for (c, &(_, ll)) in self.maxima.iter().enumerate() {
                self.rel[c * w + x] = ll - best;
            }
        }
        if self.spread.is_empty() {
            return;
        }
        let floors = SPREAD_NATS.map(|nats| best - nats);
        let spreads = curve::spreads(curve, radii, self.maxima[0].0, floors);
        for (c, spread) in spreads.into_iter().enumerate() {
            self.spread[c * w + x] = spread;
        }
    }
}

/// The curves of band-local row `r` at `columns`, handed to `sink` as (index into `columns`,
/// curve). Runs the AVX2 kernels when the CPU has them. Its own trampoline, not
/// `crate::simd::dispatch`: through a closure the curve kernel ran about 6 % slower (single
/// thread `ml`, back to back), the same bytes out.
#[inline]
fn row_curves(
    ctx: &CurveContext,
    passes: &[BandPass],
    r: usize,
    columns: &[usize],
    whiten: Option<&[f32]>,
    scratch: &mut RowScratch,
    sink: impl FnMut(usize, &[f32]),
) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2_fma() {
        // SAFETY: the CPU supports AVX2 and FMA (checked at run time).
        unsafe { row_curves_fma(ctx, passes, r, columns, whiten, scratch, sink) };
        return;
    }
    row_curves_with::<false>(ctx, passes, r, columns, whiten, scratch, sink)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_curves_fma(
    ctx: &CurveContext,
    passes: &[BandPass],
    r: usize,
    columns: &[usize],
    whiten: Option<&[f32]>,
    scratch: &mut RowScratch,
    sink: impl FnMut(usize, &[f32]),
) {
    row_curves_with::<true>(ctx, passes, r, columns, whiten, scratch, sink)
}

/// The responses of every filter along band-local row `r`, then the curves at `columns`, a
/// chunk of pixels at a time.
#[inline(always)]
fn row_curves_with<const FMA: bool>(
    ctx: &CurveContext,
    passes: &[BandPass],
    r: usize,
    columns: &[usize],
    whiten: Option<&[f32]>,
    scratch: &mut RowScratch,
    mut sink: impl FnMut(usize, &[f32]),
) {
    for (si, plan) in ctx.plans.iter().enumerate() {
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
    let n = columns.len();
    let mut i0 = 0;
    while i0 < n {
        let n_valid = LANES.min(n - i0);
        // Lanes past the end repeat the last pixel; their results are dropped.
        let lane_column = |l: usize| columns[i0 + l.min(n_valid - 1)];
        for c in scratch.curve.iter_mut() {
            *c = [0.0; LANES];
        }
        for (si, t) in ctx.tables.iter().enumerate() {
            let nf = scratch.p[si].len();
            for fi in 0..nf {
                let src = &scratch.p[si][fi];
                let dst = &mut scratch.chunk_p[fi];
                for l in 0..LANES {
                    dst[l] = src[lane_column(l)];
                }
                if let Some(inv) = whiten {
                    for l in 0..LANES {
                        dst[l] *= inv[lane_column(l)];
                    }
                }
            }
            let (p, fp) = (&scratch.chunk_p[..nf], ctx.fp);
            if FMA {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: FMA is only true when AVX2 and FMA were detected at run time.
                unsafe {
                    curve::accumulate_subset_avx2(t, p, fp, &mut scratch.curve)
                };
                #[cfg(not(target_arch = "x86_64"))]
                curve::accumulate_subset::<FMA>(t, p, fp, &mut scratch.curve);
            } else {
                curve::accumulate_subset::<FMA>(t, p, fp, &mut scratch.curve);
            }
        }
        for l in 0..n_valid {
            for (j, c) in scratch.curve.iter().enumerate() {
                scratch.lane_curve[j] = c[l];
            }
            sink(i0 + l, &scratch.lane_curve);
        }
        i0 += LANES;
    }
}

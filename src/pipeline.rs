//! The public pipeline: one image in, one defocus map out, for every method variant.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{DmeError, Result};
use crate::likelihood::{self, LikelihoodConfig};
use crate::map::DefocusMap;
use crate::plane::{Plane, Rect};
use crate::tiling;
use crate::timings::Timings;

/// Every method variant the CLI can run and `dme eval` can compare (paper Tables 5–7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// ML_1ori: highest maximum of the one-orientation likelihood (∇0°, all filters).
    Ml1,
    /// ML_2oris: highest maximum of the two-orientation likelihood.
    Ml,
    /// L2oris + RTF_K: the RTF on the K-maxima feature, basis \[1\].
    Rtf,
    /// L2oris + RTF_K + Basis: the full method, edge-based linear basis.
    Full,
    /// Zhuo & Sim 2011 (edge-based).
    ZhuoSim,
    /// Variance-ratio edge estimator (a reconstruction of the paper's \[20\]).
    VarianceRatio,
    /// Structure-guided edge estimator (a stand-in for the paper's \[32\]).
    Structure,
}

impl Method {
    /// Every variant, in the order of the paper's tables.
    pub const ALL: [Method; 7] = [
        Method::Ml1,
        Method::Ml,
        Method::Rtf,
        Method::Full,
        Method::ZhuoSim,
        Method::VarianceRatio,
        Method::Structure,
    ];

    /// The name on the command line (`--method`) and in map metadata.
    pub fn name(self) -> &'static str {
        match self {
            Method::Ml1 => "ml1",
            Method::Ml => "ml",
            Method::Rtf => "rtf",
            Method::Full => "full",
            Method::ZhuoSim => "zhuo-sim",
            Method::VarianceRatio => "variance-ratio",
            Method::Structure => "structure",
        }
    }

    /// The paper's name for the variant, for tables.
    pub fn paper_name(self) -> &'static str {
        match self {
            Method::Ml1 => "ML_1ori",
            Method::Ml => "ML_2oris",
            Method::Rtf => "L2oris+RTF_K",
            Method::Full => "L2oris+RTF_K+Basis",
            Method::ZhuoSim => "Zhuo & Sim",
            Method::VarianceRatio => "Variance ratio",
            Method::Structure => "Structure-guided",
        }
    }

    /// Whether the method needs a trained RTF model (`rtf` and `full`).
    pub fn needs_model(self) -> bool {
        matches!(self, Method::Rtf | Method::Full)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        let s = s.trim().to_ascii_lowercase();
        Method::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                format!("unknown method '{s}' (one of: {})", names.join(", "))
            })
    }
}

/// Settings shared by every method run; the likelihood settings apply to the ML variants
/// (a trained model carries its own).
#[derive(Clone, Debug, Default)]
pub struct EstimateOptions {
    /// The likelihood of the ML methods (a model's carries its own).
    pub likelihood: LikelihoodConfig,
    /// The edge-based estimators.
    pub edge: crate::edge::EdgeConfig,
    /// How the photograph's file rounded its values (its tone curve and code step), for the
    /// camera noise model; `None` for floating-point data.
    pub quantisation: Option<likelihood::nlf::Quantisation>,
    /// How far the scale pyramid reaches (radii beyond the estimators' 6 px) and how large a
    /// working image it analyses.
    pub pyramid: crate::pyramid::PyramidOptions,
    /// Advanced by the pixels analysed, level by level (a bar on a terminal for a long
    /// estimate); its length is set by the estimate.
    pub progress: Option<indicatif::ProgressBar>,
    /// Also compute a per-pixel confidence from each of these cues
    /// ([`estimate_with_confidence`]; empty: none). `dme estimate` asks for the default cue;
    /// `dme eval` may compare several.
    pub confidence: Vec<crate::confidence::Cue>,
}

/// A defocus map and how far to trust each of its pixels (docs/DESIGN.md §14).
#[derive(Clone, Debug)]
pub struct Estimate {
    /// The map: radii in pixels of the photograph.
    pub map: DefocusMap,
    /// One plane per cue of [`EstimateOptions::confidence`], in [0, 1] (higher: the map's
    /// error is expected smaller), at the map's size.
    pub confidence: Vec<Plane>,
}

/// An estimate while it is assembled (a pyramid level, a tile): the map as a plane of radii.
struct Planes {
    map: Plane,
    confidence: Vec<Plane>,
}

/// Estimate the defocus map of a luminance image (values in [0, 1], as
/// [`ColorImage::luminance_as`](crate::ColorImage::luminance_as) gives) with `method`: radii
/// in its pixels, in [0.5, `options.pyramid.max_radius`]
/// ([`PyramidOptions`](crate::PyramidOptions)). `model` is required by the RTF methods
/// ([`Method::needs_model`]; [`Model::embedded`](crate::Model::embedded) gives the shipped
/// ones). `timings` receives the time of every stage.
pub fn estimate(
    image: &Plane,
    method: Method,
    options: &EstimateOptions,
    model: Option<&crate::rtf::Model>,
    timings: &mut Timings,
) -> Result<DefocusMap> {
    let mut reports = Vec::new();
    estimate_with_levels(image, method, options, model, timings, &mut reports)
}

/// [`estimate`], also reporting what every level of the pyramid did.
pub fn estimate_with_levels(
    image: &Plane,
    method: Method,
    options: &EstimateOptions,
    model: Option<&crate::rtf::Model>,
    timings: &mut Timings,
    reports: &mut Vec<crate::pyramid::LevelReport>,
) -> Result<DefocusMap> {
    let options = EstimateOptions {
        confidence: Vec::new(),
        ..options.clone()
    };
    estimate_with_confidence(image, method, &options, model, timings, reports).map(|e| e.map)
}

/// [`estimate`], also returning a confidence for every cue `options.confidence` names
/// (computed at every level of the scale pyramid, and tile, beside the map and fused like it)
/// and reporting in `reports` what every level of the pyramid did.
pub fn estimate_with_confidence(
    image: &Plane,
    method: Method,
    options: &EstimateOptions,
    model: Option<&crate::rtf::Model>,
    timings: &mut Timings,
    reports: &mut Vec<crate::pyramid::LevelReport>,
) -> Result<Estimate> {
    let single = options
        .pyramid
        .work_pixels
        .is_none_or(|px| image.len() as u64 <= px)
        && options.pyramid.coarse_levels(image.width, image.height) == 0;
    if let Some(bar) = &options.progress {
        let sizes = crate::pyramid::level_sizes(image.width, image.height, &options.pyramid);
        bar.set_length(sizes.iter().map(|&(w, h)| (w * h) as u64).sum());
        bar.set_position(0);
    }
    if single {
        let estimate = estimate_level(image, method, options, model, None, timings);
        if let Some(bar) = &options.progress {
            bar.finish_and_clear();
        }
        return estimate.map(Planes::into_estimate);
    }
    let estimate = crate::pyramid::estimate_pyramid_with_confidence(
        image,
        &options.pyramid,
        |level, k, needed| {
            // Averaging 2^k × 2^k pixels divides their rounding's variance by 4^k, and a
            // coarse level's pixel scale is already in the band JPEG keeps its noise in.
            let quantisation = options.quantisation.clone().map(|mut q| {
                q.weight /= (1u64 << (2 * k)) as f32;
                q.jpeg &= k == 0;
                q
            });
            let level_options = EstimateOptions {
                quantisation,
                ..options.clone()
            };
            let start = std::time::Instant::now();
            let estimate = estimate_level(level, method, &level_options, model, needed, timings);
            timings.add(&format!("pyramid level {k}"), start.elapsed());
            estimate.map(|e| (e.map, e.confidence))
        },
        reports,
    )
    .map(|(map, confidence)| Estimate {
        map: DefocusMap::from_radii(map),
        confidence,
    });
    if let Some(bar) = &options.progress {
        bar.finish_and_clear();
    }
    estimate
}

/// One image (a level of the pyramid) at its own scale, radii 0.5–6 px. Photographs of more
/// than [`tiling::TILE_ABOVE_PIXELS`] run the RTF and edge methods in overlapping tiles
/// (bounded memory; see [`tiling`]), skipping tiles where `needed` marks no pixel; the ML
/// methods stream by themselves and are never tiled.
fn estimate_level(
    image: &Plane,
    method: Method,
    options: &EstimateOptions,
    model: Option<&crate::rtf::Model>,
    needed: Option<&Plane>,
    timings: &mut Timings,
) -> Result<Planes> {
    // The edge propagation's grid for this level's size.
    let grid = options.pyramid.edge_grid;
    let halvings =
        |cfg: &crate::edge::EdgeConfig| grid.halvings(image.len(), cfg.propagation_halvings);
    let level_options;
    let options = if halvings(&options.edge) == options.edge.propagation_halvings {
        options
    } else {
        let mut o = options.clone();
        o.edge.propagation_halvings = halvings(&options.edge);
        level_options = o;
        &level_options
    };
    let level_model;
    let model = match model {
        Some(m) if halvings(&m.config.edge) != m.config.edge.propagation_halvings => {
            let mut m = m.clone();
            m.config.edge.propagation_halvings = halvings(&m.config.edge);
            level_model = m;
            Some(&level_model)
        }
        other => other,
    };
    let tiled =
        image.len() > tiling::TILE_ABOVE_PIXELS && !matches!(method, Method::Ml | Method::Ml1);
    let advance = |pixels: usize| {
        if let Some(bar) = &options.progress {
            bar.inc(pixels as u64);
        }
    };
    if !tiled {
        let map = estimate_whole(image, None, method, options, model, timings);
        advance(image.len());
        return map;
    }
    // Every tile must see the noise level of the whole photograph, not its own.
    let quant = options.quantisation.as_ref();
    let fixed_noise = |cfg: &LikelihoodConfig, timings: &mut Timings| {
        timings.time("noise estimate", || {
            likelihood::with_measured_noise(image, cfg, quant)
        })
    };
    let tile_model = match model {
        Some(m) if method.needs_model() => {
            let mut m = m.clone();
            m.config.likelihood = fixed_noise(&m.config.likelihood, timings);
            Some(m)
        }
        _ => None,
    };
    let tile_options = EstimateOptions {
        likelihood: fixed_noise(&options.likelihood, timings),
        ..options.clone()
    };
    // Tiles solving the edge propagation on the full grid need four times its memory.
    let full_edge_grid = match method {
        Method::Rtf => false,
        Method::Full => model.is_some_and(|m| m.config.edge.propagation_halvings == 0),
        _ => options.edge.propagation_halvings == 0,
    };
    let core = if full_edge_grid {
        tiling::TILE_CORE_FULL_EDGE_GRID
    } else {
        tiling::TILE_CORE
    };
    let planes = tiling::estimate_tiled_planes_where(
        image,
        core,
        tiling::TILE_MARGIN,
        |tile| {
            let wanted = needed.is_none_or(|n| tile.core_of(n).data.iter().any(|&v| v > 0.0));
            if !wanted {
                advance(tile.core_w * tile.core_h);
            }
            wanted
        },
        |tile, outer| {
            // The model methods read their feature on a narrower margin than the edge maps.
            let within = method
                .needs_model()
                .then(|| tile.core_with_margin(tiling::FEATURE_MARGIN));
            let e = estimate_whole(
                outer,
                within,
                method,
                &tile_options,
                tile_model.as_ref().or(model),
                timings,
            )?;
            advance(tile.core_w * tile.core_h);
            let covered = within.unwrap_or_else(|| tile.core_with_margin(tiling::TILE_MARGIN));
            Ok((
                std::iter::once(e.map).chain(e.confidence).collect(),
                covered,
            ))
        },
    )?;
    let mut planes = planes.into_iter();
    Ok(Planes {
        map: planes.next().expect("a tiled estimate has its map"),
        confidence: planes.collect(),
    })
}

/// [`estimate`] on the whole image at once, with the confidence when asked; with `within`
/// (the model methods only), of that rectangle, its edge maps read on the whole image.
fn estimate_whole(
    image: &Plane,
    within: Option<Rect>,
    method: Method,
    options: &EstimateOptions,
    model: Option<&crate::rtf::Model>,
    timings: &mut Timings,
) -> Result<Planes> {
    debug_assert!(within.is_none() || method.needs_model());
    if options.confidence.is_empty() {
        return estimate_map(image, within, method, options, model, timings).map(|map| Planes {
            map,
            confidence: Vec::new(),
        });
    }
    let part = within.map(|r| image.crop_rect(r));
    let local = part.as_ref().unwrap_or(image);
    let mut cues = timings.time("confidence", || crate::confidence::Cues::of_image(local));
    let map = match method {
        Method::Rtf | Method::Full => {
            let model = model
                .ok_or_else(|| DmeError::Config(format!("method '{method}' needs a model")))?;
            check_size(local)?;
            let (base, spread) = crate::rtf::data::BaseInputs::compute_with_spread(
                image,
                within,
                true,
                &model.config,
                options.quantisation.as_ref(),
                timings,
            )?;
            let (map, _, precision) =
                timings.time("rtf", || model.predict_base_with_precision(&base));
            cues.spread = spread;
            cues.precision = Some(precision);
            cues.edges = crate::confidence::Cues::edge_disagreement(&base.edge);
            cues.ml = base.radii.first().cloned();
            map
        }
        Method::Ml | Method::Ml1 => {
            // The likelihood's spread planes only for the cues that read them.
            let parts = if options.confidence.iter().any(|c| c.needs_likelihood()) {
                likelihood::FeatureParts::All
            } else {
                likelihood::FeatureParts::RadiiOnly
            };
            let feature = ml_feature(image, method, options, parts, timings)?;
            cues.spread = feature.spread;
            feature
                .radii
                .into_iter()
                .next()
                .expect("feature has one channel")
        }
        _ => {
            let map = estimate_map(image, None, method, options, model, timings)?;
            // The edge methods have no likelihood of their own: read the two-orientation one
            // when a cue needs it.
            if options.confidence.iter().any(|c| c.needs_likelihood()) {
                let feature = ml_feature(
                    image,
                    Method::Ml,
                    options,
                    likelihood::FeatureParts::All,
                    timings,
                )?;
                cues.spread = feature.spread;
                cues.ml = feature.radii.into_iter().next();
            }
            map
        }
    };
    let confidence = timings.time("confidence", || {
        options
            .confidence
            .iter()
            .map(|&cue| cues.confidence(cue, &map))
            .collect()
    });
    Ok(Planes { map, confidence })
}

impl Planes {
    fn into_estimate(self) -> Estimate {
        Estimate {
            map: DefocusMap::from_radii(self.map),
            confidence: self.confidence,
        }
    }
}

fn check_size(image: &Plane) -> Result<()> {
    let min = likelihood::MIN_SIDE;
    if image.width < min || image.height < min {
        return Err(DmeError::ImageSize {
            width: image.width,
            height: image.height,
            message: format!("too small: the likelihood needs at least {min}×{min} pixels"),
        });
    }
    Ok(())
}

/// The likelihood feature an ML method reads (its highest maximum only).
fn ml_feature(
    image: &Plane,
    method: Method,
    options: &EstimateOptions,
    parts: likelihood::FeatureParts,
    timings: &mut Timings,
) -> Result<likelihood::Feature> {
    let mut cfg = options.likelihood.clone();
    if method == Method::Ml1 {
        cfg.orientations = likelihood::Orientations::One;
    }
    cfg.k = 1;
    cfg.parts = parts;
    likelihood::compute_feature_rounded(image, &cfg, options.quantisation.as_ref(), timings)
}

/// The map alone.
fn estimate_map(
    image: &Plane,
    within: Option<Rect>,
    method: Method,
    options: &EstimateOptions,
    model: Option<&crate::rtf::Model>,
    timings: &mut Timings,
) -> Result<Plane> {
    match method {
        Method::Ml | Method::Ml1 => Ok(ml_feature(
            image,
            method,
            options,
            likelihood::FeatureParts::RadiiOnly,
            timings,
        )?
        .radii
        .into_iter()
        .next()
        .expect("feature has one channel")),
        Method::ZhuoSim | Method::VarianceRatio | Method::Structure => {
            let quant = options.quantisation.as_ref();
            let noise = options.edge.subtract_noise.then(|| {
                timings.time("noise estimate", || {
                    crate::edge::EdgeNoise::of(image, &options.likelihood, quant)
                })
            });
            let estimator = match method {
                Method::ZhuoSim => crate::edge::zhuo_sim,
                Method::VarianceRatio => crate::edge::variance_ratio,
                _ => crate::edge::structure_guided,
            };
            Ok(timings.time(&method.to_string(), || {
                estimator(image, noise.as_ref(), &options.edge)
            }))
        }
        Method::Rtf | Method::Full => {
            let model = model
                .ok_or_else(|| DmeError::Config(format!("method '{method}' needs a model")))?;
            model
                .estimate_within(image, within, options.quantisation.as_ref(), timings)
                .map(|(map, _)| map)
        }
    }
}

//! Run methods over a dataset split and collect per-image errors and timings.

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use super::metrics::{map_errors, mean_std, radius_bins, RadiusBins};
use crate::dataset::{Dataset, Entry};
use crate::error::{DmeError, Result};
use crate::pipeline::{estimate_with_confidence, Estimate, EstimateOptions, Method};
use crate::rtf::Model;
use crate::timings::Timings;

/// The RTF models the `rtf` and `full` methods run with.
#[derive(Clone, Debug, Default)]
pub struct Models {
    pub rtf: Option<Model>,
    pub full: Option<Model>,
}

impl Models {
    pub fn get(&self, method: Method) -> Option<&Model> {
        match method {
            Method::Rtf => self.rtf.as_ref(),
            Method::Full => self.full.as_ref(),
            _ => None,
        }
    }

    /// Whether `method` can run: it needs no model, or its model is present.
    pub fn available(&self, method: Method) -> bool {
        !method.needs_model() || self.get(method).is_some()
    }
}

/// One method on one image.
#[derive(Clone, Debug, Serialize)]
pub struct MethodRun {
    pub method: Method,
    pub mae: f64,
    pub mse: f64,
    /// Wall-clock seconds of `estimate` (image loading excluded).
    pub seconds: f64,
    /// Error sums per true-radius bin (pooled into [`EvalReport::by_radius`]).
    #[serde(skip)]
    pub by_radius: RadiusBins,
    /// How well each confidence predicts the error, in the order of
    /// [`EvalReport::confidence`].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sparsification: Vec<Sparsification>,
}

/// The sparsification curve of one confidence (one image, or the mean over images):
/// MAE of the most confident share x of the pixels, x of
/// [`crate::confidence::SPARSIFICATION_FRACTIONS`]; the oracle's (pixels by their true error);
/// and the area between them (AUSE, px).
#[derive(Clone, Debug, Serialize)]
pub struct Sparsification {
    pub curve: Vec<f64>,
    pub oracle: Vec<f64>,
    pub ause: f64,
}

impl Sparsification {
    /// The curve of `confidence` for `map` against `truth`.
    pub fn of(
        map: &crate::plane::Plane,
        truth: &crate::plane::Plane,
        confidence: &crate::plane::Plane,
    ) -> Sparsification {
        let errors: Vec<f32> = map
            .data
            .iter()
            .zip(&truth.data)
            .map(|(e, t)| (e - t).abs())
            .collect();
        let curve = crate::confidence::sparsification(&errors, &confidence.data);
        let oracle = crate::confidence::oracle_curve(&errors);
        let ause = crate::confidence::ause(&curve, &oracle);
        Sparsification {
            curve,
            oracle,
            ause,
        }
    }

    /// The mean of every value over several curves (`None` when there are none).
    pub fn mean<'a>(items: impl Iterator<Item = &'a Sparsification>) -> Option<Sparsification> {
        let items: Vec<&Sparsification> = items.collect();
        let first = items.first()?;
        let n = items.len() as f64;
        let avg = |f: &dyn Fn(&Sparsification) -> &Vec<f64>| -> Vec<f64> {
            (0..f(first).len())
                .map(|i| items.iter().map(|s| f(s)[i]).sum::<f64>() / n)
                .collect()
        };
        Some(Sparsification {
            curve: avg(&|s| &s.curve),
            oracle: avg(&|s| &s.oracle),
            ause: items.iter().map(|s| s.ause).sum::<f64>() / n,
        })
    }

    /// MAE of the most confident half over the MAE of every pixel.
    pub fn half_ratio(&self) -> f64 {
        self.curve[4] / self.curve[9]
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct ImageResult {
    pub id: String,
    pub kind: String,
    /// What the camera did to it ("clean", "noise", "jpeg", "noise+jpeg"), for sets made in
    /// linear light.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub condition: Option<String>,
    /// In the order of [`EvalReport::methods`].
    pub runs: Vec<MethodRun>,
}

/// The paper's Table 5 row of one method, plus its mean time per image.
#[derive(Clone, Debug, Serialize)]
pub struct MethodSummary {
    pub method: Method,
    pub paper_name: String,
    pub images: usize,
    pub mae_mean: f64,
    pub mae_std: f64,
    pub mse_mean: f64,
    pub mse_std: f64,
    pub seconds_mean: f64,
    /// Each confidence's sparsification curve, averaged over the images.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sparsification: Vec<Sparsification>,
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Dataset folder and manifest name.
    pub dataset: String,
    pub name: String,
    /// Split evaluated ("all" for every entry).
    pub split: String,
    pub methods: Vec<Method>,
    /// Likelihood settings used by the ML methods (RTF models carry their own).
    pub likelihood: crate::likelihood::LikelihoodConfig,
    /// The cues of the confidences whose sparsification is reported.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub confidence: Vec<crate::confidence::Cue>,
    pub images: Vec<ImageResult>,
    pub summary: Vec<MethodSummary>,
    /// Mean errors per image kind (uniform, piecewise, …), kinds in first-seen order.
    pub by_kind: Vec<KindSummary>,
    /// Mean errors per camera condition (clean, noise, jpeg, noise+jpeg), for sets made in
    /// linear light; in that order.
    pub by_condition: Vec<KindSummary>,
    /// Errors per bin of the true radius, pooled over every pixel of the split.
    pub by_radius: Vec<RadiusSummary>,
}

/// Pixel-pooled errors of every method on the pixels whose true radius lies in one bin.
#[derive(Clone, Debug, Serialize)]
pub struct RadiusSummary {
    /// The bin's range of true radii, e.g. "1–2".
    pub bin: String,
    /// Share of the split's pixels in the bin.
    pub share: f64,
    /// In the order of [`EvalReport::methods`]; NaN when the bin is empty.
    pub mae: Vec<f64>,
    /// Mean signed error, estimate − truth.
    pub bias: Vec<f64>,
    pub mse: Vec<f64>,
}

fn radius_summaries(images: &[ImageResult], methods: usize) -> Vec<RadiusSummary> {
    let pooled: Vec<RadiusBins> = (0..methods)
        .map(|j| {
            let mut bins = RadiusBins::default();
            for im in images {
                bins.add(&im.runs[j].by_radius);
            }
            bins
        })
        .collect();
    let Some(first) = pooled.first() else {
        return Vec::new();
    };
    (0..first.pixels.len())
        .filter(|&k| first.pixels[k] > 0)
        .map(|k| {
            let stats: Vec<_> = pooled.iter().map(|b| b.stats(k)).collect();
            RadiusSummary {
                bin: RadiusBins::label(k),
                share: stats[0].0,
                mae: stats.iter().map(|s| s.1).collect(),
                bias: stats.iter().map(|s| s.2).collect(),
                mse: stats.iter().map(|s| s.3).collect(),
            }
        })
        .collect()
}

/// Mean MAE and MSE of every method over the images of one kind.
#[derive(Clone, Debug, Serialize)]
pub struct KindSummary {
    pub kind: String,
    pub images: usize,
    /// In the order of [`EvalReport::methods`].
    pub mae_mean: Vec<f64>,
    pub mse_mean: Vec<f64>,
}

/// Mean errors of the images in each group `key` puts them in (images with no group are left
/// out), groups in first-seen order but for the camera conditions, which keep their own.
fn group_summaries(
    images: &[ImageResult],
    methods: usize,
    key: impl Fn(&ImageResult) -> Option<&str>,
) -> Vec<KindSummary> {
    let mut groups: Vec<&str> = Vec::new();
    for im in images {
        if let Some(k) = key(im) {
            if !groups.contains(&k) {
                groups.push(k);
            }
        }
    }
    const CONDITIONS: [&str; 4] = ["clean", "noise", "jpeg", "noise+jpeg"];
    groups.sort_by_key(|g| CONDITIONS.iter().position(|c| c == g).unwrap_or(0));
    groups
        .into_iter()
        .map(|group| {
            let members: Vec<&ImageResult> =
                images.iter().filter(|im| key(im) == Some(group)).collect();
            let mean = |j: usize, f: fn(&MethodRun) -> f64| {
                mean_std(&members.iter().map(|im| f(&im.runs[j])).collect::<Vec<_>>()).0
            };
            KindSummary {
                kind: group.to_string(),
                images: members.len(),
                mae_mean: (0..methods).map(|j| mean(j, |r| r.mae)).collect(),
                mse_mean: (0..methods).map(|j| mean(j, |r| r.mse)).collect(),
            }
        })
        .collect()
}

/// Evaluate `methods` on the entries of `split` (`None` = all). Images run in parallel; the
/// result is in manifest order whatever the thread count.
pub fn evaluate(
    dataset: &Dataset,
    split: Option<&str>,
    methods: &[Method],
    options: &EstimateOptions,
    models: &Models,
    progress: bool,
) -> Result<EvalReport> {
    if methods.is_empty() {
        return Err(DmeError::Config("no methods to evaluate".into()));
    }
    if let Some(m) = methods.iter().find(|m| !models.available(**m)) {
        return Err(DmeError::Config(format!(
            "method '{m}' needs a trained model, and none was given or shipped"
        )));
    }
    let entries: Vec<&Entry> = dataset.split(split).collect();
    if entries.is_empty() {
        let mut splits: Vec<&str> = dataset
            .manifest
            .entries
            .iter()
            .map(|e| e.split.as_str())
            .collect();
        splits.sort();
        splits.dedup();
        return Err(DmeError::dataset(
            dataset.dir.join(crate::dataset::manifest::MANIFEST_FILE),
            format!(
                "no images in split '{}' (splits present: {})",
                split.unwrap_or("all"),
                if splits.is_empty() {
                    "none".to_string()
                } else {
                    splits.join(", ")
                }
            ),
        ));
    }
    let bar = crate::dataset::synthetic::progress_bar(progress, entries.len() as u64, "eval");
    let images: Vec<ImageResult> = entries
        .par_iter()
        .map(|e| {
            let r = evaluate_image(dataset, e, methods, options, models);
            bar.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let summary = methods
        .iter()
        .enumerate()
        .map(|(j, &method)| {
            let col = |f: fn(&MethodRun) -> f64| -> Vec<f64> {
                images.iter().map(|im| f(&im.runs[j])).collect()
            };
            let (mae_mean, mae_std) = mean_std(&col(|r| r.mae));
            let (mse_mean, mse_std) = mean_std(&col(|r| r.mse));
            let (seconds_mean, _) = mean_std(&col(|r| r.seconds));
            MethodSummary {
                method,
                paper_name: method.paper_name().to_string(),
                images: images.len(),
                mae_mean,
                mae_std,
                mse_mean,
                mse_std,
                seconds_mean,
                sparsification: (0..options.confidence.len())
                    .filter_map(|c| {
                        Sparsification::mean(
                            images
                                .iter()
                                .filter_map(|im| im.runs[j].sparsification.get(c)),
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    Ok(EvalReport {
        dataset: dataset.dir.display().to_string(),
        name: dataset.manifest.name.clone(),
        split: split.unwrap_or("all").to_string(),
        methods: methods.to_vec(),
        likelihood: options.likelihood.clone(),
        confidence: options.confidence.clone(),
        by_kind: group_summaries(&images, methods.len(), |im| Some(im.kind.as_str())),
        by_condition: group_summaries(&images, methods.len(), |im| im.condition.as_deref()),
        by_radius: radius_summaries(&images, methods.len()),
        images,
        summary,
    })
}

fn evaluate_image(
    dataset: &Dataset,
    entry: &Entry,
    methods: &[Method],
    options: &EstimateOptions,
    models: &Models,
) -> Result<ImageResult> {
    let image_path = dataset.image_path(entry);
    let (image, quantisation) =
        crate::imageio::load_for_estimate(&image_path, &dataset.input_transfer())?;
    let options = &EstimateOptions {
        quantisation,
        ..options.clone()
    };
    let truth = dataset.ground_truth(entry)?;
    let gt_path = dataset.dir.join(&entry.ground_truth);
    if !truth.same_size(&image) {
        return Err(DmeError::dataset(
            &gt_path,
            format!(
                "ground truth is {}×{} but image {} is {}×{}",
                truth.width, truth.height, entry.image, image.width, image.height
            ),
        ));
    }
    let runs = methods
        .iter()
        .map(|&method| {
            let mut timings = Timings::default();
            let start = Instant::now();
            let Estimate { map, confidence } = estimate_with_confidence(
                &image,
                method,
                options,
                models.get(method),
                &mut timings,
                &mut Vec::new(),
            )
            .map_err(|e| method_error(&image_path, method, e))?;
            let map = map.into_radii();
            let seconds = start.elapsed().as_secs_f64();
            let err = map_errors(&map, &truth).map_err(|e| method_error(&image_path, method, e))?;
            Ok(MethodRun {
                method,
                mae: err.mae,
                mse: err.mse,
                seconds,
                by_radius: radius_bins(&map, &truth),
                sparsification: confidence
                    .iter()
                    .map(|c| Sparsification::of(&map, &truth, c))
                    .collect(),
            })
        })
        .collect::<Result<_>>()?;
    Ok(ImageResult {
        id: entry.id.clone(),
        kind: entry.kind.clone(),
        condition: entry.condition.clone(),
        runs,
    })
}

fn method_error(image: &Path, method: Method, e: DmeError) -> DmeError {
    DmeError::input(image, format!("method '{method}': {e}")).with_source(e)
}

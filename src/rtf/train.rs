//! Training a stacked RTF (docs/DESIGN.md §5): per stage, trees grown one level per round for
//! every factor type, leaves optimised by projected L-BFGS on the loss-specific MSE before every
//! growth, the depth picked on a validation split; stages chained by k-fold cross-fitting so
//! no stage learns from predictions on its own training images.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{RtfConfig, TrainConfig};
use super::data::{basis_map_count, stage_inputs, BaseInputs, StageInputs};
use super::factors::{project_leaf, FactorLayout};
use super::lbfgs;
use super::objective::{evaluate, gradient_at_stored_solution, ImageState};
use super::split::{apply_splits, best_splits, mix, SplitSettings};
use super::tree::Tree;
use super::{Model, Stage};
use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// One training (or validation) image: its precomputed inputs and ground truth.
#[derive(Clone, Debug)]
pub struct TrainSample {
    pub id: String,
    pub base: BaseInputs,
    pub ground_truth: Plane,
}

/// Reported after every round (for a progress bar).
#[derive(Clone, Debug)]
pub struct TrainEvent {
    pub stage: usize,
    /// `Some(f)` while training the cross-fitting model that leaves out fold f.
    pub fold: Option<usize>,
    pub round: usize,
    pub rounds: usize,
    pub train_loss: f64,
    pub val_loss: Option<f64>,
    pub leaves: usize,
    pub cg_max_iterations: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    pub round: usize,
    pub train_loss: f64,
    pub val_loss: Option<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    pub history: Vec<RoundRecord>,
    /// Tree depth kept (the validation optimum).
    pub depth_used: usize,
    pub train_loss: f64,
    pub val_loss: Option<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    pub stages: Vec<StageReport>,
    pub train_images: usize,
    pub val_images: usize,
    pub train_pixels: usize,
}

/// Train a stacked RTF on `train`, choosing tree depths on `val` (may be empty: then the
/// deepest trees are kept).
pub fn train(
    cfg: &RtfConfig,
    train: Vec<TrainSample>,
    val: Vec<TrainSample>,
    progress: &mut dyn FnMut(&TrainEvent),
) -> Result<(Model, TrainReport)> {
    train_stages(cfg, &[], train, val, progress)
}

/// Stack new stages on a trained model, up to `cfg.stages`, with `cfg` the model's own
/// configuration (only its `stages` and training settings may differ).
///
/// The given stages are not retrained: their predictions on `train` feed the first new stage
/// directly, with no cross-fitting. That is honest only if `train` holds none of the images
/// they were trained on — a fresh dataset (`dme synth` with another seed) — and it costs one
/// stage's training instead of a whole stack's.
pub fn train_on_top(
    base: &Model,
    cfg: &RtfConfig,
    train: Vec<TrainSample>,
    val: Vec<TrainSample>,
    progress: &mut dyn FnMut(&TrainEvent),
) -> Result<(Model, TrainReport)> {
    // New stages may read the noise channels where the given ones do not.
    let noise_from_new_stages = base.config.channels.noise_from_stage.is_none()
        && cfg
            .channels
            .noise_from_stage
            .is_some_and(|s| s >= base.stages.len());
    let same = RtfConfig {
        stages: base.config.stages,
        train: base.config.train.clone(),
        channels: crate::rtf::ChannelConfig {
            noise_from_stage: if noise_from_new_stages {
                None
            } else {
                cfg.channels.noise_from_stage
            },
            ..cfg.channels.clone()
        },
        ..cfg.clone()
    };
    if same != base.config {
        return Err(DmeError::Config(
            "stacking on a model needs the model's own configuration (feature, basis, \
             connectivity); only the stage count, the training settings and the new stages' \
             noise channels may change"
                .into(),
        ));
    }
    if cfg.stages <= base.stages.len() {
        return Err(DmeError::Config(format!(
            "the model already has {} stage(s): ask for more (--stages {})",
            base.stages.len(),
            base.stages.len() + 1
        )));
    }
    train_stages(cfg, &base.stages, train, val, progress)
}

/// Train stages `given.len()..cfg.stages` on top of the `given` ones.
fn train_stages(
    cfg: &RtfConfig,
    given: &[Stage],
    mut train: Vec<TrainSample>,
    mut val: Vec<TrainSample>,
    progress: &mut dyn FnMut(&TrainEvent),
) -> Result<(Model, TrainReport)> {
    cfg.validate()?;
    if train.is_empty() {
        return Err(DmeError::Config("training needs at least one image".into()));
    }
    for s in train.iter().chain(&val) {
        check_sample(cfg, s)?;
    }
    let mut prev_train: Vec<Option<Plane>> = vec![None; train.len()];
    let mut prev_val: Vec<Option<Plane>> = vec![None; val.len()];
    let mut stages = Vec::new();
    let mut report = TrainReport {
        train_images: train.len(),
        val_images: val.len(),
        train_pixels: train.iter().map(|s| s.ground_truth.len()).sum(),
        ..TrainReport::default()
    };
    let folds = cfg.train.folds;
    for m in 0..cfg.stages {
        let last = m + 1 == cfg.stages;
        // A stage's inputs are copies of the images' planes. The last stage takes them image by
        // image and frees each image's own as it goes (nothing reads them after it), so the
        // training never holds both in full.
        let inputs_of = |set: &mut Vec<TrainSample>, prev: &[Option<Plane>]| {
            let one =
                |s: &TrainSample, p: &Option<Plane>| stage_inputs(&s.base, m, p.as_ref(), cfg);
            if last {
                std::mem::take(set)
                    .into_iter()
                    .zip(prev)
                    .map(|(s, p)| (one(&s, p), s.ground_truth.data))
                    .collect::<Vec<_>>()
            } else {
                set.iter()
                    .zip(prev)
                    .map(|(s, p)| (one(s, p), s.ground_truth.data.clone()))
                    .collect()
            }
        };
        let tr: Vec<(StageInputs, Vec<f32>)> = inputs_of(&mut train, &prev_train);
        let va: Vec<(StageInputs, Vec<f32>)> = inputs_of(&mut val, &prev_val);
        if let Some(stage) = given.get(m) {
            // A given stage: its predictions are out-of-sample on this dataset (see
            // `train_on_top`), so they feed the next stage as they are.
            let predict_all = |set: &[(StageInputs, Vec<f32>)]| -> Vec<Option<Plane>> {
                set.par_iter()
                    .map(|(inp, _)| Some(stage.predict(cfg, m, inp).0))
                    .collect()
            };
            prev_train = predict_all(&tr);
            prev_val = predict_all(&va);
            let rep = StageReport {
                history: Vec::new(),
                depth_used: stage.trees.iter().map(|t| t.depth()).max().unwrap_or(0),
                train_loss: mean_squared_error(&prev_train, &tr),
                val_loss: (!va.is_empty()).then(|| mean_squared_error(&prev_val, &va)),
            };
            stages.push(stage.clone());
            report.stages.push(rep);
            continue;
        }
        let (stage, rep) = train_stage(cfg, m, None, tr, va, progress);
        if !last {
            // The inputs again, for the cross-fitting models and the next stage's channel.
            let tr = inputs_of(&mut train, &prev_train);
            let va = inputs_of(&mut val, &prev_val);
            if folds >= 2 && train.len() >= 2 * folds {
                // The cross-fitting models stand in for this stage on images it has not
                // seen: grown to the depth validation chose for it, with no validation of
                // their own (it would pick that depth again, at the cost of the deeper
                // rounds and the polish).
                let fold_cfg = RtfConfig {
                    train: TrainConfig {
                        depth: rep.depth_used,
                        ..cfg.train.clone()
                    },
                    ..cfg.clone()
                };
                for f in 0..folds {
                    let inside: Vec<_> = tr
                        .iter()
                        .enumerate()
                        .filter(|(i, _)| i % folds != f)
                        .map(|(_, x)| x.clone())
                        .collect();
                    let (fold_stage, _) =
                        train_stage(&fold_cfg, m, Some(f), inside, Vec::new(), progress);
                    let preds: Vec<(usize, Plane)> = tr
                        .par_iter()
                        .enumerate()
                        .filter(|(i, _)| i % folds == f)
                        .map(|(i, (inp, _))| (i, fold_stage.predict(cfg, m, inp).0))
                        .collect();
                    for (i, p) in preds {
                        prev_train[i] = Some(p);
                    }
                }
            } else {
                // docs/DESIGN.md §5: in-sample predictions make later stages overfit.
                prev_train = tr
                    .par_iter()
                    .map(|(inp, _)| Some(stage.predict(cfg, m, inp).0))
                    .collect();
            }
            prev_val = va
                .par_iter()
                .map(|(inp, _)| Some(stage.predict(cfg, m, inp).0))
                .collect();
        }
        stages.push(stage);
        report.stages.push(rep);
    }
    Ok((
        Model {
            config: cfg.clone(),
            stages,
        },
        report,
    ))
}

/// Pixel-weighted MSE of predictions against the ground truths of `set`.
fn mean_squared_error(predictions: &[Option<Plane>], set: &[(StageInputs, Vec<f32>)]) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for (p, (_, gt)) in predictions.iter().zip(set) {
        let p = p.as_ref().expect("a prediction per image");
        sum += p
            .data
            .iter()
            .zip(gt)
            .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
            .sum::<f64>();
        count += gt.len();
    }
    sum / count.max(1) as f64
}

fn check_sample(cfg: &RtfConfig, s: &TrainSample) -> Result<()> {
    let (w, h) = (s.ground_truth.width, s.ground_truth.height);
    let bad = |m: String| Err(DmeError::Config(format!("training image '{}': {m}", s.id)));
    if s.base.radii.len() != cfg.likelihood.k {
        return bad(format!(
            "{} feature channels, the configuration has K = {}",
            s.base.radii.len(),
            cfg.likelihood.k
        ));
    }
    if cfg.channels.rel_loglik && s.base.rel_loglik.len() != cfg.likelihood.k {
        return bad("relative log-likelihood channels missing".into());
    }
    if cfg.channels.local_stats && s.base.stats.len() != 2 {
        return bad("local statistics missing".into());
    }
    if cfg.basis.uses_edges() && s.base.edge.len() != 3 {
        return bad("edge basis maps missing".into());
    }
    if cfg.channels.noise_from_stage.is_some() && s.base.noise.len() != 2 {
        return bad("noise channels missing".into());
    }
    let all = s
        .base
        .radii
        .iter()
        .chain(&s.base.rel_loglik)
        .chain(&s.base.stats)
        .chain(&s.base.edge)
        .chain(&s.base.noise);
    if w < 2 || h < 2 || all.clone().any(|p| p.width != w || p.height != h) {
        return bad(format!("inputs do not match the {w}×{h} ground truth"));
    }
    if s.ground_truth.data.iter().any(|v| !v.is_finite()) {
        return bad("non-finite ground truth".into());
    }
    Ok(())
}

fn flatten(trees: &[Tree]) -> Vec<f64> {
    trees
        .iter()
        .flat_map(|t| t.params.iter().map(|&v| v as f64))
        .collect()
}

fn unflatten(x: &[f64], trees: &[Tree]) -> Vec<Vec<f32>> {
    let mut pos = 0;
    trees
        .iter()
        .map(|t| {
            let n = t.params.len();
            let v = x[pos..pos + n].iter().map(|&v| v as f32).collect();
            pos += n;
            v
        })
        .collect()
}

fn project_all(x: &mut [f64], trees: &[Tree], lo: f32, hi: f32) {
    let mut pos = 0;
    for (t, tree) in trees.iter().enumerate() {
        let pd = tree.param_dim;
        for _ in 0..tree.leaves() {
            let mut leaf: Vec<f32> = x[pos..pos + pd].iter().map(|&v| v as f32).collect();
            project_leaf(&mut leaf, t == 0, lo, hi);
            for (xi, v) in x[pos..pos + pd].iter_mut().zip(leaf) {
                *xi = v as f64;
            }
            pos += pd;
        }
    }
}

/// Optimise all leaf parameters of `trees` on `images` (warm-started projected L-BFGS).
fn optimise_leaves(
    cfg: &RtfConfig,
    layout: &FactorLayout,
    trees: &mut [Tree],
    images: &mut [ImageState],
    iterations: usize,
    start: Option<(f64, Vec<f64>)>,
) {
    let mut x = flatten(trees);
    let tol = cfg.train.cg_tolerance;
    let maxit = cfg.cg_max_iterations;
    let shape: Vec<Tree> = trees.to_vec();
    lbfgs::minimize(
        &mut x,
        iterations,
        cfg.train.lbfgs_memory,
        start,
        |x| {
            let params = unflatten(x, &shape);
            let ev = evaluate(images, layout, &params, tol, maxit, true);
            let g: Vec<f64> = ev.gradient.unwrap().into_iter().flatten().collect();
            (ev.loss, g)
        },
        |x| project_all(x, &shape, cfg.lambda_min, cfg.lambda_max),
    );
    for (tree, p) in trees.iter_mut().zip(unflatten(&x, &shape)) {
        tree.params = p;
    }
}

/// Train one stage (or, with `fold`, one cross-fitting model of a stage).
fn train_stage(
    cfg: &RtfConfig,
    stage: usize,
    fold: Option<usize>,
    train: Vec<(StageInputs, Vec<f32>)>,
    val: Vec<(StageInputs, Vec<f32>)>,
    progress: &mut dyn FnMut(&TrainEvent),
) -> (Stage, StageReport) {
    let layout = FactorLayout::new(cfg.connectivity, basis_map_count(cfg, stage));
    let total: usize = train.iter().map(|(_, g)| g.len()).sum();
    let mean = (train
        .iter()
        .flat_map(|(_, g)| g.iter())
        .map(|&v| v as f64)
        .sum::<f64>()
        / total as f64) as f32;
    let mut trees: Vec<Tree> = (0..layout.types())
        .map(|t| {
            let mut p = layout.initial_params(t, mean, cfg.lambda_min);
            project_leaf(&mut p, t == 0, cfg.lambda_min, cfg.lambda_max);
            Tree::new(p)
        })
        .collect();
    let channels = train[0].0.channels.len();
    let mut tr: Vec<ImageState> = train
        .into_iter()
        .map(|(i, g)| ImageState::new(i, g, &trees))
        .collect();
    let mut va: Vec<ImageState> = val
        .into_iter()
        .map(|(i, g)| ImageState::new(i, g, &trees))
        .collect();
    let depth = cfg.train.depth;
    let tol = cfg.cg_tolerance;
    let maxit = cfg.cg_max_iterations;
    let mut report = StageReport::default();
    let mut best: Option<(f64, Vec<Tree>, usize, f64)> = None;
    let stage_seed =
        mix(mix(cfg.train.seed) ^ (stage as u64) << 8 ^ fold.map_or(0, |f| f as u64 + 1));
    // The objective where the last round ended, after its growth step (see
    // `gradient_at_stored_solution`): the next round's L-BFGS starts from it without a solve.
    let mut start: Option<(f64, Vec<f64>)> = None;
    for round in 0..=depth {
        let iters = if round == depth {
            cfg.train.lbfgs_final_iterations
        } else {
            cfg.train.lbfgs_iterations
        };
        optimise_leaves(cfg, &layout, &mut trees, &mut tr, iters, start.take());
        let params: Vec<Vec<f32>> = trees.iter().map(|t| t.params.clone()).collect();
        // A tight solve: the reported loss, and μ, λ for the split statistics.
        let ev = evaluate(&mut tr, &layout, &params, tol, maxit, true);
        let val_loss =
            (!va.is_empty()).then(|| evaluate(&mut va, &layout, &params, tol, maxit, false).loss);
        report.history.push(RoundRecord {
            round,
            train_loss: ev.loss,
            val_loss,
        });
        progress(&TrainEvent {
            stage,
            fold,
            round,
            rounds: depth,
            train_loss: ev.loss,
            val_loss,
            leaves: trees.iter().map(|t| t.leaves()).sum(),
            cg_max_iterations: ev.cg_max_iterations,
        });
        let score = val_loss.unwrap_or(ev.loss);
        if best.as_ref().is_none_or(|(b, ..)| score < *b) {
            best = Some((score, trees.clone(), round, ev.loss));
        }
        if round == depth {
            break;
        }
        let settings = SplitSettings {
            seed: mix(stage_seed ^ round as u64),
            candidates: cfg.train.candidates,
            thresholds: cfg.train.thresholds,
            min_samples_unary: cfg.train.min_samples_unary,
            min_samples_pairwise: cfg.train.min_samples_pairwise,
            sample_rate: cfg.train.split_sample_rate,
            samples_per_leaf: cfg.train.split_samples_per_leaf,
            lambda_min: cfg.lambda_min,
            lambda_max: cfg.lambda_max,
            channels,
        };
        let splits: Vec<_> = (0..layout.types())
            .into_par_iter()
            .map(|t| best_splits(&tr, &layout, t, &trees[t], &settings))
            .collect();
        if splits.iter().all(|s| s.is_empty()) {
            break;
        }
        for (t, s) in splits.iter().enumerate() {
            apply_splits(&mut trees[t], t, s, &mut [&mut tr, &mut va]);
        }
        let params: Vec<Vec<f32>> = trees.iter().map(|t| t.params.clone()).collect();
        let g = gradient_at_stored_solution(&tr, &layout, &params);
        start = Some((ev.loss, g.into_iter().flatten().collect()));
    }
    let (best_score, best_trees, best_round, best_train) = best.expect("at least one round");
    let last_round = report.history.last().map_or(0, |r| r.round);
    let mut chosen = (best_trees, best_score, best_train);
    if best_round != last_round && !va.is_empty() {
        // Polish the validation optimum with the final iteration budget; keep it if it helps.
        let mut polished = chosen.0.clone();
        for st in tr.iter_mut().chain(va.iter_mut()) {
            st.leaves = super::tree::leaf_maps(&polished, &st.inputs.channels);
        }
        optimise_leaves(
            cfg,
            &layout,
            &mut polished,
            &mut tr,
            cfg.train.lbfgs_final_iterations,
            None,
        );
        let params: Vec<Vec<f32>> = polished.iter().map(|t| t.params.clone()).collect();
        let v = evaluate(&mut va, &layout, &params, tol, maxit, false).loss;
        if v < chosen.1 {
            let t = evaluate(&mut tr, &layout, &params, tol, maxit, false).loss;
            chosen = (polished, v, t);
        }
    }
    report.depth_used = chosen.0.iter().map(|t| t.depth()).max().unwrap_or(0);
    report.train_loss = chosen.2;
    report.val_loss = (!va.is_empty()).then_some(chosen.1);
    (Stage { trees: chosen.0 }, report)
}

//! Every tunable of the RTF (docs/DESIGN.md §5) as data: a model file carries the whole of it.

use serde::{Deserialize, Serialize};

use crate::edge::EdgeConfig;
use crate::error::{DmeError, Result};
use crate::likelihood::LikelihoodConfig;

/// The linear basis b of the factors (docs/DESIGN.md §4 "Basis layout").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BasisKind {
    /// b = \[1\]: the paper's L2oris + RTF_K.
    One,
    /// A continuous basis from the feature: unary [1, f1], pairwise [1, f1(p), f1(q)].
    Feature,
    /// The edge-based estimators: unary [1, e1, e2, e3], pairwise [1, e(p)…, e(q)…].
    Edge,
    /// Both: unary [1, f1, e1, e2, e3] (the feature keeps the data-efficiency of `Feature`, the
    /// edge maps add the discontinuities; measured better than `Edge` alone).
    FeatureEdge,
}

impl BasisKind {
    /// Whether the basis needs the three edge-based maps.
    pub fn uses_edges(self) -> bool {
        matches!(self, BasisKind::Edge | BasisKind::FeatureEdge)
    }
}

impl std::str::FromStr for BasisKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "none" | "one" => Ok(BasisKind::One),
            "feature" => Ok(BasisKind::Feature),
            "edge" => Ok(BasisKind::Edge),
            "feature-edge" => Ok(BasisKind::FeatureEdge),
            other => Err(format!(
                "unknown basis '{other}' (none, feature, edge or feature-edge)"
            )),
        }
    }
}

/// Which input channels the split tests may look at (the K feature radii always).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelConfig {
    /// The log-likelihoods of maxima 2…K relative to the first (a confidence).
    pub rel_loglik: bool,
    /// Local image statistics: log gradient energy and local contrast.
    pub local_stats: bool,
    /// The basis maps (edge estimators or feature basis) as split channels.
    pub basis_maps: bool,
    /// Window (odd) of the local statistics.
    pub stats_window: usize,
    /// From this stage on, two channels of the image's noise: the log noise variance the
    /// likelihood's window sees and the log ratio of the local gradient energy to it, so a
    /// stage can treat a noisy photograph unlike a clean one (docs/DESIGN.md §5). `None` in
    /// models trained without them; they come after every other channel, so the stages before
    /// keep theirs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_from_stage: Option<usize>,
}

impl ChannelConfig {
    /// Whether stage `stage` reads the noise channels.
    pub fn noise_at(&self, stage: usize) -> bool {
        self.noise_from_stage.is_some_and(|s| stage >= s)
    }
}

impl Default for ChannelConfig {
    fn default() -> Self {
        ChannelConfig {
            rel_loglik: true,
            local_stats: true,
            basis_maps: true,
            stats_window: 7,
            noise_from_stage: None,
        }
    }
}

/// Settings of training only (inference ignores them; kept in the file for provenance).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Maximum tree depth D_T; validation picks the depth actually used.
    pub depth: usize,
    /// Random candidate split tests per tree node and level.
    pub candidates: usize,
    /// Thresholds tried per candidate test (quantiles of the node's data).
    pub thresholds: usize,
    /// Fewest sampled pixels a node of a unary factor's tree splits.
    pub min_samples_unary: usize,
    /// Fewest sampled pixels a node of a pairwise factor's tree splits.
    pub min_samples_pairwise: usize,
    /// Fraction of pixels whose factors feed the split statistics.
    pub split_sample_rate: f32,
    /// Most of those samples one leaf's split search reads (0: all); larger leaves are thinned
    /// evenly (docs/DESIGN.md §5).
    pub split_samples_per_leaf: usize,
    /// L-BFGS iterations before each growth, and in the last round of a stage.
    pub lbfgs_iterations: usize,
    /// L-BFGS iterations after the last growth of a stage.
    pub lbfgs_final_iterations: usize,
    /// Correction pairs L-BFGS keeps.
    pub lbfgs_memory: usize,
    /// Relative CG tolerance while training (1e-4 keeps the gradient error ≈ 0.2 %,
    /// docs/DESIGN.md §5).
    pub cg_tolerance: f32,
    /// k of the k-fold cross-fitting between stages (< 2: stages see in-sample predictions).
    pub folds: usize,
    /// Fraction of training images held out for validation when the dataset has no `val`.
    pub validation_fraction: f32,
    /// Seed of every random choice (split candidates, sub-samples, folds).
    pub seed: u64,
}

/// The budget the shipped models were trained with (fixtures/models/README.md): reduced from
/// the paper's (docs/DESIGN.md §5, "Presets") so that hundreds of images train in under an
/// hour on a 2-core machine.
impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            depth: 9,
            candidates: 128,
            thresholds: 32,
            min_samples_unary: 16,
            min_samples_pairwise: 64,
            split_sample_rate: 0.03,
            split_samples_per_leaf: 0,
            lbfgs_iterations: 4,
            lbfgs_final_iterations: 15,
            lbfgs_memory: 10,
            cg_tolerance: 1e-4,
            folds: 2,
            validation_fraction: 0.1,
            seed: 1,
        }
    }
}

/// The full configuration of a stacked RTF.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtfConfig {
    /// The likelihood feature the model reads.
    pub likelihood: LikelihoodConfig,
    /// The edge-based estimators of its basis.
    pub edge: EdgeConfig,
    /// Pairwise connectivity window: 1 (unary only), 3, 5 or 7.
    pub connectivity: usize,
    /// The linear basis of the factors.
    pub basis: BasisKind,
    /// Add the previous stage's prediction to the basis maps of stages ≥ 2.
    pub basis_prev_stage: bool,
    /// What the split tests may read.
    pub channels: ChannelConfig,
    /// Stack depth D_S.
    pub stages: usize,
    /// Eigenvalue bounds of every Q.
    pub lambda_min: f32,
    /// Upper eigenvalue bound of every Q.
    pub lambda_max: f32,
    /// Relative CG tolerance and iteration cap at inference.
    pub cg_tolerance: f32,
    /// CG iteration cap at inference.
    pub cg_max_iterations: usize,
    /// How the model is (or was) trained.
    pub train: TrainConfig,
}

impl Default for RtfConfig {
    fn default() -> Self {
        Preset::Default.config()
    }
}

/// Named configurations (`dme train --preset`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// What ships: richer split channels, a continuous basis, depth from validation.
    Default,
    /// The paper's settings: K = 5 radii only, b = \[1\], D_S = 3, D_T = 10.
    Paper,
    /// For tests: shallow, few candidates, tight CG.
    Tiny,
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "default" => Ok(Preset::Default),
            "paper" => Ok(Preset::Paper),
            "tiny" => Ok(Preset::Tiny),
            other => Err(format!("unknown preset '{other}' (default, paper or tiny)")),
        }
    }
}

impl Preset {
    /// The configuration this preset names.
    pub fn config(self) -> RtfConfig {
        let base = RtfConfig {
            likelihood: LikelihoodConfig::default(),
            edge: EdgeConfig::default(),
            connectivity: 5,
            basis: BasisKind::Feature,
            basis_prev_stage: true,
            channels: ChannelConfig::default(),
            stages: 3,
            lambda_min: 1e-3,
            lambda_max: 1e3,
            cg_tolerance: 1e-6,
            cg_max_iterations: 2000,
            train: TrainConfig::default(),
        };
        match self {
            // One stage per run — a stage with k-fold cross-fitting costs (1 + k) times one
            // stage's training, and that time went to more training images — and the depth
            // picked by validation, up to 9. The shipped models stack a second such stage
            // trained on a fresh dataset (`dme train --on-top-of`, fixtures/models/README.md).
            Preset::Default => RtfConfig { stages: 1, ..base },
            // The paper's model (§4.1: D_S = 3, D_T = 10, K = 5 radii, b = [1]); the training
            // budget (L-BFGS iterations, split candidates) is ours — the paper gives none — and
            // sized so that 100 images train in about half an hour here.
            Preset::Paper => RtfConfig {
                stages: 3,
                train: TrainConfig {
                    depth: 10,
                    lbfgs_iterations: 2,
                    lbfgs_final_iterations: 15,
                    ..TrainConfig::default()
                },
                basis: BasisKind::One,
                basis_prev_stage: false,
                channels: ChannelConfig {
                    rel_loglik: false,
                    local_stats: false,
                    basis_maps: false,
                    ..ChannelConfig::default()
                },
                ..base
            },
            Preset::Tiny => RtfConfig {
                connectivity: 3,
                stages: 1,
                train: TrainConfig {
                    depth: 3,
                    candidates: 48,
                    thresholds: 16,
                    split_sample_rate: 1.0,
                    lbfgs_iterations: 15,
                    lbfgs_final_iterations: 30,
                    cg_tolerance: 1e-7,
                    folds: 2,
                    validation_fraction: 0.25,
                    ..TrainConfig::default()
                },
                ..base
            },
        }
    }
}

/// `value` within `lo..=hi`, or an error naming the configuration field and its range.
fn in_range<T: PartialOrd + std::fmt::Display>(field: &str, value: T, lo: T, hi: T) -> Result<()> {
    if value >= lo && value <= hi {
        Ok(())
    } else {
        Err(DmeError::Config(format!(
            "{field} = {value} is outside its range {lo}-{hi}"
        )))
    }
}

impl RtfConfig {
    /// Check every field against its documented range (docs/DESIGN.md §5), so that no model
    /// file or `--config` can make training or inference allocate or run without bound.
    pub fn validate(&self) -> Result<()> {
        if ![1, 3, 5, 7].contains(&self.connectivity) {
            return Err(DmeError::Config(format!(
                "connectivity {} (one of 1, 3, 5, 7)",
                self.connectivity
            )));
        }
        in_range("stages", self.stages, 1, 8)?;
        if !(self.lambda_min > 0.0 && self.lambda_min < self.lambda_max && self.lambda_max < 1e9) {
            return Err(DmeError::Config(format!(
                "eigenvalue bounds [{}, {}] must satisfy 0 < min < max < 1e9",
                self.lambda_min, self.lambda_max
            )));
        }
        self.likelihood.validate()?;
        self.validate_edge()?;
        in_range("cg_tolerance", self.cg_tolerance, 1e-12, 0.5)?;
        in_range("cg_max_iterations", self.cg_max_iterations, 1, 100_000)?;
        let stats = self.channels.stats_window;
        in_range("channels.stats_window", stats, 3, 51)?;
        if stats.is_multiple_of(2) {
            return Err(DmeError::Config(format!(
                "channels.stats_window = {stats} must be odd"
            )));
        }
        if let Some(s) = self.channels.noise_from_stage {
            if s >= self.stages {
                return Err(DmeError::Config(format!(
                    "channels.noise_from_stage = {s} must name one of the {} stages",
                    self.stages
                )));
            }
        }
        let t = &self.train;
        in_range("train.depth", t.depth, 0, 16)?;
        in_range("train.candidates", t.candidates, 1, 8192)?;
        in_range("train.thresholds", t.thresholds, 1, 1024)?;
        in_range("train.min_samples_unary", t.min_samples_unary, 1, 1 << 20)?;
        in_range(
            "train.min_samples_pairwise",
            t.min_samples_pairwise,
            1,
            1 << 20,
        )?;
        if !(t.split_sample_rate > 0.0 && t.split_sample_rate <= 1.0) {
            return Err(DmeError::Config(format!(
                "train.split_sample_rate = {} must be in (0, 1]",
                t.split_sample_rate
            )));
        }
        in_range("train.lbfgs_iterations", t.lbfgs_iterations, 0, 1000)?;
        in_range(
            "train.lbfgs_final_iterations",
            t.lbfgs_final_iterations,
            0,
            1000,
        )?;
        in_range("train.lbfgs_memory", t.lbfgs_memory, 1, 100)?;
        in_range("train.cg_tolerance", t.cg_tolerance, 1e-12, 0.5)?;
        in_range("train.folds", t.folds, 0, 10)?;
        in_range("train.validation_fraction", t.validation_fraction, 0.0, 0.5)?;
        Ok(())
    }

    fn validate_edge(&self) -> Result<()> {
        let e = &self.edge;
        let positive = [
            ("edge.gradient_sigma_small", e.gradient_sigma_small, 20.0),
            ("edge.gradient_sigma_large", e.gradient_sigma_large, 20.0),
            ("edge.canny_sigma", e.canny_sigma, 20.0),
            ("edge.canny_high_threshold", e.canny_high_threshold, 1.0),
            ("edge.canny_low_ratio", e.canny_low_ratio, 1.0),
            ("edge.sigma_max", e.sigma_max, 64.0),
            (
                "edge.bilateral_spatial_sigma",
                e.bilateral_spatial_sigma,
                50.0,
            ),
            ("edge.bilateral_range_sigma", e.bilateral_range_sigma, 10.0),
            (
                "edge.variance_derivative_sigma",
                e.variance_derivative_sigma,
                20.0,
            ),
            ("edge.variance_window_sigma", e.variance_window_sigma, 20.0),
            ("edge.tv_lambda", e.tv_lambda, 100.0),
            ("edge.matting_epsilon", e.matting_epsilon, 1.0),
            ("edge.matting_lambda", e.matting_lambda, 1e6),
            ("edge.solver_tolerance", e.solver_tolerance, 0.5),
            ("edge.no_edge_radius", e.no_edge_radius, 64.0),
        ];
        for (field, v, hi) in positive {
            if !(v > 0.0 && v <= hi) {
                return Err(DmeError::Config(format!(
                    "{field} = {v} must be in (0, {hi}]"
                )));
            }
        }
        in_range("edge.ratio_min", e.ratio_min, 0.0, 100.0)?;
        in_range("edge.tv_iterations", e.tv_iterations, 0, 100_000)?;
        in_range("edge.propagation_halvings", e.propagation_halvings, 0, 4)?;
        in_range(
            "edge.solver_max_iterations",
            e.solver_max_iterations,
            1,
            1_000_000,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_preset_is_the_papers_model() {
        let p = Preset::Paper.config();
        assert_eq!((p.stages, p.train.depth, p.connectivity), (3, 10, 5));
        assert_eq!(p.basis, BasisKind::One);
        assert_eq!(p.likelihood.k, 5);
        assert!(!p.channels.rel_loglik && !p.channels.local_stats && !p.channels.basis_maps);
        assert!(!p.basis_prev_stage && p.train.folds >= 2);
        p.validate().unwrap();
    }

    #[test]
    fn the_default_preset_is_what_a_partial_json_config_extends() {
        // `--config` fills missing fields from the default preset, nested ones included.
        let cfg: RtfConfig = serde_json::from_str(r#"{"train": {"depth": 4}}"#).unwrap();
        let mut want = Preset::Default.config();
        want.train.depth = 4;
        assert_eq!(cfg, want);
    }

    #[test]
    fn noise_channels_start_at_an_existing_stage_and_stay_out_of_older_headers() {
        let mut cfg = Preset::Default.config();
        cfg.stages = 2;
        assert!(!serde_json::to_string(&cfg)
            .unwrap()
            .contains("noise_from_stage"));
        cfg.channels.noise_from_stage = Some(1);
        cfg.validate().unwrap();
        assert!(!cfg.channels.noise_at(0) && cfg.channels.noise_at(1));
        cfg.channels.noise_from_stage = Some(2);
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("noise_from_stage = 2"), "{err}");
    }
}

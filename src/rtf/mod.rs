//! Regression Tree Field (docs/DESIGN.md §5; Jancsary et al. 2012; paper eq. 5–6): a Gaussian
//! CRF whose factor parameters come from regression trees over the likelihood feature, stacked
//! in stages, trained loss-specifically for MSE.
//!
//! Data flow: [`data`] (feature, statistics, basis → per-stage inputs) → [`tree`] (leaf of every
//! factor) → [`factors`] (A and l as a stencil) → [`solve`] (PCG) → map. Training lives in
//! [`train`] ([`objective`], [`lbfgs`], [`split`]); the file format in [`file`].

pub mod config;
#[allow(missing_docs)]
pub mod data;
#[allow(missing_docs)]
pub mod factors;
#[allow(missing_docs)]
pub mod file;
#[allow(missing_docs)]
pub mod lbfgs;
#[allow(missing_docs)]
pub mod objective;
#[allow(missing_docs)]
pub mod solve;
#[allow(missing_docs)]
pub mod split;
#[allow(missing_docs)]
pub mod train;
#[allow(missing_docs)]
pub mod tree;

use std::path::Path;

pub use config::{BasisKind, ChannelConfig, Preset, RtfConfig, TrainConfig};
pub use data::{BaseInputs, StageInputs};
pub use solve::SolveStats;
pub use train::{train, train_on_top, TrainEvent, TrainReport, TrainSample};
pub use tree::{Node, SplitTest, Tree};

use crate::error::{DmeError, Result};
use crate::plane::Plane;
use crate::timings::Timings;

/// Range every prediction is clamped to (docs/DESIGN.md §5: radii in [0.5, 6]).
pub const RADIUS_RANGE: (f32, f32) = (0.5, 6.0);

/// One stage of the stack: a tree (with its leaf parameters) per factor type.
#[derive(Clone, Debug, PartialEq)]
pub struct Stage {
    /// One tree per factor type, in the order of the factor layout.
    pub trees: Vec<Tree>,
}

impl Stage {
    /// Predict one image from its stage inputs: d* = A⁻¹ l, clamped to [`RADIUS_RANGE`].
    pub fn predict(
        &self,
        cfg: &RtfConfig,
        stage: usize,
        inputs: &StageInputs,
    ) -> (Plane, SolveStats) {
        let (map, stats, _) = self.predict_with_precision(cfg, stage, inputs);
        (map, stats)
    }

    /// [`Stage::predict`], also returning the diagonal of the CRF's precision matrix A: how
    /// strongly the factors pin each pixel's label (a confidence cue, docs/DESIGN.md §14).
    pub fn predict_with_precision(
        &self,
        cfg: &RtfConfig,
        stage: usize,
        inputs: &StageInputs,
    ) -> (Plane, SolveStats, Plane) {
        let layout =
            factors::FactorLayout::new(cfg.connectivity, data::basis_map_count(cfg, stage));
        let leaves = tree::leaf_maps(&self.trees, &inputs.channels);
        let (w, h) = (inputs.channels[0].width, inputs.channels[0].height);
        let params: Vec<Vec<f32>> = self.trees.iter().map(|t| t.params.clone()).collect();
        let fi = factors::FactorInputs {
            width: w,
            height: h,
            basis_maps: &inputs.basis_maps,
            leaves: &leaves,
        };
        let sys = factors::assemble(&layout, &fi, &params);
        let mut x: Vec<f32> = sys.rhs.iter().zip(&sys.diag).map(|(b, d)| b / d).collect();
        let stats = solve::pcg(
            &sys,
            &sys.rhs,
            &mut x,
            cfg.cg_tolerance,
            cfg.cg_max_iterations,
        );
        let (lo, hi) = RADIUS_RANGE;
        let map = Plane::from_vec(
            w,
            h,
            x.into_iter()
                .map(|v| if v.is_finite() { v.clamp(lo, hi) } else { lo })
                .collect(),
        );
        (map, stats, Plane::from_vec(w, h, sys.diag))
    }
}

/// Largest model file read (the shipped ones are under 2 MB).
pub const MAX_MODEL_BYTES: u64 = 1 << 30;

/// A trained, stacked RTF with the configuration of every stage it needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// The configuration it was trained with, the likelihood's and edges' included.
    pub config: RtfConfig,
    /// The stages, applied in turn.
    pub stages: Vec<Stage>,
}

/// The shipped models (fixtures/models/README.md says how they were made): RTF_K (`rtf`) and
/// the full method with the edge-based basis (`full`).
static EMBEDDED_FULL: Option<&[u8]> = Some(include_bytes!("../../fixtures/models/full.rtf"));
static EMBEDDED_RTF: Option<&[u8]> = Some(include_bytes!("../../fixtures/models/rtf.rtf"));

impl Model {
    /// Read a model file; a corrupt, truncated or other-version file is a clear error.
    pub fn load(path: &Path) -> Result<Model> {
        let bytes = crate::imageio::limits::read_bounded(path, MAX_MODEL_BYTES, "model", |h| {
            if h.starts_with(file::MAGIC) {
                Ok(())
            } else {
                Err("not a dme RTF model (wrong magic bytes)".into())
            }
        })
        .map_err(|e| match e {
            DmeError::Input {
                message, source, ..
            } => DmeError::Model {
                path: path.into(),
                message,
                source,
            },
            other => other,
        })?;
        file::decode(&bytes).map_err(|m| DmeError::model(path, m))
    }

    /// A short identifier of the model's content (a checksum of its file form), recorded in
    /// the maps it makes.
    pub fn id(&self) -> String {
        format!("{:08x}", crc32fast::hash(&file::encode(self)))
    }

    /// Write the model atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::imageio::write_bytes_atomic(path, &file::encode(self))
    }

    /// The model shipped inside the binary: the full method's (`with_basis`) or RTF_K's.
    pub fn embedded(with_basis: bool) -> Option<Model> {
        let bytes = if with_basis {
            EMBEDDED_FULL
        } else {
            EMBEDDED_RTF
        }?;
        file::decode(bytes).ok()
    }

    /// Run the model's whole pipeline (its own feature and basis settings) on an image.
    pub fn estimate(&self, image: &Plane, timings: &mut Timings) -> Result<Plane> {
        self.estimate_with_stats(image, None, timings)
            .map(|(m, _)| m)
    }

    /// [`Model::estimate`] of an image whose file rounded its values as `quant` says, also
    /// returning every stage's CG statistics.
    pub fn estimate_with_stats(
        &self,
        image: &Plane,
        quant: Option<&crate::likelihood::nlf::Quantisation>,
        timings: &mut Timings,
    ) -> Result<(Plane, Vec<SolveStats>)> {
        self.estimate_within(image, None, quant, timings)
    }

    /// [`Model::estimate_with_stats`] of the pixels `within` `image` (see
    /// [`BaseInputs::compute_with_spread`]): the map has the rectangle's size.
    pub fn estimate_within(
        &self,
        image: &Plane,
        within: Option<crate::plane::Rect>,
        quant: Option<&crate::likelihood::nlf::Quantisation>,
        timings: &mut Timings,
    ) -> Result<(Plane, Vec<SolveStats>)> {
        let (width, height) = within.map_or((image.width, image.height), |r| (r.width, r.height));
        let min = crate::likelihood::MIN_SIDE;
        if width < min || height < min {
            return Err(DmeError::ImageSize {
                width,
                height,
                message: format!("too small: the likelihood needs at least {min}×{min} pixels"),
            });
        }
        let (base, _) =
            BaseInputs::compute_with_spread(image, within, false, &self.config, quant, timings)?;
        Ok(timings.time("rtf", || self.predict_base(&base)))
    }

    /// Run the stages on precomputed inputs.
    pub fn predict_base(&self, base: &BaseInputs) -> (Plane, Vec<SolveStats>) {
        let (map, stats, _) = self.predict_base_with_precision(base);
        (map, stats)
    }

    /// [`Model::predict_base`], also returning the last stage's precision diagonal (see
    /// [`Stage::predict_with_precision`]).
    pub fn predict_base_with_precision(
        &self,
        base: &BaseInputs,
    ) -> (Plane, Vec<SolveStats>, Plane) {
        let mut prev: Option<(Plane, Plane)> = None;
        let mut stats = Vec::new();
        for (m, stage) in self.stages.iter().enumerate() {
            let inputs = data::stage_inputs(base, m, prev.as_ref().map(|p| &p.0), &self.config);
            let (map, st, precision) = stage.predict_with_precision(&self.config, m, &inputs);
            stats.push(st);
            prev = Some((map, precision));
        }
        let (map, precision) = prev.expect("a model has at least one stage");
        (map, stats, precision)
    }
}

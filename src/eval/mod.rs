//! Evaluation (paper §4): MAE/MSE of every method on a dataset split, and the paper's tables;
//! the applications' evaluation (deblurring and detection, paper §5) is [`apps`].

pub mod apps;
pub mod metrics;
pub mod runner;
pub mod table;

pub use apps::{
    deblur_evaluation, detect_evaluation, DeblurEvalOptions, DeblurReport, DetectEvalOptions,
    DetectReport, TruthMasks,
};
pub use metrics::{map_errors, mean_std, radius_bins, MapErrors, RadiusBins, RADIUS_BIN_EDGES};
pub use runner::{
    evaluate, EvalReport, ImageResult, KindSummary, MethodRun, MethodSummary, Models,
    RadiusSummary, Sparsification,
};
pub use table::{
    condition_table, kind_table, per_image_table, radius_table, sparsification_table, summary_table,
};

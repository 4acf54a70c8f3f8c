//! Evaluation (paper §4): MAE/MSE of every method on a dataset split, and the paper's tables.

pub mod metrics;
pub mod runner;
pub mod table;

pub use metrics::{map_errors, mean_std, MapErrors};
pub use runner::{evaluate, EvalReport, ImageResult, MethodRun, MethodSummary, Models};
pub use table::{per_image_table, summary_table};

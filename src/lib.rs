//! dme — defocus map estimation from a single photograph.
//!
//! The pipeline follows the paper's Figure 1, one module per stage in the order data flows:
//! [`imageio`] (photograph → luminance) → [`likelihood`] (two-orientation localized-frequency
//! likelihood and its K-maxima feature) → [`edge`] (edge-based estimators, the RTF's linear
//! basis) → [`rtf`] (Regression Tree Field) → defocus map. [`dataset`] builds the synthetic and
//! realistic benchmarks, [`eval`] measures every method on them, [`apps`] deblurs and detects.
//! [`pipeline::estimate`] runs any method variant on one image.

pub mod apps;
pub mod batch;
pub mod blur;
pub mod confidence;
pub mod dataset;
pub mod edge;
pub mod error;
pub mod eval;
pub mod font;
pub mod imageio;
pub mod likelihood;
pub mod pipeline;
pub mod plane;
pub mod preview;
pub mod progress;
pub mod psf;
pub mod pyramid;
pub mod rtf;
pub mod simd;
pub mod tiling;
pub mod timings;

pub use error::{DmeError, Result};

/// Where dme caches what it can rebuild (the bundled realistic set, training features):
/// `$XDG_CACHE_HOME/dme`, else `~/.cache/dme`, else the system temporary folder.
pub fn cache_root() -> std::path::PathBuf {
    use std::path::PathBuf;
    if let Some(x) = std::env::var_os("XDG_CACHE_HOME").filter(|v| !v.is_empty()) {
        return PathBuf::from(x).join("dme");
    }
    if let Some(h) = std::env::var_os("HOME").filter(|v| !v.is_empty()) {
        return PathBuf::from(h).join(".cache").join("dme");
    }
    std::env::temp_dir().join("dme-cache")
}
pub use pipeline::{estimate, estimate_with_confidence, Estimate, EstimateOptions, Method};
pub use plane::Plane;
pub use timings::Timings;

//! dme — defocus map estimation from a single photograph.
//!
//! A defocus map gives, for every pixel, the radius in pixels of the disk that blurred the
//! photograph there. The pipeline follows the paper's Figure 1: photograph → luminance →
//! two-orientation localized-frequency likelihood and its K-maxima feature → (edge-based
//! linear basis) → Regression Tree Field → [`DefocusMap`] (docs/DESIGN.md describes every
//! stage).
//!
//! ```no_run
//! use std::path::Path;
//!
//! let photo = dme::load_image(Path::new("fixtures/coffee.png"))?;
//! let options = dme::EstimateOptions {
//!     quantisation: photo.quantisation(&dme::InputTransfer::Auto),
//!     ..Default::default()
//! };
//! let model = dme::Model::embedded(true);
//! let map = dme::estimate(
//!     &photo.luminance_as(&dme::InputTransfer::Auto),
//!     dme::Method::Full,
//!     &options,
//!     model.as_ref(),
//!     &mut dme::Timings::default(),
//! )?;
//! map.write(Path::new("map.exr"))?;
//! # Ok::<(), dme::DmeError>(())
//! ```
//!
//! The modules are private: what a library user needs is re-exported here.

#![warn(missing_docs)]

// The missing-docs lint covers whatever the binary, benches and tests can reach through
// `internals`; it is kept for the modules that hold the API and allowed for the rest.
mod confidence;
mod edge;
mod error;
mod imageio;
mod likelihood;
mod map;
mod pipeline;
mod plane;
mod pyramid;
mod rtf;
mod timings;

#[allow(missing_docs)]
mod apps;
#[allow(missing_docs)]
mod batch;
#[allow(missing_docs)]
mod blur;
#[allow(missing_docs)]
mod cg;
#[allow(missing_docs)]
mod dataset;
#[allow(missing_docs)]
mod eval;
#[allow(missing_docs)]
mod font;
#[allow(missing_docs)]
mod preview;
#[allow(missing_docs)]
mod progress;
#[allow(missing_docs)]
mod psf;
#[allow(missing_docs)]
mod simd;
#[allow(missing_docs)]
mod tiling;

pub use confidence::Cue;
pub use edge::EdgeConfig;
pub use error::{DmeError, Result};
pub use imageio::{
    load_image, load_image_with, read_map_metadata, ColorImage, InputTransfer, MapMetadata,
    Quantisation, ReadOptions, Transfer, Units,
};
pub use likelihood::{Diagonals, LikelihoodConfig, NoiseModel, Orientations};
pub use map::DefocusMap;
pub use pipeline::{estimate, estimate_with_confidence, Estimate, EstimateOptions, Method};
pub use plane::Plane;
pub use pyramid::{EdgeGrid, LevelReport, PyramidOptions};
pub use rtf::{BasisKind, ChannelConfig, Model, Preset, RtfConfig, TrainConfig};
pub use timings::Timings;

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

/// The stages themselves, for dme's own binary, benchmarks, tests and measuring tools: not
/// part of the library's API, and free to change between versions.
#[doc(hidden)]
pub mod internals {
    #![allow(missing_docs)]

    pub mod apps {
        pub use crate::apps::*;
    }
    pub mod batch {
        pub use crate::batch::*;
    }
    pub mod blur {
        pub use crate::blur::*;
    }
    pub mod confidence {
        pub use crate::confidence::*;
    }
    pub mod dataset {
        pub use crate::dataset::*;
    }
    pub mod edge {
        pub use crate::edge::*;
    }
    pub mod eval {
        pub use crate::eval::*;
    }
    pub mod imageio {
        pub use crate::imageio::*;
    }
    pub mod likelihood {
        pub use crate::likelihood::*;
    }
    pub mod pipeline {
        pub use crate::pipeline::*;
    }
    pub mod preview {
        pub use crate::preview::*;
    }
    pub mod progress {
        pub use crate::progress::*;
    }
    pub mod psf {
        pub use crate::psf::*;
    }
    pub mod pyramid {
        pub use crate::pyramid::*;
    }
    pub mod rtf {
        pub use crate::rtf::*;
    }
    pub mod simd {
        pub use crate::simd::*;
    }
    pub mod tiling {
        pub use crate::tiling::*;
    }
}

//! Datasets: the on-disk manifest format, the synthetic generator (DESIGN.md §6) and the realistic
//! renderers (light-field refocusing, RGB-D layered rendering).

pub mod camera;
pub mod manifest;
pub mod realistic;
pub mod synthetic;

pub use manifest::{Dataset, Entry, Manifest};

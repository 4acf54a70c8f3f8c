//! Realistic defocus benchmark (SPEC §6): light-field refocusing and RGB-D layered rendering.
//! (Stub: filled in by the realistic-benchmark work.)

use std::path::{Path, PathBuf};

use crate::error::{DmeError, Result};

#[derive(Clone, Debug)]
pub struct RealisticOptions {
    pub seed: u64,
    /// Images per set (the paper's realistic set has 22).
    pub count: usize,
    /// Side of the square images (360 in the paper).
    pub size: usize,
    /// Noise σ of the noisy copy, on [0, 1] intensities (1/255 in the paper).
    pub noise_sigma: f32,
    /// HCI light-field scenes to refocus; `None` = the RGB-D scenes bundled in `fixtures/`.
    pub lightfield_dir: Option<PathBuf>,
}

impl Default for RealisticOptions {
    fn default() -> Self {
        RealisticOptions {
            seed: 1,
            count: 22,
            size: 360,
            noise_sigma: 1.0 / 255.0,
            lightfield_dir: None,
        }
    }
}

/// Write the realistic set as two datasets, `out/clean` and `out/noisy` (manifest, PNG images,
/// EXR ground truth, sharp sources). Deterministic for a seed.
pub fn write_realistic_set(out: &Path, _opts: &RealisticOptions, _progress: bool) -> Result<()> {
    Err(DmeError::output(
        out,
        "the realistic set is not implemented yet",
    ))
}

/// The bundled realistic set (RGB-D fixtures), built on first use into a cache directory and
/// reused afterwards. Returns the directory holding `clean/` and `noisy/`.
pub fn bundled_realistic_set(cache_dir: Option<&Path>) -> Result<PathBuf> {
    let _ = cache_dir;
    Err(DmeError::Other(
        "the realistic set is not implemented yet".into(),
    ))
}

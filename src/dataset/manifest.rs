//! On-disk dataset layout (DESIGN.md §6): a folder with `manifest.json` plus PNG images and
//! single-channel EXR ground-truth maps, paths relative to the folder.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{DmeError, Result};
use crate::plane::Plane;

pub const MANIFEST_FILE: &str = "manifest.json";
pub const MANIFEST_VERSION: u32 = 1;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub version: u32,
    /// Free-form description, e.g. "synthetic (cbsd68, seed 1)".
    pub name: String,
    /// The generator's settings, for reproducibility (seed, noise, sources, …).
    #[serde(default)]
    pub generator: serde_json::Value,
    /// How the images' stored values relate to the light that was blurred: a tone curve
    /// (`srgb`: blurred in linear light, then encoded), or absent for the paper's protocol,
    /// which blurs the stored values themselves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transfer: Option<crate::imageio::Transfer>,
    pub entries: Vec<Entry>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Entry {
    pub id: String,
    /// Blurred input image (PNG), relative to the dataset folder.
    pub image: String,
    /// Ground-truth defocus map (EXR, radius in pixels), relative to the dataset folder.
    pub ground_truth: String,
    /// "uniform" | "piecewise" | "gradual" | "lightfield" | "rgbd" | …
    pub kind: String,
    /// "train" | "test" | "val" | …
    pub split: String,
    /// All-in-focus source image (PNG), when known: used by deblurring evaluation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sharp: Option<String>,
    /// Standard deviation of the added white noise, on [0, 1] intensities.
    #[serde(default)]
    pub noise_sigma: f32,
    /// What the camera did to the image ("clean", "noise", "jpeg", "noise+jpeg"), for sets made
    /// in linear light: the evaluation reports each condition apart.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub condition: Option<String>,
    /// The camera's settings (noise, sharpening, JPEG quality).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<serde_json::Value>,
}

/// A dataset read from disk: its folder and manifest.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

impl Dataset {
    /// Read and validate `DIR/manifest.json`: version, unique ids, and that every file exists.
    pub fn open(dir: &Path) -> Result<Dataset> {
        let mpath = dir.join(MANIFEST_FILE);
        if !dir.is_dir() {
            return Err(DmeError::dataset(dir, "not a directory"));
        }
        let text = std::fs::read_to_string(&mpath)
            .map_err(|e| DmeError::dataset(&mpath, e.to_string()).with_source(e))?;
        let manifest: Manifest = serde_json::from_str(&text)
            .map_err(|e| DmeError::dataset(&mpath, format!("invalid JSON: {e}")).with_source(e))?;
        if manifest.version != MANIFEST_VERSION {
            return Err(DmeError::dataset(
                &mpath,
                format!(
                    "manifest version {} (this dme reads version {MANIFEST_VERSION})",
                    manifest.version
                ),
            ));
        }
        let mut ids = std::collections::HashSet::new();
        for e in &manifest.entries {
            if !ids.insert(e.id.as_str()) {
                return Err(DmeError::dataset(
                    &mpath,
                    format!("duplicate id '{}'", e.id),
                ));
            }
            for f in [Some(&e.image), Some(&e.ground_truth), e.sharp.as_ref()]
                .into_iter()
                .flatten()
            {
                let inside = Path::new(f).components().all(|c| {
                    matches!(
                        c,
                        std::path::Component::Normal(_) | std::path::Component::CurDir
                    )
                });
                if !inside {
                    return Err(DmeError::dataset(
                        &mpath,
                        format!("entry '{}': path {f} leaves the dataset folder", e.id),
                    ));
                }
                if !dir.join(f).is_file() {
                    return Err(DmeError::dataset(
                        &mpath,
                        format!("entry '{}': missing file {f}", e.id),
                    ));
                }
            }
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Entries of one split (`None` = all).
    pub fn split<'a>(&'a self, split: Option<&'a str>) -> impl Iterator<Item = &'a Entry> + 'a {
        self.manifest
            .entries
            .iter()
            .filter(move |e| split.is_none_or(|s| e.split == s))
    }

    /// How the estimator must read this set's images: decoded by its tone curve, or as stored
    /// (the paper's protocol).
    pub fn input_transfer(&self) -> crate::imageio::InputTransfer {
        match &self.manifest.transfer {
            Some(t) => crate::imageio::InputTransfer::Given(t.clone()),
            None => crate::imageio::InputTransfer::Encoded,
        }
    }

    pub fn image_path(&self, e: &Entry) -> PathBuf {
        self.dir.join(&e.image)
    }

    pub fn ground_truth(&self, e: &Entry) -> Result<Plane> {
        crate::imageio::read_exr(&self.dir.join(&e.ground_truth), Default::default())
    }

    /// Write the manifest atomically into `dir`.
    pub fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<()> {
        let path = dir.join(MANIFEST_FILE);
        let text = serde_json::to_string_pretty(manifest)
            .map_err(|e| DmeError::output(&path, e.to_string()).with_source(e))?;
        crate::imageio::write_atomic(&path, |w| {
            use std::io::Write;
            w.write_all(text.as_bytes())
                .map_err(|e| DmeError::output(&path, e.to_string()).with_source(e))
        })
    }
}

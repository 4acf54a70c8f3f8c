//! Sharp photographs as sources: a folder searched recursively, random crops converted to
//! luminance, and a sharpness screen that rejects crops that are not all-in-focus.
//!
//! The screen (the paper crops "from the all-in-focus areas"): the crop is cut into blocks;
//! a block is *flat* when its standard deviation is below `flat_std`; a non-flat block is
//! *sharp* when the ratio of its finest gradient energy to its energy at twice the step,
//! E|x[n+1] − x[n]|² / E|x[n+2] − x[n]|², reaches `min_block_ratio`. That ratio is scale-free:
//! a perfect step edge gives 0.5, texture and noise more, a smooth (blurred) profile tends to
//! 0.25. A crop passes when at most `max_flat_fraction` of its blocks are flat and at least
//! `min_sharp_fraction` of the non-flat blocks are sharp — so shallow depth-of-field
//! backgrounds and skies are rejected, not treated as r = 0.5 ground truth.

use std::path::{Path, PathBuf};

use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// File extensions accepted as sources (case-insensitive).
pub const SOURCE_EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "tif", "tiff"];

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct ScreenConfig {
    /// Block side in pixels.
    pub block: usize,
    /// A block with a standard deviation below this (on [0, 1]) is flat.
    pub flat_std: f32,
    pub max_flat_fraction: f32,
    /// Fine-to-coarse gradient energy ratio a non-flat block needs to count as sharp.
    pub min_block_ratio: f32,
    pub min_sharp_fraction: f32,
    /// Crops tried per image before giving up.
    pub max_attempts: usize,
}

impl Default for ScreenConfig {
    fn default() -> Self {
        ScreenConfig {
            block: 16,
            flat_std: 0.015,
            max_flat_fraction: 0.4,
            min_block_ratio: 0.33,
            min_sharp_fraction: 0.8,
            max_attempts: 500,
        }
    }
}

/// What the screen measured on one crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sharpness {
    pub flat_fraction: f32,
    /// Among non-flat blocks (0 when every block is flat).
    pub sharp_fraction: f32,
}

impl Sharpness {
    pub fn passes(&self, cfg: &ScreenConfig) -> bool {
        self.flat_fraction <= cfg.max_flat_fraction && self.sharp_fraction >= cfg.min_sharp_fraction
    }
}

/// Measure the screen's statistics on `img`.
pub fn sharpness(img: &Plane, cfg: &ScreenConfig) -> Sharpness {
    let b = cfg.block.max(4);
    let (mut blocks, mut flat, mut sharp) = (0usize, 0usize, 0usize);
    for by in 0..img.height / b {
        for bx in 0..img.width / b {
            blocks += 1;
            let (x0, y0) = (bx * b, by * b);
            let (mut s, mut s2) = (0f64, 0f64);
            for y in y0..y0 + b {
                for &v in &img.row(y)[x0..x0 + b] {
                    s += v as f64;
                    s2 += (v as f64) * (v as f64);
                }
            }
            let n = (b * b) as f64;
            let var = (s2 / n - (s / n).powi(2)).max(0.0);
            if var.sqrt() < cfg.flat_std as f64 {
                flat += 1;
                continue;
            }
            let (mut fine, mut coarse) = (0f64, 0f64);
            for y in y0..y0 + b - 2 {
                for x in x0..x0 + b - 2 {
                    let c = img.get(x, y) as f64;
                    fine += (img.get(x + 1, y) as f64 - c).powi(2)
                        + (img.get(x, y + 1) as f64 - c).powi(2);
                    coarse += (img.get(x + 2, y) as f64 - c).powi(2)
                        + (img.get(x, y + 2) as f64 - c).powi(2);
                }
            }
            if coarse > 0.0 && fine / coarse >= cfg.min_block_ratio as f64 {
                sharp += 1;
            }
        }
    }
    let textured = blocks - flat;
    Sharpness {
        flat_fraction: if blocks == 0 {
            1.0
        } else {
            flat as f32 / blocks as f32
        },
        sharp_fraction: if textured == 0 {
            0.0
        } else {
            sharp as f32 / textured as f32
        },
    }
}

/// The luminance of every usable photograph under a folder, in path order.
#[derive(Clone, Debug)]
pub struct SharpSources {
    pub dir: PathBuf,
    pub images: Vec<(PathBuf, Plane)>,
    /// Files skipped because they are smaller than the crop.
    pub too_small: usize,
}

impl SharpSources {
    /// Load every PNG/JPEG/TIFF under `dir` (recursively) that is at least `crop × crop`.
    pub fn load(dir: &Path, crop: usize) -> Result<SharpSources> {
        if !dir.is_dir() {
            let why = if dir.exists() {
                "not a directory"
            } else {
                "no such directory"
            };
            return Err(DmeError::input(dir, format!("sources: {why}")));
        }
        let mut files = Vec::new();
        collect_images(dir, &mut files)?;
        files.sort();
        if files.is_empty() {
            return Err(DmeError::input(
                dir,
                "sources: no PNG, JPEG or TIFF images found (searched recursively)",
            ));
        }
        let loaded: Vec<Plane> = files
            .par_iter()
            .map(|f| crate::imageio::load_luminance(f))
            .collect::<Result<_>>()?;
        let total = files.len();
        let images: Vec<(PathBuf, Plane)> = files
            .into_iter()
            .zip(loaded)
            .filter(|(_, p)| p.width >= crop && p.height >= crop)
            .collect();
        if images.is_empty() {
            return Err(DmeError::input(
                dir,
                format!("sources: none of the {total} images is at least {crop}×{crop} pixels"),
            ));
        }
        Ok(SharpSources {
            dir: dir.to_path_buf(),
            too_small: total - images.len(),
            images,
        })
    }

    /// A random `size × size` crop that passes the sharpness screen, with the file it came
    /// from and its top-left corner.
    pub fn random_crop(
        &self,
        size: usize,
        cfg: &ScreenConfig,
        rng: &mut impl Rng,
    ) -> Result<(Plane, &Path, (usize, usize))> {
        for _ in 0..cfg.max_attempts.max(1) {
            let (path, img) = &self.images[rng.random_range(0..self.images.len())];
            let x0 = rng.random_range(0..=img.width - size);
            let y0 = rng.random_range(0..=img.height - size);
            let crop = img.crop(x0, y0, size, size);
            if sharpness(&crop, cfg).passes(cfg) {
                return Ok((crop, path, (x0, y0)));
            }
        }
        Err(DmeError::input(
            &self.dir,
            format!(
                "sources: no {size}×{size} crop passed the sharpness screen in {} tries \
                 (are the photographs blurred or flat?)",
                cfg.max_attempts
            ),
        ))
    }
}

fn collect_images(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| DmeError::input(dir, e.to_string()).with_source(e))?;
    for entry in entries {
        let path = entry
            .map_err(|e| DmeError::input(dir, e.to_string()).with_source(e))?
            .path();
        if path.is_dir() {
            collect_images(&path, out)?;
        } else if path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| SOURCE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        {
            out.push(path);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blur::gather_blur;

    fn checker_texture(n: usize) -> Plane {
        Plane::from_fn(n, n, |x, y| {
            let v = ((x / 3 + y / 5) % 2) as f32 * 0.5 + ((x * 31 + y * 17) % 11) as f32 / 40.0;
            v.clamp(0.0, 1.0)
        })
    }

    #[test]
    fn screen_accepts_sharp_and_rejects_blurred_or_flat() {
        let cfg = ScreenConfig::default();
        let sharp = checker_texture(64);
        assert!(
            sharpness(&sharp, &cfg).passes(&cfg),
            "{:?}",
            sharpness(&sharp, &cfg)
        );
        let blurred = gather_blur(&sharp, &Plane::filled(64, 64, 2.5)).unwrap();
        assert!(
            !sharpness(&blurred, &cfg).passes(&cfg),
            "{:?}",
            sharpness(&blurred, &cfg)
        );
        let flat = Plane::filled(64, 64, 0.4);
        let s = sharpness(&flat, &cfg);
        assert_eq!(s.flat_fraction, 1.0);
        assert!(!s.passes(&cfg));
    }

    #[test]
    fn missing_or_empty_source_folders_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let err = SharpSources::load(dir.path(), 32).unwrap_err().to_string();
        assert!(err.contains("no PNG, JPEG or TIFF"), "{err}");
        let err = SharpSources::load(&dir.path().join("nope"), 32)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no such directory"), "{err}");
    }
}

//! Inputs of the RTF from an image: feature channels, local statistics, basis maps, and the
//! per-stage assembly of split channels and basis (docs/DESIGN.md §5 "Channels").

use std::path::{Path, PathBuf};

use super::config::{BasisKind, RtfConfig};
use crate::error::Result;
use crate::plane::Plane;
use crate::timings::Timings;

/// Everything an image contributes before stacking; computed once per image and cached.
#[derive(Clone, Debug, PartialEq)]
pub struct BaseInputs {
    /// The K feature radii (sorted by likelihood).
    pub radii: Vec<Plane>,
    /// Log-likelihoods relative to the first maximum (K planes, the first ≡ 0).
    pub rel_loglik: Vec<Plane>,
    /// Local statistics (log gradient energy, contrast); empty when not configured.
    pub stats: Vec<Plane>,
    /// The edge-based estimates (basis `Edge`); empty otherwise.
    pub edge: Vec<Plane>,
    /// The noise channels ([`noise_channels`]); empty when no stage reads them.
    pub noise: Vec<Plane>,
}

impl BaseInputs {
    pub fn width(&self) -> usize {
        self.radii[0].width
    }
    pub fn height(&self) -> usize {
        self.radii[0].height
    }

    /// Compute the inputs of `image` with the model's own feature and basis settings.
    pub fn compute(image: &Plane, cfg: &RtfConfig, timings: &mut Timings) -> Result<BaseInputs> {
        Self::compute_rounded(image, cfg, None, timings)
    }

    /// [`BaseInputs::compute`] of an image whose file rounded its values as `quant` says.
    pub fn compute_rounded(
        image: &Plane,
        cfg: &RtfConfig,
        quant: Option<&crate::likelihood::nlf::Quantisation>,
        timings: &mut Timings,
    ) -> Result<BaseInputs> {
        Self::compute_with_spread(image, None, false, cfg, quant, timings).map(|(base, _)| base)
    }

    /// [`BaseInputs::compute_rounded`] of the pixels `within` `image` (all of them when
    /// `None`), also returning the likelihood's spread planes
    /// ([`crate::likelihood::Feature::spread`]) when `spread` asks for them (the RTF does not
    /// read them; without them they are not computed). The likelihood and the local statistics
    /// read only that part of the image (they are local), the edge maps the whole of it (their
    /// propagation is global): a tile's margin for the edges can be wider than for the rest
    /// (docs/DESIGN.md §11).
    pub fn compute_with_spread(
        image: &Plane,
        within: Option<crate::plane::Rect>,
        spread: bool,
        cfg: &RtfConfig,
        quant: Option<&crate::likelihood::nlf::Quantisation>,
        timings: &mut Timings,
    ) -> Result<(BaseInputs, Vec<Plane>)> {
        let part = within.map(|r| image.crop_rect(r));
        let local = part.as_ref().unwrap_or(image);
        // The noise is measured once, for the likelihood and the edge maps alike.
        let likelihood = timings.time("noise estimate", || {
            crate::likelihood::with_measured_noise(image, &cfg.likelihood, quant)
        });
        // The edge maps and the local statistics do not depend on the feature: the branches
        // run side by side.
        let mut side_timings = Timings::default();
        let side = || {
            let edge = if cfg.basis.uses_edges() {
                side_timings.time("edge", || {
                    let noise = cfg
                        .edge
                        .subtract_noise
                        .then(|| crate::edge::EdgeNoise::of(image, &likelihood, quant));
                    let maps = crate::edge::all_bases(image, noise.as_ref(), &cfg.edge);
                    match within {
                        Some(r) => maps.iter().map(|m| m.crop_rect(r)).collect(),
                        None => maps.to_vec(),
                    }
                })
            } else {
                Vec::new()
            };
            let stats = if cfg.channels.local_stats {
                side_timings.time("rtf-stats", || {
                    local_stats(local, cfg.channels.stats_window)
                })
            } else {
                Vec::new()
            };
            (edge, stats)
        };
        let (feature, (edge, stats)) = rayon::join(
            || Self::feature(local, spread, &likelihood, quant, timings),
            side,
        );
        timings.merge(&side_timings);
        let feature = feature?;
        let noise = if cfg.channels.noise_from_stage.is_some() {
            timings.time("rtf-stats", || {
                noise_channels(local, &stats, &feature, cfg, quant)
            })
        } else {
            Vec::new()
        };
        Ok((
            BaseInputs {
                radii: feature.radii,
                rel_loglik: feature.rel_loglik,
                stats,
                edge,
                noise,
            },
            feature.spread,
        ))
    }

    /// The likelihood feature of `image` the model reads (with the spread planes when `spread`
    /// asks for them).
    fn feature(
        image: &Plane,
        spread: bool,
        cfg: &crate::likelihood::LikelihoodConfig,
        quant: Option<&crate::likelihood::nlf::Quantisation>,
        timings: &mut Timings,
    ) -> Result<crate::likelihood::Feature> {
        let likelihood = crate::likelihood::LikelihoodConfig {
            parts: if spread {
                crate::likelihood::FeatureParts::All
            } else {
                crate::likelihood::FeatureParts::NoSpread
            },
            ..cfg.clone()
        };
        crate::likelihood::compute_feature_rounded(image, &likelihood, quant, timings)
    }

    /// Inputs from given feature planes only (no statistics, no edge maps): for tests and for
    /// callers that computed the feature themselves.
    pub fn compute_from_parts(radii: Vec<Plane>, rel_loglik: Vec<Plane>) -> BaseInputs {
        BaseInputs {
            radii,
            rel_loglik,
            stats: Vec::new(),
            edge: Vec::new(),
            noise: Vec::new(),
        }
    }

    /// Serialise (for the on-disk feature cache).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        for group in [
            &self.radii,
            &self.rel_loglik,
            &self.stats,
            &self.edge,
            &self.noise,
        ] {
            out.extend((group.len() as u32).to_le_bytes());
            for p in group.iter() {
                out.extend((p.width as u32).to_le_bytes());
                out.extend((p.height as u32).to_le_bytes());
                for v in &p.data {
                    out.extend(v.to_le_bytes());
                }
            }
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> Option<BaseInputs> {
        let mut pos = 0usize;
        let u32_at = |pos: &mut usize| -> Option<u32> {
            let v = u32::from_le_bytes(bytes.get(*pos..*pos + 4)?.try_into().ok()?);
            *pos += 4;
            Some(v)
        };
        let mut groups = Vec::new();
        for _ in 0..5 {
            let count = u32_at(&mut pos)? as usize;
            let mut planes = Vec::new();
            for _ in 0..count {
                let w = u32_at(&mut pos)? as usize;
                let h = u32_at(&mut pos)? as usize;
                let raw = bytes.get(pos..pos + 4 * w * h)?;
                pos += 4 * w * h;
                let data = raw
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect();
                planes.push(Plane::from_vec(w, h, data));
            }
            groups.push(planes);
        }
        if pos != bytes.len() || groups[0].is_empty() {
            return None;
        }
        let noise = groups.pop()?;
        let edge = groups.pop()?;
        let stats = groups.pop()?;
        let rel_loglik = groups.pop()?;
        let radii = groups.pop()?;
        Some(BaseInputs {
            radii,
            rel_loglik,
            stats,
            edge,
            noise,
        })
    }
}

/// Inputs of the image for one stage: split-test channels and basis maps.
#[derive(Clone, Debug)]
pub struct StageInputs {
    pub channels: Vec<Plane>,
    pub basis_maps: Vec<Plane>,
}

/// Number of basis maps m of a stage (unary B = 1 + m).
pub fn basis_map_count(cfg: &RtfConfig, stage: usize) -> usize {
    let own = match cfg.basis {
        BasisKind::One => 0,
        BasisKind::Feature => 1,
        BasisKind::Edge => 3,
        BasisKind::FeatureEdge => 4,
    };
    own + usize::from(cfg.basis_prev_stage && stage > 0 && cfg.basis != BasisKind::One)
}

/// Assemble stage `stage`'s inputs; `prev` is the previous stage's prediction (stages ≥ 2).
pub fn stage_inputs(
    base: &BaseInputs,
    stage: usize,
    prev: Option<&Plane>,
    cfg: &RtfConfig,
) -> StageInputs {
    let mut basis_maps: Vec<Plane> = match cfg.basis {
        BasisKind::One => Vec::new(),
        BasisKind::Feature => vec![base.radii[0].clone()],
        BasisKind::Edge => base.edge.clone(),
        BasisKind::FeatureEdge => std::iter::once(&base.radii[0])
            .chain(&base.edge)
            .cloned()
            .collect(),
    };
    if let Some(prev) = prev {
        if cfg.basis_prev_stage && cfg.basis != BasisKind::One {
            basis_maps.push(prev.clone());
        }
    }
    let mut channels = base.radii.clone();
    if cfg.channels.rel_loglik {
        channels.extend(base.rel_loglik.iter().skip(1).cloned());
    }
    channels.extend(base.stats.iter().cloned());
    if cfg.channels.basis_maps {
        channels.extend(base.edge.iter().cloned());
    }
    if let Some(prev) = prev {
        channels.push(prev.clone());
    }
    if cfg.channels.noise_at(stage) {
        channels.extend(base.noise.iter().cloned());
    }
    StageInputs {
        channels,
        basis_maps,
    }
}

/// Box sum over a (2r+1)² window with clamped borders, via a summed-area table.
fn box_mean(src: &Plane, r: usize) -> Plane {
    let (w, h) = (src.width, src.height);
    let mut sat = vec![0.0f64; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0.0f64;
        for x in 0..w {
            row += src.data[y * w + x] as f64;
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
        }
    }
    Plane::from_fn(w, h, |x, y| {
        let x0 = x.saturating_sub(r);
        let y0 = y.saturating_sub(r);
        let x1 = (x + r + 1).min(w);
        let y1 = (y + r + 1).min(h);
        let s = sat[y1 * (w + 1) + x1] - sat[y0 * (w + 1) + x1] - sat[y1 * (w + 1) + x0]
            + sat[y0 * (w + 1) + x0];
        (s / ((x1 - x0) * (y1 - y0)) as f64) as f32
    })
}

/// What [`local_stats`] adds to the mean squared gradient before its log10 (so a constant
/// image reads a finite −8).
pub const ENERGY_FLOOR: f32 = 1e-8;

/// Local statistics: log10 of the mean squared gradient, and the local standard deviation.
pub fn local_stats(image: &Plane, window: usize) -> Vec<Plane> {
    let r = window / 2;
    let g2 = Plane::from_fn(image.width, image.height, |x, y| {
        let (x, y) = (x as isize, y as isize);
        let gx = 0.5 * (image.get_clamped(x + 1, y) - image.get_clamped(x - 1, y));
        let gy = 0.5 * (image.get_clamped(x, y + 1) - image.get_clamped(x, y - 1));
        gx * gx + gy * gy
    });
    let energy = box_mean(&g2, r).map(|v| (v + ENERGY_FLOOR).log10());
    let mean = box_mean(image, r);
    let sq = box_mean(&image.map(|v| v * v), r);
    let contrast = Plane::from_vec(
        image.width,
        image.height,
        sq.data
            .iter()
            .zip(&mean.data)
            .map(|(s, m)| (s - m * m).max(0.0).sqrt())
            .collect(),
    );
    vec![energy, contrast]
}

/// The noise channels: log₁₀ of the noise variance each pixel's likelihood window saw when
/// `feature` was computed (the camera noise-level function with the file's rounding, or the
/// single σ² of the global model), and log₁₀ of the local gradient energy over that variance —
/// about 0 where the gradients are noise alone. `stats` are the local statistics when computed
/// (their energy is reused).
pub fn noise_channels(
    image: &Plane,
    stats: &[Plane],
    feature: &crate::likelihood::Feature,
    cfg: &RtfConfig,
    quant: Option<&crate::likelihood::nlf::Quantisation>,
) -> Vec<Plane> {
    let variance = match &feature.noise_level {
        Some(level) => {
            crate::likelihood::nlf::window_variance(image, level, quant, cfg.likelihood.window)
        }
        None => Plane::filled(
            image.width,
            image.height,
            feature.noise_sigma * feature.noise_sigma,
        ),
    };
    let log_variance = variance.map(|v| v.max(1e-12).log10());
    let own;
    let energy = match stats.first() {
        Some(e) => e,
        None => {
            own = local_stats(image, cfg.channels.stats_window);
            &own[0]
        }
    };
    // A central difference of white noise of variance v has variance v/2 per axis, so noise
    // alone gives an energy of v.
    let snr = Plane::from_vec(
        image.width,
        image.height,
        energy
            .data
            .iter()
            .zip(&log_variance.data)
            .map(|(e, v)| e - v)
            .collect(),
    );
    vec![log_variance, snr]
}

/// Version of how base inputs are computed from their settings: bump it whenever the same
/// settings would give different inputs, so cached ones are recomputed.
const INPUTS_VERSION: u32 = 4;

/// The cache file of an image's base inputs under `cache_dir`: keyed by the settings that
/// produce them and by the image file's content, so a replaced image is never read from a
/// stale entry.
pub fn cache_path(
    cache_dir: &Path,
    id: &str,
    image_bytes: &[u8],
    transfer: &crate::imageio::InputTransfer,
    cfg: &RtfConfig,
) -> PathBuf {
    let key = serde_json::json!({
        "inputs": INPUTS_VERSION,
        "transfer": transfer.to_string(),
        "likelihood": cfg.likelihood,
        "edge": cfg.edge,
        "basis": cfg.basis.uses_edges(),
        "stats": cfg.channels.local_stats,
        "window": cfg.channels.stats_window,
        "noise": cfg.channels.noise_from_stage.is_some(),
    });
    let settings = crc32fast::hash(key.to_string().as_bytes());
    let mut content = crc32fast::Hasher::new();
    content.update(&(image_bytes.len() as u64).to_le_bytes());
    content.update(image_bytes);
    let content = content.finalize();
    let safe: String = id
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    cache_dir.join(format!("{safe}-{settings:08x}-{content:08x}.bin"))
}

/// The default feature cache: `features` in [`crate::cache_root`].
pub fn default_cache_dir() -> PathBuf {
    crate::cache_root().join("features")
}

/// Base inputs of a dataset image, read from the on-disk cache in `cache_dir` when it holds
/// them (the cache is best effort: an unwritable cache folder just means recomputing).
pub fn cached_base_inputs(
    image_path: &Path,
    id: &str,
    transfer: &crate::imageio::InputTransfer,
    cache_dir: Option<&Path>,
    cfg: &RtfConfig,
) -> Result<BaseInputs> {
    let cache_file = match cache_dir {
        Some(dir) => {
            let bytes = std::fs::read(image_path).map_err(|e| {
                crate::error::DmeError::input(image_path, e.to_string()).with_source(e)
            })?;
            Some(cache_path(dir, id, &bytes, transfer, cfg))
        }
        None => None,
    };
    if let Some(cf) = &cache_file {
        if let Ok(bytes) = std::fs::read(cf) {
            if let Some(b) = BaseInputs::from_bytes(&bytes) {
                return Ok(b);
            }
        }
    }
    let (image, quant) = crate::imageio::load_for_estimate(image_path, transfer)?;
    let base = BaseInputs::compute_rounded(&image, cfg, quant.as_ref(), &mut Timings::default())?;
    if let Some(cf) = &cache_file {
        if let Some(dir) = cf.parent() {
            let _ = std::fs::create_dir_all(dir);
        }
        let bytes = base.to_bytes();
        let _ = crate::imageio::write_bytes_atomic(cf, &bytes);
    }
    Ok(base)
}

/// Number of split-test channels of a stage (must match [`stage_inputs`]).
pub fn channel_count(cfg: &RtfConfig, stage: usize) -> usize {
    let k = cfg.likelihood.k;
    k + if cfg.channels.rel_loglik { k - 1 } else { 0 }
        + if cfg.channels.local_stats { 2 } else { 0 }
        + if cfg.channels.basis_maps && cfg.basis.uses_edges() {
            3
        } else {
            0
        }
        + usize::from(stage > 0)
        + if cfg.channels.noise_at(stage) { 2 } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_inputs_round_trip_through_bytes() {
        let p = Plane::from_fn(5, 3, |x, y| (x + 10 * y) as f32);
        let b = BaseInputs {
            radii: vec![p.clone(), p.clone()],
            rel_loglik: vec![p.clone()],
            stats: vec![],
            edge: vec![p.clone()],
            noise: vec![p.clone(), p.clone()],
        };
        let bytes = b.to_bytes();
        assert_eq!(BaseInputs::from_bytes(&bytes), Some(b));
        assert_eq!(BaseInputs::from_bytes(&bytes[..bytes.len() - 1]), None);
    }

    #[test]
    fn noise_channels_read_the_noise_and_how_far_texture_rises_above_it() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (a, b) = (4e-3f32, 2e-5f32);
        // Light noise on a flat grey, with sharp stripes in the right half.
        let image = Plane::from_fn(128, 96, |x, _| {
            let light = if x >= 64 && (x / 2) % 2 == 0 {
                0.6
            } else {
                0.2
            };
            let z: f32 = StandardNormal.sample(&mut rng);
            light + (a * light + b).sqrt() * z
        });
        let cfg = RtfConfig::default();
        let stats = local_stats(&image, cfg.channels.stats_window);
        let feature =
            crate::likelihood::compute_feature(&image, &cfg.likelihood, &mut Timings::default())
                .unwrap();
        let noise = noise_channels(&image, &stats, &feature, &cfg, None);
        assert_eq!(noise.len(), 2);
        // The flat part: the variance of its grey, and gradients of noise alone.
        let truth = (a * 0.2 + b).log10();
        let (log_var, snr) = (noise[0].get(16, 48), noise[1].get(16, 48));
        assert!((log_var - truth).abs() < 0.15, "{log_var} vs {truth}");
        assert!(snr.abs() < 0.3, "noise alone: {snr}");
        assert!(
            noise[1].get(100, 48) > snr + 1.0,
            "texture: {}",
            noise[1].get(100, 48)
        );
        // Without the local statistics the same channels.
        assert_eq!(noise_channels(&image, &[], &feature, &cfg, None), noise);
    }

    #[test]
    fn contrast_is_zero_on_flat_and_positive_on_texture() {
        let flat = Plane::filled(9, 9, 0.5);
        let s = local_stats(&flat, 5);
        assert!(s[1].data.iter().all(|&v| v.abs() < 1e-4));
        let tex = Plane::from_fn(9, 9, |x, _| ((x / 2) % 2) as f32);
        let s = local_stats(&tex, 5);
        assert!(s[1].data.iter().all(|&v| v > 0.3));
        assert!(s[0].get(4, 4) > -1.5 && s[0].get(4, 4) > local_stats(&flat, 5)[0].get(4, 4) + 3.0);
    }
}

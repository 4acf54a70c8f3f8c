//! Synthetic dataset generator (DESIGN.md §6, paper §4.1): sharp grey crops (photographs screened
//! for sharpness, or procedural dead leaves), a ground-truth defocus map of one of three kinds,
//! a per-pixel gather disk blur (`crate::blur`), optional white noise; written as a [`Dataset`] folder.
//! Optionally a fourth kind, [`layered`]: two crops at two depths rendered with occlusion.
//!
//! Layout written: `manifest.json`, `images/<id>.png` (blurred input, 16-bit grey PNG),
//! `gt/<id>.exr` (radius map, the quantised radii the blur used), `sharp/<id>.png` (the
//! unblurred crop, 16-bit, exactly the blur's input). Image `i` draws all its randomness from
//! its own ChaCha8 stream `i` of the seed, so the output does not depend on thread count.
//!
//! [`Dataset`]: crate::dataset::Dataset

pub mod deadleaves;
pub mod layered;
pub mod maps;
pub mod sources;

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::blur::{gather_blur_up_to, quantise_radius_to, MAX_RADIUS, MIN_RADIUS, RADIUS_STEP};
use crate::dataset::camera::{develop, Camera, CameraOptions};
use crate::dataset::manifest::{Dataset, Entry, Manifest, MANIFEST_VERSION};
use crate::error::{DmeError, Result};
use crate::imageio::transfer::{linear_to_srgb, srgb_to_linear};
use crate::plane::Plane;

pub use deadleaves::{dead_leaves, dead_leaves_scaled, DeadLeavesConfig};
pub use maps::{random_map, MapKind};
pub use sources::{sharpness, ScreenConfig, SharpSources};

/// Where the blur is applied (docs/DESIGN.md §9).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BlurSpace {
    /// As a lens does: on linear light (the sharp source decoded from sRGB), then a camera
    /// develops it (noise, tone curve, 8 bits, maybe sharpening and JPEG).
    Linear,
    /// On the stored values, as the paper's benchmark does (its Tables 5–7).
    Encoded,
}

impl std::str::FromStr for BlurSpace {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "linear" => Ok(BlurSpace::Linear),
            "encoded" => Ok(BlurSpace::Encoded),
            other => Err(format!("unknown blur space '{other}' (linear or encoded)")),
        }
    }
}

#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub seed: u64,
    /// Blur in linear light (default) or on the stored values (the paper's protocol).
    pub blur_space: BlurSpace,
    /// With linear blur: the cameras drawn per image (clean only when `None`).
    pub camera: Option<CameraOptions>,
    /// Number of images (paper: 125).
    pub count: usize,
    /// How many of them form the test split (paper: 25); the rest are "train".
    pub test_count: usize,
    /// Side of the square images (paper: 239), before `scale`.
    pub size: usize,
    /// The same scenes `scale` times larger (1–8): images of `size·scale` pixels, radii
    /// `scale` times larger (0.5·scale … 6·scale px); for testing the scale pyramid.
    pub scale: usize,
    /// σ of the added white noise on [0, 1] intensities (0 = none).
    pub noise_sigma: f32,
    /// Share of the radius draws inside the depth of field, clamped to 0.5 px (see
    /// [`random_map`]; 0 = radii uniform on [0.5, 6]).
    pub in_focus: f32,
    /// Add the layered kind (occluding foreground objects) to the paper's three, in equal
    /// numbers (see [`layered`]).
    pub layered: bool,
    /// Folder of sharp photographs; `None` = procedural dead leaves.
    pub sources: Option<PathBuf>,
    pub screen: ScreenConfig,
    pub dead_leaves: DeadLeavesConfig,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            seed: 1,
            blur_space: BlurSpace::Linear,
            camera: None,
            count: 125,
            test_count: 25,
            size: 239,
            scale: 1,
            noise_sigma: 0.0,
            in_focus: 0.0,
            layered: false,
            sources: None,
            screen: ScreenConfig::default(),
            dead_leaves: DeadLeavesConfig::default(),
        }
    }
}

/// Test images for a test fraction, rounded to the nearest count.
pub fn test_count_for(count: usize, test_fraction: f64) -> usize {
    ((count as f64 * test_fraction.clamp(0.0, 1.0)).round() as usize).min(count)
}

/// Kind and split of every image: kinds cycle through `kinds` (equal numbers, ±1); the test
/// images are spread over the kinds in proportion (largest remainder), and within a kind they
/// are its last images.
pub fn plan(count: usize, test_count: usize, kinds: &[MapKind]) -> Vec<(MapKind, &'static str)> {
    let n = kinds.len();
    let per_image: Vec<MapKind> = (0..count).map(|i| kinds[i % n]).collect();
    let per_kind: Vec<usize> = (0..n)
        .map(|k| per_image.iter().filter(|&&m| m == kinds[k]).count())
        .collect();
    let mut test: Vec<usize> = per_kind
        .iter()
        .map(|&c| c * test_count / count.max(1))
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    // Largest remainder first; ties go to the earlier kind.
    order.sort_by_key(|&k| std::cmp::Reverse((per_kind[k] * test_count) % count.max(1)));
    let mut left = test_count - test.iter().sum::<usize>();
    for &k in order.iter().cycle() {
        if left == 0 {
            break;
        }
        if test[k] < per_kind[k] {
            test[k] += 1;
            left -= 1;
        }
    }
    let mut seen = vec![0usize; n];
    per_image
        .into_iter()
        .enumerate()
        .map(|(i, kind)| {
            let k = i % n;
            seen[k] += 1;
            let split = if seen[k] > per_kind[k] - test[k] {
                "test"
            } else {
                "train"
            };
            (kind, split)
        })
        .collect()
}

/// The kinds a set of `opts` cycles through.
pub fn kinds_of(opts: &SynthOptions) -> &'static [MapKind] {
    if opts.layered {
        &MapKind::WITH_LAYERED
    } else {
        &MapKind::ALL
    }
}

/// One generated sample, before it is written.
pub struct Sample {
    /// The sharp image, encoded as stored (sRGB values for linear-light sets).
    pub sharp: Plane,
    /// The image as stored: blurred, noise added, encoded (and decoded JPEG, if any).
    pub blurred: Plane,
    pub truth: Plane,
    /// Where the sharp crop came from ("dead-leaves" or "file@x,y").
    pub origin: String,
    /// The camera that developed a linear-light image.
    pub camera: Option<Camera>,
    /// The JPEG file, when the camera saved one.
    pub jpeg: Option<Vec<u8>>,
}

/// The random stream of image `index`: independent of every other image and of thread count.
pub fn image_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// Generate image `index` of the set (sharp source, map of `kind`, blur, noise).
pub fn make_sample(
    index: usize,
    kind: MapKind,
    opts: &SynthOptions,
    sources: Option<&SharpSources>,
) -> Result<Sample> {
    let mut rng = image_rng(opts.seed, index);
    // The layered kind renders a margin around the image and crops it away.
    let side = if kind == MapKind::Layered {
        opts.size + 2 * layered::LAYER_MARGIN
    } else {
        opts.size
    };
    let scale = opts.scale.max(1);
    let source = |rng: &mut ChaCha8Rng| -> Result<(Plane, String)> {
        let (crop, origin) = match sources {
            Some(src) => {
                // Photographs at their own resolution: a crop `scale` times larger (an
                // upsampled photograph would be soft).
                let (crop, path, (x, y)) = src.random_crop(side * scale, &opts.screen, rng)?;
                let rel = path.strip_prefix(&src.dir).unwrap_or(path);
                (crop, format!("{}@{x},{y}", rel.display()))
            }
            None => (
                dead_leaves_scaled(side, scale, &opts.dead_leaves, rng),
                "dead-leaves".to_string(),
            ),
        };
        // Quantise the source as the PNG will store it, so sharp/<id>.png is exactly the
        // blur input.
        Ok((
            crop.map(|v| (v.clamp(0.0, 1.0) * 65535.0).round() / 65535.0),
            origin,
        ))
    };
    let (sharp, mut origin) = source(&mut rng)?;
    let linear = opts.blur_space == BlurSpace::Linear;
    // Linear-light sets: the crop's stored values are sRGB; the lens blurs their light.
    let to_light = |p: Plane| if linear { p.map(srgb_to_linear) } else { p };
    let (sharp, mut blurred, truth) = if kind == MapKind::Layered {
        let (foreground, front) = source(&mut rng)?;
        origin = format!("{origin} behind {front}");
        let mut scene = layered::compose(sharp, &foreground, &mut rng);
        scene.sharp = to_light(scene.sharp);
        layered::render(&scene, opts.size)?
    } else {
        let truth = random_map(kind, opts.size, opts.in_focus, &mut rng);
        let truth = if scale > 1 {
            let big = crate::pyramid::resample(&truth, opts.size * scale, opts.size * scale);
            big.map(|r| quantise_radius_to(r * scale as f32, MAX_RADIUS * scale as f64) as f32)
        } else {
            truth
        };
        let sharp = to_light(sharp);
        let blurred = gather_blur_up_to(&sharp, &truth, MAX_RADIUS * scale as f64)?;
        (sharp, blurred, truth)
    };
    if linear {
        let camera = match &opts.camera {
            Some(c) => c.draw(&mut rng),
            None => Camera::clean(),
        };
        let developed = develop(std::slice::from_ref(&blurred), &camera, &mut rng)?;
        let sharp = sharp.map(|l| (linear_to_srgb(l) * 65535.0).round() / 65535.0);
        return Ok(Sample {
            sharp,
            blurred: developed.planes.into_iter().next().expect("one plane"),
            truth,
            origin,
            camera: Some(camera),
            jpeg: developed.jpeg,
        });
    }
    if opts.noise_sigma > 0.0 {
        let normal = Normal::new(0.0f32, opts.noise_sigma)
            .map_err(|e| DmeError::Config(format!("noise sigma {}: {e}", opts.noise_sigma)))?;
        for v in &mut blurred.data {
            *v += normal.sample(&mut rng);
        }
    }
    let blurred = blurred.map(|v| v.clamp(0.0, 1.0));
    Ok(Sample {
        sharp,
        blurred,
        truth,
        origin,
        camera: None,
        jpeg: None,
    })
}

/// Most images in one synthetic dataset.
pub const MAX_COUNT: usize = 100_000;
/// Largest side of a synthetic image.
pub const MAX_SIZE: usize = 4096;

fn validate(opts: &SynthOptions) -> Result<()> {
    if opts.count == 0 {
        return Err(DmeError::Config(
            "the dataset needs at least one image".into(),
        ));
    }
    if opts.test_count > opts.count {
        return Err(DmeError::Config(format!(
            "{} test images requested out of {}",
            opts.test_count, opts.count
        )));
    }
    if opts.count > MAX_COUNT {
        return Err(DmeError::Config(format!(
            "{} images requested: at most {MAX_COUNT} per dataset",
            opts.count
        )));
    }
    if !(16..=MAX_SIZE).contains(&opts.size) {
        return Err(DmeError::Config(format!(
            "image size {} is outside 16-{MAX_SIZE} pixels",
            opts.size
        )));
    }
    if !(opts.noise_sigma >= 0.0 && opts.noise_sigma.is_finite()) {
        return Err(DmeError::Config(format!(
            "noise sigma must be a finite number ≥ 0, got {}",
            opts.noise_sigma
        )));
    }
    if opts.blur_space == BlurSpace::Linear && opts.noise_sigma > 0.0 {
        return Err(DmeError::Config(
            "white noise on stored values is the encoded protocol's: with linear blur, the \
             camera adds its noise (--camera)"
                .into(),
        ));
    }
    if let Some(c) = &opts.camera {
        if opts.blur_space == BlurSpace::Encoded {
            return Err(DmeError::Config(
                "a camera develops linear light: it needs --blur-space linear".into(),
            ));
        }
        c.validate()?;
    }
    if !(1..=8).contains(&opts.scale) {
        return Err(DmeError::Config(format!(
            "scale {} is outside 1-8",
            opts.scale
        )));
    }
    if opts.scale > 1 && opts.layered {
        return Err(DmeError::Config(
            "the layered kind is not made at a scale: leave out --layered or --scale".into(),
        ));
    }
    if opts.size * opts.scale > MAX_SIZE {
        return Err(DmeError::Config(format!(
            "image size {}×{} is above {MAX_SIZE} pixels",
            opts.size, opts.scale
        )));
    }
    if !(0.0..=0.5).contains(&opts.in_focus) {
        return Err(DmeError::Config(format!(
            "the in-focus share must be within [0, 0.5], got {}",
            opts.in_focus
        )));
    }
    Ok(())
}

fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| DmeError::output(path, e.to_string()).with_source(e))
}

/// Generate the whole set into `out` and write its manifest last (so a failed run leaves no
/// manifest claiming files that are not there). Returns the manifest.
pub fn write_synthetic_set(out: &Path, opts: &SynthOptions, progress: bool) -> Result<Manifest> {
    validate(opts)?;
    let sources = opts
        .sources
        .as_deref()
        .map(|d| {
            let margin = if opts.layered {
                2 * layered::LAYER_MARGIN
            } else {
                0
            };
            SharpSources::load(d, opts.size + margin)
        })
        .transpose()?;
    for sub in ["", "images", "gt", "sharp"] {
        create_dir(&out.join(sub))?;
    }
    let digits = (opts.count.max(1) as f64).log10().floor() as usize + 1;
    let digits = digits.max(4);
    let plan = plan(opts.count, opts.test_count, kinds_of(opts));
    let bar = progress_bar(progress, opts.count as u64, "synth");
    let entries: Vec<Entry> = plan
        .par_iter()
        .enumerate()
        .map(|(i, &(kind, split))| {
            let id = format!("{:0digits$}", i + 1);
            let sample = make_sample(i, kind, opts, sources.as_ref())?;
            let gt = format!("gt/{id}.exr");
            let sharp = format!("sharp/{id}.png");
            let image = match &sample.jpeg {
                Some(bytes) => {
                    let image = format!("images/{id}.jpg");
                    crate::imageio::write_bytes_atomic(&out.join(&image), bytes)?;
                    image
                }
                None => {
                    let image = format!("images/{id}.png");
                    // Linear-light sets are what a camera stores: 8 bits.
                    let bits = if sample.camera.is_some() { 8 } else { 16 };
                    crate::imageio::write_grey_png(&out.join(&image), &sample.blurred, bits)?;
                    image
                }
            };
            crate::imageio::write_exr(&out.join(&gt), &sample.truth)?;
            crate::imageio::write_grey_png(&out.join(&sharp), &sample.sharp, 16)?;
            bar.inc(1);
            Ok(Entry {
                id,
                image,
                ground_truth: gt,
                kind: kind.name().to_string(),
                split: split.to_string(),
                sharp: Some(sharp),
                noise_sigma: opts.noise_sigma,
                condition: sample.camera.as_ref().map(|c| c.condition().to_string()),
                camera: sample
                    .camera
                    .as_ref()
                    .and_then(|c| serde_json::to_value(c).ok()),
            })
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let source_name = match &opts.sources {
        Some(d) => d.display().to_string(),
        None => "dead-leaves".to_string(),
    };
    let manifest = Manifest {
        version: MANIFEST_VERSION,
        transfer: (opts.blur_space == BlurSpace::Linear).then_some(crate::imageio::Transfer::Srgb),
        name: format!("synthetic ({source_name}, seed {})", opts.seed),
        generator: serde_json::json!({
            "program": "dme synth",
            "dme_version": env!("CARGO_PKG_VERSION"),
            "seed": opts.seed,
            "blur_space": opts.blur_space,
            "camera": opts.camera,
            "count": opts.count,
            "test_count": opts.test_count,
            "size": opts.size,
            "scale": opts.scale,
            "noise_sigma": tidy(opts.noise_sigma),
            "in_focus": tidy(opts.in_focus),
            "layered": opts.layered,
            "sources": source_name,
            "sources_too_small": sources.as_ref().map(|s| s.too_small),
            "r_min": tidy(MIN_RADIUS as f32),
            "r_max": tidy(MAX_RADIUS as f32 * opts.scale as f32),
            "radius_quantum": tidy(RADIUS_STEP as f32),
            "blur": match opts.blur_space {
                BlurSpace::Linear => "per-pixel gather disk (fspecial-equivalent), mirror padding, on linear light (sRGB-decoded sources), then developed by a camera",
                BlurSpace::Encoded => "per-pixel gather disk (fspecial-equivalent), mirror padding, on the stored values",
            },
            "images": match opts.blur_space {
                BlurSpace::Linear => "8-bit grey sRGB PNG, or JPEG when the camera saved one",
                BlurSpace::Encoded => "16-bit grey PNG",
            },
            "screen": if opts.sources.is_some() { serde_json::to_value(&opts.screen).ok() } else { None },
            "dead_leaves": if opts.sources.is_none() { serde_json::to_value(&opts.dead_leaves).ok() } else { None },
        }),
        entries,
    };
    Dataset::write_manifest(out, &manifest)?;
    Ok(manifest)
}

/// An f32 as the f64 with the same shortest decimal form, so JSON shows 0.05, not 0.0500000007.
fn tidy(v: f32) -> f64 {
    v.to_string().parse().unwrap_or(v as f64)
}

pub(crate) use crate::progress::progress_bar;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blur::gather_blur;
    use rand::Rng;

    #[test]
    fn plan_is_balanced_and_stratified() {
        let p = plan(125, 25, &MapKind::ALL);
        let count = |k: MapKind, s: &str| p.iter().filter(|&&(m, t)| m == k && t == s).count();
        let tests: Vec<usize> = MapKind::ALL.iter().map(|&k| count(k, "test")).collect();
        assert_eq!(tests.iter().sum::<usize>(), 25);
        assert!(tests.iter().all(|&t| t == 8 || t == 9), "{tests:?}");
        let totals: Vec<usize> = MapKind::ALL
            .iter()
            .map(|&k| count(k, "test") + count(k, "train"))
            .collect();
        assert_eq!(totals, vec![42, 42, 41]);
        // Degenerate splits.
        assert!(plan(6, 0, &MapKind::ALL).iter().all(|&(_, s)| s == "train"));
        assert!(plan(6, 6, &MapKind::ALL).iter().all(|&(_, s)| s == "test"));
        assert_eq!(
            plan(6, 3, &MapKind::ALL)
                .iter()
                .filter(|&&(_, s)| s == "test")
                .count(),
            3
        );
        // With the layered kind: four kinds, 25 images each, 5 test images each.
        let p = plan(100, 20, &MapKind::WITH_LAYERED);
        for kind in MapKind::WITH_LAYERED {
            assert_eq!(p.iter().filter(|&&(k, _)| k == kind).count(), 25);
            assert_eq!(
                p.iter().filter(|&&(k, s)| k == kind && s == "test").count(),
                5
            );
        }
    }

    #[test]
    fn per_image_streams_differ_and_repeat() {
        let a: u64 = image_rng(5, 0).random();
        let b: u64 = image_rng(5, 1).random();
        let c: u64 = image_rng(5, 0).random();
        assert_ne!(a, b);
        assert_eq!(a, c);
    }

    #[test]
    fn sample_truth_is_what_the_blur_used() {
        let opts = SynthOptions {
            size: 40,
            blur_space: BlurSpace::Encoded,
            ..SynthOptions::default()
        };
        let s = make_sample(0, MapKind::Uniform, &opts, None).unwrap();
        let r = s.truth.get(0, 0);
        let again = gather_blur(&s.sharp, &Plane::filled(40, 40, r)).unwrap();
        assert_eq!(again, s.blurred);
    }

    #[test]
    fn linear_light_is_blurred_then_encoded() {
        let opts = SynthOptions {
            size: 40,
            ..SynthOptions::default()
        };
        let s = make_sample(0, MapKind::Uniform, &opts, None).unwrap();
        assert_eq!(s.camera, Some(Camera::clean()));
        let r = s.truth.get(0, 0);
        let light = gather_blur(&s.sharp.map(srgb_to_linear), &Plane::filled(40, 40, r)).unwrap();
        // The stored image is that light in sRGB, to within the 8-bit step (and the 16-bit
        // rounding of the sharp source).
        for (got, want) in s.blurred.data.iter().zip(&light.data) {
            assert!(
                (got - linear_to_srgb(*want)).abs() <= 0.6 / 255.0,
                "{got} vs {want}"
            );
        }
        // The encoded blur is a different image.
        let encoded = make_sample(
            0,
            MapKind::Uniform,
            &SynthOptions {
                blur_space: BlurSpace::Encoded,
                ..opts.clone()
            },
            None,
        )
        .unwrap();
        let diff: f32 = encoded
            .blurred
            .data
            .iter()
            .zip(&s.blurred.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(diff > 0.01, "{diff}");
    }
}

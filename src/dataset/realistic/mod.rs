//! Realistic defocus benchmark (DESIGN.md §6): real optical defocus from light fields by
//! shift-and-add refocusing ([`lightfield`]), and occlusion-aware layered rendering of real
//! RGB-D scenes through a thin lens ([`rgbd`], scenes bundled in `fixtures/rgbd/`, see
//! [`scenes`]). Each set is written twice, clean and with white noise, as datasets.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::dataset::camera::{add_encoded_noise, develop, Camera};
use crate::dataset::manifest::{Dataset, Entry, Manifest, MANIFEST_VERSION};
use crate::dataset::synthetic::BlurSpace;
use crate::error::{DmeError, Result};
use crate::imageio::transfer::srgb_to_linear;
use crate::imageio::{write_color_png, write_exr};
use crate::plane::Plane;

pub mod lightfield;
pub mod pfm;
pub mod rgbd;
pub mod scenes;

/// Version of the set's recipe: bump it whenever the same seed would give different files, so
/// cached copies are rebuilt.
pub const SET_VERSION: u32 = 3;
/// Blur radius quantisation of the RGB-D layers, in pixels.
pub const RGBD_RADIUS_STEP: f32 = 0.05;
/// File written last into a complete cached set; holds the cache key.
pub const COMPLETE_MARKER: &str = "COMPLETE";

/// A rectangle of pixels: top-left corner and size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub x0: usize,
    pub y0: usize,
    pub width: usize,
    pub height: usize,
}

impl Rect {
    pub fn new(x0: usize, y0: usize, width: usize, height: usize) -> Rect {
        Rect {
            x0,
            y0,
            width,
            height,
        }
    }
}

#[derive(Clone, Debug)]
pub struct RealisticOptions {
    pub seed: u64,
    /// Images per set (the paper's realistic set has 22).
    pub count: usize,
    /// Side of the square images (360 in the paper). The bundled RGB-D scene is smaller once
    /// downscaled to be sharp: its images are as large as it allows (236 px) when this is more.
    pub size: usize,
    /// Noise σ of the noisy copy, on [0, 1] intensities (1/255 in the paper).
    pub noise_sigma: f32,
    /// HCI light-field scenes to refocus; `None` = the RGB-D scenes bundled in `fixtures/`.
    pub lightfield_dir: Option<PathBuf>,
    /// Blur (refocus, render) in linear light, the sets being `clean/` (8-bit sRGB) and
    /// `camera/` ([`Camera::moderate_iso_jpeg`]); or on the stored values, as the paper does,
    /// the sets being `clean/` and `noisy/` (white noise of σ [`Self::noise_sigma`]).
    pub blur_space: BlurSpace,
}

impl Default for RealisticOptions {
    fn default() -> Self {
        RealisticOptions {
            seed: 1,
            count: 22,
            size: 360,
            noise_sigma: 1.0 / 255.0,
            lightfield_dir: None,
            blur_space: BlurSpace::Linear,
        }
    }
}

impl RealisticOptions {
    fn validate(&self) -> Result<()> {
        if self.count == 0 {
            return Err(DmeError::Config(
                "the realistic set needs at least one image".into(),
            ));
        }
        if self.size < 16 {
            return Err(DmeError::Config(format!(
                "image size {} is too small (at least 16 pixels)",
                self.size
            )));
        }
        if !(self.noise_sigma.is_finite() && self.noise_sigma >= 0.0) {
            return Err(DmeError::Config(format!(
                "noise σ {} must be a non-negative number",
                self.noise_sigma
            )));
        }
        Ok(())
    }
}

/// One image of a realistic set, before it is written.
struct Sample {
    id: String,
    kind: &'static str,
    image: Vec<Plane>,
    ground_truth: Plane,
    sharp: Vec<Plane>,
    settings: serde_json::Value,
}

/// An independent random stream per image and purpose, so images can be made in any order.
fn stream(seed: u64, index: usize, purpose: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(((index as u64) << 8) | purpose);
    rng
}

fn flipped(planes: Vec<Plane>, flip: bool) -> Vec<Plane> {
    if flip {
        planes.iter().map(rgbd::flip_horizontal).collect()
    } else {
        planes
    }
}

/// Write the realistic set as two datasets, `out/clean` and `out/noisy` (manifest, PNG images,
/// EXR ground truth, sharp sources). Deterministic for a seed.
pub fn write_realistic_set(out: &Path, opts: &RealisticOptions, progress: bool) -> Result<()> {
    opts.validate()?;
    let bar = if progress {
        indicatif::ProgressBar::new(opts.count as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_message("rendering the realistic set");
    let writer = SetWriter::create(out, opts)?;
    let (name, generator, entries) = match &opts.lightfield_dir {
        Some(dir) => write_lightfield_set(dir, opts, &writer, &bar)?,
        None => write_rgbd_set(opts, &writer, &bar)?,
    };
    bar.finish_and_clear();
    writer.write_manifests(&name, generator, entries, opts.noise_sigma)
}

type SetParts = (String, serde_json::Value, Vec<(Entry, serde_json::Value)>);

fn write_rgbd_set(
    opts: &RealisticOptions,
    writer: &SetWriter,
    bar: &indicatif::ProgressBar,
) -> Result<SetParts> {
    let scenes = scenes::bundled_scenes()?;
    let side = scenes::rgbd_image_side(&scenes, opts.size);
    let entries = (0..opts.count)
        .into_par_iter()
        .map(|i| {
            let scene = &scenes[i % scenes.len()];
            let shot = scenes::draw_rgbd_shot(scene, side, &mut stream(opts.seed, i, 0));
            let rect = shot.rect();
            // Render the crop with a margin, so blur at its edges sees the scene beyond them.
            let m = scenes::RENDER_MARGIN;
            let outer = Rect::new(
                rect.x0 - m,
                rect.y0 - m,
                (rect.width + 2 * m).min(scene.width() - (rect.x0 - m)),
                (rect.height + 2 * m).min(scene.height() - (rect.y0 - m)),
            );
            let mut region = scene.crop(outer);
            if opts.blur_space == BlurSpace::Linear {
                region.image = region.image.iter().map(|p| p.map(srgb_to_linear)).collect();
            }
            let rendered = rgbd::render_layered(&region, shot.lens, RGBD_RADIUS_STEP);
            let inner = |p: &Plane| p.crop(m, m, rect.width, rect.height);
            let sample = Sample {
                id: format!("rgbd-{i:02}-{}", scene.name),
                kind: "rgbd",
                image: flipped(rendered.image.iter().map(inner).collect(), shot.flip),
                ground_truth: flipped(vec![inner(&rendered.ground_truth)], shot.flip).remove(0),
                sharp: flipped(scene.crop(rect).image, shot.flip),
                settings: serde_json::to_value(&shot).unwrap_or_default(),
            };
            let entry = writer.write_sample(&sample, opts, i)?;
            bar.inc(1);
            Ok(entry)
        })
        .collect::<Result<Vec<_>>>()?;
    let generator = serde_json::json!({
        "generator": "dme realistic rgbd",
        "blur_space": opts.blur_space,
        "version": SET_VERSION,
        "seed": opts.seed,
        "count": opts.count,
        "size": side,
        "noise_sigma": opts.noise_sigma,
        "scene_scale": scenes::BUNDLED_SCENE_SCALE,
        "radius_step": RGBD_RADIUS_STEP,
        "sources": "Middlebury 2014 Motorcycle (Scharstein et al., GCPR 2014), via scikit-image",
    });
    Ok((
        format!("realistic rgbd (seed {})", opts.seed),
        generator,
        entries,
    ))
}

fn write_lightfield_set(
    dir: &Path,
    opts: &RealisticOptions,
    writer: &SetWriter,
    bar: &indicatif::ProgressBar,
) -> Result<SetParts> {
    let scene_dirs = lightfield::find_hci_scenes(dir)?;
    let mut entries: Vec<Option<(Entry, serde_json::Value)>> = vec![None; opts.count];
    // One scene in memory at a time (81 views each).
    for (s, scene_dir) in scene_dirs.iter().enumerate() {
        let indices: Vec<usize> = (s..opts.count).step_by(scene_dirs.len()).collect();
        if indices.is_empty() {
            continue;
        }
        let lf = lightfield::LightField::load_hci(scene_dir)?;
        let side = opts.size.min(lf.width).min(lf.height);
        let done = indices
            .par_iter()
            .map(|&i| {
                let shot =
                    lightfield::draw_lightfield_shot(&lf, side, &mut stream(opts.seed, i, 0));
                let rect = shot.rect();
                let disparity = lf.disparity.crop(rect.x0, rect.y0, rect.width, rect.height);
                let gt = lightfield::refocus_ground_truth(
                    &disparity,
                    shot.focus_disparity,
                    shot.aperture_views,
                );
                let sample = Sample {
                    id: format!("lightfield-{i:02}-{}", lf.name),
                    kind: "lightfield",
                    image: flipped(
                        lf.refocus(
                            shot.focus_disparity,
                            shot.aperture_views,
                            rect,
                            opts.blur_space == BlurSpace::Linear,
                        ),
                        shot.flip,
                    ),
                    ground_truth: flipped(vec![gt], shot.flip).remove(0),
                    sharp: flipped(lf.centre_view(rect), shot.flip),
                    settings: serde_json::to_value(&shot).unwrap_or_default(),
                };
                let entry = writer.write_sample(&sample, opts, i)?;
                bar.inc(1);
                Ok((i, entry))
            })
            .collect::<Result<Vec<_>>>()?;
        for (i, entry) in done {
            entries[i] = Some(entry);
        }
    }
    let names: Vec<String> = scene_dirs
        .iter()
        .filter_map(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let generator = serde_json::json!({
        "generator": "dme realistic lightfield",
        "blur_space": opts.blur_space,
        "version": SET_VERSION,
        "seed": opts.seed,
        "count": opts.count,
        "size": opts.size,
        "noise_sigma": opts.noise_sigma,
        "scenes": names,
        "sources": "HCI 4D Light Field Benchmark (Honauer et al., ACCV 2016), CC BY-NC-SA 4.0",
    });
    Ok((
        format!("realistic lightfield (seed {})", opts.seed),
        generator,
        entries.into_iter().flatten().collect(),
    ))
}

/// Writes the files of both datasets (`clean/`, `noisy/`) and, last, their manifests.
struct SetWriter {
    clean: PathBuf,
    noisy: PathBuf,
    linear: bool,
}

const IMAGE_DIR: &str = "images";
const TRUTH_DIR: &str = "ground_truth";
const SHARP_DIR: &str = "sharp";

impl SetWriter {
    fn create(out: &Path, opts: &RealisticOptions) -> Result<SetWriter> {
        let linear = opts.blur_space == BlurSpace::Linear;
        let writer = SetWriter {
            clean: out.join("clean"),
            noisy: out.join(noisy_name(opts.blur_space)),
            linear,
        };
        for set in [&writer.clean, &writer.noisy] {
            for sub in [IMAGE_DIR, TRUTH_DIR, SHARP_DIR] {
                let d = set.join(sub);
                std::fs::create_dir_all(&d)
                    .map_err(|e| DmeError::output(&d, e.to_string()).with_source(e))?;
            }
        }
        Ok(writer)
    }

    /// Write one sample's files into both datasets; returns its manifest entry (clean) and
    /// its settings.
    fn write_sample(
        &self,
        s: &Sample,
        opts: &RealisticOptions,
        index: usize,
    ) -> Result<(Entry, serde_json::Value)> {
        let image = format!("{IMAGE_DIR}/{}.png", s.id);
        let truth = format!("{TRUTH_DIR}/{}.exr", s.id);
        let sharp = format!("{SHARP_DIR}/{}.png", s.id);
        let mut rng = stream(opts.seed, index, 1);
        // The camera's version is its JPEG file, as a camera stores it.
        let (clean, noisy, noisy_jpeg) = if self.linear {
            let clean = develop(&s.image, &Camera::clean(), &mut rng)?.planes;
            let camera = develop(&s.image, &Camera::moderate_iso_jpeg(), &mut rng)?;
            (clean, camera.planes, camera.jpeg)
        } else {
            (
                s.image.clone(),
                add_encoded_noise(&s.image, opts.noise_sigma, &mut rng)?,
                None,
            )
        };
        for (set, pixels, jpeg) in [
            (&self.clean, &clean, None),
            (&self.noisy, &noisy, noisy_jpeg.as_ref()),
        ] {
            match jpeg {
                Some(bytes) => {
                    crate::imageio::write_bytes_atomic(&set.join(jpeg_image_path(&image)), bytes)?
                }
                None => write_color_png(&set.join(&image), pixels, 8)?,
            }
            write_exr(&set.join(&truth), &s.ground_truth)?;
            write_color_png(&set.join(&sharp), &s.sharp, 8)?;
        }
        let entry = Entry {
            id: s.id.clone(),
            image,
            ground_truth: truth,
            kind: s.kind.into(),
            split: "test".into(),
            sharp: Some(sharp),
            noise_sigma: 0.0,
            condition: None,
            camera: None,
        };
        let mut settings = s.settings.clone();
        if let Some(obj) = settings.as_object_mut() {
            obj.insert("id".into(), s.id.clone().into());
        }
        Ok((entry, settings))
    }

    fn write_manifests(
        &self,
        name: &str,
        generator: serde_json::Value,
        entries: Vec<(Entry, serde_json::Value)>,
        noise_sigma: f32,
    ) -> Result<()> {
        let shots: Vec<serde_json::Value> = entries.iter().map(|(_, s)| s.clone()).collect();
        let mut generator = generator;
        if let Some(obj) = generator.as_object_mut() {
            obj.insert("shots".into(), shots.into());
        }
        let (noisy_sigma, noisy_label) = if self.linear {
            (0.0, "camera")
        } else {
            (noise_sigma, "noisy")
        };
        let camera = serde_json::to_value(Camera::moderate_iso_jpeg()).ok();
        for (dir, sigma, label) in [
            (&self.clean, 0.0, "clean"),
            (&self.noisy, noisy_sigma, noisy_label),
        ] {
            let condition = self.linear.then(|| match label {
                "clean" => Camera::clean().condition().to_string(),
                _ => Camera::moderate_iso_jpeg().condition().to_string(),
            });
            let manifest = Manifest {
                version: MANIFEST_VERSION,
                transfer: self.linear.then_some(crate::imageio::Transfer::Srgb),
                name: format!("{name}, {label}"),
                generator: generator.clone(),
                entries: entries
                    .iter()
                    .map(|(e, _)| Entry {
                        noise_sigma: sigma,
                        condition: condition.clone(),
                        camera: (self.linear && label != "clean")
                            .then(|| camera.clone())
                            .flatten(),
                        image: if self.linear && label != "clean" {
                            jpeg_image_path(&e.image)
                        } else {
                            e.image.clone()
                        },
                        ..e.clone()
                    })
                    .collect(),
            };
            Dataset::write_manifest(dir, &manifest)?;
        }
        Ok(())
    }
}

/// Where a camera's JPEG of the image at `png` (a set-relative `.png` path) is stored.
fn jpeg_image_path(png: &str) -> String {
    match png.strip_suffix(".png") {
        Some(stem) => format!("{stem}.jpg"),
        None => png.to_string(),
    }
}

/// The folder of the bundled set's sets blurred in `space`.
pub fn space_name(space: BlurSpace) -> &'static str {
    match space {
        BlurSpace::Linear => "linear",
        BlurSpace::Encoded => "encoded",
    }
}

/// The folder of a realistic set's noisy version: `camera` in linear light, `noisy` on the
/// stored values.
pub fn noisy_name(space: BlurSpace) -> &'static str {
    match space {
        BlurSpace::Linear => "camera",
        BlurSpace::Encoded => "noisy",
    }
}

/// The default cache directory of the bundled set: `realistic-vN` in [`crate::cache_root`].
pub fn default_cache_dir() -> PathBuf {
    crate::cache_root().join(format!("realistic-v{SET_VERSION}"))
}

/// What a complete cached set must have been built from.
fn cache_key(opts: &RealisticOptions) -> String {
    format!(
        "dme realistic set v{SET_VERSION}; rgbd; linear and encoded; seed {}; count {}; size {}; noise {}; fixtures {:08x}\n",
        opts.seed,
        opts.count,
        opts.size,
        opts.noise_sigma,
        scenes::fixture_checksum()
    )
}

/// The bundled realistic set (RGB-D fixtures), built on first use into a cache directory and
/// reused afterwards. Returns the directory holding `linear/{clean,camera}` and
/// `encoded/{clean,noisy}` (see [`RealisticOptions::blur_space`]): `cache_dir` itself
/// when given, else [`default_cache_dir`]. The set is built in a temporary sibling folder that
/// receives its completion marker last and is then renamed into place, so an interrupted
/// build is never mistaken for a complete one.
pub fn bundled_realistic_set(cache_dir: Option<&Path>) -> Result<PathBuf> {
    let dir = cache_dir
        .map(Path::to_path_buf)
        .unwrap_or_else(default_cache_dir);
    let opts = RealisticOptions::default();
    let key = cache_key(&opts);
    let is_complete = |d: &Path| {
        std::fs::read_to_string(d.join(COMPLETE_MARKER)).is_ok_and(|k| k == key)
            && [BlurSpace::Linear, BlurSpace::Encoded]
                .iter()
                .all(|&space| {
                    let sub = d.join(space_name(space));
                    Dataset::open(&sub.join("clean")).is_ok()
                        && Dataset::open(&sub.join(noisy_name(space))).is_ok()
                })
    };
    if is_complete(&dir) {
        return Ok(dir);
    }
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent)
        .map_err(|e| DmeError::output(&parent, e.to_string()).with_source(e))?;
    let building = tempfile::Builder::new()
        .prefix(".dme-realistic-")
        .tempdir_in(&parent)
        .map_err(|e| DmeError::output(&parent, e.to_string()).with_source(e))?;
    for space in [BlurSpace::Linear, BlurSpace::Encoded] {
        let sub = building.path().join(space_name(space));
        std::fs::create_dir_all(&sub)
            .map_err(|e| DmeError::output(&sub, e.to_string()).with_source(e))?;
        let opts = RealisticOptions {
            blur_space: space,
            ..opts.clone()
        };
        write_realistic_set(&sub, &opts, false)?;
    }
    let marker = building.path().join(COMPLETE_MARKER);
    std::fs::write(&marker, &key)
        .map_err(|e| DmeError::output(&marker, e.to_string()).with_source(e))?;
    if dir.exists() {
        // A stale or incomplete copy (or one that a concurrent build has just completed).
        if is_complete(&dir) {
            return Ok(dir);
        }
        std::fs::remove_dir_all(&dir)
            .map_err(|e| DmeError::output(&dir, e.to_string()).with_source(e))?;
    }
    let built = building.keep();
    if let Err(e) = std::fs::rename(&built, &dir) {
        let _ = std::fs::remove_dir_all(&built);
        if !is_complete(&dir) {
            return Err(DmeError::output(&dir, e.to_string()).with_source(e));
        }
    }
    Ok(dir)
}

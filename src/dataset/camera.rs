//! What a camera does to the light a lens blurred (docs/DESIGN.md §9): signal-dependent
//! sensor noise in linear light, a tone curve (sRGB), sometimes sharpening, 8-bit values, and
//! often JPEG. Datasets made "in linear light" pass their blurred light through [`develop`],
//! with a [`Camera`] drawn per image by [`CameraOptions::draw`] and recorded in the manifest.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{DmeError, Result};
use crate::imageio::transfer::linear_to_srgb;
use crate::plane::Plane;

/// One camera's settings for one image.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Shot-noise gain a and read-noise variance b: σ²(I) = a·I + b in linear light [0, 1].
    pub shot: f64,
    pub read: f64,
    /// Unsharp-mask amount (0 = none), applied to the encoded values with a 1-px Gaussian.
    pub sharpen: f64,
    /// JPEG quality, if the camera saved a JPEG.
    pub jpeg_quality: Option<u8>,
}

impl Camera {
    /// A camera that only encodes and quantises (no noise, no sharpening, no JPEG).
    pub fn clean() -> Camera {
        Camera::default()
    }

    /// A phone or compact camera at a moderately high ISO, saving JPEG at quality 90: the
    /// camera version of the realistic sets.
    pub fn moderate_iso_jpeg() -> Camera {
        Camera {
            shot: 4e-3,
            read: 2e-5,
            sharpen: 0.0,
            jpeg_quality: Some(90),
        }
    }

    /// The condition this camera makes, as the evaluation groups images: "clean", "noise",
    /// "jpeg" or "noise+jpeg".
    pub fn condition(&self) -> &'static str {
        match (
            self.shot > 0.0 || self.read > 0.0,
            self.jpeg_quality.is_some(),
        ) {
            (false, false) => "clean",
            (true, false) => "noise",
            (false, true) => "jpeg",
            (true, true) => "noise+jpeg",
        }
    }
}

/// How cameras are drawn for a dataset: each image independently.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraOptions {
    /// Share of images with no sensor noise (only the 8-bit encoding).
    pub clean_share: f64,
    /// Shot-noise gain range (log-uniform): from a large sensor at base ISO to a phone at
    /// high ISO. The read noise follows the shot noise as measured on real sensors (a log-linear
    /// relation with scatter), so a draw is one ISO-like level.
    pub shot_range: (f64, f64),
    /// Share of images saved as JPEG, and their quality range.
    pub jpeg_share: f64,
    pub jpeg_quality: (u8, u8),
    /// Share of images sharpened, and the unsharp-mask amount range.
    pub sharpen_share: f64,
    pub sharpen_amount: (f64, f64),
}

impl Default for CameraOptions {
    fn default() -> Self {
        CameraOptions {
            clean_share: 0.25,
            shot_range: (1e-4, 1.2e-2),
            jpeg_share: 0.5,
            jpeg_quality: (70, 100),
            sharpen_share: 0.3,
            sharpen_amount: (0.2, 0.8),
        }
    }
}

impl CameraOptions {
    /// Cameras that only encode (every image clean).
    pub fn clean_only() -> CameraOptions {
        CameraOptions {
            clean_share: 1.0,
            jpeg_share: 0.0,
            sharpen_share: 0.0,
            ..CameraOptions::default()
        }
    }

    pub fn validate(&self) -> Result<()> {
        let share = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(DmeError::Config(format!("{name} {v} must be in [0, 1]")))
            }
        };
        share("clean share", self.clean_share)?;
        share("JPEG share", self.jpeg_share)?;
        share("sharpening share", self.sharpen_share)?;
        let (lo, hi) = self.shot_range;
        if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
            return Err(DmeError::Config(format!(
                "shot-noise range {lo}..{hi} must satisfy 0 < min <= max <= 1"
            )));
        }
        let (qlo, qhi) = self.jpeg_quality;
        if !(1 <= qlo && qlo <= qhi && qhi <= 100) {
            return Err(DmeError::Config(format!(
                "JPEG quality range {qlo}..{qhi} must lie in 1-100"
            )));
        }
        let (alo, ahi) = self.sharpen_amount;
        if !(0.0 <= alo && alo <= ahi && ahi <= 3.0) {
            return Err(DmeError::Config(format!(
                "sharpening range {alo}..{ahi} must lie in 0-3"
            )));
        }
        Ok(())
    }

    /// Draw one image's camera.
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> Camera {
        let noisy = rng.random::<f64>() >= self.clean_share;
        let (shot, read) = if noisy {
            let (lo, hi) = self.shot_range;
            let log_shot = lo.ln() + rng.random::<f64>() * (hi / lo).ln();
            let scatter: f64 = StandardNormal.sample(rng);
            let log_read = 2.18 * log_shot + 1.2 + 0.26 * scatter;
            (log_shot.exp(), log_read.exp())
        } else {
            (0.0, 0.0)
        };
        let sharpen = if rng.random::<f64>() < self.sharpen_share {
            let (lo, hi) = self.sharpen_amount;
            lo + rng.random::<f64>() * (hi - lo)
        } else {
            0.0
        };
        let jpeg_quality = (rng.random::<f64>() < self.jpeg_share)
            .then(|| rng.random_range(self.jpeg_quality.0..=self.jpeg_quality.1));
        Camera {
            shot,
            read,
            sharpen,
            jpeg_quality,
        }
    }
}

/// A developed image: its 8-bit encoded planes, and the JPEG file when the camera saves one
/// (its planes are then the decoded JPEG).
pub struct Developed {
    pub planes: Vec<Plane>,
    pub jpeg: Option<Vec<u8>>,
}

/// Noise, tone curve, sharpening, 8 bits and JPEG, on linear-light planes (1 grey or 3 RGB).
pub fn develop(linear: &[Plane], camera: &Camera, rng: &mut ChaCha8Rng) -> Result<Developed> {
    let mut planes: Vec<Plane> = linear.to_vec();
    if camera.shot > 0.0 || camera.read > 0.0 {
        for p in &mut planes {
            for v in &mut p.data {
                let sd = (camera.shot * v.max(0.0) as f64 + camera.read).sqrt() as f32;
                let z: f32 = StandardNormal.sample(rng);
                *v = (*v + sd * z).max(0.0);
            }
        }
    }
    for p in &mut planes {
        *p = p.map(|v| linear_to_srgb(v.clamp(0.0, 1.0)));
    }
    if camera.sharpen > 0.0 {
        let taps = crate::psf::gaussian_1d(1.0, 3);
        for p in &mut planes {
            let smooth = crate::edge::filters::separable(p, &taps, &taps);
            let a = camera.sharpen as f32;
            for (v, s) in p.data.iter_mut().zip(&smooth.data) {
                *v += a * (*v - s);
            }
        }
    }
    for p in &mut planes {
        *p = p.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() / 255.0);
    }
    let Some(quality) = camera.jpeg_quality else {
        return Ok(Developed { planes, jpeg: None });
    };
    let bytes = encode_jpeg(&planes, quality)?;
    let decoded = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)
        .map_err(|e| DmeError::Other(format!("JPEG round trip: {e}")))?;
    let planes = if planes.len() == 1 {
        let l = decoded.to_luma32f();
        vec![Plane::from_vec(
            l.width() as usize,
            l.height() as usize,
            l.into_raw(),
        )]
    } else {
        let rgb = decoded.to_rgb32f();
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let raw = rgb.into_raw();
        (0..3)
            .map(|c| Plane::from_vec(w, h, raw.iter().skip(c).step_by(3).copied().collect()))
            .collect()
    };
    Ok(Developed {
        planes,
        jpeg: Some(bytes),
    })
}

fn encode_jpeg(planes: &[Plane], quality: u8) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let (w, h) = (planes[0].width, planes[0].height);
    let n = w * h;
    let data: Vec<u8> = (0..n)
        .flat_map(|i| {
            planes
                .iter()
                .map(move |p| (p.data[i] * 255.0).round() as u8)
        })
        .collect();
    let colour = if planes.len() == 1 {
        image::ExtendedColorType::L8
    } else {
        image::ExtendedColorType::Rgb8
    };
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .write_image(&data, w as u32, h as u32, colour)
        .map_err(|e| DmeError::Other(format!("JPEG encoding: {e}")))?;
    Ok(bytes)
}

/// Gaussian noise of one σ on encoded values: the paper's noisy benchmark (§4.1).
pub fn add_encoded_noise(planes: &[Plane], sigma: f32, rng: &mut ChaCha8Rng) -> Result<Vec<Plane>> {
    if sigma == 0.0 {
        return Ok(planes.to_vec());
    }
    let normal =
        Normal::new(0.0f32, sigma).map_err(|e| DmeError::Config(format!("noise σ: {e}")))?;
    let mut noisy = planes.to_vec();
    for plane in &mut noisy {
        for v in &mut plane.data {
            *v = (*v + normal.sample(rng)).clamp(0.0, 1.0);
        }
    }
    Ok(noisy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_camera_is_deterministic_per_seed() {
        let light = Plane::from_fn(40, 30, |x, y| ((x * 7 + y * 3) % 50) as f32 / 50.0);
        let opts = CameraOptions::default();
        let run = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut cam = opts.draw(&mut rng);
            cam.shot = cam.shot.max(1e-3);
            cam.jpeg_quality = Some(85);
            let d = develop(std::slice::from_ref(&light), &cam, &mut rng).unwrap();
            (cam, d.planes, d.jpeg)
        };
        assert_eq!(run(4), run(4));
        assert_ne!(run(4).1, run(5).1);
    }

    #[test]
    fn noise_follows_the_signal_in_linear_light() {
        // Flat patches at two light levels: the shot noise's variance grows with the light.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cam = Camera {
            shot: 4e-3,
            read: 1e-6,
            ..Camera::default()
        };
        let sd_at = |level: f32, rng: &mut ChaCha8Rng| {
            let flat = Plane::filled(200, 200, level);
            let d = develop(&[flat], &cam, rng).unwrap();
            let lin: Vec<f32> = d.planes[0]
                .data
                .iter()
                .map(|&v| crate::imageio::transfer::srgb_to_linear(v))
                .collect();
            let mean = lin.iter().sum::<f32>() / lin.len() as f32;
            (lin.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / lin.len() as f32).sqrt()
        };
        let (dark, bright) = (sd_at(0.05, &mut rng), sd_at(0.5, &mut rng));
        let want = (10.0f32).sqrt();
        assert!((bright / dark - want).abs() < 0.3 * want, "{dark} {bright}");
    }

    #[test]
    fn draws_cover_the_conditions() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let opts = CameraOptions::default();
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..200 {
            let c = opts.draw(&mut rng);
            assert!(c.shot == 0.0 || (1e-4..=1.2e-2).contains(&c.shot));
            seen.insert(c.condition());
        }
        assert_eq!(seen.len(), 4, "{seen:?}");
        opts.validate().unwrap();
    }
}

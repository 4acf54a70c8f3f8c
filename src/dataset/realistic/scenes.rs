//! The RGB-D scenes bundled in `fixtures/rgbd/` (embedded in the binary, so an installed `dme`
//! works anywhere), and how each realistic image is drawn from a scene: crop, flip, focus plane
//! and aperture, all from the seed.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::rgbd::{fill_unknown_disparity, RgbdScene, ThinLens, MAX_RADIUS};
use super::Rect;
use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// Middlebury 2014 "Motorcycle" as shipped in scikit-image (see `fixtures/rgbd/SOURCES.md`).
const MOTORCYCLE_IMAGE: &[u8] = include_bytes!("../../../fixtures/rgbd/motorcycle_left.png");
/// Its disparity as a 16-bit PNG: stored value = disparity × 256, 0 = unknown.
const MOTORCYCLE_DISPARITY: &[u8] = include_bytes!("../../../fixtures/rgbd/motorcycle_disp.png");
/// Scale of the 16-bit disparity fixtures.
pub const DISPARITY_PNG_SCALE: f32 = 256.0;

/// Downscale applied to the bundled scene before rendering, so that the source is as sharp as
/// an all-in-focus image can be (DESIGN.md §6, trap 2): the sharpest scale measured that still
/// leaves crops of a useful size (236 px); below it the estimator's reading of the source no
/// longer falls (docs/RESULTS.md, realistic sets).
pub const BUNDLED_SCENE_SCALE: f64 = 0.5;

/// Pixels kept around a crop so the blur at its edges sees real scene content (disk half-width
/// at r = 6, plus one).
pub const RENDER_MARGIN: usize = 7;

/// A checksum of the embedded fixtures, part of the cache key of the bundled set.
pub fn fixture_checksum() -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(MOTORCYCLE_IMAGE);
    h.update(MOTORCYCLE_DISPARITY);
    h.finalize()
}

/// The bundled scenes at their rendering scale, unknown disparities filled.
pub fn bundled_scenes() -> Result<Vec<RgbdScene>> {
    let scene = decode_scene("motorcycle", MOTORCYCLE_IMAGE, MOTORCYCLE_DISPARITY)?;
    Ok(vec![scene.downscaled(BUNDLED_SCENE_SCALE)])
}

/// Decode an 8-bit RGB image and a 16-bit disparity PNG (value / 256 pixels, 0 = unknown).
pub fn decode_scene(name: &str, image_png: &[u8], disparity_png: &[u8]) -> Result<RgbdScene> {
    let bad = |what: &str, e: image::ImageError| {
        DmeError::Other(format!("bundled scene '{name}': cannot decode {what}: {e}"))
    };
    let rgb = image::load_from_memory(image_png)
        .map_err(|e| bad("image", e))?
        .to_rgb32f();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let mut planes = vec![Plane::new(w, h), Plane::new(w, h), Plane::new(w, h)];
    for (i, px) in rgb.pixels().enumerate() {
        for (plane, &v) in planes.iter_mut().zip(&px.0) {
            plane.data[i] = v;
        }
    }
    let disp = image::load_from_memory(disparity_png)
        .map_err(|e| bad("disparity", e))?
        .to_luma16();
    if (disp.width() as usize, disp.height() as usize) != (w, h) {
        return Err(DmeError::Other(format!(
            "bundled scene '{name}': disparity and image sizes differ"
        )));
    }
    let mut disparity = Plane::from_vec(
        w,
        h,
        disp.into_raw()
            .into_iter()
            .map(|v| {
                if v == 0 {
                    f32::NAN
                } else {
                    v as f32 / DISPARITY_PNG_SCALE
                }
            })
            .collect(),
    );
    fill_unknown_disparity(&mut disparity);
    RgbdScene::new(name, planes, disparity)
}

/// The finite values of a sample, sorted, for [`quantile`].
pub fn sorted_finite(values: &[f32]) -> Vec<f32> {
    let mut v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f32::total_cmp);
    v
}

/// The value below which a fraction `q` of the `sorted` sample lies (nearest rank).
pub fn quantile(sorted: &[f32], q: f64) -> f32 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

/// One RGB-D image of the set: which scene, where, mirrored or not, and the lens.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RgbdShot {
    pub scene: String,
    /// The crop in the (downscaled) scene.
    pub crop: [usize; 4],
    pub flip: bool,
    pub lens: ThinLens,
}

/// Side of the square images drawn from `scenes`: the requested size, or less if the smallest
/// scene (minus the render margin) cannot hold it.
pub fn rgbd_image_side(scenes: &[RgbdScene], requested: usize) -> usize {
    let fit = scenes
        .iter()
        .map(|s| s.width().min(s.height()))
        .min()
        .unwrap_or(0)
        .saturating_sub(2 * RENDER_MARGIN);
    requested.min(fit)
}

/// Draw a shot of `scene`: a crop of side `side` (inside the render margin), a flip, a focus
/// plane between the 5th and 95th percentile of the crop's disparity and an aperture κ that
/// puts the farthest of the crop's 1st/99th percentiles at 60–100 % of the largest radius, so
/// the set covers [0.5, 6] (the rare pixels beyond are rendered and labelled at r = 6).
pub fn draw_rgbd_shot(scene: &RgbdScene, side: usize, rng: &mut ChaCha8Rng) -> RgbdShot {
    let max_x = scene.width() - side - RENDER_MARGIN;
    let max_y = scene.height() - side - RENDER_MARGIN;
    let x0 = rng.random_range(RENDER_MARGIN..=max_x.max(RENDER_MARGIN));
    let y0 = rng.random_range(RENDER_MARGIN..=max_y.max(RENDER_MARGIN));
    let flip = rng.random_bool(0.5);
    let disp = sorted_finite(&scene.disparity.crop(x0, y0, side, side).data);
    let (lo, hi) = (quantile(&disp, 0.01), quantile(&disp, 0.99));
    let focus = quantile(&disp, rng.random_range(0.05..0.95));
    let span = (hi - focus).max(focus - lo).max(1e-3);
    let kappa = MAX_RADIUS / span * rng.random_range(0.6f32..1.0);
    RgbdShot {
        scene: scene.name.clone(),
        crop: [x0, y0, side, side],
        flip,
        lens: ThinLens {
            focus_disparity: focus,
            kappa,
        },
    }
}

impl RgbdShot {
    pub fn rect(&self) -> Rect {
        Rect::new(self.crop[0], self.crop[1], self.crop[2], self.crop[3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bundled_scene_decodes_with_known_disparity() {
        let scenes = bundled_scenes().unwrap();
        let s = &scenes[0];
        assert_eq!((s.width(), s.height()), (371, 250));
        let (lo, hi) = s.disparity.min_max();
        // 7.19–59.91 px at the stored size, halved.
        assert!(lo > 3.0 && hi < 30.5, "{lo}..{hi}");
        assert!(s.image.iter().all(|p| p.same_size(&s.disparity)));
    }

    #[test]
    fn shots_stay_inside_the_scene_and_in_range() {
        let scenes = bundled_scenes().unwrap();
        let side = rgbd_image_side(&scenes, 360);
        assert_eq!(side, 250 - 2 * RENDER_MARGIN);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let shot = draw_rgbd_shot(&scenes[0], side, &mut rng);
            let r = shot.rect();
            assert!(r.x0 >= RENDER_MARGIN && r.x0 + side + RENDER_MARGIN <= scenes[0].width());
            assert!(r.y0 >= RENDER_MARGIN && r.y0 + side + RENDER_MARGIN <= scenes[0].height());
            assert!(shot.lens.kappa > 0.0);
        }
    }
}

//! The layered kind (not in the paper; `dme synth --layered`): a foreground object cut from one
//! sharp crop in front of a background from another, each at its own depth, rendered with
//! occlusion like the RGB-D set (`render_layered`, alpha-normalised layers).
//!
//! Why: in the paper's three kinds a radius boundary is a random line through one photograph,
//! so it rarely coincides with an image edge, and the blur is a gather blur that ignores
//! occlusion. In a photograph a depth edge is an object's outline: a strong, often sharp edge
//! with the blurred background right behind it, which the realistic sets have and the paper's
//! kinds do not (docs/RESULTS.md, where the errors are). As a test kind it is the hardest for
//! every method.

use std::f32::consts::PI;

use rand::Rng;

use crate::blur::{quantise_radius, MAX_RADIUS};
use crate::dataset::realistic::rgbd::{render_layered, RgbdScene, ThinLens};
use crate::error::Result;
use crate::plane::Plane;

/// Pixels rendered around the image so the blur at its border sees scene content (the disk
/// half-width at r = 6, plus one), then cropped away.
pub const LAYER_MARGIN: usize = 7;
/// Radius quantum of the layers (the blur's and the RGB-D renderer's).
pub const LAYER_RADIUS_STEP: f32 = 0.05;
/// Smallest depth gap between the foreground and the nearest background point, in radius
/// units, so the outline is a real depth edge.
pub const MIN_DEPTH_GAP: f32 = 0.5;

/// A layered scene of side `size + 2·LAYER_MARGIN`: the all-in-focus composite and the signed
/// radius of every pixel (larger = nearer; |s| is the blur radius, the focal plane at 0).
pub struct LayeredScene {
    pub sharp: Plane,
    pub signed_radius: Plane,
}

/// Compose a scene from a background and a foreground crop (both `side × side`): the
/// foreground's outline is a thresholded smooth random field covering 20–60 % of the frame;
/// the background is a plane (constant, or tilted like a floor or a wall) behind it. Signed
/// radii are uniform on [−6, 6], so the focal plane may lie in front of, between or behind
/// the two layers, and any layer near it is in focus.
pub fn compose(background: Plane, foreground: &Plane, rng: &mut impl Rng) -> LayeredScene {
    let side = background.width;
    let max = MAX_RADIUS as f32;
    let mask = outline(side, rng);
    // Background: s = a + (b − a)·t along a random direction, |b − a| ≤ 3 (half are flat).
    let a = rng.random_range(-max..max - MIN_DEPTH_GAP);
    let b = if rng.random_bool(0.5) {
        a
    } else {
        (a + rng.random_range(-3.0..3.0f32)).clamp(-max, max - MIN_DEPTH_GAP)
    };
    let theta = rng.random_range(0.0..2.0 * PI);
    let (c, s) = (theta.cos(), theta.sin());
    let span = (side - 1) as f32 * (c.abs() + s.abs());
    let lo = (side - 1) as f32 * (c.min(0.0) + s.min(0.0));
    let back = Plane::from_fn(side, side, |x, y| {
        let t = ((x as f32 * c + y as f32 * s) - lo) / span.max(1e-6);
        a + (b - a) * t
    });
    let nearest_back = a.max(b);
    let front = rng.random_range(nearest_back + MIN_DEPTH_GAP..=max);
    let sharp = Plane::from_fn(side, side, |x, y| {
        if mask.get(x, y) > 0.0 {
            foreground.get(x, y)
        } else {
            background.get(x, y)
        }
    });
    let signed_radius = Plane::from_fn(side, side, |x, y| {
        if mask.get(x, y) > 0.0 {
            front
        } else {
            back.get(x, y)
        }
    });
    LayeredScene {
        sharp,
        signed_radius,
    }
}

/// Render a scene through the lens and crop the margin away: (sharp, blurred, truth), each
/// `size × size`, the truth the radius of the visible surface on the blur's 0.05 grid.
pub fn render(scene: &LayeredScene, size: usize) -> Result<(Plane, Plane, Plane)> {
    let rgbd = RgbdScene::new(
        "layered",
        vec![scene.sharp.clone()],
        scene.signed_radius.clone(),
    )?;
    let lens = ThinLens {
        focus_disparity: 0.0,
        kappa: 1.0,
    };
    let rendered = render_layered(&rgbd, lens, LAYER_RADIUS_STEP);
    let m = LAYER_MARGIN;
    let truth = rendered
        .ground_truth
        .crop(m, m, size, size)
        .map(|r| quantise_radius(r) as f32);
    Ok((
        scene.sharp.crop(m, m, size, size),
        rendered.image[0].crop(m, m, size, size),
        truth,
    ))
}

/// A blob-shaped mask (1 = foreground): a sum of 4 low-frequency cosines (0.5–2 cycles across
/// the frame) above its quantile for a random coverage in [0.2, 0.6].
fn outline(side: usize, rng: &mut impl Rng) -> Plane {
    let field = super::maps::cosine_field(side, 4, 0.5..2.0, rng);
    let coverage = rng.random_range(0.2..0.6f32);
    let mut sorted = field.data.clone();
    sorted.sort_by(|p, q| p.total_cmp(q));
    let idx = (((1.0 - coverage) * (sorted.len() - 1) as f32) as usize).min(sorted.len() - 1);
    let level = sorted[idx];
    field.map(|v| if v > level { 1.0 } else { 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn layered_scenes_have_a_nearer_foreground_and_an_occluding_render() {
        let side = 64 + 2 * LAYER_MARGIN;
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let back = Plane::filled(side, side, 0.2);
            let fore = Plane::filled(side, side, 0.8);
            let scene = compose(back, &fore, &mut rng);
            let fg: Vec<usize> = (0..side * side)
                .filter(|&i| scene.sharp.data[i] > 0.5)
                .collect();
            let share = fg.len() as f32 / (side * side) as f32;
            assert!((0.15..0.65).contains(&share), "coverage {share}");
            // Every foreground pixel is nearer than every background pixel, by the gap.
            let front = fg
                .iter()
                .map(|&i| scene.signed_radius.data[i])
                .fold(f32::MAX, f32::min);
            let back_max = (0..side * side)
                .filter(|i| scene.sharp.data[*i] <= 0.5)
                .map(|i| scene.signed_radius.data[i])
                .fold(f32::MIN, f32::max);
            assert!(
                front >= back_max + MIN_DEPTH_GAP - 1e-4,
                "{front} vs {back_max}"
            );
            let (sharp, blurred, truth) = render(&scene, 64).unwrap();
            assert_eq!((sharp.width, blurred.width, truth.width), (64, 64, 64));
            assert!(truth.data.iter().all(|&r| (0.5..=6.0).contains(&r)));
            // The render of two flat layers stays within their values (alpha-normalised).
            assert!(blurred
                .data
                .iter()
                .all(|&v| (0.2 - 1e-4..=0.8 + 1e-4).contains(&v)));
            // The truth is the radius of the surface seen at each pixel: its own |signed
            // radius|, clamped, on the 0.05 grid.
            for (i, &r) in truth.data.iter().enumerate() {
                let (x, y) = (i % 64 + LAYER_MARGIN, i / 64 + LAYER_MARGIN);
                let s = scene.signed_radius.get(x, y);
                let want = quantise_radius(s.abs().clamp(0.5, 6.0)) as f32;
                assert!(
                    (r - want).abs() <= LAYER_RADIUS_STEP + 1e-4,
                    "{r} vs {want}"
                );
            }
        }
    }
}

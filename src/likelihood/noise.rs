//! Robust noise estimate σ_z (DESIGN.md §2): Immerkær's estimator on 16×16 blocks, the 10th
//! percentile of the blocks, floored at 1e-3. Over the whole image Immerkær measures texture,
//! not noise, and overestimates σ_z on sharp textured images.

use crate::plane::Plane;

pub const BLOCK: usize = 16;
pub const PERCENTILE: f64 = 0.10;
pub const FLOOR: f32 = 1e-3;

/// Immerkær's Laplacian-difference operator M at an interior pixel (x, y).
#[inline]
pub(crate) fn immerkaer_at(img: &Plane, x: usize, y: usize) -> f64 {
    let g = |dx: isize, dy: isize| {
        img.get((x as isize + dx) as usize, (y as isize + dy) as usize) as f64
    };
    g(-1, -1) - 2.0 * g(0, -1) + g(1, -1) - 2.0 * g(-1, 0) + 4.0 * g(0, 0) - 2.0 * g(1, 0)
        + g(-1, 1)
        - 2.0 * g(0, 1)
        + g(1, 1)
}

/// Immerkær's σ over the interior of one block `[x0, x0+w) × [y0, y0+h)` (w, h ≥ 3).
fn immerkaer(img: &Plane, x0: usize, y0: usize, w: usize, h: usize) -> f64 {
    let mut sum = 0.0f64;
    for y in y0 + 1..y0 + h - 1 {
        for x in x0 + 1..x0 + w - 1 {
            sum += immerkaer_at(img, x, y).abs();
        }
    }
    (std::f64::consts::PI / 2.0).sqrt() * sum / (6.0 * (w - 2) as f64 * (h - 2) as f64)
}

/// The plane a noise estimate of `img` measures, and how many of `img`'s pixels a side one of
/// its pixels averages. A JPEG's (`jpeg`) is the image halved: JPEG's quantisation removes most
/// of the noise at the pixel scale, where the 3×3 operator looks, and keeps it in the band the
/// likelihood's filters see (docs/DESIGN.md §9; white noise reads the same σ at both scales).
pub(crate) fn measured_plane(img: &Plane, jpeg: bool) -> (std::borrow::Cow<'_, Plane>, usize) {
    if jpeg && img.width >= 4 * BLOCK && img.height >= 4 * BLOCK {
        (
            std::borrow::Cow::Owned(crate::pyramid::downscale_half(img)),
            2,
        )
    } else {
        (std::borrow::Cow::Borrowed(img), 1)
    }
}

/// The robust σ_z of an image as the likelihood needs it ([`measured_plane`]).
pub fn estimate_noise_sigma_of(img: &Plane, jpeg: bool) -> f32 {
    let (plane, scale) = measured_plane(img, jpeg);
    (scale as f32 * estimate_noise_sigma(&plane)).max(FLOOR)
}

/// The robust σ_z of a luminance image in [0, 1].
pub fn estimate_noise_sigma(img: &Plane) -> f32 {
    let (w, h) = (img.width, img.height);
    if w < 3 || h < 3 {
        return FLOOR;
    }
    let (bw, bh) = (BLOCK.min(w), BLOCK.min(h));
    let mut sigmas = Vec::new();
    let mut y = 0;
    while y + bh <= h {
        let mut x = 0;
        while x + bw <= w {
            sigmas.push(immerkaer(img, x, y, bw, bh));
            x += bw;
        }
        y += bh;
    }
    sigmas.sort_by(|a, b| a.total_cmp(b));
    let idx = ((sigmas.len() - 1) as f64 * PERCENTILE).round() as usize;
    (sigmas[idx] as f32).max(FLOOR)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn recovers_white_noise_on_a_flat_image_and_ignores_texture() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let normal = Normal::new(0.0, 0.02).unwrap();
        let noisy = Plane::from_fn(128, 128, |_, _| 0.5 + normal.sample(&mut rng) as f32);
        // The 10th percentile of per-block estimates sits a little below the true σ.
        let s = estimate_noise_sigma(&noisy);
        assert!((0.015..0.021).contains(&s), "{s}");
        // Strong texture in half the image must not raise the estimate much.
        let textured = Plane::from_fn(128, 128, |x, y| {
            let base = noisy.get(x, y);
            if x < 64 {
                base + 0.3 * ((x as f32 * 1.7).sin() * (y as f32 * 2.3).cos())
            } else {
                base
            }
        });
        let t = estimate_noise_sigma(&textured);
        assert!((0.015..0.022).contains(&t), "{t}");
    }

    #[test]
    fn clean_images_hit_the_floor() {
        assert_eq!(estimate_noise_sigma(&Plane::filled(40, 40, 0.3)), FLOOR);
        assert_eq!(estimate_noise_sigma(&Plane::filled(2, 2, 0.3)), FLOOR);
    }
}

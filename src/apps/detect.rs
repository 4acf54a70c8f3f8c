//! Defocus blur detection by thresholding the map (paper eq. 8, SPEC §7):
//! L[n] = 1 if d[n] > τ, τ = (1 − β)·d_min + β·d_max.

use std::path::Path;

use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// β of the paper's Table 11 for the proposed method, the CLI default.
pub const DEFAULT_BETA: f32 = 0.2;

/// Ground truth from a defocus map: a pixel is "defocused" when its true radius exceeds this
/// (a disk of radius ≤ 1.5 px spans at most 3×3 pixels and reads as in focus).
pub const BLURRED_ABOVE_RADIUS: f32 = 1.5;

/// τ = (1 − β)·d_min + β·d_max of `map` (non-finite values are ignored).
pub fn threshold(map: &Plane, beta: f32) -> f32 {
    let (lo, hi) = map
        .data
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return f32::INFINITY;
    }
    (1.0 - beta) * lo + beta * hi
}

/// The detection mask of `map` at `beta`: 1 = blurred (d > τ), 0 = in focus.
pub fn detection_mask(map: &Plane, beta: f32) -> Plane {
    let tau = threshold(map, beta);
    map.map(|d| if d > tau { 1.0 } else { 0.0 })
}

/// Ground-truth mask of a true defocus map: 1 where r > `blurred_above`.
pub fn truth_mask_from_map(map: &Plane, blurred_above: f32) -> Plane {
    map.map(|r| if r > blurred_above { 1.0 } else { 0.0 })
}

/// Read a binary mask image (CUHK convention: 255 = blurred, 0 = sharp; any grey > half is
/// blurred). Colour masks are reduced to their luminance.
pub fn read_mask(path: &Path) -> Result<Plane> {
    let img = crate::imageio::load_image(path)?;
    Ok(img
        .encoded_luminance()
        .map(|v| if v > 0.5 { 1.0 } else { 0.0 }))
}

/// Write a mask as an 8-bit grey PNG, 255 = blurred.
pub fn write_mask(path: &Path, mask: &Plane) -> Result<()> {
    let is_png = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(DmeError::output(
            path,
            "the mask is written as PNG: use a .png name",
        ));
    }
    crate::imageio::write_grey_png(path, mask, 8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_and_mask_on_a_hand_made_map() {
        let map = Plane::from_vec(5, 1, vec![1.0, 2.0, 3.0, 4.0, 5.0]);
        // τ = 0.8·1 + 0.2·5 = 1.8
        assert!((threshold(&map, 0.2) - 1.8).abs() < 1e-6);
        assert_eq!(detection_mask(&map, 0.2).data, vec![0., 1., 1., 1., 1.]);
        // β = 0.5: τ = 3, strictly greater.
        assert_eq!(detection_mask(&map, 0.5).data, vec![0., 0., 0., 1., 1.]);
        // β = 1: nothing exceeds the maximum; β = 0: all but the minimum.
        assert_eq!(detection_mask(&map, 1.0).data, vec![0.; 5]);
        assert_eq!(detection_mask(&map, 0.0).data, vec![0., 1., 1., 1., 1.]);
    }

    #[test]
    fn truth_mask_uses_the_documented_radius() {
        let map = Plane::from_vec(3, 1, vec![0.5, 1.5, 1.6]);
        assert_eq!(
            truth_mask_from_map(&map, BLURRED_ABOVE_RADIUS).data,
            vec![0., 0., 1.]
        );
    }

    #[test]
    fn mask_round_trips_through_png() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.png");
        let mask = Plane::from_fn(6, 4, |x, y| ((x + y) % 2) as f32);
        write_mask(&p, &mask).unwrap();
        assert_eq!(read_mask(&p).unwrap(), mask);
        assert!(write_mask(&dir.path().join("m.jpg"), &mask).is_err());
    }
}

//! The radii the deconvolution blurs with, chosen from the defocus map (DESIGN.md §7).
//!
//! Two departures from the plain B of eq. 7 (both off gives it exactly):
//! * `map_erosion` (default 3): B is built from the map's minimum over a (2k+1)² window.
//!   Deconvolution punishes an overestimated radius (ringing) far more than an underestimated
//!   one, and near a depth edge the radius is uncertain twice over (an estimated map smears
//!   its step; the gather blur does not model occlusion).
//! * `in_focus_blur` c (default 0.6 px): B uses √(r² − c²). A map estimated from a photograph
//!   reads its in-focus parts as blurred by what the lens, sensor and demosaicing leave at
//!   best focus; deconvolving that would sharpen past it into halos. c comes from the median
//!   in-focus reading on all-in-focus photographs that no evaluation set uses.
//!
//! The figures behind both are in docs/RESULTS.md (deblurring).

use super::DeblurConfig;
use crate::plane::Plane;

/// The radii B is built from: the map eroded by `map_erosion`, less the in-focus blur.
pub fn blur_radii(map: &Plane, cfg: &DeblurConfig) -> Plane {
    let mut radii = local_minimum(map, cfg.map_erosion);
    let c2 = cfg.in_focus_blur * cfg.in_focus_blur;
    if c2 > 0.0 {
        for r in &mut radii.data {
            // A negative radius means in focus, as B's clamp to 0.5 px reads it.
            let radius = r.max(0.0);
            *r = (radius * radius - c2).max(0.0).sqrt();
        }
    }
    radii
}

/// Minimum of `map` over the (2k+1)² window around each pixel (clipped at the borders), as
/// two separable passes: the conservative map deblurring builds B from.
pub fn local_minimum(map: &Plane, k: usize) -> Plane {
    if k == 0 {
        return map.clone();
    }
    let (w, h) = (map.width, map.height);
    let mut rows = Plane::new(w, h);
    for (src, dst) in map.data.chunks(w).zip(rows.data.chunks_mut(w)) {
        for (x, out) in dst.iter_mut().enumerate() {
            let span = &src[x.saturating_sub(k)..(x + k + 1).min(w)];
            *out = span.iter().copied().fold(f32::INFINITY, f32::min);
        }
    }
    let mut out = Plane::new(w, h);
    for y in 0..h {
        let (y0, y1) = (y.saturating_sub(k), (y + k + 1).min(h));
        let dst = &mut out.data[y * w..(y + 1) * w];
        dst.copy_from_slice(&rows.data[y0 * w..(y0 + 1) * w]);
        for yy in y0 + 1..y1 {
            for (d, &v) in dst.iter_mut().zip(&rows.data[yy * w..(yy + 1) * w]) {
                *d = d.min(v);
            }
        }
    }
    out
}

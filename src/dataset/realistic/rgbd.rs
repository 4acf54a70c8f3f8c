//! Occlusion-aware layered rendering of an RGB-D scene through a thin lens (DESIGN.md §6).
//!
//! An all-in-focus image with a disparity map is cut into depth layers by blur radius
//! `r = κ|d − d_f|`. From far to near, each layer's premultiplied colour and its alpha are
//! blurred with the layer's disk ([`crate::psf::disk_kernel`]) and composited "over" what lies
//! behind. The result is divided by the accumulated alpha: pixels hidden behind an occluder
//! have no colour in the source, and compositing over black would leave dark seams at every
//! layer boundary, which read as sharp detail (DESIGN.md §6, trap 1).

use std::collections::BTreeMap;

use crate::error::{DmeError, Result};
use crate::plane::Plane;
use crate::psf::disk_kernel;

use super::Rect;

/// An all-in-focus RGB image (planes in [0, 1]) and its disparity (pixels, larger = nearer).
#[derive(Clone, Debug)]
pub struct RgbdScene {
    pub name: String,
    pub image: Vec<Plane>,
    pub disparity: Plane,
}

/// A thin lens in disparity space: the blur radius is `κ·|d − d_f|`, clamped to [0.5, 6].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ThinLens {
    /// Disparity of the plane in focus, `d_f`.
    pub focus_disparity: f32,
    /// Radius per unit of disparity away from focus, `κ` (> 0).
    pub kappa: f32,
}

/// Smallest and largest blur radius rendered (DESIGN.md §6: r in [0.5, 6]; 0.5 = no blur).
pub const MIN_RADIUS: f32 = 0.5;
pub const MAX_RADIUS: f32 = 6.0;

impl ThinLens {
    /// Signed radius `κ(d − d_f)`: positive in front of the focus plane.
    pub fn signed_radius(&self, disparity: f32) -> f32 {
        self.kappa * (disparity - self.focus_disparity)
    }

    /// Blur radius of a point at `disparity`, clamped to [0.5, 6].
    pub fn radius(&self, disparity: f32) -> f32 {
        self.signed_radius(disparity)
            .abs()
            .clamp(MIN_RADIUS, MAX_RADIUS)
    }
}

/// A rendered image (R, G, B) and its ground truth, the radius of the visible surface.
#[derive(Clone, Debug)]
pub struct Rendered {
    pub image: Vec<Plane>,
    pub ground_truth: Plane,
}

impl RgbdScene {
    /// Check that the image has 1 or 3 planes of the disparity's size and the disparity is finite.
    pub fn new(name: impl Into<String>, image: Vec<Plane>, disparity: Plane) -> Result<RgbdScene> {
        let name = name.into();
        if image.is_empty() || image.iter().any(|p| !p.same_size(&disparity)) {
            return Err(DmeError::Other(format!(
                "RGB-D scene '{name}': image and disparity sizes differ"
            )));
        }
        if disparity.data.iter().any(|d| !d.is_finite()) {
            return Err(DmeError::Other(format!(
                "RGB-D scene '{name}': disparity has unknown values (fill them first)"
            )));
        }
        Ok(RgbdScene {
            name,
            image,
            disparity,
        })
    }

    pub fn width(&self) -> usize {
        self.disparity.width
    }

    pub fn height(&self) -> usize {
        self.disparity.height
    }

    /// Downscale by `factor` (≤ 1) with area averaging, image and disparity alike; disparity
    /// values are multiplied by the factor, as disparities are lengths in pixels. This is how a
    /// photograph that is not quite sharp at its stored size is made all-in-focus (DESIGN.md §6,
    /// trap 2).
    pub fn downscaled(&self, factor: f64) -> RgbdScene {
        assert!(
            factor > 0.0 && factor <= 1.0,
            "downscale factor must be in (0, 1]"
        );
        let w = ((self.width() as f64 * factor).round() as usize).max(1);
        let h = ((self.height() as f64 * factor).round() as usize).max(1);
        let image = self.image.iter().map(|p| area_resample(p, w, h)).collect();
        let disparity = area_resample(&self.disparity, w, h).map(|d| d * factor as f32);
        RgbdScene {
            name: self.name.clone(),
            image,
            disparity,
        }
    }

    pub fn crop(&self, rect: Rect) -> RgbdScene {
        let c = |p: &Plane| p.crop(rect.x0, rect.y0, rect.width, rect.height);
        RgbdScene {
            name: self.name.clone(),
            image: self.image.iter().map(c).collect(),
            disparity: c(&self.disparity),
        }
    }
}

/// Mirror a plane left to right.
pub fn flip_horizontal(p: &Plane) -> Plane {
    Plane::from_fn(p.width, p.height, |x, y| p.get(p.width - 1 - x, y))
}

/// Replace unknown disparities (non-finite or ≤ 0) with the farther (smaller) of the nearest
/// known values to the left and right on the same row: in a stereo pair the unknown pixels
/// are mostly half-occlusions, which belong to the background. Rows with no known value take
/// the smallest known disparity of the map. Returns the number of pixels filled.
pub fn fill_unknown_disparity(disparity: &mut Plane) -> usize {
    let known = |d: f32| d.is_finite() && d > 0.0;
    let global_min = disparity
        .data
        .iter()
        .copied()
        .filter(|&d| known(d))
        .fold(f32::INFINITY, f32::min);
    let fallback = if global_min.is_finite() {
        global_min
    } else {
        1.0
    };
    let mut filled = 0;
    for y in 0..disparity.height {
        let row = disparity.row_mut(y);
        let n = row.len();
        let mut x = 0;
        while x < n {
            if known(row[x]) {
                x += 1;
                continue;
            }
            let start = x;
            while x < n && !known(row[x]) {
                x += 1;
            }
            let left = (start > 0).then(|| row[start - 1]);
            let right = (x < n).then(|| row[x]);
            let value = match (left, right) {
                (Some(a), Some(b)) => a.min(b),
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => fallback,
            };
            row[start..x].fill(value);
            filled += x - start;
        }
    }
    filled
}

/// Resample to `new_w × new_h` by area averaging: each output pixel is the mean of the input
/// over its footprint, partial pixels weighted by their overlap (exact for any factor ≤ 1).
pub fn area_resample(p: &Plane, new_w: usize, new_h: usize) -> Plane {
    let wx = area_weights(p.width, new_w);
    let wy = area_weights(p.height, new_h);
    // Rows first, then columns (separable).
    let mut tmp = Plane::new(new_w, p.height);
    for y in 0..p.height {
        let src = p.row(y);
        for (ox, taps) in wx.iter().enumerate() {
            tmp.data[y * new_w + ox] = taps.iter().map(|&(i, w)| w * src[i]).sum();
        }
    }
    let mut out = Plane::new(new_w, new_h);
    for (oy, taps) in wy.iter().enumerate() {
        for x in 0..new_w {
            out.data[oy * new_w + x] = taps.iter().map(|&(i, w)| w * tmp.get(x, i)).sum();
        }
    }
    out
}

/// For each output sample, the input samples it covers and their normalised overlaps.
fn area_weights(n_in: usize, n_out: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|o| {
            let (a, b) = (o as f64 * scale, (o + 1) as f64 * scale);
            let mut taps = Vec::new();
            let mut i = a.floor() as usize;
            while (i as f64) < b && i < n_in {
                let overlap = (b.min(i as f64 + 1.0) - a.max(i as f64)).max(0.0);
                if overlap > 0.0 {
                    taps.push((i, (overlap / scale) as f32));
                }
                i += 1;
            }
            taps
        })
        .collect()
}

/// Render `scene` through `lens`. Layers are the pixels whose signed radius `κ(d − d_f)`
/// rounds to the same multiple of `radius_step`; each is blurred with the disk of its radius
/// (|signed radius| clamped to [0.5, 6]). The ground truth is that radius at every pixel.
pub fn render_layered(scene: &RgbdScene, lens: ThinLens, radius_step: f32) -> Rendered {
    let (w, h) = (scene.width(), scene.height());
    let channels = scene.image.len();
    // Far to near = ascending signed radius (κ > 0, larger disparity = nearer).
    let mut layers: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
    for (i, &d) in scene.disparity.data.iter().enumerate() {
        let key = (lens.signed_radius(d) / radius_step).round() as i64;
        layers.entry(key).or_default().push(i);
    }
    let layer_radius = |key: i64| ((key as f32 * radius_step).abs()).clamp(MIN_RADIUS, MAX_RADIUS);

    let mut ground_truth = Plane::new(w, h);
    let mut colour = vec![Plane::new(w, h); channels]; // premultiplied, accumulated
    let mut alpha = Plane::new(w, h);
    let mut layer_colour = vec![Plane::new(w, h); channels];
    let mut layer_alpha = Plane::new(w, h);
    let mut kernels = BTreeMap::new();
    for (&key, pixels) in &layers {
        let r = layer_radius(key);
        for &i in pixels {
            ground_truth.data[i] = r;
        }
        // Kernels are cached by their radius in units of 1e-3 px.
        let kernel = kernels
            .entry((r * 1000.0).round() as i64)
            .or_insert_with(|| disk_kernel(r as f64));
        let half = kernel.half as isize;
        let size = kernel.size();
        // Bounding box of the blurred layer.
        let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (w, 0, h, 0);
        for &i in pixels {
            let (x, y) = (i % w, i / w);
            x_lo = x_lo.min(x);
            x_hi = x_hi.max(x);
            y_lo = y_lo.min(y);
            y_hi = y_hi.max(y);
        }
        let bx0 = x_lo.saturating_sub(kernel.half);
        let bx1 = (x_hi + kernel.half + 1).min(w);
        let by0 = y_lo.saturating_sub(kernel.half);
        let by1 = (y_hi + kernel.half + 1).min(h);
        // Scatter each pixel of the layer (alpha 1) through the disk: a layer is sparse, so
        // this costs Σ pixels × disk area whatever the layer's extent.
        for &i in pixels {
            let (x, y) = (i as isize % w as isize, i as isize / w as isize);
            for ky in 0..size as isize {
                let ty = y + ky - half;
                if ty < 0 || ty >= h as isize {
                    continue;
                }
                for kx in 0..size as isize {
                    let tx = x + kx - half;
                    if tx < 0 || tx >= w as isize {
                        continue;
                    }
                    let wgt = kernel.weights[(ky as usize) * size + kx as usize];
                    if wgt == 0.0 {
                        continue;
                    }
                    let t = ty as usize * w + tx as usize;
                    layer_alpha.data[t] += wgt;
                    for (acc, src) in layer_colour.iter_mut().zip(&scene.image) {
                        acc.data[t] += wgt * src.data[i];
                    }
                }
            }
        }
        // Composite the layer over what lies behind it, and clear its buffers.
        for y in by0..by1 {
            for x in bx0..bx1 {
                let t = y * w + x;
                let a = layer_alpha.data[t].min(1.0);
                let behind = 1.0 - a;
                alpha.data[t] = layer_alpha.data[t] + behind * alpha.data[t];
                layer_alpha.data[t] = 0.0;
                for c in 0..channels {
                    colour[c].data[t] = layer_colour[c].data[t] + behind * colour[c].data[t];
                    layer_colour[c].data[t] = 0.0;
                }
            }
        }
    }
    // Normalise by the accumulated alpha (< 1 where hidden colours are missing, and at the
    // borders, where the scene beyond the frame is unknown).
    for t in 0..w * h {
        let a = alpha.data[t];
        for plane in colour.iter_mut() {
            plane.data[t] = if a > 1e-6 {
                (plane.data[t] / a).clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
    }
    Rendered {
        image: colour,
        ground_truth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_planes(
        w: usize,
        h: usize,
        edge_x: usize,
        left: (f32, f32),
        right: (f32, f32),
    ) -> RgbdScene {
        // (colour, disparity) on each side of the vertical edge at `edge_x`.
        let img = Plane::from_fn(w, h, |x, _| if x < edge_x { left.0 } else { right.0 });
        let disp = Plane::from_fn(w, h, |x, _| if x < edge_x { left.1 } else { right.1 });
        RgbdScene::new("planes", vec![img.clone(), img.clone(), img], disp).unwrap()
    }

    #[test]
    fn constant_colour_at_two_depths_has_no_seams() {
        // Near half in front of a far half, neither in focus: any dark seam would show.
        let scene = two_planes(64, 32, 30, (0.7, 20.0), (0.7, 10.0));
        let lens = ThinLens {
            focus_disparity: 14.0,
            kappa: 0.5,
        };
        let out = render_layered(&scene, lens, 0.05);
        for c in 0..3 {
            for &v in &out.image[c].data {
                assert!((v - 0.7).abs() < 1e-4, "seam: {v}");
            }
        }
        assert!((out.ground_truth.get(5, 5) - 3.0).abs() < 1e-6);
        assert!((out.ground_truth.get(50, 5) - 2.0).abs() < 1e-6);
    }

    #[test]
    fn foreground_blur_spills_over_the_background_not_the_reverse() {
        let lens = ThinLens {
            focus_disparity: 10.0,
            kappa: 0.4,
        };
        // Near (d = 20, r = 4) white on the left, in-focus (d = 10) black far plane on the right.
        let scene = two_planes(64, 24, 32, (1.0, 20.0), (0.0, 10.0));
        let out = render_layered(&scene, lens, 0.05);
        let y = 12;
        assert!((out.ground_truth.get(31, y) - 4.0).abs() < 1e-6);
        assert_eq!(out.ground_truth.get(32, y), 0.5);
        // The blurred near plane covers the sharp far plane just beyond the edge...
        assert!(out.image[0].get(33, y) > 0.2, "{}", out.image[0].get(33, y));
        // ...but not further than its radius.
        assert_eq!(out.image[0].get(37, y), 0.0);

        // Swap depths: the near plane is now the sharp one, the far white plane is blurred.
        let scene = two_planes(64, 24, 32, (1.0, 0.0), (0.0, 10.0));
        let out = render_layered(&scene, lens, 0.05);
        assert!((out.ground_truth.get(31, y) - 4.0).abs() < 1e-6);
        // The far blur does not spill over the sharp near plane...
        assert_eq!(out.image[0].get(32, y), 0.0);
        // ...and, normalised, the far plane keeps its colour up to the occlusion edge.
        assert!((out.image[0].get(31, y) - 1.0).abs() < 1e-4);
    }

    #[test]
    fn in_focus_scene_is_unchanged() {
        let img = Plane::from_fn(20, 10, |x, y| ((x * 7 + y * 3) % 11) as f32 / 10.0);
        let disp = Plane::from_fn(20, 10, |x, _| 5.0 + x as f32 * 0.01);
        let scene = RgbdScene::new("flat", vec![img.clone()], disp).unwrap();
        let lens = ThinLens {
            focus_disparity: 5.1,
            kappa: 1.0,
        };
        let out = render_layered(&scene, lens, 0.05);
        for (a, b) in out.image[0].data.iter().zip(&img.data) {
            assert!((a - b).abs() < 1e-6);
        }
        assert!(out.ground_truth.data.iter().all(|&r| r == 0.5));
    }

    #[test]
    fn area_resample_keeps_the_mean_and_averages_blocks() {
        let p = Plane::from_fn(6, 4, |x, y| (x + 6 * y) as f32);
        let half = area_resample(&p, 3, 2);
        assert_eq!(half.get(0, 0), (0.0 + 1.0 + 6.0 + 7.0) / 4.0);
        let odd = area_resample(&p, 4, 3);
        assert!((odd.mean() - p.mean()).abs() < 1e-4);
    }

    #[test]
    fn downscaling_scales_disparity_values() {
        let img = Plane::filled(8, 8, 0.5);
        let scene = RgbdScene::new("s", vec![img], Plane::filled(8, 8, 10.0)).unwrap();
        let small = scene.downscaled(0.5);
        assert_eq!((small.width(), small.height()), (4, 4));
        assert!(small.disparity.data.iter().all(|&d| (d - 5.0).abs() < 1e-5));
    }

    #[test]
    fn unknown_disparity_takes_the_farther_neighbour() {
        let mut d = Plane::from_vec(
            5,
            2,
            vec![9.0, f32::NAN, 0.0, 4.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(fill_unknown_disparity(&mut d), 7);
        assert_eq!(d.row(0), &[9.0, 4.0, 4.0, 4.0, 5.0]);
        assert_eq!(d.row(1), &[4.0; 5]);
    }
}

//! Real optical defocus from 4D light fields by shift-and-add refocusing (DESIGN.md §6).
//!
//! A light field here is a 9×9 grid of views in the HCI benchmark layout: view index
//! `9·row + col`, centre view 40, and the centre view's disparity `d` in pixels per view step.
//! A scene point at disparity `d` seen at pixel `p` of the centre view appears at
//! `p − (u·d, v·d)` (row, col) in the view at offset `(u, v)` = (row − 4, col − 4) from the
//! centre (measured on the HCI scenes: in view (4, 8) the background at d ≈ −3 lies 12 px to
//! the right). Shifting each view by `(u·d_f, v·d_f)`, i.e. sampling it at `p − (u·d_f, v·d_f)`,
//! and averaging the views inside a disk of radius ρ views brings the plane `d = d_f` into
//! focus and spreads a point at `d` over a disk of radius `ρ·|d − d_f|`.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::pfm::read_pfm;
use super::scenes::{quantile, sorted_finite};
use super::Rect;
use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// Views per side of the light-field grid.
pub const GRID: usize = 9;
/// Index of the centre view (`9·4 + 4`).
pub const CENTRE_VIEW: usize = GRID * (GRID / 2) + GRID / 2;
/// File holding the centre view's disparity in an HCI scene folder.
pub const DISPARITY_FILE: &str = "gt_disp_lowres.pfm";

/// A 9×9 light field with the disparity of its centre view.
#[derive(Clone, Debug)]
pub struct LightField {
    pub name: String,
    pub width: usize,
    pub height: usize,
    /// `GRID²` views, each 8-bit RGB interleaved, row-major (8 bits keep a scene at 64 MB).
    views: Vec<Vec<u8>>,
    /// Disparity of the centre view, pixels per view step.
    pub disparity: Plane,
}

/// Name of view `index` in an HCI scene folder.
pub fn view_file_name(index: usize) -> String {
    format!("input_Cam{index:03}.png")
}

/// True when `dir` looks like one HCI scene (centre view and disparity present).
pub fn is_hci_scene(dir: &Path) -> bool {
    dir.join(view_file_name(CENTRE_VIEW)).is_file() && dir.join(DISPARITY_FILE).is_file()
}

/// The HCI scenes under `dir`: `dir` itself if it is a scene, else its scene subfolders,
/// sorted by name. A missing folder or one without scenes is an error naming it.
pub fn find_hci_scenes(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        return Err(DmeError::input(
            dir,
            "light-field folder not found (expected HCI scenes: input_Cam000..080.png and gt_disp_lowres.pfm)",
        ));
    }
    if is_hci_scene(dir) {
        return Ok(vec![dir.to_path_buf()]);
    }
    let entries =
        std::fs::read_dir(dir).map_err(|e| DmeError::input(dir, e.to_string()).with_source(e))?;
    let mut scenes: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_hci_scene(p))
        .collect();
    scenes.sort();
    if scenes.is_empty() {
        return Err(DmeError::input(
            dir,
            "no HCI light-field scene here (a scene folder holds input_Cam000..080.png and gt_disp_lowres.pfm)",
        ));
    }
    Ok(scenes)
}

impl LightField {
    /// Assemble a light field from `GRID²` 8-bit RGB views (interleaved, row-major) and the
    /// centre view's disparity.
    pub fn new(
        name: impl Into<String>,
        width: usize,
        height: usize,
        views: Vec<Vec<u8>>,
        disparity: Plane,
    ) -> Result<LightField> {
        let name = name.into();
        if views.len() != GRID * GRID {
            return Err(DmeError::Other(format!(
                "light field '{name}': {} views, expected {}",
                views.len(),
                GRID * GRID
            )));
        }
        if let Some(i) = views.iter().position(|v| v.len() != width * height * 3) {
            return Err(DmeError::Other(format!(
                "light field '{name}': view {i} is not {width}×{height} RGB"
            )));
        }
        if disparity.width != width || disparity.height != height {
            return Err(DmeError::Other(format!(
                "light field '{name}': disparity is {}×{}, views are {width}×{height}",
                disparity.width, disparity.height
            )));
        }
        Ok(LightField {
            name,
            width,
            height,
            views,
            disparity,
        })
    }

    /// Read one HCI scene folder (81 PNG views and `gt_disp_lowres.pfm`).
    pub fn load_hci(dir: &Path) -> Result<LightField> {
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "lightfield".into());
        let decoded: Vec<Result<(usize, usize, Vec<u8>)>> = (0..GRID * GRID)
            .into_par_iter()
            .map(|i| {
                let path = dir.join(view_file_name(i));
                let img = image::open(&path).map_err(|e| {
                    DmeError::input(&path, format!("cannot read view: {e}")).with_source(e)
                })?;
                let rgb = img.to_rgb8();
                Ok((rgb.width() as usize, rgb.height() as usize, rgb.into_raw()))
            })
            .collect();
        let mut views = Vec::with_capacity(GRID * GRID);
        let (mut width, mut height) = (0, 0);
        for (i, view) in decoded.into_iter().enumerate() {
            let (w, h, data) = view?;
            if i == 0 {
                (width, height) = (w, h);
            } else if (w, h) != (width, height) {
                return Err(DmeError::input(
                    dir.join(view_file_name(i)),
                    format!("view is {w}×{h}, view 0 is {width}×{height}"),
                ));
            }
            views.push(data);
        }
        let disp_path = dir.join(DISPARITY_FILE);
        let disparity = read_pfm(&disp_path)?;
        if disparity.width != width || disparity.height != height {
            return Err(DmeError::input(
                &disp_path,
                format!(
                    "disparity is {}×{}, the views are {width}×{height}",
                    disparity.width, disparity.height
                ),
            ));
        }
        if disparity.data.iter().any(|d| !d.is_finite()) {
            return Err(DmeError::input(
                &disp_path,
                "disparity has non-finite values",
            ));
        }
        LightField::new(name, width, height, views, disparity)
    }

    /// The view at grid position (row, col) cropped to `rect`, as R, G, B planes in [0, 1].
    pub fn view(&self, row: usize, col: usize, rect: Rect) -> Vec<Plane> {
        let data = &self.views[row * GRID + col];
        (0..3)
            .map(|c| {
                Plane::from_fn(rect.width, rect.height, |x, y| {
                    let i = ((rect.y0 + y) * self.width + rect.x0 + x) * 3 + c;
                    data[i] as f32 / 255.0
                })
            })
            .collect()
    }

    /// The all-in-focus centre view cropped to `rect`: the sharp reference.
    pub fn centre_view(&self, rect: Rect) -> Vec<Plane> {
        self.view(GRID / 2, GRID / 2, rect)
    }

    /// Shift-and-add refocusing of the region `rect` of the centre view: the mean of the views
    /// at offsets `(u, v)` with `u² + v² ≤ ρ²`, each sampled bilinearly at `p − (u·d_f, v·d_f)`
    /// (row, col; coordinates clamped to the view). Returns R, G, B planes in [0, 1].
    /// With `linear`, the views' sRGB values are decoded and their light is summed, as a
    /// plenoptic camera sums light; otherwise the stored values are (the paper's protocol).
    pub fn refocus(
        &self,
        focus_disparity: f32,
        aperture_views: f32,
        rect: Rect,
        linear: bool,
    ) -> Vec<Plane> {
        let lut: Vec<f32> = (0..256)
            .map(|k| {
                let v = k as f32 / 255.0;
                if linear {
                    crate::imageio::transfer::srgb_to_linear(v)
                } else {
                    v
                }
            })
            .collect();
        let half = (GRID / 2) as isize;
        let offsets: Vec<(isize, isize)> = (-half..=half)
            .flat_map(|u| (-half..=half).map(move |v| (u, v)))
            .filter(|&(u, v)| ((u * u + v * v) as f32) <= aperture_views * aperture_views + 1e-6)
            .collect();
        let n = rect.width * rect.height;
        let mut acc = vec![[0f32; 3]; n];
        for &(u, v) in &offsets {
            let view = &self.views[((u + half) as usize) * GRID + (v + half) as usize];
            // The same fractional shift for every pixel of a view: split it once.
            let (dy, dx) = (-(u as f32) * focus_disparity, -(v as f32) * focus_disparity);
            let (iy, fy) = (dy.floor() as isize, dy - dy.floor());
            let (ix, fx) = (dx.floor() as isize, dx - dx.floor());
            let weights = [
                (0, 0, (1.0 - fy) * (1.0 - fx)),
                (0, 1, (1.0 - fy) * fx),
                (1, 0, fy * (1.0 - fx)),
                (1, 1, fy * fx),
            ];
            acc.par_chunks_mut(rect.width)
                .enumerate()
                .for_each(|(y, row)| {
                    for (ty, tx, w) in weights {
                        if w == 0.0 {
                            continue;
                        }
                        let sy = (rect.y0 as isize + y as isize + iy + ty)
                            .clamp(0, self.height as isize - 1)
                            as usize;
                        let src_row = &view[sy * self.width * 3..(sy + 1) * self.width * 3];
                        for (x, px) in row.iter_mut().enumerate() {
                            let sx = (rect.x0 as isize + x as isize + ix + tx)
                                .clamp(0, self.width as isize - 1)
                                as usize;
                            for c in 0..3 {
                                px[c] += w * lut[src_row[sx * 3 + c] as usize];
                            }
                        }
                    }
                });
        }
        let scale = 1.0 / offsets.len() as f32;
        (0..3)
            .map(|c| {
                Plane::from_vec(
                    rect.width,
                    rect.height,
                    acc.iter().map(|px| px[c] * scale).collect(),
                )
            })
            .collect()
    }
}

/// Ground truth of a refocused image: `r = ρ·|d − d_f|`, floored at 0.5 (no blur) and capped
/// at 6, the top of the radius range.
pub fn refocus_ground_truth(disparity: &Plane, focus_disparity: f32, aperture_views: f32) -> Plane {
    disparity.map(|d| (aperture_views * (d - focus_disparity).abs()).clamp(0.5, 6.0))
}

/// Aperture radii ρ (in views) the set draws from. The aperture is the set of views with
/// `u² + v² ≤ ρ²`; for these radii its area (one unit cell per view) is within 4 % of πρ², so
/// the refocused blur really is a disk of radius ρ·|d − d_f| (at ρ = 1.5 it would be a 3×3
/// square of views, 13 % wider than labelled). Below 2 the views are also too sparse for a
/// large blur to look like a disk rather than a few ghost copies.
pub const APERTURES: [f32; 5] = [2.0, 2.5, 3.0, 3.5, 4.0];

/// One refocused image of the light-field set.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LightFieldShot {
    pub scene: String,
    pub crop: [usize; 4],
    pub flip: bool,
    pub focus_disparity: f32,
    /// Aperture radius ρ in views.
    pub aperture_views: f32,
}

impl LightFieldShot {
    pub fn rect(&self) -> Rect {
        Rect::new(self.crop[0], self.crop[1], self.crop[2], self.crop[3])
    }
}

/// Draw a shot: a crop of side `side`, a flip, a focus plane between the 5th and 95th
/// percentile of the crop's disparity and the largest aperture of [`APERTURES`] that keeps the
/// farther of its 0.5th/99.5th percentiles below 70–100 % (drawn) of r = 6 (the smallest if
/// none does). A draw whose 99th-percentile radius would exceed 6.5 is rejected and drawn again
/// (up to 50 times; then the least bad draw is kept, its ground truth clamped at 6).
pub fn draw_lightfield_shot(lf: &LightField, side: usize, rng: &mut ChaCha8Rng) -> LightFieldShot {
    let mut best: Option<(f32, LightFieldShot)> = None;
    for _ in 0..50 {
        let x0 = rng.random_range(0..=lf.width - side);
        let y0 = rng.random_range(0..=lf.height - side);
        let flip = rng.random_bool(0.5);
        let disp = sorted_finite(&lf.disparity.crop(x0, y0, side, side).data);
        let (lo, hi) = (quantile(&disp, 0.005), quantile(&disp, 0.995));
        let focus = quantile(&disp, rng.random_range(0.05..0.95));
        let span = (hi - focus).max(focus - lo).max(1e-3);
        let largest = 6.0 / span * rng.random_range(0.7f32..1.0);
        let aperture = APERTURES
            .iter()
            .copied()
            .rev()
            .find(|&a| a <= largest)
            .unwrap_or(APERTURES[0]);
        let candidate = LightFieldShot {
            scene: lf.name.clone(),
            crop: [x0, y0, side, side],
            flip,
            focus_disparity: focus,
            aperture_views: aperture,
        };
        let (p1, p99) = (quantile(&disp, 0.01), quantile(&disp, 0.99));
        let worst = aperture * (p99 - focus).max(focus - p1);
        if worst <= 6.5 {
            return candidate;
        }
        if best.as_ref().is_none_or(|(w, _)| worst < *w) {
            best = Some((worst, candidate));
        }
    }
    best.expect("at least one draw").1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A light field of a fronto-parallel textured plane at integer disparity `d`: view (u, v)
    /// shows the texture shifted so that the centre pixel p appears at p − (u·d, v·d).
    fn plane_light_field(size: usize, d: isize) -> (LightField, Vec<u8>) {
        let texture = |x: isize, y: isize| -> [u8; 3] {
            let h = (x.wrapping_mul(7919) ^ y.wrapping_mul(104_729)).rem_euclid(251) as u8;
            [h, h.wrapping_mul(3), 255 - h]
        };
        let half = (GRID / 2) as isize;
        let mut views = Vec::new();
        for row in 0..GRID as isize {
            for col in 0..GRID as isize {
                let (u, v) = (row - half, col - half);
                let mut data = Vec::with_capacity(size * size * 3);
                for y in 0..size as isize {
                    for x in 0..size as isize {
                        data.extend_from_slice(&texture(x + v * d, y + u * d));
                    }
                }
                views.push(data);
            }
        }
        let centre = views[CENTRE_VIEW].clone();
        let disparity = Plane::filled(size, size, d as f32);
        (
            LightField::new("plane", size, size, views, disparity).unwrap(),
            centre,
        )
    }

    #[test]
    fn refocusing_on_the_plane_gives_back_the_centre_view() {
        let (lf, _) = plane_light_field(48, 1);
        let rect = Rect::new(8, 8, 32, 32); // away from the clamped borders (ρ·d ≤ 4 px)
        let refocused = lf.refocus(1.0, 4.0, rect, false);
        let centre = lf.centre_view(rect);
        for c in 0..3 {
            for (a, b) in refocused[c].data.iter().zip(&centre[c].data) {
                assert!((a - b).abs() < 1e-5, "channel {c}: {a} vs {b}");
            }
        }
        let gt = refocus_ground_truth(&lf.disparity, 1.0, 4.0);
        assert!(gt.data.iter().all(|&r| r == 0.5));
    }

    #[test]
    fn refocusing_off_the_plane_blurs_it() {
        let (lf, _) = plane_light_field(48, 1);
        let rect = Rect::new(8, 8, 32, 32);
        let blurred = lf.refocus(0.0, 4.0, rect, false);
        let centre = lf.centre_view(rect);
        let var = |p: &Plane| {
            let m = p.mean() as f32;
            p.data.iter().map(|v| (v - m).powi(2)).sum::<f32>() / p.len() as f32
        };
        // Averaging 49 shifted copies of a noise-like texture divides its variance.
        assert!(var(&blurred[0]) < 0.2 * var(&centre[0]));
        let gt = refocus_ground_truth(&lf.disparity, 0.0, 4.0);
        assert!(gt.data.iter().all(|&r| (r - 4.0).abs() < 1e-6));
    }

    #[test]
    fn aperture_of_zero_is_the_centre_view() {
        let (lf, _) = plane_light_field(20, 2);
        let rect = Rect::new(0, 0, 20, 20);
        let (out, centre) = (lf.refocus(0.3, 0.0, rect, false), lf.centre_view(rect));
        for c in 0..3 {
            for (a, b) in out[c].data.iter().zip(&centre[c].data) {
                assert!((a - b).abs() < 1e-6, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn apertures_cover_the_area_of_their_disk() {
        let half = (GRID / 2) as i32;
        for &a in &APERTURES {
            let views = (-half..=half)
                .flat_map(|u| (-half..=half).map(move |v| (u, v)))
                .filter(|&(u, v)| ((u * u + v * v) as f32) <= a * a + 1e-6)
                .count();
            let equivalent = (views as f32 / std::f32::consts::PI).sqrt();
            assert!(
                (equivalent / a - 1.0).abs() < 0.04,
                "ρ {a}: {views} views ≈ radius {equivalent}"
            );
        }
    }

    #[test]
    fn wrong_view_count_is_refused() {
        let err = LightField::new("x", 2, 2, vec![vec![0; 12]; 80], Plane::new(2, 2)).unwrap_err();
        assert!(err.to_string().contains("80 views"));
    }
}

//! Non-blind, spatially varying deconvolution with a defocus map (paper eq. 7, DESIGN.md §7):
//! min_x ‖Bx − y‖² + λ(‖D_h x‖_α^α + ‖D_v x‖_α^α), by IRLS with preconditioned CG.
//!
//! IRLS replaces |u|^α by its quadratic majoriser (α/2)·w·u², w = max(|u|, floor)^(α−2) at the
//! current estimate, so each pass solves the normal equations
//! (BᵀB + (λα/2)(D_hᵀW_hD_h + D_vᵀW_vD_v)) x = Bᵀy. The α/2 factor makes the fixed point the
//! stationary point of eq. 7 itself.
//! The colour channels share B, so they are solved as one block-diagonal system: one CG whose
//! vectors hold all channels of a pixel together, and one pass over the kernels per product.
//! Photographs over 2.4 MP are solved in overlapping tiles, so memory is that of one tile.
//!
//! The radii B is built from — the map made conservative — are chosen apart from the solver,
//! in [`radii`].

use serde::{Deserialize, Serialize};

use crate::blur::{check_map_finite, check_map_size, SpatialBlur, MAX_RADIUS};
use crate::error::{DmeError, Result};
use crate::imageio::ColorImage;
use crate::plane::Plane;
use crate::tiling::tiles;

mod radii;
pub use radii::{blur_radii, local_minimum};

/// Default [`DeblurConfig::in_focus_blur`]: √(0.79² − 0.5²), 0.79 px being the full method's
/// median read on all-in-focus photographs (module documentation).
pub const IN_FOCUS_BLUR: f32 = 0.6;

/// Settings of the deconvolution; the defaults are the paper's (λ, α) and DESIGN.md §7's solver.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DeblurConfig {
    /// Weight λ of the hyper-Laplacian gradient prior.
    pub lambda: f32,
    /// Exponent α of the prior.
    pub alpha: f32,
    /// Gradients below this magnitude get the weight of this magnitude (keeps w finite).
    pub weight_floor: f32,
    /// IRLS passes (re-weightings); each warm-starts from the previous solution.
    pub irls_passes: usize,
    /// CG iterations per pass at most.
    pub cg_max_iterations: usize,
    /// CG stops when ‖residual‖ ≤ tolerance · ‖Bᵀy‖.
    pub cg_tolerance: f32,
    /// B uses the map's minimum over a (2k+1)² window (k = this); 0 = the map as given. See the
    /// module documentation.
    pub map_erosion: usize,
    /// B uses √(r² − c²) for radius r, c = this (px), after the erosion: the blur an estimated
    /// map reads on in-focus parts, not deconvolved. 0 = the radii as given. See the module
    /// documentation.
    pub in_focus_blur: f32,
}

impl Default for DeblurConfig {
    fn default() -> Self {
        DeblurConfig {
            lambda: 2e-3,
            alpha: 0.8,
            weight_floor: 0.01,
            irls_passes: 4,
            cg_max_iterations: 200,
            cg_tolerance: 3e-4,
            map_erosion: 3,
            in_focus_blur: IN_FOCUS_BLUR,
        }
    }
}

impl DeblurConfig {
    /// Refuse settings the solver cannot use (callers may check before estimating a map).
    pub fn validate(&self) -> Result<()> {
        self.check()
            .map_err(|(field, rule)| DmeError::Config(format!("deblurring {field} {rule}")))
    }

    /// The first setting out of its range, as (field name, "= value: must be …").
    pub fn check(&self) -> std::result::Result<(), (&'static str, String)> {
        fn within<T: PartialOrd + std::fmt::Display + Copy>(
            field: &'static str,
            v: T,
            lo: T,
            hi: T,
            open_low: bool,
        ) -> std::result::Result<(), (&'static str, String)> {
            let low_ok = if open_low { v > lo } else { v >= lo };
            if low_ok && v <= hi {
                Ok(())
            } else {
                let bracket = if open_low { "(" } else { "[" };
                Err((field, format!("= {v}: must be in {bracket}{lo}, {hi}]")))
            }
        }
        let finite = |field: &'static str, v: f32| {
            if v.is_finite() {
                Ok(())
            } else {
                Err((field, format!("= {v}: must be a finite number")))
            }
        };
        finite("lambda", self.lambda)?;
        within("lambda", self.lambda, 0.0, 1.0, false)?;
        finite("alpha", self.alpha)?;
        within("alpha", self.alpha, 0.0, 2.0, true)?;
        finite("weight_floor", self.weight_floor)?;
        within("weight_floor", self.weight_floor, 0.0, 1.0, true)?;
        within("irls_passes", self.irls_passes, 1, 20, false)?;
        within(
            "cg_max_iterations",
            self.cg_max_iterations,
            1,
            10_000,
            false,
        )?;
        finite("cg_tolerance", self.cg_tolerance)?;
        within("cg_tolerance", self.cg_tolerance, 0.0, 1.0, true)?;
        within("map_erosion", self.map_erosion, 0, MAX_EROSION, false)?;
        finite("in_focus_blur", self.in_focus_blur)?;
        within(
            "in_focus_blur",
            self.in_focus_blur,
            0.0,
            MAX_RADIUS as f32,
            false,
        )?;
        Ok(())
    }
}

/// Largest map erosion half-width: beyond it the blur is the minimum of most of the image.
pub const MAX_EROSION: usize = 20;

/// What the solver did: CG iterations of every IRLS pass.
#[derive(Clone, Debug, Default, Serialize)]
pub struct DeblurStats {
    pub cg_iterations: Vec<usize>,
}

/// Deblur a photograph (grey or RGB) with its defocus map; the result keeps the input's bit
/// depth and its alpha channel, unchanged. The map must have the image's size.
pub fn deblur_image(
    image: &ColorImage,
    map: &Plane,
    cfg: &DeblurConfig,
) -> Result<(ColorImage, DeblurStats)> {
    let (channels, stats) = deblur_planes(&image.channels, map, cfg)?;
    Ok((
        ColorImage {
            channels,
            bit_depth: image.bit_depth,
            alpha: image.alpha.clone(),
            icc_profile: image.icc_profile.clone(),
            truncated: image.truncated,
            transfer: image.transfer.clone(),
            luminance_weights: image.luminance_weights,
            float_samples: image.float_samples,
            // New values, not the JPEG's.
            jpeg: false,
        },
        stats,
    ))
}

/// Deblur 1 to 4 planes of one image together (they share the blur of `map`). Photographs over
/// [`DEBLUR_TILE_ABOVE_PIXELS`] are solved tile by tile (see [`deblur_planes_tiled`]).
pub fn deblur_planes(
    channels: &[Plane],
    map: &Plane,
    cfg: &DeblurConfig,
) -> Result<(Vec<Plane>, DeblurStats)> {
    check_planes(channels, map)?;
    if map.len() > DEBLUR_TILE_ABOVE_PIXELS {
        solve_tiles(channels, map, cfg, DEBLUR_TILE_CORE, DEBLUR_TILE_MARGIN)
    } else {
        deblur_whole(channels, map, cfg)
    }
}

/// Margin solved around every tile's core and discarded. B reaches ≤ 6 px for our maps and the
/// prior couples only neighbours, so the solution is local: solved to convergence, the cores
/// differ from the whole-image solution by under half an 8-bit level. At the default CG
/// tolerance each problem stops on its own residual, so tiles and the whole image differ a
/// little everywhere (57 dB PSNR in the test below).
pub const DEBLUR_TILE_MARGIN: usize = 64;
/// Photographs with more pixels than this are deblurred in tiles (1536², ~2.4 MP).
pub const DEBLUR_TILE_ABOVE_PIXELS: usize = 1536 * 1536;
/// Side of a deblurring tile's core.
pub const DEBLUR_TILE_CORE: usize = 1024;

/// Deblur in overlapping tiles of `core`² plus `margin` on every side, one after the other, so
/// that memory is that of one tile (a 24-megapixel RGB photograph solved whole needs over 5 GB).
/// Each tile is an independent problem on its crop of the image and of the map; its margin is
/// thrown away. The stats hold, per IRLS pass, the most CG iterations any tile needed.
pub fn deblur_planes_tiled(
    channels: &[Plane],
    map: &Plane,
    cfg: &DeblurConfig,
    core: usize,
    margin: usize,
) -> Result<(Vec<Plane>, DeblurStats)> {
    check_planes(channels, map)?;
    solve_tiles(channels, map, cfg, core, margin)
}

/// [`deblur_planes_tiled`] on planes already checked.
fn solve_tiles(
    channels: &[Plane],
    map: &Plane,
    cfg: &DeblurConfig,
    core: usize,
    margin: usize,
) -> Result<(Vec<Plane>, DeblurStats)> {
    let mut out: Vec<Plane> = channels
        .iter()
        .map(|c| Plane::new(c.width, c.height))
        .collect();
    let mut stats = DeblurStats::default();
    for t in tiles(map.width, map.height, core, margin) {
        let tile_channels: Vec<Plane> = channels.iter().map(|c| t.outer_of(c)).collect();
        let (solved, tile_stats) = deblur_whole(&tile_channels, &t.outer_of(map), cfg)?;
        for (whole, result) in out.iter_mut().zip(&solved) {
            t.paste_core(result, whole);
        }
        let its = &mut stats.cg_iterations;
        its.resize(its.len().max(tile_stats.cg_iterations.len()), 0);
        for (a, &b) in its.iter_mut().zip(&tile_stats.cg_iterations) {
            *a = (*a).max(b);
        }
    }
    Ok((out, stats))
}

fn check_planes(channels: &[Plane], map: &Plane) -> Result<()> {
    let first = channels
        .first()
        .ok_or_else(|| DmeError::Other("deblurring needs at least one channel".into()))?;
    if channels.len() > 4 || channels.iter().any(|c| !c.same_size(first)) {
        return Err(DmeError::Other(
            "deblurring takes 1 to 4 channels of one size".into(),
        ));
    }
    check_map_size(map, first)?;
    // Checked here, not only by SpatialBlur::new: the erosion's minimum would skip a NaN.
    check_map_finite(map)
}

/// One problem over the whole of `channels` (checked by the caller).
fn deblur_whole(
    channels: &[Plane],
    map: &Plane,
    cfg: &DeblurConfig,
) -> Result<(Vec<Plane>, DeblurStats)> {
    cfg.validate()?;
    let blur = SpatialBlur::new(&blur_radii(map, cfg))?;
    if channels.len() == 1 {
        solve_lanes::<1>(&blur, channels, cfg)
    } else {
        // Four lanes even for RGB: a pixel is then one SIMD register; the spare lane stays 0.
        solve_lanes::<4>(&blur, channels, cfg)
    }
}

fn solve_lanes<const C: usize>(
    blur: &SpatialBlur,
    channels: &[Plane],
    cfg: &DeblurConfig,
) -> Result<(Vec<Plane>, DeblurStats)> {
    let n = channels[0].len();
    let mut y = vec![[0.0f32; C]; n];
    for (c, plane) in channels.iter().enumerate() {
        for (px, &v) in y.iter_mut().zip(&plane.data) {
            px[c] = v;
        }
    }
    let mut solver = Solver::<C>::new(blur, cfg);
    let mut rhs = vec![[0.0f32; C]; n];
    blur.scatter(&y, &mut rhs, &mut solver.scratch);
    let mut x = y.clone();
    let mut stats = DeblurStats::default();
    for _ in 0..cfg.irls_passes {
        solver.reweight(&x);
        stats.cg_iterations.push(solver.pcg(&rhs, &mut x));
    }
    let out = (0..channels.len())
        .map(|c| {
            Plane::from_vec(
                channels[0].width,
                channels[0].height,
                x.iter().map(|px| px[c]).collect(),
            )
        })
        .collect();
    Ok((out, stats))
}

/// The normal-equation operator of one IRLS pass and the buffers CG reuses.
struct Solver<'a, const C: usize> {
    blur: &'a SpatialBlur,
    cfg: &'a DeblurConfig,
    /// λα/2: the prior's weight in the normal equations.
    mu: f32,
    /// IRLS weights of the horizontal and vertical differences (0 where a difference leaves the
    /// image: the derivatives are "valid" differences, no wrap).
    wh: Vec<[f32; C]>,
    wv: Vec<[f32; C]>,
    /// Inverse of the Jacobi preconditioner.
    inv_diag: Vec<[f32; C]>,
    /// diag(BᵀB), fixed for the whole solve.
    blur_diag: Vec<f32>,
    blurred: Vec<[f32; C]>,
    scratch: Vec<[f32; C]>,
}

impl<'a, const C: usize> Solver<'a, C> {
    fn new(blur: &'a SpatialBlur, cfg: &'a DeblurConfig) -> Self {
        let n = blur.width() * blur.height();
        Solver {
            blur,
            cfg,
            mu: cfg.lambda * cfg.alpha / 2.0,
            wh: vec![[0.0; C]; n],
            wv: vec![[0.0; C]; n],
            inv_diag: vec![[0.0; C]; n],
            blur_diag: blur.normal_diagonal(),
            blurred: vec![[0.0; C]; n],
            scratch: Vec::new(),
        }
    }

    /// IRLS weights w = max(|Dx|, floor)^(α−2) at `x`, and the preconditioner that goes with them.
    fn reweight(&mut self, x: &[[f32; C]]) {
        let (w, h) = (self.blur.width(), self.blur.height());
        let (floor, e) = (self.cfg.weight_floor, self.cfg.alpha - 2.0);
        let weight = |d: f32| d.abs().max(floor).powf(e);
        for row in 0..h {
            for col in 0..w {
                let i = row * w + col;
                for c in 0..C {
                    self.wh[i][c] = if col + 1 < w {
                        weight(x[i + 1][c] - x[i][c])
                    } else {
                        0.0
                    };
                    self.wv[i][c] = if row + 1 < h {
                        weight(x[i + w][c] - x[i][c])
                    } else {
                        0.0
                    };
                }
            }
        }
        for i in 0..w * h {
            for c in 0..C {
                let mut d = self.wh[i][c] + self.wv[i][c];
                if i % w > 0 {
                    d += self.wh[i - 1][c];
                }
                if i >= w {
                    d += self.wv[i - w][c];
                }
                self.inv_diag[i][c] = 1.0 / (self.blur_diag[i] + self.mu * d);
            }
        }
    }

    /// out = (BᵀB + μ(D_hᵀW_hD_h + D_vᵀW_vD_v)) p
    fn apply(&mut self, p: &[[f32; C]], out: &mut [[f32; C]]) {
        self.blur.gather(p, &mut self.blurred, &mut self.scratch);
        self.blur.scatter(&self.blurred, out, &mut self.scratch);
        let (w, n, mu) = (self.blur.width(), p.len(), self.mu);
        for i in 0..n {
            for c in 0..C {
                if self.wh[i][c] != 0.0 {
                    let g = mu * self.wh[i][c] * (p[i + 1][c] - p[i][c]);
                    out[i][c] -= g;
                    out[i + 1][c] += g;
                }
                if self.wv[i][c] != 0.0 {
                    let g = mu * self.wv[i][c] * (p[i + w][c] - p[i][c]);
                    out[i][c] -= g;
                    out[i + w][c] += g;
                }
            }
        }
    }

    /// Jacobi-preconditioned CG on the current normal equations from `x`; returns iterations.
    fn pcg(&mut self, rhs: &[[f32; C]], x: &mut [[f32; C]]) -> usize {
        let (tolerance, max) = (self.cfg.cg_tolerance as f64, self.cfg.cg_max_iterations);
        crate::cg::solve(self, rhs, x, tolerance, max).iterations
    }
}

impl<const C: usize> crate::cg::System<[f32; C]> for Solver<'_, C> {
    fn apply(&mut self, x: &[[f32; C]], out: &mut [[f32; C]]) {
        Solver::apply(self, x, out);
    }
    fn precondition(&mut self, r: &[[f32; C]], z: &mut [[f32; C]]) {
        for ((zi, ri), m) in z.iter_mut().zip(r).zip(&self.inv_diag) {
            *zi = mul(ri, m);
        }
    }
    fn dot(&self, a: &[[f32; C]], b: &[[f32; C]]) -> f64 {
        dot(a, b)
    }
}

fn mul<const C: usize>(a: &[f32; C], b: &[f32; C]) -> [f32; C] {
    std::array::from_fn(|c| a[c] * b[c])
}

/// Dot product accumulated in f64 (CG's scalars need more than f32 over 10⁵ pixels).
fn dot<const C: usize>(a: &[[f32; C]], b: &[[f32; C]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(u, v)| (0..C).map(|c| u[c] * v[c]).sum::<f32>() as f64)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apps::metrics::psnr;

    /// A sharp test image with edges and texture: blocks plus a sine grating.
    fn test_image(w: usize, h: usize) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let block = if (x / 12 + y / 9) % 2 == 0 {
                0.75
            } else {
                0.25
            };
            let grating = 0.15 * ((x as f32 * 0.7).sin() * (y as f32 * 0.45).cos());
            (block + grating).clamp(0.0, 1.0)
        })
    }

    #[test]
    fn uniform_disk_blur_is_undone_with_the_true_map() {
        let sharp = test_image(64, 56);
        let map = Plane::filled(64, 56, 2.5);
        let blurry = SpatialBlur::new(&map).unwrap().blur(&sharp);
        let (out, stats) = deblur_planes(
            std::slice::from_ref(&blurry),
            &map,
            &DeblurConfig::default(),
        )
        .unwrap();
        let (before, after) = (
            psnr(&[blurry], std::slice::from_ref(&sharp)),
            psnr(&out, &[sharp]),
        );
        assert!(
            after > before + 4.0,
            "PSNR {before:.2} → {after:.2} dB ({stats:?})"
        );
    }

    #[test]
    fn colour_channels_batched_equal_channels_solved_alone() {
        let sharp = test_image(40, 30);
        let map = Plane::from_fn(40, 30, |x, _| 0.5 + x as f32 * 0.12);
        let blur = SpatialBlur::new(&map).unwrap();
        let chans: Vec<Plane> = (0..3)
            .map(|c| blur.blur(&sharp.map(|v| v * (0.5 + 0.2 * c as f32))))
            .collect();
        let cfg = DeblurConfig {
            cg_tolerance: 1e-6,
            cg_max_iterations: 500,
            ..DeblurConfig::default()
        };
        let (together, _) = deblur_planes(&chans, &map, &cfg).unwrap();
        for c in 0..3 {
            let (alone, _) = deblur_planes(&chans[c..c + 1], &map, &cfg).unwrap();
            let d = psnr(&[together[c].clone()], &[alone[0].clone()]);
            assert!(
                d > 50.0,
                "channel {c}: batched vs alone differ, PSNR {d:.1}"
            );
        }
    }

    #[test]
    fn map_of_another_size_is_refused() {
        let err = deblur_planes(
            &[Plane::new(8, 8)],
            &Plane::filled(8, 7, 1.0),
            &DeblurConfig::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("8×7"), "{err}");
    }

    #[test]
    fn local_minimum_is_the_window_minimum_clipped_at_the_borders() {
        let map = Plane::from_fn(23, 17, |x, y| ((x * 7 + y * 13) % 11) as f32 * 0.4 + 0.5);
        assert_eq!(local_minimum(&map, 0), map);
        for k in [1usize, 2, 3] {
            let got = local_minimum(&map, k);
            for y in 0..17usize {
                for x in 0..23usize {
                    let mut want = f32::INFINITY;
                    for yy in y.saturating_sub(k)..(y + k + 1).min(17) {
                        for xx in x.saturating_sub(k)..(x + k + 1).min(23) {
                            want = want.min(map.get(xx, yy));
                        }
                    }
                    assert_eq!(got.get(x, y), want, "k {k} at ({x}, {y})");
                }
            }
        }
    }

    /// An estimated map smears a defocus step over the in-focus side; building B from the local
    /// minimum keeps the sharp side from being "deblurred" into ringing.
    #[test]
    fn erosion_protects_the_in_focus_side_of_a_smeared_defocus_step() {
        let (w, h) = (72, 48);
        let sharp = test_image(w, h);
        let truth = Plane::from_fn(w, h, |x, _| if x < 36 { 0.5 } else { 3.0 });
        let blurry = SpatialBlur::new(&truth).unwrap().blur(&sharp);
        // The step reaches 6 px into the sharp side as a ramp.
        let smeared = Plane::from_fn(w, h, |x, _| {
            let t = ((x as f32 - 30.0) / 6.0).clamp(0.0, 1.0);
            0.5 + 2.5 * t
        });
        let run = |k: usize| {
            let cfg = DeblurConfig {
                map_erosion: k,
                ..DeblurConfig::default()
            };
            let (out, _) = deblur_planes(std::slice::from_ref(&blurry), &smeared, &cfg).unwrap();
            psnr(&out, std::slice::from_ref(&sharp))
        };
        let (plain, eroded) = (run(0), run(3));
        assert!(
            eroded > plain + 1.0,
            "PSNR with the map as given {plain:.2} dB, eroded by 3: {eroded:.2} dB"
        );
    }

    #[test]
    fn in_focus_blur_is_taken_off_the_radii_in_quadrature() {
        let map = Plane::from_vec(6, 1, vec![-2.0, 0.5, 0.6, 1.0, 2.0, 4.0]);
        let cfg = DeblurConfig {
            map_erosion: 0,
            in_focus_blur: 0.6,
            ..DeblurConfig::default()
        };
        let got = blur_radii(&map, &cfg);
        let want = [0.0, 0.0, 0.0, 0.8, 1.907_878, 3.954_744];
        for (g, w) in got.data.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{:?}", got.data);
        }
        let off = DeblurConfig {
            in_focus_blur: 0.0,
            ..cfg
        };
        assert_eq!(blur_radii(&map, &off), map);
    }

    /// A sharp photograph whose map reads its best focus (≤ c) is left as it is, however the
    /// prior would have liked to change it: B is the identity and the data term pins x = y.
    #[test]
    fn a_map_within_the_in_focus_blur_leaves_the_image_nearly_unchanged() {
        let sharp = test_image(48, 40);
        let map = Plane::filled(48, 40, 0.55);
        let (out, _) =
            deblur_planes(std::slice::from_ref(&sharp), &map, &DeblurConfig::default()).unwrap();
        let as_given = DeblurConfig {
            in_focus_blur: 0.0,
            map_erosion: 0,
            ..DeblurConfig::default()
        };
        let p = psnr(&out, std::slice::from_ref(&sharp));
        assert!(p > 40.0, "PSNR {p:.2} dB");
        // 0.55 rounds to the 0.55 disk, which is not quite the identity: it is deconvolved.
        let (plain, _) = deblur_planes(std::slice::from_ref(&sharp), &map, &as_given).unwrap();
        assert!(psnr(&plain, std::slice::from_ref(&sharp)) < p);
    }

    #[test]
    fn a_nan_in_the_map_is_refused_even_under_erosion() {
        let mut map = Plane::filled(8, 8, 1.0);
        map.set(3, 5, f32::NAN);
        let err = deblur_planes(&[Plane::new(8, 8)], &map, &DeblurConfig::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("(3, 5)"), "{err}");
    }

    #[test]
    fn tiles_with_the_margin_match_the_whole_image_solve() {
        // Three colour channels over a map with in-focus bands and a ramp up to 6 px.
        let (w, h) = (230, 170);
        let sharp = test_image(w, h);
        let map = Plane::from_fn(w, h, |x, y| {
            if (x + y) % 150 < 60 {
                0.5
            } else {
                1.0 + 5.0 * x as f32 / w as f32
            }
        });
        let blur = SpatialBlur::new(&map).unwrap();
        let chans: Vec<Plane> = (0..3)
            .map(|c| blur.blur(&sharp.map(|v| v * (0.6 + 0.2 * c as f32))))
            .collect();
        let compare = |cfg: &DeblurConfig, margin: usize| {
            let (whole, _) = deblur_whole(&chans, &map, cfg).unwrap();
            let (tiled, stats) = deblur_planes_tiled(&chans, &map, cfg, 80, margin).unwrap();
            assert_eq!(stats.cg_iterations.len(), cfg.irls_passes);
            let worst = whole
                .iter()
                .zip(&tiled)
                .flat_map(|(a, b)| a.data.iter().zip(&b.data).map(|(p, q)| (p - q).abs()))
                .fold(0.0f32, f32::max);
            (worst, psnr(&tiled, &whole))
        };
        // Solved to convergence, a core does not see past the margin: the problem is local.
        let converged = DeblurConfig {
            cg_tolerance: 1e-6,
            cg_max_iterations: 2000,
            ..DeblurConfig::default()
        };
        let (worst, _) = compare(&converged, DEBLUR_TILE_MARGIN);
        assert!(worst < 0.5 / 255.0, "largest difference {worst}");
        // With the default tolerance CG stops on each problem's own residual, so tiles and the
        // whole image differ by a little everywhere, far below what deblurring changes; without
        // a margin the tile borders show.
        let cfg = DeblurConfig::default();
        let (_, with_margin) = compare(&cfg, DEBLUR_TILE_MARGIN);
        let (_, without) = compare(&cfg, 0);
        assert!(with_margin > 50.0, "tiled vs whole {with_margin:.1} dB");
        assert!(
            without + 10.0 < with_margin,
            "{without:.1} vs {with_margin:.1} dB"
        );
    }
}

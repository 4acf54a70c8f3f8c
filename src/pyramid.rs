//! Photographs of any size and any blur: a scale pyramid (docs/DESIGN.md §9).
//!
//! The estimators read radii of 0.5–6 px. A photograph halved k times reads, at its own scale,
//! radii 2^k times smaller, so level k covers 0.5·2^k … 6·2^k px of the original. Levels are
//! made by averaging 2×2 pixels (in linear light: what a sensor with pixels twice as large
//! would record), down to the level that covers `max_radius`.
//!
//! Fusion, coarse to fine, one rule for every method (a ramp is 0 below its start, 1 above
//! its end, linear between): start from the coarsest level's map. Each value carries its
//! *evidence* e ∈ [0, 1]: how far some level read it inside its range (1 below
//! [`HANDOFF`].0 of that level's px) rather than at the top, where a level saturates and
//! cannot read further (0 above [`HANDOFF`].1); once read, it stays read. At each finer level k, with c the map so far
//! in level k's px and f level k's own reading, the coarser map's weight is
//! e · ramp(c over [`COARSE_ABOVE`]): where the coarser levels read more than level k can
//! (and read it inside their range), their value stands; where they read a radius level k
//! can read, level k refines it; where no level read a pixel inside its range (a flat
//! region saturates at every scale), level k's own reading stays. Level k is computed only
//! where it can change the result: not where a coarser level read, with full evidence, more
//! than [`SKIP_ABOVE`] px at level k's scale (whole tiles are skipped where no pixel needs
//! it), so large defocused regions cost only the coarse levels.
//!
//! `work_pixels` caps the finest resolution analysed: a larger photograph is first reduced to
//! it (area averaging), and the map is brought back to the photograph's size, the radii scaled
//! by the same factor, by bilinear interpolation refined with a guided filter on the
//! photograph (so the map's edges follow the image's).

use rayon::prelude::*;

use crate::error::Result;
use crate::plane::Plane;

/// Where the coarser map reads (level-k px) at most .0, level k's reading is taken; at least
/// .1, the coarser one, if some level read it inside its range.
pub const COARSE_ABOVE: (f32, f32) = (5.0, 6.5);
/// A level reads a pixel inside its range (evidence 1) below .0 of its own px, at its top
/// (evidence 0, where it saturates) above .1.
pub const HANDOFF: (f32, f32) = (5.0, 5.75);
/// Where the coarser map reads more than this (level-k px), level k is not read at all.
pub const SKIP_ABOVE: f32 = 9.0;
/// The top of every level's range, in its own pixels.
pub const LEVEL_MAX_RADIUS: f32 = 6.0;
/// Smallest side of a level: about three of the likelihood's 41-px windows. On a smaller level
/// the windows see mostly replicated borders and read large radii where there are none
/// (docs/RESULTS.md §5.2: a 90-px level of 360² light-field crops raised their MAE by a third).
pub const MIN_LEVEL_SIDE: usize = 128;

/// How far the pyramid reaches and how much of the photograph it analyses.
#[derive(Clone, Debug, PartialEq)]
pub struct PyramidOptions {
    /// Largest radius to read, px of the photograph: sets the number of levels.
    pub max_radius: f32,
    /// Largest working size in pixels (`None`: the photograph's own).
    pub work_pixels: Option<u64>,
    /// The grid each level's edge propagation is solved on.
    pub edge_grid: EdgeGrid,
}

/// The grid the edge bases' propagation is solved on, per level (docs/DESIGN.md §4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum EdgeGrid {
    /// The halved grid for levels of more than [`HALVED_EDGE_GRID_ABOVE_PIXELS`], where the
    /// propagation is the largest cost; smaller levels as the model says.
    #[default]
    Auto,
    /// The level's own grid at every level.
    Full,
    /// The halved grid at every level.
    Halved,
}

/// Levels larger than this solve their edge propagation on the halved grid under
/// [`EdgeGrid::Auto`]: the size above which a level is also tiled.
pub const HALVED_EDGE_GRID_ABOVE_PIXELS: usize = crate::tiling::TILE_ABOVE_PIXELS;

impl std::fmt::Display for EdgeGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EdgeGrid::Auto => "auto",
            EdgeGrid::Full => "full",
            EdgeGrid::Halved => "halved",
        })
    }
}

impl std::str::FromStr for EdgeGrid {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(EdgeGrid::Auto),
            "full" => Ok(EdgeGrid::Full),
            "halved" => Ok(EdgeGrid::Halved),
            other => Err(format!(
                "unknown edge grid '{other}' (auto, full or halved)"
            )),
        }
    }
}

impl EdgeGrid {
    /// The propagation halvings for a level of `pixels`, `configured` being the model's own.
    pub fn halvings(self, pixels: usize, configured: usize) -> usize {
        match self {
            EdgeGrid::Auto if pixels > HALVED_EDGE_GRID_ABOVE_PIXELS => configured.max(1),
            EdgeGrid::Auto => configured,
            EdgeGrid::Full => 0,
            EdgeGrid::Halved => configured.max(1),
        }
    }
}

/// `--max-radius` by default: four coarse levels where the photograph allows them (2048 px a
/// side or more). A blur within 4 % of the coarsest level's reach or past it reads far too
/// small (the finer levels cannot read it), so the default reaches well past the 10–60 px of
/// photographs (docs/RESULTS.md §5.2).
pub const DEFAULT_MAX_RADIUS: f32 = 96.0;

impl Default for PyramidOptions {
    fn default() -> Self {
        PyramidOptions {
            max_radius: DEFAULT_MAX_RADIUS,
            work_pixels: None,
            edge_grid: EdgeGrid::Auto,
        }
    }
}

impl PyramidOptions {
    /// Levels above the finest that reach `max_radius` for a `width × height` working image
    /// (fewer when the image is too small to halve that often).
    pub fn coarse_levels(&self, width: usize, height: usize) -> usize {
        let wanted = (self.max_radius / LEVEL_MAX_RADIUS).max(1.0).log2().ceil() as usize;
        let mut levels = 0;
        let (mut w, mut h) = (width, height);
        while levels < wanted && w.div_ceil(2) >= MIN_LEVEL_SIDE && h.div_ceil(2) >= MIN_LEVEL_SIDE
        {
            w = w.div_ceil(2);
            h = h.div_ceil(2);
            levels += 1;
        }
        levels
    }
}

/// The sizes of the levels [`estimate_pyramid`] analyses for a `width × height` photograph,
/// finest first.
pub fn level_sizes(width: usize, height: usize, options: &PyramidOptions) -> Vec<(usize, usize)> {
    let (mut w, mut h) = match options.work_pixels {
        Some(px) if (width * height) as u64 > px => reduced_size(width, height, px),
        _ => (width, height),
    };
    let mut sizes = vec![(w, h)];
    for _ in 0..options.coarse_levels(w, h) {
        w = w.div_ceil(2);
        h = h.div_ceil(2);
        sizes.push((w, h));
    }
    sizes
}

/// The size [`reduce_to`] gives a `width × height` plane.
fn reduced_size(width: usize, height: usize, pixels: u64) -> (usize, usize) {
    let (mut w, mut h) = (width, height);
    while (w * h) as u64 > 4 * pixels {
        w = w.div_ceil(2);
        h = h.div_ceil(2);
    }
    if (w * h) as u64 <= pixels {
        return (w, h);
    }
    let s = (pixels as f64 / (w * h) as f64).sqrt();
    (
        ((w as f64 * s).floor() as usize).max(1),
        ((h as f64 * s).floor() as usize).max(1),
    )
}

/// What one level of the pyramid did, for `--timings` and the map's metadata.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LevelReport {
    /// 0 for the photograph's scale, k for 2^k times smaller.
    pub level: usize,
    /// Width of the level in pixels.
    pub width: usize,
    /// Height of the level in pixels.
    pub height: usize,
    /// Share of the level's pixels whose reading the fusion asked for.
    pub needed: f64,
}

/// The mean of every 2×2 block (a last odd row or column averages with itself). Rows in
/// parallel: at 50 MP this runs while no other work does.
pub fn downscale_half(p: &Plane) -> Plane {
    let (w, h) = (p.width.div_ceil(2), p.height.div_ceil(2));
    let mut out = Plane::new(w, h);
    out.data
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let y0 = 2 * y;
            let (r0, r1) = (p.row(y0), p.row((y0 + 1).min(p.height - 1)));
            for (x, v) in row.iter_mut().enumerate() {
                let (x0, x1) = (2 * x, (2 * x + 1).min(p.width - 1));
                *v = 0.25 * (r0[x0] + r0[x1] + r1[x0] + r1[x1]);
            }
        });
    out
}

/// Bilinear resampling to `width × height`, pixel centres aligned (edges clamped). Rows in
/// parallel, as [`downscale_half`].
pub fn resample(p: &Plane, width: usize, height: usize) -> Plane {
    let (sx, sy) = (
        p.width as f32 / width as f32,
        p.height as f32 / height as f32,
    );
    let mut out = Plane::new(width, height);
    out.data
        .par_chunks_mut(width.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (p.height - 1) as f32);
            let (y0, ty) = (fy.floor() as usize, fy - fy.floor());
            let y1 = (y0 + 1).min(p.height - 1);
            let (r0, r1) = (p.row(y0), p.row(y1));
            for (x, v) in row.iter_mut().enumerate() {
                let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (p.width - 1) as f32);
                let (x0, tx) = (fx.floor() as usize, fx - fx.floor());
                let x1 = (x0 + 1).min(p.width - 1);
                let top = r0[x0] + tx * (r0[x1] - r0[x0]);
                let bottom = r1[x0] + tx * (r1[x1] - r1[x0]);
                *v = top + ty * (bottom - top);
            }
        });
    out
}

/// Area-average `p` down to at most `pixels` (halving while it can, then bilinear from at
/// most twice the target, which then averages at most 2×2).
pub fn reduce_to(p: &Plane, pixels: u64) -> Plane {
    let mut cur = p.clone();
    while (cur.len() as u64) > 4 * pixels {
        cur = downscale_half(&cur);
    }
    if cur.len() as u64 <= pixels {
        return cur;
    }
    let (w, h) = reduced_size(p.width, p.height, pixels);
    // Smooth by the half-pixel the resampling skips, then sample.
    resample(&box_blur(&cur, 1), w, h)
}

/// Mean over a (2r+1)² box, edges clamped; by running sums, O(1) per pixel.
fn box_blur(p: &Plane, r: usize) -> Plane {
    let pass = |src: &Plane, horizontal: bool| {
        let (w, h) = (src.width, src.height);
        let (n, lines) = if horizontal { (w, h) } else { (h, w) };
        let mut out = Plane::new(w, h);
        let get = |line: usize, i: isize| {
            let i = i.clamp(0, n as isize - 1) as usize;
            if horizontal {
                src.get(i, line)
            } else {
                src.get(line, i)
            }
        };
        for line in 0..lines {
            let mut sum: f64 = (-(r as isize)..=r as isize)
                .map(|i| get(line, i) as f64)
                .sum();
            for i in 0..n {
                let v = (sum / (2 * r + 1) as f64) as f32;
                if horizontal {
                    out.set(i, line, v);
                } else {
                    out.set(line, i, v);
                }
                sum += get(line, i as isize + r as isize + 1) as f64
                    - get(line, i as isize - r as isize) as f64;
            }
        }
        out
    };
    pass(&pass(p, true), false)
}

/// He et al.'s guided filter of `src` by `guide` (same size): the output is locally an affine
/// function of the guide, so it takes the guide's edges.
pub fn guided_filter(guide: &Plane, src: &Plane, r: usize, eps: f32) -> Plane {
    let (a, b) = guided_coefficients(guide, src, r, eps);
    affine_of(&a, &b, guide)
}

/// `src`, solved on `coarse_guide`'s grid, brought to `fine_guide`'s (He and Sun's fast guided
/// filter): the guided filter's coefficients are fitted on the coarse grid, resampled
/// bilinearly and applied to the fine guide, so the result follows the fine guide's edges.
pub fn guided_upsample(
    coarse_guide: &Plane,
    src: &Plane,
    fine_guide: &Plane,
    r: usize,
    eps: f32,
) -> Plane {
    let (a, b) = guided_coefficients(coarse_guide, src, r, eps);
    let (w, h) = (fine_guide.width, fine_guide.height);
    affine_of(&resample(&a, w, h), &resample(&b, w, h), fine_guide)
}

/// Box means over (2r + 1)² windows of the guided filter's a and b: src ≈ a·guide + b.
fn guided_coefficients(guide: &Plane, src: &Plane, r: usize, eps: f32) -> (Plane, Plane) {
    let mean_i = box_blur(guide, r);
    let mean_p = box_blur(src, r);
    let ip = Plane::from_vec(
        guide.width,
        guide.height,
        guide
            .data
            .iter()
            .zip(&src.data)
            .map(|(a, b)| a * b)
            .collect(),
    );
    let ii = guide.map(|v| v * v);
    let mean_ip = box_blur(&ip, r);
    let mean_ii = box_blur(&ii, r);
    let n = guide.len();
    let mut a = Plane::new(guide.width, guide.height);
    let mut b = Plane::new(guide.width, guide.height);
    for k in 0..n {
        let cov = mean_ip.data[k] - mean_i.data[k] * mean_p.data[k];
        let var = mean_ii.data[k] - mean_i.data[k] * mean_i.data[k];
        a.data[k] = cov / (var + eps);
        b.data[k] = mean_p.data[k] - a.data[k] * mean_i.data[k];
    }
    (box_blur(&a, r), box_blur(&b, r))
}

fn affine_of(a: &Plane, b: &Plane, guide: &Plane) -> Plane {
    Plane::from_vec(
        guide.width,
        guide.height,
        guide
            .data
            .iter()
            .zip(a.data.iter().zip(&b.data))
            .map(|(g, (a, b))| a * g + b)
            .collect(),
    )
}

/// 0 below `lo`, 1 above `hi`, linear in between.
fn ramp(v: f32, (lo, hi): (f32, f32)) -> f32 {
    ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
}

/// The weight of the coarser map's reading `coarse` (level-k px) against level k's own.
pub fn coarse_weight(coarse: f32) -> f32 {
    ramp(coarse, COARSE_ABOVE)
}

/// How far a level's reading `fine` (its own px) is inside its range.
pub fn fine_weight(fine: f32) -> f32 {
    let (lo, hi) = HANDOFF;
    ((hi - fine) / (hi - lo)).clamp(0.0, 1.0)
}

/// Estimate over the pyramid of `image`: `estimate_level(level_image, level, needed)` reads
/// one level (radii in that level's pixels), where `needed` (when given) marks the pixels
/// whose reading the fusion will use, so that tiles with none may be skipped (their values
/// are then ignored). Returns the map at `image`'s size, radii in its pixels.
pub fn estimate_pyramid<E: From<crate::error::DmeError>>(
    image: &Plane,
    options: &PyramidOptions,
    mut estimate_level: impl FnMut(&Plane, usize, Option<&Plane>) -> std::result::Result<Plane, E>,
    reports: &mut Vec<LevelReport>,
) -> std::result::Result<Plane, E> {
    estimate_pyramid_with_confidence(
        image,
        options,
        |level, k, needed| estimate_level(level, k, needed).map(|m| (m, Vec::new())),
        reports,
    )
    .map(|(map, _)| map)
}

/// [`estimate_pyramid`] where every level also returns confidence planes (in [0, 1], the same
/// number at every level): they are fused with the maps' weights and brought back to
/// `image`'s size, so each pixel's confidence is that of the levels its radius was read from.
pub fn estimate_pyramid_with_confidence<E: From<crate::error::DmeError>>(
    image: &Plane,
    options: &PyramidOptions,
    mut estimate_level: impl FnMut(
        &Plane,
        usize,
        Option<&Plane>,
    ) -> std::result::Result<(Plane, Vec<Plane>), E>,
    reports: &mut Vec<LevelReport>,
) -> std::result::Result<(Plane, Vec<Plane>), E> {
    // Level 0 is the photograph itself unless it is reduced to the working size.
    let work = match options.work_pixels {
        Some(px) if image.len() as u64 > px => std::borrow::Cow::Owned(reduce_to(image, px)),
        _ => std::borrow::Cow::Borrowed(image),
    };
    let coarse = options.coarse_levels(work.width, work.height);
    let mut coarser: Vec<Plane> = Vec::with_capacity(coarse);
    for _ in 0..coarse {
        let next = downscale_half(coarser.last().unwrap_or(&work));
        coarser.push(next);
    }
    let levels: Vec<&Plane> = std::iter::once(&*work).chain(&coarser).collect();
    // Coarsest level first, whole. `evidence` is how much of each pixel's value some level
    // read inside its range (1) rather than at its top, where it saturates (0).
    let top = levels.len() - 1;
    let (mut fused, mut confidence) = estimate_level(levels[top], top, None)?;
    let mut evidence = fused.map(fine_weight);
    reports.push(LevelReport {
        level: top,
        width: levels[top].width,
        height: levels[top].height,
        needed: 1.0,
    });
    for k in (0..top).rev() {
        let level = levels[k];
        // The map so far, at level k's size and in its pixels. Made twice, before and after
        // level k's estimate, so that it does not sit in memory beside it (at 50 MP the two
        // planes take 400 MB).
        let coarse_planes = || {
            (
                resample(&fused, level.width, level.height).map(|r| 2.0 * r),
                resample(&evidence, level.width, level.height),
            )
        };
        let settled = |c: f32, e: f32| e >= 1.0 && c >= SKIP_ABOVE;
        let needed = {
            let (coarse_map, coarse_evidence) = coarse_planes();
            Plane::from_vec(
                level.width,
                level.height,
                coarse_map
                    .data
                    .iter()
                    .zip(&coarse_evidence.data)
                    .map(|(&c, &e)| if settled(c, e) { 0.0 } else { 1.0 })
                    .collect(),
            )
        };
        let coarse_conf = || -> Vec<Plane> {
            confidence
                .iter()
                .map(|c| resample(c, level.width, level.height))
                .collect()
        };
        let share = needed.data.iter().filter(|&&v| v > 0.0).count() as f64 / needed.len() as f64;
        reports.push(LevelReport {
            level: k,
            width: level.width,
            height: level.height,
            needed: share,
        });
        if share == 0.0 {
            (fused, evidence) = coarse_planes();
            confidence = coarse_conf();
            continue;
        }
        let (fine, fine_conf) = estimate_level(level, k, Some(&needed))?;
        drop(needed);
        // Per pixel: the weight of level k's reading, and the evidence of the result, blended
        // into the coarser planes in place (at 24 MP each plane is 96 MB).
        // In parallel (at 24 MP this ran with the other core idle): the confidence first, while
        // the map and evidence are still the coarser ones its weights are read from.
        let blend = |c: f32, e: f32, f: f32| {
            if settled(c, e) {
                (0.0, 1.0)
            } else {
                let wc = e * coarse_weight(c);
                (1.0 - wc, (1.0 - wc) * fine_weight(f).max(e) + wc * e)
            }
        };
        let ((mut map, mut ev), mut conf) = (coarse_planes(), coarse_conf());
        for (cc, fc) in conf.iter_mut().zip(&fine_conf) {
            cc.data
                .par_iter_mut()
                .zip(&fc.data)
                .zip(map.data.par_iter().zip(&ev.data).zip(&fine.data))
                .for_each(|((cc, &fc), ((&c, &e), &f))| {
                    let (w, _) = blend(c, e, f);
                    *cc = w * fc + (1.0 - w) * *cc;
                });
        }
        map.data
            .par_iter_mut()
            .zip(&mut ev.data)
            .zip(&fine.data)
            .for_each(|((c, e), &f)| {
                let (w, next) = blend(*c, *e, f);
                *c = w * f + (1.0 - w) * *c;
                *e = next;
            });
        fused = map;
        evidence = ev;
        confidence = conf;
    }
    if (fused.width, fused.height) == (image.width, image.height) {
        return Ok((fused, confidence));
    }
    // Back to the photograph's size: radii scale with it, edges follow the photograph.
    let scale = image.width as f32 / fused.width as f32;
    let up = resample(&fused, image.width, image.height).map(|r| r * scale);
    let r = (2.0 * scale).ceil() as usize;
    let refined = guided_filter(image, &up, r.max(1), 1e-4);
    let confidence = confidence
        .iter()
        .map(|c| resample(c, image.width, image.height).map(|v| v.clamp(0.0, 1.0)))
        .collect();
    Ok((
        refined.map(|v| v.max(crate::imageio::MIN_MAP_RADIUS)),
        confidence,
    ))
}

/// The pyramid's map without a need mask (for tests and callers that read every level).
pub fn estimate_pyramid_simple(
    image: &Plane,
    options: &PyramidOptions,
    estimate_level: impl FnMut(&Plane, usize, Option<&Plane>) -> Result<Plane>,
) -> Result<Plane> {
    let mut reports = Vec::new();
    estimate_pyramid(image, options, estimate_level, &mut reports)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_region_no_level_reads_keeps_the_finest_reading() {
        // Flat: every level reads the top of its range.
        let image = Plane::new(256, 256);
        let map = estimate_pyramid_simple(&image, &PyramidOptions::default(), |level, _, _| {
            Ok(Plane::filled(level.width, level.height, LEVEL_MAX_RADIUS))
        })
        .unwrap();
        assert!(map
            .data
            .iter()
            .all(|&v| (v - LEVEL_MAX_RADIUS).abs() < 1e-4));
    }

    #[test]
    fn level_sizes_are_the_sizes_the_pyramid_makes() {
        for &(w, h, work) in &[
            (700, 300, None),
            (901, 77, Some(20_000)),
            (640, 480, Some(50_000)),
        ] {
            let options = PyramidOptions {
                max_radius: 48.0,
                work_pixels: work,
                ..PyramidOptions::default()
            };
            let image = Plane::new(w, h);
            let mut level = match work {
                Some(px) => reduce_to(&image, px),
                None => image,
            };
            for &(lw, lh) in &level_sizes(w, h, &options) {
                assert_eq!((level.width, level.height), (lw, lh));
                level = downscale_half(&level);
            }
        }
    }

    #[test]
    fn levels_reach_the_largest_radius_while_the_image_allows() {
        let o = PyramidOptions::default();
        assert_eq!(o.coarse_levels(4000, 3000), 4);
        assert_eq!(o.coarse_levels(6000, 4000), 4);
        assert_eq!(o.coarse_levels(2048, 1024), 3);
        assert_eq!(o.coarse_levels(360, 360), 1);
        assert_eq!(o.coarse_levels(1024, 1024), 3);
        assert_eq!(o.coarse_levels(250, 250), 0);
        let o = PyramidOptions {
            max_radius: 6.0,
            ..o
        };
        assert_eq!(o.coarse_levels(4000, 3000), 0);
    }

    #[test]
    fn halving_averages_and_resampling_is_exact_on_ramps() {
        let p = Plane::from_fn(8, 6, |x, y| (x + 10 * y) as f32);
        let h = downscale_half(&p);
        assert_eq!((h.width, h.height), (4, 3));
        assert!((h.get(1, 1) - (2.5 + 25.0)).abs() < 1e-5);
        let ramp = Plane::from_fn(16, 16, |x, _| x as f32);
        let up = resample(&ramp, 32, 32);
        // Interior samples of a ramp are linear in the new pixel centres.
        assert!((up.get(10, 3) - ((10.0 + 0.5) / 2.0 - 0.5)).abs() < 1e-5);
    }

    #[test]
    fn fusion_takes_the_coarse_level_for_large_radii_and_the_fine_for_small() {
        // A fake estimator: it reads the true radius (level-k px) but saturates at the top of
        // its range, as the real ones do.
        let truth_full = |x: usize| if x < 256 { 1.0f32 } else { 20.0 };
        let image = Plane::new(512, 512);
        let options = PyramidOptions::default();
        let map = estimate_pyramid_simple(&image, &options, |level, k, _| {
            let s = (1usize << k) as f32;
            Ok(Plane::from_fn(level.width, level.height, |x, _| {
                (truth_full(x << k) / s).clamp(0.5, LEVEL_MAX_RADIUS)
            }))
        })
        .unwrap();
        assert_eq!((map.width, map.height), (512, 512));
        assert!((map.get(20, 20) - 1.0).abs() < 1e-4, "{}", map.get(20, 20));
        assert!(
            (map.get(470, 20) - 20.0).abs() < 0.5,
            "{}",
            map.get(470, 20)
        );
    }

    #[test]
    fn a_work_size_cap_returns_the_map_at_the_input_size() {
        let image = Plane::from_fn(300, 200, |x, y| ((x / 20 + y / 20) % 2) as f32);
        let options = PyramidOptions {
            max_radius: 6.0,
            work_pixels: Some(150 * 100),
            ..PyramidOptions::default()
        };
        let map = estimate_pyramid_simple(&image, &options, |level, _, _| {
            assert_eq!((level.width, level.height), (150, 100));
            Ok(Plane::filled(level.width, level.height, 2.0))
        })
        .unwrap();
        assert_eq!((map.width, map.height), (300, 200));
        // A level-0 radius of 2 at half size is 4 px of the photograph.
        assert!(map.data.iter().all(|&r| (r - 4.0).abs() < 1e-3));
    }

    #[test]
    fn guided_filter_keeps_a_constant_and_follows_edges() {
        let guide = Plane::from_fn(64, 64, |x, _| if x < 32 { 0.0 } else { 1.0 });
        let flat = Plane::filled(64, 64, 3.0);
        let out = guided_filter(&guide, &flat, 4, 1e-4);
        assert!(out.data.iter().all(|v| (v - 3.0).abs() < 1e-3));
        // A blurry step in the source becomes sharp along the guide's edge.
        let soft = Plane::from_fn(64, 64, |x, _| 1.0 + (x as f32 - 28.0).clamp(0.0, 8.0) / 8.0);
        let out = guided_filter(&guide, &soft, 4, 1e-4);
        assert!(out.get(30, 10) < out.get(34, 10));
    }

    #[test]
    fn guided_upsampling_keeps_a_constant_and_puts_a_step_where_the_fine_guide_has_it() {
        // The step at x = 33 falls inside a 2×2 block of the halved guide (columns 32, 33).
        let fine = Plane::from_fn(66, 40, |x, _| if x < 33 { 0.2 } else { 0.8 });
        let coarse = downscale_half(&fine);
        let flat = Plane::filled(coarse.width, coarse.height, 2.5);
        let out = guided_upsample(&coarse, &flat, &fine, 1, 1e-4);
        assert_eq!((out.width, out.height), (66, 40));
        assert!(out.data.iter().all(|v| (v - 2.5).abs() < 1e-4));
        // A map that is 1 on the dark side and 3 on the bright side, blurred across the
        // mixed block on the halved grid, comes back sharp at the fine guide's edge.
        let src = Plane::from_fn(coarse.width, coarse.height, |x, _| {
            1.0 + 2.0 * (coarse.get(x, 0) - 0.2) / 0.6
        });
        let out = guided_upsample(&coarse, &src, &fine, 1, 1e-4);
        for y in [0, 20, 39] {
            assert!((out.get(32, y) - 1.0).abs() < 0.02, "{}", out.get(32, y));
            assert!((out.get(33, y) - 3.0).abs() < 0.02, "{}", out.get(33, y));
        }
    }
}

//! Large photographs in overlapping tiles, so memory stays bounded whatever the image size.
//!
//! Why: the RTF holds a dozen channels, the leaf of every factor and the assembled system per
//! pixel, and the edge propagation a 25-tap stencil and its multigrid hierarchy: held for a
//! whole 24-megapixel photograph that is several GB. Each tile is the core plus a margin
//! that is estimated and thrown away, so what a core pixel sees is what it would see in the
//! whole image:
//! * the likelihood feature depends on a 41-pixel window (half-width 20) and the image's noise
//!   level — which is estimated once on the whole image and fixed for every tile;
//! * the RTF's CRF is local (its systems are diagonally dominant; CG converges in a few
//!   iterations), so the margin leaves its solution unchanged to well below the map's error
//!   (tested in `tests/tiling.rs`).
//! * DEPARTURE (edge-based maps only): the matting propagation is global — in a flat region the
//!   map comes from far-away edges — and the Canny threshold is relative to the tile's largest
//!   gradient, so on tiled images the edge maps are those of each tile plus its margin.
//!
//! Images up to [`TILE_ABOVE_PIXELS`] are never tiled (their results are exact).
//! Deblurring uses the same tiling (`crate::apps::deblur_planes_tiled`), with its own sizes.

use crate::plane::{Plane, Rect};

/// Images with more pixels than this are tiled (1152², ~1.3 MP): the default method's
/// working set is about 1.1 kB per pixel, so an image of this size peaks at 1.4 GB
/// (docs/DESIGN.md §11).
pub const TILE_ABOVE_PIXELS: usize = 1152 * 1152;
/// Side of a tile's core: with its margins a tile has 1152² pixels. Tiled levels solve the
/// edge propagation on the halved grid, so such a tile's working set leaves room under 2 GB
/// for a 50 MP photograph's own planes (1.5 GB in all); the margins add a fifth to the work
/// where 768² cores added a third (docs/DESIGN.md §11).
pub const TILE_CORE: usize = 1024;
/// Side of a tile's core when the edge propagation runs on the full grid (`--edge-grid full`):
/// 896² tiles, whose working set fits the same bound.
pub const TILE_CORE_FULL_EDGE_GRID: usize = 768;
/// Margin estimated around every core and discarded.
pub const TILE_MARGIN: usize = 64;
/// The narrower margin of the likelihood feature and the RTF inside a tile (the edge maps use
/// all of [`TILE_MARGIN`]): a core pixel's value depends on inputs up to the likelihood's
/// half-window (20 px) plus the CRF's reach away; with 48 px the maps are those of 64 px
/// (docs/DESIGN.md §11).
pub const FEATURE_MARGIN: usize = 48;

/// One tile: the rectangle to estimate (`outer`, core plus margin, clipped to the image) and
/// where its core lies, in image and in tile coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    pub outer_x: usize,
    pub outer_y: usize,
    pub outer_w: usize,
    pub outer_h: usize,
    pub core_x: usize,
    pub core_y: usize,
    pub core_w: usize,
    pub core_h: usize,
}

impl Tile {
    /// The tile's outer rectangle of a whole-image plane.
    pub fn outer_of(&self, plane: &Plane) -> Plane {
        plane.crop(self.outer_x, self.outer_y, self.outer_w, self.outer_h)
    }

    /// The tile's core of a whole-image plane.
    pub fn core_of(&self, plane: &Plane) -> Plane {
        plane.crop(self.core_x, self.core_y, self.core_w, self.core_h)
    }

    /// The core grown by `margin` on every side, clipped to the outer rectangle, in the outer
    /// rectangle's coordinates.
    pub fn core_with_margin(&self, margin: usize) -> Rect {
        let x0 = self.core_x.saturating_sub(margin).max(self.outer_x);
        let y0 = self.core_y.saturating_sub(margin).max(self.outer_y);
        let x1 = (self.core_x + self.core_w + margin).min(self.outer_x + self.outer_w);
        let y1 = (self.core_y + self.core_h + margin).min(self.outer_y + self.outer_h);
        Rect {
            x: x0 - self.outer_x,
            y: y0 - self.outer_y,
            width: x1 - x0,
            height: y1 - y0,
        }
    }

    /// The same core with `r` (in this tile's outer coordinates, as
    /// [`Tile::core_with_margin`] gives it) as its outer rectangle.
    pub fn within(&self, r: Rect) -> Tile {
        Tile {
            outer_x: self.outer_x + r.x,
            outer_y: self.outer_y + r.y,
            outer_w: r.width,
            outer_h: r.height,
            ..*self
        }
    }

    /// Copy the core of `result` (a plane of the outer rectangle's size) into `whole`.
    pub fn paste_core(&self, result: &Plane, whole: &mut Plane) {
        let inner = result.crop(
            self.core_x - self.outer_x,
            self.core_y - self.outer_y,
            self.core_w,
            self.core_h,
        );
        whole.paste(&inner, self.core_x, self.core_y);
    }
}

/// Tiles covering a `width × height` image: cores partition it, each outer rectangle is the
/// core grown by `margin` on every side (clipped to the image).
pub fn tiles(width: usize, height: usize, core: usize, margin: usize) -> Vec<Tile> {
    assert!(core > 0);
    let mut out = Vec::new();
    for cy in (0..height).step_by(core) {
        for cx in (0..width).step_by(core) {
            let core_w = core.min(width - cx);
            let core_h = core.min(height - cy);
            let outer_x = cx.saturating_sub(margin);
            let outer_y = cy.saturating_sub(margin);
            let outer_w = (cx + core_w + margin).min(width) - outer_x;
            let outer_h = (cy + core_h + margin).min(height) - outer_y;
            out.push(Tile {
                outer_x,
                outer_y,
                outer_w,
                outer_h,
                core_x: cx,
                core_y: cy,
                core_w,
                core_h,
            });
        }
    }
    out
}

/// [`estimate_tiled`] on the tiles `wanted` accepts, for estimates of several planes (a map
/// and its confidence): every tile returns the same number of planes, each assembled from the
/// cores; the planes of the other tiles are left at the map's lowest radius (their values are
/// not used). `estimate` returns the planes and the part of the outer rectangle they cover
/// (one that holds the core).
pub fn estimate_tiled_planes_where<E>(
    image: &Plane,
    core: usize,
    margin: usize,
    wanted: impl Fn(&Tile) -> bool,
    mut estimate: impl FnMut(&Tile, &Plane) -> Result<(Vec<Plane>, Rect), E>,
) -> Result<Vec<Plane>, E> {
    let blank = || Plane::filled(image.width, image.height, crate::imageio::MIN_MAP_RADIUS);
    let mut whole: Vec<Plane> = Vec::new();
    for t in tiles(image.width, image.height, core, margin) {
        if !wanted(&t) {
            continue;
        }
        let (planes, covered) = estimate(&t, &t.outer_of(image))?;
        if whole.is_empty() {
            whole = planes.iter().map(|_| blank()).collect();
        }
        for (p, w) in planes.iter().zip(whole.iter_mut()) {
            t.within(covered).paste_core(p, w);
        }
    }
    if whole.is_empty() {
        whole.push(blank());
    }
    Ok(whole)
}

/// Run `estimate` on every tile of `image` in turn (each estimate is parallel inside; tiles in
/// sequence keep one tile's working memory at a time) and assemble the cores.
pub fn estimate_tiled<E>(
    image: &Plane,
    core: usize,
    margin: usize,
    mut estimate: impl FnMut(&Plane) -> Result<Plane, E>,
) -> Result<Plane, E> {
    let mut map = Plane::new(image.width, image.height);
    for t in tiles(image.width, image.height, core, margin) {
        let tile_map = estimate(&t.outer_of(image))?;
        t.paste_core(&tile_map, &mut map);
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cores_partition_the_image_and_margins_stay_inside() {
        for &(w, h) in &[(1, 1), (10, 7), (100, 100), (257, 129), (1000, 31)] {
            let mut covered = vec![0u8; w * h];
            for t in tiles(w, h, 64, 9) {
                assert!(t.outer_x + t.outer_w <= w && t.outer_y + t.outer_h <= h);
                assert!(t.outer_x <= t.core_x && t.core_x + t.core_w <= t.outer_x + t.outer_w);
                assert!(t.outer_y <= t.core_y && t.core_y + t.core_h <= t.outer_y + t.outer_h);
                // The margin is the full 9 pixels wherever the image allows it.
                assert_eq!(t.core_x - t.outer_x, t.core_x.min(9));
                for y in t.core_y..t.core_y + t.core_h {
                    for x in t.core_x..t.core_x + t.core_w {
                        covered[y * w + x] += 1;
                    }
                }
            }
            assert!(covered.iter().all(|&c| c == 1), "{w}x{h}");
        }
    }

    #[test]
    fn a_narrower_margin_grows_the_core_inside_the_outer_rectangle() {
        for t in tiles(257, 129, 64, 9) {
            let r = t.core_with_margin(4);
            // In image coordinates: the core plus 4 px wherever the image allows it.
            let (x0, y0) = (t.outer_x + r.x, t.outer_y + r.y);
            assert_eq!(x0, t.core_x.saturating_sub(4));
            assert_eq!(y0, t.core_y.saturating_sub(4));
            assert_eq!(x0 + r.width, (t.core_x + t.core_w + 4).min(257));
            assert_eq!(y0 + r.height, (t.core_y + t.core_h + 4).min(129));
            // A margin wider than the outer one stops at the outer rectangle.
            let wide = t.core_with_margin(20);
            assert_eq!((wide.x, wide.y), (0, 0));
            assert_eq!((wide.width, wide.height), (t.outer_w, t.outer_h));
        }
    }

    #[test]
    fn a_pointwise_estimate_is_reassembled_exactly() {
        let img = Plane::from_fn(300, 170, |x, y| (x * 7 + y * 13) as f32);
        let map = estimate_tiled(&img, 64, 5, |t| Ok::<_, ()>(t.map(|v| v * 2.0))).unwrap();
        assert_eq!(map, img.map(|v| v * 2.0));
    }

    #[test]
    fn a_local_filter_sees_the_same_neighbourhood_as_on_the_whole_image() {
        // A 5×5 box mean (radius 2, mirror at the image border) tiled with margin 2 equals
        // the untiled one: the margin is all a local estimate needs.
        let img = Plane::from_fn(150, 90, |x, y| ((x * 31 + y * 17) % 23) as f32);
        let boxed = |p: &Plane| {
            Plane::from_fn(p.width, p.height, |x, y| {
                let mut s = 0.0;
                for dy in -2..=2isize {
                    for dx in -2..=2isize {
                        s += p.get_mirror(x as isize + dx, y as isize + dy);
                    }
                }
                s / 25.0
            })
        };
        let tiled = estimate_tiled(&img, 40, 2, |t| Ok::<_, ()>(boxed(t))).unwrap();
        let whole = boxed(&img);
        // Only where mirroring reaches the tile's (not the image's) border can they differ —
        // never, since the margin covers the radius.
        assert_eq!(tiled, whole);
    }
}

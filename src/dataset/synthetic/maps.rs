//! Ground-truth defocus maps of the three kinds of the paper's synthetic set (§4.1): uniform,
//! piecewise uniform with sharp discontinuities, and gradually varying.

use std::f32::consts::PI;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::blur::{quantise_radius, MAX_RADIUS, MIN_RADIUS};
use crate::plane::Plane;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MapKind {
    /// One radius over the whole image.
    Uniform,
    /// 2–4 regions (Voronoi cells, straight boundaries), each of one radius.
    Piecewise,
    /// A linear ramp or a smooth low-frequency field.
    Gradual,
    /// A foreground object in front of a background, rendered with occlusion (not a map kind
    /// of the paper; `dme synth --layered`, see [`super::layered`]).
    Layered,
}

impl MapKind {
    /// The paper's three kinds.
    pub const ALL: [MapKind; 3] = [MapKind::Uniform, MapKind::Piecewise, MapKind::Gradual];
    /// The paper's three and the layered kind.
    pub const WITH_LAYERED: [MapKind; 4] = [
        MapKind::Uniform,
        MapKind::Piecewise,
        MapKind::Gradual,
        MapKind::Layered,
    ];

    /// The manifest's `kind` string.
    pub fn name(self) -> &'static str {
        match self {
            MapKind::Uniform => "uniform",
            MapKind::Piecewise => "piecewise",
            MapKind::Gradual => "gradual",
            MapKind::Layered => "layered",
        }
    }
}

/// Smallest radius difference between two regions of a piecewise map, so every boundary is a
/// real discontinuity rather than a step of one quantum.
pub const MIN_REGION_GAP: f32 = 0.5;
/// Smallest spread (max − min) of a gradual map, so it really varies.
pub const MIN_GRADUAL_SPREAD: f32 = 1.0;

/// A random map of `kind`, `size × size`, radii in [0.5, 6] on the blur's 0.05 grid.
///
/// `in_focus` is the share of radius draws that fall inside the depth of field. A thin lens
/// blurs every depth near the focal plane by less than a pixel, and ground truth clamps it to
/// 0.5 (DESIGN.md §6), so real photographs have whole regions at exactly 0.5 px — the subject in
/// focus — which radii drawn uniformly from [0.5, 6] never give. Draws are uniform on
/// [lo, 6] with lo ≤ 0.5 chosen so that a share `in_focus` of them lies below 0.5, then clamped:
/// uniform maps are then in focus, piecewise maps have in-focus regions, and gradual maps run
/// flat where they cross the focal plane. 0 gives the uniform [0.5, 6] draws.
pub fn random_map(kind: MapKind, size: usize, in_focus: f32, rng: &mut impl Rng) -> Plane {
    let (floor, hi) = (MIN_RADIUS as f32, MAX_RADIUS as f32);
    let p = in_focus.clamp(0.0, 0.9);
    // Solve (floor − lo) / (hi − lo) = p for lo.
    let draw = Draw {
        lo: (floor - p * hi) / (1.0 - p),
        hi,
        floor,
    };
    let map = match kind {
        MapKind::Uniform => Plane::filled(size, size, draw.sample(rng)),
        MapKind::Piecewise => piecewise(size, &draw, rng),
        MapKind::Gradual => {
            if rng.random_bool(0.5) {
                ramp(size, &draw, rng)
            } else {
                smooth_field(size, &draw, rng)
            }
        }
        // Its map is the render's, not drawn first (`make_sample`).
        MapKind::Layered => unreachable!("layered maps come from the layered render"),
    };
    map.map(|r| quantise_radius(r.max(floor)) as f32)
}

/// Radius draws: uniform on [lo, hi], clamped to `floor` by the caller (lo < floor puts a
/// share of the draws in focus).
struct Draw {
    lo: f32,
    hi: f32,
    floor: f32,
}

impl Draw {
    fn sample(&self, rng: &mut impl Rng) -> f32 {
        rng.random_range(self.lo..=self.hi)
    }

    /// The radius a draw stands for.
    fn radius(&self, v: f32) -> f32 {
        v.max(self.floor)
    }
}

/// Voronoi partition of 2–4 well-separated seeds, one radius per cell.
fn piecewise(size: usize, draw: &Draw, rng: &mut impl Rng) -> Plane {
    let regions = rng.random_range(2..=4usize);
    let s = size as f32;
    // Seeds at least size/4 apart, so no cell is a sliver (retry; fall back to fewer checks).
    let mut seeds: Vec<(f32, f32)> = Vec::with_capacity(regions);
    let mut tries = 0;
    while seeds.len() < regions {
        let p = (rng.random_range(0.0..s), rng.random_range(0.0..s));
        tries += 1;
        let far = seeds
            .iter()
            .all(|q| (p.0 - q.0).hypot(p.1 - q.1) >= s / 4.0 || tries > 1000);
        if far {
            seeds.push(p);
        }
    }
    let mut values: Vec<f32> = Vec::with_capacity(regions);
    while values.len() < regions {
        let v = draw.radius(draw.sample(rng));
        if values.iter().all(|&u| (u - v).abs() >= MIN_REGION_GAP) {
            values.push(v);
        }
    }
    Plane::from_fn(size, size, |x, y| {
        let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
        let nearest = seeds
            .iter()
            .enumerate()
            .min_by(|a, b| {
                let da = (a.1 .0 - px).powi(2) + (a.1 .1 - py).powi(2);
                let db = (b.1 .0 - px).powi(2) + (b.1 .1 - py).powi(2);
                da.total_cmp(&db)
            })
            .map(|(i, _)| i)
            .unwrap_or(0);
        values[nearest]
    })
}

/// Two draws `a`, `b` whose radii differ by at least MIN_GRADUAL_SPREAD (the map between them
/// is clamped afterwards, so a draw below the floor makes a flat in-focus part).
fn spread_pair(draw: &Draw, rng: &mut impl Rng) -> (f32, f32) {
    loop {
        let a = draw.sample(rng);
        let b = draw.sample(rng);
        if (draw.radius(a) - draw.radius(b)).abs() >= MIN_GRADUAL_SPREAD {
            return (a, b);
        }
    }
}

/// Linear ramp from `a` to `b` along a random direction, spanning the whole image.
fn ramp(size: usize, draw: &Draw, rng: &mut impl Rng) -> Plane {
    let (a, b) = spread_pair(draw, rng);
    let theta = rng.random_range(0.0..2.0 * PI);
    let (c, s) = (theta.cos(), theta.sin());
    let proj = |x: f32, y: f32| x * c + y * s;
    let m = (size - 1) as f32;
    let corners = [proj(0.0, 0.0), proj(m, 0.0), proj(0.0, m), proj(m, m)];
    let pmin = corners.iter().copied().fold(f32::INFINITY, f32::min);
    let pmax = corners.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    Plane::from_fn(size, size, |x, y| {
        let t = (proj(x as f32, y as f32) - pmin) / (pmax - pmin);
        a + (b - a) * t
    })
}

/// A sum of 3 low-frequency cosines (at most 1.25 cycles across the image), rescaled to [a, b].
fn smooth_field(size: usize, draw: &Draw, rng: &mut impl Rng) -> Plane {
    let (a, b) = spread_pair(draw, rng);
    let (a, b) = (a.min(b), a.max(b));
    let raw = cosine_field(size, 3, 0.25..1.25, rng);
    let (mn, mx) = raw.min_max();
    let span = (mx - mn).max(1e-6);
    raw.map(|v| a + (b - a) * (v - mn) / span)
}

/// A sum of `waves` plane cosines, each of random direction, phase and frequency (`cycles`
/// across the image): a smooth random field, for radius maps and for object outlines.
pub(super) fn cosine_field(
    size: usize,
    waves: usize,
    cycles: std::ops::Range<f32>,
    rng: &mut impl Rng,
) -> Plane {
    let waves: Vec<(f32, f32, f32)> = (0..waves)
        .map(|_| {
            let theta = rng.random_range(0.0..PI);
            let f = 2.0 * PI * rng.random_range(cycles.clone()) / size as f32;
            (
                f * theta.cos(),
                f * theta.sin(),
                rng.random_range(0.0..2.0 * PI),
            )
        })
        .collect();
    Plane::from_fn(size, size, |x, y| {
        waves
            .iter()
            .map(|&(fx, fy, ph)| (fx * x as f32 + fy * y as f32 + ph).cos())
            .sum()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn distinct(map: &Plane) -> Vec<f32> {
        let mut v = map.data.clone();
        v.sort_by(f32::total_cmp);
        v.dedup();
        v
    }

    /// Largest absolute difference between 4-neighbours.
    fn max_neighbour_step(map: &Plane) -> f32 {
        let mut m = 0f32;
        for y in 0..map.height {
            for x in 0..map.width {
                if x + 1 < map.width {
                    m = m.max((map.get(x + 1, y) - map.get(x, y)).abs());
                }
                if y + 1 < map.height {
                    m = m.max((map.get(x, y + 1) - map.get(x, y)).abs());
                }
            }
        }
        m
    }

    #[test]
    fn maps_have_the_promised_structure() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..12 {
            let u = random_map(MapKind::Uniform, 48, 0.0, &mut rng);
            assert_eq!(distinct(&u).len(), 1);

            let p = random_map(MapKind::Piecewise, 48, 0.0, &mut rng);
            let vals = distinct(&p);
            assert!((2..=4).contains(&vals.len()), "{vals:?}");
            // Sharp: neighbours are equal or jump by at least the region gap, nothing between.
            for y in 0..48 {
                for x in 1..48 {
                    let d = (p.get(x, y) - p.get(x - 1, y)).abs();
                    assert!(d == 0.0 || d >= MIN_REGION_GAP - 1e-4, "step {d}");
                }
            }

            let g = random_map(MapKind::Gradual, 48, 0.0, &mut rng);
            let (lo, hi) = g.min_max();
            assert!(hi - lo >= MIN_GRADUAL_SPREAD - 0.05, "spread {}", hi - lo);
            assert!(max_neighbour_step(&g) <= 0.4, "not gradual");
            assert!(distinct(&g).len() >= 10);

            for m in [&u, &p, &g] {
                let (lo, hi) = m.min_max();
                assert!(lo >= 0.5 && hi <= 6.0, "{lo}..{hi}");
                // On the 0.05 grid.
                assert!(m
                    .data
                    .iter()
                    .all(|&r| ((r - 0.5) / 0.05 - ((r - 0.5) / 0.05).round()).abs() < 1e-3));
            }
        }
    }

    #[test]
    fn an_in_focus_share_clamps_that_share_of_the_draws_to_half_a_pixel() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 400;
        let mut in_focus = |kind| {
            (0..n)
                .filter(|_| {
                    let m = random_map(kind, 32, 0.25, &mut rng);
                    m.data.contains(&0.5)
                })
                .count() as f64
                / n as f64
        };
        // A uniform map is one draw: in focus a quarter of the time.
        let u = in_focus(MapKind::Uniform);
        assert!((u - 0.25).abs() < 0.06, "uniform maps in focus: {u}");
        // Piecewise maps have 2–4 draws (at most one in focus, by the region gap): more often.
        let p = in_focus(MapKind::Piecewise);
        assert!(
            p > 0.3 && p < 0.75,
            "piecewise maps with an in-focus region: {p}"
        );
        // Without the option no map ever reaches the floor exactly in a uniform draw...
        let none = (0..n)
            .filter(|_| random_map(MapKind::Uniform, 8, 0.0, &mut rng).data[0] == 0.5)
            .count();
        assert!(
            none <= 2,
            "{none} of {n} uniform draws at 0.5 without the option"
        );
        // ...and with it the maps keep their promised structure.
        for _ in 0..40 {
            let g = random_map(MapKind::Gradual, 96, 0.25, &mut rng);
            let (lo, hi) = g.min_max();
            assert!(lo >= 0.5 && hi <= 6.0 && hi - lo >= MIN_GRADUAL_SPREAD - 0.05);
            assert!(max_neighbour_step(&g) <= 0.4, "not gradual");
        }
    }
}

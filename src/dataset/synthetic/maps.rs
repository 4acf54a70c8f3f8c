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
}

impl MapKind {
    pub const ALL: [MapKind; 3] = [MapKind::Uniform, MapKind::Piecewise, MapKind::Gradual];

    /// The manifest's `kind` string.
    pub fn name(self) -> &'static str {
        match self {
            MapKind::Uniform => "uniform",
            MapKind::Piecewise => "piecewise",
            MapKind::Gradual => "gradual",
        }
    }
}

/// Smallest radius difference between two regions of a piecewise map, so every boundary is a
/// real discontinuity rather than a step of one quantum.
pub const MIN_REGION_GAP: f32 = 0.5;
/// Smallest spread (max − min) of a gradual map, so it really varies.
pub const MIN_GRADUAL_SPREAD: f32 = 1.0;

/// A random map of `kind`, `size × size`, radii in [0.5, 6] on the blur's 0.05 grid.
pub fn random_map(kind: MapKind, size: usize, rng: &mut impl Rng) -> Plane {
    let (lo, hi) = (MIN_RADIUS as f32, MAX_RADIUS as f32);
    let map = match kind {
        MapKind::Uniform => Plane::filled(size, size, rng.random_range(lo..=hi)),
        MapKind::Piecewise => piecewise(size, lo, hi, rng),
        MapKind::Gradual => {
            if rng.random_bool(0.5) {
                ramp(size, lo, hi, rng)
            } else {
                smooth_field(size, lo, hi, rng)
            }
        }
    };
    map.map(|r| quantise_radius(r) as f32)
}

/// Voronoi partition of 2–4 well-separated seeds, one radius per cell.
fn piecewise(size: usize, lo: f32, hi: f32, rng: &mut impl Rng) -> Plane {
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
        let v = rng.random_range(lo..=hi);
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

/// Two distinct radii `a`, `b` in [lo, hi] with |a − b| ≥ MIN_GRADUAL_SPREAD.
fn spread_pair(lo: f32, hi: f32, rng: &mut impl Rng) -> (f32, f32) {
    loop {
        let a = rng.random_range(lo..=hi);
        let b = rng.random_range(lo..=hi);
        if (a - b).abs() >= MIN_GRADUAL_SPREAD {
            return (a, b);
        }
    }
}

/// Linear ramp from `a` to `b` along a random direction, spanning the whole image.
fn ramp(size: usize, lo: f32, hi: f32, rng: &mut impl Rng) -> Plane {
    let (a, b) = spread_pair(lo, hi, rng);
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
fn smooth_field(size: usize, lo: f32, hi: f32, rng: &mut impl Rng) -> Plane {
    let (a, b) = spread_pair(lo, hi, rng);
    let (a, b) = (a.min(b), a.max(b));
    let waves: Vec<(f32, f32, f32)> = (0..3)
        .map(|_| {
            let theta = rng.random_range(0.0..PI);
            let cycles = rng.random_range(0.25..1.25f32); // cycles across the image
            let f = 2.0 * PI * cycles / size as f32;
            (
                f * theta.cos(),
                f * theta.sin(),
                rng.random_range(0.0..2.0 * PI),
            )
        })
        .collect();
    let raw = Plane::from_fn(size, size, |x, y| {
        waves
            .iter()
            .map(|&(fx, fy, ph)| (fx * x as f32 + fy * y as f32 + ph).cos())
            .sum()
    });
    let (mn, mx) = raw.min_max();
    let span = (mx - mn).max(1e-6);
    raw.map(|v| a + (b - a) * (v - mn) / span)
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
            let u = random_map(MapKind::Uniform, 48, &mut rng);
            assert_eq!(distinct(&u).len(), 1);

            let p = random_map(MapKind::Piecewise, 48, &mut rng);
            let vals = distinct(&p);
            assert!((2..=4).contains(&vals.len()), "{vals:?}");
            // Sharp: neighbours are equal or jump by at least the region gap, nothing between.
            for y in 0..48 {
                for x in 1..48 {
                    let d = (p.get(x, y) - p.get(x - 1, y)).abs();
                    assert!(d == 0.0 || d >= MIN_REGION_GAP - 1e-4, "step {d}");
                }
            }

            let g = random_map(MapKind::Gradual, 48, &mut rng);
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
}

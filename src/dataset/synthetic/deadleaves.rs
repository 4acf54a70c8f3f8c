//! Procedural sharp source: the dead-leaves model (occluding discs with power-law radii), whose
//! images are scale-invariant with a 1/f² power spectrum and sharp occlusion edges, like natural
//! photographs. Lets `dme synth` run on a fresh clone without any image files.

use std::f32::consts::PI;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::plane::Plane;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct DeadLeavesConfig {
    /// Discs per 239×239 image (scaled with the area); painted back to front.
    pub discs_per_239: usize,
    /// Disc radius range (pixels) and the power-law exponent α of p(r) ∝ r^−α (3 = scale
    /// invariant).
    pub r_min: f32,
    pub r_max: f32,
    pub exponent: f32,
    /// Amplitude (at most) of the oriented sinusoidal texture inside each disc.
    pub texture: f32,
    /// Supersampling factor per axis, so disc edges are anti-aliased like a lens-free render.
    pub supersample: usize,
}

impl Default for DeadLeavesConfig {
    fn default() -> Self {
        DeadLeavesConfig {
            discs_per_239: 4000,
            r_min: 1.5,
            r_max: 80.0,
            exponent: 3.0,
            texture: 0.06,
            supersample: 2,
        }
    }
}

struct Disc {
    cx: f32,
    cy: f32,
    r: f32,
    grey: f32,
    amp: f32,
    fx: f32,
    fy: f32,
    phase: f32,
}

/// A `size × size` dead-leaves image with values in [0, 1].
pub fn dead_leaves(size: usize, cfg: &DeadLeavesConfig, rng: &mut impl Rng) -> Plane {
    dead_leaves_scaled(size, 1, cfg, rng)
}

/// The same scene as [`dead_leaves`] of `size` (the same draws), rendered `scale` times
/// larger: `size·scale` pixels a side, every disc and texture period `scale` times larger.
pub fn dead_leaves_scaled(
    size: usize,
    scale: usize,
    cfg: &DeadLeavesConfig,
    rng: &mut impl Rng,
) -> Plane {
    let ss = cfg.supersample.max(1) * scale.max(1);
    let out = size * scale.max(1);
    let big = size * ss;
    let s = size as f32;
    let count =
        ((cfg.discs_per_239 as f64) * (size * size) as f64 / (239.0 * 239.0)).ceil() as usize;
    let mut canvas = vec![rng.random_range(0.1..0.9f32); big * big];
    let (a, b) = (cfg.r_min.max(0.1), cfg.r_max.max(cfg.r_min.max(0.1) + 1e-3));
    for _ in 0..count {
        let r = power_law(a, b, cfg.exponent, rng);
        let theta = rng.random_range(0.0..PI);
        let period = rng.random_range(2.5..12.0f32);
        let d = Disc {
            // Centres beyond the border too, so the borders are as covered as the middle.
            cx: rng.random_range(-0.1 * s..1.1 * s),
            cy: rng.random_range(-0.1 * s..1.1 * s),
            r,
            grey: rng.random_range(0.05..0.95f32),
            amp: rng.random_range(0.0..=cfg.texture.max(0.0)),
            fx: 2.0 * PI * theta.cos() / period,
            fy: 2.0 * PI * theta.sin() / period,
            phase: rng.random_range(0.0..2.0 * PI),
        };
        paint(&mut canvas, big, ss, &d);
    }
    // Box-average the supersampled canvas down to the output grid.
    // The output grid is `scale` times finer than the scene's: each output pixel averages
    // ss/scale canvas samples per axis.
    let per = ss / scale.max(1);
    let norm = 1.0 / (per * per) as f32;
    Plane::from_fn(out, out, |x, y| {
        let mut acc = 0f32;
        for sy in 0..per {
            let row = &canvas[(y * per + sy) * big + x * per..][..per];
            acc += row.iter().sum::<f32>();
        }
        (acc * norm).clamp(0.0, 1.0)
    })
}

/// Sample r ∈ [a, b] with density ∝ r^−α (inverse CDF).
fn power_law(a: f32, b: f32, alpha: f32, rng: &mut impl Rng) -> f32 {
    let u: f32 = rng.random_range(0.0..1.0);
    if (alpha - 1.0).abs() < 1e-6 {
        return a * (b / a).powf(u);
    }
    let e = 1.0 - alpha;
    (a.powf(e) + u * (b.powf(e) - a.powf(e))).powf(1.0 / e)
}

fn paint(canvas: &mut [f32], big: usize, ss: usize, d: &Disc) {
    let k = ss as f32;
    // Disc in supersampled coordinates; sample centres at (i + 0.5) / ss output pixels.
    let (cx, cy, r) = (d.cx * k, d.cy * k, d.r * k);
    let y0 = ((cy - r).floor().max(0.0)) as usize;
    let y1 = ((cy + r).ceil().min(big as f32)) as usize;
    let x0 = ((cx - r).floor().max(0.0)) as usize;
    let x1 = ((cx + r).ceil().min(big as f32)) as usize;
    for y in y0..y1 {
        let py = y as f32 + 0.5;
        for x in x0..x1 {
            let px = x as f32 + 0.5;
            if (px - cx).powi(2) + (py - cy).powi(2) <= r * r {
                let (ox, oy) = (px / k, py / k);
                let tex = d.amp * (d.fx * ox + d.fy * oy + d.phase).sin();
                canvas[y * big + x] = (d.grey + tex).clamp(0.0, 1.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn dead_leaves_is_in_range_varied_and_deterministic() {
        let cfg = DeadLeavesConfig::default();
        let a = dead_leaves(64, &cfg, &mut ChaCha8Rng::seed_from_u64(3));
        let b = dead_leaves(64, &cfg, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        let (lo, hi) = a.min_max();
        assert!(lo >= 0.0 && hi <= 1.0);
        assert!(hi - lo > 0.3, "too little contrast: {lo}..{hi}");
        // Not a few flat patches: many distinct grey levels.
        let mut v: Vec<u32> = a.data.iter().map(|x| (x * 255.0) as u32).collect();
        v.sort();
        v.dedup();
        assert!(v.len() > 50);
    }

    #[test]
    fn power_law_stays_in_range_and_favours_small_discs() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let samples: Vec<f32> = (0..2000)
            .map(|_| power_law(1.5, 80.0, 3.0, &mut rng))
            .collect();
        assert!(samples.iter().all(|&r| (1.5..=80.0).contains(&r)));
        let small = samples.iter().filter(|&&r| r < 3.0).count();
        assert!(small > 1000, "{small}");
    }
}

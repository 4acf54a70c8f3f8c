//! How far to trust each pixel of a defocus map (docs/DESIGN.md §14): a confidence in [0, 1]
//! from what the estimator knows at that pixel, and the measure of how well a confidence
//! predicts the error, the sparsification curve.
//!
//! Cues, each turned into [0, 1] by a fixed monotone map (higher = more trusted):
//! * `likelihood` — the span of radii the likelihood curve cannot tell from its best one
//!   ([`crate::likelihood::Feature::spread`]): wide in flat regions, at large blur and where two
//!   explanations compete;
//! * `texture` — the local gradient energy;
//! * `precision` — the Gaussian CRF's precision at the pixel, the diagonal of A (RTF methods);
//! * `edges` — the agreement of the three edge-based maps (full method);
//! * `radius` — the estimate itself (errors grow with the radius);
//! * `agreement` — how close the map is to the likelihood's own reading;
//! * `smoothness-W` — how little the map varies over a W×W window;
//! * `flat`, `textureless` — gates that fall only where the likelihood cannot place the
//!   radius or the image has no gradient;
//! * `combined` — the default, [`COMBINED`], chosen by measurement (docs/RESULTS.md §1.6).

use std::fmt;
use std::str::FromStr;

use crate::plane::Plane;

/// Which cue the confidence reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Cue {
    /// The measured best combination (docs/DESIGN.md §14).
    #[default]
    Combined,
    /// Likelihood spread at the `i`-th threshold of [`crate::likelihood::SPREAD_NATS`].
    Likelihood(usize),
    /// The mean squared gradient over 15×15 pixels.
    Texture,
    /// The diagonal of the last RTF stage's precision: how strongly the factors pin the
    /// pixel's label (RTF methods).
    Precision,
    /// How little the three edge-based maps disagree (full method).
    Edges,
    /// The estimate itself: errors grow with the radius.
    Radius,
    /// How little the map varies around the pixel, over the `i`-th window of
    /// [`SMOOTHNESS_WINDOWS`].
    Smoothness(usize),
    /// How close the map is to the likelihood's own reading (its highest maximum).
    Agreement,
    /// 1 unless the likelihood cannot place the radius within [`FLAT_SPREAD`] px (a flat
    /// region), then falling: a gate, not a ranking.
    Flat,
    /// 1 unless the gradient energy is below [`FLAT_TEXTURE`], then falling.
    Textureless,
    /// The geometric mean of several cues (a bit set over [`Cue::simple`]'s order).
    Product(u32),
}

impl serde::Serialize for Cue {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

/// What the combined cue multiplies, chosen by measurement (docs/DESIGN.md §14): the map's
/// smoothness at two scales, gated where the image has no texture at all.
pub const COMBINED: [Cue; 3] = [Cue::Textureless, Cue::Smoothness(1), Cue::Smoothness(3)];

/// The likelihood threshold the cues fall back to (an index into `SPREAD_NATS`).
pub const FALLBACK_SPREAD: usize = 1;

impl Cue {
    /// The single cues, in the order of [`Cue::Product`]'s bits.
    pub fn simple() -> Vec<Cue> {
        let mut v: Vec<Cue> = (0..crate::likelihood::SPREAD_NATS.len())
            .map(Cue::Likelihood)
            .collect();
        v.extend([
            Cue::Texture,
            Cue::Precision,
            Cue::Edges,
            Cue::Radius,
            Cue::Agreement,
            Cue::Flat,
            Cue::Textureless,
        ]);
        v.extend((0..SMOOTHNESS_WINDOWS.len()).map(Cue::Smoothness));
        v
    }

    /// The product of `cues` (single cues).
    pub fn product(cues: &[Cue]) -> Cue {
        let simple = Cue::simple();
        Cue::Product(
            cues.iter()
                .filter_map(|c| simple.iter().position(|s| s == c))
                .fold(0, |bits, i| bits | (1 << i)),
        )
    }

    /// Whether the cue reads the likelihood (its spread or its reading), directly or as the
    /// fallback of a single cue an estimate may lack.
    pub fn needs_likelihood(self) -> bool {
        let own = |c: Cue| {
            !matches!(
                c,
                Cue::Texture | Cue::Radius | Cue::Smoothness(_) | Cue::Textureless
            )
        };
        match self {
            Cue::Combined => Cue::product(&COMBINED).needs_likelihood(),
            Cue::Product(bits) => Cue::simple().into_iter().enumerate().any(|(i, c)| {
                bits & (1 << i) != 0 && matches!(c, Cue::Likelihood(_) | Cue::Agreement | Cue::Flat)
            }),
            c => own(c),
        }
    }

    /// Every named cue, for `--help` and comparisons.
    pub fn all() -> Vec<Cue> {
        std::iter::once(Cue::Combined)
            .chain(Cue::simple())
            .collect()
    }
}

impl fmt::Display for Cue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Cue::Combined => f.write_str("combined"),
            Cue::Likelihood(i) => write!(f, "likelihood-{}", crate::likelihood::SPREAD_NATS[*i]),
            Cue::Texture => f.write_str("texture"),
            Cue::Precision => f.write_str("precision"),
            Cue::Edges => f.write_str("edges"),
            Cue::Radius => f.write_str("radius"),
            Cue::Smoothness(i) => write!(f, "smoothness-{}", SMOOTHNESS_WINDOWS[*i]),
            Cue::Agreement => f.write_str("agreement"),
            Cue::Flat => f.write_str("flat"),
            Cue::Textureless => f.write_str("textureless"),
            Cue::Product(bits) => {
                let names: Vec<String> = Cue::simple()
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| bits & (1 << i) != 0)
                    .map(|(_, c)| c.to_string())
                    .collect();
                f.write_str(&names.join("*"))
            }
        }
    }
}

impl FromStr for Cue {
    type Err = String;
    fn from_str(s: &str) -> Result<Cue, String> {
        let s = s.trim().to_ascii_lowercase();
        let one = |s: &str| {
            Cue::all()
                .into_iter()
                .find(|c| c.to_string() == s.trim())
                .ok_or_else(|| {
                    let names: Vec<String> = Cue::all().iter().map(|c| c.to_string()).collect();
                    format!(
                        "unknown confidence cue '{s}' (one of: {}, or a product like \
                         precision*texture)",
                        names.join(", ")
                    )
                })
        };
        if !s.contains('*') {
            return one(&s);
        }
        let simple = Cue::simple();
        let mut bits = 0u32;
        for part in s.split('*') {
            let c = one(part)?;
            let i = simple
                .iter()
                .position(|&x| x == c)
                .ok_or_else(|| format!("'{part}' cannot be part of a product"))?;
            bits |= 1 << i;
        }
        Ok(Cue::Product(bits))
    }
}

/// What one estimate (one level of the pyramid, one tile) knows about its pixels.
#[derive(Clone, Debug)]
pub struct Cues {
    /// Likelihood spreads, px, one plane per threshold (empty when no likelihood was run).
    pub spread: Vec<Plane>,
    /// log10 of the mean squared gradient over a 15×15 window.
    pub texture: Plane,
    /// Diagonal of the CRF's precision matrix (RTF methods).
    pub precision: Option<Plane>,
    /// Standard deviation of the three edge-based maps, px (full method).
    pub edges: Option<Plane>,
    /// The likelihood's own reading, its highest maximum (methods other than ML).
    pub ml: Option<Plane>,
}

/// Window of the texture cue.
const TEXTURE_WINDOW: usize = 15;
/// Spread (px) at which the likelihood cue reads 1/2.
const SPREAD_HALF: f32 = 0.5;
/// Mean squared gradient at which the texture cue reads 1/2 (about one 8-bit level per pixel,
/// squared, times 6).
const TEXTURE_HALF: f32 = 1e-4;
/// CRF precision at which the precision cue reads 1/2.
const PRECISION_HALF: f32 = 1.0;
/// Disagreement of the edge maps (px) at which the edges cue reads 1/2.
const EDGES_HALF: f32 = 0.5;
/// Radius (px) at which the radius cue reads 1/2.
const RADIUS_HALF: f32 = 2.0;
/// Windows (px, odd) of the smoothness cue.
pub const SMOOTHNESS_WINDOWS: [usize; 4] = [5, 9, 17, 33];
/// Local standard deviation of the map (px) at which the smoothness cue reads 1/2.
const SMOOTHNESS_HALF: f32 = 0.25;
/// Distance (px) between the map and the likelihood's reading at which agreement reads 1/2.
const AGREEMENT_HALF: f32 = 0.5;
/// Likelihood spread (px, at the fallback threshold) beyond which the flat gate falls.
pub const FLAT_SPREAD: f32 = 2.0;
/// Mean squared gradient below which the textureless gate falls.
pub const FLAT_TEXTURE: f32 = 1e-7;

impl Cues {
    /// The cues of `image` that do not come from an estimator: the texture.
    pub fn of_image(image: &Plane) -> Cues {
        Cues {
            spread: Vec::new(),
            texture: crate::rtf::data::local_stats(image, TEXTURE_WINDOW)
                .into_iter()
                .next()
                .expect("local statistics hold the gradient energy"),
            precision: None,
            edges: None,
            ml: None,
        }
    }

    /// The standard deviation of the edge-based maps, per pixel.
    pub fn edge_disagreement(maps: &[Plane]) -> Option<Plane> {
        let first = maps.first()?;
        let n = maps.len() as f32;
        Some(Plane::from_fn(first.width, first.height, |x, y| {
            let mean = maps.iter().map(|m| m.get(x, y)).sum::<f32>() / n;
            let var = maps
                .iter()
                .map(|m| (m.get(x, y) - mean).powi(2))
                .sum::<f32>()
                / n;
            var.sqrt()
        }))
    }

    /// The confidence `cue` reads for the estimate `map`, in [0, 1]. A single cue this
    /// estimate does not have falls back to the likelihood's (and without a likelihood to the
    /// texture); in a product it is left out.
    pub fn confidence(&self, cue: Cue, map: &Plane) -> Plane {
        let out = match cue {
            Cue::Combined => self.confidence(Cue::product(&COMBINED), map),
            Cue::Product(0) => self.confidence(Cue::Likelihood(FALLBACK_SPREAD), map),
            Cue::Product(bits) => {
                let parts: Vec<Plane> = Cue::simple()
                    .into_iter()
                    .enumerate()
                    .filter(|(i, _)| bits & (1 << i) != 0)
                    .filter_map(|(_, c)| self.single(c, map))
                    .collect();
                if parts.is_empty() {
                    return self.confidence(Cue::Likelihood(FALLBACK_SPREAD), map);
                }
                let n = parts.len() as f32;
                Plane::from_fn(map.width, map.height, |x, y| {
                    let log_sum: f32 = parts.iter().map(|p| p.get(x, y).max(1e-6).ln()).sum();
                    (log_sum / n).exp()
                })
            }
            single => self
                .single(single, map)
                .or_else(|| self.single(Cue::Likelihood(FALLBACK_SPREAD), map))
                .unwrap_or_else(|| self.single(Cue::Texture, map).expect("texture is known")),
        };
        out.map(|c| {
            if c.is_finite() {
                c.clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
    }

    /// One cue, if this estimate has it.
    fn single(&self, cue: Cue, map: &Plane) -> Option<Plane> {
        let falling = |v: f32, half: f32| half / (half + v.max(0.0));
        let rising = |v: f32, half: f32| {
            let v = v.max(0.0);
            v / (half + v)
        };
        match cue {
            Cue::Likelihood(i) => self
                .spread
                .get(i)
                .map(|s| s.map(|u| falling(u, SPREAD_HALF))),
            Cue::Texture => Some(self.texture.map(|t| rising(10f32.powf(t), TEXTURE_HALF))),
            Cue::Precision => self
                .precision
                .as_ref()
                .map(|p| p.map(|d| rising(d, PRECISION_HALF))),
            Cue::Edges => self
                .edges
                .as_ref()
                .map(|e| e.map(|s| falling(s, EDGES_HALF))),
            Cue::Radius => Some(map.map(|r| falling(r, RADIUS_HALF))),
            Cue::Smoothness(i) => {
                let sd = crate::rtf::data::local_stats(map, SMOOTHNESS_WINDOWS[i])
                    .pop()
                    .expect("local statistics hold the standard deviation");
                Some(sd.map(|s| falling(s, SMOOTHNESS_HALF)))
            }
            Cue::Agreement => self.ml.as_ref().map(|ml| {
                Plane::from_vec(
                    map.width,
                    map.height,
                    map.data
                        .iter()
                        .zip(&ml.data)
                        .map(|(a, b)| falling((a - b).abs(), AGREEMENT_HALF))
                        .collect(),
                )
            }),
            Cue::Flat => self
                .spread
                .get(FALLBACK_SPREAD)
                .map(|s| s.map(|u| (FLAT_SPREAD / u.max(1e-6)).min(1.0))),
            // The texture's floor taken off, so a constant region (a clipped highlight, a
            // plain card) falls to 0, not to the floor's tenth of the gate.
            Cue::Textureless => Some(self.texture.map(|t| {
                ((10f32.powf(t) - crate::rtf::data::ENERGY_FLOOR).max(0.0) / FLAT_TEXTURE).min(1.0)
            })),
            Cue::Combined | Cue::Product(_) => None,
        }
    }
}

/// Shares of the pixels, most confident first, at which the sparsification curve is read.
pub const SPARSIFICATION_FRACTIONS: [f64; 10] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0];

/// The mean absolute error of the most confident share x of the pixels, for every x of
/// [`SPARSIFICATION_FRACTIONS`]: a confidence that predicts the error gives a curve that
/// rises with x. Ties in confidence are taken in pixel order.
pub fn sparsification(errors: &[f32], confidence: &[f32]) -> Vec<f64> {
    assert_eq!(errors.len(), confidence.len());
    let mut order: Vec<usize> = (0..errors.len()).collect();
    order.sort_by(|&a, &b| confidence[b].total_cmp(&confidence[a]).then(a.cmp(&b)));
    curve_in_order(errors, &order)
}

/// The sparsification curve of the confidence that knows the errors: pixels by error,
/// smallest first. No confidence does better at any share.
pub fn oracle_curve(errors: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..errors.len()).collect();
    order.sort_by(|&a, &b| errors[a].total_cmp(&errors[b]).then(a.cmp(&b)));
    curve_in_order(errors, &order)
}

fn curve_in_order(errors: &[f32], order: &[usize]) -> Vec<f64> {
    let n = errors.len();
    if n == 0 {
        return vec![f64::NAN; SPARSIFICATION_FRACTIONS.len()];
    }
    let mut prefix = Vec::with_capacity(n + 1);
    let mut sum = 0f64;
    prefix.push(0.0);
    for &i in order {
        sum += errors[i].abs() as f64;
        prefix.push(sum);
    }
    SPARSIFICATION_FRACTIONS
        .iter()
        .map(|&x| {
            let k = ((x * n as f64).round() as usize).clamp(1, n);
            prefix[k] / k as f64
        })
        .collect()
}

/// Area between a sparsification curve and its oracle over the shares of
/// [`SPARSIFICATION_FRACTIONS`] (trapezoids, px × share): 0 for a confidence that orders the
/// pixels as their errors do.
pub fn ause(curve: &[f64], oracle: &[f64]) -> f64 {
    let gap: Vec<f64> = curve.iter().zip(oracle).map(|(c, o)| c - o).collect();
    SPARSIFICATION_FRACTIONS
        .windows(2)
        .zip(gap.windows(2))
        .map(|(x, g)| (x[1] - x[0]) * 0.5 * (g[0] + g[1]))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors() -> Vec<f32> {
        (0..1000)
            .map(|i| ((i * 7919) % 1000) as f32 / 250.0)
            .collect()
    }

    #[test]
    fn the_oracle_rises_and_no_confidence_beats_it() {
        let e = errors();
        let oracle = oracle_curve(&e);
        assert!(oracle.windows(2).all(|w| w[0] <= w[1] + 1e-12));
        let mean = e.iter().map(|&v| v as f64).sum::<f64>() / e.len() as f64;
        assert!((oracle[9] - mean).abs() < 1e-9);
        for seed in 0..5u32 {
            let conf: Vec<f32> = (0..e.len())
                .map(|i| ((i as u32).wrapping_mul(2654435761).wrapping_add(seed) % 997) as f32)
                .collect();
            let curve = sparsification(&e, &conf);
            for (c, o) in curve.iter().zip(&oracle) {
                assert!(*c >= o - 1e-9, "{c} < oracle {o}");
            }
            assert!((curve[9] - mean).abs() < 1e-9);
            assert!(ause(&curve, &oracle) >= 0.0);
        }
    }

    #[test]
    fn a_confidence_that_knows_the_error_has_no_area() {
        let e = errors();
        let conf: Vec<f32> = e.iter().map(|v| 1.0 / (1.0 + v)).collect();
        let curve = sparsification(&e, &conf);
        assert!(ause(&curve, &oracle_curve(&e)).abs() < 1e-12);
        // The reversed confidence is the worst there is.
        let worst: Vec<f32> = e.to_vec();
        assert!(ause(&sparsification(&e, &worst), &oracle_curve(&e)) > 0.5);
    }

    #[test]
    fn every_cue_reads_in_the_unit_interval_and_flat_is_less_trusted() {
        let image = Plane::from_fn(64, 32, |x, y| {
            if x < 32 {
                0.5
            } else {
                ((x * 37 + y * 91) % 17) as f32 / 17.0
            }
        });
        let mut cues = Cues::of_image(&image);
        cues.spread = vec![Plane::from_fn(
            64,
            32,
            |x, _| if x < 32 { 5.0 } else { 0.1 },
        )];
        let map = Plane::filled(64, 32, 2.0);
        for cue in Cue::all() {
            let c = cues.confidence(cue, &map);
            assert!(c.data.iter().all(|v| (0.0..=1.0).contains(v)), "{cue}");
        }
        let c = cues.confidence(Cue::Combined, &map);
        assert!(c.get(10, 10) < c.get(50, 10));
        let t = cues.confidence(Cue::Texture, &map);
        assert!(t.get(10, 10) < 0.01 && t.get(50, 10) > 0.9);
        for cue in Cue::all() {
            assert_eq!(cue.to_string().parse::<Cue>(), Ok(cue));
        }
        assert!(!Cue::Combined.needs_likelihood() && !Cue::Texture.needs_likelihood());
        assert!(Cue::Precision.needs_likelihood() && Cue::Likelihood(0).needs_likelihood());
        let product: Cue = "texture*radius".parse().unwrap();
        assert_eq!(product.to_string(), "texture*radius");
        let p = cues.confidence(product, &map);
        assert!(p.get(10, 10) < p.get(50, 10));
    }
}

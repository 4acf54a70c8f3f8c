//! Defocus blur detection by thresholding the map (paper eq. 8, DESIGN.md §7):
//! L[n] = 1 if d[n] > τ, τ = (1 − β)·d_min + β·d_max.

use std::path::Path;

use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// β of the paper's Table 11 for the proposed method.
pub const DEFAULT_BETA: f32 = 0.2;

/// Radius threshold of [`Rule::Radius`], in pixels.
pub const DEFAULT_RADIUS: f32 = 1.5;

/// How the threshold τ of a map is chosen (`dme detect --rule`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "kebab-case", tag = "rule", content = "value")]
pub enum Rule {
    /// The paper's τ = (1 − β)·d_min + β·d_max: relative to the map's extremes, so an image
    /// that is all in focus (or all blurred) is still split in two.
    Beta(f32),
    /// A fixed radius τ in pixels: a pixel is blurred when its disk is wider than that.
    Radius(f32),
    /// Otsu's threshold of the map's histogram (the split with the largest between-class
    /// variance), clamped to at least [`MIN_OTSU_RADIUS`].
    Otsu,
}

/// Otsu never calls blurred a pixel whose disk is a single pixel wide.
pub const MIN_OTSU_RADIUS: f32 = 1.0;

impl Rule {
    /// τ of `map` under this rule.
    pub fn threshold(&self, map: &Plane) -> f32 {
        match *self {
            Rule::Beta(beta) => threshold(map, beta),
            Rule::Radius(r) => r,
            Rule::Otsu => otsu(map).max(MIN_OTSU_RADIUS),
        }
    }

    pub fn name(&self) -> String {
        match self {
            Rule::Beta(b) => format!("beta {b}"),
            Rule::Radius(r) => format!("radius {r} px"),
            Rule::Otsu => "otsu".into(),
        }
    }
}

impl std::str::FromStr for Rule {
    type Err = String;

    /// `beta`, `beta:B`, `radius`, `radius:PX` or `otsu` (the defaults of `dme detect`).
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (name, value) = match s.trim().split_once(':') {
            Some((n, v)) => (n.trim(), Some(v.trim())),
            None => (s.trim(), None),
        };
        let number = |default: f32| -> std::result::Result<f32, String> {
            match value {
                None => Ok(default),
                Some(v) => v
                    .parse::<f32>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("'{v}' in rule '{s}' is not a number")),
            }
        };
        match name {
            "beta" => {
                let b = number(DEFAULT_BETA)?;
                if !(0.0..=1.0).contains(&b) {
                    return Err(format!("β {b} in rule '{s}' is outside [0, 1]"));
                }
                Ok(Rule::Beta(b))
            }
            "radius" => {
                let r = number(DEFAULT_RADIUS)?;
                if r <= 0.0 {
                    return Err(format!("radius {r} in rule '{s}' is not positive"));
                }
                Ok(Rule::Radius(r))
            }
            "otsu" if value.is_none() => Ok(Rule::Otsu),
            "otsu" => Err(format!("rule '{s}': otsu takes no value")),
            _ => Err(format!(
                "unknown rule '{s}' (beta[:B], radius[:PX] or otsu)"
            )),
        }
    }
}

/// The mask of `map` under `rule`: 1 = blurred (d > τ), 0 = in focus.
pub fn mask_by_rule(map: &Plane, rule: &Rule) -> Plane {
    let tau = rule.threshold(map);
    map.map(|d| if d > tau { 1.0 } else { 0.0 })
}

/// Otsu's threshold of the finite values of `map` (256 bins over their range).
pub fn otsu(map: &Plane) -> f32 {
    let vals: Vec<f32> = map.data.iter().copied().filter(|v| v.is_finite()).collect();
    let (lo, hi) = vals
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if vals.is_empty() || hi <= lo {
        return f32::INFINITY;
    }
    const BINS: usize = 256;
    let width = (hi - lo) / BINS as f32;
    let mut hist = [0usize; BINS];
    for &v in &vals {
        hist[(((v - lo) / width) as usize).min(BINS - 1)] += 1;
    }
    let total = vals.len() as f64;
    let centre = |k: usize| lo as f64 + (k as f64 + 0.5) * width as f64;
    let sum_all: f64 = (0..BINS).map(|k| hist[k] as f64 * centre(k)).sum();
    let (mut w0, mut sum0, mut best, mut best_k) = (0.0f64, 0.0f64, -1.0f64, 0usize);
    for k in 0..BINS - 1 {
        w0 += hist[k] as f64;
        sum0 += hist[k] as f64 * centre(k);
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_k = k;
        }
    }
    lo + (best_k + 1) as f32 * width
}

/// Ground truth from a defocus map: a pixel is "defocused" when its true radius exceeds this
/// (a disk of radius ≤ 1.5 px spans at most 3×3 pixels and reads as in focus).
pub const BLURRED_ABOVE_RADIUS: f32 = 1.5;

/// τ = (1 − β)·d_min + β·d_max of `map` (non-finite values are ignored).
pub fn threshold(map: &Plane, beta: f32) -> f32 {
    let (lo, hi) = map
        .data
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return f32::INFINITY;
    }
    (1.0 - beta) * lo + beta * hi
}

/// The detection mask of `map` at `beta`: 1 = blurred (d > τ), 0 = in focus.
pub fn detection_mask(map: &Plane, beta: f32) -> Plane {
    let tau = threshold(map, beta);
    map.map(|d| if d > tau { 1.0 } else { 0.0 })
}

/// Ground-truth mask of a true defocus map: 1 where r > `blurred_above`.
pub fn truth_mask_from_map(map: &Plane, blurred_above: f32) -> Plane {
    map.map(|r| if r > blurred_above { 1.0 } else { 0.0 })
}

/// Read a binary mask image (CUHK convention: 255 = blurred, 0 = sharp; any grey > half is
/// blurred). Colour masks are reduced to their luminance.
pub fn read_mask(path: &Path) -> Result<Plane> {
    let img = crate::imageio::load_image(path)?;
    Ok(img
        .encoded_luminance()
        .map(|v| if v > 0.5 { 1.0 } else { 0.0 }))
}

/// Write a mask as an 8-bit grey PNG, 255 = blurred.
pub fn write_mask(path: &Path, mask: &Plane) -> Result<()> {
    let is_png = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(DmeError::output(
            path,
            "the mask is written as PNG: use a .png name",
        ));
    }
    crate::imageio::write_grey_png(path, mask, 8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_splits_two_populations_and_radius_is_fixed() {
        let map = Plane::from_fn(40, 10, |x, _| if x < 25 { 0.6 } else { 4.0 });
        let t = otsu(&map);
        assert!(t > 0.6 && t <= 4.0, "{t}");
        let mask = mask_by_rule(&map, &Rule::Otsu);
        assert_eq!(mask.data.iter().filter(|&&m| m > 0.5).count(), 150);
        // An all-sharp image: β still splits it, a radius rule does not.
        let sharp = Plane::from_fn(40, 10, |x, _| 0.5 + 0.01 * x as f32);
        let beta = mask_by_rule(&sharp, &Rule::Beta(0.2));
        assert!(beta.data.iter().any(|&m| m > 0.5));
        let radius = mask_by_rule(&sharp, &Rule::Radius(1.5));
        assert!(radius.data.iter().all(|&m| m == 0.0));
        assert!(mask_by_rule(&sharp, &Rule::Otsu)
            .data
            .iter()
            .all(|&m| m == 0.0));
    }

    #[test]
    fn rules_parse_with_and_without_values() {
        assert_eq!("beta".parse::<Rule>(), Ok(Rule::Beta(DEFAULT_BETA)));
        assert_eq!("beta:0.3".parse::<Rule>(), Ok(Rule::Beta(0.3)));
        assert_eq!("radius".parse::<Rule>(), Ok(Rule::Radius(DEFAULT_RADIUS)));
        assert_eq!(" radius:1.25 ".parse::<Rule>(), Ok(Rule::Radius(1.25)));
        assert_eq!("otsu".parse::<Rule>(), Ok(Rule::Otsu));
        for bad in [
            "beta:2",
            "radius:-1",
            "radius:x",
            "radius:nan",
            "otsu:1",
            "gauss",
        ] {
            assert!(bad.parse::<Rule>().is_err(), "{bad}");
        }
    }

    #[test]
    fn threshold_and_mask_on_a_hand_made_map() {
        let map = Plane::from_vec(5, 1, vec![1.0, 2.0, 3.0, 4.0, 5.0]);
        // τ = 0.8·1 + 0.2·5 = 1.8
        assert!((threshold(&map, 0.2) - 1.8).abs() < 1e-6);
        assert_eq!(detection_mask(&map, 0.2).data, vec![0., 1., 1., 1., 1.]);
        // β = 0.5: τ = 3, strictly greater.
        assert_eq!(detection_mask(&map, 0.5).data, vec![0., 0., 0., 1., 1.]);
        // β = 1: nothing exceeds the maximum; β = 0: all but the minimum.
        assert_eq!(detection_mask(&map, 1.0).data, vec![0.; 5]);
        assert_eq!(detection_mask(&map, 0.0).data, vec![0., 1., 1., 1., 1.]);
    }

    #[test]
    fn truth_mask_uses_the_documented_radius() {
        let map = Plane::from_vec(3, 1, vec![0.5, 1.5, 1.6]);
        assert_eq!(
            truth_mask_from_map(&map, BLURRED_ABOVE_RADIUS).data,
            vec![0., 0., 1.]
        );
    }

    #[test]
    fn mask_round_trips_through_png() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.png");
        let mask = Plane::from_fn(6, 4, |x, y| ((x + y) % 2) as f32);
        write_mask(&p, &mask).unwrap();
        assert_eq!(read_mask(&p).unwrap(), mask);
        assert!(write_mask(&dir.path().join("m.jpg"), &mask).is_err());
    }
}

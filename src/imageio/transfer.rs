//! Input transfer: how a file's stored values relate to light (docs/DESIGN.md §9). A lens
//! blurs linear light; a camera then encodes it with a tone curve, so every photograph is
//! decoded to linear light before estimation. The curve comes from the file (a PNG's cICP,
//! iCCP, sRGB or gAMA chunk, an ICC profile in a JPEG or TIFF; float TIFF and EXR are linear)
//! and defaults to sRGB; `--input-transfer` overrides it.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

/// Entries of a tabulated tone curve on [0, 1].
const TABLE: usize = 4096;

/// A tone curve: encoded value in [0, 1] → linear light in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub enum Transfer {
    /// IEC 61966-2-1 (sRGB): what 8- and 16-bit files are unless they say otherwise.
    Srgb,
    /// The stored values are linear light.
    Linear,
    /// A pure power, linear = value^γ.
    Gamma(f32),
    /// A curve given by the file (ICC tone curve, cICP transfer), tabulated.
    Curve {
        /// Where it came from, for the map's metadata ("icc", "cicp 1", …).
        source: String,
        /// Linear light at evenly spaced encoded values over [0, 1].
        table: Arc<Vec<f32>>,
    },
}

impl Transfer {
    /// Linear light of the encoded value `v` (values outside [0, 1] are clamped, but for
    /// [`Transfer::Linear`], which keeps values above 1).
    pub fn to_linear(&self, v: f32) -> f32 {
        match self {
            Transfer::Linear => v.max(0.0),
            Transfer::Srgb => srgb_to_linear(v.clamp(0.0, 1.0)),
            Transfer::Gamma(g) => v.clamp(0.0, 1.0).powf(*g),
            Transfer::Curve { table, .. } => interpolate(table, v.clamp(0.0, 1.0)),
        }
    }

    /// The encoded value of linear light `l` (the inverse of [`Transfer::to_linear`]).
    pub fn to_encoded(&self, l: f32) -> f32 {
        match self {
            Transfer::Linear => l.max(0.0),
            Transfer::Srgb => linear_to_srgb(l.clamp(0.0, 1.0)),
            Transfer::Gamma(g) => l.clamp(0.0, 1.0).powf(1.0 / g),
            Transfer::Curve { table, .. } => invert(table, l.clamp(0.0, 1.0)),
        }
    }

    /// d(linear)/d(encoded) at encoded value `v`: how much one code step is worth in light.
    pub fn slope(&self, v: f32) -> f32 {
        let h = 1.0 / 1024.0;
        let (a, b) = ((v - h).max(0.0), (v + h).min(1.0));
        (self.to_linear(b) - self.to_linear(a)) / (b - a)
    }

    /// A tone curve sampled on [0, 1] (monotone, from 0 to 1), e.g. from an ICC profile.
    pub fn from_samples(source: &str, f: impl Fn(f32) -> f32) -> Transfer {
        let table: Vec<f32> = (0..TABLE)
            .map(|i| f(i as f32 / (TABLE - 1) as f32).clamp(0.0, 1.0))
            .collect();
        let linear = table
            .iter()
            .enumerate()
            .all(|(i, &v)| (v - i as f32 / (TABLE - 1) as f32).abs() < 2e-3);
        if linear {
            return Transfer::Linear;
        }
        let srgb = table
            .iter()
            .enumerate()
            .all(|(i, &v)| (v - srgb_to_linear(i as f32 / (TABLE - 1) as f32)).abs() < 2e-3);
        if srgb {
            return Transfer::Srgb;
        }
        Transfer::Curve {
            source: source.to_string(),
            table: Arc::new(table),
        }
    }
}

impl fmt::Display for Transfer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Transfer::Srgb => f.write_str("srgb"),
            Transfer::Linear => f.write_str("linear"),
            Transfer::Gamma(g) => write!(f, "gamma={g}"),
            Transfer::Curve { source, .. } => write!(f, "curve ({source})"),
        }
    }
}

impl FromStr for Transfer {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim().to_ascii_lowercase();
        match s.as_str() {
            "srgb" => Ok(Transfer::Srgb),
            "linear" => Ok(Transfer::Linear),
            _ => {
                let g = s
                    .strip_prefix("gamma=")
                    .ok_or_else(|| format!("'{s}': use srgb, linear or gamma=G"))?;
                let g: f32 = g.parse().map_err(|_| format!("'{g}' is not a number"))?;
                if !(0.2..=5.0).contains(&g) {
                    return Err(format!("gamma {g} is outside 0.2-5"));
                }
                Ok(Transfer::Gamma(g))
            }
        }
    }
}

impl Serialize for Transfer {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for Transfer {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// How an integer file's code values round the light: the tone curve they were encoded with,
/// the step between codes (1/255 for 8 bits), Σ w² of the luminance weights (1 for grey;
/// the channels round independently), and whether JPEG quantised them in DCT blocks.
#[derive(Clone, Debug, PartialEq)]
pub struct Quantisation {
    /// The tone curve the codes were encoded with.
    pub transfer: Transfer,
    /// The step between codes, on [0, 1] (1/255 for 8 bits).
    pub step: f32,
    /// Σ w² of the luminance weights (1 for grey).
    pub weight: f32,
    /// The values were JPEG-coded: its quantisation removes most of the noise at the highest
    /// frequencies and keeps it in the likelihood's band (docs/DESIGN.md §9).
    pub jpeg: bool,
}

impl Quantisation {
    /// Variance of the rounding at linear light `l`: a uniform error of one code step,
    /// scaled by the tone curve's slope there.
    pub fn variance(&self, l: f32) -> f32 {
        let v = self.transfer.to_encoded(l);
        let s = self.transfer.slope(v) * self.step;
        self.weight * s * s / 12.0
    }
}

/// How the estimator reads a photograph's values (`--input-transfer`).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum InputTransfer {
    /// The file's own tone curve, sRGB when it names none (the default).
    #[default]
    Auto,
    /// This curve, whatever the file says.
    Given(Transfer),
    /// The stored values as they are, luminance by Rec.601 weights: the protocol of the
    /// paper's benchmark, which blurs encoded values (its Tables 5–7).
    Encoded,
}

impl FromStr for InputTransfer {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(InputTransfer::Auto),
            "encoded" => Ok(InputTransfer::Encoded),
            other => other
                .parse()
                .map(InputTransfer::Given)
                .map_err(|e| format!("{e}, auto or encoded")),
        }
    }
}

impl fmt::Display for InputTransfer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InputTransfer::Auto => f.write_str("auto"),
            InputTransfer::Given(t) => t.fmt(f),
            InputTransfer::Encoded => f.write_str("encoded"),
        }
    }
}

/// Linear light of an sRGB-encoded value in [0, 1].
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// The sRGB encoding of linear light in [0, 1].
pub fn linear_to_srgb(l: f32) -> f32 {
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

fn interpolate(table: &[f32], v: f32) -> f32 {
    let x = v * (table.len() - 1) as f32;
    let i = (x.floor() as usize).min(table.len() - 2);
    let f = x - i as f32;
    table[i] + f * (table[i + 1] - table[i])
}

/// Inverse of a monotone table by bisection.
fn invert(table: &[f32], l: f32) -> f32 {
    let i = table.partition_point(|&t| t < l).clamp(1, table.len() - 1);
    let (a, b) = (table[i - 1], table[i]);
    let f = if b > a { (l - a) / (b - a) } else { 0.0 };
    ((i - 1) as f32 + f.clamp(0.0, 1.0)) / (table.len() - 1) as f32
}

/// What an ICC profile says: its tone curve and the luminance (Y) weights of its colorants.
pub fn from_icc(icc: &[u8], grey: bool) -> Option<(Transfer, Option<[f32; 3]>)> {
    let profile = moxcms::ColorProfile::new_from_slice(icc).ok()?;
    let trc = if grey {
        profile.gray_trc.as_ref()
    } else {
        profile.green_trc.as_ref()
    }?;
    let eval = trc.make_linear_evaluator().ok()?;
    let transfer = Transfer::from_samples("icc", |v| eval.evaluate_value(v));
    let weights = (!grey).then(|| {
        let y = [
            profile.red_colorant.y as f32,
            profile.green_colorant.y as f32,
            profile.blue_colorant.y as f32,
        ];
        let sum: f32 = y.iter().sum();
        y.map(|v| v / sum)
    });
    let weights = weights.filter(|w| w.iter().all(|v| v.is_finite() && *v > 0.0));
    Some((transfer, weights))
}

/// What a PNG says of its tone curve, by the PNG specification's precedence: cICP, then
/// iCCP, then sRGB, then gAMA. `None` when it says nothing.
pub fn from_png(bytes: &[u8], grey: bool) -> Option<(Transfer, Option<[f32; 3]>)> {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let reader = decoder.read_info().ok()?;
    let info = reader.info();
    if let Some(cicp) = &info.coding_independent_code_points {
        if let Ok(tc) = moxcms::TransferCharacteristics::try_from(cicp.transfer_function) {
            let t = match cicp.transfer_function {
                8 => Some(Transfer::Linear),
                13 => Some(Transfer::Srgb),
                2 => None,
                code => Some(Transfer::from_samples(&format!("cicp {code}"), |v| {
                    tc.linearize(v as f64) as f32
                })),
            };
            if let Some(t) = t {
                return Some((t, None));
            }
        }
    }
    if let Some(icc) = &info.icc_profile {
        if let Some(found) = from_icc(icc, grey) {
            return Some(found);
        }
    }
    if info.srgb.is_some() {
        return Some((Transfer::Srgb, None));
    }
    if let Some(g) = info.gama_chunk.or(info.source_gamma) {
        let encoding = g.into_value();
        if encoding > 0.0 {
            let decode = 1.0 / encoding;
            if (decode - 1.0).abs() < 0.01 {
                return Some((Transfer::Linear, None));
            }
            return Some((Transfer::Gamma(decode), None));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trips() {
        for i in 0..=1000 {
            let v = i as f32 / 1000.0;
            let back = linear_to_srgb(srgb_to_linear(v));
            assert!((back - v).abs() < 1e-5, "{v}: {back}");
        }
        // The two pieces meet.
        assert!((srgb_to_linear(0.04045) - 0.04045 / 12.92).abs() < 1e-6);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
        assert!((srgb_to_linear(0.5) - 0.214).abs() < 1e-3);
    }

    #[test]
    fn every_curve_inverts() {
        let curves = [
            Transfer::Srgb,
            Transfer::Linear,
            Transfer::Gamma(2.2),
            Transfer::from_samples("test", |v| v.powf(1.8)),
        ];
        for t in &curves {
            for i in 0..=200 {
                let v = i as f32 / 200.0;
                let back = t.to_encoded(t.to_linear(v));
                assert!((back - v).abs() < 2e-3, "{t}: {v} → {back}");
            }
        }
        assert_eq!(Transfer::from_samples("x", |v| v), Transfer::Linear);
        assert_eq!(Transfer::from_samples("x", srgb_to_linear), Transfer::Srgb);
    }

    #[test]
    fn names_parse() {
        assert_eq!("srgb".parse::<Transfer>(), Ok(Transfer::Srgb));
        assert_eq!("gamma=2.2".parse::<Transfer>(), Ok(Transfer::Gamma(2.2)));
        assert!("gamma=9".parse::<Transfer>().is_err());
        assert_eq!(
            "encoded".parse::<InputTransfer>(),
            Ok(InputTransfer::Encoded)
        );
        assert_eq!(
            "linear".parse::<InputTransfer>(),
            Ok(InputTransfer::Given(Transfer::Linear))
        );
        assert!("log".parse::<InputTransfer>().is_err());
    }

    #[test]
    fn slope_is_the_derivative() {
        let s = Transfer::Srgb.slope(0.5);
        let want = 2.4 / 1.055 * ((0.5f32 + 0.055) / 1.055).powf(1.4);
        assert!((s - want).abs() < 1e-3 * want, "{s} vs {want}");
        assert!((Transfer::Linear.slope(0.3) - 1.0).abs() < 1e-4);
    }
}

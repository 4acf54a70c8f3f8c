//! Defocus magnification (Bae & Durand 2007; DESIGN.md §7): every pixel re-blurred so that its
//! blur becomes F times the radius of its defocus map, in linear light and with occlusion at
//! depth edges, pixels in focus left as they are.
//!
//! * **Added radius.** A disk of radius a after a disk of radius r is not a disk, but its
//!   spread is: a disk's second moment per axis is r²/4 and second moments add under
//!   convolution, so a = r·√(F² − 1) gives the blur of the disk F·r its spread
//!   ([`added_radius`]; DESIGN.md §7 measures it against other rules).
//! * **In focus.** Radii up to [`MagnifyConfig::in_focus`] get no added blur; the bound
//!   [`MagnifyConfig::max_added`] caps a, which bounds the kernels and the work.
//! * **Occlusion.** A map holds radii, not depths; the rule is that of the photographs
//!   magnification is for, a subject in focus in front of what is blurred: a larger radius lies
//!   farther away. Pixels are cut into layers by added radius and, far to near, each layer's
//!   colour (premultiplied) and its alpha are blurred with its disk and composited over what
//!   lies behind, then the sum is divided by the accumulated alpha, as the realistic renderer
//!   does (DESIGN.md §6, trap 1). A nearer layer's blur spreads over what is behind it, never
//!   the reverse, so a background does not bleed into the subject, and pixels in focus, being
//!   nearest and unblurred, keep their values exactly.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::blur::{check_map_finite, check_map_size};
use crate::error::{DmeError, Result};
use crate::imageio::{ColorImage, Transfer};
use crate::plane::Plane;
use crate::psf::disk_kernel;

/// Largest magnification factor.
pub const MAX_FACTOR: f32 = 8.0;
/// Largest bound on the added radius, px: the disk then has about 13 000 taps per pixel.
pub const MAX_ADDED_RADIUS: f32 = 64.0;
/// Added radii up to this are a 1×1 delta (DESIGN.md §1: r = 0.5 is no blur).
const DELTA_RADIUS: f32 = 0.5;
/// Layer radii: steps of 0.05 px up to [`LAYER_LINEAR_TOP`], then steps of 2 %.
const LAYER_STEP: f32 = 0.05;
const LAYER_LINEAR_TOP: f32 = 2.5;
const LAYER_RATIO: f32 = 1.02;
/// Rows of the output each parallel task scatters into.
const BAND_ROWS: usize = 16;

/// Settings of the magnification.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MagnifyConfig {
    /// F: the blur of a pixel of radius r becomes that of radius F·r.
    pub factor: f32,
    /// Radii up to this (px) are in focus: no blur is added to them.
    pub in_focus: f32,
    /// Largest added radius, px (larger ones are clamped to it).
    pub max_added: f32,
}

impl Default for MagnifyConfig {
    fn default() -> Self {
        MagnifyConfig {
            factor: 2.0,
            in_focus: 1.0,
            max_added: 24.0,
        }
    }
}

impl MagnifyConfig {
    /// Refuse settings out of range.
    pub fn validate(&self) -> Result<()> {
        self.check()
            .map_err(|(field, rule)| DmeError::Config(format!("magnification {field} {rule}")))
    }

    /// The first setting out of its range, as (field name, "= value: must be …").
    pub fn check(&self) -> std::result::Result<(), (&'static str, String)> {
        let within = |field: &'static str, v: f32, lo: f32, hi: f32| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err((field, format!("= {v}: must be in [{lo}, {hi}]")))
            }
        };
        within("factor", self.factor, 1.0, MAX_FACTOR)?;
        within(
            "in_focus",
            self.in_focus,
            0.0,
            crate::blur::MAX_RADIUS as f32,
        )?;
        within("max_added", self.max_added, 1.0, MAX_ADDED_RADIUS)?;
        Ok(())
    }
}

/// The radius of the disk added to a pixel of map radius `r`: r·√(F² − 1) (module
/// documentation), 0 in focus, at most [`MagnifyConfig::max_added`].
pub fn added_radius(r: f32, cfg: &MagnifyConfig) -> f32 {
    if r <= cfg.in_focus || cfg.factor <= 1.0 {
        return 0.0;
    }
    (r * (cfg.factor * cfg.factor - 1.0).sqrt()).min(cfg.max_added)
}

/// Layer index of an added radius (0: none, a delta); larger index = larger radius = farther.
fn layer_of(a: f32) -> u32 {
    if a <= DELTA_RADIUS {
        0
    } else if a <= LAYER_LINEAR_TOP {
        (a / LAYER_STEP).round() as u32
    } else {
        let top = (LAYER_LINEAR_TOP / LAYER_STEP).round() as u32;
        top + ((a / LAYER_LINEAR_TOP).ln() / LAYER_RATIO.ln()).round() as u32
    }
}

/// The radius a layer is blurred with.
fn layer_radius(k: u32) -> f32 {
    let top = (LAYER_LINEAR_TOP / LAYER_STEP).round() as u32;
    if k <= top {
        k as f32 * LAYER_STEP
    } else {
        LAYER_LINEAR_TOP * LAYER_RATIO.powi((k - top) as i32)
    }
}

/// One row of a disk: taps `dx0 .. dx0 + weights.len()` of row `dy`.
struct Span {
    dy: isize,
    dx0: isize,
    weights: Vec<f32>,
}

fn disk_spans(r: f32) -> (usize, Vec<Span>) {
    let k = disk_kernel(r as f64);
    let half = k.half as isize;
    let mut spans = Vec::new();
    for dy in -half..=half {
        let row: Vec<f32> = (-half..=half).map(|dx| k.at(dx, dy)).collect();
        if let Some(first) = row.iter().position(|&w| w != 0.0) {
            let last = row.iter().rposition(|&w| w != 0.0).unwrap();
            spans.push(Span {
                dy,
                dx0: first as isize - half,
                weights: row[first..=last].to_vec(),
            });
        }
    }
    (k.half, spans)
}

/// Magnify the blur of linear-light planes (1 to 3, same size as `map`). Returns new planes.
pub fn magnify_planes(planes: &[Plane], map: &Plane, cfg: &MagnifyConfig) -> Result<Vec<Plane>> {
    cfg.validate()?;
    if planes.is_empty() || planes.len() > 3 {
        return Err(DmeError::Other(format!(
            "magnification takes 1 to 3 colour planes, not {}",
            planes.len()
        )));
    }
    for p in planes {
        check_map_size(map, p)?;
    }
    check_map_finite(map)?;
    let (w, h) = (map.width, map.height);
    let channels = planes.len();
    // Pixels as [c0, c1, c2, alpha], the layers of every pixel, and the pixels of every layer in
    // row-major order.
    let pixel: Vec<[f32; 4]> = (0..w * h)
        .map(|i| {
            let mut v = [0.0; 4];
            for (c, p) in planes.iter().enumerate() {
                v[c] = p.data[i];
            }
            v[3] = 1.0;
            v
        })
        .collect();
    let mut layers: std::collections::BTreeMap<u32, Vec<usize>> = Default::default();
    for (i, &r) in map.data.iter().enumerate() {
        layers
            .entry(layer_of(added_radius(r, cfg)))
            .or_default()
            .push(i);
    }
    let mut acc = vec![[0.0f32; 4]; w * h];
    let mut layer = vec![[0.0f32; 4]; w * h];
    // Far to near.
    for (&k, members) in layers.iter().rev() {
        let (half, spans) = disk_spans(layer_radius(k));
        let y_lo = (members[0] / w).saturating_sub(half);
        let y_hi = (members[members.len() - 1] / w + half + 1).min(h);
        // Scatter every member through the disk; each task owns a band of output rows and
        // reads the members whose disk reaches it, so the sums do not depend on the threads.
        layer[y_lo * w..y_hi * w]
            .par_chunks_mut(BAND_ROWS * w)
            .enumerate()
            .for_each(|(band, out)| {
                let b0 = y_lo + band * BAND_ROWS;
                let b1 = b0 + out.len() / w;
                let first = members.partition_point(|&i| i / w + half < b0);
                let last = members.partition_point(|&i| i / w < b1 + half);
                for &i in &members[first..last] {
                    let (x, y) = ((i % w) as isize, (i / w) as isize);
                    let v = pixel[i];
                    for s in &spans {
                        let ty = y + s.dy;
                        if ty < b0 as isize || ty >= b1 as isize {
                            continue;
                        }
                        let row = &mut out[(ty as usize - b0) * w..][..w];
                        for (j, &wt) in s.weights.iter().enumerate() {
                            let tx = x + s.dx0 + j as isize;
                            if tx < 0 || tx >= w as isize {
                                continue;
                            }
                            let t = &mut row[tx as usize];
                            for c in 0..4 {
                                t[c] += wt * v[c];
                            }
                        }
                    }
                }
            });
        // Composite the layer over what lies behind it and clear it.
        acc[y_lo * w..y_hi * w]
            .par_iter_mut()
            .zip(layer[y_lo * w..y_hi * w].par_iter_mut())
            .for_each(|(a, l)| {
                let behind = 1.0 - l[3].min(1.0);
                for c in 0..4 {
                    a[c] = l[c] + behind * a[c];
                }
                *l = [0.0; 4];
            });
    }
    // Divide by the accumulated alpha (below 1 at the borders, where the scene beyond the frame
    // is unknown, and where a layer's blur meets what it hid).
    Ok((0..channels)
        .map(|c| {
            let data = acc
                .iter()
                .map(|a| if a[3] > 1e-6 { a[c] / a[3] } else { 0.0 })
                .collect();
            Plane::from_vec(w, h, data)
        })
        .collect())
}

/// Magnify the blur of a photograph (grey or RGB) with its defocus map, in the linear light of
/// `transfer` (`None`: on the stored values). The result keeps the input's bit depth, alpha
/// channel and colour profile; a pixel whose light is unchanged keeps its stored value.
pub fn magnify_image(
    image: &ColorImage,
    map: &Plane,
    transfer: Option<&Transfer>,
    cfg: &MagnifyConfig,
) -> Result<ColorImage> {
    let decode = |v: f32| transfer.map_or(v, |t| t.to_linear(v));
    let encode = |l: f32| transfer.map_or(l.clamp(0.0, 1.0), |t| t.to_encoded(l));
    let linear: Vec<Plane> = image.channels.iter().map(|p| p.map(decode)).collect();
    let magnified = magnify_planes(&linear, map, cfg)?;
    let channels = image
        .channels
        .iter()
        .zip(&linear)
        .zip(magnified)
        .map(|((stored, before), after)| {
            let data = (stored.data.par_iter().zip(&before.data).zip(&after.data))
                .map(|((&s, &b), &a)| if a == b { s } else { encode(a) })
                .collect();
            Plane::from_vec(stored.width, stored.height, data)
        })
        .collect();
    Ok(ColorImage {
        channels,
        ..image.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(w: usize, h: usize) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            (((x * 7 + y * 13) ^ (x * y / 3)) % 251) as f32 / 250.0
        })
    }

    #[test]
    fn in_focus_pixels_keep_their_values() {
        let (w, h) = (48, 40);
        let img = texture(w, h);
        // A sharp subject (r ≤ 1) on the left, a blurred background on the right.
        let map = Plane::from_fn(w, h, |x, y| {
            if x < 20 {
                0.5 + 0.5 * ((x + y) % 2) as f32
            } else {
                3.0
            }
        });
        let cfg = MagnifyConfig {
            factor: 3.0,
            ..Default::default()
        };
        let out = magnify_planes(std::slice::from_ref(&img), &map, &cfg).unwrap();
        for y in 0..h {
            for x in 0..w {
                if x < 20 {
                    assert_eq!(out[0].get(x, y), img.get(x, y), "({x}, {y})");
                }
            }
        }
        // The background did change.
        assert!((20..w).any(|x| out[0].get(x, 10) != img.get(x, 10)));
        // And so does a whole photograph through its tone curve, bit for bit in focus.
        let photo = ColorImage {
            channels: vec![img.clone()],
            ..ColorImage::default()
        };
        let out = magnify_image(&photo, &map, Some(&Transfer::Srgb), &cfg).unwrap();
        for y in 0..h {
            for x in 0..20 {
                assert_eq!(out.channels[0].get(x, y), img.get(x, y));
            }
        }
    }

    #[test]
    fn factor_one_and_flat_images_are_unchanged() {
        let img = texture(30, 30);
        let map = Plane::filled(30, 30, 4.0);
        let one = MagnifyConfig {
            factor: 1.0,
            ..Default::default()
        };
        let out = magnify_planes(std::slice::from_ref(&img), &map, &one).unwrap();
        assert_eq!(out[0], img);
        // A constant image stays constant whatever the blur (alpha normalisation at borders).
        let flat = Plane::filled(30, 30, 0.3);
        let ramp = Plane::from_fn(30, 30, |x, _| x as f32 / 5.0);
        let out = magnify_planes(&[flat], &ramp, &MagnifyConfig::default()).unwrap();
        assert!(out[0].data.iter().all(|&v| (v - 0.3).abs() < 1e-5));
    }

    #[test]
    fn the_result_does_not_depend_on_the_thread_count() {
        let img = texture(70, 90);
        let map = Plane::from_fn(70, 90, |x, y| 0.5 + ((x * 3 + y) % 40) as f32 / 8.0);
        let cfg = MagnifyConfig::default();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| magnify_planes(std::slice::from_ref(&img), &map, &cfg).unwrap())
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn added_radius_follows_the_rule_and_its_bounds() {
        let cfg = MagnifyConfig {
            factor: 2.0,
            in_focus: 1.0,
            max_added: 10.0,
        };
        assert_eq!(added_radius(0.9, &cfg), 0.0);
        assert!((added_radius(2.0, &cfg) - 2.0 * 3f32.sqrt()).abs() < 1e-6);
        assert_eq!(added_radius(100.0, &cfg), 10.0);
        // Layer radii round-trip to within half a step.
        for a in [0.6f32, 1.0, 2.45, 2.6, 7.3, 24.0, 64.0] {
            let back = layer_radius(layer_of(a));
            assert!((back - a).abs() <= 0.011 * a + 0.025, "{a} → {back}");
        }
    }

    #[test]
    fn bad_settings_are_refused() {
        for cfg in [
            MagnifyConfig {
                factor: 0.5,
                ..Default::default()
            },
            MagnifyConfig {
                factor: f32::NAN,
                ..Default::default()
            },
            MagnifyConfig {
                max_added: 1000.0,
                ..Default::default()
            },
        ] {
            assert!(cfg.validate().is_err());
        }
    }
}

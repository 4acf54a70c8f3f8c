//! A colour-mapped picture of a defocus map with a legend (colour bar and radius ticks).

use std::path::Path;

use crate::error::Result;
use crate::font::glyph;
use crate::plane::Plane;

/// Viridis (perceptually uniform) control points, evenly spaced on [0, 1].
const VIRIDIS: [[f32; 3]; 9] = [
    [0.267, 0.005, 0.329],
    [0.283, 0.141, 0.458],
    [0.254, 0.265, 0.530],
    [0.207, 0.372, 0.553],
    [0.164, 0.471, 0.558],
    [0.128, 0.567, 0.551],
    [0.135, 0.659, 0.518],
    [0.267, 0.749, 0.441],
    [0.993, 0.906, 0.144],
];

/// Viridis colour of `t` in [0, 1].
pub fn viridis(t: f32) -> [f32; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as f32;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
    ]
}

fn draw_text(
    rgb: &mut [Plane; 3],
    text: &str,
    x0: usize,
    y0: usize,
    scale: usize,
    colour: [f32; 3],
) {
    let mut x = x0;
    for c in text.chars() {
        let g = glyph(c);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            let px = x + col * scale + dx;
                            let py = y0 + row * scale + dy;
                            if px < rgb[0].width && py < rgb[0].height {
                                for ch in 0..3 {
                                    rgb[ch].set(px, py, colour[ch]);
                                }
                            }
                        }
                    }
                }
            }
        }
        x += 4 * scale;
    }
}

/// Render `map` (radius in pixels) with viridis over [0.5, max(6, map max)] and a legend strip
/// below it: the colour bar with the radii of its ends and middle.
pub fn render_preview(map: &Plane) -> [Plane; 3] {
    let (lo, hi) = (0.5f32, map.min_max().1.max(6.0));
    let w = map.width.max(60);
    let scale = if w >= 240 { 2 } else { 1 };
    let bar_h = 8 * scale;
    let legend_h = bar_h + 9 * scale;
    let h = map.height + legend_h;
    let mut rgb = [
        Plane::filled(w, h, 1.0),
        Plane::filled(w, h, 1.0),
        Plane::filled(w, h, 1.0),
    ];
    for y in 0..map.height {
        for x in 0..map.width {
            let c = viridis((map.get(x, y) - lo) / (hi - lo));
            for ch in 0..3 {
                rgb[ch].set(x, y, c[ch]);
            }
        }
    }
    let margin = 2 * scale;
    let bar_w = w - 2 * margin;
    for y in map.height + margin..map.height + margin + bar_h - margin {
        for x in 0..bar_w {
            let c = viridis(x as f32 / (bar_w - 1).max(1) as f32);
            for ch in 0..3 {
                rgb[ch].set(margin + x, y, c[ch]);
            }
        }
    }
    let ty = map.height + bar_h + scale;
    let black = [0.0; 3];
    let mid = 0.5 * (lo + hi);
    let label = |v: f32| format!("{v:.1}");
    draw_text(&mut rgb, &label(lo), margin, ty, scale, black);
    let ml = label(mid);
    draw_text(
        &mut rgb,
        &ml,
        (w / 2).saturating_sub(ml.len() * 2 * scale),
        ty,
        scale,
        black,
    );
    let hl = format!("{}px", label(hi));
    draw_text(
        &mut rgb,
        &hl,
        w.saturating_sub(margin + hl.len() * 4 * scale),
        ty,
        scale,
        black,
    );
    rgb
}

/// The preview of `map` with its confidence beside it, in grey (black 0, white 1; docs/DESIGN.md
/// §14), under the same kind of legend.
pub fn render_preview_with_confidence(map: &Plane, confidence: &Plane) -> [Plane; 3] {
    let left = render_preview(map);
    let (lw, h) = (left[0].width, left[0].height);
    let gap = 8;
    let w = lw + gap + confidence.width.max(60);
    let scale = if map.width.max(60) >= 240 { 2 } else { 1 };
    let margin = 2 * scale;
    let bar_h = 8 * scale;
    let mut rgb: [Plane; 3] = std::array::from_fn(|_| Plane::filled(w, h, 1.0));
    for (ch, plane) in rgb.iter_mut().enumerate() {
        plane.paste(&left[ch], 0, 0);
    }
    let x0 = lw + gap;
    let grey = |v: f32| {
        if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    for y in 0..confidence.height.min(h) {
        for x in 0..confidence.width {
            let v = grey(confidence.get(x, y));
            for plane in rgb.iter_mut() {
                plane.set(x0 + x, y, v);
            }
        }
    }
    let bar_w = (w - x0).saturating_sub(2 * margin);
    for y in map.height + margin..(map.height + bar_h).min(h) {
        for x in 0..bar_w {
            let v = x as f32 / (bar_w - 1).max(1) as f32;
            for plane in rgb.iter_mut() {
                plane.set(x0 + margin + x, y, v);
            }
        }
    }
    let ty = map.height + bar_h + scale;
    let black = [0.0; 3];
    draw_text(&mut rgb, "0", x0 + margin, ty, scale, black);
    let hl = "1 CONFIDENCE";
    draw_text(
        &mut rgb,
        hl,
        w.saturating_sub(margin + hl.len() * 4 * scale),
        ty,
        scale,
        black,
    );
    rgb
}

/// Write the preview of `map`, with its confidence beside it when given, as an 8-bit RGB PNG.
pub fn write_preview_with(path: &Path, map: &Plane, confidence: Option<&Plane>) -> Result<()> {
    let rgb = match confidence {
        Some(c) => render_preview_with_confidence(map, c),
        None => render_preview(map),
    };
    crate::imageio::write_color_png(path, &rgb, 8)
}

/// Write the preview of `map` as an 8-bit RGB PNG.
pub fn write_preview(path: &Path, map: &Plane) -> Result<()> {
    let rgb = render_preview(map);
    crate::imageio::write_color_png(path, &rgb, 8)
}

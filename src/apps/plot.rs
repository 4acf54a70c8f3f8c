//! The precision–recall figure of blur detection (paper Figure 13): every method's mean curve
//! in one PNG with axes, ticks and a legend, drawn directly into planes (no plotting crate);
//! and the sparsification curves of the confidence (docs/DESIGN.md §14) in the same style.

use std::path::Path;

use super::metrics::PrPoint;
use crate::error::Result;
use crate::eval::apps::DetectReport;
use crate::font::glyph;
use crate::plane::Plane;

const WIDTH: usize = 640;
const HEIGHT: usize = 480;
/// Plot area in pixels: left, right, top, bottom.
const AREA: (usize, usize, usize, usize) = (70, 610, 40, 410);
/// Text is the 3×5 font magnified by this.
const TEXT_SCALE: usize = 2;

/// Distinct line colours (the "tab10" palette), cycled when there are more methods.
const PALETTE: [[f32; 3]; 8] = [
    [0.122, 0.467, 0.706],
    [1.000, 0.498, 0.055],
    [0.173, 0.627, 0.173],
    [0.839, 0.153, 0.157],
    [0.580, 0.404, 0.741],
    [0.549, 0.337, 0.294],
    [0.890, 0.467, 0.761],
    [0.498, 0.498, 0.498],
];

/// Colour of the `i`-th curve.
pub fn curve_colour(i: usize) -> [f32; 3] {
    PALETTE[i % PALETTE.len()]
}

/// Draw the curves (name, points in β order) on one set of axes: recall → x, precision → y.
pub fn render_pr_plot(curves: &[(&str, &[PrPoint])]) -> [Plane; 3] {
    let mut canvas = Canvas::new(WIDTH, HEIGHT);
    let (l, r, t, b) = AREA;
    let to_px = |recall: f64, precision: f64| {
        (
            l as f64 + recall.clamp(0.0, 1.0) * (r - l) as f64,
            b as f64 - precision.clamp(0.0, 1.0) * (b - t) as f64,
        )
    };
    let grey = [0.85; 3];
    let black = [0.0; 3];
    for i in 0..=5 {
        let v = i as f64 / 5.0;
        let (x, _) = to_px(v, 0.0);
        let (_, y) = to_px(0.0, v);
        canvas.line((x, t as f64), (x, b as f64), 1.0, grey);
        canvas.line((l as f64, y), (r as f64, y), 1.0, grey);
        let label = format!("{v:.1}");
        let lw = text_width(&label);
        canvas.text(&label, x as usize - lw / 2, b + 8, black);
        canvas.text(&label, l - 10 - lw, y as usize - 5, black);
    }
    let title = "RECALL";
    canvas.text(title, (l + r) / 2 - text_width(title) / 2, b + 30, black);
    canvas.text("PRECISION", l - 40, t - 25, black);

    for (i, (_, points)) in curves.iter().enumerate() {
        let colour = curve_colour(i);
        let px: Vec<(f64, f64)> = points
            .iter()
            .map(|p| to_px(p.recall, p.precision))
            .collect();
        for w in px.windows(2) {
            canvas.line(w[0], w[1], 2.5, colour);
        }
        if let [only] = px.as_slice() {
            canvas.line(*only, *only, 5.0, colour);
        }
    }

    // Axes over the curves, so a curve along an edge does not hide them.
    canvas.line((l as f64, t as f64), (l as f64, b as f64), 2.0, black);
    canvas.line((l as f64, b as f64), (r as f64, b as f64), 2.0, black);

    // Legend in the lower left of the plot area, where PR curves rarely go.
    let row_h = 7 * TEXT_SCALE;
    let rows: Vec<LegendRow> = curves
        .iter()
        .enumerate()
        .map(|(i, (name, _))| LegendRow::curve(name, i))
        .collect();
    let legend_h = 8 + row_h * rows.len();
    canvas.legend(l + 12, b - 12 - legend_h, &rows);
    canvas.planes
}

/// Write the PR curves of every method of `report` as an 8-bit RGB PNG, the legend naming each
/// method with its area under the curve.
pub fn write_pr_plot(path: &Path, report: &DetectReport) -> Result<()> {
    let names: Vec<String> = report
        .methods
        .iter()
        .map(|m| format!("{}  AUC {:.3}", m.method, m.auc))
        .collect();
    let curves: Vec<(&str, &[PrPoint])> = report
        .methods
        .iter()
        .zip(&names)
        .map(|(m, n)| (n.as_str(), m.curve.as_slice()))
        .collect();
    crate::imageio::write_color_png(path, &render_pr_plot(&curves), 8)
}

/// Draw sparsification curves: for every method (name, curve, oracle) the MAE of the most
/// confident share of the pixels (x from 0.1 to 1) as a thick line and its oracle as a thin
/// one of the same colour; y from 0 to the largest value.
pub fn render_sparsification_plot(curves: &[(&str, &[f64], &[f64])]) -> [Plane; 3] {
    let mut canvas = Canvas::new(WIDTH, HEIGHT);
    let (l, r, t, b) = AREA;
    let fractions = crate::confidence::SPARSIFICATION_FRACTIONS;
    let top = curves
        .iter()
        .flat_map(|(_, c, o)| c.iter().chain(o.iter()))
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    // A round top: 1, 2 or 5 times a power of ten, at least the largest value.
    let step = {
        let raw = (top / 5.0).max(1e-3);
        let p = 10f64.powf(raw.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * p)
            .find(|s| *s >= raw)
            .unwrap_or(10.0 * p)
    };
    let y_max = (top / step).ceil().max(1.0) * step;
    let to_px = |x: f64, y: f64| {
        (
            l as f64 + ((x - 0.1) / 0.9).clamp(0.0, 1.0) * (r - l) as f64,
            b as f64 - (y / y_max).clamp(0.0, 1.0) * (b - t) as f64,
        )
    };
    let grey = [0.85; 3];
    let black = [0.0; 3];
    for &x in fractions.iter() {
        let (px, _) = to_px(x, 0.0);
        canvas.line((px, t as f64), (px, b as f64), 1.0, grey);
        let label = format!("{:.1}", x);
        canvas.text(&label, px as usize - text_width(&label) / 2, b + 8, black);
    }
    let ticks = (y_max / step).round() as usize;
    for i in 0..=ticks {
        let v = i as f64 * step;
        let (_, py) = to_px(0.1, v);
        canvas.line((l as f64, py), (r as f64, py), 1.0, grey);
        let label = if step < 0.1 {
            format!("{v:.2}")
        } else {
            format!("{v:.1}")
        };
        canvas.text(&label, l - 10 - text_width(&label), py as usize - 5, black);
    }
    let title = "SHARE OF PIXELS KEPT (MOST CONFIDENT FIRST)";
    canvas.text(title, (l + r) / 2 - text_width(title) / 2, b + 30, black);
    canvas.text("MAE (PX)", l - 40, t - 25, black);
    for (i, (_, curve, oracle)) in curves.iter().enumerate() {
        let colour = curve_colour(i);
        for (values, thickness) in [(oracle, 1.0), (curve, 2.5)] {
            let px: Vec<(f64, f64)> = fractions
                .iter()
                .zip(values.iter())
                .filter(|(_, v)| v.is_finite())
                .map(|(&x, &y)| to_px(x, y))
                .collect();
            for w in px.windows(2) {
                canvas.line(w[0], w[1], thickness, colour);
            }
        }
    }
    canvas.line((l as f64, t as f64), (l as f64, b as f64), 2.0, black);
    canvas.line((l as f64, b as f64), (r as f64, b as f64), 2.0, black);
    // Legend in the upper left, above the curves' low start.
    let mut rows: Vec<LegendRow> = curves
        .iter()
        .enumerate()
        .map(|(i, (name, _, _))| LegendRow::curve(name, i))
        .collect();
    rows.push(LegendRow {
        label: "ORACLE (THIN)".into(),
        colour: black,
        thin: true,
    });
    canvas.legend(l + 12, t + 12, &rows);
    canvas.planes
}

/// Write the sparsification curves of every method of `report` that has a confidence (its
/// first cue's) as an 8-bit RGB PNG, the legend naming each method with its AUSE.
pub fn write_sparsification_plot(path: &Path, report: &crate::eval::EvalReport) -> Result<()> {
    let with: Vec<(String, &crate::eval::Sparsification)> = report
        .summary
        .iter()
        .filter_map(|s| {
            s.sparsification
                .first()
                .map(|sp| (format!("{}  AUSE {:.3}", s.method, sp.ause), sp))
        })
        .collect();
    let curves: Vec<(&str, &[f64], &[f64])> = with
        .iter()
        .map(|(n, sp)| (n.as_str(), sp.curve.as_slice(), sp.oracle.as_slice()))
        .collect();
    crate::imageio::write_color_png(path, &render_sparsification_plot(&curves), 8)
}

/// One line of a plot's legend: a swatch of the curve's colour and its label.
struct LegendRow {
    label: String,
    colour: [f32; 3],
    /// A 1-px swatch (a thin curve) instead of a 4-px one.
    thin: bool,
}

impl LegendRow {
    fn curve(name: &str, i: usize) -> LegendRow {
        LegendRow {
            label: name.to_uppercase(),
            colour: curve_colour(i),
            thin: false,
        }
    }
}

struct Canvas {
    planes: [Plane; 3],
}

impl Canvas {
    /// A framed legend with its top-left corner at (x, y), a row per entry.
    fn legend(&mut self, x: usize, y: usize, rows: &[LegendRow]) {
        let black = [0.0; 3];
        let row_h = 7 * TEXT_SCALE;
        let w = 40 + rows.iter().map(|r| text_width(&r.label)).max().unwrap_or(0);
        let h = 8 + row_h * rows.len();
        self.fill_rect(x, y, w, h, [1.0; 3]);
        self.rect_outline(x, y, w, h, black);
        for (i, row) in rows.iter().enumerate() {
            let ry = y + 5 + i * row_h;
            if row.thin {
                self.fill_rect(x + 6, ry + 4, 22, 1, row.colour);
            } else {
                self.fill_rect(x + 6, ry + 3, 22, 4, row.colour);
            }
            self.text(&row.label, x + 34, ry, black);
        }
    }

    fn new(w: usize, h: usize) -> Canvas {
        Canvas {
            planes: std::array::from_fn(|_| Plane::filled(w, h, 1.0)),
        }
    }

    fn put(&mut self, x: isize, y: isize, c: [f32; 3]) {
        let (w, h) = (
            self.planes[0].width as isize,
            self.planes[0].height as isize,
        );
        if (0..w).contains(&x) && (0..h).contains(&y) {
            for (p, v) in self.planes.iter_mut().zip(c) {
                p.set(x as usize, y as usize, v);
            }
        }
    }

    fn fill_rect(&mut self, x: usize, y: usize, w: usize, h: usize, c: [f32; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.put(xx as isize, yy as isize, c);
            }
        }
    }

    fn rect_outline(&mut self, x: usize, y: usize, w: usize, h: usize, c: [f32; 3]) {
        let (x0, y0, x1, y1) = (x as f64, y as f64, (x + w) as f64, (y + h) as f64);
        self.line((x0, y0), (x1, y0), 1.0, c);
        self.line((x0, y1), (x1, y1), 1.0, c);
        self.line((x0, y0), (x0, y1), 1.0, c);
        self.line((x1, y0), (x1, y1), 1.0, c);
    }

    /// A segment of the given thickness, stamped as squares every half pixel.
    fn line(&mut self, a: (f64, f64), b: (f64, f64), thickness: f64, c: [f32; 3]) {
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        let half = (thickness / 2.0).max(0.5);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            let (x0, x1) = (
                (x - half + 0.5).floor() as isize,
                (x + half - 0.5).ceil() as isize,
            );
            let (y0, y1) = (
                (y - half + 0.5).floor() as isize,
                (y + half - 0.5).ceil() as isize,
            );
            for yy in y0..=y1 {
                for xx in x0..=x1 {
                    self.put(xx, yy, c);
                }
            }
        }
    }

    fn text(&mut self, s: &str, x0: usize, y0: usize, c: [f32; 3]) {
        for (i, ch) in s.chars().enumerate() {
            let x = x0 + i * 4 * TEXT_SCALE;
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        self.fill_rect(
                            x + col * TEXT_SCALE,
                            y0 + row * TEXT_SCALE,
                            TEXT_SCALE,
                            TEXT_SCALE,
                            c,
                        );
                    }
                }
            }
        }
    }
}

fn text_width(s: &str) -> usize {
    (s.chars().count() * 4).saturating_sub(1) * TEXT_SCALE
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(planes: &[Plane; 3], c: [f32; 3]) -> usize {
        (0..planes[0].len())
            .filter(|&i| (0..3).all(|k| (planes[k].data[i] - c[k]).abs() < 1e-6))
            .count()
    }

    #[test]
    fn curves_legend_and_axes_are_drawn() {
        let line: Vec<PrPoint> = (0..=10)
            .map(|i| PrPoint {
                beta: i as f64 / 10.0,
                precision: 1.0 - 0.05 * i as f64,
                recall: 1.0 - i as f64 / 10.0,
                accuracy: 0.0,
            })
            .collect();
        let lower: Vec<PrPoint> = line
            .iter()
            .map(|p| PrPoint {
                precision: p.precision - 0.3,
                ..*p
            })
            .collect();
        let img = render_pr_plot(&[("ml", &line), ("full", &lower)]);
        assert_eq!((img[0].width, img[0].height), (WIDTH, HEIGHT));
        // Both curves are visible (well beyond the legend swatches' 88 pixels each).
        assert!(count(&img, curve_colour(0)) > 500);
        assert!(count(&img, curve_colour(1)) > 500);
        // A point of the first curve lands where the axes say: recall 0.5, precision 0.75.
        let (l, r, t, b) = AREA;
        let x = l + (r - l) / 2;
        let y = b - (3 * (b - t)) / 4;
        let c = curve_colour(0);
        assert!((0..3).all(|k| (img[k].get(x, y) - c[k]).abs() < 1e-6));
        // The axes are black along their length.
        assert!((t..b).all(|yy| img[0].get(l, yy) == 0.0));
    }

    #[test]
    fn sparsification_curves_are_drawn_with_their_oracles() {
        let curve: Vec<f64> = (1..=10).map(|i| 0.2 + 0.05 * i as f64).collect();
        let oracle: Vec<f64> = (1..=10).map(|i| 0.07 * i as f64).collect();
        let img = render_sparsification_plot(&[("full", &curve, &oracle)]);
        assert_eq!((img[0].width, img[0].height), (WIDTH, HEIGHT));
        assert!(count(&img, curve_colour(0)) > 800);
        let (l, _, t, b) = AREA;
        assert!((t..b).all(|yy| img[0].get(l, yy) == 0.0));
    }

    #[test]
    fn every_character_of_method_names_has_a_glyph() {
        for m in crate::pipeline::Method::ALL {
            for ch in m.name().chars() {
                assert_ne!(glyph(ch), [0; 5], "{ch} of {m}");
            }
        }
    }
}

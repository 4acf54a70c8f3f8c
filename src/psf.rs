//! Point spread functions: the disk kernel (MATLAB `fspecial('disk', r)`), Gaussians, and the
//! σ ↔ r conversion table of DESIGN.md §1. One disk generator serves synthesis, spectra and deblurring.

use crate::plane::Plane;

/// A square, odd-sized, normalised kernel; `half` is the half-width (size = 2·half + 1).
#[derive(Clone, Debug, PartialEq)]
pub struct Kernel {
    pub half: usize,
    pub weights: Vec<f32>,
}

impl Kernel {
    pub fn size(&self) -> usize {
        2 * self.half + 1
    }

    /// Weight at offset `(dx, dy)` from the centre, each in `[-half, half]`.
    pub fn at(&self, dx: isize, dy: isize) -> f32 {
        let s = self.size() as isize;
        let h = self.half as isize;
        self.weights[((dy + h) * s + (dx + h)) as usize]
    }

    pub fn to_plane(&self) -> Plane {
        Plane::from_vec(self.size(), self.size(), self.weights.clone())
    }
}

/// Half-width of the disk kernel of radius `r`: `ceil(r - 0.5)`, as `fspecial('disk')`.
pub fn disk_half_width(r: f64) -> usize {
    (r - 0.5).ceil().max(0.0) as usize
}

/// Disk PSF of radius `r` (pixels): each weight is the exact area of the unit pixel square that
/// lies inside the circle of radius `r`, normalised to sum 1. `r <= 0.5` is a 1×1 delta.
pub fn disk_kernel(r: f64) -> Kernel {
    let half = disk_half_width(r);
    if half == 0 {
        return Kernel {
            half: 0,
            weights: vec![1.0],
        };
    }
    let size = 2 * half + 1;
    let mut w = vec![0f64; size * size];
    for iy in 0..size {
        for ix in 0..size {
            let cx = ix as f64 - half as f64;
            let cy = iy as f64 - half as f64;
            w[iy * size + ix] = square_circle_area(cx - 0.5, cx + 0.5, cy - 0.5, cy + 0.5, r);
        }
    }
    let sum: f64 = w.iter().sum();
    Kernel {
        half,
        weights: w.iter().map(|&v| (v / sum) as f32).collect(),
    }
}

/// Area of `[x0,x1] × [y0,y1]` inside the origin-centred circle of radius `r` (exact).
fn square_circle_area(x0: f64, x1: f64, y0: f64, y1: f64, r: f64) -> f64 {
    // Split at the axes so every piece lies in one quadrant, then mirror into the first.
    let xs = split_at_zero(x0, x1);
    let ys = split_at_zero(y0, y1);
    let mut area = 0.0;
    for &(a0, a1) in xs.iter().flatten() {
        for &(b0, b1) in ys.iter().flatten() {
            area += quadrant_area(a0, a1, b0, b1, r);
        }
    }
    area
}

fn split_at_zero(a: f64, b: f64) -> [Option<(f64, f64)>; 2] {
    if a >= 0.0 {
        [Some((a, b)), None]
    } else if b <= 0.0 {
        [Some((-b, -a)), None]
    } else {
        [Some((0.0, -a)), Some((0.0, b))]
    }
}

/// Area of `[x0,x1] × [y0,y1]` (all ≥ 0) under the quarter circle `y = sqrt(r² − x²)`.
fn quadrant_area(x0: f64, x1: f64, y0: f64, y1: f64, r: f64) -> f64 {
    // ∫ clamp(sqrt(r²−x²) − y0, 0, y1 − y0) dx over [x0, x1].
    let circle = |x: f64| (r * r - x * x).max(0.0).sqrt();
    // Primitive of sqrt(r² − x²).
    let prim = |x: f64| {
        let x = x.clamp(-r, r);
        0.5 * (x * circle(x) + r * r * (x / r).asin())
    };
    let xa = if y1 >= r { 0.0 } else { circle(y1) }; // circle above the top edge for x < xa
    let xb = if y0 >= r { 0.0 } else { circle(y0) }; // circle above the bottom edge for x < xb
    let mut area = 0.0;
    // Full-height part: x in [x0, min(x1, xa)].
    let full_hi = x1.min(xa);
    if full_hi > x0 {
        area += (full_hi - x0) * (y1 - y0);
    }
    // Partial part: x in [max(x0, xa), min(x1, xb)].
    let lo = x0.max(xa);
    let hi = x1.min(xb);
    if hi > lo {
        area += prim(hi) - prim(lo) - y0 * (hi - lo);
    }
    area
}

/// Normalised isotropic Gaussian of standard deviation `sigma`, half-width `ceil(3σ)`.
pub fn gaussian_kernel(sigma: f64) -> Kernel {
    if sigma <= 0.0 {
        return Kernel {
            half: 0,
            weights: vec![1.0],
        };
    }
    let half = (3.0 * sigma).ceil() as usize;
    let g = gaussian_1d(sigma, half);
    let size = 2 * half + 1;
    let mut w = Vec::with_capacity(size * size);
    for gy in &g {
        for gx in &g {
            w.push(gy * gx);
        }
    }
    Kernel { half, weights: w }
}

/// Normalised 1-D Gaussian taps `[-half, half]`.
pub fn gaussian_1d(sigma: f64, half: usize) -> Vec<f32> {
    let taps: Vec<f64> = (-(half as isize)..=half as isize)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = taps.iter().sum();
    taps.iter().map(|&t| (t / sum) as f32).collect()
}

/// Karaali & Jung's Gaussian σ → disk radius r table (DESIGN.md §1).
const SIGMA_TO_RADIUS: [(f64, f64); 23] = [
    (0.300, 0.50),
    (0.500, 0.75),
    (0.650, 1.00),
    (0.775, 1.25),
    (0.875, 1.50),
    (0.975, 1.75),
    (1.125, 2.00),
    (1.275, 2.25),
    (1.375, 2.50),
    (1.525, 2.75),
    (1.650, 3.00),
    (1.800, 3.25),
    (1.925, 3.50),
    (2.050, 3.75),
    (2.200, 4.00),
    (2.325, 4.25),
    (2.450, 4.50),
    (2.600, 4.75),
    (2.725, 5.00),
    (2.875, 5.25),
    (3.000, 5.50),
    (3.150, 5.75),
    (3.275, 6.00),
];

/// Gaussian σ → disk radius r, piecewise-linear in the table, clamped at its ends.
pub fn sigma_to_radius(sigma: f64) -> f64 {
    interpolate(&SIGMA_TO_RADIUS, sigma, false)
}

/// Disk radius r → Gaussian σ, the inverse of [`sigma_to_radius`].
pub fn radius_to_sigma(r: f64) -> f64 {
    interpolate(&SIGMA_TO_RADIUS, r, true)
}

fn interpolate(table: &[(f64, f64)], v: f64, inverse: bool) -> f64 {
    let key = |p: &(f64, f64)| if inverse { p.1 } else { p.0 };
    let val = |p: &(f64, f64)| if inverse { p.0 } else { p.1 };
    if v.is_nan() {
        return val(&table[0]);
    }
    if v <= key(&table[0]) {
        return val(&table[0]);
    }
    for w in table.windows(2) {
        let (k0, k1) = (key(&w[0]), key(&w[1]));
        if v <= k1 {
            let t = (v - k0) / (k1 - k0);
            return val(&w[0]) + t * (val(&w[1]) - val(&w[0]));
        }
    }
    val(table.last().unwrap())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_sums_to_one_for_many_radii() {
        for i in 0..=60 {
            let r = 0.5 + i as f64 * 0.1;
            let k = disk_kernel(r);
            let s: f64 = k.weights.iter().map(|&w| w as f64).sum();
            assert!((s - 1.0).abs() < 1e-5, "r={r}: sum {s}");
            assert_eq!(k.size(), 2 * disk_half_width(r) + 1);
        }
    }

    #[test]
    fn half_a_pixel_is_a_delta() {
        assert_eq!(disk_kernel(0.5).weights, vec![1.0]);
        assert_eq!(disk_kernel(0.3).weights, vec![1.0]);
    }

    #[test]
    fn disk_matches_fspecial_values() {
        // fspecial('disk', 1) in MATLAB: corners 0.0251, edges 0.1453, centre 0.3183 (= 1/π).
        let k = disk_kernel(1.0);
        assert!(
            (k.at(0, 0) - std::f32::consts::FRAC_1_PI).abs() < 2e-4,
            "{}",
            k.at(0, 0)
        );
        assert!((k.at(1, 0) - 0.1453).abs() < 2e-4, "{}", k.at(1, 0));
        assert!((k.at(1, 1) - 0.0251).abs() < 2e-4, "{}", k.at(1, 1));
    }

    #[test]
    fn unnormalised_area_is_circle_area() {
        // Sum of exact pixel areas equals π r² when the kernel support contains the disk.
        for &r in &[1.3, 2.0, 3.7, 6.0] {
            let half = disk_half_width(r) as f64 + 1.0;
            let mut a = 0.0;
            let n = half as isize;
            for y in -n..=n {
                for x in -n..=n {
                    a += square_circle_area(
                        x as f64 - 0.5,
                        x as f64 + 0.5,
                        y as f64 - 0.5,
                        y as f64 + 0.5,
                        r,
                    );
                }
            }
            assert!(
                (a - std::f64::consts::PI * r * r).abs() < 1e-9,
                "r={r}: {a}"
            );
        }
    }

    #[test]
    fn sigma_radius_table_interpolates_and_clamps() {
        assert!((sigma_to_radius(1.125) - 2.0).abs() < 1e-12);
        assert!((sigma_to_radius(1.2) - 2.125).abs() < 1e-9);
        assert_eq!(sigma_to_radius(0.0), 0.5);
        assert_eq!(sigma_to_radius(10.0), 6.0);
        for i in 0..100 {
            let r = 0.5 + i as f64 * 0.055;
            assert!((sigma_to_radius(radius_to_sigma(r)) - r).abs() < 1e-9);
        }
    }

    #[test]
    fn gaussian_sums_to_one() {
        let k = gaussian_kernel(1.5);
        let s: f32 = k.weights.iter().sum();
        assert!((s - 1.0).abs() < 1e-5);
    }
}

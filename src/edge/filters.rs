//! Separable Gaussian-derivative filtering with mirror boundaries: the gradients every
//! edge-based estimator measures.

use crate::plane::Plane;

/// Sampled 1-D Gaussian of order 0, 1 or 2 at scale `sigma`, taps `[-half, half]`.
/// Each is normalised to the moment it measures, so the discrete filter is exact on the
/// polynomial it should see: Σ g = 1, Σ −x·g′ = 1 (slope of a ramp), Σ x²/2 · g″ = 1.
pub fn gaussian_taps(sigma: f64, order: u8) -> Vec<f32> {
    let half = (4.0 * sigma).ceil().max(1.0) as isize;
    let base: Vec<(f64, f64)> = (-half..=half)
        .map(|i| {
            let x = i as f64;
            (x, (-x * x / (2.0 * sigma * sigma)).exp())
        })
        .collect();
    let (raw, norm): (Vec<f64>, f64) = match order {
        0 => {
            let t: Vec<f64> = base.iter().map(|&(_, g)| g).collect();
            let n = t.iter().sum();
            (t, n)
        }
        1 => {
            let t: Vec<f64> = base.iter().map(|&(x, g)| -x * g).collect();
            // Convolving the ramp x gives −Σ_j j·t_j (see `convolve_1d`): make it +1.
            let n = base.iter().zip(&t).map(|(&(x, _), v)| -x * v).sum::<f64>();
            (t, n)
        }
        _ => {
            let t: Vec<f64> = base
                .iter()
                .map(|&(x, g)| (x * x / (sigma * sigma) - 1.0) * g)
                .collect();
            // Remove the DC response first (a constant must give 0), then fix the scale.
            let mean = t.iter().sum::<f64>() / t.len() as f64;
            let t: Vec<f64> = t.iter().map(|v| v - mean).collect();
            let n = base
                .iter()
                .zip(&t)
                .map(|(&(x, _), v)| x * x / 2.0 * v)
                .sum::<f64>();
            (t, n)
        }
    };
    raw.iter().map(|v| (v / norm) as f32).collect()
}

/// Convolution `out[i] = Σ_k taps[k] · in[i − (k − half)]` along rows (`horizontal`) or
/// columns, mirror boundary.
pub fn convolve_1d(src: &Plane, taps: &[f32], horizontal: bool) -> Plane {
    let half = (taps.len() / 2) as isize;
    let (w, h) = (src.width, src.height);
    let mut out = Plane::new(w, h);
    if horizontal {
        let mut line = vec![0f32; w + 2 * half as usize];
        for y in 0..h {
            for (i, v) in line.iter_mut().enumerate() {
                *v = src.data[y * w + crate::plane::mirror_index(i as isize - half, w)];
            }
            let row = out.row_mut(y);
            // in[x − (k − half)] sits at line[x + half − (k − half)] = line[x + 2·half − k].
            // Blocks of 16 outputs, tap by tap: the same sums in the same order, vectorised
            // across x instead of one scalar chain per output.
            const BLOCK: usize = 16;
            let mut x0 = 0;
            while x0 + BLOCK <= w {
                let mut sums = [0f32; BLOCK];
                for (k, &t) in taps.iter().enumerate() {
                    let src: &[f32; BLOCK] = line[x0 + 2 * half as usize - k..][..BLOCK]
                        .try_into()
                        .expect("a block");
                    for (s, &v) in sums.iter_mut().zip(src) {
                        *s += t * v;
                    }
                }
                row[x0..x0 + BLOCK].copy_from_slice(&sums);
                x0 += BLOCK;
            }
            for (x, o) in row.iter_mut().enumerate().skip(x0) {
                let mut s = 0f32;
                for (k, &t) in taps.iter().enumerate() {
                    s += t * line[x + 2 * half as usize - k];
                }
                *o = s;
            }
        }
    } else {
        for y in 0..h {
            let out_row = y * w;
            for (k, &t) in taps.iter().enumerate() {
                let sy = crate::plane::mirror_index(y as isize - (k as isize - half), h);
                let src_row = &src.data[sy * w..sy * w + w];
                for (o, &v) in out.data[out_row..out_row + w].iter_mut().zip(src_row) {
                    *o += t * v;
                }
            }
        }
    }
    out
}

/// Separable filtering: `x_taps` along rows, then `y_taps` along columns.
pub fn separable(src: &Plane, x_taps: &[f32], y_taps: &[f32]) -> Plane {
    convolve_1d(&convolve_1d(src, x_taps, true), y_taps, false)
}

/// First Gaussian derivatives (∂x, ∂y) at scale `sigma`.
pub struct Gradient {
    pub dx: Plane,
    pub dy: Plane,
}

impl Gradient {
    pub fn new(image: &Plane, sigma: f64) -> Self {
        let g0 = gaussian_taps(sigma, 0);
        let g1 = gaussian_taps(sigma, 1);
        // Smooth along y once, reuse it for ∂x; smooth along x once for ∂y.
        let smooth_y = convolve_1d(image, &g0, false);
        let smooth_x = convolve_1d(image, &g0, true);
        Gradient {
            dx: convolve_1d(&smooth_y, &g1, true),
            dy: convolve_1d(&smooth_x, &g1, false),
        }
    }

    pub fn magnitude(&self) -> Plane {
        Plane::from_vec(
            self.dx.width,
            self.dx.height,
            self.dx
                .data
                .iter()
                .zip(&self.dy.data)
                .map(|(a, b)| (a * a + b * b).sqrt())
                .collect(),
        )
    }
}

/// Second Gaussian derivatives (∂xx, ∂xy, ∂yy) at scale `sigma`.
pub struct Hessian {
    pub dxx: Plane,
    pub dxy: Plane,
    pub dyy: Plane,
}

impl Hessian {
    pub fn new(image: &Plane, sigma: f64) -> Self {
        let g0 = gaussian_taps(sigma, 0);
        let g1 = gaussian_taps(sigma, 1);
        let g2 = gaussian_taps(sigma, 2);
        Hessian {
            dxx: separable(image, &g2, &g0),
            dxy: separable(image, &g1, &g1),
            dyy: separable(image, &g0, &g2),
        }
    }
}

/// Bilinear sample of `p` at real coordinates, clamped to the plane.
pub fn bilinear(p: &Plane, x: f32, y: f32) -> f32 {
    let xf = x.clamp(0.0, (p.width - 1) as f32);
    let yf = y.clamp(0.0, (p.height - 1) as f32);
    let (x0, y0) = (xf.floor() as usize, yf.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(p.width - 1), (y0 + 1).min(p.height - 1));
    let (tx, ty) = (xf - x0 as f32, yf - y0 as f32);
    let top = p.get(x0, y0) * (1.0 - tx) + p.get(x1, y0) * tx;
    let bottom = p.get(x0, y1) * (1.0 - tx) + p.get(x1, y1) * tx;
    top * (1.0 - ty) + bottom * ty
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_convolution_equals_the_textbook_sum_in_blocks_and_tail() {
        // 37 columns: two blocks of 16 and a tail of 5, with mirrored borders.
        let img = Plane::from_fn(37, 4, |x, y| ((x * 13 + y * 7) % 17) as f32 / 17.0);
        let taps = [0.1f32, -0.25, 0.5, 0.3, -0.05];
        let out = convolve_1d(&img, &taps, true);
        for y in 0..4 {
            for x in 0..37 {
                let mut want = 0f32;
                for (k, &t) in taps.iter().enumerate() {
                    let sx = crate::plane::mirror_index(x as isize - (k as isize - 2), 37);
                    want += t * img.get(sx, y);
                }
                assert_eq!(out.get(x, y), want, "({x}, {y})");
            }
        }
    }

    #[test]
    fn derivative_filters_are_exact_on_polynomials() {
        let ramp = Plane::from_fn(40, 30, |x, y| 0.01 * x as f32 + 0.02 * y as f32);
        let g = Gradient::new(&ramp, 1.5);
        assert!(
            (g.dx.get(20, 15) - 0.01).abs() < 1e-5,
            "{}",
            g.dx.get(20, 15)
        );
        assert!(
            (g.dy.get(20, 15) - 0.02).abs() < 1e-5,
            "{}",
            g.dy.get(20, 15)
        );
        let quad = Plane::from_fn(40, 30, |x, _| 0.003 * (x as f32 - 20.0).powi(2));
        let hs = Hessian::new(&quad, 1.0);
        assert!(
            (hs.dxx.get(20, 15) - 0.006).abs() < 1e-5,
            "{}",
            hs.dxx.get(20, 15)
        );
        assert!(hs.dyy.get(20, 15).abs() < 1e-6);
        let flat = Plane::filled(16, 16, 0.7);
        let hf = Hessian::new(&flat, 1.0);
        assert!(hf.dxx.data.iter().all(|v| v.abs() < 1e-5));
    }
}

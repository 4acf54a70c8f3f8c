//! TV-L1 structure–texture decomposition: u = argmin TV(u) + λ‖u − f‖₁, by the
//! Chambolle–Pock primal–dual algorithm with a fixed number of iterations (deterministic
//! and of fixed cost). TV-L1 removes features narrower than about 2/λ pixels and keeps
//! larger ones with their contrast — and a blurred edge costs no more total variation than
//! a sharp one, so edge blur survives in u while fine texture does not.

use crate::plane::Plane;

/// The structure component u of `image`.
pub fn structure_component(image: &Plane, lambda: f64, iterations: usize) -> Plane {
    crate::simd::dispatch(|| structure_kernel(image, lambda, iterations))
}

/// Row by row with the boundary cases outside the loops, so every loop vectorises; the
/// arithmetic per pixel is the textbook one, in the same order.
#[inline(always)]
fn structure_kernel(image: &Plane, lambda: f64, iterations: usize) -> Plane {
    let (w, h) = (image.width, image.height);
    let n = w * h;
    let f = &image.data;
    let mut u = f.clone();
    let mut u_bar = f.clone();
    let mut px = vec![0f32; n];
    let mut py = vec![0f32; n];
    if n == 0 {
        return Plane::from_vec(w, h, u);
    }
    // τσ‖∇‖² ≤ 1 with ‖∇‖² ≤ 8.
    let tau = 0.35f32;
    let sigma = 0.35f32;
    let shrink = tau * lambda as f32;
    let (mut gx, mut gy, mut div) = (vec![0f32; w], vec![0f32; w], vec![0f32; w]);
    for _ in 0..iterations {
        // Dual ascent on p, then projection onto |p| ≤ 1 (forward differences, Neumann).
        for y in 0..h {
            let row = &u_bar[y * w..][..w];
            for x in 0..w - 1 {
                gx[x] = row[x + 1] - row[x];
            }
            gx[w - 1] = 0.0;
            if y + 1 < h {
                let next = &u_bar[(y + 1) * w..][..w];
                for x in 0..w {
                    gy[x] = next[x] - row[x];
                }
            } else {
                gy.iter_mut().for_each(|g| *g = 0.0);
            }
            let pxr = &mut px[y * w..][..w];
            let pyr = &mut py[y * w..][..w];
            for x in 0..w {
                let (qx, qy) = (pxr[x] + sigma * gx[x], pyr[x] + sigma * gy[x]);
                let norm = (qx * qx + qy * qy).sqrt().max(1.0);
                pxr[x] = qx / norm;
                pyr[x] = qy / norm;
            }
        }
        // Primal descent with div p = −∇ᵀp, then the L1 prox (shrink towards f).
        for y in 0..h {
            let pxr = &px[y * w..][..w];
            // The x part: p_x at x (zero in the last column) minus p_x at x − 1.
            for x in 0..w {
                let here = if x + 1 < w { pxr[x] } else { 0.0 };
                let left = if x > 0 { pxr[x - 1] } else { 0.0 };
                div[x] = here - left;
            }
            let pyr = &py[y * w..][..w];
            let zeros;
            let (here, above): (&[f32], &[f32]) = match (y + 1 < h, y > 0) {
                (true, true) => (pyr, &py[(y - 1) * w..][..w]),
                (true, false) => {
                    zeros = vec![0f32; w];
                    (pyr, &zeros)
                }
                (false, true) => {
                    zeros = vec![0f32; w];
                    (&zeros, &py[(y - 1) * w..][..w])
                }
                (false, false) => {
                    zeros = vec![0f32; w];
                    (&zeros, &zeros)
                }
            };
            let ur = &mut u[y * w..][..w];
            let ubr = &mut u_bar[y * w..][..w];
            let fr = &f[y * w..][..w];
            for x in 0..w {
                let d = div[x] + (here[x] - above[x]);
                let old = ur[x];
                let v = old + tau * d - fr[x];
                let new = fr[x] + v.signum() * (v.abs() - shrink).max(0.0);
                ur[x] = new;
                ubr[x] = 2.0 * new - old;
            }
        }
    }
    Plane::from_vec(w, h, u)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-pixel textbook loop the row kernel replaced.
    fn reference(image: &Plane, lambda: f64, iterations: usize) -> Plane {
        let (w, h) = (image.width, image.height);
        let f = &image.data;
        let (mut u, mut u_bar) = (f.clone(), f.clone());
        let (mut px, mut py) = (vec![0f32; w * h], vec![0f32; w * h]);
        let (tau, sigma) = (0.35f32, 0.35f32);
        let shrink = tau * lambda as f32;
        for _ in 0..iterations {
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let gx = if x + 1 < w {
                        u_bar[i + 1] - u_bar[i]
                    } else {
                        0.0
                    };
                    let gy = if y + 1 < h {
                        u_bar[i + w] - u_bar[i]
                    } else {
                        0.0
                    };
                    let (qx, qy) = (px[i] + sigma * gx, py[i] + sigma * gy);
                    let norm = (qx * qx + qy * qy).sqrt().max(1.0);
                    px[i] = qx / norm;
                    py[i] = qy / norm;
                }
            }
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let mut div = 0.0;
                    div +=
                        if x + 1 < w { px[i] } else { 0.0 } - if x > 0 { px[i - 1] } else { 0.0 };
                    div +=
                        if y + 1 < h { py[i] } else { 0.0 } - if y > 0 { py[i - w] } else { 0.0 };
                    let old = u[i];
                    let v = old + tau * div - f[i];
                    let new = f[i] + v.signum() * (v.abs() - shrink).max(0.0);
                    u[i] = new;
                    u_bar[i] = 2.0 * new - old;
                }
            }
        }
        Plane::from_vec(w, h, u)
    }

    #[test]
    fn the_row_kernel_gives_the_textbook_loop_bit_for_bit() {
        for &(w, h) in &[(1, 1), (1, 7), (6, 1), (2, 2), (37, 23)] {
            let img = Plane::from_fn(w, h, |x, y| {
                (((x * 31 + y * 17) % 13) as f32 / 13.0) + 0.1 * (x as f32 * 0.7).sin()
            });
            assert_eq!(
                structure_component(&img, 0.7, 25),
                reference(&img, 0.7, 25),
                "{w}x{h}"
            );
        }
    }

    #[test]
    fn removes_fine_texture_and_keeps_a_large_step() {
        let (w, h) = (48, 48);
        let base = |x: usize| if x < 24 { 0.2f32 } else { 0.8 };
        // One-pixel checkerboard texture of amplitude 0.05 on a step.
        let img = Plane::from_fn(w, h, |x, y| {
            base(x) + if (x + y) % 2 == 0 { 0.05 } else { -0.05 }
        });
        let u = structure_component(&img, 0.7, 150);
        // L1 fidelity ties between the two texture levels, so u may sit anywhere between
        // them: test flatness on each side and the contrast of the step.
        for (x0, x1) in [(4, 20), (28, 44)] {
            let (lo, hi) = (4..h - 4)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .fold((f32::MAX, f32::MIN), |(lo, hi), (x, y)| {
                    (lo.min(u.get(x, y)), hi.max(u.get(x, y)))
                });
            assert!(hi - lo < 0.01, "texture left in [{x0}, {x1}): {}", hi - lo);
        }
        let contrast = u.get(38, 24) - u.get(10, 24);
        assert!((0.45..=0.7).contains(&contrast), "step contrast {contrast}");
        let flat = structure_component(&Plane::filled(5, 3, 0.4), 0.7, 20);
        assert!(flat.data.iter().all(|&v| (v - 0.4).abs() < 1e-6));
    }
}

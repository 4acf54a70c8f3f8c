//! Canny edge detection on Gaussian-derivative gradients: non-maximum suppression along the
//! gradient direction, then hysteresis between a high threshold (a fraction of the largest
//! gradient, DESIGN.md §4) and a low one (a fraction of the high).

use super::filters::{bilinear, Gradient};
use crate::plane::Plane;

/// Gradient magnitudes below this are never edges, so a constant image (max gradient 0, or
/// only rounding noise) has none.
const MIN_EDGE_GRADIENT: f32 = 1e-4;

/// Edge mask (row-major, true at edge pixels) from `gradient`, with the high threshold
/// `high_fraction` × max |∇| and the low one `low_ratio` × high; where `floor` is given, no
/// pixel whose magnitude is below it there is an edge (the image noise's, [`super::noise`]).
pub fn canny(
    gradient: &Gradient,
    high_fraction: f64,
    low_ratio: f64,
    floor: Option<&Plane>,
) -> Vec<bool> {
    let mag = gradient.magnitude();
    let (w, h) = (mag.width, mag.height);
    let max = mag.data.iter().copied().fold(0f32, f32::max);
    let high = (high_fraction as f32 * max).max(MIN_EDGE_GRADIENT);
    let low = (low_ratio as f32 * high).max(MIN_EDGE_GRADIENT);
    let mut thin = non_maximum_suppression(&mag, gradient, low);
    if let Some(floor) = floor {
        for ((t, &m), &f) in thin.iter_mut().zip(&mag.data).zip(&floor.data) {
            *t &= m >= f;
        }
    }

    // Hysteresis: flood from the strong pixels through 8-connected weak ones.
    let mut edge = vec![false; w * h];
    let mut stack: Vec<usize> = (0..w * h)
        .filter(|&p| thin[p] && mag.data[p] >= high)
        .collect();
    for &p in &stack {
        edge[p] = true;
    }
    while let Some(p) = stack.pop() {
        let (x, y) = ((p % w) as isize, (p / w) as isize);
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (qx, qy) = (x + dx, y + dy);
                if qx < 0 || qy < 0 || qx >= w as isize || qy >= h as isize {
                    continue;
                }
                let q = qy as usize * w + qx as usize;
                if thin[q] && !edge[q] {
                    edge[q] = true;
                    stack.push(q);
                }
            }
        }
    }
    edge
}

/// Pixels whose magnitude is ≥ `low` and a local maximum along the gradient direction
/// (compared with the bilinearly interpolated magnitude one pixel either side).
fn non_maximum_suppression(mag: &Plane, g: &Gradient, low: f32) -> Vec<bool> {
    let (w, h) = (mag.width, mag.height);
    let mut keep = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let m = mag.data[p];
            if m < low {
                continue;
            }
            let (nx, ny) = (g.dx.data[p] / m, g.dy.data[p] / m);
            let (fx, fy) = (x as f32, y as f32);
            let ahead = bilinear(mag, fx + nx, fy + ny);
            let behind = bilinear(mag, fx - nx, fy - ny);
            // ≥ on one side, > on the other: a plateau of two equal pixels keeps one.
            keep[p] = m >= ahead && m > behind;
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vertical_step_gives_one_thin_edge_column_and_a_flat_image_none() {
        let (w, h) = (32, 20);
        let step = Plane::from_fn(w, h, |x, _| if x < 16 { 0.2 } else { 0.8 });
        let edges = canny(&Gradient::new(&step, 1.0), 0.1, 0.4, None);
        for y in 2..h - 2 {
            let cols: Vec<usize> = (0..w).filter(|&x| edges[y * w + x]).collect();
            assert_eq!(cols.len(), 1, "row {y}: {cols:?}");
            assert!(cols[0] == 15 || cols[0] == 16);
        }
        let flat = Plane::filled(w, h, 0.4);
        assert!(!canny(&Gradient::new(&flat, 1.0), 0.1, 0.4, None)
            .iter()
            .any(|&e| e));
    }
}

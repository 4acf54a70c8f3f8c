//! The assembly form of a pixel-grid operator: per pixel, its couplings to the pixels within
//! `radius` (the matting Laplacian is built this way, then handed to the solver as a
//! [`GridOperator`]).

use super::grid::GridOperator;
use super::sparse::Csr;

/// A symmetric operator on a `width × height` grid: pixel p couples to p + o for offsets o in
/// `[-radius, radius]²` (used to assemble the matting Laplacian).
#[derive(Clone, Debug)]
pub struct Stencil {
    pub width: usize,
    pub height: usize,
    pub radius: usize,
    /// `coeffs[(y * width + x) * taps + k]` = A(p, p + offset_k); zero where p + offset_k
    /// lies outside the grid.
    pub coeffs: Vec<f64>,
}

impl Stencil {
    pub fn new(width: usize, height: usize, radius: usize) -> Self {
        let taps = (2 * radius + 1).pow(2);
        Stencil {
            width,
            height,
            radius,
            coeffs: vec![0.0; width * height * taps],
        }
    }

    pub fn taps(&self) -> usize {
        (2 * self.radius + 1).pow(2)
    }

    /// Index of the centre tap (the diagonal entry).
    pub fn centre_tap(&self) -> usize {
        self.taps() / 2
    }

    /// Tap index of offset (dx, dy).
    #[inline]
    pub fn tap(&self, dx: isize, dy: isize) -> usize {
        let s = 2 * self.radius as isize + 1;
        ((dy + self.radius as isize) * s + dx + self.radius as isize) as usize
    }

    /// Add `value` to A(p, p) for interior pixel index `p = y * width + x`.
    pub fn add_diagonal(&mut self, p: usize, value: f64) {
        let taps = self.taps();
        let c = self.centre_tap();
        self.coeffs[p * taps + c] += value;
    }

    /// out = A x over unpadded pixel vectors (a plain reference form; the solver works on
    /// [`GridOperator`]).
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        self.to_grid().apply_unpadded(x, out)
    }

    /// The operator as padded coefficient planes.
    pub fn to_grid(&self) -> GridOperator<f64> {
        let (w, h) = (self.width, self.height);
        let taps = self.taps();
        let mut g = GridOperator::new(w, h, 1, self.radius);
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                for t in 0..taps {
                    let (dx, dy) = g.offset(t);
                    let (qx, qy) = (x as isize + dx, y as isize + dy);
                    if qx >= 0 && qy >= 0 && qx < w as isize && qy < h as isize {
                        g.add(t, 0, 0, x, y, self.coeffs[p * taps + t]);
                    }
                }
            }
        }
        g
    }

    /// The operator as a CSR matrix over pixels `y * width + x` (unpadded).
    pub fn to_csr(&self) -> Csr {
        let n = self.width * self.height;
        let taps = self.taps();
        let r = self.radius as isize;
        let mut m = Csr {
            n,
            row_ptr: Vec::with_capacity(n + 1),
            cols: Vec::with_capacity(n * taps),
            vals: Vec::with_capacity(n * taps),
        };
        m.row_ptr.push(0);
        for y in 0..self.height {
            for x in 0..self.width {
                let p = y * self.width + x;
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (qx, qy) = (x as isize + dx, y as isize + dy);
                        if qx < 0
                            || qy < 0
                            || qx >= self.width as isize
                            || qy >= self.height as isize
                        {
                            continue;
                        }
                        let v = self.coeffs[p * taps + self.tap(dx, dy)];
                        if v != 0.0 || (dx == 0 && dy == 0) {
                            m.cols.push(qy as usize * self.width + qx as usize);
                            m.vals.push(v);
                        }
                    }
                }
                m.row_ptr.push(m.cols.len());
            }
        }
        m
    }
}

//! Spatially varying disk blur by gathering (SPEC §6): y[n] = Σ_m h_{r(n)}[m] x[n − m], each
//! output pixel blurred with the disk of its own radius, mirror padding at the borders.

use std::sync::OnceLock;

use rayon::prelude::*;

use crate::plane::Plane;
use crate::psf::{disk_kernel, Kernel};

/// Smallest and largest defocus radius of the synthetic set (pixels).
pub const R_MIN: f32 = 0.5;
pub const R_MAX: f32 = 6.0;
/// Radius quantum: maps are quantised to it so that only ~111 kernels are ever built.
pub const RADIUS_QUANTUM: f32 = 0.05;

/// Disk kernels for every quantised radius in `[r_min, r_max]`, built once.
#[derive(Clone, Debug)]
pub struct DiskBank {
    r_min: f32,
    quantum: f32,
    kernels: Vec<Kernel>,
}

impl DiskBank {
    pub fn new(r_min: f32, r_max: f32, quantum: f32) -> DiskBank {
        assert!(quantum > 0.0 && r_max >= r_min);
        let steps = ((r_max - r_min) / quantum).round() as usize;
        let kernels = (0..=steps)
            .map(|q| disk_kernel(grid_radius(r_min, quantum, q) as f64))
            .collect();
        DiskBank {
            r_min,
            quantum,
            kernels,
        }
    }

    /// The bank of the synthetic set: [0.5, 6] in steps of 0.05 (111 kernels), shared.
    pub fn standard() -> &'static DiskBank {
        static BANK: OnceLock<DiskBank> = OnceLock::new();
        BANK.get_or_init(|| DiskBank::new(R_MIN, R_MAX, RADIUS_QUANTUM))
    }

    pub fn len(&self) -> usize {
        self.kernels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.kernels.is_empty()
    }

    /// Index of the kernel nearest to `r` (clamped to the bank's range).
    pub fn index(&self, r: f32) -> usize {
        let q = ((r - self.r_min) / self.quantum).round();
        (q.max(0.0) as usize).min(self.kernels.len() - 1)
    }

    /// `r` rounded to the bank's grid and clamped to its range.
    pub fn quantise(&self, r: f32) -> f32 {
        grid_radius(self.r_min, self.quantum, self.index(r))
    }

    pub fn kernel(&self, r: f32) -> &Kernel {
        &self.kernels[self.index(r)]
    }

    /// Largest kernel half-width, i.e. the padding the gather needs.
    pub fn max_half(&self) -> usize {
        self.kernels.iter().map(|k| k.half).max().unwrap_or(0)
    }
}

/// Radius of grid point `q`, computed in f64 so that stored maps hold tidy values (0.55, not
/// 0.54999995 + drift).
fn grid_radius(r_min: f32, quantum: f32, q: usize) -> f32 {
    (r_min as f64 + q as f64 * quantum as f64) as f32
}

/// Blur `image` with the per-pixel disk radius `radius` (same size), gathering: every output
/// pixel is the weighted mean of its neighbourhood under its own kernel. Radii are rounded to
/// the bank's grid.
pub fn gather_blur(image: &Plane, radius: &Plane, bank: &DiskBank) -> Plane {
    assert!(
        image.same_size(radius),
        "image and radius map differ in size"
    );
    let pad = bank.max_half();
    let (w, h) = (image.width, image.height);
    let pw = w + 2 * pad;
    // Mirror-pad once, so the inner loop indexes without branches.
    let padded = Plane::from_fn(pw, h + 2 * pad, |x, y| {
        image.get_mirror(x as isize - pad as isize, y as isize - pad as isize)
    });
    let mut out = Plane::new(w, h);
    out.data
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            for (x, px) in row.iter_mut().enumerate() {
                let k = bank.kernel(radius.get(x, y));
                let kh = k.half as isize;
                let size = k.size();
                let mut acc = 0f32;
                for dy in -kh..=kh {
                    // Source row y − dy, columns x − dx for dx = −kh … kh.
                    let sy = (y as isize + pad as isize - dy) as usize;
                    let krow = &k.weights[(dy + kh) as usize * size..][..size];
                    let base = sy * pw + x + pad;
                    for (i, &wgt) in krow.iter().enumerate() {
                        let dx = i as isize - kh;
                        acc += wgt * padded.data[(base as isize - dx) as usize];
                    }
                }
                *px = acc;
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_image(w: usize, h: usize) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            (((x * 7 + y * 13) % 17) as f32 / 17.0) * 0.8 + if x > w / 2 { 0.1 } else { 0.0 }
        })
    }

    /// Plain convolution with mirror padding, written independently of the gather.
    fn convolve(image: &Plane, k: &Kernel) -> Plane {
        let kh = k.half as isize;
        Plane::from_fn(image.width, image.height, |x, y| {
            let mut s = 0f64;
            for dy in -kh..=kh {
                for dx in -kh..=kh {
                    s += k.at(dx, dy) as f64
                        * image.get_mirror(x as isize - dx, y as isize - dy) as f64;
                }
            }
            s as f32
        })
    }

    #[test]
    fn bank_covers_the_range_with_111_kernels() {
        let bank = DiskBank::standard();
        assert_eq!(bank.len(), 111);
        assert_eq!(bank.max_half(), 6);
        assert_eq!(bank.quantise(0.51), 0.5);
        assert_eq!(bank.quantise(2.024), 2.0);
        assert_eq!(bank.quantise(2.026), 2.05);
        assert_eq!(bank.quantise(9.0), 6.0);
        assert_eq!(bank.quantise(0.0), 0.5);
    }

    #[test]
    fn constant_map_equals_disk_convolution() {
        let img = test_image(23, 17);
        let bank = DiskBank::standard();
        for r in [0.5f32, 1.0, 2.35, 4.0, 6.0] {
            let map = Plane::filled(img.width, img.height, r);
            let got = gather_blur(&img, &map, bank);
            let want = convolve(&img, &disk_kernel(r as f64));
            for (a, b) in got.data.iter().zip(&want.data) {
                assert!((a - b).abs() < 1e-5, "r={r}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn half_pixel_radius_is_identity() {
        let img = test_image(9, 11);
        let got = gather_blur(&img, &Plane::filled(9, 11, 0.5), DiskBank::standard());
        assert_eq!(got, img);
    }

    #[test]
    fn each_pixel_uses_its_own_radius() {
        // Left half sharp, right half blurred: the left half must equal the input exactly.
        let img = test_image(30, 12);
        let map = Plane::from_fn(30, 12, |x, _| if x < 15 { 0.5 } else { 3.0 });
        let got = gather_blur(&img, &map, DiskBank::standard());
        let blurred = convolve(&img, &disk_kernel(3.0));
        for y in 0..12 {
            for x in 0..30 {
                let want = if x < 15 {
                    img.get(x, y)
                } else {
                    blurred.get(x, y)
                };
                assert!((got.get(x, y) - want).abs() < 1e-5);
            }
        }
    }
}

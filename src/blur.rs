//! The spatially varying disk blur B of a defocus map (per-pixel GATHER, DESIGN.md §6) and its
//! exact adjoint Bᵀ (SCATTER): the synthetic dataset blurs with B ([`gather_blur`]), and
//! deblurring ([`crate::apps::deblur`]) inverts it — one operator, so the deconvolution
//! model is exactly the one the data was made with.
//!
//! `(Bx)[n] = Σ_d h_{r(n)}[d] · x[mirror(n + d)]`: every output pixel averages its input
//! neighbourhood with the disk of *its own* radius (the disk is symmetric, so `n + d` and
//! `n − d` give the same sum). Bᵀ spreads every `y[n]` over the same neighbourhood with the same
//! weights; mirror extension is handled by padding (B) and folding the padding back (Bᵀ), which
//! are adjoint to each other, so ⟨Bx, y⟩ = ⟨x, Bᵀy⟩ holds to rounding.
//!
//! Both operators work on `[f32; C]` pixels so the colour channels of an image share one pass
//! over the kernels (B is the same for every channel).

use rayon::prelude::*;

use crate::error::{DmeError, Result};
use crate::plane::{mirror_index, Plane};
use crate::psf;

/// Radii are rounded to this step so kernels can be cached (the synthetic dataset's step).
pub const RADIUS_STEP: f64 = 0.05;
/// Radii below this are a 1×1 delta (DESIGN.md §1: r = 0.5 is no blur).
pub const MIN_RADIUS: f64 = 0.5;
/// Radii are clamped to the top of the estimator's range (DESIGN.md §1), so a stray value cannot make huge kernels.
pub const MAX_RADIUS: f64 = 6.0;

/// Round a map value to the cached radius grid, clamped to [`MIN_RADIUS`, `MAX_RADIUS`].
pub fn quantise_radius(r: f32) -> f64 {
    quantise_radius_to(r, MAX_RADIUS)
}

/// Round a map value to the cached radius grid, clamped to [`MIN_RADIUS`, `max`].
pub fn quantise_radius_to(r: f32, max: f64) -> f64 {
    let r = (r as f64).clamp(MIN_RADIUS, max);
    (r / RADIUS_STEP).round() * RADIUS_STEP
}

/// `B x`: blur `image` with the per-pixel disk radius of `map` (same size; radii rounded to
/// the grid of [`quantise_radius`]), mirror extension at the borders.
pub fn gather_blur(image: &Plane, map: &Plane) -> Result<Plane> {
    gather_blur_up_to(image, map, MAX_RADIUS)
}

/// [`gather_blur`] with radii up to `max` px (large-scale test sets).
pub fn gather_blur_up_to(image: &Plane, map: &Plane, max: f64) -> Result<Plane> {
    check_map_size(map, image)?;
    Ok(SpatialBlur::up_to(map, max)?.blur(image))
}

/// Refuse a map with a NaN or infinite radius, naming the first such pixel.
pub fn check_map_finite(map: &Plane) -> Result<()> {
    match map.data.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(DmeError::Other(format!(
            "defocus map value at ({}, {}) is {} (must be a finite radius)",
            i % map.width,
            i / map.width,
            map.data[i]
        ))),
        None => Ok(()),
    }
}

/// A defocus map must have its image's size.
pub fn check_map_size(map: &Plane, image: &Plane) -> Result<()> {
    if map.same_size(image) {
        return Ok(());
    }
    Err(DmeError::ImageSize {
        width: image.width,
        height: image.height,
        message: format!(
            "the defocus map is {}×{}: it must have the image's size",
            map.width, map.height
        ),
    })
}

/// One row of a disk kernel with its zero corners cut off: taps `dx0 .. dx0 + len` of row `dy`.
#[derive(Clone, Debug)]
struct Span {
    dy: isize,
    dx0: isize,
    /// Offset of the span's first weight in [`SpanKernel::weights`].
    start: usize,
    len: usize,
}

/// A disk kernel stored as its non-zero row spans (the corners of a disk's square are zero).
#[derive(Clone, Debug)]
struct SpanKernel {
    spans: Vec<Span>,
    weights: Vec<f32>,
}

impl SpanKernel {
    fn disk(r: f64) -> SpanKernel {
        let k = psf::disk_kernel(r);
        let half = k.half as isize;
        let mut spans = Vec::new();
        let mut weights = Vec::new();
        for dy in -half..=half {
            let row: Vec<f32> = (-half..=half).map(|dx| k.at(dx, dy)).collect();
            let Some(first) = row.iter().position(|&w| w != 0.0) else {
                continue;
            };
            let last = row.iter().rposition(|&w| w != 0.0).unwrap();
            spans.push(Span {
                dy,
                dx0: first as isize - half,
                start: weights.len(),
                len: last - first + 1,
            });
            weights.extend_from_slice(&row[first..=last]);
        }
        SpanKernel { spans, weights }
    }

    fn half_width(&self) -> usize {
        self.spans
            .iter()
            .map(|s| s.dy.unsigned_abs().max(s.dx0.unsigned_abs()))
            .max()
            .unwrap_or(0)
    }
}

/// B and Bᵀ for one defocus map: the per-pixel kernel index and the cached kernels.
#[derive(Clone, Debug)]
pub struct SpatialBlur {
    width: usize,
    height: usize,
    /// Padding of the mirror-extended buffer: the largest kernel half-width in use.
    pad: usize,
    kernels: Vec<SpanKernel>,
    /// Index into `kernels` of every pixel, row-major.
    kernel_of: Vec<u16>,
}

impl SpatialBlur {
    /// Build the operator of `map` (radius in pixels per pixel). Non-finite values are an error.
    pub fn new(map: &Plane) -> Result<SpatialBlur> {
        Self::up_to(map, MAX_RADIUS)
    }

    /// [`SpatialBlur::new`] with radii clamped to `max` px instead of [`MAX_RADIUS`].
    pub fn up_to(map: &Plane, max: f64) -> Result<SpatialBlur> {
        if map.is_empty() {
            return Err(DmeError::ImageSize {
                width: map.width,
                height: map.height,
                message: "the defocus map has no pixels".into(),
            });
        }
        check_map_finite(map)?;
        // Grid index of every pixel; one kernel per index actually present.
        let steps: Vec<u16> = map
            .data
            .iter()
            .map(|&r| (quantise_radius_to(r, max) / RADIUS_STEP).round() as u16)
            .collect();
        let max_step = *steps.iter().max().unwrap() as usize;
        let mut slot = vec![u16::MAX; max_step + 1];
        let mut kernels = Vec::new();
        let mut kernel_of = Vec::with_capacity(steps.len());
        for &s in &steps {
            if slot[s as usize] == u16::MAX {
                slot[s as usize] = kernels.len() as u16;
                kernels.push(SpanKernel::disk(s as f64 * RADIUS_STEP));
            }
            kernel_of.push(slot[s as usize]);
        }
        let pad = kernels
            .iter()
            .map(SpanKernel::half_width)
            .max()
            .unwrap_or(0);
        Ok(SpatialBlur {
            width: map.width,
            height: map.height,
            pad,
            kernels,
            kernel_of,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// `B x` of one plane.
    pub fn blur(&self, x: &Plane) -> Plane {
        self.on_plane(x, |b, src, dst| b.gather(src, dst, &mut Vec::new()))
    }

    /// `Bᵀ y` of one plane.
    pub fn blur_adjoint(&self, y: &Plane) -> Plane {
        self.on_plane(y, |b, src, dst| b.scatter(src, dst, &mut Vec::new()))
    }

    /// Run a one-lane operator (`gather` or `scatter`) on a plane of this operator's size.
    fn on_plane(&self, x: &Plane, op: impl Fn(&Self, &[[f32; 1]], &mut [[f32; 1]])) -> Plane {
        assert!(x.width == self.width && x.height == self.height);
        let lanes: Vec<[f32; 1]> = x.data.iter().map(|&v| [v]).collect();
        let mut out = vec![[0.0f32; 1]; lanes.len()];
        op(self, &lanes, &mut out);
        Plane::from_vec(
            self.width,
            self.height,
            out.into_iter().map(|v| v[0]).collect(),
        )
    }

    fn padded_width(&self) -> usize {
        self.width + 2 * self.pad
    }

    /// Mirror source of every padded column and row.
    fn mirror_tables(&self) -> (Vec<usize>, Vec<usize>) {
        let p = self.pad as isize;
        let xs = (0..self.padded_width() as isize)
            .map(|i| mirror_index(i - p, self.width))
            .collect();
        let ys = (0..(self.height + 2 * self.pad) as isize)
            .map(|i| mirror_index(i - p, self.height))
            .collect();
        (xs, ys)
    }

    /// `out = B x`, pixels of `C` lanes; `padded` is scratch space reused across calls.
    pub(crate) fn gather<const C: usize>(
        &self,
        x: &[[f32; C]],
        out: &mut [[f32; C]],
        padded: &mut Vec<[f32; C]>,
    ) {
        let (w, pw) = (self.width, self.padded_width());
        let (xs, ys) = self.mirror_tables();
        padded.clear();
        for &sy in &ys {
            padded.extend(xs.iter().map(|&sx| x[sy * w + sx]));
        }
        let p = self.pad as isize;
        let padded = &padded[..];
        // Rows are independent: in parallel, with the same bytes for any thread count.
        out.par_chunks_mut(w).enumerate().for_each(|(py, row)| {
            for (px, o) in row.iter_mut().enumerate() {
                let kernel = &self.kernels[self.kernel_of[py * w + px] as usize];
                let mut acc = [0.0f32; C];
                for s in &kernel.spans {
                    let base = ((py as isize + p + s.dy) as usize) * pw
                        + (px as isize + p + s.dx0) as usize;
                    span_dot(
                        &mut acc,
                        &padded[base..base + s.len],
                        &kernel.weights[s.start..s.start + s.len],
                    );
                }
                *o = acc;
            }
        });
    }

    /// `out = Bᵀ y`, the exact adjoint of [`Self::gather`].
    pub(crate) fn scatter<const C: usize>(
        &self,
        y: &[[f32; C]],
        out: &mut [[f32; C]],
        padded: &mut Vec<[f32; C]>,
    ) {
        let (w, pw) = (self.width, self.padded_width());
        padded.clear();
        padded.resize(pw * (self.height + 2 * self.pad), [0.0; C]);
        // Bands of `band` source rows write padded rows [b·band, b·band + band + 2·pad): bands
        // two apart never overlap, so even bands run in parallel, then odd ones. Every cell
        // sums its contributions in a fixed order: the same bytes for any thread count.
        let band = (2 * self.pad).max(16);
        let chunk = 2 * band * pw;
        for phase in 0..2 {
            let start = (phase * band * pw).min(padded.len());
            padded[start..]
                .par_chunks_mut(chunk)
                .enumerate()
                .for_each(|(j, dst)| {
                    let first = (2 * j + phase) * band;
                    let rows = first..(first + band).min(self.height);
                    self.scatter_rows(y, rows, dst, first);
                });
        }
        // Fold the padding back onto the pixels it mirrors (the adjoint of mirror padding).
        out.fill([0.0; C]);
        let (xs, ys) = self.mirror_tables();
        for (iy, &sy) in ys.iter().enumerate() {
            let row = &padded[iy * pw..(iy + 1) * pw];
            for (v, &sx) in row.iter().zip(&xs) {
                let o = &mut out[sy * w + sx];
                for c in 0..C {
                    o[c] += v[c];
                }
            }
        }
    }

    /// Scatter the source rows `rows` into `dst`, the padded buffer from padded row `row0` on.
    fn scatter_rows<const C: usize>(
        &self,
        y: &[[f32; C]],
        rows: std::ops::Range<usize>,
        dst: &mut [[f32; C]],
        row0: usize,
    ) {
        let (w, pw) = (self.width, self.padded_width());
        let p = self.pad as isize;
        for py in rows {
            for px in 0..w {
                let kernel = &self.kernels[self.kernel_of[py * w + px] as usize];
                let v = y[py * w + px];
                for s in &kernel.spans {
                    let base = ((py as isize + p + s.dy) as usize - row0) * pw
                        + (px as isize + p + s.dx0) as usize;
                    span_axpy(
                        &mut dst[base..base + s.len],
                        &kernel.weights[s.start..s.start + s.len],
                        &v,
                    );
                }
            }
        }
    }

    /// Diagonal of BᵀB, up to the mirror folding of taps that land on the same pixel (used as
    /// a Jacobi preconditioner, where any positive approximation is valid).
    pub(crate) fn normal_diagonal(&self) -> Vec<f32> {
        let (w, pw) = (self.width, self.padded_width());
        let mut padded = vec![0.0f32; pw * (self.height + 2 * self.pad)];
        let p = self.pad as isize;
        for py in 0..self.height {
            for px in 0..w {
                let kernel = &self.kernels[self.kernel_of[py * w + px] as usize];
                for s in &kernel.spans {
                    let base = ((py as isize + p + s.dy) as usize) * pw
                        + (px as isize + p + s.dx0) as usize;
                    let wts = &kernel.weights[s.start..s.start + s.len];
                    for (d, &k) in padded[base..base + s.len].iter_mut().zip(wts) {
                        *d += k * k;
                    }
                }
            }
        }
        let mut out = vec![0.0f32; w * self.height];
        let (xs, ys) = self.mirror_tables();
        for (iy, &sy) in ys.iter().enumerate() {
            for (ix, &sx) in xs.iter().enumerate() {
                out[sy * w + sx] += padded[iy * pw + ix];
            }
        }
        out
    }
}

/// `acc += Σ_j wts[j] · src[j]` over one kernel span. Four-lane pixels (RGB + spare) use one
/// SSE register per pixel: the compiler's own vectorisation of this loop shuffles across taps
/// and ran at about a third of the speed.
#[inline(always)]
fn span_dot<const C: usize>(acc: &mut [f32; C], src: &[[f32; C]], wts: &[f32]) {
    assert_eq!(src.len(), wts.len());
    #[cfg(target_arch = "x86_64")]
    if C == 4 {
        use std::arch::x86_64::*;
        // SAFETY: C == 4, so `[f32; C]` is four contiguous f32; every read is inside `src`
        // (j < wts.len() == src.len()) or `acc`. SSE is part of the x86_64 baseline.
        unsafe {
            let s = src.as_ptr() as *const f32;
            let mut a = _mm_loadu_ps(acc.as_ptr());
            for (j, &k) in wts.iter().enumerate() {
                a = _mm_add_ps(a, _mm_mul_ps(_mm_set1_ps(k), _mm_loadu_ps(s.add(4 * j))));
            }
            _mm_storeu_ps(acc.as_mut_ptr(), a);
        }
        return;
    }
    for (v, &k) in src.iter().zip(wts) {
        for c in 0..C {
            acc[c] += k * v[c];
        }
    }
}

/// `dst[j] += wts[j] · v` over one kernel span (the scatter's counterpart of [`span_dot`]).
#[inline(always)]
fn span_axpy<const C: usize>(dst: &mut [[f32; C]], wts: &[f32], v: &[f32; C]) {
    assert_eq!(dst.len(), wts.len());
    #[cfg(target_arch = "x86_64")]
    if C == 4 {
        use std::arch::x86_64::*;
        // SAFETY: as in `span_dot`; every write is inside `dst` (j < wts.len() == dst.len()).
        unsafe {
            let d = dst.as_mut_ptr() as *mut f32;
            let val = _mm_loadu_ps(v.as_ptr());
            for (j, &k) in wts.iter().enumerate() {
                let p = d.add(4 * j);
                _mm_storeu_ps(
                    p,
                    _mm_add_ps(_mm_loadu_ps(p), _mm_mul_ps(_mm_set1_ps(k), val)),
                );
            }
        }
        return;
    }
    for (d, &k) in dst.iter_mut().zip(wts) {
        for c in 0..C {
            d[c] += k * v[c];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_plane(w: usize, h: usize, lo: f32, hi: f32, rng: &mut ChaCha8Rng) -> Plane {
        Plane::from_fn(w, h, |_, _| rng.random_range(lo..hi))
    }

    #[test]
    fn scatter_is_the_exact_adjoint_of_gather() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // Small sizes too, so kernels wider than the image exercise repeated mirroring.
        for &(w, h) in &[(37, 29), (5, 9), (64, 3)] {
            let map = random_plane(w, h, 0.3, 6.5, &mut rng);
            let b = SpatialBlur::new(&map).unwrap();
            let x = random_plane(w, h, -1.0, 1.0, &mut rng);
            let y = random_plane(w, h, -1.0, 1.0, &mut rng);
            let bx = b.blur(&x);
            let bty = b.blur_adjoint(&y);
            let dot = |a: &Plane, b: &Plane| -> f64 {
                a.data
                    .iter()
                    .zip(&b.data)
                    .map(|(&p, &q)| p as f64 * q as f64)
                    .sum()
            };
            let (lhs, rhs) = (dot(&bx, &y), dot(&x, &bty));
            let scale = dot(&bx, &bx).sqrt() * dot(&y, &y).sqrt();
            assert!(
                (lhs - rhs).abs() <= 1e-5 * scale,
                "{w}×{h}: ⟨Bx,y⟩ = {lhs}, ⟨x,Bᵀy⟩ = {rhs}"
            );
        }
    }

    /// Plain 2-D convolution with mirror extension, written independently of the gather.
    fn mirror_convolution(x: &Plane, r: f64) -> Plane {
        let k = psf::disk_kernel(r);
        let half = k.half as isize;
        Plane::from_fn(x.width, x.height, |px, py| {
            let mut s = 0.0f32;
            for dy in -half..=half {
                for dx in -half..=half {
                    s += k.at(dx, dy) * x.get_mirror(px as isize - dx, py as isize - dy);
                }
            }
            s
        })
    }

    #[test]
    fn uniform_map_matches_direct_mirror_convolution() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x = random_plane(23, 17, 0.0, 1.0, &mut rng);
        let r = 2.35;
        let got = SpatialBlur::new(&Plane::filled(23, 17, r))
            .unwrap()
            .blur(&x);
        let want = mirror_convolution(&x, quantise_radius(r));
        for (g, w) in got.data.iter().zip(&want.data) {
            assert!((g - w).abs() < 1e-5);
        }
    }

    #[test]
    fn blur_preserves_constants_and_delta_map_is_identity() {
        let map = Plane::from_fn(20, 20, |x, _| 0.5 + x as f32 * 0.3);
        let b = SpatialBlur::new(&map).unwrap();
        let out = b.blur(&Plane::filled(20, 20, 0.7));
        assert!(out.data.iter().all(|&v| (v - 0.7).abs() < 1e-5));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let x = random_plane(9, 8, 0.0, 1.0, &mut rng);
        let id = SpatialBlur::new(&Plane::filled(9, 8, 0.5)).unwrap();
        assert_eq!(id.blur(&x), x);
    }

    #[test]
    fn radii_round_to_the_grid_of_111_kernels() {
        assert_eq!(quantise_radius(0.51), 0.5);
        assert_eq!(quantise_radius(2.024) as f32, 2.0);
        assert_eq!(quantise_radius(2.026) as f32, 2.05);
        assert_eq!(quantise_radius(9.0), 6.0);
        assert_eq!(quantise_radius(0.0), 0.5);
        let steps = ((MAX_RADIUS - MIN_RADIUS) / RADIUS_STEP).round() as usize + 1;
        assert_eq!(steps, 111);
    }

    #[test]
    fn each_pixel_uses_its_own_radius() {
        // Left half sharp, right half blurred: the left half must equal the input exactly,
        // the right half the plain convolution with r = 3 (mirror extension).
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let img = random_plane(30, 12, 0.0, 1.0, &mut rng);
        let map = Plane::from_fn(30, 12, |x, _| if x < 15 { 0.5 } else { 3.0 });
        let got = gather_blur(&img, &map).unwrap();
        let blurred = mirror_convolution(&img, 3.0);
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

    #[test]
    fn a_map_of_another_size_is_refused() {
        let err = gather_blur(&Plane::new(8, 8), &Plane::filled(8, 7, 1.0)).unwrap_err();
        assert!(err.to_string().contains("8×7"), "{err}");
    }

    #[test]
    fn non_finite_map_is_refused() {
        let mut map = Plane::filled(4, 4, 1.0);
        map.set(2, 1, f32::NAN);
        let err = SpatialBlur::new(&map).unwrap_err().to_string();
        assert!(err.contains("(2, 1)"), "{err}");
    }
}

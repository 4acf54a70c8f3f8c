//! Error metrics between an estimated and a ground-truth defocus map.

use serde::{Deserialize, Serialize};

use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// Mean absolute error and mean squared error of one map, in pixels and pixels².
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapErrors {
    pub mae: f64,
    pub mse: f64,
}

/// MAE and MSE of `estimate` against `truth` over every pixel (accumulated in f64).
pub fn map_errors(estimate: &Plane, truth: &Plane) -> Result<MapErrors> {
    if !estimate.same_size(truth) {
        return Err(DmeError::Other(format!(
            "estimate is {}×{} but the ground truth is {}×{}",
            estimate.width, estimate.height, truth.width, truth.height
        )));
    }
    if truth.is_empty() {
        return Err(DmeError::Other("empty ground-truth map".into()));
    }
    let (mut abs, mut sq) = (0f64, 0f64);
    for (&e, &t) in estimate.data.iter().zip(&truth.data) {
        let d = e as f64 - t as f64;
        abs += d.abs();
        sq += d * d;
    }
    let n = truth.len() as f64;
    Ok(MapErrors {
        mae: abs / n,
        mse: sq / n,
    })
}

/// Upper edges of the true-radius bins of [`RadiusBins`] (the last bin is open): in focus
/// (r < 1, where the disk is hard to resolve), then 1–2, 2–3, 3–4.5 and ≥ 4.5 px.
pub const RADIUS_BIN_EDGES: [f32; 4] = [1.0, 2.0, 3.0, 4.5];

/// Error sums of a map per bin of the true radius ([`RADIUS_BIN_EDGES`]): where a method errs,
/// and in which direction (the signed sum gives its bias). Sums, so images pool by adding.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RadiusBins {
    pub pixels: Vec<u64>,
    pub abs_sum: Vec<f64>,
    pub signed_sum: Vec<f64>,
    pub sq_sum: Vec<f64>,
}

/// Every bin empty.
impl Default for RadiusBins {
    fn default() -> RadiusBins {
        let n = RADIUS_BIN_EDGES.len() + 1;
        RadiusBins {
            pixels: vec![0; n],
            abs_sum: vec![0.0; n],
            signed_sum: vec![0.0; n],
            sq_sum: vec![0.0; n],
        }
    }
}

impl RadiusBins {
    /// The bin of a true radius.
    pub fn bin_of(truth: f32) -> usize {
        RADIUS_BIN_EDGES
            .iter()
            .position(|&edge| truth < edge)
            .unwrap_or(RADIUS_BIN_EDGES.len())
    }

    /// Human-readable range of bin `k`, e.g. "1–2".
    pub fn label(k: usize) -> String {
        let edges = RADIUS_BIN_EDGES;
        match k {
            0 => format!("< {}", edges[0]),
            k if k == edges.len() => format!("≥ {}", edges[k - 1]),
            k => format!("{}–{}", edges[k - 1], edges[k]),
        }
    }

    /// Add another image's sums.
    pub fn add(&mut self, other: &RadiusBins) {
        for k in 0..self.pixels.len() {
            self.pixels[k] += other.pixels[k];
            self.abs_sum[k] += other.abs_sum[k];
            self.signed_sum[k] += other.signed_sum[k];
            self.sq_sum[k] += other.sq_sum[k];
        }
    }

    /// Share of the pixels, MAE, mean signed error (estimate − truth) and MSE of bin `k`
    /// (NaN errors when the bin holds no pixel).
    pub fn stats(&self, k: usize) -> (f64, f64, f64, f64) {
        let total: u64 = self.pixels.iter().sum();
        let n = self.pixels[k] as f64;
        (
            n / total.max(1) as f64,
            self.abs_sum[k] / n,
            self.signed_sum[k] / n,
            self.sq_sum[k] / n,
        )
    }
}

/// Per-true-radius error sums of `estimate` against `truth` (sizes already checked).
pub fn radius_bins(estimate: &Plane, truth: &Plane) -> RadiusBins {
    let mut bins = RadiusBins::default();
    for (&e, &t) in estimate.data.iter().zip(&truth.data) {
        let k = RadiusBins::bin_of(t);
        let d = e as f64 - t as f64;
        bins.pixels[k] += 1;
        bins.abs_sum[k] += d.abs();
        bins.signed_sum[k] += d;
        bins.sq_sum[k] += d * d;
    }
    bins
}

/// Mean and standard deviation of a list. The std is the sample one (n − 1, MATLAB's `std`,
/// the paper's tool); one value has std 0, none gives NaN for both.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_on_hand_made_maps() {
        let truth = Plane::from_vec(2, 2, vec![1.0, 2.0, 3.0, 4.0]);
        let est = Plane::from_vec(2, 2, vec![1.5, 2.0, 1.0, 5.0]);
        // |d| = 0.5, 0, 2, 1 → MAE 0.875; d² = 0.25, 0, 4, 1 → MSE 1.3125.
        let e = map_errors(&est, &truth).unwrap();
        assert!((e.mae - 0.875).abs() < 1e-12);
        assert!((e.mse - 1.3125).abs() < 1e-12);
        let zero = map_errors(&truth, &truth).unwrap();
        assert_eq!((zero.mae, zero.mse), (0.0, 0.0));
    }

    #[test]
    fn radius_bins_split_errors_by_true_radius() {
        let truth = Plane::from_vec(4, 1, vec![0.5, 0.9, 1.5, 5.0]);
        let est = Plane::from_vec(4, 1, vec![1.0, 0.7, 1.5, 4.0]);
        let b = radius_bins(&est, &truth);
        assert_eq!(b.pixels, vec![2, 1, 0, 0, 1]);
        // In focus: d = +0.5, −0.2 → MAE 0.35, bias +0.15, MSE 0.145; half the pixels.
        let (share, mae, bias, mse) = b.stats(0);
        assert!((share - 0.5).abs() < 1e-12);
        assert!((mae - 0.35).abs() < 1e-6 && (bias - 0.15).abs() < 1e-6);
        assert!((mse - 0.145).abs() < 1e-6);
        assert_eq!(b.stats(4).2, -1.0);
        assert!(b.stats(2).1.is_nan());
        // Pooling adds the sums: the bins of two images are those of their union.
        let mut pooled = RadiusBins::default();
        pooled.add(&b);
        pooled.add(&b);
        assert_eq!(pooled.pixels, vec![4, 2, 0, 0, 2]);
        assert!((pooled.stats(0).2 - 0.15).abs() < 1e-6);
        assert_eq!(RadiusBins::bin_of(1.0), 1);
        assert_eq!(RadiusBins::bin_of(6.0), 4);
        assert_eq!(RadiusBins::label(0), "< 1");
        assert_eq!(RadiusBins::label(1), "1–2");
        assert_eq!(RadiusBins::label(4), "≥ 4.5");
    }

    #[test]
    fn size_mismatch_is_an_error() {
        assert!(map_errors(&Plane::new(2, 3), &Plane::new(3, 2)).is_err());
    }

    #[test]
    fn mean_and_sample_std() {
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert!((m - 5.0).abs() < 1e-12);
        assert!((s - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_std(&[3.0]), (3.0, 0.0));
        assert!(mean_std(&[]).0.is_nan());
    }
}

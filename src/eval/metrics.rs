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

//! Image-quality and detection metrics of paper §5: PSNR, SSIM (Tables 9–10); accuracy,
//! precision, recall and the area under the precision–recall curve (Tables 11–12, eq. 9–11).

use serde::Serialize;

use crate::plane::Plane;
use crate::psf;

/// PSNR in dB of `test` against `reference` (all channels together, peak 1). Identical images
/// give +∞. Values are clamped to [0, 1] first, as they would be when stored.
pub fn psnr(test: &[Plane], reference: &[Plane]) -> f64 {
    assert_eq!(test.len(), reference.len());
    let (mut se, mut n) = (0.0f64, 0usize);
    for (a, b) in test.iter().zip(reference) {
        assert!(a.same_size(b));
        for (&p, &q) in a.data.iter().zip(&b.data) {
            let d = p.clamp(0.0, 1.0) as f64 - q.clamp(0.0, 1.0) as f64;
            se += d * d;
        }
        n += a.len();
    }
    let mse = se / n.max(1) as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        -10.0 * mse.log10()
    }
}

/// Gaussian window of SSIM (Wang et al. 2004): σ = 1.5, 11 taps.
const SSIM_SIGMA: f64 = 1.5;
const SSIM_HALF: usize = 5;

/// Mean SSIM (Wang et al. 2004: 11×11 Gaussian σ = 1.5, K1 = 0.01, K2 = 0.03, range 1) over the
/// window positions that fit in the image ("valid"), averaged over the channels. Images smaller
/// than the window are compared as one window.
pub fn ssim(test: &[Plane], reference: &[Plane]) -> f64 {
    assert_eq!(test.len(), reference.len());
    let sum: f64 = test
        .iter()
        .zip(reference)
        .map(|(a, b)| ssim_plane(a, b))
        .sum();
    sum / test.len().max(1) as f64
}

fn ssim_plane(a: &Plane, b: &Plane) -> f64 {
    assert!(a.same_size(b));
    let (c1, c2) = (1e-4f64, 9e-4f64);
    let a = a.map(|v| v.clamp(0.0, 1.0));
    let b = b.map(|v| v.clamp(0.0, 1.0));
    let half = SSIM_HALF.min((a.width.min(a.height) - 1) / 2);
    let g = psf::gaussian_1d(SSIM_SIGMA, half);
    let prod = |f: &dyn Fn(f32, f32) -> f32| {
        Plane::from_vec(
            a.width,
            a.height,
            a.data.iter().zip(&b.data).map(|(&p, &q)| f(p, q)).collect(),
        )
    };
    let mu_a = filter_valid(&a, &g);
    let mu_b = filter_valid(&b, &g);
    let aa = filter_valid(&prod(&|p, _| p * p), &g);
    let bb = filter_valid(&prod(&|_, q| q * q), &g);
    let ab = filter_valid(&prod(&|p, q| p * q), &g);
    let mut total = 0.0f64;
    for i in 0..mu_a.len() {
        let (ma, mb) = (mu_a.data[i] as f64, mu_b.data[i] as f64);
        let va = aa.data[i] as f64 - ma * ma;
        let vb = bb.data[i] as f64 - mb * mb;
        let cov = ab.data[i] as f64 - ma * mb;
        total +=
            ((2.0 * ma * mb + c1) * (2.0 * cov + c2)) / ((ma * ma + mb * mb + c1) * (va + vb + c2));
    }
    total / mu_a.len().max(1) as f64
}

/// Separable filter keeping only the positions where the whole window fits.
fn filter_valid(p: &Plane, g: &[f32]) -> Plane {
    let k = g.len();
    let (w, h) = (p.width + 1 - k, p.height + 1 - k);
    let horiz = Plane::from_fn(w, p.height, |x, y| {
        let row = p.row(y);
        g.iter().enumerate().map(|(i, &c)| c * row[x + i]).sum()
    });
    Plane::from_fn(w, h, |x, y| {
        g.iter()
            .enumerate()
            .map(|(i, &c)| c * horiz.get(x, y + i))
            .sum()
    })
}

/// Pixel counts of a binary detection against its ground truth (1 = blurred).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Confusion {
    pub tp: u64,
    pub tn: u64,
    pub fp: u64,
    pub fn_: u64,
}

impl Confusion {
    /// Compare two masks (a sample counts as 1 when > 0.5).
    pub fn of(detected: &Plane, truth: &Plane) -> Confusion {
        assert!(detected.same_size(truth));
        let mut c = Confusion::default();
        for (&d, &t) in detected.data.iter().zip(&truth.data) {
            match (d > 0.5, t > 0.5) {
                (true, true) => c.tp += 1,
                (false, false) => c.tn += 1,
                (true, false) => c.fp += 1,
                (false, true) => c.fn_ += 1,
            }
        }
        c
    }

    /// (TP + TN) / all (eq. 9).
    pub fn accuracy(&self) -> f64 {
        let all = self.tp + self.tn + self.fp + self.fn_;
        (self.tp + self.tn) as f64 / all.max(1) as f64
    }

    /// TP / (TP + FP) (eq. 10); 1 when nothing is detected (no false claim was made).
    pub fn precision(&self) -> f64 {
        if self.tp + self.fp == 0 {
            1.0
        } else {
            self.tp as f64 / (self.tp + self.fp) as f64
        }
    }

    /// TP / (TP + FN) (eq. 11); 1 when nothing is blurred (nothing was missed).
    pub fn recall(&self) -> f64 {
        if self.tp + self.fn_ == 0 {
            1.0
        } else {
            self.tp as f64 / (self.tp + self.fn_) as f64
        }
    }
}

/// One point of a precision–recall curve, with the β that produced it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PrPoint {
    pub beta: f64,
    pub precision: f64,
    pub recall: f64,
    pub accuracy: f64,
}

/// Area under a precision–recall curve: trapezoids between the points sorted by recall, with
/// the curve extended flat from its lowest-recall point to recall 0. It is not extended past
/// its highest recall: recall a detector never reaches earns no area (so one that detects
/// nothing, precision 1 by convention at recall 0, scores 0). AUC ∈ [0, 1].
pub fn pr_auc(points: &[PrPoint]) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let mut pts: Vec<(f64, f64)> = points.iter().map(|p| (p.recall, p.precision)).collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.total_cmp(&a.1)));
    let mut area = pts[0].0 * pts[0].1;
    for w in pts.windows(2) {
        area += (w[1].0 - w[0].0) * 0.5 * (w[0].1 + w[1].1);
    }
    area
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_of_a_known_error() {
        let a = Plane::filled(10, 10, 0.5);
        let b = Plane::filled(10, 10, 0.6);
        // MSE = 0.01 → 20 dB.
        assert!((psnr(std::slice::from_ref(&a), &[b]) - 20.0).abs() < 1e-4);
        let a = [a];
        assert_eq!(psnr(&a, &a), f64::INFINITY);
    }

    #[test]
    fn ssim_is_one_for_equal_images_and_falls_with_noise() {
        let a = Plane::from_fn(32, 32, |x, y| ((x * 7 + y * 3) % 11) as f32 / 10.0);
        assert!((ssim(std::slice::from_ref(&a), std::slice::from_ref(&a)) - 1.0).abs() < 1e-9);
        let noisy = Plane::from_fn(32, 32, |x, y| {
            (a.get(x, y) + if (x + y) % 2 == 0 { 0.1 } else { -0.1 }).clamp(0.0, 1.0)
        });
        let more = Plane::from_fn(32, 32, |x, y| {
            (a.get(x, y) + if (x + y) % 2 == 0 { 0.3 } else { -0.3 }).clamp(0.0, 1.0)
        });
        let (s1, s2) = (
            ssim(&[noisy], std::slice::from_ref(&a)),
            ssim(&[more], &[a]),
        );
        assert!(s1 < 1.0 && s2 < s1, "{s1} {s2}");
    }

    #[test]
    fn confusion_counts_on_a_hand_made_case() {
        // detected 1 1 0 0 1 ; truth 1 0 0 1 1 → TP 2, FP 1, TN 1, FN 1
        let d = Plane::from_vec(5, 1, vec![1., 1., 0., 0., 1.]);
        let t = Plane::from_vec(5, 1, vec![1., 0., 0., 1., 1.]);
        let c = Confusion::of(&d, &t);
        assert_eq!(
            c,
            Confusion {
                tp: 2,
                tn: 1,
                fp: 1,
                fn_: 1
            }
        );
        assert!((c.accuracy() - 0.6).abs() < 1e-12);
        assert!((c.precision() - 2.0 / 3.0).abs() < 1e-12);
        assert!((c.recall() - 2.0 / 3.0).abs() < 1e-12);
    }

    fn pt(recall: f64, precision: f64) -> PrPoint {
        PrPoint {
            beta: 0.0,
            precision,
            recall,
            accuracy: 0.0,
        }
    }

    #[test]
    fn auc_on_hand_made_curves() {
        // A perfect detector: precision 1 at every recall.
        assert!((pr_auc(&[pt(0.0, 1.0), pt(1.0, 1.0)]) - 1.0).abs() < 1e-12);
        // Straight line from (0, 1) to (1, 0.5): area 0.75, order of points irrelevant.
        assert!((pr_auc(&[pt(1.0, 0.5), pt(0.0, 1.0)]) - 0.75).abs() < 1e-12);
        // Points (0.2, 0.9), (0.6, 0.7): 0.2·0.9 + 0.4·0.8 = 0.5, nothing past recall 0.6.
        assert!((pr_auc(&[pt(0.6, 0.7), pt(0.2, 0.9)]) - 0.5).abs() < 1e-12);
        // Detecting nothing: one point at recall 0.
        assert_eq!(pr_auc(&[pt(0.0, 1.0)]), 0.0);
        assert_eq!(pr_auc(&[]), 0.0);
    }
}

//! The Gabor bank of Zhu et al. 2013 for window N (DESIGN.md §2), and its per-orientation subsets.
//!
//! f_i[n] = w[n]·exp(−2πj(a1·n_row + a2·n_col)/N), w a separable Gaussian (σ_w = N/4, peak 1).
//! Both factors are separable, so f_i = g_{a1}[n_row] · g_{a2}[n_col] with 1-D complex taps g_a.

use super::{Diagonals, Orientations};

/// Gradient direction: ∇0° = horizontal difference [1, −1], ∇90° = vertical difference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Gradient {
    Horizontal,
    Vertical,
}

/// One filter of the bank, by its integer frequency indices (a1 for rows, a2 for columns).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Filter {
    pub a1: i32,
    pub a2: i32,
}

/// The filters applied to one gradient orientation.
#[derive(Clone, Debug, PartialEq)]
pub struct Subset {
    pub gradient: Gradient,
    pub filters: Vec<Filter>,
}

/// The whole bank for window N: every filter, the 1-D taps by frequency index, and the subsets.
#[derive(Clone, Debug)]
pub struct GaborBank {
    pub window: usize,
    pub half: usize,
    pub filters: Vec<Filter>,
    pub subsets: Vec<Subset>,
}

impl GaborBank {
    pub fn new(window: usize, orientations: Orientations, diagonals: Diagonals) -> GaborBank {
        let half = (window - 1) / 2;
        let m = ((window as i32) - 1) / 4;
        let mut filters = Vec::new();
        let mut a2 = 2;
        while a2 <= m {
            for a1 in even_range(m) {
                filters.push(Filter { a1, a2 });
            }
            a2 += 2;
        }
        for a1 in even_range(m).filter(|&a1| a1 < 0) {
            filters.push(Filter { a1, a2: 0 });
        }
        let subsets = match orientations {
            Orientations::One => vec![Subset {
                gradient: Gradient::Horizontal,
                filters: filters.clone(),
            }],
            Orientations::Two => {
                let is_diag = |f: &Filter| f.a1.abs() == f.a2.abs();
                // Split mode gives each diagonal to one gradient only: a1·a2 > 0 to ∇0°, else ∇90°.
                let keep_diag_h = |f: &Filter| diagonals == Diagonals::Both || f.a1 * f.a2 > 0;
                let keep_diag_v = |f: &Filter| diagonals == Diagonals::Both || f.a1 * f.a2 <= 0;
                let h = filters
                    .iter()
                    .copied()
                    .filter(|f| f.a2.abs() >= f.a1.abs() && (!is_diag(f) || keep_diag_h(f)))
                    .collect();
                let v = filters
                    .iter()
                    .copied()
                    .filter(|f| f.a1.abs() >= f.a2.abs() && (!is_diag(f) || keep_diag_v(f)))
                    .collect();
                vec![
                    Subset {
                        gradient: Gradient::Horizontal,
                        filters: h,
                    },
                    Subset {
                        gradient: Gradient::Vertical,
                        filters: v,
                    },
                ]
            }
        };
        GaborBank {
            window,
            half,
            filters,
            subsets,
        }
    }

    /// σ_w of the Gaussian window.
    pub fn sigma_w(&self) -> f64 {
        self.window as f64 / 4.0
    }

    /// 1-D complex taps g_a[k], k = −half..=half: (real parts, imaginary parts).
    pub fn taps(&self, a: i32) -> (Vec<f32>, Vec<f32>) {
        let n = self.window as f64;
        let sw = self.sigma_w();
        let h = self.half as i32;
        let mut re = Vec::with_capacity(self.window);
        let mut im = Vec::with_capacity(self.window);
        for k in -h..=h {
            let w = (-((k * k) as f64) / (2.0 * sw * sw)).exp();
            let phase = -2.0 * std::f64::consts::PI * (a as f64) * (k as f64) / n;
            re.push((w * phase.cos()) as f32);
            im.push((w * phase.sin()) as f32);
        }
        (re, im)
    }
}

fn even_range(m: i32) -> impl Iterator<Item = i32> {
    let top = m - m.rem_euclid(2);
    (-top..=top).step_by(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_41_has_60_filters_in_a_half_plane_without_dc() {
        let bank = GaborBank::new(41, Orientations::One, Diagonals::Both);
        assert_eq!(bank.filters.len(), 60);
        assert!(bank.filters.iter().all(|f| f.a1 % 2 == 0 && f.a2 % 2 == 0));
        assert!(!bank.filters.iter().any(|f| f.a1 == 0 && f.a2 == 0));
        // A half plane: no filter together with its mirror (−a1, −a2).
        for f in &bank.filters {
            assert!(!bank.filters.contains(&Filter {
                a1: -f.a1,
                a2: -f.a2
            }));
        }
        assert_eq!(bank.subsets.len(), 1);
        assert_eq!(bank.subsets[0].filters.len(), 60);
    }

    #[test]
    fn orientation_subsets_follow_the_index_rule() {
        let bank = GaborBank::new(41, Orientations::Two, Diagonals::Both);
        let (h, v) = (&bank.subsets[0], &bank.subsets[1]);
        assert_eq!(h.gradient, Gradient::Horizontal);
        // ∇0° (horizontal difference) must never get a2 = 0 filters: it has no response to them.
        assert!(h
            .filters
            .iter()
            .all(|f| f.a2.abs() >= f.a1.abs() && f.a2 != 0));
        assert!(v.filters.iter().all(|f| f.a1.abs() >= f.a2.abs()));
        assert_eq!(h.filters.len(), 35);
        assert_eq!(v.filters.len(), 35);
        // Every filter is used by at least one orientation; diagonals by both.
        for f in &bank.filters {
            let n = h.filters.contains(f) as usize + v.filters.contains(f) as usize;
            assert_eq!(n, if f.a1.abs() == f.a2.abs() { 2 } else { 1 }, "{f:?}");
        }
        let split = GaborBank::new(41, Orientations::Two, Diagonals::Split);
        assert_eq!(
            split.subsets[0].filters.len() + split.subsets[1].filters.len(),
            60
        );
    }

    #[test]
    fn taps_are_conjugate_symmetric_with_unit_peak() {
        let bank = GaborBank::new(41, Orientations::One, Diagonals::Both);
        let (re, im) = bank.taps(6);
        assert_eq!(re.len(), 41);
        assert!((re[20] - 1.0).abs() < 1e-7 && im[20].abs() < 1e-7);
        for k in 0..41 {
            assert!((re[k] - re[40 - k]).abs() < 1e-6);
            assert!((im[k] + im[40 - k]).abs() < 1e-6);
        }
    }
}

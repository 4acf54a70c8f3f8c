//! Edge-based defocus estimators (DESIGN.md §4, paper §2.1 and §3.3), the RTF's linear basis:
//! Zhuo & Sim ([`zhuo_sim`]), variance ratio ([`variance_ratio`], a reconstruction) and
//! structure-guided ([`structure_guided`], a stand-in), all measuring a Gaussian blur σ at
//! Canny edges and spreading it with the shared matting propagation ([`propagation`]).
//! Every output is a full map in disk radius r (σ → r by [`crate::psf::sigma_to_radius`]),
//! finite everywhere and within [0.5, 6].
//!
//! * **Structure-guided** is a STAND-IN for the paper's [32] (the authors' earlier method,
//!   whose full text is not available; only its abstract says it uses a structure–texture
//!   decomposition): the Zhuo–Sim sparse estimates, propagated with the matting Laplacian of
//!   the TV-L1 structure component of the input ([`tvl1`]) instead of the input itself, so
//!   texture does not leak into the map.
//! * Where an image has no edge estimate at all (a constant image), the map is the constant
//!   `no_edge_radius`.

#[allow(missing_docs)]
pub mod canny;
#[allow(missing_docs)]
pub mod filters;
#[allow(missing_docs)]
pub mod grid;
#[allow(missing_docs)]
pub mod multigrid;
#[allow(missing_docs)]
pub mod noise;
#[allow(missing_docs)]
pub mod propagation;
#[allow(missing_docs)]
pub mod sparse;
#[allow(missing_docs)]
pub mod stencil;
#[allow(missing_docs)]
pub mod tvl1;
#[allow(missing_docs)]
pub mod variance_ratio;
#[allow(missing_docs)]
pub mod zhuo_sim;

use serde::{Deserialize, Serialize};

use self::filters::Gradient;
pub use self::noise::EdgeNoise;
use self::propagation::{MattingSystem, PropagationSettings, SparseMap};
use crate::plane::Plane;
use crate::psf::{radius_to_sigma, sigma_to_radius};

/// Every tunable of the edge-based estimators (DESIGN.md §4 defaults).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct EdgeConfig {
    /// Zhuo–Sim: scale σ1 of the finer Gaussian-derivative gradient.
    pub gradient_sigma_small: f64,
    /// Zhuo–Sim: scale σ2 of the coarser gradient (σ2 > σ1).
    pub gradient_sigma_large: f64,
    /// Canny: Gaussian scale of the gradient the edges are found on.
    pub canny_sigma: f64,
    /// Canny: high threshold as a fraction of the largest gradient magnitude.
    pub canny_high_threshold: f64,
    /// Canny: hysteresis low threshold as a fraction of the high one.
    pub canny_low_ratio: f64,
    /// Zhuo–Sim: gradient ratios R ≤ this are rejected (too flat to measure).
    pub ratio_min: f64,
    /// Largest edge σ any estimator reports (clip).
    pub sigma_max: f64,
    /// Zhuo–Sim: spatial sd of the sparse joint bilateral filter (pixels).
    pub bilateral_spatial_sigma: f64,
    /// Zhuo–Sim: range sd of the sparse joint bilateral filter, on the [0, 1] guide
    /// (DESIGN.md §4: 0.1 · 3.3).
    pub bilateral_range_sigma: f64,
    /// Variance ratio: scale σ_d of its Gaussian-derivative filters.
    pub variance_derivative_sigma: f64,
    /// Variance ratio: sd σ_w of the Gaussian window laid along the gradient direction.
    pub variance_window_sigma: f64,
    /// Variance ratio: undo the finite window's bias exactly (see `variance_ratio`);
    /// false gives the plain ratio (DESIGN.md §4).
    pub variance_window_correction: bool,
    /// Structure-guided: weight λ of the TV-L1 fidelity term (DESIGN.md §4: 0.4–1).
    pub tv_lambda: f64,
    /// Structure-guided: Chambolle–Pock iterations.
    pub tv_iterations: usize,
    /// Matting Laplacian regulariser ε (on [0, 1] guides).
    pub matting_epsilon: f64,
    /// Weight λ of the sparse estimates in (L + λD) d = λ D ŝ.
    pub matting_lambda: f64,
    /// Propagation solve: stop at ‖b − A d‖ ≤ tolerance · ‖b‖ (3e-2: a tenth fewer
    /// iterations than 1e-2 at the same accuracy of the full method; 5e-2 leaves maps that one
    /// iteration more or less moves by 0.1 px; DESIGN.md §4).
    pub solver_tolerance: f64,
    /// Propagation solve: iteration cap (reaching it is logged under DME_EDGE_DEBUG).
    pub solver_max_iterations: usize,
    /// Propagation grid: the solve runs on the image halved this many times (2×2 means of
    /// the guide and of the known estimates), and its map returns to the image's grid by a
    /// guided upsampling; 0 solves on the image's own grid (DESIGN.md §4).
    pub propagation_halvings: usize,
    /// Radius of the whole map when no edge estimate exists (e.g. a constant image): the
    /// middle of [0.5, 6], the guess of least worst-case error.
    pub no_edge_radius: f64,
    /// Measure edges net of the image's noise (DESIGN.md §4, "Noise"): each estimate less the
    /// energy the noise adds to it, and no edge that does not rise above the noise. False
    /// reads every edge as if the image were noise-free.
    pub subtract_noise: bool,
}

impl Default for EdgeConfig {
    fn default() -> Self {
        EdgeConfig {
            gradient_sigma_small: 1.0,
            gradient_sigma_large: 1.5,
            canny_sigma: 1.0,
            canny_high_threshold: 0.1,
            canny_low_ratio: 0.4,
            ratio_min: 1.01,
            sigma_max: 3.3,
            bilateral_spatial_sigma: 5.0,
            bilateral_range_sigma: 0.1 * 3.3,
            variance_derivative_sigma: 1.0,
            variance_window_sigma: 2.5,
            variance_window_correction: true,
            tv_lambda: 0.7,
            tv_iterations: 100,
            matting_epsilon: 1e-7,
            matting_lambda: 1e-3,
            solver_tolerance: 3e-2,
            solver_max_iterations: 300,
            propagation_halvings: 0,
            no_edge_radius: 3.25,
            subtract_noise: true,
        }
    }
}

impl EdgeConfig {
    fn propagation(&self) -> PropagationSettings {
        PropagationSettings {
            epsilon: self.matting_epsilon,
            lambda: self.matting_lambda,
            tolerance: self.solver_tolerance,
            max_iterations: self.solver_max_iterations,
        }
    }

    fn no_edge_sigma(&self) -> f32 {
        radius_to_sigma(self.no_edge_radius) as f32
    }
}

/// Gradients and edges every estimator starts from, computed once per image.
struct EdgeAnalysis<'a> {
    canny_gradient: Gradient,
    /// At σ1, when it differs from the Canny scale.
    small_gradient: Option<Gradient>,
    /// At σ_d, when it differs from the Canny scale.
    variance_gradient: Option<Gradient>,
    edges: Vec<bool>,
    /// The image's noise, when the estimates are measured net of it.
    noise: Option<&'a EdgeNoise>,
}

impl<'a> EdgeAnalysis<'a> {
    fn new(image: &Plane, noise: Option<&'a EdgeNoise>, cfg: &EdgeConfig) -> Self {
        let noise = noise.filter(|_| cfg.subtract_noise);
        let canny_gradient = Gradient::new(image, cfg.canny_sigma);
        let other = |s: f64| (s != cfg.canny_sigma).then(|| Gradient::new(image, s));
        let floor = noise.map(|n| n.edge_floor(cfg.canny_sigma));
        let edges = canny::canny(
            &canny_gradient,
            cfg.canny_high_threshold,
            cfg.canny_low_ratio,
            floor.as_ref(),
        );
        EdgeAnalysis {
            small_gradient: other(cfg.gradient_sigma_small),
            variance_gradient: other(cfg.variance_derivative_sigma),
            canny_gradient,
            edges,
            noise,
        }
    }

    /// Zhuo–Sim sparse σ after the joint bilateral filter (guide: the input).
    fn zhuo_sim_sparse(&self, image: &Plane, cfg: &EdgeConfig) -> SparseMap {
        let g1 = self.small_gradient.as_ref().unwrap_or(&self.canny_gradient);
        let raw = zhuo_sim::sparse_sigma(image, g1, &self.edges, self.noise, cfg);
        zhuo_sim::sparse_bilateral(
            &raw,
            image,
            cfg.bilateral_spatial_sigma,
            cfg.bilateral_range_sigma,
        )
    }

    fn variance_sparse(&self, image: &Plane, cfg: &EdgeConfig) -> SparseMap {
        let g = self
            .variance_gradient
            .as_ref()
            .unwrap_or(&self.canny_gradient);
        variance_ratio::sparse_sigma(image, g, &self.edges, self.noise, cfg)
    }
}

/// σ map → disk-radius map (DESIGN.md §1 table, clamped to [0.5, 6]).
pub fn sigma_map_to_radius(sigma: &Plane) -> Plane {
    sigma.map(|s| sigma_to_radius(s as f64) as f32)
}

/// Guided upsampling of a map solved on the halved grid: window radius (on that grid) and
/// regulariser on [0, 1] guides.
const UPSAMPLE_RADIUS: usize = 1;
const UPSAMPLE_EPSILON: f32 = 1e-4;

/// The grid the propagation is solved on: the guide's own, or the guide halved `halvings`
/// times. The propagated map is smooth and locally affine in the guide, so it is solved on a
/// quarter of the pixels per halving and brought back to the guide's grid by a guided
/// upsampling (DESIGN.md §4).
struct PropagationGrid<'a> {
    guide: &'a Plane,
    /// The halved guide, when the solve runs on a halved grid.
    coarse_guide: Option<Plane>,
}

impl<'a> PropagationGrid<'a> {
    fn new(guide: &'a Plane, cfg: &EdgeConfig) -> Self {
        let coarse_guide = (cfg.propagation_halvings > 0).then(|| {
            let mut g = crate::pyramid::downscale_half(guide);
            for _ in 1..cfg.propagation_halvings {
                g = crate::pyramid::downscale_half(&g);
            }
            g
        });
        PropagationGrid {
            guide,
            coarse_guide,
        }
    }

    /// The guide on the solve grid.
    fn solve_guide(&self) -> &Plane {
        self.coarse_guide.as_ref().unwrap_or(self.guide)
    }

    /// The matting system of the solve grid's guide.
    fn system(&self, cfg: &EdgeConfig) -> MattingSystem {
        MattingSystem::new(self.solve_guide(), cfg.matting_epsilon)
    }

    /// The known estimates on the solve grid: per block, the mean of its known values.
    fn restrict(&self, sparse: &SparseMap) -> SparseMap {
        let Some(coarse) = &self.coarse_guide else {
            return sparse.clone();
        };
        let mut cur = halve_sparse(sparse);
        while cur.values.width != coarse.width || cur.values.height != coarse.height {
            cur = halve_sparse(&cur);
        }
        cur
    }

    /// A σ map of the solve grid on the guide's own grid.
    fn to_guide_grid(&self, sigma: Plane) -> Plane {
        match &self.coarse_guide {
            None => sigma,
            Some(coarse) => crate::pyramid::guided_upsample(
                coarse,
                &sigma,
                self.guide,
                UPSAMPLE_RADIUS,
                UPSAMPLE_EPSILON,
            ),
        }
    }

    /// `sparse` propagated by `system` (of this grid's solve guide, or one derived from it),
    /// as a radius map on the guide's grid.
    fn propagate(&self, system: &MattingSystem, sparse: &SparseMap, cfg: &EdgeConfig) -> Plane {
        let known = self.restrict(sparse);
        let (sigma, _) = system.propagate(&known, &cfg.propagation(), cfg.no_edge_sigma());
        sigma_map_to_radius(&self.to_guide_grid(sigma))
    }
}

/// 2×2 blocks of `sparse` (a last odd row or column alone): the mean of each block's known
/// values, known where any is.
fn halve_sparse(sparse: &SparseMap) -> SparseMap {
    let (w, h) = (sparse.values.width, sparse.values.height);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut out = SparseMap::empty(cw, ch);
    for cy in 0..ch {
        for cx in 0..cw {
            let (mut sum, mut n) = (0f32, 0u32);
            for y in 2 * cy..(2 * cy + 2).min(h) {
                for x in 2 * cx..(2 * cx + 2).min(w) {
                    let p = y * w + x;
                    if sparse.mask[p] {
                        sum += sparse.values.data[p];
                        n += 1;
                    }
                }
            }
            if n > 0 {
                out.set(cy * cw + cx, sum / n as f32);
            }
        }
    }
    out
}

/// The structure-guided estimator's system: the matting Laplacian of the TV-L1 structure
/// component of the solve grid's guide. On a halved grid λ doubles per halving, so the
/// decomposition removes the same widths of the photograph (about 2/λ of its pixels), at a
/// quarter of the cost per halving.
fn structure_system(solve_guide: &Plane, cfg: &EdgeConfig) -> MattingSystem {
    let lambda = cfg.tv_lambda * (1u64 << cfg.propagation_halvings) as f64;
    let structure = tvl1::structure_component(solve_guide, lambda, cfg.tv_iterations);
    MattingSystem::new(&structure, cfg.matting_epsilon)
}

/// Zhuo & Sim 2011: disk-radius map of `image` (luminance in [0, 1]) with its `noise`.
pub fn zhuo_sim(image: &Plane, noise: Option<&EdgeNoise>, cfg: &EdgeConfig) -> Plane {
    let analysis = EdgeAnalysis::new(image, noise, cfg);
    let sparse = analysis.zhuo_sim_sparse(image, cfg);
    let grid = PropagationGrid::new(image, cfg);
    grid.propagate(&grid.system(cfg), &sparse, cfg)
}

/// Variance-ratio estimator (a reconstruction of the paper's \[20\]): disk-radius map.
pub fn variance_ratio(image: &Plane, noise: Option<&EdgeNoise>, cfg: &EdgeConfig) -> Plane {
    let analysis = EdgeAnalysis::new(image, noise, cfg);
    let sparse = analysis.variance_sparse(image, cfg);
    let grid = PropagationGrid::new(image, cfg);
    grid.propagate(&grid.system(cfg), &sparse, cfg)
}

/// Structure-guided estimator (a stand-in for the paper's \[32\]): disk-radius map.
pub fn structure_guided(image: &Plane, noise: Option<&EdgeNoise>, cfg: &EdgeConfig) -> Plane {
    let analysis = EdgeAnalysis::new(image, noise, cfg);
    let sparse = analysis.zhuo_sim_sparse(image, cfg);
    let grid = PropagationGrid::new(image, cfg);
    grid.propagate(&structure_system(grid.solve_guide(), cfg), &sparse, cfg)
}

/// All three maps, `[Zhuo–Sim, variance ratio, structure-guided]`, sharing the gradients,
/// the edges, the Zhuo–Sim sparse estimates, the solve grid and the input's matting Laplacian
/// levels; the structure guide's system is built beside the input's, and its solve starts from
/// the Zhuo–Sim map (the same estimates along a similar guide, so fewer iterations).
pub fn all_bases(image: &Plane, noise: Option<&EdgeNoise>, cfg: &EdgeConfig) -> [Plane; 3] {
    let analysis = EdgeAnalysis::new(image, noise, cfg);
    let zs_sparse = analysis.zhuo_sim_sparse(image, cfg);
    let grid = PropagationGrid::new(image, cfg);
    let (system, structure_system) = rayon::join(
        || grid.system(cfg),
        || structure_system(grid.solve_guide(), cfg),
    );
    let (settings, fallback) = (cfg.propagation(), cfg.no_edge_sigma());
    let zs_known = grid.restrict(&zs_sparse);
    let (zs_sigma, _) = system.propagate(&zs_known, &settings, fallback);
    let (vr_sigma, st_sigma) = rayon::join(
        || {
            let vr_known = grid.restrict(&analysis.variance_sparse(image, cfg));
            system.propagate(&vr_known, &settings, fallback).0
        },
        // The same estimates along the structure guide: the Zhuo–Sim map is a close start.
        || {
            structure_system
                .propagate_from(&zs_known, &settings, fallback, Some(&zs_sigma))
                .0
        },
    );
    // On a halved grid every map returns guided by the image: the structure component was
    // computed on the halved grid only.
    [zs_sigma, vr_sigma, st_sigma].map(|sigma| sigma_map_to_radius(&grid.to_guide_grid(sigma)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn largest_difference(a: &Plane, b: &Plane) -> f32 {
        a.data
            .iter()
            .zip(&b.data)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max)
    }

    fn check_map(map: &Plane, w: usize, h: usize, what: &str) {
        assert_eq!((map.width, map.height), (w, h), "{what}");
        for &v in &map.data {
            assert!(
                v.is_finite() && (0.5..=6.0).contains(&v),
                "{what}: value {v}"
            );
        }
    }

    #[test]
    fn outputs_are_finite_and_in_range_on_constant_random_and_tiny_images() {
        let cfg = EdgeConfig::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        // Thin strips coarsen to one-node-wide levels (3×3, then 2×2 aggregates).
        for &(w, h) in &[
            (1, 1),
            (2, 5),
            (3, 3),
            (17, 9),
            (40, 33),
            (700, 4),
            (3, 900),
        ] {
            let constant = Plane::filled(w, h, 0.6);
            let random = Plane::from_fn(w, h, |_, _| rng.random::<f32>());
            for (name, img) in [("constant", &constant), ("random", &random)] {
                let bases = all_bases(img, None, &cfg);
                for (b, label) in bases.iter().zip(["zhuo-sim", "variance", "structure"]) {
                    check_map(b, w, h, &format!("{label} {name} {w}x{h}"));
                }
                if name == "constant" {
                    for b in &bases {
                        assert!(b
                            .data
                            .iter()
                            .all(|&v| (v as f64 - cfg.no_edge_radius).abs() < 1e-3));
                    }
                }
            }
        }
    }

    #[test]
    fn the_shared_path_gives_the_same_maps_as_the_single_estimators() {
        let cfg = EdgeConfig::default();
        let img = Plane::from_fn(37, 29, |x, y| {
            let d = ((x as f32 - 18.0).powi(2) + (y as f32 - 14.0).powi(2)).sqrt();
            0.5 + 0.4 * (1.0 / (1.0 + (-(d - 8.0)).exp()) - 0.5) + 0.05 * (x as f32 * 0.9).sin()
        });
        let [zs, vr, st] = all_bases(&img, None, &cfg);
        assert_eq!(zs, zhuo_sim(&img, None, &cfg));
        assert_eq!(vr, variance_ratio(&img, None, &cfg));
        // The shared path starts the structure solve from the Zhuo–Sim map: the same system
        // solved to the same tolerance from another start.
        let worst = largest_difference(&st, &structure_guided(&img, None, &cfg));
        assert!(worst < 0.02, "structure maps differ by {worst} px");
    }

    #[test]
    fn maps_do_not_depend_on_the_number_of_threads() {
        let cfg = EdgeConfig::default();
        let img = Plane::from_fn(61, 47, |x, y| {
            let d = ((x as f32 - 30.0).powi(2) + (y as f32 - 20.0).powi(2)).sqrt();
            0.3 + 0.5 / (1.0 + (-(d - 12.0) * 0.8).exp()) + 0.04 * (y as f32 * 1.3).sin()
        });
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| all_bases(&img, None, &cfg))
        };
        assert_eq!(run(1), run(2));
    }

    #[test]
    fn halving_the_estimates_averages_each_blocks_known_values() {
        let mut sparse = SparseMap::empty(5, 3);
        sparse.set(0, 1.0); // block (0, 0) holds (0, 0) and (1, 1)
        sparse.set(6, 2.0);
        sparse.set(4, 3.0); // the odd last column: block (2, 0) alone
        sparse.set(13, 0.5); // (3, 2): the odd last row, block (1, 1)
        let half = halve_sparse(&sparse);
        assert_eq!((half.values.width, half.values.height), (3, 2));
        assert_eq!(half.mask, vec![true, false, true, false, true, false]);
        assert_eq!(half.values.data[0], 1.5);
        assert_eq!(half.values.data[2], 3.0);
        assert_eq!(half.values.data[4], 0.5);
    }

    #[test]
    fn the_halved_solve_reads_what_the_full_grid_solve_reads() {
        // Two regions blurred differently, split by a soft-edged disk, with texture.
        let (w, h) = (96, 80);
        let img = Plane::from_fn(w, h, |x, y| {
            let d = ((x as f32 - 40.0).powi(2) + (y as f32 - 38.0).powi(2)).sqrt();
            let inside = 1.0 / (1.0 + (-(22.0 - d) * 2.0).exp());
            0.25 + 0.5 * inside + 0.08 * ((x as f32 * 0.7).sin() * (y as f32 * 0.45).cos())
        });
        let full = EdgeConfig::default();
        let halved = EdgeConfig {
            propagation_halvings: 1,
            ..EdgeConfig::default()
        };
        let a = all_bases(&img, None, &full);
        let b = all_bases(&img, None, &halved);
        // The shared path and the single estimators agree on the halved grid too.
        assert_eq!(b[0], zhuo_sim(&img, None, &halved));
        assert_eq!(b[1], variance_ratio(&img, None, &halved));
        let worst = largest_difference(&b[2], &structure_guided(&img, None, &halved));
        assert!(worst < 0.02, "halved structure maps differ by {worst} px");
        for (i, (a, b)) in a.iter().zip(&b).enumerate() {
            check_map(b, w, h, "halved");
            let mean = a
                .data
                .iter()
                .zip(&b.data)
                .map(|(p, q)| (p - q).abs() as f64)
                .sum::<f64>()
                / a.len() as f64;
            assert!(mean < 0.08, "basis {i}: mean difference {mean} px");
        }
    }

    #[test]
    fn sigma_to_radius_conversion_uses_the_spec_table() {
        let sigma = Plane::from_vec(5, 1, vec![0.0, 0.3, 1.125, 2.0, 9.0]);
        let r = sigma_map_to_radius(&sigma);
        // 2.0 lies between (1.925, 3.50) and (2.050, 3.75): 3.50 + 0.6·0.25.
        let want = [0.5, 0.5, 2.0, 3.65, 6.0];
        for (g, w) in r.data.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{g} vs {w}");
        }
    }

    #[test]
    fn config_round_trips_through_json_with_defaults_for_missing_fields() {
        let cfg = EdgeConfig::default();
        let text = serde_json::to_string(&cfg).unwrap();
        let back: EdgeConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        let partial: EdgeConfig = serde_json::from_str(r#"{"tv_lambda": 0.5}"#).unwrap();
        assert_eq!(partial.tv_lambda, 0.5);
        assert_eq!(partial.sigma_max, 3.3);
    }
}

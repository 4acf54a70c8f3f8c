// Probe: ML maps with different fixed-point budgets against a converged reference.
use dme::internals::likelihood::{compute_feature, LikelihoodConfig};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let img = dme::internals::imageio::load_luminance(std::path::Path::new(&a[1])).unwrap();
    let run = |it: usize, tol: f32| {
        let cfg = LikelihoodConfig {
            k: 5,
            max_iterations: it,
            tolerance: tol,
            ..Default::default()
        };
        let mut t = dme::Timings::default();
        let f = compute_feature(&img, &cfg, &mut t).unwrap();
        (f.radii[4].clone(), t.total())
    };
    let (reference, _) = run(30, 1e-7);
    for it in [1, 2, 3, 5] {
        let (m, t) = run(it, 1e-4);
        let d: f32 = m
            .data
            .iter()
            .zip(&reference.data)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / m.len() as f32;
        let big = m
            .data
            .iter()
            .zip(&reference.data)
            .filter(|(a, b)| (*a - *b).abs() > 0.05)
            .count();
        println!("iterations {it}: mean |Δr| {d:.4}, pixels off by > 0.05: {big}, {t:?}");
    }
}

//! Likelihood stage on a 360×360 crop of the bundled photograph (the paper's realistic size):
//! `feature_k5` is what `dme estimate --timings` reports as `noise estimate` through
//! `likelihood maxima` for the RTF methods at one scale, `ml_2oris_k1` the same for
//! `--method ml`; `feature_k5_every_pixel` computes every pixel's curve (`--curve-step 1`).

// The binary's allocator (src/main.rs), so the figures are what `dme` runs.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, Criterion};
use dme::internals::likelihood::{compute_feature, LikelihoodConfig, Orientations};
use dme::Timings;

fn crop_360() -> dme::Plane {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/coffee.png");
    let img = dme::internals::imageio::load_luminance(&path).unwrap();
    img.crop(120, 20, 360, 360)
}

fn likelihood(c: &mut Criterion) {
    let img = crop_360();
    let mut g = c.benchmark_group("likelihood_360");
    g.sample_size(10);
    g.bench_function("ml_2oris_k1", |b| {
        let cfg = LikelihoodConfig {
            k: 1,
            ..Default::default()
        };
        b.iter(|| compute_feature(&img, &cfg, &mut Timings::default()).unwrap())
    });
    g.bench_function("ml_1ori_k1", |b| {
        let cfg = LikelihoodConfig {
            k: 1,
            orientations: Orientations::One,
            ..Default::default()
        };
        b.iter(|| compute_feature(&img, &cfg, &mut Timings::default()).unwrap())
    });
    g.bench_function("feature_k5", |b| {
        let cfg = LikelihoodConfig::default();
        b.iter(|| compute_feature(&img, &cfg, &mut Timings::default()).unwrap())
    });
    g.bench_function("feature_k5_every_pixel", |b| {
        let cfg = LikelihoodConfig {
            curve_step: 1,
            ..Default::default()
        };
        b.iter(|| compute_feature(&img, &cfg, &mut Timings::default()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, likelihood);
criterion_main!(benches);

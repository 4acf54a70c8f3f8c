//! Edge-based estimators at 360×360 (the paper's realistic image size), on a fixed
//! procedural image: random grey disks (a dead-leaves-like scene) blurred by σ = 1.2.
//! Run briefly: `cargo bench --bench edge -- --warm-up-time 1 --measurement-time 5`.
//! Measured on the 2-core dev machine while it ran another job (criterion point estimates,
//! two interleaved runs each): zhuo_sim 1.47/1.35 s → 0.74/0.74 s, variance_ratio
//! 1.57/1.52 → 0.84/0.96, structure_guided 1.79/1.56 → 0.90/1.03, all_bases 3.98/4.27 →
//! 2.48/2.37 (CSR/f64 multigrid → padded block stencils with an f32 preconditioner). Session
//! 3 (2×2 coarse aggregates, AVX2 dispatch, row-wise kernels, shared Galerkin levels; a
//! medium-load phase of the shared machine): zhuo_sim 0.30 s, variance_ratio 0.30 s,
//! structure_guided 0.28 s, all_bases 0.50 s.

// The binary's allocator (src/main.rs), so the figures are what `dme` runs.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, Criterion};
use dme::edge::{self, filters, EdgeConfig};
use dme::Plane;
use rand::{Rng, SeedableRng};

fn scene(size: usize) -> Plane {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let mut img = Plane::filled(size, size, 0.5);
    for _ in 0..400 {
        let (cx, cy) = (
            rng.random_range(0.0..size as f32),
            rng.random_range(0.0..size as f32),
        );
        let r = rng.random_range(3.0..40.0f32);
        let v = rng.random_range(0.05..0.95f32);
        for y in 0..size {
            for x in 0..size {
                if (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2) < r * r {
                    img.set(x, y, v);
                }
            }
        }
    }
    let g = filters::gaussian_taps(1.2, 0);
    filters::separable(&img, &g, &g)
}

fn bench_edge(c: &mut Criterion) {
    let img = scene(360);
    let cfg = EdgeConfig::default();
    let mut group = c.benchmark_group("edge_360");
    group.sample_size(10);
    group.bench_function("zhuo_sim", |b| b.iter(|| edge::zhuo_sim(&img, &cfg)));
    group.bench_function("variance_ratio", |b| {
        b.iter(|| edge::variance_ratio(&img, &cfg))
    });
    group.bench_function("structure_guided", |b| {
        b.iter(|| edge::structure_guided(&img, &cfg))
    });
    group.bench_function("all_bases", |b| b.iter(|| edge::all_bases(&img, &cfg)));
    group.finish();
}

criterion_group!(benches, bench_edge);
criterion_main!(benches);

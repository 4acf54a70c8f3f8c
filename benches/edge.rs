//! Edge-based estimators at 360×360 (the paper's realistic image size): `all_bases` on the
//! 360×360 crop of the bundled photograph is what `dme estimate --timings` reports as `edge`;
//! the single estimators run on a fixed procedural image (random grey disks, a
//! dead-leaves-like scene, blurred by σ = 1.2).
//! Run briefly: `cargo bench --bench edge -- --warm-up-time 1 --measurement-time 5`.

// The binary's allocator (src/main.rs), so the figures are what `dme` runs.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, Criterion};
use dme::internals::edge::{self, filters, EdgeConfig};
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

fn crop_360() -> Plane {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/coffee.png");
    let img = dme::internals::imageio::load_luminance(&path).unwrap();
    img.crop(120, 20, 360, 360)
}

fn bench_edge(c: &mut Criterion) {
    let img = scene(360);
    let photo = crop_360();
    let cfg = EdgeConfig::default();
    let mut group = c.benchmark_group("edge_360");
    group.sample_size(10);
    group.bench_function("all_bases (photograph, the `edge` stage)", |b| {
        b.iter(|| edge::all_bases(&photo, None, &cfg))
    });
    let halved = EdgeConfig {
        propagation_halvings: 1,
        ..EdgeConfig::default()
    };
    group.bench_function(
        "all_bases (photograph, halved grid as on tiled levels)",
        |b| b.iter(|| edge::all_bases(&photo, None, &halved)),
    );
    group.bench_function("zhuo_sim", |b| b.iter(|| edge::zhuo_sim(&img, None, &cfg)));
    group.bench_function("variance_ratio", |b| {
        b.iter(|| edge::variance_ratio(&img, None, &cfg))
    });
    group.bench_function("structure_guided", |b| {
        b.iter(|| edge::structure_guided(&img, None, &cfg))
    });
    group.bench_function("all_bases", |b| {
        b.iter(|| edge::all_bases(&img, None, &cfg))
    });
    group.finish();
}

criterion_group!(benches, bench_edge);
criterion_main!(benches);

//! RTF inference on a 360×360 image: the shipped models on the inputs of the 360×360 crop of
//! the bundled photograph (what `dme estimate --timings` reports as `rtf`), and a model of the
//! `default` preset's shape (3 stages, 5×5 connectivity, full-depth (10) trees, feature
//! basis) on random inputs.

// The binary's allocator (src/main.rs), so the figures are what `dme` runs.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, Criterion};
use dme::internals::rtf::factors::{project_leaf, FactorLayout};
use dme::internals::rtf::{data, BaseInputs, Model, Preset, SplitTest, Stage, Tree};
use dme::Plane;

fn lcg(state: &mut u64) -> f32 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 40) as f32 / (1u64 << 24) as f32
}

/// A model with random split tests and plausible leaf parameters (learned pairwise Q sit near
/// the lower eigenvalue bound, unary q ≈ 1).
fn random_model(depth: usize) -> Model {
    let cfg = Preset::Default.config();
    let mut s = 7u64;
    let stages = (0..cfg.stages)
        .map(|m| {
            let layout = FactorLayout::new(cfg.connectivity, data::basis_map_count(&cfg, m));
            let channels = data::channel_count(&cfg, m);
            let trees = (0..layout.types())
                .map(|t| {
                    let mut tree = Tree::new(layout.initial_params(t, 2.5, cfg.lambda_min));
                    for _ in 0..depth {
                        for leaf in 0..tree.leaves() as u32 {
                            let test = SplitTest {
                                channel: (lcg(&mut s) * channels as f32) as u16 % channels as u16,
                                o1: ((lcg(&mut s) * 21.0) as i8 - 10, 0),
                                o2: None,
                                threshold: lcg(&mut s) * 4.0,
                            };
                            tree.split_leaf(leaf, test);
                        }
                    }
                    let pd = tree.param_dim;
                    for leaf in tree.params.chunks_mut(pd) {
                        for v in leaf.iter_mut() {
                            *v += 0.05 * (lcg(&mut s) - 0.5);
                        }
                        if t == 0 {
                            leaf[pd - 1] = 0.5 + lcg(&mut s);
                        }
                        project_leaf(leaf, t == 0, cfg.lambda_min, cfg.lambda_max);
                    }
                    tree
                })
                .collect();
            Stage { trees }
        })
        .collect();
    Model {
        config: cfg,
        stages,
    }
}

fn inputs(size: usize) -> BaseInputs {
    let mut s = 3u64;
    let k = 5;
    let mut plane = |lo: f32, span: f32| Plane::from_fn(size, size, |_, _| lo + span * lcg(&mut s));
    BaseInputs {
        radii: (0..k).map(|_| plane(0.5, 5.5)).collect(),
        rel_loglik: (0..k).map(|_| plane(-3.0, 3.0)).collect(),
        stats: vec![plane(-6.0, 4.0), plane(0.0, 0.3)],
        edge: Vec::new(),
    }
}

fn bench(c: &mut Criterion) {
    let model = random_model(10);
    let base = inputs(360);
    // The machine is shared: also report CPU time (user + system) per run, from /proc.
    let cpu = || -> f64 {
        let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
        let f: Vec<&str> = stat
            .rsplit(')')
            .next()
            .unwrap_or("")
            .split_whitespace()
            .collect();
        let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
        (ticks(11) + ticks(12)) / 100.0
    };
    let (c0, t0) = (cpu(), std::time::Instant::now());
    for _ in 0..5 {
        std::hint::black_box(model.predict_base(&base));
    }
    eprintln!(
        "per run: wall {:.3} s, CPU {:.3} s",
        t0.elapsed().as_secs_f64() / 5.0,
        (cpu() - c0) / 5.0
    );
    let mut g = c.benchmark_group("rtf");
    g.sample_size(10);
    g.bench_function("inference 360x360 (3 stages, depth 10)", |b| {
        b.iter(|| model.predict_base(&base))
    });
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/coffee.png");
    let photo = dme::internals::imageio::load_luminance(&path)
        .unwrap()
        .crop(120, 20, 360, 360);
    for (name, with_basis) in [("rtf", false), ("full", true)] {
        if let Some(shipped) = Model::embedded(with_basis) {
            let inputs =
                BaseInputs::compute(&photo, &shipped.config, &mut dme::Timings::default()).unwrap();
            g.bench_function(format!("photograph 360x360 (shipped {name} model)"), |b| {
                b.iter(|| shipped.predict_base(&inputs))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

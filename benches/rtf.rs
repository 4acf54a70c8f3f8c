//! RTF inference on a 360×360 image: the shipped models on the inputs of the 360×360 crop of
//! the bundled photograph (what `dme estimate --timings` reports as `rtf`), and a model of the
//! `default` preset's shape (3 stages, 5×5 connectivity, full-depth (10) trees, feature
//! basis) on random inputs. Training's two costs per round, on eight random 240×240 images
//! (the size of `dme synth` crops): one evaluation of the objective and its gradient (what
//! each L-BFGS step pays), and the split search of every factor type.

// The binary's allocator (src/main.rs), so the figures are what `dme` runs.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, Criterion};
use dme::internals::rtf::factors::{project_leaf, FactorLayout};
use dme::internals::rtf::objective::{evaluate, ImageState};
use dme::internals::rtf::split::{best_splits, SplitSettings};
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
    inputs_seeded(size, 3)
}

fn inputs_seeded(size: usize, seed: u64) -> BaseInputs {
    let mut s = seed;
    let k = 5;
    let mut plane = |lo: f32, span: f32| Plane::from_fn(size, size, |_, _| lo + span * lcg(&mut s));
    BaseInputs {
        radii: (0..k).map(|_| plane(0.5, 5.5)).collect(),
        rel_loglik: (0..k).map(|_| plane(-3.0, 3.0)).collect(),
        stats: vec![plane(-6.0, 4.0), plane(0.0, 0.3)],
        edge: Vec::new(),
        noise: Vec::new(),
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

/// Eight random 240×240 training images with the leaves of `trees` and μ, λ of one
/// evaluation stored (the split search reads them).
fn training_images(model: &Model, layout: &FactorLayout) -> Vec<ImageState> {
    let cfg = &model.config;
    let trees = &model.stages[0].trees;
    let mut images: Vec<ImageState> = (0..8)
        .map(|i| {
            let base = inputs_seeded(240, 11 + i);
            let truth: Vec<f32> = base.radii[0].data.iter().map(|r| 0.8 * r + 0.4).collect();
            ImageState::new(data::stage_inputs(&base, 0, None, cfg), truth, trees)
        })
        .collect();
    let params: Vec<Vec<f32>> = trees.iter().map(|t| t.params.clone()).collect();
    evaluate(
        &mut images,
        layout,
        &params,
        cfg.train.cg_tolerance,
        cfg.cg_max_iterations,
        true,
    );
    images
}

fn bench_training(c: &mut Criterion) {
    let mut g = c.benchmark_group("training");
    g.sample_size(10);
    // The objective at the last round's depth. CG starts at its own solution (as the later
    // steps of a round nearly do): the figure is the assembly, the gradient and the checks.
    let deep = random_model(9);
    let cfg = &deep.config;
    let layout = FactorLayout::new(cfg.connectivity, data::basis_map_count(cfg, 0));
    let mut images = training_images(&deep, &layout);
    let params: Vec<Vec<f32>> = deep.stages[0]
        .trees
        .iter()
        .map(|t| t.params.clone())
        .collect();
    let (tol, maxit) = (cfg.train.cg_tolerance, cfg.cg_max_iterations);
    g.bench_function("objective and gradient (8 × 240², depth-9 trees)", |b| {
        b.iter(|| evaluate(&mut images, &layout, &params, tol, maxit, true).loss)
    });
    // The split search of a middle round: 16 leaves per type, about 860 sampled factors each
    // (the shipped recipe's deepest round has some 1400 per leaf).
    let middle = random_model(4);
    let images = training_images(&middle, &layout);
    let trees = &middle.stages[0].trees;
    let t = &cfg.train;
    let settings = SplitSettings {
        seed: 5,
        candidates: t.candidates,
        thresholds: t.thresholds,
        min_samples_unary: t.min_samples_unary,
        min_samples_pairwise: t.min_samples_pairwise,
        sample_rate: t.split_sample_rate,
        samples_per_leaf: t.split_samples_per_leaf,
        lambda_min: cfg.lambda_min,
        lambda_max: cfg.lambda_max,
        channels: images[0].inputs.channels.len(),
    };
    g.bench_function(
        "split search, every factor type (8 × 240², depth-4 trees)",
        |b| {
            b.iter(|| {
                (0..layout.types())
                    .map(|k| best_splits(&images, &layout, k, &trees[k], &settings).len())
                    .sum::<usize>()
            })
        },
    );
    g.finish();
}

criterion_group!(benches, bench, bench_training);
criterion_main!(benches);

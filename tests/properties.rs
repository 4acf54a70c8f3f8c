//! Properties over inputs that vary widely, checked with proptest on small cases (the suite
//! stays fast): the blur operator's adjoint, maps finite and in range on arbitrary images, the
//! model file's round trip, and tiles that reassemble the image.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use dme::internals::blur::SpatialBlur;
use dme::internals::rtf::data::{basis_map_count, channel_count};
use dme::internals::rtf::factors::FactorLayout;
use dme::internals::rtf::{Node, SplitTest, Stage, Tree};
use dme::internals::tiling::tiles;
use dme::{EstimateOptions, Method, Model, Plane, Preset, Timings};

fn plane(
    width: usize,
    height: usize,
    range: std::ops::RangeInclusive<f32>,
) -> BoxedStrategy<Plane> {
    prop::collection::vec(range, width * height)
        .prop_map(move |data| Plane::from_vec(width, height, data))
        .boxed()
}

fn dot(a: &Plane, b: &Plane) -> f64 {
    a.data
        .iter()
        .zip(&b.data)
        .map(|(&x, &y)| x as f64 * y as f64)
        .sum()
}

/// A map of radii in the blur's range, and two images of its size.
fn blur_case() -> impl Strategy<Value = (Plane, Plane, Plane)> {
    (4usize..=28, 4usize..=28).prop_flat_map(|(w, h)| {
        (
            plane(w, h, 0.0..=7.0),
            plane(w, h, -1.0..=1.0),
            plane(w, h, -1.0..=1.0),
        )
    })
}

/// A luminance image in [0, 1]: noise, a constant (a homogeneous region), or noise over a step.
fn image() -> impl Strategy<Value = Plane> {
    (24usize..=48, 24usize..=48, 0u8..3, 0.0f32..=1.0).prop_flat_map(|(w, h, kind, level)| {
        plane(w, h, 0.0..=1.0).prop_map(move |noise| match kind {
            0 => noise,
            1 => Plane::filled(w, h, level),
            _ => Plane::from_fn(w, h, |x, y| {
                let step = if x < w / 2 { level } else { 1.0 - level };
                (step + 0.05 * (noise.get(x, y) - 0.5)).clamp(0.0, 1.0)
            }),
        })
    })
}

/// A finite f32 of any magnitude, from its bits.
fn finite(rng: &mut ChaCha8Rng) -> f32 {
    loop {
        let v = f32::from_bits(rng.random());
        if v.is_finite() {
            return v;
        }
    }
}

/// A model of `preset`'s configuration with random trees (complete, of depth up to
/// `max_depth`, in breadth-first order) and random leaf parameters.
fn random_model(preset: Preset, max_depth: u32, seed: u64) -> Model {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let config = preset.config();
    let stages = (0..config.stages)
        .map(|m| {
            let layout = FactorLayout::new(config.connectivity, basis_map_count(&config, m));
            let channels = channel_count(&config, m);
            let trees = (0..layout.types())
                .map(|t| {
                    let depth = rng.random_range(0..=max_depth);
                    let splits = (1usize << depth) - 1;
                    let leaves = 1usize << depth;
                    let mut offset = || (rng.random_range(-10..=10), rng.random_range(-10..=10));
                    let mut nodes = Vec::new();
                    for i in 0..splits {
                        let o1 = offset();
                        let o2 = offset();
                        let test = SplitTest {
                            channel: (i % channels) as u16,
                            o1,
                            o2: (i % 2 == 1).then_some(o2),
                            threshold: 0.0,
                        };
                        nodes.push(Node::Split {
                            test,
                            left: (2 * i + 1) as u32,
                            right: (2 * i + 2) as u32,
                        });
                    }
                    nodes.extend((0..leaves).map(|l| Node::Leaf(l as u32)));
                    for node in &mut nodes {
                        if let Node::Split { test, .. } = node {
                            test.threshold = finite(&mut rng);
                        }
                    }
                    let param_dim = layout.param_dim(t);
                    Tree {
                        nodes,
                        params: (0..leaves * param_dim).map(|_| finite(&mut rng)).collect(),
                        param_dim,
                    }
                })
                .collect();
            Stage { trees }
        })
        .collect();
    Model { config, stages }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// ⟨B x, y⟩ = ⟨x, Bᵀ y⟩ for the spatially varying disk blur the deblurring and its
    /// evaluation use, mirror borders included.
    #[test]
    fn the_blur_adjoint_is_its_transpose((map, x, y) in blur_case()) {
        let b = SpatialBlur::new(&map).unwrap();
        let lhs = dot(&b.blur(&x), &y);
        let rhs = dot(&x, &b.blur_adjoint(&y));
        let scale = dot(&x, &x).sqrt() * dot(&y, &y).sqrt();
        prop_assert!(
            (lhs - rhs).abs() <= 1e-5 * scale.max(1e-12),
            "⟨Bx, y⟩ = {lhs}, ⟨x, Bᵀy⟩ = {rhs}"
        );
    }

    /// Cores of the tiles partition the image, and pasting each tile's core back from its
    /// outer rectangle rebuilds it exactly.
    #[test]
    fn tiles_crop_and_paste_back_to_the_image(
        w in 1usize..160,
        h in 1usize..160,
        core in 1usize..64,
        margin in 0usize..24,
        seed in any::<u64>(),
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let image = Plane::from_fn(w, h, |_, _| rng.random());
        let mut whole = Plane::filled(w, h, f32::NAN);
        let mut covered = vec![0u32; w * h];
        for tile in tiles(w, h, core, margin) {
            prop_assert!(tile.outer_x <= tile.core_x && tile.outer_y <= tile.core_y);
            prop_assert!(tile.core_x + tile.core_w <= tile.outer_x + tile.outer_w);
            prop_assert!(tile.core_y + tile.core_h <= tile.outer_y + tile.outer_h);
            tile.paste_core(&tile.outer_of(&image), &mut whole);
            prop_assert_eq!(tile.core_of(&whole), tile.core_of(&image));
            for y in tile.core_y..tile.core_y + tile.core_h {
                for x in tile.core_x..tile.core_x + tile.core_w {
                    covered[y * w + x] += 1;
                }
            }
        }
        prop_assert!(covered.iter().all(|&c| c == 1), "cores do not partition the image");
        prop_assert_eq!(whole, image);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(8))]

    /// Writing a model and reading it back gives the same model, whatever its trees.
    #[test]
    fn a_model_file_reads_back_identical(
        preset in prop_oneof![Just(Preset::Default), Just(Preset::Paper), Just(Preset::Tiny)],
        max_depth in 0u32..=4,
        seed in any::<u64>(),
    ) {
        let model = random_model(preset, max_depth, seed);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.rtf");
        model.save(&path).unwrap();
        let back = Model::load(&path).unwrap();
        prop_assert_eq!(back, model);
    }

    /// Every method's map of an arbitrary small image is finite, of the image's size and in
    /// [0.5, max radius] px, and its confidence is in [0, 1].
    #[test]
    fn maps_are_finite_and_in_range(
        image in image(),
        method in prop::sample::select(Method::ALL.to_vec()),
    ) {
        let model = Model::embedded(method == Method::Full);
        let options = EstimateOptions {
            confidence: vec![dme::Cue::default()],
            ..Default::default()
        };
        let estimate = dme::estimate_with_confidence(
            &image,
            method,
            &options,
            model.as_ref(),
            &mut Timings::default(),
            &mut Vec::new(),
        )
        .unwrap();
        let map = &estimate.map;
        prop_assert_eq!((map.width(), map.height()), (image.width, image.height));
        let (lo, hi) = (0.5, options.pyramid.max_radius);
        for &r in &map.radii().data {
            prop_assert!(r.is_finite() && (lo..=hi).contains(&r), "{method}: radius {r}");
        }
        for &c in &estimate.confidence[0].data {
            prop_assert!((0.0..=1.0).contains(&c), "{method}: confidence {c}");
        }
    }
}

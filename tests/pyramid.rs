//! The scale pyramid through the library and the binary: large blur is read from a coarse
//! level, sharp detail from the fine one, the map comes back at the input's size, and a large
//! photograph stays within a memory bound.

use dme::internals::pyramid::{LevelReport, PyramidOptions};
use dme::{EstimateOptions, Method, Plane, Timings};

use crate::hostile::limited_dme;

fn scene(side: usize, seed: u64) -> Plane {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    // The same dead-leaves scene at 4× scale: 4× larger discs, as a photograph of it would be.
    let cfg = dme::internals::dataset::synthetic::DeadLeavesConfig::default();
    dme::internals::dataset::synthetic::dead_leaves_scaled(side / 4, 4, &cfg, &mut rng)
        .map(dme::internals::imageio::transfer::srgb_to_linear)
}

fn ml_map(image: &Plane) -> (Plane, Vec<LevelReport>) {
    let options = EstimateOptions {
        pyramid: PyramidOptions::default(),
        ..EstimateOptions::default()
    };
    let mut reports = Vec::new();
    let map = dme::internals::pipeline::estimate_with_levels(
        image,
        Method::Ml,
        &options,
        None,
        &mut Timings::default(),
        &mut reports,
    )
    .unwrap()
    .into_radii();
    (map, reports)
}

fn median(p: &Plane) -> f32 {
    let mut v = p.data.clone();
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

#[test]
fn a_20_px_blur_is_read_from_a_coarse_level_and_sharp_detail_from_the_fine_one() {
    // 1024² so that the pyramid has a level (128², up to 48 px) that reads 20 px inside its range.
    let big = scene(1024, 3);
    let blurred =
        dme::internals::blur::gather_blur_up_to(&big, &Plane::filled(1024, 1024, 20.0), 20.0)
            .unwrap();
    let (map, levels) = ml_map(&blurred);
    assert_eq!((map.width, map.height), (1024, 1024));
    let m = median(&map);
    assert!((m - 20.0).abs() < 4.0, "median {m} for a 20 px blur");
    // The finest level was hardly asked for.
    let fine = levels.iter().find(|l| l.level == 0).unwrap();
    assert!(fine.needed < 0.2, "{levels:?}");
    // A sharp scene reads in focus, from the finest level.
    let (map, levels) = ml_map(&scene(512, 3));
    let m = median(&map);
    assert!(m < 1.5, "median {m} for a sharp scene");
    let fine = levels.iter().find(|l| l.level == 0).unwrap();
    assert!(fine.needed > 0.8, "{levels:?}");
}

#[test]
fn a_24_megapixel_photograph_stays_within_the_memory_bound() {
    let dir = tempfile::tempdir().unwrap();
    let photo = dir.path().join("big.png");
    // 6000×4000: smooth shapes and fine stripes, quick to encode.
    let img = image::GrayImage::from_fn(6000, 4000, |x, y| {
        let v = ((x / 37 + y / 53) % 2) * 120 + ((x + 2 * y) % 7) * 12;
        image::Luma([v as u8])
    });
    img.save(&photo).unwrap();
    let out = dir.path().join("big.exr");
    let o = limited_dme(&dir.path().join("cache"))
        .args(["estimate", "-m", "ml", "--work-size", "1"])
        .arg(&photo)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", crate::util::stderr(&o));
    let map = dme::internals::imageio::read_map(
        &out,
        dme::internals::imageio::MapCheck::of_size(6000, 4000),
    )
    .unwrap();
    assert!(map.data.iter().all(|r| r.is_finite() && *r >= 0.5));
}

#[test]
fn the_edge_propagation_is_solved_halved_on_levels_above_the_tiling_size_only() {
    use dme::internals::pyramid::{EdgeGrid, HALVED_EDGE_GRID_ABOVE_PIXELS};
    let map = |image: &Plane, edge_grid: EdgeGrid| {
        let options = EstimateOptions {
            pyramid: PyramidOptions {
                max_radius: 6.0,
                edge_grid,
                ..PyramidOptions::default()
            },
            ..EstimateOptions::default()
        };
        dme::estimate(
            image,
            Method::ZhuoSim,
            &options,
            None,
            &mut Timings::default(),
        )
        .unwrap()
        .radii()
        .clone()
    };
    // Just above the size where levels are tiled and, by default, halved.
    let side = (HALVED_EDGE_GRID_ABOVE_PIXELS as f64).sqrt() as usize;
    let large = scene(side + 4, 3);
    assert!(large.len() > HALVED_EDGE_GRID_ABOVE_PIXELS);
    let small = large.crop(0, 0, 240, 200);
    for (image, halved_by_default) in [(&small, false), (&large, true)] {
        let (auto, full, halved) = (
            map(image, EdgeGrid::Auto),
            map(image, EdgeGrid::Full),
            map(image, EdgeGrid::Halved),
        );
        let (same, other) = if halved_by_default {
            (&halved, &full)
        } else {
            (&full, &halved)
        };
        assert_eq!(&auto, same, "{}×{}", image.width, image.height);
        assert_ne!(&auto, other, "{}×{}", image.width, image.height);
    }
}

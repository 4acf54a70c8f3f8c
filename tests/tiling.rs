//! Tiled estimation (src/tiling.rs) against the whole image: the shipped RTF model run on
//! overlapping tiles with the photograph's noise level gives the same map as one run, to far
//! below the map's own error.

use dme::internals::rtf::Model;
use dme::internals::tiling::{estimate_tiled, FEATURE_MARGIN};
use dme::Plane;
use dme::Timings;

fn photograph() -> Plane {
    let img = dme::internals::imageio::load_luminance(&crate::util::fixture("coffee.png")).unwrap();
    img.crop(40, 20, 300, 260)
}

#[test]
fn the_rtf_on_tiles_matches_the_whole_image() {
    let img = photograph();
    let mut model = Model::embedded(false).expect("shipped RTF model");
    let sigma = dme::internals::likelihood::noise::estimate_noise_sigma(&img);
    model.config.likelihood.noise_sigma = Some(sigma);
    let mut t = Timings::default();
    let whole = model.estimate(&img, &mut t).unwrap();
    // Small cores so that every pixel is near a tile border somewhere.
    let tiled = estimate_tiled(&img, 100, FEATURE_MARGIN, |tile| {
        model.estimate(tile, &mut Timings::default())
    })
    .unwrap();
    let diffs: Vec<f32> = whole
        .data
        .iter()
        .zip(&tiled.data)
        .map(|(a, b)| (a - b).abs())
        .collect();
    let max = diffs.iter().cloned().fold(0f32, f32::max);
    let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
    // A tile's last row and column join its curve lattice (DESIGN.md §2), so the feature at
    // the far end of its margin differs from the whole image's; the CRF carries a trace of that
    // into the core (largest 0.004 px on this image).
    assert!(
        max < 5e-3 && mean < 1e-5,
        "tiled vs whole: max {max}, mean {mean}"
    );
}

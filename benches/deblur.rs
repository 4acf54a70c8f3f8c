//! Deblurring (paper §5.1) of a 360×360 RGB crop of the bundled photograph with its full-method
//! map. The map is estimated once, outside the measurement.

// The binary's allocator (src/main.rs), so the figures are what `dme` runs.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, Criterion};
use dme::internals::apps::{deblur_image, DeblurConfig};
use dme::internals::pipeline::{estimate, EstimateOptions, Method};

fn deblur(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/coffee.png");
    let mut image = dme::internals::imageio::load_image(&path).unwrap();
    for ch in &mut image.channels {
        *ch = ch.crop(120, 20, 360, 360);
    }
    let luminance = image.encoded_luminance();
    let model = dme::internals::rtf::Model::embedded(true).unwrap();
    let map = estimate(
        &luminance,
        Method::Full,
        &EstimateOptions::default(),
        Some(&model),
        &mut dme::Timings::default(),
    )
    .unwrap()
    .into_radii();
    let mut g = c.benchmark_group("deblur_360_rgb");
    g.sample_size(10);
    let spec_b = DeblurConfig {
        map_erosion: 0,
        in_focus_blur: 0.0,
        ..DeblurConfig::default()
    };
    for (name, cfg) in [("default", DeblurConfig::default()), ("spec_b", spec_b)] {
        g.bench_function(name, |b| {
            b.iter(|| deblur_image(&image, &map, &cfg).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, deblur);
criterion_main!(benches);

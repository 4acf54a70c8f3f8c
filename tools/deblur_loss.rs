//! Probe: where does deblurring with the full method's map lose against the true map? Over the
//! first N images of a dataset with sharp references, the squared error of the deblurred image
//! with our map minus that with the true map, per pixel class: in focus (true r < 1) by our
//! radius there, and defocused (true r ≥ 1). Deblurring uses DESIGN.md §7's plain B (no map erosion).
//!
//! `cargo run --release --example deblur_loss -- DATASET N [MODEL]` (default: the shipped full
//! model).
use dme::internals::pipeline::{estimate, EstimateOptions, Method};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let ds = dme::internals::dataset::Dataset::open(std::path::Path::new(&a[1])).unwrap();
    let n: usize = a[2].parse().unwrap();
    let full = match a.get(3) {
        Some(path) => dme::internals::rtf::Model::load(std::path::Path::new(path)).unwrap(),
        None => dme::internals::rtf::Model::embedded(true).unwrap(),
    };
    let opts = EstimateOptions::default();
    // DESIGN.md §7's plain B, with no map erosion: what the README's breakdown measured.
    let cfg = dme::internals::apps::deblur::DeblurConfig {
        map_erosion: 0,
        in_focus_blur: 0.0,
        ..Default::default()
    };
    let bins = [0.0f32, 0.75, 1.0, 1.5, 2.5, 99.0];
    let mut excess = vec![0f64; bins.len()]; // last = true r >= 1
    let mut count = vec![0usize; bins.len()];
    let mut tot_pix = 0usize;
    for e in ds.split(None).take(n) {
        let blurry = dme::internals::imageio::load_image(&ds.image_path(e)).unwrap();
        let sharp =
            dme::internals::imageio::load_image(&ds.dir.join(e.sharp.as_ref().unwrap())).unwrap();
        let lum = blurry.encoded_luminance();
        let gt = ds.ground_truth(e).unwrap();
        let ours = estimate(
            &lum,
            Method::Full,
            &opts,
            Some(&full),
            &mut dme::Timings::default(),
        )
        .unwrap()
        .into_radii();
        let (xo, _) =
            dme::internals::apps::deblur::deblur_planes(&blurry.channels, &ours, &cfg).unwrap();
        let (xt, _) =
            dme::internals::apps::deblur::deblur_planes(&blurry.channels, &gt, &cfg).unwrap();
        for i in 0..gt.data.len() {
            let mut d = 0f64;
            for c in 0..3 {
                let s = sharp.channels[c].data[i] as f64;
                d += (xo[c].data[i] as f64 - s).powi(2) - (xt[c].data[i] as f64 - s).powi(2);
            }
            let k = if gt.data[i] >= 1.0 {
                bins.len() - 1
            } else {
                (0..bins.len() - 1)
                    .find(|&k| ours.data[i] < bins[k + 1])
                    .unwrap()
            };
            excess[k] += d;
            count[k] += 1;
        }
        tot_pix += gt.data.len();
    }
    let total: f64 = excess.iter().sum();
    for k in 0..bins.len() {
        let name = if k == bins.len() - 1 {
            "true r>=1".to_string()
        } else {
            format!("r<1, ours [{}, {})", bins[k], bins[k + 1])
        };
        println!(
            "{name:28} pixels {:5.1}%  excess SSE share {:6.1}%  per pixel {:.2e}",
            100.0 * count[k] as f64 / tot_pix as f64,
            100.0 * excess[k] / total,
            excess[k] / count[k].max(1) as f64
        );
    }
}

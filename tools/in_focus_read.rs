//! Probe behind `DeblurConfig::in_focus_blur`: what the full method reads on all-in-focus
//! photographs, and how much deblurring with that map changes them. Per photograph: quartiles
//! of the estimated radius, and the PSNR of the image deblurred with its own map against
//! itself, with the in-focus blur off (c = 0) and at the default; then the same over all of them.
//!
//! `cargo run --release --example in_focus_read -- ../shared/data/sharp/kodak24/*.png`
use dme::internals::apps::{deblur_planes, metrics::psnr, DeblurConfig};
use dme::internals::imageio::load_image;

fn quartiles(values: &mut [f32]) -> [f32; 3] {
    values.sort_by(f32::total_cmp);
    [0.25, 0.5, 0.75].map(|f| values[((values.len() - 1) as f64 * f) as usize])
}

fn main() {
    let model = dme::internals::rtf::Model::embedded(true).expect("the shipped full model");
    let settings = [0.0, DeblurConfig::default().in_focus_blur];
    let mut psnr_sum = [0.0f64; 2];
    let mut radii = Vec::new();
    let paths: Vec<String> = std::env::args().skip(1).collect();
    for path in &paths {
        let image = load_image(std::path::Path::new(path)).unwrap();
        let map = model
            .estimate(&image.encoded_luminance(), &mut dme::Timings::default())
            .unwrap();
        let [q1, median, q3] = quartiles(&mut map.data.clone());
        let mut line = format!("{path}: radius {q1:.2} / {median:.2} / {q3:.2}");
        for (sum, c) in psnr_sum.iter_mut().zip(settings) {
            let cfg = DeblurConfig {
                in_focus_blur: c,
                ..DeblurConfig::default()
            };
            let (out, _) = deblur_planes(&image.channels, &map, &cfg).unwrap();
            let p = psnr(&out, &image.channels);
            *sum += p;
            line += &format!(", deblurred (c = {c}) {p:.2} dB");
        }
        println!("{line}");
        radii.extend_from_slice(&map.data);
    }
    let [q1, median, q3] = quartiles(&mut radii);
    println!("all pixels: radius quartiles {q1:.2} / {median:.2} / {q3:.2}");
    for (sum, c) in psnr_sum.iter().zip(settings) {
        println!(
            "mean PSNR of the deblurred photograph against itself, c = {c}: {:.2} dB",
            sum / paths.len().max(1) as f64
        );
    }
}

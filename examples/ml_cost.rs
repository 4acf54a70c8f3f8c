// Cost probe: the likelihood on a 360×360 crop with a given max_iterations / r_step.
use dme::likelihood::{compute_feature, LikelihoodConfig};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let img = dme::imageio::load_luminance(std::path::Path::new(&a[1])).unwrap();
    let img = img.crop(0, 0, 360, 360);
    let cfg = LikelihoodConfig {
        k: 1,
        max_iterations: a[2].parse().unwrap(),
        r_step: a[3].parse().unwrap(),
        ..Default::default()
    };
    let mut t = dme::Timings::default();
    let f = compute_feature(&img, &cfg, &mut t).unwrap();
    eprintln!("{}", t.report());
    println!("mean {}", f.radii[0].mean());
}

//! Probe: which added disk radius a makes disk(r) then disk(a) closest to disk(F·r)? On a
//! dead-leaves texture in linear light, PSNR against the F·r blur for the second-moment rule
//! a = r·√(F² − 1) (the one `dme magnify` uses), the support rule a = (F − 1)·r, and the best
//! a on a 0.05 px grid.
//!
//! `cargo run --release --example magnify_rule`
use dme::internals::blur::gather_blur_up_to;
use dme::internals::dataset::synthetic::deadleaves::{dead_leaves, DeadLeavesConfig};
use dme::Plane;
use rand::SeedableRng;

fn main() {
    let n = 200;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let sharp = dead_leaves(n, &DeadLeavesConfig::default(), &mut rng);
    let blur = |img: &Plane, r: f32| gather_blur_up_to(img, &Plane::filled(n, n, r), 64.0).unwrap();
    // The border, where the mirror extension makes composition inexact, is left out.
    let psnr = |a: &Plane, b: &Plane| {
        let m = 40;
        let (a, b) = (
            a.crop(m, m, n - 2 * m, n - 2 * m),
            b.crop(m, m, n - 2 * m, n - 2 * m),
        );
        dme::internals::apps::metrics::psnr(&[a], &[b])
    };
    println!("   r     F   moment a / dB    support a / dB    best a / dB");
    for &r in &[1.0f32, 1.5, 2.0, 3.0, 4.0] {
        let once = blur(&sharp, r);
        for &f in &[1.5f32, 2.0, 3.0] {
            let target = blur(&sharp, f * r);
            let score = |a: f32| psnr(&blur(&once, a), &target);
            let moment = r * (f * f - 1.0).sqrt();
            let support = (f - 1.0) * r;
            let (mut best, mut best_db) = (0.0, f64::MIN);
            let mut a = 0.5f32;
            while a <= f * r {
                let db = score(a);
                if db > best_db {
                    (best, best_db) = (a, db);
                }
                a += 0.05;
            }
            println!(
                "{r:5.1} {f:5.1}   {moment:5.2} {:6.2}     {support:5.2} {:6.2}     {best:5.2} {best_db:6.2}",
                score(moment),
                score(support)
            );
        }
    }
}

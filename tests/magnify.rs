//! `dme magnify`: on a scene rendered with occlusion at known radii, magnifying its blur by F
//! with the true map comes close to the same scene rendered at F times the radii.

use std::path::Path;

use dme::internals::dataset::realistic::rgbd::{render_layered, RgbdScene, ThinLens};
use dme::internals::dataset::synthetic::deadleaves::{dead_leaves, DeadLeavesConfig};
use dme::internals::imageio::transfer::linear_to_srgb;
use dme::internals::imageio::{load_image, write_exr, write_grey_png};
use dme::Plane;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::util::{assert_one_line_error, dme};

/// Side of the test image, and the margin rendered around it so the blur at its border sees
/// the scene.
const SIDE: usize = 96;
const MARGIN: usize = 14;

/// A sharp subject in focus (signed radius 0) in front of a background sloping away from
/// −`near` to −`far` px (negative: behind the focal plane), linear light.
fn scene(near: f32, far: f32) -> RgbdScene {
    let n = SIDE + 2 * MARGIN;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let cfg = DeadLeavesConfig::default();
    let back = dead_leaves(n, &cfg, &mut rng);
    let front = dead_leaves(n, &cfg, &mut rng);
    let c = n as f32 / 2.0;
    let inside = |x: usize, y: usize| {
        let (dx, dy) = (x as f32 - c + 10.0, y as f32 - c);
        let angle = dy.atan2(dx);
        (dx * dx + dy * dy).sqrt() < 26.0 + 6.0 * (3.0 * angle).sin()
    };
    let image = Plane::from_fn(n, n, |x, y| {
        let v = if inside(x, y) {
            front.get(x, y)
        } else {
            back.get(x, y)
        };
        dme::internals::imageio::transfer::srgb_to_linear(v)
    });
    let disparity = Plane::from_fn(n, n, |x, y| {
        if inside(x, y) {
            0.0
        } else {
            -(near + (far - near) * x as f32 / (n - 1) as f32)
        }
    });
    RgbdScene::new("magnify", vec![image], disparity).unwrap()
}

/// The scene rendered with radii κ·|d| (κ = `kappa`), cropped: (sRGB-encoded image, radii).
fn render(scene: &RgbdScene, kappa: f32) -> (Plane, Plane) {
    let lens = ThinLens {
        focus_disparity: 0.0,
        kappa,
    };
    let r = render_layered(scene, lens, 0.05);
    (
        r.image[0]
            .crop(MARGIN, MARGIN, SIDE, SIDE)
            .map(linear_to_srgb),
        r.ground_truth.crop(MARGIN, MARGIN, SIDE, SIDE),
    )
}

fn magnify(input: &Path, map: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    dme()
        .arg("magnify")
        .arg(input)
        .arg("--map")
        .arg(map)
        .arg("-o")
        .arg(out)
        .args(extra)
        .output()
        .expect("run dme")
}

#[test]
fn magnified_blur_matches_the_scene_rendered_at_f_times_the_radii() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene(1.0, 2.5);
    for factor in [2.0f32, 1.5] {
        let (blurry, radii) = render(&scene, 1.0);
        let (target, _) = render(&scene, factor);
        let (input, map, out) = (
            dir.path().join("blurry.png"),
            dir.path().join("map.exr"),
            dir.path().join("magnified.png"),
        );
        write_grey_png(&input, &blurry, 16).unwrap();
        write_exr(&map, &radii).unwrap();
        let f = factor.to_string();
        let o = magnify(&input, &map, &out, &["--factor", &f, "--in-focus", "0.5"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let magnified = load_image(&out).unwrap();
        assert_eq!(magnified.bit_depth, 16);
        let psnr =
            dme::internals::apps::metrics::psnr(&magnified.channels, std::slice::from_ref(&target));
        let before = dme::internals::apps::metrics::psnr(
            std::slice::from_ref(&blurry),
            std::slice::from_ref(&target),
        );
        eprintln!("F = {factor}: PSNR {psnr:.2} dB against the F× render (input {before:.2} dB)");
        assert!(psnr >= 30.0, "F = {factor}: PSNR {psnr:.2} dB");
        assert!(
            psnr > before + 3.0,
            "F = {factor}: {psnr:.2} vs {before:.2}"
        );
        // The subject in focus is untouched.
        let input_values = load_image(&input).unwrap().channels[0].clone();
        for (i, &r) in radii.data.iter().enumerate() {
            if r <= 0.5 {
                assert_eq!(magnified.channels[0].data[i], input_values.data[i]);
            }
        }
    }
}

#[test]
fn magnify_bad_flags_fail_clearly_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    let map = dir.path().join("map.exr");
    write_grey_png(&input, &Plane::filled(16, 12, 0.5), 8).unwrap();
    write_exr(&map, &Plane::filled(16, 12, 2.0)).unwrap();
    let out = dir.path().join("out.png");
    for (extra, needle) in [
        (&["--factor", "9"][..], "--factor"),
        (&["--factor", "0.5"][..], "--factor"),
        (&["--max-added", "0"][..], "--max-added"),
        (&["--max-added", "1000"][..], "--max-added"),
        (&["--in-focus=-1"][..], "--in-focus"),
        (&["--in-focus", "7"][..], "--in-focus"),
    ] {
        let o = magnify(&input, &map, &out, extra);
        assert_one_line_error(&o, needle);
        assert!(!out.exists());
    }
    // The output may be neither the photograph nor the map.
    let o = magnify(&input, &map, &input, &[]);
    assert_one_line_error(&o, "in.png");
    let o = magnify(&input, &map, &map, &[]);
    assert_one_line_error(&o, "map.exr");
    // A map of the wrong size.
    let small = dir.path().join("small.exr");
    write_exr(&small, &Plane::filled(15, 12, 1.0)).unwrap();
    let o = magnify(&input, &small, &out, &[]);
    assert_one_line_error(&o, "15×12");
    assert!(!out.exists());
    // And a good run writes it.
    let o = magnify(&input, &map, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let flat = load_image(&out).unwrap();
    assert!(flat.channels[0]
        .data
        .iter()
        .all(|&v| (v - 0.5).abs() < 1.5 / 255.0));
}

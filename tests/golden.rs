//! Golden maps: `dme estimate` on a fixed 128×128 crop of the bundled photograph, for the `ml`,
//! `rtf` and `full` methods, against the maps checked in under `fixtures/golden/`. Any change
//! that moves a radius by more than [`TOLERANCE`] fails; thread counts do not. The maps are
//! those of the AVX2 path: the portable one (`DME_SIMD=portable`) moves the `ml` and `rtf` maps
//! by more (docs/DESIGN.md §12).
//!
//! `REGENERATE=1 cargo test --release golden` rewrites the golden maps (after an intended
//! change, or when the shipped models are retrained). A failing comparison writes the golden
//! map, the new one and their difference side by side into the test's scratch folder.

use std::path::{Path, PathBuf};

use dme::internals::imageio::{read_map, write_grey_png, MapCheck};
use dme::Plane;

use crate::util::{dme, fixture, stderr};

/// Largest difference, px, between a map and its golden map.
const TOLERANCE: f32 = 1e-3;
/// The crop of `fixtures/coffee.png`: cup, spoon and saucer, sharp and blurred parts.
const CROP: (u32, u32, u32, u32) = (272, 176, 128, 128);

fn regenerate() -> bool {
    std::env::var_os("REGENERATE").is_some_and(|v| v == "1")
}

fn golden_path(method: &str) -> PathBuf {
    fixture("golden").join(format!("{method}.exr"))
}

/// The crop as an 8-bit RGB PNG (the photograph's own values).
fn write_crop(path: &Path) {
    let photo = image::open(fixture("coffee.png")).unwrap().to_rgb8();
    let (x, y, w, h) = CROP;
    image::imageops::crop_imm(&photo, x, y, w, h)
        .to_image()
        .save(path)
        .unwrap();
}

/// Golden, new and 100×|difference| side by side, radii as grey (6 px = white).
fn write_side_by_side(path: &Path, golden: &Plane, new: &Plane) {
    let (w, h) = (golden.width, golden.height);
    let panel = |x: usize, y: usize| -> f32 {
        let (p, x) = (x / w, x % w);
        match p {
            0 => golden.get(x, y) / 6.0,
            1 => new.get(x, y) / 6.0,
            _ => 100.0 * (new.get(x, y) - golden.get(x, y)).abs(),
        }
        .clamp(0.0, 1.0)
    };
    write_grey_png(path, &Plane::from_fn(3 * w, h, panel), 8).unwrap();
}

fn check_golden(method: &str) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("coffee-crop.png");
    write_crop(&input);
    let out = dir.path().join(format!("{method}.exr"));
    // Relative names, so the map's metadata names the crop, not the scratch folder.
    let o = dme()
        .current_dir(dir.path())
        .args([
            "estimate",
            "coffee-crop.png",
            "-o",
            &format!("{method}.exr"),
        ])
        .args(["--method", method])
        .output()
        .unwrap();
    assert!(o.status.success(), "{method}: {}", stderr(&o));
    let golden = golden_path(method);
    if regenerate() {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        std::fs::copy(&out, &golden).unwrap();
        eprintln!("golden: rewrote {}", golden.display());
        return;
    }
    assert!(
        golden.exists(),
        "{} is missing: run REGENERATE=1 cargo test --release golden",
        golden.display()
    );
    let (_, _, w, h) = CROP;
    let check = MapCheck::of_size(w as usize, h as usize);
    let new = read_map(&out, check).unwrap();
    let want = read_map(&golden, check).unwrap();
    let (worst, at) = new
        .data
        .iter()
        .zip(&want.data)
        .map(|(a, b)| (a - b).abs())
        .enumerate()
        .fold(
            (0.0f32, 0),
            |(m, j), (i, d)| if d > m { (d, i) } else { (m, j) },
        );
    eprintln!("golden: {method} within {worst} px of its golden map");
    if worst > TOLERANCE {
        let scratch = Path::new(env!("CARGO_TARGET_TMPDIR")).join("golden");
        std::fs::create_dir_all(&scratch).unwrap();
        let picture = scratch.join(format!("{method}-golden-new-diff.png"));
        write_side_by_side(&picture, &want, &new);
        panic!(
            "{method}: the map differs from {} by {worst} px at ({}, {}) (tolerance {TOLERANCE}); \
             golden | new | 100×difference: {}. If the change is intended: REGENERATE=1 cargo \
             test --release golden",
            golden.display(),
            at % w as usize,
            at / w as usize,
            picture.display()
        );
    }
}

#[test]
fn golden_map_ml() {
    check_golden("ml");
}

#[test]
fn golden_map_rtf() {
    check_golden("rtf");
}

#[test]
fn golden_map_full() {
    check_golden("full");
}

//! The realistic benchmark sets (DESIGN.md §6): determinism, layout, ground-truth range, the cache
//! of the bundled set, and the light-field set when `../shared/data/lightfield` is present.
//! (The CLI wiring of these sets belongs to `dme synth` / `dme eval`; these tests call the
//! library that the CLI calls.)

use std::path::PathBuf;

use crate::util::tree;

use dme::internals::dataset::realistic::{
    bundled_realistic_set, write_realistic_set, RealisticOptions, COMPLETE_MARKER,
};
use dme::internals::dataset::synthetic::BlurSpace;
use dme::internals::dataset::Dataset;

fn small(seed: u64) -> RealisticOptions {
    RealisticOptions {
        seed,
        count: 3,
        size: 64,
        ..RealisticOptions::default()
    }
}

#[test]
fn same_seed_gives_the_same_bytes_and_another_seed_does_not() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    write_realistic_set(a.path(), &small(7), false).unwrap();
    write_realistic_set(b.path(), &small(7), false).unwrap();
    write_realistic_set(c.path(), &small(8), false).unwrap();
    let (ta, tb, tc) = (tree(a.path()), tree(b.path()), tree(c.path()));
    // 3 images × (image, truth, sharp) × (clean, noisy) + 2 manifests.
    assert_eq!(ta.len(), 3 * 3 * 2 + 2);
    assert!(ta == tb, "same seed, different files");
    assert!(ta != tc, "different seeds, same files");
}

#[test]
fn both_datasets_open_and_hold_what_the_benchmark_needs() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RealisticOptions {
        blur_space: BlurSpace::Encoded,
        ..small(3)
    };
    write_realistic_set(dir.path(), &opts, false).unwrap();
    let clean = Dataset::open(&dir.path().join("clean")).unwrap();
    let noisy = Dataset::open(&dir.path().join("noisy")).unwrap();
    assert_eq!(clean.manifest.entries.len(), 3);
    for (ce, ne) in clean.manifest.entries.iter().zip(&noisy.manifest.entries) {
        assert_eq!(ce.id, ne.id);
        assert_eq!((ce.kind.as_str(), ce.split.as_str()), ("rgbd", "test"));
        assert_eq!(ce.noise_sigma, 0.0);
        assert!((ne.noise_sigma - 1.0 / 255.0).abs() < 1e-9);
        let gt = clean.ground_truth(ce).unwrap();
        assert_eq!((gt.width, gt.height), (64, 64));
        let (lo, hi) = gt.min_max();
        assert!(lo >= 0.5 && hi <= 6.0, "{lo}..{hi}");
        assert!(hi > lo, "a crop of the scene has more than one depth");
        // RGB images; the noisy copy differs by about σ = 1/255 (8-bit rounding on top).
        let ci = dme::internals::imageio::load_image(&clean.image_path(ce)).unwrap();
        let ni = dme::internals::imageio::load_image(&noisy.image_path(ne)).unwrap();
        assert_eq!(ci.channels.len(), 3);
        let diffs: Vec<f32> = ci.channels[1]
            .data
            .iter()
            .zip(&ni.channels[1].data)
            .map(|(a, b)| a - b)
            .collect();
        let rms = (diffs.iter().map(|d| d * d).sum::<f32>() / diffs.len() as f32).sqrt();
        assert!(
            rms > 0.5 / 255.0 && rms < 2.0 / 255.0,
            "noise rms {}",
            rms * 255.0
        );
        // The sharp reference is the unblurred crop: it differs from the render where r > 0.5.
        let sharp =
            dme::internals::imageio::load_image(&clean.dir.join(ce.sharp.as_ref().unwrap()))
                .unwrap();
        assert_eq!(sharp.width(), 64);
    }
}

#[test]
fn linear_light_sets_are_clean_and_a_cameras() {
    let dir = tempfile::tempdir().unwrap();
    write_realistic_set(dir.path(), &small(3), false).unwrap();
    let clean = Dataset::open(&dir.path().join("clean")).unwrap();
    let camera = Dataset::open(&dir.path().join("camera")).unwrap();
    assert!(!dir.path().join("noisy").exists());
    for set in [&clean, &camera] {
        assert_eq!(
            set.manifest.transfer,
            Some(dme::internals::imageio::Transfer::Srgb)
        );
    }
    for (ce, ne) in clean.manifest.entries.iter().zip(&camera.manifest.entries) {
        assert_eq!(ce.condition.as_deref(), Some("clean"));
        assert_eq!(ne.condition.as_deref(), Some("noise+jpeg"));
        assert!(ne.camera.is_some());
        let ci = dme::internals::imageio::load_image(&clean.image_path(ce)).unwrap();
        let ni = dme::internals::imageio::load_image(&camera.image_path(ne)).unwrap();
        // The camera's version is the JPEG it stored, so that its reader knows it is one.
        assert!(ne.image.ends_with(".jpg"), "{}", ne.image);
        assert!(ni.jpeg && !ci.jpeg);
        let rms = (ci.channels[1]
            .data
            .iter()
            .zip(&ni.channels[1].data)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f32>()
            / ci.channels[1].len() as f32)
            .sqrt();
        assert!(rms > 2.0 / 255.0, "camera noise rms {}", rms * 255.0);
    }
}

#[test]
fn bundled_set_is_built_once_covers_the_radius_range_and_is_rebuilt_when_incomplete() {
    let cache = tempfile::tempdir().unwrap();
    let dir = cache.path().join("realistic");
    let start = std::time::Instant::now();
    let got = bundled_realistic_set(Some(&dir)).unwrap();
    eprintln!("bundled realistic set built in {:.1?}", start.elapsed());
    assert_eq!(got, dir);
    let clean = Dataset::open(&dir.join("linear/clean")).unwrap();
    assert_eq!(clean.manifest.entries.len(), 22);
    for set in ["linear/camera", "encoded/clean", "encoded/noisy"] {
        let d = Dataset::open(&dir.join(set)).unwrap();
        assert_eq!(d.manifest.entries.len(), 22, "{set}");
    }
    let (mut lo, mut hi) = (f32::INFINITY, 0f32);
    for e in &clean.manifest.entries {
        let (a, b) = clean.ground_truth(e).unwrap().min_max();
        lo = lo.min(a);
        hi = hi.max(b);
    }
    assert!(
        lo <= 0.55 && hi >= 5.5,
        "radii cover {lo}..{hi}, not [0.5, 6]"
    );

    // Reused: a file dropped into the cache survives the second call.
    let sentinel = dir.join("sentinel");
    std::fs::write(&sentinel, b"x").unwrap();
    bundled_realistic_set(Some(&dir)).unwrap();
    assert!(sentinel.exists(), "a complete cached set was rebuilt");

    // An interrupted build (no completion marker) is rebuilt.
    std::fs::remove_file(dir.join(COMPLETE_MARKER)).unwrap();
    bundled_realistic_set(Some(&dir)).unwrap();
    assert!(!sentinel.exists(), "an incomplete cached set was reused");
    assert!(dir.join(COMPLETE_MARKER).is_file());
    Dataset::open(&dir.join("encoded/noisy")).unwrap();
    // Nothing but the set is left beside it.
    assert_eq!(std::fs::read_dir(cache.path()).unwrap().count(), 1);
}

fn shared_lightfield() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/lightfield"
    ));
    let alt = PathBuf::from("../shared/data/lightfield");
    [dir, alt].into_iter().find(|d| d.is_dir())
}

#[test]
fn lightfield_set_from_the_shared_scenes() {
    let Some(lf) = shared_lightfield() else {
        eprintln!("skipped: no ../shared/data/lightfield (HCI scenes) on this machine");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let opts = RealisticOptions {
        seed: 2,
        count: 2,
        size: 96,
        lightfield_dir: Some(lf),
        ..RealisticOptions::default()
    };
    write_realistic_set(dir.path(), &opts, false).unwrap();
    let clean = Dataset::open(&dir.path().join("clean")).unwrap();
    assert_eq!(clean.manifest.entries.len(), 2);
    // One image per scene, in order.
    assert!(clean.manifest.entries[0].id.ends_with("antinous"));
    assert!(clean.manifest.entries[1].id.ends_with("backgammon"));
    for e in &clean.manifest.entries {
        assert_eq!(e.kind, "lightfield");
        let (lo, hi) = clean.ground_truth(e).unwrap().min_max();
        assert!(lo >= 0.5 && hi <= 6.0 && hi > lo, "{lo}..{hi}");
    }
}

#[test]
fn missing_lightfield_folder_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-lightfield");
    let opts = RealisticOptions {
        lightfield_dir: Some(missing.clone()),
        ..small(1)
    };
    let err = write_realistic_set(&dir.path().join("out"), &opts, false).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("no-such-lightfield") && msg.contains("not found"),
        "{msg}"
    );
}

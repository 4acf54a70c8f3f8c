//! `dme synth` and `dme eval` through the real binary: determinism, layout, tables, and every
//! kind of bad input giving a one-line error and a non-zero exit.

use std::path::Path;
use std::process::{Command, Output};

use crate::util::{assert_one_line_error, run as dme, stderr, stdout, tree};

fn synth(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["synth", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    dme(&args)
}

#[test]
fn same_seed_gives_identical_files_and_another_seed_does_not() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    for (dir, seed) in [(&a, "5"), (&b, "5"), (&c, "6")] {
        let o = synth(
            dir,
            &["--count", "6", "--size", "64", "--seed", seed, "--camera"],
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    // One thread must give the same bytes as many: every image has its own random stream.
    let d = tmp.path().join("d");
    let o = Command::new(env!("CARGO_BIN_EXE_dme"))
        .args(["synth", "--out", d.to_str().unwrap()])
        .args(["--count", "6", "--size", "64", "--seed", "5", "--camera"])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let (ta, tb, tc) = (tree(&a), tree(&b), tree(&c));
    assert_eq!(ta, tree(&d), "output depends on the thread count");
    // manifest + 6 × (image, gt, sharp).
    assert_eq!(ta.len(), 1 + 6 * 3);
    assert_eq!(ta, tb);
    let differing = ta.iter().zip(&tc).filter(|(x, y)| x.1 != y.1).count();
    assert!(differing >= 6 * 3, "seed 6 should change every image file");
}

#[test]
fn manifest_has_kinds_splits_and_noise() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("set");
    let o = synth(
        &out,
        &[
            "--count",
            "9",
            "--size",
            "48",
            "--test",
            "3",
            "--noise",
            "0.02",
            "--blur-space",
            "encoded",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let ds = dme::internals::dataset::Dataset::open(&out).unwrap();
    let m = &ds.manifest;
    assert_eq!(m.entries.len(), 9);
    for kind in ["uniform", "piecewise", "gradual"] {
        let of_kind: Vec<_> = m.entries.iter().filter(|e| e.kind == kind).collect();
        assert_eq!(of_kind.len(), 3);
        let tests = of_kind.iter().filter(|e| e.split == "test").count();
        assert_eq!(tests, 1, "not stratified");
    }
    assert!(m
        .entries
        .iter()
        .all(|e| e.noise_sigma == 0.02 && e.sharp.is_some()));
    assert_eq!(m.generator["seed"], 1);
    for e in &m.entries {
        let gt = ds.ground_truth(e).unwrap();
        let (lo, hi) = gt.min_max();
        assert!(lo >= 0.5 && hi <= 6.0);
        let img = dme::internals::imageio::load_image(&ds.image_path(e)).unwrap();
        assert!(img.is_grey() && img.bit_depth == 16 && img.width() == 48);
    }
}

#[test]
fn layered_kind_joins_the_paper_kinds_in_equal_numbers_and_repeats() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for dir in [&a, &b] {
        let args = ["--count", "8", "--size", "48", "--test", "4", "--layered"];
        let o = synth(dir, &args);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(tree(&a), tree(&b), "same seed, different layered set");
    let ds = dme::internals::dataset::Dataset::open(&a).unwrap();
    let m = &ds.manifest;
    assert_eq!(m.generator["layered"], true);
    for kind in ["uniform", "piecewise", "gradual", "layered"] {
        let of_kind: Vec<_> = m.entries.iter().filter(|e| e.kind == kind).collect();
        assert_eq!(of_kind.len(), 2, "{kind}");
        assert_eq!(of_kind.iter().filter(|e| e.split == "test").count(), 1);
    }
    for e in m.entries.iter().filter(|e| e.kind == "layered") {
        let gt = ds.ground_truth(e).unwrap();
        let (lo, hi) = gt.min_max();
        assert!(lo >= 0.5 && hi <= 6.0, "{lo} {hi}");
        let img = dme::internals::imageio::load_luminance(&ds.image_path(e)).unwrap();
        assert_eq!((img.width, img.height), (48, 48));
    }
}

#[test]
fn synth_from_a_source_folder_and_screening() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("src");
    let nested = root.join("nested");
    std::fs::create_dir_all(&nested).unwrap();
    // A textured sharp photograph stand-in (RGB, 8-bit) in a nested folder.
    let img = image::RgbImage::from_fn(90, 80, |x, y| {
        let v = (((x / 3 + y / 4) % 2) * 140 + (x * 37 + y * 11) % 60) as u8;
        image::Rgb([v, v / 2 + 60, 255 - v])
    });
    img.save(nested.join("photo.png")).unwrap();
    let out = tmp.path().join("set");
    let o = synth(
        &out,
        &[
            "--count",
            "3",
            "--size",
            "40",
            "--sources",
            root.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let m = dme::internals::dataset::Dataset::open(&out)
        .unwrap()
        .manifest;
    assert_eq!(m.generator["sources"], root.display().to_string());

    // A flat photograph never passes the sharpness screen.
    let flat = tmp.path().join("flat");
    std::fs::create_dir_all(&flat).unwrap();
    image::GrayImage::from_pixel(80, 80, image::Luma([90]))
        .save(flat.join("f.png"))
        .unwrap();
    let o = synth(
        &tmp.path().join("x"),
        &[
            "--count",
            "1",
            "--size",
            "40",
            "--sources",
            flat.to_str().unwrap(),
        ],
    );
    assert_one_line_error(&o, "sharpness screen");
}

#[test]
fn synth_bad_inputs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    let missing = tmp.path().join("missing");
    let o = synth(
        &out,
        &["--count", "2", "--sources", missing.to_str().unwrap()],
    );
    assert_one_line_error(&o, "no such directory");
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = synth(
        &out,
        &["--count", "2", "--sources", empty.to_str().unwrap()],
    );
    assert_one_line_error(&o, "no PNG, JPEG or TIFF");
    // A file where the output folder should be.
    let file = tmp.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let o = synth(&file.join("sub"), &["--count", "2", "--size", "32"]);
    assert_one_line_error(&o, "cannot write");
    let o = synth(&out, &["--count", "2", "--test", "5"]);
    assert_one_line_error(&o, "test images");
    let o = synth(&out, &["--count", "2", "--size", "32", "--in-focus", "0.7"]);
    assert_one_line_error(&o, "in-focus share");
    // Options of the synthetic set are refused with --realistic, not silently ignored.
    for extra in [
        &["--layered"][..],
        &["--in-focus", "0.2"],
        &["--count", "5"],
    ] {
        let o = synth(&out, &[&["--realistic"][..], extra].concat());
        assert!(!o.status.success());
        assert!(stderr(&o).contains("cannot be used with"), "{}", stderr(&o));
    }
}

fn tiny_set(dir: &Path) {
    let o = synth(dir, &["--count", "3", "--size", "48", "--test", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn eval_prints_tables_and_writes_json() {
    let tmp = tempfile::tempdir().unwrap();
    let set = tmp.path().join("set");
    tiny_set(&set);
    let json = tmp.path().join("r.json");
    let o = dme(&[
        "eval",
        "--dataset",
        set.to_str().unwrap(),
        "--methods",
        "ml1,ml",
        "--json",
        json.to_str().unwrap(),
        "--window",
        "21",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("| Image"), "{out}");
    assert!(out.contains("ML_1ori") && out.contains("ML_2oris"));
    assert!(out.contains("| Method") && out.contains("MAE mean"));
    for id in ["0001 (uniform)", "0002 (piecewise)", "0003 (gradual)"] {
        assert!(out.contains(id), "{id} missing: {out}");
    }
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["images"].as_array().unwrap().len(), 3);
    assert_eq!(v["summary"].as_array().unwrap().len(), 2);
    assert_eq!(v["likelihood"]["window"], 21);
    let mae = v["summary"][0]["mae_mean"].as_f64().unwrap();
    assert!(mae.is_finite() && mae >= 0.0);
    // The per-true-radius bins partition the pixels: their shares sum to 1 and, the images
    // being of one size, their share-weighted MAE is the mean per-image MAE.
    assert!(out.contains("Error by true radius"), "{out}");
    let bins = v["by_radius"].as_array().unwrap();
    assert!(!bins.is_empty());
    let share: f64 = bins.iter().map(|b| b["share"].as_f64().unwrap()).sum();
    assert!((share - 1.0).abs() < 1e-9, "{share}");
    let pooled: f64 = bins
        .iter()
        .map(|b| b["share"].as_f64().unwrap() * b["mae"][0].as_f64().unwrap())
        .sum();
    assert!((pooled - mae).abs() < 1e-6, "{pooled} vs {mae}");
}

#[test]
fn eval_read_by_a_pipe_that_closes_early_still_writes_its_json() {
    let tmp = tempfile::tempdir().unwrap();
    let set = tmp.path().join("set");
    tiny_set(&set);
    let json = tmp.path().join("r.json");
    // `dme eval … --json r.json | head -1`: the reader goes before the tables are printed.
    crate::util::run_with_stdout_closed(
        crate::util::dme()
            .args([
                "eval",
                "--dataset",
                set.to_str().unwrap(),
                "--methods",
                "ml",
            ])
            .args(["--window", "21", "--json", json.to_str().unwrap()]),
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["images"].as_array().unwrap().len(), 3);
}

#[test]
fn eval_malformed_datasets_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let set = tmp.path().join("set");
    tiny_set(&set);
    let manifest = set.join("manifest.json");
    let good = std::fs::read_to_string(&manifest).unwrap();
    let run = || {
        dme(&[
            "eval",
            "--dataset",
            set.to_str().unwrap(),
            "--methods",
            "ml",
        ])
    };

    std::fs::write(&manifest, "{ not json").unwrap();
    assert_one_line_error(&run(), "invalid JSON");

    std::fs::write(&manifest, good.replace("\"version\": 1", "\"version\": 99")).unwrap();
    assert_one_line_error(&run(), "manifest version 99");

    std::fs::write(&manifest, &good).unwrap();
    std::fs::remove_file(set.join("gt/0002.exr")).unwrap();
    assert_one_line_error(&run(), "missing file gt/0002.exr");

    // A corrupt ground-truth file is named.
    std::fs::write(set.join("gt/0002.exr"), b"not an exr").unwrap();
    assert_one_line_error(&run(), "0002.exr");

    let o = dme(&[
        "eval",
        "--dataset",
        tmp.path().join("nope").to_str().unwrap(),
    ]);
    assert_one_line_error(&o, "not a directory");

    std::fs::write(set.join("gt/0002.exr"), b"").unwrap();
    let o = dme(&[
        "eval",
        "--dataset",
        set.to_str().unwrap(),
        "--split",
        "train",
    ]);
    assert_one_line_error(&o, "no images in split 'train'");
}

#[test]
fn eval_rtf_with_a_missing_or_corrupt_model_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let set = tmp.path().join("set");
    tiny_set(&set);
    let missing = tmp.path().join("missing.rtf");
    let o = dme(&[
        "eval",
        "--dataset",
        set.to_str().unwrap(),
        "--methods",
        "rtf",
        "--model-rtf",
        missing.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, "missing.rtf");
    let corrupt = tmp.path().join("corrupt.rtf");
    std::fs::write(&corrupt, b"DMERTF\r\n garbage").unwrap();
    let o = dme(&[
        "eval",
        "--dataset",
        set.to_str().unwrap(),
        "--methods",
        "full",
        "--model-full",
        corrupt.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, "corrupt.rtf");
}

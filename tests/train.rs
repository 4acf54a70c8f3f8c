//! `dme train` end to end on a tiny dataset folder, and its errors on bad input.

use std::path::Path;
use std::process::Command;

use dme::internals::dataset::manifest::MANIFEST_VERSION;
use dme::internals::dataset::{Dataset, Entry, Manifest};
use dme::Plane;

/// The binary, with its cache in `cache` (not the user's).
fn dme_cached(cache: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dme"));
    c.env("XDG_CACHE_HOME", cache);
    c
}

fn dme() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dme"));
    c.env(
        "XDG_CACHE_HOME",
        std::env::temp_dir().join("dme-test-cache"),
    );
    c
}

/// `dme train ARGS --on-top-of BASE --dataset SET -o OUT`.
fn train_on_top(args: &[&str], base: &Path, set: &Path, out: &Path) -> std::process::Output {
    dme()
        .arg("train")
        .args(args)
        .arg("--on-top-of")
        .arg(base)
        .arg("--dataset")
        .arg(set)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap()
}

/// Four 48×48 images of uniform blur (textured stripes) with their ground truth, in `dir`
/// (created).
fn tiny_dataset(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let mut entries = Vec::new();
    for i in 0..4 {
        let r = 1.0 + i as f32;
        let img = Plane::from_fn(48, 48, |x, y| {
            0.5 + 0.4 * (((x * (i + 2) + y) / 3) % 2) as f32 - 0.2
        });
        let id = format!("u{i}");
        dme::internals::imageio::write_grey_png(&dir.join(format!("{id}.png")), &img, 8).unwrap();
        dme::internals::imageio::write_exr(
            &dir.join(format!("{id}.exr")),
            &Plane::filled(48, 48, r),
        )
        .unwrap();
        entries.push(Entry {
            id: id.clone(),
            image: format!("{id}.png"),
            ground_truth: format!("{id}.exr"),
            kind: "uniform".into(),
            split: "train".into(),
            sharp: None,
            noise_sigma: 0.0,
            condition: None,
            camera: None,
        });
    }
    let manifest = Manifest {
        version: MANIFEST_VERSION,
        transfer: None,
        name: "tiny".into(),
        generator: serde_json::Value::Null,
        entries,
    };
    Dataset::write_manifest(dir, &manifest).unwrap();
}

#[test]
fn train_writes_a_loadable_model_and_caches_features() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("set");
    tiny_dataset(&set);
    let cache = dir.path().join("cache");
    let out = dir.path().join("tiny.rtf");
    let o = dme_cached(&cache)
        .args([
            "train",
            "--preset",
            "tiny",
            "--depth",
            "1",
            "--seed",
            "3",
            "--dataset",
        ])
        .arg(&set)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("depth 1/1"), "progress per round: {err}");
    let model = dme::internals::rtf::Model::load(&out).unwrap();
    assert_eq!(model.config.train.seed, 3);
    assert_eq!(model.config.train.depth, 1);
    let features = cache.join("dme").join("features");
    assert!(features.read_dir().unwrap().count() >= 4);
    assert!(
        !set.join(".dme-cache").exists(),
        "the dataset is read-only to train"
    );

    // One more stage on top of it (a real run would use a fresh dataset).
    let two = dir.path().join("two.rtf");
    let o = train_on_top(&["--depth", "1"], &out, &set, &two);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("stage 1 (given)"), "{err}");
    let stacked = dme::internals::rtf::Model::load(&two).unwrap();
    assert_eq!(stacked.stages.len(), 2);
    assert_eq!(stacked.stages[0], model.stages[0]);
    assert_eq!(stacked.config.stages, 2);

    // Its second stage trained anew, reading the noise channels: the first stays as it was.
    let noisy = dir.path().join("noisy.rtf");
    let renew = ["--depth", "1", "--noise-channels", "--keep-stages", "1"];
    let o = train_on_top(&renew, &two, &set, &noisy);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let renewed = dme::internals::rtf::Model::load(&noisy).unwrap();
    assert_eq!(renewed.stages.len(), 2);
    assert_eq!(renewed.stages[0], model.stages[0]);
    assert_eq!(renewed.config.channels.noise_from_stage, Some(1));
    let image = Plane::from_fn(48, 48, |x, y| 0.3 + 0.4 * (((x + 2 * y) / 3) % 2) as f32);
    let map = renewed
        .estimate(&image, &mut dme::Timings::default())
        .unwrap();
    assert!(map
        .data
        .iter()
        .all(|v| v.is_finite() && (0.5..=6.0).contains(v)));
    let never = dir.path().join("never.rtf");
    let o = train_on_top(&["--keep-stages", "3"], &two, &set, &never);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--keep-stages 3"),
        "{err}"
    );
    // The configuration comes from the model: a preset beside it is refused.
    let o = train_on_top(&["--preset", "paper"], &out, &set, &never);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--preset"));
    assert!(!never.exists());
}

#[test]
fn train_refuses_bad_input_without_partial_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.rtf");
    let o = dme()
        .args(["train", "--dataset"])
        .arg(dir.path().join("missing"))
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing"));
    assert!(!out.exists());

    let set = dir.path().join("set");
    tiny_dataset(&set);
    let o = dme()
        .args([
            "train",
            "--preset",
            "tiny",
            "--connectivity",
            "4",
            "--dataset",
        ])
        .arg(&set)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("connectivity 4"));
    assert!(!out.exists());

    let bad = dir.path().join("bad.rtf");
    std::fs::write(&bad, b"DMERTF\r\n\x01\x00").unwrap();
    let err = dme::internals::rtf::Model::load(&bad)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad.rtf") && err.contains("truncated"),
        "{err}"
    );
}

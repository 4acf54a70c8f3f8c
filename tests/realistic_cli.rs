//! `dme synth --realistic` through the binary: the bundled RGB-D set, and a clear error for a
//! missing light-field folder.

use crate::util::*;

#[test]
fn synth_realistic_writes_clean_and_noisy_datasets() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("real");
    let o = run(&["synth", "--realistic", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    for version in ["clean", "camera"] {
        let ds = dme::internals::dataset::Dataset::open(&out.join(version)).unwrap();
        assert_eq!(ds.manifest.entries.len(), 22, "{version}");
    }
    let out = dir.path().join("paper");
    let o = run(&[
        "synth",
        "--realistic",
        "--blur-space",
        "encoded",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for version in ["clean", "noisy"] {
        let ds = dme::internals::dataset::Dataset::open(&out.join(version)).unwrap();
        assert_eq!(ds.manifest.entries.len(), 22, "{version}");
        for e in &ds.manifest.entries {
            assert!(e.sharp.is_some(), "deblurring needs the sharp source");
            let gt = ds.ground_truth(e).unwrap();
            assert!(gt.data.iter().all(|r| (0.5..=6.0).contains(r)));
        }
    }
    let clean = dme::internals::dataset::Dataset::open(&out.join("clean")).unwrap();
    let noisy = dme::internals::dataset::Dataset::open(&out.join("noisy")).unwrap();
    assert!(noisy
        .manifest
        .entries
        .iter()
        .all(|e| (e.noise_sigma - 1.0 / 255.0).abs() < 1e-6));
    assert!(clean.manifest.entries.iter().all(|e| e.noise_sigma == 0.0));
}

#[test]
fn missing_lightfield_folder_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lf");
    let missing = dir.path().join("no-lightfields");
    let o = run(&[
        "synth",
        "--realistic",
        "--lightfield",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no-lightfields"), "{}", stderr(&o));
}

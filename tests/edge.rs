//! The edge-based methods through the real binary: full maps in range, bad input refused.

use std::path::Path;
use std::process::Command;

use dme::Plane;

/// A small scene: a bright disk, sharper on the left, on a grey ground.
fn write_fixture(path: &Path) {
    let (w, h) = (64usize, 48usize);
    let img = Plane::from_fn(w, h, |x, y| {
        let d = ((x as f32 - 32.0).powi(2) + (y as f32 - 24.0).powi(2)).sqrt();
        let width = 0.5 + 2.0 * x as f32 / w as f32;
        0.25 + 0.5 / (1.0 + ((d - 14.0) / width).exp())
    });
    dme::internals::imageio::write_grey_png(path, &img, 16).expect("write fixture");
}

#[test]
fn edge_methods_write_full_maps_in_range() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("disk.png");
    write_fixture(&input);
    for method in ["zhuo-sim", "variance-ratio", "structure"] {
        let out = dir.path().join(format!("{method}.npy"));
        let run = Command::new(env!("CARGO_BIN_EXE_dme"))
            .args(["estimate", "--method", method, "-o"])
            .arg(&out)
            .arg(&input)
            .output()
            .unwrap();
        assert!(run.status.success(), "{method}: {run:?}");
        let map = dme::internals::imageio::read_map(&out, Default::default()).unwrap();
        assert_eq!((map.width, map.height), (64, 48), "{method}");
        assert!(
            map.data
                .iter()
                .all(|v| v.is_finite() && (0.5..=6.0).contains(v)),
            "{method}: {:?}",
            map.min_max()
        );
        // The disk's rim is blurrier on the right: the map must see some variation.
        let (lo, hi) = map.min_max();
        assert!(hi > lo, "{method}: constant map {lo}");
    }
}

#[test]
fn a_missing_input_fails_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map.exr");
    let run = Command::new(env!("CARGO_BIN_EXE_dme"))
        .args(["estimate", "--method", "zhuo-sim", "-o"])
        .arg(&out)
        .arg(dir.path().join("absent.png"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("absent.png"));
    assert!(!out.exists());
}

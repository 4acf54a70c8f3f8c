//! `dme estimate --confidence` and the confidence's report in `dme eval`: a plane in [0, 1] at
//! the photograph's size for every method, lower in flat regions than in textured ones, its
//! outputs checked before any work, and the sparsification table and plot.

use std::path::Path;

use crate::util::*;

/// Left part flat grey, right part textured: 160 × 128, so the scale pyramid has two levels.
fn half_flat(path: &Path) {
    let tex = textured_rgb(160, 128);
    let img = image::RgbImage::from_fn(160, 128, |x, y| {
        if x < 80 {
            image::Rgb([128, 128, 128])
        } else {
            *tex.get_pixel(x, y)
        }
    });
    img.save(path).unwrap();
}

fn mean_over(p: &dme::Plane, xs: std::ops::Range<usize>) -> f64 {
    let mut sum = 0.0;
    let mut n = 0;
    for y in 20..p.height - 20 {
        for x in xs.clone() {
            sum += p.get(x, y) as f64;
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn confidence_is_in_the_unit_interval_at_the_input_size_and_low_where_flat() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    half_flat(&input);
    for (method, ext) in [
        ("ml", "npy"),
        ("rtf", "png"),
        ("full", "exr"),
        ("zhuo-sim", "exr"),
    ] {
        let out = dir.path().join(format!("map-{method}.exr"));
        let conf = dir.path().join(format!("conf-{method}.{ext}"));
        let o = estimate(
            &input,
            &out,
            &["--method", method, "--confidence", conf.to_str().unwrap()],
        );
        assert!(o.status.success(), "{method}: {}", stderr(&o));
        let c = dme::internals::imageio::read_confidence(&conf, Default::default()).unwrap();
        assert_eq!((c.width, c.height), (160, 128), "{method}");
        assert!(
            c.data
                .iter()
                .all(|v| v.is_finite() && (0.0..=1.0).contains(v)),
            "{method}"
        );
        let (flat, textured) = (mean_over(&c, 0..50), mean_over(&c, 110..160));
        assert!(
            flat < 0.5 * textured,
            "{method}: flat {flat:.3} vs textured {textured:.3}"
        );
        // The map itself is unchanged by asking for the confidence.
        let plain = dir.path().join(format!("plain-{method}.exr"));
        assert!(estimate(&input, &plain, &["--method", method])
            .status
            .success());
        let a = dme::internals::imageio::read_map(&out, Default::default()).unwrap();
        let b = dme::internals::imageio::read_map(&plain, Default::default()).unwrap();
        assert_eq!(a.data, b.data, "{method}");
        // A confidence is not a defocus map.
        let e = dme::internals::imageio::read_map(&conf, Default::default()).unwrap_err();
        assert!(e.to_string().contains("confidence"), "{e}");
    }
    // The preview shows the confidence beside the map.
    let preview = dir.path().join("preview.png");
    let conf = dir.path().join("c.exr");
    let o = estimate(
        &input,
        &dir.path().join("m.exr"),
        &[
            "--method",
            "ml",
            "--confidence",
            conf.to_str().unwrap(),
            "--preview",
            preview.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(image::open(&preview).unwrap().width() > 2 * 160);
    let info = run(&["info", conf.to_str().unwrap()]);
    assert!(info.status.success(), "{}", stderr(&info));
    assert!(stdout(&info).contains("confidence"), "{}", stdout(&info));
}

#[test]
fn confidence_outputs_are_checked_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    textured_rgb(64, 64).save(&input).unwrap();
    let map = dir.path().join("map.exr");
    let bad = |conf: &Path, needle: &str| {
        let before = listing(dir.path());
        let o = estimate(
            &input,
            &map,
            &["--method", "ml", "--confidence", conf.to_str().unwrap()],
        );
        assert_one_line_error(&o, needle);
        assert_eq!(listing(dir.path()), before, "nothing written");
    };
    bad(&map, "map.exr");
    bad(&input, "in.png");
    bad(&dir.path().join("c.txt"), "unknown extension");
    bad(&dir.path().join("no/such/c.exr"), "c.exr");

    // Many photographs: an existing folder, which mirrors -o's layout.
    let photos = dir.path().join("photos");
    std::fs::create_dir_all(photos.join("sub")).unwrap();
    textured_rgb(64, 64).save(photos.join("a.png")).unwrap();
    textured_rgb(48, 64).save(photos.join("sub/b.png")).unwrap();
    let (maps, confs) = (dir.path().join("maps"), dir.path().join("confs"));
    std::fs::create_dir_all(&maps).unwrap();
    let batch = |conf: &Path| {
        run(&[
            "estimate",
            photos.to_str().unwrap(),
            "-o",
            maps.to_str().unwrap(),
            "--method",
            "ml",
            "--confidence",
            conf.to_str().unwrap(),
        ])
    };
    assert_one_line_error(&batch(&confs), "must be an existing folder");
    assert_one_line_error(&batch(&maps), "same file");
    std::fs::create_dir_all(&confs).unwrap();
    let o = batch(&confs);
    assert!(o.status.success(), "{}", stderr(&o));
    let b = dme::internals::imageio::read_confidence(&confs.join("sub/b.exr"), Default::default())
        .unwrap();
    assert_eq!((b.width, b.height), (48, 64));
    assert!(confs.join("a.exr").is_file() && maps.join("sub/b.exr").is_file());
}

#[test]
fn eval_reports_the_sparsification_and_plots_it() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("set");
    let o = run(&[
        "synth",
        "--out",
        set.to_str().unwrap(),
        "--count",
        "3",
        "--size",
        "64",
        "--test",
        "3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let plot = dir.path().join("sparsification.png");
    let json = dir.path().join("eval.json");
    let o = run(&[
        "eval",
        "--dataset",
        set.to_str().unwrap(),
        "--methods",
        "ml,rtf",
        "--confidence-cue",
        "combined,texture",
        "--plot",
        plot.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--summary-only",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("| 10 % ") && out.contains("| AUSE"), "{out}");
    for row in [
        "| ML_2oris     | combined",
        "| ML_2oris     | oracle",
        "| L2oris+RTF_K | texture",
    ] {
        assert!(out.contains(row), "{row} missing: {out}");
    }
    let p = image::open(&plot).unwrap();
    assert_eq!((p.width(), p.height()), (640, 480));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let sp = &report["summary"][0]["sparsification"][0];
    let curve = sp["curve"].as_array().unwrap();
    let oracle = sp["oracle"].as_array().unwrap();
    assert_eq!(curve.len(), 10);
    for (c, o) in curve.iter().zip(oracle) {
        assert!(c.as_f64().unwrap() >= o.as_f64().unwrap() - 1e-9);
    }
    // The MAE of every pixel is the method's MAE.
    let mae = report["summary"][0]["mae_mean"].as_f64().unwrap();
    assert!((curve[9].as_f64().unwrap() - mae).abs() < 1e-6);
}

//! `dme eval --deblur` and `--detect` through the binary on a tiny synthetic set.

use crate::util::*;

#[test]
fn deblur_and_detect_tables_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let o = run(&[
        "synth",
        "--out",
        ds.to_str().unwrap(),
        "--train",
        "0",
        "--test",
        "3",
        "--size",
        "64",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let deblur_eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--dataset", ds.to_str().unwrap()];
        args.extend(["--methods", "ml", "--deblur"]);
        args.extend(extra);
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        o
    };
    let out = stdout(&deblur_eval(&[]));
    assert!(out.contains("gain") && out.contains("true map"), "{out}");
    // Deblurring with the true map must raise the mean PSNR over the blurry input.
    let cells = |l: &str| -> Vec<String> {
        l.trim()
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().to_string())
            .collect()
    };
    let gain_line = out.lines().find(|l| cells(l)[0] == "gain").unwrap();
    let true_gain: f64 = cells(gain_line)
        .last()
        .unwrap()
        .split('/')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(true_gain > 0.5, "{gain_line}");
    // DESIGN.md §7's plain B exactly (no map erosion, no in-focus blur), recorded with the results.
    let settings = dir.path().join("deblur.json");
    deblur_eval(&[
        "--deblur-erosion",
        "0",
        "--deblur-in-focus-blur",
        "0",
        "--deblur-lambda",
        "0.004",
        "--deblur-passes",
        "3",
        "--json",
        settings.to_str().unwrap(),
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&settings).unwrap()).unwrap();
    let erosion = v.pointer("/deblur/settings/map_erosion");
    assert_eq!(erosion, Some(&serde_json::json!(0)), "{v}");
    let in_focus = v.pointer("/deblur/settings/in_focus_blur");
    assert_eq!(in_focus, Some(&serde_json::json!(0.0)), "{v}");
    let passes = v.pointer("/deblur/settings/irls_passes");
    assert_eq!(passes, Some(&serde_json::json!(3)), "{v}");
    let lambda = v
        .pointer("/deblur/settings/lambda")
        .and_then(|l| l.as_f64());
    assert!(lambda.is_some_and(|l| (l - 0.004).abs() < 1e-6), "{v}");

    let plot = dir.path().join("pr.png");
    let json = dir.path().join("detect.json");
    let o = run(&[
        "eval",
        "--dataset",
        ds.to_str().unwrap(),
        "--methods",
        "ml1,ml",
        "--detect",
        "--plot",
        plot.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("PR-AUC"), "{}", stdout(&o));
    let img = image::open(&plot).unwrap();
    assert!(img.width() >= 320 && img.height() >= 240);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(v["detect"]["methods"].as_array().unwrap().len() == 2, "{v}");

    // --rules chooses the rules reported beside each image's best threshold.
    let o = run(&[
        "eval",
        "--dataset",
        ds.to_str().unwrap(),
        "--methods",
        "ml",
        "--detect",
        "--rules",
        "radius:1.25,otsu",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("radius 1.25 px") && out.contains("otsu"),
        "{out}"
    );
    assert!(!out.contains("beta 0.2"), "{out}");
    let o = run(&[
        "eval",
        "--dataset",
        ds.to_str().unwrap(),
        "--detect",
        "--rules",
        "radius:fast",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("radius:fast"), "{}", stderr(&o));
}

//! `dme estimate` end to end: formats, colour types, batch mode, and every kind of bad input.

use crate::util::*;

#[test]
fn estimates_every_output_format_and_a_preview() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    textured_rgb(64, 48).save(&input).unwrap();
    for ext in ["exr", "png", "npy"] {
        let out = dir.path().join(format!("map.{ext}"));
        let o = estimate(&input, &out, &[]);
        assert!(o.status.success(), "{ext}: {}", stderr(&o));
        let map = dme::internals::imageio::read_map(&out, Default::default()).unwrap();
        assert_eq!((map.width, map.height), (64, 48));
        assert!(
            map.data
                .iter()
                .all(|r| r.is_finite() && (0.499..=6.001).contains(r)),
            "{ext}"
        );
    }
    let preview = dir.path().join("preview.png");
    let out = dir.path().join("m.exr");
    let o = estimate(
        &input,
        &out,
        &[
            "--preview",
            preview.to_str().unwrap(),
            "--timings",
            "--method",
            "ml1",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("likelihood curves"),
        "timings per stage: {}",
        stderr(&o)
    );
    let p = image::open(&preview).unwrap();
    assert_eq!(p.width(), 64);
    assert!(p.height() > 48, "the legend sits below the map");
}

#[test]
fn reads_grey_rgba_16_bit_jpeg_and_tiff() {
    let dir = tempfile::tempdir().unwrap();
    let rgb = textured_rgb(40, 40);
    let grey = image::DynamicImage::ImageRgb8(rgb.clone()).to_luma8();
    let rgba = image::DynamicImage::ImageRgb8(rgb.clone()).to_rgba8();
    let rgb16 = image::DynamicImage::ImageRgb8(rgb.clone()).to_rgb16();
    let grey16 = image::DynamicImage::ImageRgb8(rgb.clone()).to_luma16();
    let files = [
        ("grey.png", image::DynamicImage::ImageLuma8(grey)),
        ("rgba.png", image::DynamicImage::ImageRgba8(rgba)),
        ("rgb16.png", image::DynamicImage::ImageRgb16(rgb16.clone())),
        ("grey16.tif", image::DynamicImage::ImageLuma16(grey16)),
        ("rgb.jpg", image::DynamicImage::ImageRgb8(rgb.clone())),
        ("rgb16.tif", image::DynamicImage::ImageRgb16(rgb16)),
    ];
    for (name, img) in files {
        let p = dir.path().join(name);
        img.save(&p).unwrap();
        let out = dir.path().join(format!("{name}.exr"));
        let o = estimate(&p, &out, &[]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        assert!(out.is_file(), "{name}");
    }
}

#[test]
fn a_cmyk_tiff_reads_as_its_rgb() {
    let dir = tempfile::tempdir().unwrap();
    let rgb = textured_rgb(40, 40);
    // K = 0 and C, M, Y the complements of R, G, B: the same colours as the RGB file.
    let cmyk: Vec<u8> = rgb
        .pixels()
        .flat_map(|p| [255 - p.0[0], 255 - p.0[1], 255 - p.0[2], 0])
        .collect();
    let tif = dir.path().join("cmyk.tif");
    let mut file = std::fs::File::create(&tif).unwrap();
    tiff::encoder::TiffEncoder::new(&mut file)
        .unwrap()
        .write_image::<tiff::encoder::colortype::CMYK8>(40, 40, &cmyk)
        .unwrap();
    drop(file);
    let png = dir.path().join("rgb.png");
    rgb.save(&png).unwrap();
    let (a, b) = (dir.path().join("cmyk.npy"), dir.path().join("rgb.npy"));
    let o = estimate(&tif, &a, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(estimate(&png, &b, &[]).status.success());
    let (a, b) = (
        dme::internals::imageio::read_map(&a, Default::default()).unwrap(),
        dme::internals::imageio::read_map(&b, Default::default()).unwrap(),
    );
    assert_eq!(a.data, b.data);
}

#[test]
fn grey_and_rgb_versions_of_an_image_give_the_same_map() {
    let dir = tempfile::tempdir().unwrap();
    let grey =
        image::GrayImage::from_fn(48, 48, |x, y| image::Luma([((x * 13 + y * 7) % 256) as u8]));
    let rgb = image::DynamicImage::ImageLuma8(grey.clone()).to_rgb8();
    let (gp, cp) = (dir.path().join("g.png"), dir.path().join("c.png"));
    grey.save(&gp).unwrap();
    rgb.save(&cp).unwrap();
    let (go, co) = (dir.path().join("g.npy"), dir.path().join("c.npy"));
    assert!(estimate(&gp, &go, &[]).status.success());
    assert!(estimate(&cp, &co, &[]).status.success());
    let (a, b) = (
        dme::internals::imageio::read_map(&go, Default::default()).unwrap(),
        dme::internals::imageio::read_map(&co, Default::default()).unwrap(),
    );
    let diff = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(diff < 1e-3, "grey = R = G = B luminance: {diff}");
}

/// Run a failing estimate: non-zero exit, one-line error naming `name_in_error`, no output left.
fn assert_fails(args: &[&str], name_in_error: &str, reason: &str, dir: &std::path::Path) {
    let before = listing(dir);
    let o = run(args);
    assert!(!o.status.success(), "should fail: {args:?}");
    let err = stderr(&o);
    let first = err
        .lines()
        .find(|l| l.starts_with("error:"))
        .unwrap_or_else(|| panic!("no error line: {err}"));
    assert!(
        first.contains(name_in_error),
        "error names the file: {first}"
    );
    assert!(
        first.to_lowercase().contains(reason),
        "error says '{reason}': {first}"
    );
    assert_eq!(listing(dir), before, "no partial output");
}

#[test]
fn bad_inputs_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("map.exr");
    let out_s = out.to_str().unwrap();

    assert_fails(
        &[
            "estimate",
            d.join("missing.png").to_str().unwrap(),
            "-o",
            out_s,
        ],
        "missing.png",
        "no such file",
        d,
    );

    let text = d.join("notes.png");
    std::fs::write(&text, "this is not an image").unwrap();
    assert_fails(
        &["estimate", text.to_str().unwrap(), "-o", out_s],
        "notes.png",
        "not an image",
        d,
    );

    let empty = d.join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    assert_fails(
        &["estimate", empty.to_str().unwrap(), "-o", out_s],
        "empty.png",
        "empty",
        d,
    );

    let good = d.join("good.png");
    textured_rgb(64, 64).save(&good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let truncated = d.join("truncated.png");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_fails(
        &["estimate", truncated.to_str().unwrap(), "-o", out_s],
        "truncated.png",
        "decode",
        d,
    );

    let tiny = d.join("tiny.png");
    textured_rgb(5, 30).save(&tiny).unwrap();
    assert_fails(
        &["estimate", tiny.to_str().unwrap(), "-o", out_s],
        "tiny.png",
        "at least 8×8",
        d,
    );

    let g = good.to_str().unwrap();
    assert_fails(
        &["estimate", g, "-o", d.join("map.jpg").to_str().unwrap()],
        "map.jpg",
        "unknown extension",
        d,
    );
    assert_fails(
        &[
            "estimate",
            g,
            "-o",
            d.join("no/such/dir/map.exr").to_str().unwrap(),
        ],
        "map.exr",
        "does not exist",
        d,
    );
    assert_fails(
        &["estimate", g, "-o", out_s, "--edge-grid", "quarter"],
        "--edge-grid",
        "unknown edge grid",
        d,
    );
}

#[test]
fn unwritable_output_directory_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.png");
    textured_rgb(32, 32).save(&good).unwrap();
    let ro = dir.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    // root ignores permission bits: only assert when the directory really is read-only.
    if std::fs::write(ro.join("probe"), b"x").is_ok() {
        return;
    }
    let o = run(&[
        "estimate",
        good.to_str().unwrap(),
        "-o",
        ro.join("m.exr").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("m.exr"), "{}", stderr(&o));
}

#[test]
fn flat_image_gives_a_nan_free_map() {
    let dir = tempfile::tempdir().unwrap();
    let flat = dir.path().join("flat.png");
    image::GrayImage::from_pixel(40, 30, image::Luma([128]))
        .save(&flat)
        .unwrap();
    let out = dir.path().join("flat.npy");
    let o = estimate(&flat, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let map = dme::internals::imageio::read_map(&out, Default::default()).unwrap();
    assert!(map.data.iter().all(|v| v.is_finite()));
}

#[test]
fn batch_reports_a_bad_file_and_finishes_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, bad) = (
        dir.path().join("a.png"),
        dir.path().join("b.png"),
        dir.path().join("bad.png"),
    );
    textured_rgb(32, 32).save(&a).unwrap();
    textured_rgb(40, 32).save(&b).unwrap();
    std::fs::write(&bad, "nope").unwrap();
    let out = dir.path().join("maps");
    std::fs::create_dir(&out).unwrap();
    let o = run(&[
        "estimate",
        a.to_str().unwrap(),
        bad.to_str().unwrap(),
        b.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--format",
        "npy",
    ]);
    assert!(!o.status.success(), "one failure makes the exit non-zero");
    assert!(stderr(&o).contains("bad.png"), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("2 done, 0 skipped, 1 failed, of 3"),
        "summary: {}",
        stderr(&o)
    );
    assert_eq!(
        listing(&out),
        vec!["a.npy", "a.npy.json", "b.npy", "b.npy.json"]
    );
}

#[test]
fn readme_example_runs_on_the_bundled_photograph() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("coffee.exr");
    let o = run(&[
        "estimate",
        fixture("coffee.png").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let map = dme::internals::imageio::read_exr(&out, Default::default()).unwrap();
    assert_eq!((map.width, map.height), (600, 400));
    // The cup (in focus) is sharper than the blurred background at the top of the picture.
    let cup = map.crop(250, 200, 100, 80).mean();
    let top = map.crop(0, 0, 600, 40).mean();
    assert!(cup < top, "cup {cup} vs background {top}");
}

#[test]
fn shipped_models_run_through_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    textured_rgb(48, 40).save(&input).unwrap();
    for method in ["rtf", "full"] {
        let out = dir.path().join(format!("{method}.npy"));
        let o = estimate(&input, &out, &["--method", method]);
        assert!(o.status.success(), "{method}: {}", stderr(&o));
        let map = dme::internals::imageio::read_map(&out, Default::default()).unwrap();
        assert!(
            map.data
                .iter()
                .all(|r| r.is_finite() && (0.5..=6.0).contains(r)),
            "{method}"
        );
    }
    // The default method is the shipped full method: same map as --method full.
    let out = dir.path().join("default.npy");
    assert!(estimate(&input, &out, &[]).status.success());
    let a = dme::internals::imageio::read_map(&out, Default::default()).unwrap();
    let b = dme::internals::imageio::read_map(&dir.path().join("full.npy"), Default::default())
        .unwrap();
    assert_eq!(a, b);
    // The shipped models run with the camera noise model; --noise-model overrides it.
    let global = dir.path().join("global.npy");
    assert!(estimate(&input, &global, &["--noise-model", "global"])
        .status
        .success());
    let g = dme::internals::imageio::read_map(&global, Default::default()).unwrap();
    assert_ne!(a, g, "--noise-model global must reach the model");
    // --model with a method that takes none is refused.
    let o = estimate(&input, &out, &["--method", "ml", "--model", "x.rtf"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("x.rtf"), "{}", stderr(&o));
}

#[test]
fn a_map_in_sigma_or_diameter_reads_back_as_the_same_radii_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    textured_rgb(64, 48).save(&input).unwrap();
    let radius = dir.path().join("radius.exr");
    let o = estimate(&input, &radius, &["--method", "ml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let truth = dme::internals::imageio::read_map(&radius, Default::default()).unwrap();
    for units in ["sigma", "diameter"] {
        for ext in ["exr", "png", "npy"] {
            let out = dir.path().join(format!("{units}.{ext}"));
            let o = estimate(&input, &out, &["--method", "ml", "--units", units]);
            assert!(o.status.success(), "{units}.{ext}: {}", stderr(&o));
            let info = stdout(&run(&["info", out.to_str().unwrap()]));
            assert!(info.contains(units), "{units}.{ext}: {info}");
            // Read back, the file's units are converted to radii: within float rounding of the
            // radius map for EXR and NPY, within the PNG's 1/1000 quantum for PNG.
            let back = dme::internals::imageio::read_map(&out, Default::default()).unwrap();
            let tol = if ext == "png" { 2.5e-3 } else { 1e-5 };
            let worst = back
                .data
                .iter()
                .zip(&truth.data)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(
                worst <= tol,
                "{units}.{ext}: {worst} px from the radius map"
            );
        }
    }
}

/// The median of a map file's radii.
fn median_radius(path: &std::path::Path) -> f32 {
    let map = dme::internals::imageio::read_map(path, Default::default()).unwrap();
    let mut v = map.data.clone();
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

/// Light with texture at every scale (cells of random light), `side` px square, blurred
/// uniformly by a disk of `radius` px; with the generator that drew it, for the camera.
fn blurred_cells(seed: u64, side: usize, radius: f32) -> (dme::Plane, rand_chacha::ChaCha8Rng) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let cells: Vec<f32> = (0..256)
        .map(|_| 0.03 + 0.6 * rng.random::<f32>().powi(2))
        .collect();
    let sharp = dme::Plane::from_fn(side, side, |x, y| {
        cells[((x / 11 + 7 * (y / 9)) * 31 + (x / 5 + y / 13) * 17) % 256]
    });
    let map = dme::Plane::filled(side, side, radius);
    (
        dme::internals::blur::gather_blur(&sharp, &map).unwrap(),
        rng,
    )
}

#[test]
fn a_noisy_jpeg_reads_its_blur_where_the_same_pixels_in_a_png_read_sharper() {
    use dme::internals::dataset::camera::{develop, Camera};
    // Light with texture at every scale, blurred by a 4-px disk, then a camera at high ISO
    // that saves a JPEG of quality 80.
    let truth = 4.0;
    let (blurred, mut rng) = blurred_cells(5, 192, truth);
    let camera = Camera {
        shot: 3e-3,
        read: 1e-5,
        sharpen: 0.0,
        jpeg_quality: Some(80),
    };
    let developed = develop(&[blurred], &camera, &mut rng).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (jpg, png) = (dir.path().join("shot.jpg"), dir.path().join("shot.png"));
    std::fs::write(&jpg, developed.jpeg.as_ref().unwrap()).unwrap();
    dme::internals::imageio::write_grey_png(&png, &developed.planes[0], 8).unwrap();
    let read = |input: &std::path::Path, name: &str| {
        let out = dir.path().join(name);
        let o = estimate(input, &out, &["--method", "ml", "--max-radius", "6"]);
        assert!(o.status.success(), "{}", stderr(&o));
        median_radius(&out)
    };
    let (from_jpeg, from_png) = (read(&jpg, "jpg.npy"), read(&png, "png.npy"));
    // The JPEG's noise is measured where JPEG keeps it; the PNG of its decoded pixels does not
    // say that it was a JPEG, and its noise, hidden at the pixel scale, reads as sharp texture.
    assert!((from_jpeg - truth).abs() < 0.75, "JPEG read {from_jpeg} px");
    assert!(
        from_png < from_jpeg - 0.5,
        "PNG {from_png} px, JPEG {from_jpeg} px"
    );
}

#[test]
fn the_maps_metadata_names_the_edge_grid_of_the_edge_methods_only() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    textured_rgb(64, 48).save(&input).unwrap();
    for (method, grid, shown) in [
        ("zhuo-sim", "halved", true),
        ("zhuo-sim", "auto", true),
        ("ml", "halved", false),
    ] {
        let out = dir.path().join(format!("{method}-{grid}.exr"));
        let o = estimate(&input, &out, &["--method", method, "--edge-grid", grid]);
        assert!(o.status.success(), "{}", stderr(&o));
        let info = stdout(&run(&["info", out.to_str().unwrap()]));
        let line = info
            .lines()
            .find(|l| l.trim_start().starts_with("edge_grid"));
        match (shown, line) {
            (true, Some(l)) => assert!(l.contains(&format!("\"{grid}\"")), "{info}"),
            (false, None) => {}
            _ => panic!("{method} --edge-grid {grid}: {info}"),
        }
    }
}

#[test]
fn info_read_by_a_pipe_that_closes_early_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.png");
    textured_rgb(64, 48).save(&input).unwrap();
    let map = dir.path().join("m.exr");
    assert!(estimate(&input, &map, &["--method", "ml"]).status.success());
    // Far more than a pipe holds, so the writes meet the closed end (`dme info … | head`).
    crate::util::run_with_stdout_closed(
        crate::util::dme()
            .arg("info")
            .args(std::iter::repeat_n(&map, 2000)),
    );
}

#[test]
fn edge_maps_of_a_noisy_photograph_read_its_blur_net_of_the_noise() {
    use dme::internals::dataset::camera::{develop, Camera};
    // Texture blurred by a 3-px disk, developed without noise and by a camera at high ISO.
    let (blurred, rng) = blurred_cells(6, 160, 3.0);
    let dir = tempfile::tempdir().unwrap();
    let shoot = |shot: f64, read: f64, name: &str| {
        let camera = Camera {
            shot,
            read,
            sharpen: 0.0,
            jpeg_quality: None,
        };
        let developed = develop(std::slice::from_ref(&blurred), &camera, &mut rng.clone()).unwrap();
        let png = dir.path().join(name);
        dme::internals::imageio::write_grey_png(&png, &developed.planes[0], 8).unwrap();
        png
    };
    let (clean, noisy) = (shoot(0.0, 0.0, "clean.png"), shoot(4e-3, 2e-5, "noisy.png"));
    let read = |input: &std::path::Path, how: &str| {
        let out = dir.path().join(format!("{how}.npy"));
        let o = estimate(
            input,
            &out,
            &["--method", "variance-ratio", "--edge-noise", how],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let info = stdout(&run(&["info", out.to_str().unwrap()]));
        assert!(info.contains(&format!("\"{how}\"")), "{info}");
        median_radius(&out)
    };
    let without_noise = read(&clean, "subtract");
    let (net, plain) = (read(&noisy, "subtract"), read(&noisy, "ignore"));
    // The noise reads as sharpness unless it is taken off.
    assert!(
        (net - without_noise).abs() < 0.3,
        "net of the noise {net} px, the noise-free shot {without_noise} px"
    );
    assert!(
        plain < without_noise - 0.3 && without_noise - plain > 2.0 * (net - without_noise).abs(),
        "as if noise-free {plain} px, net {net} px, the noise-free shot {without_noise} px"
    );
}

//! `dme deblur` and `dme detect` run as a user runs them, including bad inputs.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dme::internals::apps::metrics::psnr;
use dme::internals::apps::SpatialBlur;
use dme::internals::imageio::{load_image, write_color_png, write_image, write_map, ColorImage};
use dme::Plane;

use crate::util::stderr;

/// `dme CMD INPUT --map MAP -o OUT EXTRA…`.
fn run_with_map(cmd: &str, input: &Path, map: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dme"))
        .arg(cmd)
        .arg(input)
        .args([
            OsStr::new("--map"),
            map.as_os_str(),
            OsStr::new("-o"),
            out.as_os_str(),
        ])
        .args(extra)
        .output()
        .expect("run dme")
}

/// A sharp RGB test picture: coloured blocks and a grating.
fn sharp_rgb(w: usize, h: usize) -> Vec<Plane> {
    (0..3)
        .map(|c| {
            Plane::from_fn(w, h, |x, y| {
                let block = if (x / 10 + y / 7 + c) % 2 == 0 {
                    0.8
                } else {
                    0.2
                };
                let grating = 0.1 * ((x as f32 * (0.6 + 0.1 * c as f32)).sin());
                (block + grating).clamp(0.0, 1.0)
            })
        })
        .collect()
}

struct Fixture {
    dir: tempfile::TempDir,
    sharp: Vec<Plane>,
    blurry: Vec<Plane>,
}

impl Fixture {
    /// `blurry.png` (8-bit RGB) blurred uniformly with r = `radius`, `map.exr` its true map.
    fn new(w: usize, h: usize, radius: f32) -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let map = Plane::filled(w, h, radius);
        let blur = SpatialBlur::new(&map).unwrap();
        let sharp = sharp_rgb(w, h);
        let blurry: Vec<Plane> = sharp.iter().map(|c| blur.blur(c)).collect();
        write_color_png(&dir.path().join("blurry.png"), &blurry, 8).unwrap();
        write_map(&dir.path().join("map.exr"), &map).unwrap();
        Fixture { dir, sharp, blurry }
    }
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

fn assert_failed_without_output(o: &Output, out: &Path, needles: &[&str]) {
    assert!(!o.status.success(), "expected failure, got success");
    let err = stderr(o);
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
    assert!(!out.exists(), "{} was written", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".part"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn deblur_with_the_true_map_raises_psnr() {
    let f = Fixture::new(48, 40, 2.0);
    let out = f.path("sharp.png");
    let o = run_with_map(
        "deblur",
        &f.path("blurry.png"),
        &f.path("map.exr"),
        &out,
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let img = load_image(&out).unwrap();
    assert_eq!((img.width(), img.height(), img.channels.len()), (48, 40, 3));
    assert_eq!(img.bit_depth, 8);
    let (before, after) = (psnr(&f.blurry, &f.sharp), psnr(&img.channels, &f.sharp));
    assert!(after > before + 3.0, "PSNR {before:.2} → {after:.2}");
}

#[test]
fn deblur_keeps_16_bit_depth_and_grey() {
    let f = Fixture::new(24, 20, 1.5);
    let grey = f.path("grey16.png");
    write_color_png(&grey, &f.blurry[..1], 16).unwrap();
    let out = f.path("out16.png");
    let o = run_with_map("deblur", &grey, &f.path("map.exr"), &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = load_image(&out).unwrap();
    assert_eq!((img.bit_depth, img.channels.len()), (16, 1));
}

/// TIFF keeps the bit depth like PNG; JPEG writes 8 bits; both deblur like PNG.
#[test]
fn deblur_writes_tiff_and_jpeg_by_the_extension() {
    let f = Fixture::new(48, 40, 2.0);
    let input16 = f.path("blurry16.png");
    write_color_png(&input16, &f.blurry, 16).unwrap();
    let before = psnr(&f.blurry, &f.sharp);
    for (name, bits) in [
        ("out.tif", 16),
        ("out.TIFF", 16),
        ("out.jpg", 8),
        ("out.jpeg", 8),
    ] {
        let out = f.path(name);
        let o = run_with_map("deblur", &input16, &f.path("map.exr"), &out, &[]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let got = load_image(&out).unwrap();
        assert_eq!((got.channels.len(), got.bit_depth), (3, bits), "{name}");
        let after = psnr(&got.channels, &f.sharp);
        assert!(
            after > before + 3.0,
            "{name}: PSNR {before:.2} → {after:.2}"
        );
    }
}

/// A stand-in ICC profile: a 132-byte header naming `space`, and no tags.
fn fake_icc_profile(space: &[u8; 4]) -> Vec<u8> {
    let mut p = vec![0u8; 132];
    p[..4].copy_from_slice(&132u32.to_be_bytes());
    p[12..16].copy_from_slice(b"mntr");
    p[16..20].copy_from_slice(space);
    p[36..40].copy_from_slice(b"acsp");
    p
}

/// The colour profile of the photograph comes out with the deblurred image in every format; a
/// profile that does not describe the decoded planes (grey planes, RGB profile) is not kept.
#[test]
fn deblur_keeps_the_colour_profile() {
    let f = Fixture::new(24, 20, 1.5);
    let profile = fake_icc_profile(b"RGB ");
    let input = f.path("tagged.png");
    let image = ColorImage {
        channels: f.blurry.clone(),
        bit_depth: 8,
        alpha: None,
        icc_profile: Some(profile.clone()),
        ..ColorImage::default()
    };
    write_image(&input, &image).unwrap();
    assert_eq!(
        load_image(&input).unwrap().icc_profile.as_ref(),
        Some(&profile)
    );
    for name in ["out.png", "out.tif", "out.jpg"] {
        let out = f.path(name);
        let o = run_with_map("deblur", &input, &f.path("map.exr"), &out, &[]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let got = load_image(&out).unwrap();
        assert_eq!(got.icc_profile.as_ref(), Some(&profile), "{name}");
    }
    let grey = f.path("grey-tagged.png");
    let image = ColorImage {
        channels: f.blurry[..1].to_vec(),
        bit_depth: 8,
        alpha: None,
        icc_profile: Some(profile),
        ..ColorImage::default()
    };
    write_image(&grey, &image).unwrap();
    assert_eq!(load_image(&grey).unwrap().icc_profile, None);
}

/// A photograph with transparency keeps it: the colour is deblurred, the alpha written back as
/// it was (grey + alpha and RGBA, 8 and 16 bits).
#[test]
fn deblur_keeps_the_alpha_channel_unchanged() {
    let f = Fixture::new(24, 20, 1.5);
    let alpha = Plane::from_fn(24, 20, |x, y| ((x * 11 + y * 5) % 256) as f32 / 255.0);
    for (channels, bits) in [(1, 8), (3, 8), (1, 16), (3, 16)] {
        let input = f.path(&format!("alpha-{channels}-{bits}.png"));
        let image = ColorImage {
            channels: f.blurry[..channels].to_vec(),
            bit_depth: bits,
            alpha: Some(alpha.clone()),
            icc_profile: None,
            ..ColorImage::default()
        };
        write_image(&input, &image).unwrap();
        let out = f.path(&format!("out-{channels}-{bits}.png"));
        let o = run_with_map("deblur", &input, &f.path("map.exr"), &out, &[]);
        assert!(o.status.success(), "{}", stderr(&o));
        let got = load_image(&out).unwrap();
        assert_eq!((got.channels.len(), got.bit_depth), (channels, bits));
        let got_alpha = got.alpha.expect("the alpha channel is written");
        let worst = got_alpha
            .data
            .iter()
            .zip(&alpha.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 0.5 / 255.0, "alpha changed by {worst}");
        let before = psnr(&f.blurry[..channels], &f.sharp[..channels]);
        assert!(psnr(&got.channels, &f.sharp[..channels]) > before + 2.0);
    }
}

#[test]
fn deblur_bad_inputs_fail_clearly_and_write_nothing() {
    let f = Fixture::new(16, 12, 1.5);
    let out = f.path("out.png");
    // Missing photograph.
    let o = run_with_map("deblur", &f.path("nope.png"), &f.path("map.exr"), &out, &[]);
    assert_failed_without_output(&o, &out, &["nope.png", "no such file"]);
    // Missing map.
    let o = run_with_map(
        "deblur",
        &f.path("blurry.png"),
        &f.path("none.exr"),
        &out,
        &[],
    );
    assert_failed_without_output(&o, &out, &["none.exr", "no such file"]);
    // Map of the wrong size.
    let small = f.path("small.exr");
    write_map(&small, &Plane::filled(15, 12, 1.0)).unwrap();
    let o = run_with_map("deblur", &f.path("blurry.png"), &small, &out, &[]);
    assert_failed_without_output(&o, &out, &["small.exr", "15×12", "16×12"]);
    // Unknown map extension.
    let txt = f.path("map.txt");
    std::fs::write(&txt, "1 2 3").unwrap();
    let o = run_with_map("deblur", &f.path("blurry.png"), &txt, &out, &[]);
    assert_failed_without_output(&o, &out, &["map.txt", "extension"]);
    // Unknown output extension.
    let bmp = f.path("out.bmp");
    let o = run_with_map(
        "deblur",
        &f.path("blurry.png"),
        &f.path("map.exr"),
        &bmp,
        &[],
    );
    assert_failed_without_output(&o, &bmp, &["out.bmp", ".png", ".tif", ".jpg"]);
    // JPEG cannot hold an alpha channel: refused, not dropped.
    let rgba = f.path("rgba.png");
    let image = ColorImage {
        channels: f.blurry.clone(),
        bit_depth: 8,
        alpha: Some(Plane::filled(16, 12, 0.5)),
        icc_profile: None,
        ..ColorImage::default()
    };
    write_image(&rgba, &image).unwrap();
    let jpg = f.path("out.jpg");
    let o = run_with_map("deblur", &rgba, &f.path("map.exr"), &jpg, &[]);
    assert_failed_without_output(&o, &jpg, &["out.jpg", "alpha"]);
    // Not an image.
    let fake = f.path("fake.png");
    std::fs::write(&fake, "not a png").unwrap();
    let o = run_with_map("deblur", &fake, &f.path("map.exr"), &out, &[]);
    assert_failed_without_output(&o, &out, &["fake.png"]);
    // An in-focus blur outside [0, 6] px.
    let o = run_with_map(
        "deblur",
        &f.path("blurry.png"),
        &f.path("map.exr"),
        &out,
        &["--in-focus-blur=7"],
    );
    assert_failed_without_output(&o, &out, &["--in-focus-blur"]);
}

#[test]
fn detect_thresholds_the_map_between_its_extremes() {
    let f = Fixture::new(20, 10, 1.0);
    // Left half r = 1, right half r = 5: τ(β = 0.2) = 1.8, so the right half is blurred.
    let map = Plane::from_fn(20, 10, |x, _| if x < 10 { 1.0 } else { 5.0 });
    let map_path = f.path("halves.npy");
    write_map(&map_path, &map).unwrap();
    let out = f.path("mask.png");
    let o = run_with_map("detect", &f.path("blurry.png"), &map_path, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mask = load_image(&out).unwrap();
    assert_eq!(mask.bit_depth, 8);
    for y in 0..10 {
        for x in 0..20 {
            let want = if x < 10 { 0.0 } else { 1.0 };
            assert_eq!(mask.channels[0].get(x, y), want, "({x}, {y})");
        }
    }
}

#[test]
fn detect_bad_inputs_fail_clearly_and_write_nothing() {
    let f = Fixture::new(16, 12, 1.5);
    let out = f.path("mask.png");
    let o = run_with_map(
        "detect",
        &f.path("blurry.png"),
        &f.path("map.exr"),
        &out,
        &["--beta", "1.5"],
    );
    assert_failed_without_output(&o, &out, &["--beta", "[0, 1]"]);
    let o = run_with_map("detect", &f.path("gone.png"), &f.path("map.exr"), &out, &[]);
    assert_failed_without_output(&o, &out, &["gone.png", "no such file"]);
    let small = f.path("small.npy");
    write_map(&small, &Plane::filled(16, 11, 1.0)).unwrap();
    let o = run_with_map("detect", &f.path("blurry.png"), &small, &out, &[]);
    assert_failed_without_output(&o, &out, &["small.npy", "16×11"]);
    let tif = f.path("mask.tif");
    let o = run_with_map(
        "detect",
        &f.path("blurry.png"),
        &f.path("map.exr"),
        &tif,
        &[],
    );
    assert_failed_without_output(&o, &tif, &["mask.tif", ".png"]);
}

//! Hostile input through the real binary: every case runs `dme` in a fresh copy of a fixture
//! folder, under an address-space and CPU-time limit (so a regression to unbounded allocation
//! or time fails here instead of swapping), and checks its exit code, the words of its one-line
//! error, and that afterwards the folder holds exactly what it held before plus the files the
//! case is meant to create: nothing overwritten, nothing partial, no temporary file left.

use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use dme::Plane;

use crate::util::{fixture, stderr, textured_rgb, tree};

/// Address space of one run: far above what these small inputs need, far below what an
/// unchecked header (30000² RGBA16, a 99999² map) would ask for.
pub const MEMORY_LIMIT: u64 = 2 << 30;
/// CPU seconds of one run.
const CPU_LIMIT: u64 = 120;

/// `dme` under the memory and CPU limits, with its cache in `cache`.
pub fn limited_dme(cache: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dme"));
    c.env("XDG_CACHE_HOME", cache);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(|| {
            let set = |what, v: u64| {
                let lim = libc::rlimit {
                    rlim_cur: v,
                    rlim_max: v,
                };
                libc::setrlimit(what, &lim)
            };
            set(libc::RLIMIT_AS, MEMORY_LIMIT);
            set(libc::RLIMIT_CPU, CPU_LIMIT);
            Ok(())
        });
    }
    c
}

/// The photograph most cases use: 64×48 RGB.
const W: u32 = 64;
const H: u32 = 48;

fn write_png_rgb(path: &Path, w: u32, h: u32) {
    textured_rgb(w, h).save(path).unwrap();
}

fn map_plane(w: usize, h: usize) -> Plane {
    Plane::from_fn(w, h, |x, _| 0.5 + 2.5 * x as f32 / w as f32)
}

/// A map with `bad` at one pixel.
fn map_with(bad: f32) -> Plane {
    let mut m = map_plane(W as usize, H as usize);
    m.data[5] = bad;
    m
}

/// A PNG that is only a header (claiming `w × h`, `depth` bits, colour type `ct`), a few
/// bytes of image data and its end.
fn png_header_only(w: u32, h: u32, depth: u8, ct: u8) -> Vec<u8> {
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([depth, ct, 0, 0, 0]);
    for (kind, data) in [
        (&b"IHDR"[..], &ihdr[..]),
        (
            &b"IDAT"[..],
            &[0x78, 0x9c, 0x63, 0x00, 0x00, 0x00, 0x01, 0x00, 0x01][..],
        ),
        (&b"IEND"[..], &[][..]),
    ] {
        let mut chunk = kind.to_vec();
        chunk.extend(data);
        png.extend((data.len() as u32).to_be_bytes());
        png.extend(&chunk);
        png.extend(crc32fast::hash(&chunk).to_be_bytes());
    }
    png
}

/// A real small EXR map whose header claims `side × side` pixels.
fn exr_claiming(side: i32) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.exr");
    dme::internals::imageio::write_exr(&p, &Plane::filled(4, 4, 1.0)).unwrap();
    let mut bytes = std::fs::read(&p).unwrap();
    for name in [&b"dataWindow\0box2i\0"[..], &b"displayWindow\0box2i\0"[..]] {
        let at = bytes
            .windows(name.len())
            .position(|w| w == name)
            .expect("window attribute")
            + name.len()
            + 4;
        bytes[at + 8..at + 12].copy_from_slice(&(side - 1).to_le_bytes());
        bytes[at + 12..at + 16].copy_from_slice(&(side - 1).to_le_bytes());
    }
    bytes
}

fn npy_claiming(h: usize, w: usize) -> Vec<u8> {
    let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({h}, {w}), }}");
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    bytes
}

fn jpeg_bytes(w: u32, h: u32) -> Vec<u8> {
    use image::ImageEncoder;
    let img = textured_rgb(w, h);
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 90)
        .write_image(img.as_raw(), w, h, image::ExtendedColorType::Rgb8)
        .unwrap();
    bytes
}

/// A tiny dataset of `n` 48×48 images in `dir`, ground truth given by `truth(i)`.
fn dataset(dir: &Path, n: usize, truth: impl Fn(usize) -> Plane, tweak: impl Fn(&mut String)) {
    std::fs::create_dir_all(dir.join("images")).unwrap();
    std::fs::create_dir_all(dir.join("gt")).unwrap();
    let mut entries = Vec::new();
    for i in 0..n {
        let img = Plane::from_fn(48, 48, |x, y| {
            0.3 + 0.4 * (((x * (i + 2) + y) / 3) % 2) as f32
        });
        dme::internals::imageio::write_grey_png(&dir.join(format!("images/{i}.png")), &img, 8)
            .unwrap();
        dme::internals::imageio::write_exr(&dir.join(format!("gt/{i}.exr")), &truth(i)).unwrap();
        let split = if i + 1 == n { "test" } else { "train" };
        entries.push(format!(
            r#"{{"id": "{i}", "image": "images/{i}.png", "ground_truth": "gt/{i}.exr", "kind": "uniform", "split": "{split}"}}"#
        ));
    }
    let mut manifest = format!(
        r#"{{"version": 1, "name": "tiny", "entries": [{}]}}"#,
        entries.join(", ")
    );
    tweak(&mut manifest);
    std::fs::write(dir.join("manifest.json"), manifest).unwrap();
}

/// Everything the cases read, built once.
fn master() -> &'static Path {
    static MASTER: OnceLock<tempfile::TempDir> = OnceLock::new();
    MASTER
        .get_or_init(|| {
            let t = tempfile::tempdir().unwrap();
            build_master(t.path());
            t
        })
        .path()
}

fn build_master(d: &Path) {
    let put = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    };
    // Photographs.
    write_png_rgb(&d.join("photo.png"), W, H);
    write_png_rgb(&d.join("c.png"), W, H);
    std::fs::create_dir_all(d.join("dup")).unwrap();
    write_png_rgb(&d.join("dup/c.png"), W, H);
    put("c.jpg", &jpeg_bytes(W, H));
    put("photo.jpg", &jpeg_bytes(W, H));
    let big_jpeg = jpeg_bytes(96, 96);
    for (name, cut) in [("cut10.jpg", 0.1), ("cut50.jpg", 0.5), ("cut99.jpg", 0.99)] {
        put(name, &big_jpeg[..(big_jpeg.len() as f64 * cut) as usize]);
    }
    let png = std::fs::read(d.join("photo.png")).unwrap();
    put("cut.png", &png[..png.len() / 2]);
    let img = image::DynamicImage::ImageRgb8(textured_rgb(W, H));
    img.save(d.join("photo.tif")).unwrap();
    let tif = std::fs::read(d.join("photo.tif")).unwrap();
    put("cut.tif", &tif[..tif.len() / 2]);
    write_png_rgb(&d.join("one.png"), 1, 1);
    write_png_rgb(&d.join("seven.png"), 7, 7);
    let float = image::DynamicImage::ImageRgb32F(img.to_rgb32f());
    float.save(d.join("photo_linear.exr")).unwrap();
    float
        .save(d.join("float.tif"))
        .unwrap_or_else(|_| put("float.tif", b"II*\0"));
    {
        use tiff::encoder::{colortype::Gray32Float, TiffEncoder};
        let mut buf = std::io::Cursor::new(Vec::new());
        let data: Vec<f32> = (0..W * H).map(|i| (i % 97) as f32 / 97.0).collect();
        TiffEncoder::new(&mut buf)
            .unwrap()
            .write_image::<Gray32Float>(W, H, &data)
            .unwrap();
        put("grey_float.tif", buf.get_ref());
    }
    put("huge.png", &png_header_only(30000, 30000, 8, 2));
    put("huge16.png", &png_header_only(29999, 29999, 16, 6));
    put("empty.png", b"");
    put("text.png", b"this is not an image at all, just words\n");
    put("anim.gif", b"GIF89a\x01\x00\x01\x00\x80\x00\x00\xff\xff\xff\x00\x00\x00!\xf9\x04\x00\x00\x00\x00\x00,\x00\x00\x00\x00\x01\x00\x01\x00\x00\x02\x02D\x01\x00;");
    std::fs::create_dir_all(d.join("folder.png")).unwrap();
    // Maps of the photograph.
    let map = map_plane(W as usize, H as usize);
    dme::internals::imageio::write_map(&d.join("map.exr"), &map).unwrap();
    dme::internals::imageio::write_map(&d.join("map.npy"), &map).unwrap();
    dme::internals::imageio::write_map(&d.join("map16.png"), &map).unwrap();
    for (name, v) in [
        ("nan.exr", f32::NAN),
        ("inf.exr", f32::INFINITY),
        ("neginf.exr", f32::NEG_INFINITY),
        ("neg.exr", -1.0),
        ("big.exr", 1e9),
        ("tiny.exr", 0.1),
    ] {
        dme::internals::imageio::write_map(&d.join(name), &map_with(v)).unwrap();
    }
    dme::internals::imageio::write_map(&d.join("nan.npy"), &map_with(f32::NAN)).unwrap();
    dme::internals::imageio::write_map(&d.join("wrong.exr"), &map_plane(32, 32)).unwrap();
    dme::internals::imageio::write_grey_png(&d.join("map8.png"), &map.map(|r| r / 10.0), 8)
        .unwrap();
    write_png_rgb(&d.join("mapcolor.png"), W, H);
    put("bigclaim.exr", &exr_claiming(60000));
    put("bigclaim.npy", &npy_claiming(99999, 99999));
    let mut short = npy_claiming(H as usize, W as usize);
    short.extend([0u8; 40]);
    put("short.npy", &short);
    put("text.exr", b"not an exr file");
    put("map.tif", &tif);
    // Models (copied into the cases that need them).
    let rtf = std::fs::read(fixture("models/rtf.rtf")).unwrap();
    put(
        "garbage.rtf",
        b"not a model, just some bytes that are long enough",
    );
    put("cut.rtf", &rtf[..1000]);
    let mut flipped = rtf.clone();
    flipped[rtf.len() / 2] ^= 0x40;
    put("flipped.rtf", &flipped);
    let mut version = rtf[..64].to_vec();
    version[8] = 99;
    put("version.rtf", &version);
    put("empty.rtf", b"");
    // Datasets.
    let good = |_| Plane::filled(48, 48, 2.0);
    dataset(&d.join("set"), 4, good, |_| {});
    dataset(
        &d.join("nanset"),
        4,
        |i| {
            let mut p = Plane::filled(48, 48, 2.0);
            if i == 1 {
                p.data[7] = f32::NAN;
            }
            p
        },
        |_| {},
    );
    dataset(
        &d.join("negset"),
        4,
        |_| Plane::filled(48, 48, -1.0),
        |_| {},
    );
    dataset(
        &d.join("sizeset"),
        4,
        |_| Plane::filled(40, 48, 2.0),
        |_| {},
    );
    dataset(&d.join("dupset"), 4, good, |m| {
        *m = m.replace(r#""id": "1""#, r#""id": "0""#)
    });
    dataset(&d.join("missingset"), 4, good, |m| {
        *m = m.replace("images/2.png", "images/nothere.png")
    });
    dataset(&d.join("versionset"), 4, good, |m| {
        *m = m.replace(r#""version": 1"#, r#""version": 99"#)
    });
    dataset(&d.join("jsonset"), 4, good, |m| m.truncate(m.len() / 2));
    dataset(&d.join("escapeset"), 4, good, |m| {
        *m = m.replace("images/2.png", "../photo.png")
    });
    std::fs::create_dir_all(d.join("noset")).unwrap();
    put("noset/readme.txt", b"no manifest here");
    // Configurations.
    put("bigwindow.json", br#"{"likelihood": {"window": 100001}}"#);
    put("depth.json", br#"{"train": {"depth": 99}}"#);
    put(
        "candidates.json",
        br#"{"train": {"candidates": 1000000000}}"#,
    );
    put("badconfig.json", br#"{"train": {"depth": "#);
    put("unknown.json", br#"{"tree_depth": 4}"#);
    std::fs::create_dir_all(d.join("out")).unwrap();
    std::fs::create_dir_all(d.join("full")).unwrap();
    write_png_rgb(&d.join("full/a.png"), W, H);
    write_png_rgb(&d.join("full/b.png"), W, H);
}

/// One hostile run and what it must do.
struct Case {
    /// Arguments, split on spaces, run in the case's folder.
    args: &'static str,
    /// Exit status: 0 success, 1 refused, 2 bad usage.
    code: i32,
    /// Words the error (or, on success, a warning) must contain.
    says: &'static [&'static str],
    /// Files that must be new afterwards (and no others).
    creates: &'static [&'static str],
    /// Copy the shipped models in as `rtf.rtf` and `full.rtf`.
    models: bool,
    /// Extra preparation of the case's folder.
    prep: Option<fn(&Path)>,
}

const fn refused(args: &'static str, says: &'static [&'static str]) -> Case {
    Case {
        args,
        code: 1,
        says,
        creates: &[],
        models: false,
        prep: None,
    }
}

const fn usage(args: &'static str, says: &'static [&'static str]) -> Case {
    Case {
        code: 2,
        ..refused(args, says)
    }
}

const fn ok(args: &'static str, creates: &'static [&'static str]) -> Case {
    Case {
        code: 0,
        creates,
        ..refused(args, &[])
    }
}

impl Case {
    const fn models(mut self) -> Case {
        self.models = true;
        self
    }
    const fn prep(mut self, f: fn(&Path)) -> Case {
        self.prep = Some(f);
        self
    }
    const fn says(mut self, words: &'static [&'static str]) -> Case {
        self.says = words;
        self
    }
}

fn copy_tree(from: &Path, to: &Path) {
    for (rel, bytes) in tree(from) {
        let p = to.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
    // Empty folders too.
    for e in walkdirs(from) {
        std::fs::create_dir_all(to.join(e.strip_prefix(from).unwrap())).unwrap();
    }
}

fn walkdirs(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.push(p.clone());
            out.extend(walkdirs(&p));
        }
    }
    out
}

/// Run one case; `Err` says how it failed.
fn check(case: &Case) -> Result<(), String> {
    let work = tempfile::tempdir().unwrap();
    let dir = work.path().join("case");
    let cache = work.path().join("cache");
    copy_tree(master(), &dir);
    if case.models {
        for m in ["rtf.rtf", "full.rtf"] {
            std::fs::copy(fixture(&format!("models/{m}")), dir.join(m)).unwrap();
        }
    }
    if let Some(prep) = case.prep {
        prep(&dir);
    }
    let before: BTreeMap<PathBuf, Vec<u8>> = tree(&dir).into_iter().collect();
    let o: Output = limited_dme(&cache)
        .args(case.args.split(' '))
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = stderr(&o);
    match o.status.code() {
        Some(c) if c == case.code => {}
        Some(c) => return Err(format!("exit {c}, expected {}: {err}", case.code)),
        None => return Err(format!("killed by a signal ({:?}): {err}", o.status)),
    }
    if err.contains("panicked") {
        return Err(format!("panicked: {err}"));
    }
    let lower = err.to_lowercase();
    // A batch that partly failed reports each input on its own line.
    if case.code != 0 && case.creates.is_empty() {
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        if lines.len() != 1 || !lines[0].starts_with("error: ") {
            return Err(format!("not a one-line error: {err}"));
        }
    }
    for w in case.says {
        if !lower.contains(&w.to_lowercase()) {
            return Err(format!("message lacks {w:?}: {err}"));
        }
    }
    let after: BTreeMap<PathBuf, Vec<u8>> = tree(&dir).into_iter().collect();
    for (p, bytes) in &before {
        match after.get(p) {
            Some(b) if b == bytes => {}
            Some(_) => return Err(format!("{} was changed", p.display())),
            None => return Err(format!("{} was removed", p.display())),
        }
    }
    let new: BTreeSet<String> = after
        .keys()
        .filter(|p| !before.contains_key(*p))
        .map(|p| p.display().to_string())
        .collect();
    let want: BTreeSet<String> = case.creates.iter().map(|s| s.to_string()).collect();
    if new != want {
        return Err(format!("files created {new:?}, expected {want:?}"));
    }
    Ok(())
}

/// Run a table of cases; report every failure at once.
fn run_table(cases: &[Case]) -> usize {
    use rayon::prelude::*;
    let failures: Vec<String> = cases
        .par_iter()
        .filter_map(|c| check(c).err().map(|e| format!("dme {}\n    {e}", c.args)))
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
    cases.len()
}

fn hard_link_victim(d: &Path) {
    std::fs::hard_link(d.join("photo.png"), d.join("link.png")).unwrap();
}

fn symlink_victim(d: &Path) {
    std::os::unix::fs::symlink(d.join("photo.png"), d.join("soft.png")).unwrap();
}

fn hard_link_map(d: &Path) {
    std::fs::hard_link(d.join("map16.png"), d.join("maplink.png")).unwrap();
}

/// Outputs that would overwrite what a command reads.
const OVERWRITES: &[Case] = &[
    refused(
        "estimate photo.png -o photo.png",
        &["photo.png", "overwrite"],
    ),
    refused("estimate photo.png -o ./photo.png", &["overwrite"]),
    refused(
        "estimate photo.png -o m.exr --preview photo.png",
        &["overwrite", "preview"],
    ),
    refused(
        "estimate photo.png -o m.png --preview m.png",
        &["same file"],
    ),
    refused("estimate photo.png -o link.png", &["overwrite"]).prep(hard_link_victim),
    refused("estimate photo.png -o soft.png", &["overwrite"]).prep(symlink_victim),
    refused("estimate soft.png -o photo.png", &["overwrite"]).prep(symlink_victim),
    refused(
        "estimate photo.png -o rtf.rtf.png -m rtf --model rtf.rtf.png",
        &[],
    )
    .says(&["rtf.rtf.png"]),
    refused(
        "estimate photo.png -o full.rtf -m full --model full.rtf",
        &["unknown extension"],
    )
    .models(),
    refused("deblur photo.png -o photo.png", &["overwrite"]),
    refused(
        "deblur photo.png --map map16.png -o map16.png",
        &["overwrite", "map"],
    ),
    refused(
        "deblur photo.png --map maplink.png -o map16.png",
        &["overwrite"],
    )
    .prep(hard_link_map),
    refused("detect photo.png -o photo.png", &["overwrite"]),
    refused(
        "detect photo.png --map map16.png -o map16.png",
        &["overwrite", "map"],
    ),
    refused("estimate c.png photo.png -o . --format png", &["overwrite"]),
    refused(
        "estimate full/a.png full/b.png -o full --format png",
        &["overwrite"],
    ),
    refused(
        "eval --dataset set --methods ml --json set/manifest.json",
        &["dataset"],
    ),
    refused(
        "eval --dataset set --methods ml --json set/report.json",
        &["inside"],
    ),
    refused(
        "eval --dataset set --methods ml --detect --plot set/pr.png",
        &["inside"],
    ),
    refused(
        "train --dataset set --preset tiny -o set/manifest.json",
        &["dataset"],
    ),
    refused(
        "train --dataset set --preset tiny -o set/model.rtf",
        &["inside"],
    ),
    refused(
        "train --dataset set --on-top-of rtf.rtf -o rtf.rtf",
        &["overwrite", "base model"],
    )
    .models(),
    refused(
        "train --dataset set --config depth.json -o depth.json",
        &["overwrite"],
    ),
    refused("synth --out set --count 2 --size 32", &["not empty"]),
    refused(
        "synth --out photo.png --count 2 --size 32",
        &["not a folder"],
    ),
    refused(
        "synth --out set/sub --sources set --count 2 --size 32",
        &["inside"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model photo.png",
        &["not a dme rtf model"],
    ),
    refused(
        "deblur photo.png --map photo.png -o out.png",
        &["colour image"],
    ),
    refused(
        "eval --dataset set --methods rtf --model-rtf set/manifest.json --json x.json",
        &["not a dme rtf model"],
    ),
];

/// Batches whose names collide keep every output.
const BATCHES: &[Case] = &[
    ok(
        "estimate c.png dup/c.png -o out -m ml",
        &["out/c.exr", "out/dup/c.exr"],
    )
    .says(&[]),
    ok(
        "estimate c.png c.jpg -o out -m ml",
        &["out/c.png.exr", "out/c.jpg.exr"],
    ),
    ok(
        "estimate c.png dup/c.png -o out -m ml --format npy",
        &[
            "out/c.npy",
            "out/c.npy.json",
            "out/dup/c.npy",
            "out/dup/c.npy.json",
        ],
    ),
    ok(
        "estimate photo.png c.png -o out -m ml --format png",
        &["out/photo.png", "out/c.png"],
    ),
    Case {
        code: 1,
        says: &["1 of 2 inputs failed"],
        creates: &["out/photo.exr"],
        ..ok("estimate photo.png text.png -o out -m ml", &[])
    },
    refused(
        "estimate photo.png c.png -o out --format jpg -m ml",
        &["--format"],
    ),
    refused(
        "estimate photo.png c.png -o missing -m ml",
        &["existing folder"],
    ),
    refused(
        "estimate photo.png c.png -o out --preview p.png -m ml",
        &["batch"],
    ),
];

/// Inputs that ask for unbounded memory or time.
const UNBOUNDED: &[Case] = &[
    refused(
        "estimate huge.png -o m.exr",
        &["huge.png", "900 MP", "--max-pixels"],
    ),
    refused("estimate huge.png -o m.exr -m ml", &["900 MP"]),
    refused("deblur huge.png -o out.png", &["900 MP"]),
    refused("detect huge.png -o out.png", &["900 MP"]),
    refused("estimate huge16.png -o m.exr", &["huge16.png", "MP"]),
    refused(
        "estimate huge.png -o m.exr --max-pixels 1000",
        &["too little data"],
    ),
    refused(
        "estimate huge16.png -o m.exr --max-pixels 5000",
        &["too little data"],
    ),
    usage(
        "estimate photo.png -o m.exr --max-pixels 0",
        &["--max-pixels"],
    ),
    usage(
        "estimate photo.png -o m.exr --max-pixels 1e12",
        &["--max-pixels"],
    ),
    refused(
        "estimate photo.png -o m.exr --max-pixels 0.001",
        &["above the limit"],
    ),
    refused(
        "deblur photo.png --map bigclaim.exr -o out.png",
        &["bigclaim.exr", "60000×60000"],
    ),
    refused(
        "detect photo.png --map bigclaim.exr -o out.png",
        &["60000×60000"],
    ),
    refused(
        "deblur photo.png --map bigclaim.npy -o out.png",
        &["bigclaim.npy", "99999×99999"],
    ),
    refused(
        "detect photo.png --map bigclaim.npy -o out.png",
        &["99999×99999"],
    ),
    refused("detect photo.png --map short.npy -o out.png", &["bytes"]),
    usage(
        "estimate photo.png -o m.exr --window 100001",
        &["--window", "5-201"],
    ),
    usage(
        "eval --dataset set --methods ml --window 100001",
        &["--window"],
    ),
    usage("estimate photo.png -o m.exr --window 601", &["--window"]),
    usage(
        "estimate photo.png -o m.exr --window 202",
        &["--window", "odd"],
    ),
    usage("estimate photo.png -o m.exr --r-step 1e-7", &["--r-step"]),
    usage("estimate photo.png -o m.exr --r-step 0", &["--r-step"]),
    usage(
        "eval --dataset set --methods ml --r-step 1e-7",
        &["--r-step"],
    ),
    usage(
        "estimate photo.png -o m.exr --noise-sigma 5",
        &["--noise-sigma"],
    ),
    refused(
        "train --dataset set --config bigwindow.json -o m.rtf",
        &["window", "5-201"],
    ),
    refused(
        "train --dataset set --config depth.json -o m.rtf",
        &["train.depth", "0-16"],
    ),
    refused(
        "train --dataset set --config candidates.json -o m.rtf",
        &["train.candidates"],
    ),
    refused("synth --out s --size 100000", &["4096"]),
    refused("synth --out s --count 1000000", &["100000"]),
    refused("synth --out s --train 99999999 --test 1", &["100000"]),
    refused(
        "estimate /dev/zero -o m.exr",
        &["/dev/zero", "not an image"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model /dev/zero",
        &["/dev/zero", "not a dme"],
    ),
    refused(
        "deblur photo.png --map /dev/zero -o out.png",
        &["/dev/zero"],
    ),
    refused(
        "train --dataset set --preset tiny --depth 99 -o m.rtf",
        &["train.depth"],
    ),
    refused(
        "train --dataset set --preset tiny --stages 99 -o m.rtf",
        &["stages"],
    ),
    refused(
        "train --dataset set --preset tiny --connectivity 9 -o m.rtf",
        &["connectivity"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --erosion 1000000",
        &["--erosion"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --cg-iterations 100000000",
        &["--cg-iterations"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --passes 1000",
        &["--passes"],
    ),
];

/// Numbers clap or the library once accepted into an overflow or a panic.
const OVERFLOWS: &[Case] = &[
    usage(
        "estimate photo.png -o m.exr --window 9223372036854775809",
        &["--window"],
    ),
    usage(
        "eval --dataset set --methods ml --window 9223372036854775809",
        &["--window"],
    ),
    usage(
        "estimate photo.png -o m.exr --window 18446744073709551615",
        &["--window"],
    ),
    usage("estimate photo.png -o m.exr --window=-3", &["--window"]),
    usage("estimate photo.png -o m.exr --window=-5", &["--window"]),
    refused("synth --out s --size 18446744073709551615", &["4096"]),
    refused("synth --out s --count 18446744073709551615", &["100000"]),
    usage("synth --out s --count 18446744073709551616", &["--count"]),
    refused(
        "synth --out s --train 18446744073709551615 --test 18446744073709551615",
        &["too many"],
    ),
    refused(
        "synth --out s --train 9223372036854775807 --test 9223372036854775807",
        &["100000"],
    ),
    usage("synth --out s --seed -1", &[]),
    usage("estimate photo.png -o m.exr --r-step nan", &["--r-step"]),
    usage(
        "estimate photo.png -o m.exr --noise-sigma nan",
        &["--noise-sigma"],
    ),
    usage("estimate photo.png -o m.exr --noise-sigma -1", &[]),
    refused("detect photo.png -o out.png --beta 1e40", &["--beta"]),
    refused("detect photo.png -o out.png --beta=nan", &["--beta"]),
    refused("detect photo.png -o out.png --beta 2", &["--beta"]),
];

/// Inputs that once gave a map with no word of warning.
const SILENTLY_WRONG: &[Case] = &[
    refused(
        "estimate cut10.jpg -o m.exr -m ml",
        &["cut10.jpg", "truncated"],
    ),
    refused("estimate cut50.jpg -o m.exr -m ml", &["truncated"]),
    refused("estimate cut99.jpg -o m.exr -m ml", &["truncated"]),
    refused("deblur cut50.jpg --map map.exr -o out.png", &["truncated"]),
    refused("detect cut99.jpg -o out.png -m ml", &["truncated"]),
    Case {
        says: &["warning", "ends early"],
        ..ok(
            "estimate cut50.jpg -o m.exr -m ml --allow-truncated",
            &["m.exr"],
        )
    },
    refused("estimate cut.png -o m.exr -m ml", &["cut.png"]),
    refused("estimate cut.tif -o m.exr -m ml", &["cut.tif"]),
    refused(
        "estimate photo.png -o m.exr -m full --model rtf.rtf",
        &["rtf_k model", "--method rtf"],
    )
    .models(),
    refused(
        "estimate photo.png -o m.exr -m rtf --model full.rtf",
        &["full-method", "--method full"],
    )
    .models(),
    refused(
        "deblur photo.png -o out.png -m full --model rtf.rtf",
        &["rtf_k"],
    )
    .models(),
    refused(
        "eval --dataset set --methods full --model-full rtf.rtf",
        &["rtf_k"],
    )
    .models(),
    refused(
        "eval --dataset set --methods rtf --model-rtf full.rtf",
        &["full-method"],
    )
    .models(),
    refused(
        "detect photo.png --map nan.exr -o out.png",
        &["nan.exr", "not a radius"],
    ),
    refused(
        "deblur photo.png --map nan.exr -o out.png",
        &["nan.exr", "not a radius"],
    ),
    refused(
        "detect photo.png --map inf.exr -o out.png",
        &["inf.exr", "not a radius"],
    ),
    refused(
        "deblur photo.png --map inf.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "detect photo.png --map neginf.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "deblur photo.png --map neginf.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "detect photo.png --map neg.exr -o out.png",
        &["value -1", "not a radius"],
    ),
    refused(
        "deblur photo.png --map neg.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "detect photo.png --map big.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "deblur photo.png --map big.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "detect photo.png --map tiny.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "deblur photo.png --map nan.npy -o out.png",
        &["nan.npy", "not a radius"],
    ),
    refused("detect photo.png --map map8.png -o out.png", &["8-bit"]),
    refused("deblur photo.png --map map8.png -o out.png", &["8-bit"]),
    refused(
        "detect photo.png --map mapcolor.png -o out.png",
        &["colour image"],
    ),
    refused(
        "deblur photo.png --map mapcolor.png -o out.png",
        &["colour image"],
    ),
    refused(
        "detect photo.png --map wrong.exr -o out.png",
        &["32×32", "64×48"],
    ),
    refused("deblur photo.png --map wrong.exr -o out.png", &["32×32"]),
    refused(
        "detect photo.png --map text.exr -o out.png",
        &["not an exr"],
    ),
    refused(
        "detect photo.png --map map.tif -o out.png",
        &["unknown map extension"],
    ),
    refused(
        "eval --dataset nanset --methods ml --split all",
        &["nanset", "not a radius"],
    ),
    refused(
        "eval --dataset negset --methods ml --split all",
        &["not a radius"],
    ),
    refused(
        "eval --dataset sizeset --methods ml --split all",
        &["40×48"],
    ),
    refused(
        "train --dataset nanset --preset tiny -o m.rtf",
        &["not a radius"],
    ),
    refused(
        "train --dataset negset --preset tiny -o m.rtf",
        &["value -1", "not a radius"],
    ),
    refused("train --dataset sizeset --preset tiny -o m.rtf", &["40×48"]),
    refused(
        "detect photo.png --map map.exr -m ml -o out.png",
        &["--map gives the map"],
    ),
];

/// Messages that must name the flag or file at fault and the rule it broke.
const MESSAGES: &[Case] = &[
    refused(
        "deblur photo.png --map map.exr -o out.png --lambda=-1",
        &["--lambda", "[0, 1]"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --lambda 5",
        &["--lambda"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --lambda=nan",
        &["--lambda", "finite"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --lambda=inf",
        &["--lambda"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --alpha 0",
        &["--alpha", "(0, 2]"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --alpha 3",
        &["--alpha"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --alpha=nan",
        &["--alpha"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --passes 0",
        &["--passes"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --cg-tolerance 0",
        &["--cg-tolerance"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --cg-tolerance 2",
        &["--cg-tolerance"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --cg-iterations 0",
        &["--cg-iterations"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --in-focus-blur 7",
        &["--in-focus-blur"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --in-focus-blur=nan",
        &["--in-focus-blur"],
    ),
    refused(
        "deblur photo.png --map map.exr -o out.png --erosion 21",
        &["--erosion", "[0, 20]"],
    ),
    refused("magnify photo.png -o photo.png", &["overwrite"]),
    refused(
        "magnify photo.png --map map16.png -o map16.png",
        &["overwrite", "map"],
    ),
    refused("magnify huge.png -o out.png", &["900 MP"]),
    refused("magnify photo.png --map wrong.exr -o out.png", &["32×32"]),
    refused(
        "magnify photo.png --map nan.exr -o out.png",
        &["nan.exr", "not a radius"],
    ),
    refused(
        "magnify photo.png --map big.exr -o out.png",
        &["not a radius"],
    ),
    refused(
        "magnify photo.png --map map.exr -o out.png --factor=nan",
        &["--factor"],
    ),
    refused(
        "magnify photo.png --map map.exr -o out.png --factor 100",
        &["--factor", "[1, 8]"],
    ),
    refused(
        "magnify photo.png --map map.exr -o out.png --max-added=inf",
        &["--max-added"],
    ),
    refused(
        "magnify photo.png --map map.exr -o out.png --in-focus=nan",
        &["--in-focus"],
    ),
    ok("magnify photo.png --map map.exr -o out.png", &["out.png"]),
    refused(
        "eval --realistic --deblur --methods ml --deblur-lambda=-1",
        &["--deblur-lambda"],
    ),
    refused(
        "eval --realistic --deblur --methods ml --deblur-passes 0",
        &["--deblur-passes"],
    ),
    refused(
        "estimate one.png -o m.exr -m ml",
        &["one.png", "1×1", "8×8"],
    ),
    refused("estimate one.png -o m.exr", &["1×1", "8×8"]),
    refused("estimate seven.png -o m.exr -m ml", &["7×7", "8×8"]),
    refused(
        "estimate grey_float.tif -o m.exr -m ml",
        &["grey_float.tif", "floating-point"],
    ),
    refused("estimate empty.png -o m.exr", &["empty.png", "empty"]),
    refused("estimate text.png -o m.exr", &["text.png", "not an image"]),
    refused("estimate anim.gif -o m.exr", &["anim.gif", "not supported"]),
    refused("estimate folder.png -o m.exr", &["folder.png", "folder"]),
    refused(
        "estimate missing.png -o m.exr",
        &["missing.png", "no such file"],
    ),
    refused(
        "estimate photo.png -o m.jpg",
        &["m.jpg", "unknown extension"],
    ),
    refused("estimate photo.png -o m", &["no extension"]),
    refused(
        "estimate photo.png -o nowhere/m.exr",
        &["nowhere", "does not exist"],
    ),
    refused(
        "estimate photo.png -o m.exr --preview p.jpg",
        &["p.jpg", "png"],
    ),
    refused(
        "estimate photo.png -o m.exr --preview nowhere/p.png",
        &["nowhere", "does not exist"],
    ),
    refused(
        "deblur photo.png -o nowhere/out.png --map map.exr",
        &["does not exist"],
    ),
    refused(
        "deblur photo.png -o out.gif --map map.exr",
        &["out.gif", "extension"],
    ),
    refused(
        "detect photo.png -o out.jpg --map map.exr",
        &["out.jpg", "png"],
    ),
    refused(
        "estimate photo.png -o m.exr -m ml --model rtf.rtf",
        &["only used"],
    )
    .models(),
    usage("estimate photo.png -o m.exr -m nosuch", &["nosuch"]),
    usage("estimate photo.png", &["--output"]),
    usage("estimate", &["required"]),
    usage("nosuchcommand", &["nosuchcommand"]),
    refused(
        "train --dataset nowhere --preset tiny -o m.rtf",
        &["nowhere"],
    ),
    refused(
        "train --dataset set --preset tiny -o nowhere/m.rtf",
        &["nowhere", "does not exist"],
    ),
    refused(
        "train --dataset set --config badconfig.json -o m.rtf",
        &["badconfig.json"],
    ),
    refused(
        "train --dataset set --config unknown.json -o m.rtf",
        &["tree_depth"],
    ),
    refused(
        "train --dataset set --config missing.json -o m.rtf",
        &["missing.json"],
    ),
    refused(
        "train --dataset set --preset tiny --split nosuch -o m.rtf",
        &["nosuch"],
    ),
    refused(
        "eval --dataset set --methods ml --json nowhere/r.json",
        &["nowhere"],
    ),
    refused(
        "eval --dataset set --methods ml --detect --plot pr.jpg",
        &["pr.jpg", "png"],
    ),
];

/// Models and datasets that are not what they claim.
const CORRUPT: &[Case] = &[
    refused(
        "estimate photo.png -o m.exr -m rtf --model garbage.rtf",
        &["garbage.rtf", "magic"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model cut.rtf",
        &["cut.rtf", "truncated"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model flipped.rtf",
        &["flipped.rtf"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model version.rtf",
        &["version 99"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model empty.rtf",
        &["empty"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model nothere.rtf",
        &["nothere.rtf"],
    ),
    refused(
        "estimate photo.png -o m.exr -m rtf --model out",
        &["folder"],
    ),
    refused(
        "train --dataset set --on-top-of garbage.rtf -o m.rtf",
        &["garbage.rtf"],
    ),
    refused(
        "eval --dataset set --methods rtf --model-rtf cut.rtf",
        &["cut.rtf"],
    ),
    refused(
        "deblur photo.png -o out.png -m rtf --model flipped.rtf",
        &["flipped.rtf"],
    ),
    refused(
        "eval --dataset noset --methods ml",
        &["noset", "manifest.json"],
    ),
    refused("eval --dataset nowhere --methods ml", &["nowhere"]),
    refused("eval --dataset dupset --methods ml", &["duplicate id"]),
    refused("eval --dataset missingset --methods ml", &["missing file"]),
    refused("eval --dataset versionset --methods ml", &["version 99"]),
    refused("eval --dataset jsonset --methods ml", &["invalid json"]),
    refused(
        "eval --dataset escapeset --methods ml --split all",
        &["escapeset"],
    ),
    refused(
        "train --dataset noset --preset tiny -o m.rtf",
        &["manifest.json"],
    ),
    refused(
        "train --dataset dupset --preset tiny -o m.rtf",
        &["duplicate id"],
    ),
    refused(
        "train --dataset versionset --preset tiny -o m.rtf",
        &["version 99"],
    ),
    refused(
        "eval --dataset set --methods ml --split nosuch",
        &["nosuch"],
    ),
    refused(
        "eval --dataset photo.png --methods ml",
        &["not a directory"],
    ),
];

/// What works must keep working, and write what it says.
const WORKING: &[Case] = &[
    ok("estimate photo.png -o m.exr -m ml", &["m.exr"]),
    ok(
        "estimate photo.jpg -o m.npy -m ml",
        &["m.npy", "m.npy.json"],
    ),
    ok("estimate float.tif -o m.exr -m ml", &["m.exr"]),
    ok("estimate photo_linear.exr -o m.exr -m ml", &["m.exr"]),
    ok(
        "estimate photo.png -o m.exr -m ml --input-transfer gamma=2.2",
        &["m.exr"],
    ),
    ok(
        "estimate photo.png -o m.exr -m ml --input-transfer encoded",
        &["m.exr"],
    ),
    ok(
        "estimate photo.png -o m.exr -m ml --input-transfer linear",
        &["m.exr"],
    ),
    ok(
        "estimate photo.tif -o m.png -m ml --preview p.png",
        &["m.png", "p.png"],
    ),
    ok(
        "estimate photo.png -o m.exr -m rtf --model rtf.rtf",
        &["m.exr"],
    )
    .models(),
    ok("estimate photo.png -o m.exr", &["m.exr"]),
    ok("estimate photo.png -o out/m.exr -m ml", &["out/m.exr"]),
    ok("estimate photo.png -o out -m ml", &["out/photo.exr"]),
    ok("deblur photo.png --map map.exr -o out.png", &["out.png"]),
    ok("deblur photo.png --map map.npy -o out.tif", &["out.tif"]),
    ok("deblur photo.png --map map16.png -o out.jpg", &["out.jpg"]),
    ok("detect photo.png --map map.exr -o mask.png", &["mask.png"]),
    ok("detect photo.png -o mask.png -m ml", &["mask.png"]),
    ok("eval --dataset set --methods ml --json r.json", &["r.json"]),
    ok(
        "eval --dataset set --methods ml --split all --summary-only",
        &[],
    ),
    ok(
        "synth --out s --count 3 --size 32",
        &[
            "s/manifest.json",
            "s/images/0001.png",
            "s/images/0002.png",
            "s/images/0003.png",
            "s/gt/0001.exr",
            "s/gt/0002.exr",
            "s/gt/0003.exr",
            "s/sharp/0001.png",
            "s/sharp/0002.png",
            "s/sharp/0003.png",
        ],
    ),
    ok(
        "synth --out out --count 1 --size 32 --test 0",
        &[
            "out/manifest.json",
            "out/images/0001.png",
            "out/gt/0001.exr",
            "out/sharp/0001.png",
        ],
    ),
    ok(
        "train --dataset set --preset tiny --depth 1 -o m.rtf",
        &["m.rtf"],
    ),
];

#[test]
fn writes_over_no_input() {
    run_table(OVERWRITES);
}

#[test]
fn batch_names_never_collide() {
    run_table(BATCHES);
}

#[test]
fn no_input_allocates_or_runs_without_bound() {
    run_table(UNBOUNDED);
}

#[test]
fn numbers_never_overflow() {
    run_table(OVERFLOWS);
}

#[test]
fn nothing_is_silently_wrong() {
    run_table(SILENTLY_WRONG);
}

#[test]
fn messages_name_the_flag_or_file_and_the_rule() {
    run_table(MESSAGES);
}

#[test]
fn corrupt_models_and_datasets_are_refused() {
    run_table(CORRUPT);
}

#[test]
fn what_works_writes_what_it_says() {
    run_table(WORKING);
}

#[test]
fn the_suite_has_every_case() {
    let n = [
        OVERWRITES,
        BATCHES,
        UNBOUNDED,
        OVERFLOWS,
        SILENTLY_WRONG,
        MESSAGES,
        CORRUPT,
        WORKING,
    ]
    .iter()
    .map(|t| t.len())
    .sum::<usize>();
    assert!(n >= 150, "{n} cases");
}

/// Start `dme synth` on a set large enough to be interrupted, wait for its temporary folder.
fn start_long_synth(dir: &Path, cache: &Path) -> std::process::Child {
    let child = limited_dme(cache)
        .args(["synth", "--out", "s", "--count", "400", "--size", "256"])
        .current_dir(dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while !partial_entries(dir).iter().any(|n| n.starts_with(".dme-")) {
        assert!(started.elapsed().as_secs() < 60, "synth did not start");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // Let it write some images.
    std::thread::sleep(std::time::Duration::from_millis(300));
    child
}

fn partial_entries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn an_interrupt_leaves_no_partial_dataset() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let work = tempfile::tempdir().unwrap();
        let child = start_long_synth(work.path(), &work.path().join("cache"));
        // SAFETY: kill only sends a signal to our own child.
        unsafe { libc::kill(child.id() as i32, signal) };
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
        let left: Vec<String> = partial_entries(work.path())
            .into_iter()
            .filter(|n| n != "cache")
            .collect();
        assert!(left.is_empty(), "left behind: {left:?}");
    }
}

/// `dme` whose files may not grow beyond `bytes`, as on a full disk (writes fail with EFBIG
/// instead of the process being killed).
fn disk_full_dme(cache: &Path, bytes: u64) -> Command {
    let mut c = limited_dme(cache);
    // SAFETY: setrlimit and signal are async-signal-safe.
    unsafe {
        c.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
            Ok(())
        });
    }
    c
}

#[test]
fn a_full_disk_leaves_nothing_behind() {
    let work = tempfile::tempdir().unwrap();
    let dir = work.path().join("case");
    copy_tree(master(), &dir);
    let before = tree(&dir);
    let cache = work.path().join("cache");
    for args in [
        &["synth", "--out", "s", "--count", "3", "--size", "64"][..],
        &["estimate", "photo.png", "-o", "m.exr", "-m", "ml"],
        &["deblur", "photo.png", "--map", "map.exr", "-o", "out.png"],
        &[
            "eval",
            "--dataset",
            "set",
            "--methods",
            "ml",
            "--json",
            "r.json",
        ],
    ] {
        let o = disk_full_dme(&cache, 100)
            .args(args)
            .current_dir(&dir)
            .output()
            .unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("error:"), "{args:?}: {err}");
        assert_eq!(tree(&dir), before, "{args:?} left files: {err}");
    }
}

#[test]
fn replaced_images_are_not_read_from_a_stale_feature_cache() {
    let work = tempfile::tempdir().unwrap();
    let dir = work.path().join("case");
    copy_tree(master(), &dir);
    let cache = work.path().join("cache");
    let features = cache.join("dme").join("features");
    let train = |out: &str| {
        let o = limited_dme(&cache)
            .args([
                "train",
                "--dataset",
                "set",
                "--preset",
                "tiny",
                "--depth",
                "1",
                "-o",
                out,
            ])
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read_dir(&features).unwrap().count()
    };
    let first = train("a.rtf");
    assert_eq!(
        train("b.rtf"),
        first,
        "unchanged images come from the cache"
    );
    // Replace one training image with other content, under the same name.
    let img = Plane::from_fn(48, 48, |x, y| ((x ^ y) % 7) as f32 / 7.0);
    dme::internals::imageio::write_grey_png(&dir.join("set/images/0.png"), &img, 8).unwrap();
    assert_eq!(
        train("c.rtf"),
        first + 1,
        "the replaced image gets features of its own"
    );
}

#[test]
fn concurrent_writers_of_one_output_leave_a_whole_map() {
    let work = tempfile::tempdir().unwrap();
    let dir = work.path().join("case");
    copy_tree(master(), &dir);
    let cache = work.path().join("cache");
    let children: Vec<_> = (0..4)
        .map(|_| {
            limited_dme(&cache)
                .args(["estimate", "photo.png", "-o", "m.exr", "-m", "ml"])
                .current_dir(&dir)
                .spawn()
                .unwrap()
        })
        .collect();
    for c in children {
        assert!(c.wait_with_output().unwrap().status.success());
    }
    let map = dme::internals::imageio::read_map(
        &dir.join("m.exr"),
        dme::internals::imageio::MapCheck::of_size(64, 48),
    );
    assert!(map.is_ok(), "{map:?}");
    assert!(!partial_entries(&dir).iter().any(|n| n.ends_with(".part")));
}

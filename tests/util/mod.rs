//! Shared helpers for the integration tests: run the real `dme` binary, make small images.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn dme() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dme"))
}

pub fn run(args: &[&str]) -> Output {
    dme().args(args).output().expect("run dme")
}

/// `dme estimate INPUT -o OUT EXTRA…`.
pub fn estimate(input: &Path, out: &Path, extra: &[&str]) -> Output {
    dme()
        .arg("estimate")
        .arg(input)
        .arg("-o")
        .arg(out)
        .args(extra)
        .output()
        .expect("run dme")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

/// A textured 8-bit RGB test photograph (deterministic), `w × h`.
pub fn textured_rgb(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        let v = |a: u32, b: u32| (((x * a + y * b) ^ (x * y / 3)) % 251) as u8;
        image::Rgb([v(7, 13), v(11, 5), v(3, 17)])
    })
}

/// Files in `dir` (names), sorted.
pub fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

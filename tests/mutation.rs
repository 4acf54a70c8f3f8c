//! Mutated files fed to the decoders through the real binary: every PNG, JPEG, TIFF, EXR map
//! and model, bytes flipped, cut, overwritten or inserted, must give a map or a one-line
//! error — never a panic, a signal, or memory beyond [`MEMORY_LIMIT`]. A few hundred cases
//! run with the suite; `cargo test --release -- --ignored mutation` runs 10 000.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};

use crate::hostile::{limited_dme, MEMORY_LIMIT};
use crate::util::{fixture, stderr, textured_rgb};

/// One way of damaging a file.
#[derive(Clone, Debug)]
enum Mutation {
    Flip(Vec<(usize, u8)>),
    Cut(usize),
    Overwrite(usize, Vec<u8>),
    Insert(usize, Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let pos = any::<usize>();
    prop_oneof![
        prop::collection::vec((pos, 1u8..=255), 1..8).prop_map(Mutation::Flip),
        pos.prop_map(Mutation::Cut),
        (pos, prop::collection::vec(any::<u8>(), 1..64))
            .prop_map(|(p, b)| Mutation::Overwrite(p, b)),
        (pos, prop::collection::vec(any::<u8>(), 1..64)).prop_map(|(p, b)| Mutation::Insert(p, b)),
    ]
}

fn apply(bytes: &[u8], m: &Mutation) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let n = bytes.len().max(1);
    match m {
        Mutation::Flip(flips) => {
            for &(p, x) in flips {
                out[p % n] ^= x;
            }
        }
        Mutation::Cut(p) => out.truncate(p % n),
        Mutation::Overwrite(p, b) => {
            for (i, &v) in b.iter().enumerate() {
                if let Some(slot) = out.get_mut(p % n + i) {
                    *slot = v;
                }
            }
        }
        Mutation::Insert(p, b) => {
            let at = p % n;
            out.splice(at..at, b.iter().copied());
        }
    }
    out
}

/// The seeds: a file name and the arguments that read it (`{}` stands for it).
fn seeds(dir: &Path) -> Vec<(String, Vec<u8>, Vec<&'static str>)> {
    let img = image::DynamicImage::ImageRgb8(textured_rgb(40, 32));
    let encode = |format| {
        let mut buf = std::io::Cursor::new(Vec::new());
        img.write_to(&mut buf, format).unwrap();
        buf.into_inner()
    };
    img.save(dir.join("photo.png")).unwrap();
    let map = dme::Plane::from_fn(40, 32, |x, _| 0.5 + x as f32 / 16.0);
    dme::internals::imageio::write_map(&dir.join("seed.exr"), &map).unwrap();
    dme::internals::imageio::write_map(&dir.join("seed.npy"), &map).unwrap();
    dme::internals::imageio::write_map(&dir.join("seed16.png"), &map).unwrap();
    let estimate = vec!["estimate", "{}", "-o", "out.exr", "-m", "ml"];
    let with_map = vec!["detect", "photo.png", "--map", "{}", "-o", "mask.png"];
    vec![
        (
            "in.png".into(),
            encode(image::ImageFormat::Png),
            estimate.clone(),
        ),
        (
            "in.jpg".into(),
            encode(image::ImageFormat::Jpeg),
            estimate.clone(),
        ),
        ("in.tif".into(), encode(image::ImageFormat::Tiff), estimate),
        (
            "map.exr".into(),
            std::fs::read(dir.join("seed.exr")).unwrap(),
            with_map.clone(),
        ),
        (
            "map.npy".into(),
            std::fs::read(dir.join("seed.npy")).unwrap(),
            with_map.clone(),
        ),
        (
            "map.png".into(),
            std::fs::read(dir.join("seed16.png")).unwrap(),
            with_map,
        ),
        (
            "model.rtf".into(),
            std::fs::read(fixture("models/rtf.rtf")).unwrap(),
            vec![
                "estimate",
                "photo.png",
                "-o",
                "out.exr",
                "-m",
                "rtf",
                "--model",
                "{}",
            ],
        ),
    ]
}

fn fuzz(cases_per_seed: u32) {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    for (name, bytes, args) in seeds(dir.path()) {
        let mut runner = TestRunner::new(Config {
            cases: cases_per_seed,
            failure_persistence: None,
            ..Config::default()
        });
        let result = runner.run(&mutation(), |m| {
            let mutated = apply(&bytes, &m);
            let path = dir.path().join(&name);
            std::fs::write(&path, &mutated).unwrap();
            let args: Vec<&str> = args
                .iter()
                .map(|a| if *a == "{}" { name.as_str() } else { a })
                .collect();
            let o = limited_dme(&cache)
                .args(&args)
                .current_dir(dir.path())
                .output()
                .unwrap();
            let err = stderr(&o);
            let fine = match o.status.code() {
                Some(0) => true,
                Some(1) => err.lines().any(|l| l.starts_with("error: ")),
                _ => false,
            };
            if !fine || err.contains("panicked") {
                return Err(TestCaseError::fail(format!(
                    "{name} mutated by {m:?}: status {:?} (memory limit {MEMORY_LIMIT}): {err}",
                    o.status
                )));
            }
            Ok(())
        });
        if let Err(e) = result {
            panic!("{e}");
        }
    }
}

#[test]
fn mutated_files_give_a_map_or_an_error() {
    fuzz(40);
}

#[test]
#[ignore = "long: 10 000 mutated files (nightly)"]
fn mutation_nightly() {
    fuzz(1430);
}

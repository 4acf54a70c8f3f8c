//! Many photographs through the binary: folders searched recursively, globs, the relative
//! tree under -o, resuming with --skip-existing, and shards that split a collection across
//! concurrent runs, one of them killed and resumed.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::util::{stderr, textured_rgb};

fn dme() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dme"))
}

/// `n` small photographs under `dir`, spread over subfolders; their relative paths.
fn collection(dir: &Path, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let rel = PathBuf::from(format!("day{}/img{i:03}.png", i % 3));
            let p = dir.join(&rel);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            textured_rgb(24 + (i % 5) as u32, 20).save(&p).unwrap();
            rel
        })
        .collect()
}

fn maps_under(dir: &Path) -> Vec<PathBuf> {
    // Polled while shards write: the listing reads no file, which one may rename meanwhile.
    crate::util::files_under(dir)
}

#[test]
fn a_folder_gives_the_same_tree_of_maps() {
    let t = tempfile::tempdir().unwrap();
    let (photos, maps) = (t.path().join("photos"), t.path().join("maps"));
    let rels = collection(&photos, 7);
    std::fs::write(photos.join("day1/notes.txt"), b"not a photo").unwrap();
    std::fs::create_dir(&maps).unwrap();
    let o = dme()
        .args(["estimate", "-m", "ml", "-o"])
        .arg(&maps)
        .arg(&photos)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let mut want: Vec<PathBuf> = rels.iter().map(|r| r.with_extension("exr")).collect();
    want.sort();
    assert_eq!(maps_under(&maps), want);
    assert!(
        stderr(&o).contains("7 done, 0 skipped, 0 failed, of 7"),
        "{}",
        stderr(&o)
    );
    // A glob narrows the collection.
    let only = t.path().join("only");
    std::fs::create_dir(&only).unwrap();
    let o = dme()
        .args(["estimate", "-m", "ml", "--glob", "day1/*.png", "-o"])
        .arg(&only)
        .arg(&photos)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(maps_under(&only).iter().all(|p| p.starts_with("day1")));
    assert_eq!(maps_under(&only).len(), 2);
}

#[test]
fn shards_killed_and_resumed_write_every_map_once() {
    let t = tempfile::tempdir().unwrap();
    let (photos, maps) = (t.path().join("photos"), t.path().join("maps"));
    let rels = collection(&photos, 40);
    std::fs::create_dir(&maps).unwrap();
    let shard = |i: usize, extra: &[&str]| {
        dme()
            .args(["estimate", "-m", "ml", "--shard", &format!("{i}/4"), "-o"])
            .arg(&maps)
            .arg(&photos)
            .args(extra)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut runs: Vec<_> = (1..=4).map(|i| shard(i, &[])).collect();
    // Kill the second shard once it has written something.
    let started = std::time::Instant::now();
    while maps_under(&maps).len() < 3 {
        assert!(started.elapsed().as_secs() < 120, "nothing written");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    runs[1].kill().unwrap();
    for r in runs {
        let _ = r.wait_with_output().unwrap();
    }
    // Resume it: what it wrote is skipped, what it did not is done.
    let o = shard(2, &["--skip-existing"]).wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("of 10"), "{}", stderr(&o));
    let mut want: Vec<PathBuf> = rels.iter().map(|r| r.with_extension("exr")).collect();
    want.sort();
    let got = maps_under(&maps);
    assert_eq!(got, want, "every map once, no temporary file");
    for rel in &rels {
        let img = image::open(photos.join(rel)).unwrap();
        let check =
            dme::internals::imageio::MapCheck::of_size(img.width() as usize, img.height() as usize);
        dme::internals::imageio::read_map(&maps.join(rel.with_extension("exr")), check).unwrap();
    }
}

#[test]
fn batch_flags_are_refused_for_one_photograph() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("a.png");
    textured_rgb(24, 20).save(&p).unwrap();
    for flag in [
        &["--shard", "1/2"][..],
        &["--skip-existing"],
        &["--glob", "*.png"],
    ] {
        let o = dme()
            .args(["estimate", "-m", "ml", "-o"])
            .arg(t.path().join("m.exr"))
            .arg(&p)
            .args(flag)
            .output()
            .unwrap();
        assert!(!o.status.success());
        assert!(
            stderr(&o).contains("several inputs or a folder"),
            "{}",
            stderr(&o)
        );
    }
}

#[test]
fn info_on_a_file_that_is_not_a_map_says_so() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("model.rtf");
    std::fs::write(&p, b"not a map").unwrap();
    let o = dme().arg("info").arg(&p).output().unwrap();
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("model.rtf") && e.contains("not a map"), "{e}");
    assert!(!e.contains("write"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
}

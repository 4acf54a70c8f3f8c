//! Shared helpers for the integration tests: run the real `dme` binary, make small images.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn dme() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dme"))
}

pub fn run(args: &[&str]) -> Output {
    dme().args(args).output().expect("run dme")
}

/// Run `command` with its standard output read by nobody: the pipe is closed before it writes
/// (`dme … | head`). Checks that it neither panicked nor failed, and returns its output.
pub fn run_with_stdout_closed(command: &mut Command) -> Output {
    use std::process::Stdio;
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.status.success(), "{err}");
    o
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

/// Every file under `dir`, relative paths, sorted. Reads no file, so it may run while a
/// command writes there (a file renamed into place or removed meanwhile is no error).
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// Every file under `dir`, relative path → bytes, sorted.
pub fn tree(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

/// A failed run: non-zero exit and exactly one non-empty stderr line, `error: …`, holding
/// `needle`.
pub fn assert_one_line_error(o: &Output, needle: &str) {
    assert!(
        !o.status.success(),
        "expected failure, stdout: {}",
        stdout(o)
    );
    let e = stderr(o);
    let lines: Vec<&str> = e.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "not one line: {e}");
    assert!(lines[0].starts_with("error: "), "{e}");
    assert!(e.contains(needle), "'{needle}' not in: {e}");
}

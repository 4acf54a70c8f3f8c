//! Many photographs in one run: which files, where each one's map goes, and which share of
//! them this run takes.
//!
//! * Folders are searched recursively for photographs (`--glob` narrows them); the list is
//!   sorted, so every machine sees the same order.
//! * Outputs keep the inputs' paths relative to the folder they were found in (loose files:
//!   their deepest common folder), so two photographs never write the same map: `c.png` and
//!   `dup/c.png` give `OUT/c.exr` and `OUT/dup/c.exr`; `c.png` and `c.jpg`, which would both be
//!   `c.exr`, keep their extension (`c.png.exr`, `c.jpg.exr`). A collision that is left (two
//!   folders holding the same names) is refused.
//! * `--shard I/N` takes every N-th job of the sorted list, starting at the I-th: N machines
//!   with I = 1…N split a collection with no coordination, and together do every job once.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use crate::error::{DmeError, Result};

/// Extensions of the photographs a folder is searched for.
pub const PHOTO_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "tif", "tiff", "exr"];

/// One photograph and the folder its output path is relative to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Input {
    pub file: PathBuf,
    pub root: PathBuf,
}

/// One photograph's job: its map's path.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Job {
    pub input: PathBuf,
    pub output: PathBuf,
}

/// The photographs named by `args` (files, or folders searched recursively), sorted.
/// `glob`, when given, must match a file's path relative to its folder (or a loose file's
/// name) for it to be taken.
pub fn collect_inputs(args: &[PathBuf], glob: Option<&str>) -> Result<Vec<Input>> {
    let matcher = glob
        .map(|g| {
            globset::Glob::new(g)
                .map(|g| g.compile_matcher())
                .map_err(|e| DmeError::Config(format!("--glob {g}: {e}")))
        })
        .transpose()?;
    let is_photo = |p: &Path| {
        crate::imageio::lowercase_extension(p)
            .is_some_and(|e| PHOTO_EXTENSIONS.contains(&e.as_str()))
    };
    let mut loose = Vec::new();
    let mut found = Vec::new();
    for arg in args {
        if arg.is_dir() {
            let root = normalise(&absolute(arg));
            for entry in walkdir::WalkDir::new(arg)
                .follow_links(true)
                .sort_by_file_name()
            {
                let entry = entry.map_err(|e| {
                    DmeError::input(
                        e.path().unwrap_or(arg).to_path_buf(),
                        format!("cannot read folder: {e}"),
                    )
                })?;
                let path = entry.path();
                if !entry.file_type().is_file() || !is_photo(path) {
                    continue;
                }
                let rel = path.strip_prefix(arg).unwrap_or(path);
                if matcher.as_ref().is_some_and(|m| !m.is_match(rel)) {
                    continue;
                }
                found.push(Input {
                    file: path.to_path_buf(),
                    root: root.clone(),
                });
            }
        } else {
            let name = arg.file_name().map(Path::new).unwrap_or(arg);
            if matcher.as_ref().is_some_and(|m| !m.is_match(name)) {
                continue;
            }
            loose.push(arg.clone());
        }
    }
    let loose_root = common_folder(
        &loose
            .iter()
            .map(|p| normalise(&absolute(p)))
            .collect::<Vec<_>>(),
    );
    found.extend(loose.into_iter().map(|file| Input {
        file,
        root: loose_root.clone(),
    }));
    found.sort_by(|a, b| a.file.cmp(&b.file));
    found.dedup_by(|a, b| a.file == b.file);
    Ok(found)
}

/// The map file of every input, in input order: under `out_dir`, with extension `ext`.
pub fn plan(inputs: &[Input], out_dir: &Path, ext: &str) -> Result<Vec<Job>> {
    let relative: Vec<PathBuf> = inputs
        .iter()
        .map(|i| {
            let abs = normalise(&absolute(&i.file));
            abs.strip_prefix(&i.root)
                .map(Path::to_path_buf)
                .unwrap_or_else(|_| abs.file_name().map(PathBuf::from).unwrap_or(abs.clone()))
        })
        .collect();
    let stem_path = |rel: &Path| rel.with_extension(ext);
    let mut uses: HashMap<PathBuf, usize> = HashMap::new();
    for rel in &relative {
        *uses.entry(stem_path(rel)).or_default() += 1;
    }
    let names: Vec<PathBuf> = relative
        .iter()
        .map(|rel| {
            let plain = stem_path(rel);
            if uses[&plain] > 1 {
                let mut keep = rel.as_os_str().to_os_string();
                keep.push(".");
                keep.push(ext);
                PathBuf::from(keep)
            } else {
                plain
            }
        })
        .collect();
    let mut seen: HashMap<&PathBuf, usize> = HashMap::new();
    for (k, name) in names.iter().enumerate() {
        if let Some(&j) = seen.get(name) {
            return Err(DmeError::output(
                out_dir.join(name),
                format!(
                    "both {} and {} would write it: run them separately, or give their \
                     common folder instead",
                    inputs[j].file.display(),
                    inputs[k].file.display()
                ),
            ));
        }
        seen.insert(name, k);
    }
    Ok(inputs
        .iter()
        .zip(names)
        .map(|(i, name)| Job {
            input: i.file.clone(),
            output: out_dir.join(name),
        })
        .collect())
}

/// The `index`-th of `count` shares of a job list (1-based, as "shard 2 of 4").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("'{s}': write I/N, e.g. 2/4"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("'{s}': {v} is not a whole number"))
        };
        let (index, count) = (parse(i)?, parse(n)?);
        if count == 0 || index == 0 || index > count || count > 1_000_000 {
            return Err(format!("'{s}': I must be 1 to N, N at most 1000000"));
        }
        Ok(Shard { index, count })
    }
}

impl Shard {
    /// This shard's jobs: every `count`-th, from the `index`-th.
    pub fn take<T>(&self, jobs: Vec<T>) -> Vec<T> {
        jobs.into_iter()
            .enumerate()
            .filter(|(k, _)| k % self.count == self.index - 1)
            .map(|(_, j)| j)
            .collect()
    }
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// `path` without `.` and with `..` resolved lexically.
fn normalise(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// The deepest folder that holds every path.
fn common_folder(paths: &[PathBuf]) -> PathBuf {
    let mut iter = paths.iter();
    let Some(first) = iter.next() else {
        return PathBuf::new();
    };
    let mut common: Vec<Component> = first.parent().unwrap_or(first).components().collect();
    for p in iter {
        let parts: Vec<Component> = p.parent().unwrap_or(p).components().collect();
        let same = common
            .iter()
            .zip(&parts)
            .take_while(|(a, b)| a == b)
            .count();
        common.truncate(same);
    }
    common.iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outs(files: &[&str]) -> Vec<String> {
        let files: Vec<PathBuf> = files.iter().map(PathBuf::from).collect();
        let root = common_folder(&files);
        let inputs: Vec<Input> = files
            .into_iter()
            .map(|file| Input {
                file,
                root: root.clone(),
            })
            .collect();
        plan(&inputs, Path::new("/out"), "exr")
            .unwrap()
            .iter()
            .map(|j| j.output.display().to_string())
            .collect()
    }

    #[test]
    fn names_never_collide() {
        assert_eq!(
            outs(&["/p/a.png", "/p/b.jpg"]),
            ["/out/a.exr", "/out/b.exr"]
        );
        assert_eq!(
            outs(&["/p/c.png", "/p/dup/c.png"]),
            ["/out/c.exr", "/out/dup/c.exr"]
        );
        assert_eq!(
            outs(&["/p/c.png", "/p/c.jpg", "/p/d.png"]),
            ["/out/c.png.exr", "/out/c.jpg.exr", "/out/d.exr"]
        );
        assert_eq!(
            outs(&["/p/x/a.png", "/p/y/./a.png"]),
            ["/out/x/a.exr", "/out/y/a.exr"]
        );
        assert_eq!(outs(&["/p/a.png"]), ["/out/a.exr"]);
    }

    #[test]
    fn two_folders_with_the_same_names_are_refused() {
        let inputs = [("/a/x.png", "/a"), ("/b/x.png", "/b")].map(|(f, r)| Input {
            file: f.into(),
            root: r.into(),
        });
        let err = plan(&inputs, Path::new("/out"), "exr").unwrap_err();
        assert!(err.to_string().contains("/a/x.png"), "{err}");
    }

    #[test]
    fn shards_split_the_list_exactly() {
        let jobs: Vec<usize> = (0..10).collect();
        let mut all: Vec<usize> = (1..=3)
            .flat_map(|i| Shard { index: i, count: 3 }.take(jobs.clone()))
            .collect();
        all.sort();
        assert_eq!(all, jobs);
        assert_eq!(Shard { index: 2, count: 3 }.take(jobs), vec![1, 4, 7]);
        assert_eq!("2/4".parse(), Ok(Shard { index: 2, count: 4 }));
        for bad in ["0/4", "5/4", "1/0", "x/2", "3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn folders_are_searched_recursively_and_sorted() {
        let dir = tempfile::tempdir().unwrap();
        for f in [
            "b.png",
            "a.jpg",
            "sub/c.tif",
            "sub/notes.txt",
            "sub/deep/d.PNG",
        ] {
            let p = dir.path().join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, b"x").unwrap();
        }
        let got = collect_inputs(&[dir.path().to_path_buf()], None).unwrap();
        let names: Vec<String> = got
            .iter()
            .map(|i| {
                i.file
                    .strip_prefix(dir.path())
                    .unwrap()
                    .display()
                    .to_string()
            })
            .collect();
        assert_eq!(names, ["a.jpg", "b.png", "sub/c.tif", "sub/deep/d.PNG"]);
        let only = collect_inputs(&[dir.path().to_path_buf()], Some("sub/**")).unwrap();
        assert_eq!(only.len(), 2);
        let jobs = plan(&got, Path::new("/out"), "exr").unwrap();
        assert_eq!(jobs[3].output, Path::new("/out/sub/deep/d.exr"));
    }
}

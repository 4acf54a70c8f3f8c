//! Many photographs in one run: where each one's map goes. Outputs keep the inputs' relative
//! paths under the output folder, so two photographs never write the same map: `c.png` and
//! `dup/c.png` give `OUT/c.exr` and `OUT/dup/c.exr`; `c.png` and `c.jpg`, which would both be
//! `c.exr`, keep their extension (`c.png.exr`, `c.jpg.exr`).

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

/// The map file of every input, in input order: under `out_dir`, with extension `ext`.
/// `inputs` are files; their paths relative to their deepest common folder are kept.
pub fn output_paths(inputs: &[PathBuf], out_dir: &Path, ext: &str) -> Vec<PathBuf> {
    let absolute: Vec<PathBuf> = inputs
        .iter()
        .map(|p| std::path::absolute(p).unwrap_or_else(|_| p.clone()))
        .map(|p| normalise(&p))
        .collect();
    let root = common_folder(&absolute);
    let relative: Vec<PathBuf> = absolute
        .iter()
        .map(|p| p.strip_prefix(&root).unwrap_or(p).to_path_buf())
        .collect();
    let stem_path = |rel: &Path| rel.with_extension(ext);
    let mut uses: HashMap<PathBuf, usize> = HashMap::new();
    for rel in &relative {
        *uses.entry(stem_path(rel)).or_default() += 1;
    }
    relative
        .iter()
        .map(|rel| {
            let plain = stem_path(rel);
            let name = if uses[&plain] > 1 {
                let mut keep = rel.as_os_str().to_os_string();
                keep.push(".");
                keep.push(ext);
                PathBuf::from(keep)
            } else {
                plain
            };
            out_dir.join(name)
        })
        .collect()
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

    fn outs(inputs: &[&str]) -> Vec<String> {
        let inputs: Vec<PathBuf> = inputs.iter().map(PathBuf::from).collect();
        output_paths(&inputs, Path::new("/out"), "exr")
            .iter()
            .map(|p| p.display().to_string())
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
}

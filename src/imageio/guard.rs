//! Nothing a command reads is ever written over: every command lists what it reads
//! (photographs, maps, models, dataset files and folders) and what it will write, and
//! [`Protected::check_output`] refuses, before any work, an output that is one of its inputs
//! (same file by device and inode, or by canonical path), lies inside a dataset it reads, or
//! is another output of the same run.

use std::path::{Path, PathBuf};

use crate::error::{DmeError, Result};

/// Where a path really leads: its canonical form (the folder canonicalised when the file does
/// not exist yet) and, for an existing file, its device and inode (which also catches hard
/// links).
#[derive(Clone, Debug, PartialEq, Eq)]
struct Identity {
    canonical: PathBuf,
    inode: Option<(u64, u64)>,
}

fn identity(path: &Path) -> Identity {
    let canonical = std::fs::canonicalize(path).unwrap_or_else(|_| {
        let dir = super::atomic::parent_dir(path);
        let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
        match path.file_name() {
            Some(name) => dir.join(name),
            None => dir,
        }
    });
    Identity {
        canonical,
        inode: inode(path),
    }
}

#[cfg(unix)]
fn inode(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn inode(_path: &Path) -> Option<(u64, u64)> {
    None
}

impl Identity {
    fn same_file(&self, other: &Identity) -> bool {
        match (self.inode, other.inode) {
            (Some(a), Some(b)) => a == b,
            _ => self.canonical == other.canonical,
        }
    }
}

struct Item {
    path: PathBuf,
    role: String,
    id: Identity,
}

/// The inputs and outputs of one command run.
#[derive(Default)]
pub struct Protected {
    files: Vec<Item>,
    folders: Vec<Item>,
    outputs: Vec<Item>,
}

impl Protected {
    pub fn new() -> Protected {
        Protected::default()
    }

    /// A file the command reads (`role` names it in messages: "input", "map", "model"…).
    pub fn input(&mut self, path: &Path, role: &str) -> &mut Self {
        self.files.push(Item {
            path: path.to_path_buf(),
            role: role.to_string(),
            id: identity(path),
        });
        self
    }

    /// A folder the command reads as a whole (a dataset): nothing may be written inside it.
    pub fn folder(&mut self, path: &Path, role: &str) -> &mut Self {
        self.folders.push(Item {
            path: path.to_path_buf(),
            role: role.to_string(),
            id: identity(path),
        });
        self
    }

    /// Refuse `path` as an output (named `role`) if it is an input, lies inside a protected
    /// folder, or is an output already checked; otherwise remember it as an output.
    pub fn check_output(&mut self, path: &Path, role: &str) -> Result<()> {
        let id = identity(path);
        for f in &self.files {
            if id.same_file(&f.id) {
                return Err(DmeError::output(
                    path,
                    format!(
                        "the {role} would overwrite the {} {}: choose another name",
                        f.role,
                        f.path.display()
                    ),
                ));
            }
        }
        for d in &self.folders {
            if id.canonical.starts_with(&d.id.canonical) {
                return Err(DmeError::output(
                    path,
                    format!(
                        "the {role} is inside the {} {}, which this command only reads: \
                         write it elsewhere",
                        d.role,
                        d.path.display()
                    ),
                ));
            }
        }
        for o in &self.outputs {
            if id.same_file(&o.id) || id.canonical == o.id.canonical {
                return Err(DmeError::output(
                    path,
                    format!(
                        "the {role} and the {} {} are the same file: give them different names",
                        o.role,
                        o.path.display()
                    ),
                ));
            }
        }
        self.outputs.push(Item {
            path: path.to_path_buf(),
            role: role.to_string(),
            id,
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_is_never_an_output() {
        let dir = tempfile::tempdir().unwrap();
        let photo = dir.path().join("photo.png");
        std::fs::write(&photo, b"x").unwrap();
        let link = dir.path().join("link.png");
        std::fs::hard_link(&photo, &link).unwrap();
        let mut p = Protected::new();
        p.input(&photo, "input");
        assert!(p.check_output(&photo, "map").is_err());
        assert!(
            p.check_output(&link, "map").is_err(),
            "a hard link is the same file"
        );
        let dotted = dir.path().join(".").join("photo.png");
        assert!(p.check_output(&dotted, "map").is_err());
        p.check_output(&dir.path().join("map.exr"), "map").unwrap();
        let err = p
            .check_output(&dir.path().join("map.exr"), "preview")
            .unwrap_err();
        assert!(err.to_string().contains("same file"), "{err}");
    }

    #[test]
    fn nothing_is_written_inside_a_dataset() {
        let dir = tempfile::tempdir().unwrap();
        let set = dir.path().join("set");
        std::fs::create_dir(&set).unwrap();
        let mut p = Protected::new();
        p.folder(&set, "dataset");
        assert!(p
            .check_output(&set.join("manifest.json"), "report")
            .is_err());
        assert!(p.check_output(&set.join("new.json"), "report").is_err());
        p.check_output(&dir.path().join("report.json"), "report")
            .unwrap();
    }
}

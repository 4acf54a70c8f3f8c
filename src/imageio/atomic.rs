//! Atomic writes: every file (and every dataset folder) is written under a temporary name
//! beside its target and renamed into place only once complete, so a failure, a full disk or
//! an interrupt never leaves a partial result under the target's name. Temporary names are
//! registered while they exist, so an interrupt (SIGINT, SIGTERM) can remove them too.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::error::{DmeError, Result};

/// Temporary files and folders that exist right now, for the interrupt handler.
static IN_PROGRESS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn register(path: &Path) {
    if let Ok(mut list) = IN_PROGRESS.lock() {
        list.push(path.to_path_buf());
    }
}

fn unregister(path: &Path) {
    if let Ok(mut list) = IN_PROGRESS.lock() {
        list.retain(|p| p != path);
    }
}

/// Remove every temporary file and folder still in progress (the interrupt handler's job;
/// safe to call at any time, it only touches dme's own temporary names).
pub fn remove_in_progress() {
    let list = match IN_PROGRESS.lock() {
        Ok(mut list) => std::mem::take(&mut *list),
        Err(_) => return,
    };
    for p in list {
        if p.is_dir() {
            // Other threads may still be writing into it: try again until it is gone.
            for _ in 0..20 {
                if std::fs::remove_dir_all(&p).is_ok() || !p.exists() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        } else {
            let _ = std::fs::remove_file(&p);
        }
    }
}

static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether an interrupt is being handled: work failing meanwhile (its files removed under
/// it) is the interrupt's doing, and the command ends as interrupted, not as failed.
pub fn interrupted() -> bool {
    INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst)
}

/// On SIGINT or SIGTERM, remove what is in progress and exit with status 130, so an
/// interrupted command leaves neither a partial output nor a hidden temporary file.
pub fn remove_in_progress_on_interrupt() {
    // A second installation (tests call this more than once) is refused by ctrlc; harmless.
    let _ = ctrlc::set_handler(|| {
        INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst);
        remove_in_progress();
        eprintln!("interrupted: partial outputs removed");
        std::process::exit(130);
    });
}

/// The folder a file `path` goes into ("." for a bare name).
pub fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Check, before any work, that `path` can be written: its folder exists and is a folder,
/// and `path` itself is not a folder.
pub fn check_output_path(path: &Path) -> Result<()> {
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(DmeError::output(
            path,
            format!("folder {} does not exist", dir.display()),
        ));
    }
    if path.is_dir() {
        return Err(DmeError::output(path, "is a folder, not a file name"));
    }
    let meta = std::fs::metadata(&dir)
        .map_err(|e| DmeError::output(path, e.to_string()).with_source(e))?;
    if meta.permissions().readonly() {
        return Err(DmeError::output(
            path,
            format!("folder {} is read-only", dir.display()),
        ));
    }
    Ok(())
}

/// Write `bytes` to `path` atomically ([`write_atomic`]).
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| {
        use std::io::Write;
        w.write_all(bytes)
            .map_err(|e| crate::error::DmeError::output(path, e.to_string()).with_source(e))
    })
}

/// Write `path` atomically: `fill` writes into a temporary file in the same folder, which is
/// renamed over `path` only when `fill` succeeded.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<&mut std::fs::File>) -> Result<()>,
) -> Result<()> {
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(DmeError::output(
            path,
            format!("folder {} does not exist", dir.display()),
        ));
    }
    let mut builder = tempfile::Builder::new();
    builder.prefix(".dme-").suffix(".part");
    // Temporary files are private (0600); the result should be readable like any output.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    let mut tmp = builder
        .tempfile_in(&dir)
        .map_err(|e| DmeError::output(path, super::io_reason(&e)).with_source(e))?;
    let tmp_path = tmp.path().to_path_buf();
    register(&tmp_path);
    let result = (|| {
        {
            let mut w = BufWriter::new(tmp.as_file_mut());
            fill(&mut w)?;
            w.flush()
                .map_err(|e| DmeError::output(path, super::io_reason(&e)).with_source(e))?;
        }
        tmp.persist(path)
            .map_err(|e| DmeError::output(path, super::io_reason(&e.error)).with_source(e.error))?;
        Ok(())
    })();
    unregister(&tmp_path);
    result
}

/// A folder written under a temporary name beside its target and renamed into place by
/// [`AtomicDir::commit`]; dropped uncommitted, it is removed with everything in it.
pub struct AtomicDir {
    target: PathBuf,
    tmp: Option<tempfile::TempDir>,
}

impl AtomicDir {
    /// Start writing the folder `target`, which must not exist yet, or be an empty folder:
    /// nothing already there is ever replaced.
    pub fn create(target: &Path) -> Result<AtomicDir> {
        if target.exists() {
            if !target.is_dir() {
                return Err(DmeError::output(target, "exists and is not a folder"));
            }
            let mut entries = std::fs::read_dir(target)
                .map_err(|e| DmeError::output(target, e.to_string()).with_source(e))?;
            if entries.next().is_some() {
                return Err(DmeError::output(
                    target,
                    "folder is not empty: a dataset is written into a new or empty folder, \
                     never over existing files",
                ));
            }
        }
        let parent = parent_dir(target);
        if !parent.is_dir() {
            return Err(DmeError::output(
                target,
                format!("folder {} does not exist", parent.display()),
            ));
        }
        let tmp = tempfile::Builder::new()
            .prefix(".dme-")
            .suffix(".part")
            .tempdir_in(&parent)
            .map_err(|e| DmeError::output(target, super::io_reason(&e)).with_source(e))?;
        register(tmp.path());
        Ok(AtomicDir {
            target: target.to_path_buf(),
            tmp: Some(tmp),
        })
    }

    /// Where the folder's contents are written until [`AtomicDir::commit`].
    pub fn path(&self) -> &Path {
        self.tmp.as_ref().expect("not yet committed").path()
    }

    /// The folder's final name.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Rename the finished folder to its target.
    pub fn commit(mut self) -> Result<()> {
        let tmp = self.tmp.take().expect("committed once");
        let tmp_path = tmp.keep();
        unregister(&tmp_path);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&tmp_path, std::fs::Permissions::from_mode(0o755));
        }
        // An empty target folder may exist (checked at creation); rename replaces an empty
        // folder on Unix, and a non-empty one that appeared meanwhile makes it fail.
        std::fs::rename(&tmp_path, &self.target).map_err(|e| {
            let _ = std::fs::remove_dir_all(&tmp_path);
            DmeError::output(&self.target, super::io_reason(&e)).with_source(e)
        })
    }
}

impl Drop for AtomicDir {
    fn drop(&mut self) {
        if let Some(tmp) = &self.tmp {
            unregister(tmp.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        std::fs::write(&target, b"old").unwrap();
        let err = write_atomic(&target, |_| Err(DmeError::Other("no".into()))).unwrap_err();
        assert!(err.to_string().contains("no"));
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(IN_PROGRESS.lock().unwrap().is_empty());
    }

    #[test]
    fn a_folder_appears_only_when_committed() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("set");
        let d = AtomicDir::create(&target).unwrap();
        std::fs::write(d.path().join("a"), b"x").unwrap();
        assert!(!target.exists());
        d.commit().unwrap();
        assert_eq!(std::fs::read(target.join("a")).unwrap(), b"x");
        // Uncommitted: nothing is left, and a non-empty target is refused.
        let other = dir.path().join("other");
        drop(AtomicDir::create(&other).unwrap());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(AtomicDir::create(&target).is_err());
    }
}

//! Bounded reads: a file's size and an image's pixel count are checked against limits before
//! anything of their size is allocated, and a stream (a pipe, `/dev/zero`) is refused by its
//! first bytes or after a bounded read, never read to its end.

use std::io::Read;
use std::path::Path;

use crate::error::{DmeError, Result};

/// Default largest photograph, in pixels (200 MP: every current camera fits).
pub const DEFAULT_MAX_PIXELS: u64 = 200_000_000;

/// Limits of what a read may cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReadOptions {
    /// Largest image accepted, in pixels, checked from the file's header.
    pub max_pixels: u64,
    /// Decode a JPEG whose data ends early (the missing part is grey) instead of refusing it.
    pub allow_truncated: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            max_pixels: DEFAULT_MAX_PIXELS,
            allow_truncated: false,
        }
    }
}

impl ReadOptions {
    /// The most bytes an image file within the pixel limit can need: 8 bytes per pixel
    /// (16-bit RGBA, uncompressed) plus room for metadata.
    pub fn max_image_bytes(&self) -> u64 {
        self.max_pixels.saturating_mul(8).saturating_add(64 << 20)
    }

    /// Refuse a `width × height` image above the pixel limit.
    pub fn check_pixels(&self, path: &Path, width: u64, height: u64) -> Result<()> {
        let pixels = width.saturating_mul(height);
        if pixels > self.max_pixels {
            return Err(DmeError::input(
                path,
                format!(
                    "image is {width}×{height} ({:.0} MP), above the limit of {:.0} MP \
                     (--max-pixels raises it)",
                    pixels as f64 / 1e6,
                    self.max_pixels as f64 / 1e6
                ),
            ));
        }
        Ok(())
    }
}

/// Bytes read to recognise a format.
pub const SNIFF_BYTES: usize = 64;

/// Read `path` whole, but at most `max_bytes`: `sniff` looks at the first bytes and refuses
/// an unknown format before the rest is read (so a stream of zeros stops at once).
pub fn read_bounded(
    path: &Path,
    max_bytes: u64,
    what: &str,
    sniff: impl FnOnce(&[u8]) -> std::result::Result<(), String>,
) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path)
        .map_err(|e| DmeError::input(path, super::io_reason(&e)).with_source(e))?;
    if meta.is_dir() {
        return Err(DmeError::input(path, "is a folder, not a file"));
    }
    let file = std::fs::File::open(path)
        .map_err(|e| DmeError::input(path, super::io_reason(&e)).with_source(e))?;
    let mut reader = file.take(max_bytes.saturating_add(1));
    let mut bytes = Vec::with_capacity(if meta.is_file() {
        meta.len().min(max_bytes) as usize
    } else {
        SNIFF_BYTES
    });
    // The head first, so that a stream's format is judged before more of it is read.
    let mut head = [0u8; SNIFF_BYTES];
    let mut n = 0;
    while n < SNIFF_BYTES {
        match reader.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(DmeError::input(path, super::io_reason(&e)).with_source(e)),
        }
    }
    if n == 0 {
        return Err(DmeError::input(path, "file is empty"));
    }
    sniff(&head[..n]).map_err(|m| DmeError::input(path, m))?;
    bytes.extend_from_slice(&head[..n]);
    reader
        .read_to_end(&mut bytes)
        .map_err(|e| DmeError::input(path, super::io_reason(&e)).with_source(e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(DmeError::input(
            path,
            format!(
                "{what} is larger than the limit of {} MB",
                max_bytes / 1_000_000
            ),
        ));
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stream_is_refused_by_its_head() {
        if !Path::new("/dev/zero").exists() {
            return;
        }
        let err = read_bounded(Path::new("/dev/zero"), u64::MAX, "image", |h| {
            if h.iter().all(|&b| b == 0) {
                Err("not an image".into())
            } else {
                Ok(())
            }
        })
        .unwrap_err();
        assert!(err.to_string().contains("not an image"), "{err}");
        // Accepted heads still stop at the byte limit.
        let err = read_bounded(Path::new("/dev/zero"), 1 << 20, "model", |_| Ok(())).unwrap_err();
        assert!(err.to_string().contains("larger than"), "{err}");
    }

    #[test]
    fn pixel_limit() {
        let o = ReadOptions::default();
        o.check_pixels(Path::new("a"), 20_000, 10_000).unwrap();
        let err = o.check_pixels(Path::new("a"), 30_000, 30_000).unwrap_err();
        assert!(err.to_string().contains("900 MP"), "{err}");
    }
}

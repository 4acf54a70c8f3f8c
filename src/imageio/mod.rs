//! Files in and out. Photographs ([`photo`]: PNG, JPEG, TIFF, EXR → planes, with the tone
//! curve that takes them to linear light, [`transfer`]), defocus
//! maps ([`map`]: `.exr`, 16-bit `.png`, `.npy`, checked as maps when read back), atomic writes
//! ([`atomic`]), bounded reads ([`limits`]) and the rule that no command writes over what it
//! reads ([`guard`]).

#[allow(missing_docs)]
pub mod atomic;
#[allow(missing_docs)]
pub mod guard;
mod jpeg;
pub mod limits;
pub mod map;
pub mod photo;
pub mod transfer;

use std::path::Path;

pub use atomic::{
    check_output_path, remove_in_progress_on_interrupt, write_atomic, write_bytes_atomic, AtomicDir,
};
pub use guard::Protected;
pub use limits::{ReadOptions, DEFAULT_MAX_PIXELS};
pub use map::{
    check_radii, npy_sidecar, read_confidence, read_exr, read_map, read_map_metadata, write_exr,
    write_map, write_map_with, write_npy, MapCheck, MapFormat, MapMetadata, Units, MAX_MAP_RADIUS,
    MIN_MAP_RADIUS, PNG_MAP_SCALE,
};
pub use photo::{
    check_writable, load_for_estimate, load_image, load_image_with, load_luminance,
    load_luminance_as, write_color_png, write_grey_png, write_image, ColorImage, PhotoFormat,
    JPEG_QUALITY, REC709_WEIGHTS,
};
pub use transfer::{InputTransfer, Quantisation, Transfer};

/// An I/O error in a few words.
pub(crate) fn io_reason(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "no such file".into(),
        std::io::ErrorKind::PermissionDenied => "permission denied".into(),
        std::io::ErrorKind::StorageFull => "no space left on the device".into(),
        _ => e.to_string(),
    }
}

/// `path`'s extension in lower case, if it has one.
pub fn lowercase_extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

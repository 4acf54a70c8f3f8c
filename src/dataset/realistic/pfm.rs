//! Portable Float Map reader (the HCI light-field benchmark stores its disparity as PFM).
//!
//! Format: a header `Pf` (grey) or `PF` (RGB), then `width height`, then a scale whose sign gives
//! the byte order (negative = little-endian), each on its own line, then raw f32 samples with
//! the rows stored bottom-to-top.

use std::path::Path;

use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// Read a PFM file into a plane (top row first). A colour PFM yields its first channel.
pub fn read_pfm(path: &Path) -> Result<Plane> {
    let bytes =
        std::fs::read(path).map_err(|e| DmeError::input(path, e.to_string()).with_source(e))?;
    decode_pfm(&bytes).map_err(|message| DmeError::input(path, message))
}

/// Decode PFM bytes; the error is a message without the file name.
pub fn decode_pfm(bytes: &[u8]) -> std::result::Result<Plane, String> {
    let mut pos = 0;
    let mut next_token = || -> std::result::Result<String, String> {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err("truncated PFM header".into());
        }
        let token = String::from_utf8_lossy(&bytes[start..pos]).into_owned();
        Ok(token)
    };
    let magic = next_token()?;
    let channels = match magic.as_str() {
        "Pf" => 1,
        "PF" => 3,
        _ => {
            return Err(format!(
                "not a PFM file (header '{magic}', expected Pf or PF)"
            ))
        }
    };
    let width: usize = next_token()?
        .parse()
        .map_err(|_| "PFM width is not a number".to_string())?;
    let height: usize = next_token()?
        .parse()
        .map_err(|_| "PFM height is not a number".to_string())?;
    let scale: f32 = next_token()?
        .parse()
        .map_err(|_| "PFM scale is not a number".to_string())?;
    if width == 0 || height == 0 || width > 1 << 16 || height > 1 << 16 {
        return Err(format!("PFM size {width}×{height} is out of range"));
    }
    // Exactly one whitespace byte separates the scale from the samples.
    let data_start = pos + 1;
    let count = width * height * channels;
    let need = data_start + 4 * count;
    if bytes.len() < need {
        return Err(format!(
            "PFM is truncated: {} bytes of samples, {width}×{height}×{channels} need {}",
            bytes.len().saturating_sub(data_start),
            4 * count
        ));
    }
    let little_endian = scale < 0.0;
    let mut data = vec![0f32; width * height];
    for stored_row in 0..height {
        // Rows are stored bottom-to-top.
        let y = height - 1 - stored_row;
        for x in 0..width {
            let at = data_start + 4 * ((stored_row * width + x) * channels);
            let raw: [u8; 4] = bytes[at..at + 4].try_into().expect("4 bytes");
            data[y * width + x] = if little_endian {
                f32::from_le_bytes(raw)
            } else {
                f32::from_be_bytes(raw)
            };
        }
    }
    Ok(Plane::from_vec(width, height, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(width: usize, height: usize, rows_top_first: &[f32], little: bool) -> Vec<u8> {
        let scale = if little { "-1.0" } else { "1.0" };
        let mut out = format!("Pf\n{width} {height}\n{scale}\n").into_bytes();
        for y in (0..height).rev() {
            for x in 0..width {
                let v = rows_top_first[y * width + x];
                out.extend_from_slice(&if little {
                    v.to_le_bytes()
                } else {
                    v.to_be_bytes()
                });
            }
        }
        out
    }

    #[test]
    fn both_byte_orders_and_bottom_up_rows() {
        let values: Vec<f32> = (0..6).map(|i| i as f32 * 0.5 - 1.0).collect();
        for little in [true, false] {
            let p = decode_pfm(&encode(3, 2, &values, little)).unwrap();
            assert_eq!((p.width, p.height), (3, 2));
            assert_eq!(p.data, values, "little-endian: {little}");
        }
    }

    #[test]
    fn truncated_and_foreign_files_are_refused() {
        let mut bytes = encode(3, 2, &[0.0; 6], true);
        bytes.truncate(bytes.len() - 1);
        assert!(decode_pfm(&bytes).unwrap_err().contains("truncated"));
        assert!(decode_pfm(b"P6\n1 1\n255\n\0\0\0")
            .unwrap_err()
            .contains("not a PFM"));
    }
}

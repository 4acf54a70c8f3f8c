//! Whether a JPEG file is whole. JPEG decoders fill a file that ends early with grey and
//! report success; a map of that photograph would be silently wrong where the data is
//! missing. A whole file's marker segments lead, scan after scan, to its end-of-image marker.

/// True when the marker structure from SOI reaches EOI within `bytes`.
pub fn is_complete(bytes: &[u8]) -> bool {
    if bytes.len() < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8 {
        return false;
    }
    let mut i = 2;
    loop {
        // Find the next marker (fill bytes 0xFF may precede it).
        while i < bytes.len() && bytes[i] != 0xFF {
            i += 1;
        }
        while i < bytes.len() && bytes[i] == 0xFF {
            i += 1;
        }
        let Some(&marker) = bytes.get(i) else {
            return false;
        };
        i += 1;
        match marker {
            0xD9 => return true,
            0xD0..=0xD7 | 0x01 => continue,
            _ => {}
        }
        let (Some(&hi), Some(&lo)) = (bytes.get(i), bytes.get(i + 1)) else {
            return false;
        };
        let len = usize::from(hi) << 8 | usize::from(lo);
        if len < 2 || i + len > bytes.len() {
            return false;
        }
        i += len;
        if marker == 0xDA {
            // Entropy-coded data: runs to the next marker that is not a stuffed 0xFF00 or a
            // restart marker.
            loop {
                while i < bytes.len() && bytes[i] != 0xFF {
                    i += 1;
                }
                if i + 1 >= bytes.len() {
                    return false;
                }
                match bytes[i + 1] {
                    0x00 | 0xD0..=0xD7 => i += 2,
                    0xFF => i += 1,
                    _ => break,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::ImageEncoder;

    fn jpeg(progressive_like_restarts: bool) -> Vec<u8> {
        let (w, h) = (64u32, 48u32);
        let pixels: Vec<u8> = (0..w * h * 3).map(|i| (i * 37 % 251) as u8).collect();
        let mut bytes = Vec::new();
        let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 90);
        if progressive_like_restarts {
            enc.set_exif_metadata(vec![0xFF, 0xD9, 0xFF, 0xD8]).unwrap();
        }
        enc.write_image(&pixels, w, h, image::ExtendedColorType::Rgb8)
            .unwrap();
        bytes
    }

    #[test]
    fn whole_files_pass_and_cut_ones_fail() {
        for exif in [false, true] {
            let bytes = jpeg(exif);
            assert!(is_complete(&bytes));
            for cut in [0.1, 0.5, 0.99] {
                let n = (bytes.len() as f64 * cut) as usize;
                assert!(!is_complete(&bytes[..n]), "cut at {cut}");
            }
            // Trailing bytes after the end marker (some cameras append data) are fine.
            let mut padded = bytes.clone();
            padded.extend([0u8; 100]);
            assert!(is_complete(&padded));
        }
        assert!(!is_complete(b"\xFF\xD8"));
        assert!(!is_complete(b"not a jpeg"));
    }
}

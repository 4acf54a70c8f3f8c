//! Image input (PNG, JPEG, TIFF; 8/16 bit; grey, RGB, RGBA) → planes in [0, 1], and the map
//! writers (`.exr` float channel `Y`, `.png` 16-bit radius × 1000, `.npy` float32). Every file is
//! written to a temporary file beside its target and renamed, so a failure leaves nothing behind.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// Scale of the 16-bit PNG map encoding: a stored value v means radius v / 1000 pixels.
pub const PNG_MAP_SCALE: f32 = 1000.0;

/// Largest image side accepted; beyond it we refuse rather than exhaust memory.
pub const MAX_SIDE: u32 = 30_000;

/// A decoded photograph: one plane (grey) or three (R, G, B), values in [0, 1].
#[derive(Clone, Debug)]
pub struct ColorImage {
    pub channels: Vec<Plane>,
    /// Bits per sample of the stored file (8 or 16), so outputs can match the input.
    pub bit_depth: u8,
    /// The file's alpha channel, if it has one: not part of the scene (the map and the
    /// deblurring ignore it), kept so that a written result does not lose it.
    pub alpha: Option<Plane>,
    /// The file's embedded ICC colour profile, when it describes the planes as decoded (an RGB
    /// profile for colour, a grey one for grey; a CMYK file's profile does not), so that a
    /// written result shows the same colours.
    pub icc_profile: Option<Vec<u8>>,
}

impl ColorImage {
    pub fn width(&self) -> usize {
        self.channels[0].width
    }
    pub fn height(&self) -> usize {
        self.channels[0].height
    }
    pub fn is_grey(&self) -> bool {
        self.channels.len() == 1
    }

    /// Rec.601 luminance of the stored (sRGB-encoded) values, no linearisation (SPEC "Units").
    pub fn luminance(&self) -> Plane {
        if self.channels.len() == 1 {
            return self.channels[0].clone();
        }
        let (r, g, b) = (&self.channels[0], &self.channels[1], &self.channels[2]);
        let data = r
            .data
            .iter()
            .zip(&g.data)
            .zip(&b.data)
            // 0.299 r + 0.587 g + 0.114 b, written around g so that a grey pixel (r = g = b)
            // gives exactly g: a grey photograph saved as RGB then gives the same map, even
            // through the edge detector's thresholds.
            .map(|((&r, &g), &b)| g + 0.299 * (r - g) + 0.114 * (b - g))
            .collect();
        Plane::from_vec(r.width, r.height, data)
    }
}

/// Decode an image file. Alpha is kept aside in [`ColorImage::alpha`] (the map describes the
/// photographed scene).
pub fn load_image(path: &Path) -> Result<ColorImage> {
    let bytes = std::fs::read(path).map_err(|e| DmeError::input(path, io_reason(&e)))?;
    if bytes.is_empty() {
        return Err(DmeError::input(path, "file is empty"));
    }
    let mut reader = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| DmeError::input(path, e.to_string()))?;
    if reader.format().is_none() {
        return Err(DmeError::input(
            path,
            "not an image (unrecognised format; PNG, JPEG and TIFF are supported)",
        ));
    }
    let reader_format = reader.format();
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(8 << 30);
    reader.limits(limits);
    use image::ImageDecoder;
    let cannot = |e: image::ImageError| DmeError::input(path, format!("cannot decode image: {e}"));
    let mut decoder = reader.into_decoder().map_err(cannot)?;
    // Cameras store portrait shots sideways with an EXIF orientation: apply it, so the map
    // (and a deblurred image, written without EXIF) lies over the photograph as viewers show it.
    let orientation = decoder
        .orientation()
        .unwrap_or(image::metadata::Orientation::NoTransforms);
    let icc = decoder.icc_profile().ok().flatten().or_else(|| {
        // image 0.25's TIFF decoder answers None even when the tag is there.
        (reader_format == Some(image::ImageFormat::Tiff))
            .then(|| tiff_icc_profile(&bytes))
            .flatten()
    });
    let mut img = image::DynamicImage::from_decoder(decoder).map_err(cannot)?;
    img.apply_orientation(orientation);
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(DmeError::input(
            path,
            format!("image is {w}×{h}: it has no pixels"),
        ));
    }
    let bit_depth = match img.color() {
        image::ColorType::L16
        | image::ColorType::La16
        | image::ColorType::Rgb16
        | image::ColorType::Rgba16 => 16,
        image::ColorType::Rgb32F | image::ColorType::Rgba32F => 16,
        _ => 8,
    };
    // One conversion to floats, with alpha (L, LA, RGB or RGBA), split into planes.
    let colours = if img.color().has_color() { 3 } else { 1 };
    let has_alpha = img.color().has_alpha();
    let samples = match (colours, has_alpha) {
        (3, true) => img.to_rgba32f().into_raw(),
        (3, false) => img.to_rgb32f().into_raw(),
        (_, true) => img.to_luma_alpha32f().into_raw(),
        (_, false) => img.to_luma32f().into_raw(),
    };
    drop(img);
    let stride = colours + usize::from(has_alpha);
    let plane = |c: usize| {
        let data = samples.iter().skip(c).step_by(stride);
        Plane::from_vec(w, h, data.map(|v| v.clamp(0.0, 1.0)).collect())
    };
    let channels: Vec<Plane> = (0..colours).map(plane).collect();
    let alpha = has_alpha.then(|| plane(colours));
    // An ICC header names its colour space at bytes 16..20.
    let space = if channels.len() == 3 {
        b"RGB "
    } else {
        b"GRAY"
    };
    let icc_profile = icc.filter(|p| p.get(16..20) == Some(&space[..]));
    Ok(ColorImage {
        channels,
        bit_depth,
        alpha,
        icc_profile,
    })
}

/// The ICC profile tag of a TIFF file, read with the `tiff` crate itself.
fn tiff_icc_profile(bytes: &[u8]) -> Option<Vec<u8>> {
    let mut decoder = tiff::decoder::Decoder::new(std::io::Cursor::new(bytes)).ok()?;
    decoder.get_tag_u8_vec(tiff::tags::Tag::IccProfile).ok()
}

/// Decode an image and return its luminance in [0, 1].
pub fn load_luminance(path: &Path) -> Result<Plane> {
    Ok(load_image(path)?.luminance())
}

fn io_reason(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "no such file".into(),
        std::io::ErrorKind::PermissionDenied => "permission denied".into(),
        _ => e.to_string(),
    }
}

/// `path`'s extension in lower case, if it has one.
pub fn lowercase_extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

/// Output formats for a defocus map, chosen by the file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapFormat {
    Exr,
    Png16,
    Npy,
}

impl MapFormat {
    pub fn from_path(path: &Path) -> Result<MapFormat> {
        match lowercase_extension(path).as_deref() {
            Some("exr") => Ok(MapFormat::Exr),
            Some("png") => Ok(MapFormat::Png16),
            Some("npy") => Ok(MapFormat::Npy),
            Some(other) => Err(DmeError::output(
                path,
                format!(
                    "unknown extension '.{other}' (use .exr, .png (16-bit, radius × 1000) or .npy)"
                ),
            )),
            None => Err(DmeError::output(
                path,
                "no extension (use .exr, .png or .npy)",
            )),
        }
    }
}

/// Write `path` atomically: `fill` writes into a temporary file in the same directory, which
/// is renamed over `path` only when `fill` succeeded.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<&mut std::fs::File>) -> Result<()>,
) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(DmeError::output(
            path,
            format!("directory {} does not exist", dir.display()),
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
        .map_err(|e| DmeError::output(path, io_reason(&e)))?;
    {
        let mut w = BufWriter::new(tmp.as_file_mut());
        fill(&mut w)?;
        w.flush()
            .map_err(|e| DmeError::output(path, e.to_string()))?;
    }
    tmp.persist(path)
        .map_err(|e| DmeError::output(path, io_reason(&e.error)))?;
    Ok(())
}

/// Write a defocus map in the format given by the extension of `path`.
pub fn write_map(path: &Path, map: &Plane) -> Result<()> {
    match MapFormat::from_path(path)? {
        MapFormat::Exr => write_exr(path, map),
        MapFormat::Png16 => {
            let scaled = map.map(|r| r * PNG_MAP_SCALE / 65535.0);
            write_grey_png(path, &scaled, 16)
        }
        MapFormat::Npy => write_npy(path, map),
    }
}

/// Single-channel float EXR, channel `Y`.
pub fn write_exr(path: &Path, map: &Plane) -> Result<()> {
    use exr::prelude::*;
    let channels = AnyChannels::sort(smallvec::smallvec![AnyChannel::new(
        "Y",
        FlatSamples::F32(map.data.clone())
    )]);
    let image = Image::from_channels((map.width, map.height), channels);
    write_atomic(path, |w| {
        let mut buf = Vec::new();
        image
            .write()
            .non_parallel()
            .to_buffered(std::io::Cursor::new(&mut buf))
            .map_err(|e| DmeError::output(path, e.to_string()))?;
        w.write_all(&buf)
            .map_err(|e| DmeError::output(path, e.to_string()))
    })
}

/// float32 `.npy`, shape (height, width), C order.
pub fn write_npy(path: &Path, map: &Plane) -> Result<()> {
    use ndarray_npy::WriteNpyExt;
    let arr = ndarray::Array2::from_shape_vec((map.height, map.width), map.data.clone())
        .map_err(|e| DmeError::output(path, e.to_string()))?;
    write_atomic(path, |w| {
        arr.write_npy(w)
            .map_err(|e| DmeError::output(path, e.to_string()))
    })
}

/// Grey PNG of values in [0, 1] at 8 or 16 bits.
pub fn write_grey_png(path: &Path, plane: &Plane, bits: u8) -> Result<()> {
    write_planes_png(path, &[plane], bits)
}

/// RGB PNG from three planes in [0, 1] at 8 or 16 bits (one plane writes a grey PNG).
pub fn write_color_png(path: &Path, channels: &[Plane], bits: u8) -> Result<()> {
    let planes: Vec<&Plane> = channels.iter().take(3).collect();
    write_planes_png(path, &planes, bits)
}

/// File formats a photograph can be written in, chosen by the extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PhotoFormat {
    Png,
    Tiff,
    Jpeg,
}

impl PhotoFormat {
    /// The format of `path` by its extension (.png, .tif/.tiff, .jpg/.jpeg), with a message
    /// naming the file otherwise.
    pub fn from_path(path: &Path) -> Result<PhotoFormat> {
        match lowercase_extension(path).as_deref() {
            Some("png") => Ok(PhotoFormat::Png),
            Some("tif" | "tiff") => Ok(PhotoFormat::Tiff),
            Some("jpg" | "jpeg") => Ok(PhotoFormat::Jpeg),
            _ => Err(DmeError::output(
                path,
                "unknown image extension: use .png, .tif/.tiff or .jpg/.jpeg",
            )),
        }
    }
}

/// JPEG quality of [`write_image`]: high, as for a photograph that was worth deblurring.
pub const JPEG_QUALITY: u8 = 95;

/// A photograph in the format of `path`'s extension (see [`PhotoFormat`]). PNG and TIFF keep
/// the bit depth and the alpha channel; JPEG is 8-bit and cannot hold alpha, so an image with
/// alpha is refused there rather than silently losing it.
pub fn write_image(path: &Path, image: &ColorImage) -> Result<()> {
    let format = check_writable(path, image)?;
    // JPEG holds 8 bits and no alpha (refused above).
    let bits = match format {
        PhotoFormat::Jpeg => 8,
        _ => image.bit_depth,
    };
    let mut planes: Vec<&Plane> = image.channels.iter().take(3).collect();
    planes.extend(&image.alpha);
    let img = planes_image(path, &planes, bits)?;
    write_encoded(path, &img, format, image.icc_profile.clone())
}

/// Encode in memory (the TIFF encoder wants `Seek`), embedding `icc` if given, then write
/// atomically.
fn write_encoded(
    path: &Path,
    img: &image::DynamicImage,
    format: PhotoFormat,
    icc: Option<Vec<u8>>,
) -> Result<()> {
    let failed = |e: &dyn std::fmt::Display| DmeError::output(path, e.to_string());
    write_atomic(path, |w| {
        let mut buf = std::io::Cursor::new(Vec::new());
        match format {
            PhotoFormat::Png => {
                encode_with_profile(image::codecs::png::PngEncoder::new(&mut buf), img, icc)
            }
            PhotoFormat::Tiff => {
                encode_with_profile(image::codecs::tiff::TiffEncoder::new(&mut buf), img, icc)
            }
            PhotoFormat::Jpeg => encode_with_profile(
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, JPEG_QUALITY),
                img,
                icc,
            ),
        }
        .map_err(|e| failed(&e))?;
        w.write_all(buf.get_ref()).map_err(|e| failed(&e))
    })
}

/// Encode `img` with `encoder`, embedding the ICC profile if there is one.
fn encode_with_profile(
    mut encoder: impl image::ImageEncoder,
    img: &image::DynamicImage,
    icc: Option<Vec<u8>>,
) -> std::result::Result<(), String> {
    if let Some(profile) = icc {
        encoder
            .set_icc_profile(profile)
            .map_err(|e| e.to_string())?;
    }
    img.write_with_encoder(encoder).map_err(|e| e.to_string())
}

/// The format [`write_image`] would write `image` to `path` in, or why it cannot: callers
/// check before spending time on the image.
pub fn check_writable(path: &Path, image: &ColorImage) -> Result<PhotoFormat> {
    let format = PhotoFormat::from_path(path)?;
    if format == PhotoFormat::Jpeg && image.alpha.is_some() {
        return Err(DmeError::output(
            path,
            "JPEG cannot hold the input's alpha channel: write .png or .tif",
        ));
    }
    Ok(format)
}

/// 1 to 4 planes of one size in [0, 1], interleaved as L, LA, RGB or RGBA at 8 or 16 bits.
fn write_planes_png(path: &Path, planes: &[&Plane], bits: u8) -> Result<()> {
    write_png(path, &planes_image(path, planes, bits)?)
}

fn planes_image(path: &Path, planes: &[&Plane], bits: u8) -> Result<image::DynamicImage> {
    if planes.iter().any(|p| !p.same_size(planes[0])) {
        return Err(DmeError::output(
            path,
            "cannot write planes of different sizes",
        ));
    }
    let (w, h) = (planes[0].width as u32, planes[0].height as u32);
    let n = planes[0].len();
    let interleaved = |scale: f32| {
        (0..n).flat_map(move |i| {
            planes
                .iter()
                .map(move |p| (p.data[i].clamp(0.0, 1.0) * scale).round())
        })
    };
    let img = if bits == 16 {
        interleaved_image(
            w,
            h,
            planes.len(),
            interleaved(65535.0).map(|v| v as u16).collect(),
        )
    } else {
        interleaved_image(
            w,
            h,
            planes.len(),
            interleaved(255.0).map(|v| v as u8).collect(),
        )
    };
    Ok(img.expect("planes of one size fill the buffer exactly"))
}

/// `data` holding `count` interleaved samples per pixel as an L, LA, RGB or RGBA image.
fn interleaved_image<T: image::Primitive>(
    w: u32,
    h: u32,
    count: usize,
    data: Vec<T>,
) -> Option<image::DynamicImage>
where
    image::Luma<T>: image::Pixel<Subpixel = T>,
    image::LumaA<T>: image::Pixel<Subpixel = T>,
    image::Rgb<T>: image::Pixel<Subpixel = T>,
    image::Rgba<T>: image::Pixel<Subpixel = T>,
    image::DynamicImage: From<image::ImageBuffer<image::Luma<T>, Vec<T>>>
        + From<image::ImageBuffer<image::LumaA<T>, Vec<T>>>
        + From<image::ImageBuffer<image::Rgb<T>, Vec<T>>>
        + From<image::ImageBuffer<image::Rgba<T>, Vec<T>>>,
{
    use image::ImageBuffer as Buf;
    match count {
        1 => Buf::<image::Luma<T>, _>::from_raw(w, h, data).map(Into::into),
        2 => Buf::<image::LumaA<T>, _>::from_raw(w, h, data).map(Into::into),
        3 => Buf::<image::Rgb<T>, _>::from_raw(w, h, data).map(Into::into),
        _ => Buf::<image::Rgba<T>, _>::from_raw(w, h, data).map(Into::into),
    }
}

fn write_png(path: &Path, img: &image::DynamicImage) -> Result<()> {
    write_encoded(path, img, PhotoFormat::Png, None)
}

/// Read a defocus map written by [`write_map`] (or any single-channel EXR, 16-bit PNG, npy).
pub fn read_map(path: &Path) -> Result<Plane> {
    if !path.exists() {
        return Err(DmeError::input(path, "no such file"));
    }
    match MapFormat::from_path(path)
        .map_err(|_| DmeError::input(path, "unknown map extension (.exr, .png, .npy)"))?
    {
        MapFormat::Exr => read_exr(path),
        MapFormat::Npy => {
            use ndarray_npy::ReadNpyExt;
            let f = std::fs::File::open(path).map_err(|e| DmeError::input(path, io_reason(&e)))?;
            let arr = ndarray::Array2::<f32>::read_npy(f)
                .map_err(|e| DmeError::input(path, format!("not a 2-D float32 .npy: {e}")))?;
            let (h, w) = arr.dim();
            Ok(Plane::from_vec(w, h, arr.iter().copied().collect()))
        }
        MapFormat::Png16 => {
            let img = image::open(path)
                .map_err(|e| DmeError::input(path, format!("cannot decode: {e}")))?;
            let l = img.to_luma16();
            let (w, h) = (l.width() as usize, l.height() as usize);
            Ok(Plane::from_vec(
                w,
                h,
                l.into_raw()
                    .into_iter()
                    .map(|v| v as f32 / PNG_MAP_SCALE)
                    .collect(),
            ))
        }
    }
}

/// Read the `Y` channel (or the only channel) of an EXR file.
pub fn read_exr(path: &Path) -> Result<Plane> {
    use exr::prelude::*;
    let image = read_first_flat_layer_from_file(path)
        .map_err(|e| DmeError::input(path, format!("cannot read EXR: {e}")))?;
    let size = image.layer_data.size;
    let chans = &image.layer_data.channel_data.list;
    let chan = chans
        .iter()
        .find(|c| c.name.to_string() == "Y")
        .or_else(|| {
            if chans.len() == 1 {
                chans.first()
            } else {
                None
            }
        })
        .ok_or_else(|| DmeError::input(path, "EXR has no 'Y' channel"))?;
    let data: Vec<f32> = chan.sample_data.values_as_f32().collect();
    Ok(Plane::from_vec(size.width(), size.height(), data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_formats_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let map = Plane::from_fn(13, 7, |x, y| 0.5 + 0.05 * (x + 3 * y) as f32);
        for ext in ["exr", "npy", "png"] {
            let p = dir.path().join(format!("m.{ext}"));
            write_map(&p, &map).unwrap();
            let back = read_map(&p).unwrap();
            assert!(back.same_size(&map));
            let tol = if ext == "png" { 1e-3 } else { 0.0 };
            for (a, b) in back.data.iter().zip(&map.data) {
                assert!((a - b).abs() <= tol, "{ext}: {a} vs {b}");
            }
        }
        // Nothing but the three outputs is left in the directory, and they are readable.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(dir.path().join("m.exr"))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(
                mode & 0o044,
                0o044,
                "group/other can read outputs: {mode:o}"
            );
        }
    }

    #[test]
    fn exif_orientation_is_applied() {
        use image::ImageEncoder;
        // A 4×2 grey JPEG, bright on its left half, tagged "rotate 90° clockwise" (EXIF 6).
        let (w, h) = (16u32, 8u32);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| if i % w < w / 2 { 230 } else { 20 })
            .collect();
        let exif: Vec<u8> = vec![
            0x49, 0x49, 0x2A, 0x00, 0x08, 0x00, 0x00, 0x00, // TIFF header, IFD at 8
            0x01, 0x00, // one entry
            0x12, 0x01, 0x03, 0x00, 0x01, 0x00, 0x00, 0x00, 0x06, 0x00, 0x00,
            0x00, // orientation 6
            0x00, 0x00, 0x00, 0x00, // no next IFD
        ];
        let mut bytes = Vec::new();
        let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95);
        enc.set_exif_metadata(exif).unwrap();
        enc.write_image(&pixels, w, h, image::ExtendedColorType::L8)
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("portrait.jpg");
        std::fs::write(&path, &bytes).unwrap();
        let img = load_luminance(&path).unwrap();
        // Rotated clockwise: 8 wide, 16 tall, the bright half now on top.
        assert_eq!((img.width, img.height), (8, 16));
        assert!(
            img.get(4, 2) > 0.7 && img.get(4, 13) < 0.2,
            "{:?}",
            img.data
        );
    }

    #[test]
    fn unknown_extension_is_refused() {
        let err = write_map(Path::new("out.jpg"), &Plane::new(2, 2)).unwrap_err();
        assert!(err.to_string().contains("unknown extension"));
    }
}

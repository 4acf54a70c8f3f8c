//! Photographs in (PNG, JPEG, TIFF; 8/16 bit; grey, RGB, RGBA; EXIF orientation applied) as
//! planes in [0, 1], and photographs out in the format of the output's extension.

use std::io::Write;
use std::path::Path;

use super::limits::{read_bounded, ReadOptions};
use super::transfer::{InputTransfer, Transfer};
use super::{atomic::write_atomic, io_reason, lowercase_extension};
use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// Largest image side accepted by the decoders, whatever the pixel limit.
pub const MAX_SIDE: u32 = 100_000;

/// A decoded photograph: one plane (grey) or three (R, G, B), values in [0, 1].
#[derive(Clone, Debug)]
pub struct ColorImage {
    /// The planes: one (grey) or three (R, G, B), stored values in [0, 1].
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
    /// The file was a JPEG whose data ends early, decoded anyway
    /// ([`ReadOptions::allow_truncated`]); its missing part is grey.
    pub truncated: bool,
    /// The tone curve of the stored values, as the file declares it (sRGB when it does not).
    pub transfer: Transfer,
    /// Luminance (Y) weights of the R, G, B primaries in linear light: the ICC profile's when
    /// it has colorants, Rec.709's (sRGB's) otherwise.
    pub luminance_weights: [f32; 3],
    /// The samples were floating point (no quantisation step).
    pub float_samples: bool,
    /// The file was a JPEG: its values were quantised in 8×8 DCT blocks.
    pub jpeg: bool,
}

impl Default for ColorImage {
    /// No planes, 8-bit sRGB: a base for building an image plane by plane.
    fn default() -> Self {
        ColorImage {
            channels: Vec::new(),
            bit_depth: 8,
            alpha: None,
            icc_profile: None,
            truncated: false,
            transfer: Transfer::Srgb,
            luminance_weights: REC709_WEIGHTS,
            float_samples: false,
            jpeg: false,
        }
    }
}

/// Rec.709 (and sRGB) luminance weights.
pub const REC709_WEIGHTS: [f32; 3] = [0.2126, 0.7152, 0.0722];

impl ColorImage {
    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.channels[0].width
    }
    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.channels[0].height
    }
    /// Whether the image has one plane.
    pub fn is_grey(&self) -> bool {
        self.channels.len() == 1
    }

    /// The luminance the estimator reads, as `how` says: linear light by default.
    pub fn luminance_as(&self, how: &InputTransfer) -> Plane {
        match how {
            InputTransfer::Auto => self.linear_luminance(&self.transfer),
            InputTransfer::Given(t) => self.linear_luminance(t),
            InputTransfer::Encoded => self.encoded_luminance(),
        }
    }

    /// The transfer `how` assumes for this image (`None`: the stored values as they are).
    pub fn transfer_as(&self, how: &InputTransfer) -> Option<Transfer> {
        match how {
            InputTransfer::Auto => Some(self.transfer.clone()),
            InputTransfer::Given(t) => Some(t.clone()),
            InputTransfer::Encoded => None,
        }
    }

    /// Luminance in linear light: every channel decoded by `transfer`, then weighted by the
    /// primaries' luminance weights. Integer samples go through a table of every code value.
    pub fn linear_luminance(&self, transfer: &Transfer) -> Plane {
        let codes = if self.float_samples {
            0
        } else if self.bit_depth == 16 {
            65536
        } else {
            256
        };
        let table: Vec<f32> = (0..codes)
            .map(|k| transfer.to_linear(k as f32 / (codes - 1) as f32))
            .collect();
        let decode = |v: f32| -> f32 {
            if table.is_empty() {
                transfer.to_linear(v)
            } else {
                table[((v * (codes - 1) as f32).round() as usize).min(codes - 1)]
            }
        };
        // A grey photograph stored as RGB reads exactly as the same photograph stored grey.
        if self.holds_grey() {
            return self.channels[0].map(decode);
        }
        let w = self.luminance_weights;
        let (r, g, b) = (&self.channels[0], &self.channels[1], &self.channels[2]);
        let data = r
            .data
            .iter()
            .zip(&g.data)
            .zip(&b.data)
            .map(|((&r, &g), &b)| w[0] * decode(r) + w[1] * decode(g) + w[2] * decode(b))
            .collect();
        Plane::from_vec(r.width, r.height, data)
    }

    /// How the file rounded the values the estimator reads as `how` says (`None` for
    /// floating-point samples, which are not rounded).
    pub fn quantisation(&self, how: &InputTransfer) -> Option<super::Quantisation> {
        let step = self.code_step()?;
        let (transfer, weights) = match self.transfer_as(how) {
            Some(t) => (t, self.luminance_weights),
            // The paper's protocol: stored values, Rec.601 luminance.
            None => (Transfer::Linear, [0.299, 0.587, 0.114]),
        };
        // A grey photograph stored as RGB rounds once, not in three independent channels.
        let weight = if self.holds_grey() {
            1.0
        } else {
            weights.iter().map(|w| w * w).sum()
        };
        Some(super::Quantisation {
            transfer,
            step,
            weight,
            jpeg: self.jpeg,
        })
    }

    /// One channel, or every channel the same (a grey photograph stored as RGB).
    fn holds_grey(&self) -> bool {
        self.channels.len() == 1
            || self.channels[1..]
                .iter()
                .all(|c| c.data == self.channels[0].data)
    }

    /// The step between two code values, in [0, 1] units of the stored values (`None` for
    /// floating-point samples).
    pub fn code_step(&self) -> Option<f32> {
        if self.float_samples {
            None
        } else {
            Some(1.0 / ((1u32 << self.bit_depth) - 1) as f32)
        }
    }

    /// Rec.601 luminance of the stored (encoded) values, no linearisation: the paper's
    /// benchmark protocol.
    pub fn encoded_luminance(&self) -> Plane {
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

/// The formats dme reads photographs from, recognised by their first bytes.
fn sniff_photo(head: &[u8]) -> std::result::Result<image::ImageFormat, String> {
    use image::ImageFormat as F;
    match image::guess_format(head) {
        Ok(f @ (F::Png | F::Jpeg | F::Tiff | F::OpenExr)) => Ok(f),
        Ok(other) => Err(format!(
            "{} images are not supported (PNG, JPEG, TIFF and EXR are)",
            other
                .extensions_str()
                .first()
                .unwrap_or(&"this kind of")
                .to_uppercase()
        )),
        Err(_) => {
            Err("not an image (unrecognised format; PNG, JPEG and TIFF are supported)".into())
        }
    }
}

/// Decode an image file within the default [`ReadOptions`].
pub fn load_image(path: &Path) -> Result<ColorImage> {
    load_image_with(path, &ReadOptions::default())
}

/// Decode an image file. Its size is checked from the header against `options` before any
/// pixel is decoded; a JPEG that ends early is refused unless `options.allow_truncated`.
/// Alpha is kept aside in [`ColorImage::alpha`] (the map describes the photographed scene).
pub fn load_image_with(path: &Path, options: &ReadOptions) -> Result<ColorImage> {
    let bytes = read_bounded(path, options.max_image_bytes(), "image", |head| {
        sniff_photo(head).map(|_| ())
    })?;
    let format = sniff_photo(&bytes).map_err(|m| DmeError::input(path, m))?;
    let truncated = format == image::ImageFormat::Jpeg && !super::jpeg::is_complete(&bytes);
    if truncated && !options.allow_truncated {
        return Err(DmeError::input(
            path,
            "JPEG data ends early (the file is truncated; --allow-truncated decodes it anyway, \
             its missing part grey)",
        ));
    }
    let file_len = bytes.len() as u64;
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(&bytes), format);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(options.max_image_bytes());
    reader.limits(limits);
    use image::ImageDecoder;
    let cannot = |e: image::ImageError| DmeError::input(path, decode_reason(&e)).with_source(e);
    let mut decoder = reader.into_decoder().map_err(cannot)?;
    let (w, h) = decoder.dimensions();
    options.check_pixels(path, u64::from(w), u64::from(h))?;
    if format == image::ImageFormat::Png {
        check_png_data(path, file_len, w, h, decoder.color_type())?;
    }
    // Cameras store portrait shots sideways with an EXIF orientation: apply it, so the map
    // (and a deblurred image, written without EXIF) lies over the photograph as viewers show it.
    let orientation = decoder
        .orientation()
        .unwrap_or(image::metadata::Orientation::NoTransforms);
    let icc = decoder.icc_profile().ok().flatten().or_else(|| {
        // image 0.25's TIFF decoder answers None even when the tag is there.
        (format == image::ImageFormat::Tiff)
            .then(|| tiff_icc_profile(&bytes))
            .flatten()
    });
    let mut img = image::DynamicImage::from_decoder(decoder).map_err(cannot)?;
    let grey = !img.color().has_color();
    let float_samples = matches!(
        img.color(),
        image::ColorType::Rgb32F | image::ColorType::Rgba32F
    );
    let declared = match format {
        image::ImageFormat::Png => super::transfer::from_png(&bytes, grey),
        image::ImageFormat::OpenExr => Some((Transfer::Linear, None)),
        _ => icc
            .as_deref()
            .and_then(|p| super::transfer::from_icc(p, grey)),
    };
    let (transfer, weights) = match declared {
        Some((t, w)) => (t, w),
        None if float_samples => (Transfer::Linear, None),
        None => (Transfer::Srgb, None),
    };
    drop(bytes);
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
        let top = if float_samples { f32::MAX } else { 1.0 };
        Plane::from_vec(w, h, data.map(|v| v.clamp(0.0, top)).collect())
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
        truncated,
        transfer,
        luminance_weights: weights.unwrap_or(REC709_WEIGHTS),
        float_samples,
        jpeg: format == image::ImageFormat::Jpeg,
    })
}

/// Deflate compresses at most about 1032:1, so a PNG file shorter than its pixels over 1032
/// cannot hold them: its header is forged or the file cut short. Refused before the decoder
/// allocates the image it claims.
fn check_png_data(
    path: &Path,
    file_len: u64,
    w: u32,
    h: u32,
    colour: image::ColorType,
) -> Result<()> {
    let raw = u64::from(h) * (1 + u64::from(w) * u64::from(colour.bytes_per_pixel()));
    if raw > file_len.saturating_mul(1032).saturating_add(1 << 20) {
        return Err(DmeError::input(
            path,
            format!(
                "PNG holds too little data for its {w}×{h} header ({file_len} bytes): the file is \
                 truncated or its header forged"
            ),
        ));
    }
    Ok(())
}

/// A decoder's error in words a user can act on.
fn decode_reason(e: &image::ImageError) -> String {
    use image::error::{ImageError as E, LimitErrorKind};
    match e {
        E::Limits(l) if matches!(l.kind(), LimitErrorKind::DimensionError) => {
            format!("image is larger than {MAX_SIDE} pixels on a side: refused before decoding")
        }
        E::Limits(_) => "image needs more memory than the limit to decode".into(),
        E::Unsupported(u) => {
            let text = u.to_string();
            if text.contains("Unknown(32)") || text.contains("F32") || text.contains("float") {
                "floating-point TIFF is not supported (write 8/16-bit integer TIFF)".into()
            } else {
                format!("cannot decode image: {text}")
            }
        }
        other => format!("cannot decode image: {other}"),
    }
}

/// The ICC profile tag of a TIFF file, read with the `tiff` crate itself.
fn tiff_icc_profile(bytes: &[u8]) -> Option<Vec<u8>> {
    let mut decoder = tiff::decoder::Decoder::new(std::io::Cursor::new(bytes)).ok()?;
    decoder.get_tag_u8_vec(tiff::tags::Tag::IccProfile).ok()
}

/// Decode an image and return its luminance, read as `how` says.
pub fn load_luminance_as(path: &Path, how: &InputTransfer) -> Result<Plane> {
    Ok(load_image(path)?.luminance_as(how))
}

/// Decode an image and return what the estimator reads: its luminance as `how` says, and how
/// the file rounded it.
pub fn load_for_estimate(
    path: &Path,
    how: &InputTransfer,
) -> Result<(Plane, Option<super::Quantisation>)> {
    let img = load_image(path)?;
    Ok((img.luminance_as(how), img.quantisation(how)))
}

/// Decode an image and return the Rec.601 luminance of its stored values (the paper's
/// benchmark protocol, [`InputTransfer::Encoded`]).
pub fn load_luminance(path: &Path) -> Result<Plane> {
    load_luminance_as(path, &InputTransfer::Encoded)
}

/// File formats a photograph can be written in, chosen by the extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PhotoFormat {
    /// PNG (8 or 16 bits).
    Png,
    /// TIFF (8 or 16 bits).
    Tiff,
    /// JPEG (8 bits, quality [`JPEG_QUALITY`]).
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

/// Grey PNG of values in [0, 1] at 8 or 16 bits.
pub fn write_grey_png(path: &Path, plane: &Plane, bits: u8) -> Result<()> {
    write_planes_png(path, &[plane], bits)
}

/// RGB PNG from three planes in [0, 1] at 8 or 16 bits (one plane writes a grey PNG).
pub fn write_color_png(path: &Path, channels: &[Plane], bits: u8) -> Result<()> {
    let planes: Vec<&Plane> = channels.iter().take(3).collect();
    write_planes_png(path, &planes, bits)
}

/// 1 to 4 planes of one size in [0, 1], interleaved as L, LA, RGB or RGBA at 8 or 16 bits.
fn write_planes_png(path: &Path, planes: &[&Plane], bits: u8) -> Result<()> {
    let img = planes_image(path, planes, bits)?;
    write_encoded(path, &img, PhotoFormat::Png, None)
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
        w.write_all(buf.get_ref())
            .map_err(|e| DmeError::output(path, io_reason(&e)).with_source(e))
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

#[cfg(test)]
mod tests {
    use super::*;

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

    /// A 16-bit grey ramp, as `(path, values)`, written by `write`.
    fn ramp16(
        dir: &Path,
        name: &str,
        write: impl Fn(&Path, &[u16], u32, u32),
    ) -> std::path::PathBuf {
        let (w, h) = (32u32, 8u32);
        let values: Vec<u16> = (0..w * h).map(|i| ((i % w) * 2000) as u16).collect();
        let path = dir.join(name);
        write(&path, &values, w, h);
        path
    }

    #[test]
    fn a_linear_tagged_16_bit_file_is_not_decoded_twice() {
        let dir = tempfile::tempdir().unwrap();
        // TIFF with an ICC profile whose tone curve is the identity.
        let linear_icc = moxcms::ColorProfile::new_gray_with_gamma(1.0)
            .encode()
            .unwrap();
        let tiff = ramp16(dir.path(), "linear.tif", |p, v, w, h| {
            use image::ImageEncoder;
            let mut bytes = std::io::Cursor::new(Vec::new());
            let mut enc = image::codecs::tiff::TiffEncoder::new(&mut bytes);
            enc.set_icc_profile(linear_icc.clone()).unwrap();
            let raw: Vec<u8> = v.iter().flat_map(|x| x.to_ne_bytes()).collect();
            enc.write_image(&raw, w, h, image::ExtendedColorType::L16)
                .unwrap();
            std::fs::write(p, bytes.into_inner()).unwrap();
        });
        // PNG with gAMA 1.0.
        let png = ramp16(dir.path(), "linear.png", |p, v, w, h| {
            let f = std::fs::File::create(p).unwrap();
            let mut enc = png::Encoder::new(f, w, h);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            enc.set_source_gamma(png::ScaledFloat::new(1.0));
            let raw: Vec<u8> = v.iter().flat_map(|x| x.to_be_bytes()).collect();
            enc.write_header().unwrap().write_image_data(&raw).unwrap();
        });
        // The same values untagged: sRGB.
        let plain = ramp16(dir.path(), "plain.png", |p, v, w, h| {
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, v.to_vec())
                .unwrap()
                .save(p)
                .unwrap();
        });
        for path in [&tiff, &png] {
            let img = load_image(path).unwrap();
            assert_eq!(img.transfer, Transfer::Linear, "{}", path.display());
            let lum = img.luminance_as(&InputTransfer::Auto);
            for (x, want) in [
                (0usize, 0.0f32),
                (10, 20000.0 / 65535.0),
                (31, 62000.0 / 65535.0),
            ] {
                assert!(
                    (lum.get(x, 0) - want).abs() < 1e-4,
                    "{}: {x}",
                    path.display()
                );
            }
        }
        let img = load_image(&plain).unwrap();
        assert_eq!(img.transfer, Transfer::Srgb);
        let lum = img.luminance_as(&InputTransfer::Auto);
        let v = 20000.0 / 65535.0;
        assert!((lum.get(10, 0) - super::super::transfer::srgb_to_linear(v)).abs() < 1e-4);
        // --input-transfer overrides the file, and `encoded` reads the stored values.
        let given = img.luminance_as(&InputTransfer::Given(Transfer::Linear));
        assert!((given.get(10, 0) - v).abs() < 1e-4);
        assert!((img.luminance_as(&InputTransfer::Encoded).get(10, 0) - v).abs() < 1e-4);
    }

    #[test]
    fn rgb_luminance_uses_rec709_weights_in_linear_light() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rgb.png");
        image::RgbImage::from_fn(4, 4, |_, _| image::Rgb([255, 128, 0]))
            .save(&path)
            .unwrap();
        let lum = load_image(&path)
            .unwrap()
            .luminance_as(&InputTransfer::Auto);
        let want = 0.2126 + 0.7152 * super::super::transfer::srgb_to_linear(128.0 / 255.0);
        assert!((lum.get(1, 1) - want).abs() < 1e-5, "{}", lum.get(1, 1));
    }

    #[test]
    fn a_huge_header_is_refused_before_decoding() {
        // A valid PNG header (IHDR) claiming 30000×30000 RGBA16, and nothing else.
        let mut png = Vec::new();
        png.extend(b"\x89PNG\r\n\x1a\n");
        let mut ihdr = Vec::new();
        ihdr.extend(b"IHDR");
        ihdr.extend(30000u32.to_be_bytes());
        ihdr.extend(30000u32.to_be_bytes());
        ihdr.extend([16, 6, 0, 0, 0]);
        png.extend(13u32.to_be_bytes());
        png.extend(&ihdr);
        png.extend(crc32fast::hash(&ihdr).to_be_bytes());
        // A few bytes of image data (a zlib stream of zeros), then the end.
        for (kind, data) in [
            (
                &b"IDAT"[..],
                &[0x78, 0x9c, 0x63, 0x00, 0x00, 0x00, 0x01, 0x00, 0x01][..],
            ),
            (&b"IEND"[..], &[][..]),
        ] {
            let mut chunk = kind.to_vec();
            chunk.extend(data);
            png.extend((data.len() as u32).to_be_bytes());
            png.extend(&chunk);
            png.extend(crc32fast::hash(&chunk).to_be_bytes());
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.png");
        std::fs::write(&path, &png).unwrap();
        let err = load_image(&path).unwrap_err().to_string();
        assert!(
            err.contains("900 MP") && err.contains("--max-pixels"),
            "{err}"
        );
    }
}

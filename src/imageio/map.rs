//! Defocus maps out (`.exr` float channel `Y`, `.png` 16-bit radius × 1000, `.npy` float32)
//! and back in. A map read back is checked as a map: one channel in a format that can hold
//! radii, of the expected size (from the header, before its pixels are decoded), every value a
//! finite radius in [[`MIN_MAP_RADIUS`], [`MAX_MAP_RADIUS`]].

use std::io::Write;
use std::path::Path;

use super::limits::{read_bounded, ReadOptions};
use super::{atomic::write_atomic, io_reason, lowercase_extension};
use crate::error::{DmeError, Result};
use crate::plane::Plane;

/// Scale of the 16-bit PNG map encoding: a stored value v means radius v / 1000 pixels.
pub const PNG_MAP_SCALE: f32 = 1000.0;
/// Smallest radius of a map: 0.5 px is a disk of one pixel, no blur.
pub const MIN_MAP_RADIUS: f32 = 0.5;
/// Largest radius a map may hold, in pixels.
pub const MAX_MAP_RADIUS: f32 = 256.0;

/// Output formats for a defocus map, chosen by the file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapFormat {
    /// `.exr`: one float channel `Y`.
    Exr,
    /// `.png`: 16-bit grey, value × [`PNG_MAP_SCALE`].
    Png16,
    /// `.npy`: float32, shape (height, width).
    Npy,
}

impl MapFormat {
    /// The format named by the extension of `path`.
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

/// What a map's values measure.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Units {
    /// Radius of the disk PSF, in pixels (what dme estimates).
    #[default]
    Radius,
    /// σ of the Gaussian that blurs like the disk (Karaali & Jung's table, docs/DESIGN.md §1;
    /// beyond its last entry, σ = r/2 + (σ₆ − 3), a disk's σ growing as r/2).
    Sigma,
    /// Diameter of the circle of confusion, in pixels (2r).
    Diameter,
    /// Not a length: how far each pixel of a map is to be trusted, in [0, 1]
    /// (`dme estimate --confidence`).
    Confidence,
}

impl Units {
    /// The value in these units of radius `r` (px).
    pub fn from_radius(self, r: f32) -> f32 {
        match self {
            Units::Radius | Units::Confidence => r,
            Units::Diameter => 2.0 * r,
            Units::Sigma => {
                let top = crate::psf::radius_to_sigma(6.0);
                if r > 6.0 {
                    (top + 0.5 * (r as f64 - 6.0)) as f32
                } else {
                    crate::psf::radius_to_sigma(r as f64) as f32
                }
            }
        }
    }

    /// The radius (px) of value `v` in these units.
    pub fn to_radius(self, v: f32) -> f32 {
        match self {
            Units::Radius | Units::Confidence => v,
            Units::Diameter => 0.5 * v,
            Units::Sigma => {
                let top = crate::psf::radius_to_sigma(6.0);
                if v as f64 > top {
                    (6.0 + 2.0 * (v as f64 - top)) as f32
                } else {
                    crate::psf::sigma_to_radius(v as f64) as f32
                }
            }
        }
    }
}

impl std::str::FromStr for Units {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "radius" => Ok(Units::Radius),
            "sigma" => Ok(Units::Sigma),
            "diameter" => Ok(Units::Diameter),
            other => Err(format!(
                "unknown units '{other}' (radius, sigma or diameter)"
            )),
        }
    }
}

impl std::fmt::Display for Units {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Units::Radius => "radius",
            Units::Sigma => "sigma",
            Units::Diameter => "diameter",
            Units::Confidence => "confidence",
        })
    }
}

/// What a map file says about itself: stored in the EXR header (attribute `dme`), a PNG
/// iTXt chunk (keyword `dme`), or for `.npy` a sidecar `<name>.npy.json`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapMetadata {
    /// What the values measure.
    pub units: Units,
    /// The method that estimated the map.
    pub method: String,
    /// The model of the RTF methods (its file, or "shipped", and a checksum of its content).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// How the photograph's values were read (its tone curve).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_transfer: Option<String>,
    /// The version of dme that wrote the map.
    pub dme_version: String,
    /// The photograph the map is of.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Width of the map in pixels.
    pub width: usize,
    /// Height of the map in pixels.
    pub height: usize,
    /// Anything else the estimator reports (noise level, pyramid levels, …).
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub details: serde_json::Map<String, serde_json::Value>,
}

impl MapMetadata {
    /// As JSON with every non-ASCII character escaped (EXR text attributes are Latin-1).
    fn to_ascii_json(&self) -> String {
        let json = serde_json::to_string(self).unwrap_or_default();
        let mut out = String::with_capacity(json.len());
        for c in json.chars() {
            if c.is_ascii() {
                out.push(c);
            } else {
                let mut buf = [0u16; 2];
                for unit in c.encode_utf16(&mut buf) {
                    out.push_str(&format!("\\u{unit:04x}"));
                }
            }
        }
        out
    }
}

/// The sidecar file holding an `.npy` map's metadata.
pub fn npy_sidecar(path: &Path) -> std::path::PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(".json");
    std::path::PathBuf::from(name)
}

/// Write a defocus map of radii in the format given by the extension of `path`, converted to
/// `meta.units`, with its metadata.
pub fn write_map_with(path: &Path, radii: &Plane, meta: &MapMetadata) -> Result<()> {
    let values = radii.map(|r| meta.units.from_radius(r));
    match MapFormat::from_path(path)? {
        MapFormat::Exr => write_exr_with(path, &values, Some(meta)),
        MapFormat::Png16 => write_png_map(path, &values, Some(meta)),
        MapFormat::Npy => {
            let text = serde_json::to_string_pretty(meta)
                .map_err(|e| DmeError::output(path, e.to_string()).with_source(e))?;
            let sidecar = npy_sidecar(path);
            write_npy(path, &values)?;
            write_atomic(&sidecar, |w| {
                w.write_all(text.as_bytes())
                    .map_err(|e| DmeError::output(&sidecar, io_reason(&e)).with_source(e))
            })
        }
    }
}

/// The metadata of a map file written by dme (`None` when it has none).
pub fn read_map_metadata(path: &Path) -> Result<Option<MapMetadata>> {
    let text = match MapFormat::from_path(path)
        .map_err(|_| DmeError::input(path, "unknown map extension (.exr, .png, .npy)"))?
    {
        MapFormat::Exr => {
            let bytes = read_bounded(path, 4 << 30, "map", |_| Ok(()))?;
            let meta = exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(&bytes), false)
                .map_err(|e| {
                    DmeError::input(path, format!("cannot read EXR header: {e}")).with_source(e)
                })?;
            meta.headers.first().and_then(|h| {
                match h.own_attributes.other.get(&exr::prelude::Text::from("dme")) {
                    Some(exr::meta::attribute::AttributeValue::Text(t)) => Some(t.to_string()),
                    _ => None,
                }
            })
        }
        MapFormat::Png16 => {
            let bytes = read_bounded(
                path,
                ReadOptions::default().max_image_bytes(),
                "map",
                |_| Ok(()),
            )?;
            let reader = png::Decoder::new(std::io::Cursor::new(&bytes))
                .read_info()
                .map_err(|e| {
                    DmeError::input(path, format!("cannot read PNG: {e}")).with_source(e)
                })?;
            let info = reader.info();
            info.utf8_text
                .iter()
                .find(|t| t.keyword == "dme")
                .and_then(|t| t.get_text().ok())
        }
        MapFormat::Npy => {
            let sidecar = npy_sidecar(path);
            if sidecar.is_file() {
                Some(
                    String::from_utf8(read_bounded(&sidecar, 1 << 20, "metadata", |_| Ok(()))?)
                        .map_err(|_| DmeError::input(&sidecar, "metadata is not UTF-8"))?,
                )
            } else {
                None
            }
        }
    };
    text.map(|t| {
        serde_json::from_str(&t).map_err(|e| {
            DmeError::input(path, format!("unreadable dme metadata: {e}")).with_source(e)
        })
    })
    .transpose()
}

/// Write a defocus map in the format given by the extension of `path`.
pub fn write_map(path: &Path, map: &Plane) -> Result<()> {
    match MapFormat::from_path(path)? {
        MapFormat::Exr => write_exr(path, map),
        MapFormat::Png16 => write_png_map(path, map, None),
        MapFormat::Npy => write_npy(path, map),
    }
}

/// Single-channel float EXR, channel `Y`.
pub fn write_exr(path: &Path, map: &Plane) -> Result<()> {
    write_exr_with(path, map, None)
}

fn write_exr_with(path: &Path, map: &Plane, meta: Option<&MapMetadata>) -> Result<()> {
    use exr::prelude::*;
    let channels = AnyChannels::sort(smallvec::smallvec![AnyChannel::new(
        "Y",
        FlatSamples::F32(map.data.clone())
    )]);
    let mut image = Image::from_channels((map.width, map.height), channels);
    if let Some(meta) = meta {
        let attrs = &mut image.layer_data.attributes;
        attrs.software_name = Text::new_or_none(format!("dme {}", meta.dme_version));
        if let Some(text) = Text::new_or_none(meta.to_ascii_json()) {
            attrs.other.insert(
                Text::from("dme"),
                exr::meta::attribute::AttributeValue::Text(text),
            );
        }
    }
    write_atomic(path, |w| {
        let mut buf = Vec::new();
        image
            .write()
            .non_parallel()
            .to_buffered(std::io::Cursor::new(&mut buf))
            .map_err(|e| DmeError::output(path, e.to_string()).with_source(e))?;
        w.write_all(&buf)
            .map_err(|e| DmeError::output(path, io_reason(&e)).with_source(e))
    })
}

/// float32 `.npy`, shape (height, width), C order.
pub fn write_npy(path: &Path, map: &Plane) -> Result<()> {
    use ndarray_npy::WriteNpyExt;
    let arr = ndarray::Array2::from_shape_vec((map.height, map.width), map.data.clone())
        .map_err(|e| DmeError::output(path, e.to_string()).with_source(e))?;
    write_atomic(path, |w| {
        arr.write_npy(w)
            .map_err(|e| DmeError::output(path, e.to_string()).with_source(e))
    })
}

/// 16-bit grey PNG of `values` × [`PNG_MAP_SCALE`], with the metadata in an iTXt chunk.
fn write_png_map(path: &Path, values: &Plane, meta: Option<&MapMetadata>) -> Result<()> {
    fn failed(path: &Path, e: impl std::error::Error + Send + Sync + 'static) -> DmeError {
        DmeError::output(path, e.to_string()).with_source(e)
    }
    let samples: Vec<u8> = values
        .data
        .iter()
        .flat_map(|&v| ((v * PNG_MAP_SCALE).round().clamp(0.0, 65535.0) as u16).to_be_bytes())
        .collect();
    write_atomic(path, |w| {
        let mut encoder = png::Encoder::new(w, values.width as u32, values.height as u32);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Sixteen);
        if let Some(meta) = meta {
            let json = serde_json::to_string(meta).map_err(|e| failed(path, e))?;
            encoder
                .add_itxt_chunk("dme".into(), json)
                .map_err(|e| failed(path, e))?;
        }
        let mut writer = encoder.write_header().map_err(|e| failed(path, e))?;
        writer
            .write_image_data(&samples)
            .map_err(|e| failed(path, e))?;
        writer.finish().map_err(|e| failed(path, e))
    })
}

/// What a map read back must be: of `size` (width, height) when given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MapCheck {
    /// The expected (width, height).
    pub size: Option<(usize, usize)>,
}

impl MapCheck {
    /// A map of a `width × height` photograph.
    pub fn of_size(width: usize, height: usize) -> MapCheck {
        MapCheck {
            size: Some((width, height)),
        }
    }

    fn header(&self, path: &Path, width: usize, height: usize) -> Result<()> {
        if let Some((w, h)) = self.size {
            if (w, h) != (width, height) {
                return Err(DmeError::input(
                    path,
                    format!("the map is {width}×{height} but the photograph is {w}×{h}"),
                ));
            }
        }
        ReadOptions::default().check_pixels(path, width as u64, height as u64)
    }
}

/// Read a defocus map (`.exr`, 16-bit `.png`, float `.npy`) and check that it is one (see the
/// module doc).
pub fn read_map(path: &Path, check: MapCheck) -> Result<Plane> {
    let format = MapFormat::from_path(path)
        .map_err(|_| DmeError::input(path, "unknown map extension (.exr, .png, .npy)"))?;
    let map = match format {
        MapFormat::Exr => read_exr_checked(path, check)?,
        MapFormat::Npy => read_npy(path, check)?,
        MapFormat::Png16 => read_png_map(path, check)?,
    };
    // A dme map says what its values measure: radii are what every command works with.
    let map = match read_map_metadata(path)? {
        Some(meta) => {
            if (meta.width, meta.height) != (map.width, map.height) {
                return Err(DmeError::input(
                    path,
                    format!(
                        "its metadata says {}×{} but it holds {}×{} values",
                        meta.width, meta.height, map.width, map.height
                    ),
                ));
            }
            if meta.units == Units::Confidence {
                return Err(DmeError::input(
                    path,
                    "holds a confidence in [0, 1] (dme estimate --confidence), not a defocus map",
                ));
            }
            map.map(|v| meta.units.to_radius(v))
        }
        None => map,
    };
    check_radii(path, &map)?;
    Ok(map)
}

/// Read a confidence written by `dme estimate --confidence` (same formats as a map), checked:
/// its metadata, when it has some, says it is a confidence, and every value is in [0, 1].
pub fn read_confidence(path: &Path, check: MapCheck) -> Result<Plane> {
    let format = MapFormat::from_path(path)
        .map_err(|_| DmeError::input(path, "unknown extension (.exr, .png, .npy)"))?;
    let plane = match format {
        MapFormat::Exr => read_exr_checked(path, check)?,
        MapFormat::Npy => read_npy(path, check)?,
        MapFormat::Png16 => read_png_map(path, check)?,
    };
    if let Some(meta) = read_map_metadata(path)? {
        if meta.units != Units::Confidence {
            return Err(DmeError::input(
                path,
                format!("holds a map of {}, not a confidence", meta.units),
            ));
        }
    }
    if let Some(i) = plane
        .data
        .iter()
        .position(|v| !(v.is_finite() && (0.0..=1.0).contains(v)))
    {
        return Err(DmeError::input(
            path,
            format!(
                "value {} at pixel ({}, {}) is not a confidence in [0, 1]",
                plane.data[i],
                i % plane.width,
                i / plane.width
            ),
        ));
    }
    Ok(plane)
}

/// Refuse a map holding a value that is not a radius, naming the first such pixel.
pub fn check_radii(path: &Path, map: &Plane) -> Result<()> {
    // PNG and half-float EXR store 0.5 to within their resolution.
    let lo = MIN_MAP_RADIUS - 1e-3;
    let bad = map
        .data
        .iter()
        .position(|v| !(v.is_finite() && (lo..=MAX_MAP_RADIUS).contains(v)));
    match bad {
        Some(i) => Err(DmeError::input(
            path,
            format!(
                "value {} at pixel ({}, {}) is not a radius (a map holds finite radii in \
                 [{MIN_MAP_RADIUS}, {MAX_MAP_RADIUS}] px)",
                map.data[i],
                i % map.width,
                i / map.width
            ),
        )),
        None => Ok(()),
    }
}

/// The map's EXR channel: `Y`, or the only one.
fn exr_channel<T>(path: &Path, names: impl Iterator<Item = (String, T)>) -> Result<T> {
    let all: Vec<(String, T)> = names.collect();
    let count = all.len();
    let mut all = all.into_iter();
    let mut only = None;
    for (name, item) in all.by_ref() {
        if name == "Y" {
            return Ok(item);
        }
        only = Some(item);
    }
    match (count, only) {
        (1, Some(item)) => Ok(item),
        _ => Err(DmeError::input(
            path,
            format!("EXR has {count} channels and none is 'Y': not a defocus map"),
        )),
    }
}

fn read_exr_checked(path: &Path, check: MapCheck) -> Result<Plane> {
    use exr::prelude::*;
    let bytes = read_bounded(path, 4 << 30, "map", |head| {
        if head.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
            Ok(())
        } else {
            Err("not an EXR file".into())
        }
    })?;
    let meta = exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(&bytes), false)
        .map_err(|e| {
            DmeError::input(path, format!("cannot read EXR header: {e}")).with_source(e)
        })?;
    let header = meta
        .headers
        .first()
        .ok_or_else(|| DmeError::input(path, "EXR has no layer"))?;
    let size = header.layer_size;
    check.header(path, size.width(), size.height())?;
    let channels = &header.channels.list;
    let chosen = exr_channel(
        path,
        channels.iter().map(|c| (c.name.to_string(), c.sample_type)),
    )?;
    if chosen == SampleType::U32 {
        return Err(DmeError::input(
            path,
            "EXR channel holds integers, not radii (a map is float)",
        ));
    }
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(&bytes))
        .map_err(|e| DmeError::input(path, format!("cannot read EXR: {e}")).with_source(e))?;
    let size = image.layer_data.size;
    let chans = &image.layer_data.channel_data.list;
    let chan = exr_channel(path, chans.iter().map(|c| (c.name.to_string(), c)))?;
    let data: Vec<f32> = chan.sample_data.values_as_f32().collect();
    Ok(Plane::from_vec(size.width(), size.height(), data))
}

/// Read the `Y` channel (or the only channel) of an EXR file: a ground-truth or estimated
/// map, checked like [`read_map`].
pub fn read_exr(path: &Path, check: MapCheck) -> Result<Plane> {
    let map = read_exr_checked(path, check)?;
    check_radii(path, &map)?;
    Ok(map)
}

/// The shape of a 2-D little-endian float32 `.npy` and where its data starts, from its header.
fn npy_header(path: &Path, bytes: &[u8]) -> Result<(usize, usize, usize)> {
    let bad = |why: &str| DmeError::input(path, format!("not a 2-D float32 .npy: {why}"));
    if !bytes.starts_with(b"\x93NUMPY") || bytes.len() < 10 {
        return Err(bad("no .npy magic"));
    }
    let (len, start): (usize, usize) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Err(bad("unknown format version")),
    };
    let text = bytes
        .get(start..start.saturating_add(len))
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| bad("header cut short"))?;
    let compact: String = text.chars().filter(|c| !c.is_whitespace()).collect();
    if !compact.contains("'descr':'<f4'") {
        return Err(bad("its dtype is not little-endian float32 ('<f4')"));
    }
    if compact.contains("'fortran_order':True") {
        return Err(bad("Fortran order"));
    }
    let shape = compact
        .split("'shape':(")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad("no shape"))?;
    let dims: Vec<usize> = shape
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad("unreadable shape"))?;
    match dims[..] {
        [h, w] => Ok((w, h, start + len)),
        _ => Err(bad(&format!("{} dimensions", dims.len()))),
    }
}

fn read_npy(path: &Path, check: MapCheck) -> Result<Plane> {
    let max = ReadOptions::default().max_pixels * 4 + (1 << 16);
    let bytes = read_bounded(path, max, "map", |head| {
        if head.starts_with(b"\x93NUMPY") {
            Ok(())
        } else {
            Err("not a .npy file".into())
        }
    })?;
    let (w, h, data_start) = npy_header(path, &bytes)?;
    check.header(path, w, h)?;
    let need = w
        .checked_mul(h)
        .and_then(|n| n.checked_mul(4))
        .ok_or_else(|| DmeError::input(path, "shape overflows"))?;
    let data = bytes
        .get(data_start..)
        .filter(|d| d.len() == need)
        .ok_or_else(|| {
            DmeError::input(
                path,
                format!(
                    "holds {} bytes of data where its shape {h}×{w} needs {need}",
                    bytes.len().saturating_sub(data_start)
                ),
            )
        })?;
    let values = data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(Plane::from_vec(w, h, values))
}

fn read_png_map(path: &Path, check: MapCheck) -> Result<Plane> {
    use image::ImageDecoder;
    let bytes = read_bounded(path, ReadOptions::default().max_image_bytes(), "map", |h| {
        if h.starts_with(b"\x89PNG") {
            Ok(())
        } else {
            Err("not a PNG file".into())
        }
    })?;
    let decoder = image::codecs::png::PngDecoder::new(std::io::Cursor::new(&bytes))
        .map_err(|e| DmeError::input(path, format!("cannot decode PNG: {e}")).with_source(e))?;
    let (w, h) = decoder.dimensions();
    check.header(path, w as usize, h as usize)?;
    match decoder.color_type() {
        image::ColorType::L16 => {}
        image::ColorType::L8 | image::ColorType::La8 => {
            return Err(DmeError::input(
                path,
                "an 8-bit PNG cannot hold a defocus map (a PNG map is 16-bit grey, radius × 1000)",
            ))
        }
        _ => {
            return Err(DmeError::input(
                path,
                "a colour image, not a defocus map (a PNG map is 16-bit grey, radius × 1000)",
            ))
        }
    }
    let img = image::DynamicImage::from_decoder(decoder)
        .map_err(|e| DmeError::input(path, format!("cannot decode PNG: {e}")).with_source(e))?;
    let l = img.into_luma16();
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
            let back = read_map(&p, MapCheck::of_size(13, 7)).unwrap();
            assert!(back.same_size(&map));
            let tol = if ext == "png" { 1e-3 } else { 0.0 };
            for (a, b) in back.data.iter().zip(&map.data) {
                assert!((a - b).abs() <= tol, "{ext}: {a} vs {b}");
            }
            let err = read_map(&p, MapCheck::of_size(14, 7)).unwrap_err();
            assert!(err.to_string().contains("13×7"), "{err}");
        }
        // Nothing but the three outputs is left in the folder, and they are readable.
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
    fn metadata_and_units_round_trip_in_every_format() {
        let dir = tempfile::tempdir().unwrap();
        let map = Plane::from_fn(21, 9, |x, y| 0.5 + 0.3 * (x + y) as f32);
        for units in [Units::Radius, Units::Sigma, Units::Diameter] {
            let meta = MapMetadata {
                units,
                method: "full".into(),
                source: Some("photo café.jpg".into()),
                dme_version: "test".into(),
                width: 21,
                height: 9,
                ..MapMetadata::default()
            };
            for ext in ["exr", "png", "npy"] {
                let p = dir.path().join(format!("m-{units}.{ext}"));
                write_map_with(&p, &map, &meta).unwrap();
                assert_eq!(
                    read_map_metadata(&p).unwrap().as_ref(),
                    Some(&meta),
                    "{ext}"
                );
                let back = read_map(&p, MapCheck::of_size(21, 9)).unwrap();
                // PNG stores 1/1000 px; σ → r goes through the table's interpolation.
                let tol = if ext == "png" { 3e-3 } else { 1e-4 };
                for (a, b) in back.data.iter().zip(&map.data) {
                    assert!((a - b).abs() <= tol, "{units} {ext}: {a} vs {b}");
                }
            }
        }
        // A map written without metadata reads as radii.
        let p = dir.path().join("plain.exr");
        write_map(&p, &map).unwrap();
        assert_eq!(read_map_metadata(&p).unwrap(), None);
    }

    #[test]
    fn sigma_follows_the_table_and_beyond_it_half_the_radius() {
        assert!((Units::Sigma.from_radius(2.0) - 1.125).abs() < 1e-6);
        assert!((Units::Sigma.from_radius(0.5) - 0.3).abs() < 1e-6);
        let s = Units::Sigma.from_radius(20.0);
        assert!((s - (3.275 + 7.0)).abs() < 1e-4, "{s}");
        for r in [0.5f32, 1.3, 4.4, 6.0, 17.0, 48.0] {
            let back = Units::Sigma.to_radius(Units::Sigma.from_radius(r));
            assert!((back - r).abs() < 1e-4, "{r}: {back}");
        }
    }

    #[test]
    fn values_that_are_not_radii_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        for bad in [f32::NAN, f32::INFINITY, -1.0, 1e9, 0.2] {
            let p = dir.path().join("m.exr");
            write_map(
                &p,
                &Plane::from_fn(9, 9, |x, _| if x == 4 { bad } else { 1.0 }),
            )
            .unwrap();
            let err = read_map(&p, MapCheck::default()).unwrap_err().to_string();
            assert!(
                err.contains("(4, 0)") && err.contains("not a radius"),
                "{err}"
            );
        }
    }

    #[test]
    fn a_lying_npy_header_is_refused_before_allocating() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.npy");
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (99999, 99999), }";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend((header.len() as u16).to_le_bytes());
        bytes.extend(header.as_bytes());
        std::fs::write(&p, &bytes).unwrap();
        let err = read_map(&p, MapCheck::default()).unwrap_err().to_string();
        assert!(err.contains("MP") || err.contains("bytes"), "{err}");
        let err = read_map(&p, MapCheck::of_size(10, 10))
            .unwrap_err()
            .to_string();
        assert!(err.contains("99999×99999"), "{err}");
    }

    #[test]
    fn unknown_extension_is_refused() {
        let err = write_map(Path::new("out.jpg"), &Plane::new(2, 2)).unwrap_err();
        assert!(err.to_string().contains("unknown extension"));
    }
}

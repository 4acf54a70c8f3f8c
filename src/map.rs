//! The pipeline's output: a defocus map, with its units and the files it is written to.

use std::path::Path;

use crate::error::Result;
use crate::imageio::{self, MapCheck, MapMetadata, Units};
use crate::pipeline::Method;
use crate::plane::Plane;

/// A defocus map: for every pixel of a photograph, the radius in pixels of the disk PSF (the
/// circle of confusion) that blurred it there; 0.5 px means in focus (docs/DESIGN.md
/// "Units").
///
/// Unlike a luminance [`Plane`], its values are lengths: [`DefocusMap::in_units`] gives them
/// as σ of the equivalent Gaussian or as diameters, and [`DefocusMap::write`] stores them in
/// the formats `dme estimate` writes, with the metadata that says what they are.
#[derive(Clone, Debug, PartialEq)]
pub struct DefocusMap {
    radii: Plane,
}

impl DefocusMap {
    /// A map of the given per-pixel radii, in pixels.
    pub fn from_radii(radii: Plane) -> DefocusMap {
        DefocusMap { radii }
    }

    /// Width in pixels (the photograph's).
    pub fn width(&self) -> usize {
        self.radii.width
    }

    /// Height in pixels (the photograph's).
    pub fn height(&self) -> usize {
        self.radii.height
    }

    /// The radius at pixel (x, y), in pixels.
    pub fn radius(&self, x: usize, y: usize) -> f32 {
        self.radii.get(x, y)
    }

    /// The radii, row-major, in pixels.
    pub fn radii(&self) -> &Plane {
        &self.radii
    }

    /// The radii, row-major, in pixels, taking the map apart.
    pub fn into_radii(self) -> Plane {
        self.radii
    }

    /// What the values measure: always [`Units::Radius`], in pixels of the photograph.
    pub fn units(&self) -> Units {
        Units::Radius
    }

    /// The smallest and largest radius of the map.
    pub fn range(&self) -> (f32, f32) {
        self.radii.min_max()
    }

    /// The map's values converted to `units` (radius, σ of the equivalent Gaussian, or
    /// diameter, in pixels).
    pub fn in_units(&self, units: Units) -> Plane {
        self.radii.map(|r| units.from_radius(r))
    }

    /// The metadata a map estimated by `method` carries in its file: units, method, size and
    /// dme's version (add the source photograph and the model when known).
    pub fn metadata(&self, method: Method) -> MapMetadata {
        MapMetadata {
            units: Units::Radius,
            method: method.name().to_string(),
            dme_version: env!("CARGO_PKG_VERSION").to_string(),
            width: self.width(),
            height: self.height(),
            ..MapMetadata::default()
        }
    }

    /// Write the map in the format named by the extension of `path`: `.exr` (float channel
    /// `Y`), `.png` (16-bit, radius × 1000) or `.npy` (float32), as radii, without metadata.
    pub fn write(&self, path: &Path) -> Result<()> {
        imageio::write_map(path, &self.radii)
    }

    /// [`DefocusMap::write`] with `meta` stored in the file; its `units` converts the values.
    pub fn write_with(&self, path: &Path, meta: &MapMetadata) -> Result<()> {
        imageio::write_map_with(path, &self.radii, meta)
    }

    /// Read a map back (`.exr`, 16-bit `.png`, `.npy`), checked as a map: one channel, every
    /// value a finite radius in range.
    pub fn read(path: &Path) -> Result<DefocusMap> {
        imageio::read_map(path, MapCheck::default()).map(DefocusMap::from_radii)
    }
}

impl From<DefocusMap> for Plane {
    fn from(map: DefocusMap) -> Plane {
        map.radii
    }
}

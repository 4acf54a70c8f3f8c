//! Regression Tree Field (SPEC §5). (Stub: filled in by the RTF work.)

use crate::error::{DmeError, Result};
use crate::plane::Plane;
use crate::timings::Timings;

/// A trained, stacked RTF with the configuration of every stage it needs.
#[derive(Clone, Debug)]
pub struct Model {}

impl Model {
    /// Run the model's whole pipeline (its own feature and basis settings) on an image.
    pub fn estimate(&self, _image: &Plane, _timings: &mut Timings) -> Result<Plane> {
        Err(DmeError::Other("the RTF is not implemented yet".into()))
    }
}

//! Regression Tree Field (SPEC §5). (Stub: filled in by the RTF work.)

use std::path::Path;

use crate::error::{DmeError, Result};
use crate::plane::Plane;
use crate::timings::Timings;

/// A trained, stacked RTF with the configuration of every stage it needs.
#[derive(Clone, Debug)]
pub struct Model {}

impl Model {
    /// Read a model file; a corrupt, truncated or other-version file is a clear error.
    pub fn load(path: &Path) -> Result<Model> {
        Err(DmeError::model(path, "RTF models are not supported yet"))
    }

    /// The model shipped inside the binary: the full method's (`with_basis`) or RTF_K's.
    pub fn embedded(_with_basis: bool) -> Option<Model> {
        None
    }

    /// Run the model's whole pipeline (its own feature and basis settings) on an image.
    pub fn estimate(&self, _image: &Plane, _timings: &mut Timings) -> Result<Plane> {
        Err(DmeError::Other("the RTF is not implemented yet".into()))
    }
}

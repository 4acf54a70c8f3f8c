//! Edge-based defocus estimators (SPEC §4): Zhuo & Sim, variance ratio, structure-guided, and
//! the shared matting-Laplacian propagation. (Stub: filled in by the edge-estimators work.)

use serde::{Deserialize, Serialize};

use crate::plane::Plane;

#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct EdgeConfig {}

pub fn zhuo_sim(image: &Plane, _cfg: &EdgeConfig) -> Plane {
    Plane::filled(image.width, image.height, 0.5)
}

pub fn variance_ratio(image: &Plane, _cfg: &EdgeConfig) -> Plane {
    Plane::filled(image.width, image.height, 0.5)
}

pub fn structure_guided(image: &Plane, _cfg: &EdgeConfig) -> Plane {
    Plane::filled(image.width, image.height, 0.5)
}

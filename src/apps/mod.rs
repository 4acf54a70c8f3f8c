//! Applications of a defocus map (paper §5): non-blind spatially varying deblurring
//! ([`deblur`], over the blur operator of [`blur`]) and defocus blur detection ([`detect`]),
//! with their quality metrics ([`metrics`]).

pub mod blur;
pub mod deblur;
pub mod detect;
pub mod metrics;

pub use blur::SpatialBlur;
pub use deblur::{deblur_image, deblur_planes, DeblurConfig, DeblurStats};
pub use detect::{detection_mask, threshold, truth_mask_from_map};

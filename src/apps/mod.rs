//! Applications of a defocus map (paper §5): non-blind spatially varying deblurring
//! ([`deblur`], over the blur operator of [`crate::blur`]), defocus blur detection ([`detect`]),
//! blur magnification ([`magnify`]),
//! their metrics ([`metrics`]) and the precision–recall figure ([`plot`]). Their evaluation on
//! a dataset (Tables 9–12) is [`crate::eval::apps`].

pub mod deblur;
pub mod detect;
pub mod magnify;
pub mod metrics;
pub mod plot;

pub use crate::blur::SpatialBlur;
pub use deblur::{deblur_image, deblur_planes, deblur_planes_tiled, DeblurConfig, DeblurStats};
pub use detect::{detection_mask, threshold, truth_mask_from_map};
pub use magnify::{magnify_image, magnify_planes, MagnifyConfig};
pub use plot::write_pr_plot;

//! Applications of a defocus map (paper §5): non-blind spatially varying deblurring
//! ([`deblur`], over the blur operator of [`crate::blur`]), defocus blur detection ([`detect`]),
//! blur magnification ([`magnify`]),
//! their metrics ([`metrics`]), dataset evaluation ([`evaluation`], Tables 9–12) and the
//! precision–recall figure ([`plot`]).

pub mod deblur;
pub mod detect;
pub mod evaluation;
pub mod magnify;
pub mod metrics;
pub mod plot;

pub use crate::blur::SpatialBlur;
pub use deblur::{deblur_image, deblur_planes, deblur_planes_tiled, DeblurConfig, DeblurStats};
pub use detect::{detection_mask, threshold, truth_mask_from_map};
pub use evaluation::{
    deblur_evaluation, detect_evaluation, DeblurEvalOptions, DeblurReport, DetectEvalOptions,
    DetectReport, TruthMasks,
};
pub use magnify::{magnify_image, magnify_planes, MagnifyConfig};
pub use plot::write_pr_plot;

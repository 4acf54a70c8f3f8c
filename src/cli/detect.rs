//! `dme detect`: the defocus blur detection mask of a photograph (paper eq. 8).

use std::path::PathBuf;

use anyhow::bail;
use dme::Timings;

use super::deblur::{require_png, MapSource};

#[derive(clap::Args)]
#[command(
    after_long_help = "The mask is 255 where d > τ (blurred, the CUHK convention) and 0 \
elsewhere, τ = (1 − β)·d_min + β·d_max of the map.\n\nExamples:\n  dme detect photo.png -o mask.png\n  \
dme detect photo.png --map map.exr -o mask.png --beta 0.3"
)]
pub struct Args {
    #[command(flatten)]
    source: MapSource,
    /// Output mask (8-bit grey .png, 255 = blurred).
    #[arg(short, long)]
    output: PathBuf,
    /// Threshold position β in [0, 1] between the map's minimum and maximum.
    #[arg(long, default_value_t = dme::apps::detect::DEFAULT_BETA)]
    beta: f32,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    require_png(&args.output)?;
    if !(0.0..=1.0).contains(&args.beta) {
        bail!("--beta {} is outside [0, 1]", args.beta);
    }
    args.source.check_output(&args.output, "mask")?;
    let mut timings = Timings::default();
    let image = args.source.read.load(&args.source.input)?;
    let map = args.source.obtain_map(&image, &mut timings)?;
    let mask = dme::apps::detection_mask(&map, args.beta);
    dme::apps::detect::write_mask(&args.output, &mask)?;
    Ok(())
}

//! `dme magnify`: a photograph and its defocus map in, the photograph with its blur magnified out.

use std::path::PathBuf;

use anyhow::{bail, Context};
use dme::internals::apps::MagnifyConfig;
use dme::Timings;

use super::deblur::MapSource;

#[derive(clap::Args)]
#[command(
    after_long_help = "Re-blurs every pixel so that its blur becomes F times the radius of its \
defocus map: a disk of radius r·√(F² − 1) is added to a pixel of radius r, in linear light \
(the input's tone curve, see --input-transfer), with occlusion at depth edges, a larger radius \
being taken as farther away (a subject in focus in front of a blurred background). Pixels of \
radius up to --in-focus are left exactly as they are. The output format follows its \
extension: PNG or TIFF keep the input's bit depth (8 or 16) and alpha channel; JPEG (quality \
95) is 8-bit and refuses an input with alpha; every format keeps the input's ICC colour \
profile.\n\nExamples:\n  dme magnify photo.png -o dreamy.png                (estimates the map first)\n  \
dme magnify photo.png --map map.exr --factor 3 -o dreamy.png --timings"
)]
pub struct Args {
    #[command(flatten)]
    source: MapSource,
    /// Output image (.png, .tif/.tiff, .jpg/.jpeg).
    #[arg(short, long)]
    output: PathBuf,
    /// Magnification F of the blur radius, 1-8.
    #[arg(short, long, default_value_t = MagnifyConfig::default().factor)]
    factor: f32,
    /// Radii up to this (px) are in focus and left untouched, 0-6.
    #[arg(long, value_name = "PX", default_value_t = MagnifyConfig::default().in_focus)]
    in_focus: f32,
    /// Largest radius added to a pixel, px (larger ones are clamped), 1-64; bounds the work.
    #[arg(long, value_name = "PX", default_value_t = MagnifyConfig::default().max_added)]
    max_added: f32,
    /// Print the time of each stage to stderr.
    #[arg(long)]
    timings: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The output name and the settings are checked before the photograph is even read, the
    // output format against the photograph before its map is estimated.
    dme::internals::imageio::PhotoFormat::from_path(&args.output)?;
    let cfg = MagnifyConfig {
        factor: args.factor,
        in_focus: args.in_focus,
        max_added: args.max_added,
    };
    if let Err((field, rule)) = cfg.check() {
        bail!("--{} {rule}", field.replace('_', "-"));
    }
    args.source.check_output(&args.output, "magnified image")?;
    let mut timings = Timings::default();
    let input = &args.source.input;
    let image = timings.time("load", || args.source.read.load(input))?;
    dme::internals::imageio::check_writable(&args.output, &image)?;
    let map = args.source.obtain_map(&image, &mut timings)?;
    let transfer = image.transfer_as(&args.source.read.input_transfer);
    let out = timings
        .time("magnify", || {
            dme::internals::apps::magnify_image(&image, &map, transfer.as_ref(), &cfg)
        })
        .with_context(|| format!("{}", input.display()))?;
    timings.time("write", || {
        dme::internals::imageio::write_image(&args.output, &out)
    })?;
    if args.timings {
        eprint!("{}:\n{}", input.display(), timings.report());
    }
    Ok(())
}

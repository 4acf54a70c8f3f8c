//! `dme detect`: the defocus blur detection mask of a photograph (paper eq. 8).

use std::path::PathBuf;

use anyhow::bail;
use dme::Timings;

use super::deblur::{require_png, MapSource};

#[derive(clap::Args)]
#[command(
    after_long_help = "The mask is 255 where the radius d > τ (blurred, the CUHK convention) and \
0 elsewhere. The rule sets τ: radius (a fixed radius in px, the default: the rule closest to each \
image's best threshold on the most sets with ground truth, docs/RESULTS.md §3), otsu (the map's own two-class split), or beta (the \
paper's τ = (1 − β)·d_min + β·d_max, which splits even an all-sharp photograph in two).\n\n\
Examples:\n  dme detect fixtures/coffee.png -o mask.png\n  \
dme detect photo.png --map map.exr -o mask.png --rule otsu\n  \
dme detect photo.png -o mask.png --rule beta --beta 0.2      (the paper's Table 11)"
)]
pub struct Args {
    #[command(flatten)]
    source: MapSource,
    /// Output mask (8-bit grey .png, 255 = blurred).
    #[arg(short, long)]
    output: PathBuf,
    /// How τ is chosen: radius, otsu or beta.
    #[arg(long, default_value = "radius")]
    rule: RuleName,
    /// With --rule radius: τ in pixels.
    #[arg(long, value_name = "PX", default_value_t = dme::internals::apps::detect::DEFAULT_RADIUS)]
    radius: f32,
    /// With --rule beta: τ's position β in [0, 1] between the map's minimum and maximum.
    #[arg(long, default_value_t = dme::internals::apps::detect::DEFAULT_BETA)]
    beta: f32,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum RuleName {
    Radius,
    Otsu,
    Beta,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    require_png(&args.output)?;
    if !(0.0..=1.0).contains(&args.beta) {
        bail!("--beta {} is outside [0, 1]", args.beta);
    }
    if !(0.5..=dme::internals::imageio::MAX_MAP_RADIUS).contains(&args.radius) {
        bail!(
            "--radius {} is outside [0.5, {}] px",
            args.radius,
            dme::internals::imageio::MAX_MAP_RADIUS
        );
    }
    let rule = match args.rule {
        RuleName::Radius => dme::internals::apps::detect::Rule::Radius(args.radius),
        RuleName::Otsu => dme::internals::apps::detect::Rule::Otsu,
        RuleName::Beta => dme::internals::apps::detect::Rule::Beta(args.beta),
    };
    args.source.check_output(&args.output, "mask")?;
    let mut timings = Timings::default();
    let image = args.source.read.load(&args.source.input)?;
    let map = args.source.obtain_map(&image, &mut timings)?;
    let mask = dme::internals::apps::detect::mask_by_rule(&map, &rule);
    dme::internals::apps::detect::write_mask(&args.output, &mask)?;
    Ok(())
}

//! `dme deblur`: a photograph and its defocus map in, the deblurred photograph out.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dme::internals::apps::DeblurConfig;
use dme::{EstimateOptions, Method, Plane, Timings};

#[derive(clap::Args)]
#[command(
    after_long_help = "Solves min_x ‖Bx − y‖² + λ(‖D_h x‖_α^α + ‖D_v x‖_α^α) with B the \
per-pixel disk blur of the map (IRLS + CG). The output format follows its extension: PNG or \
TIFF keep the input's bit depth (8 or 16) and alpha channel; JPEG (quality 95) is 8-bit and \
refuses an input with alpha; every format keeps the input's ICC colour profile.\n\nExamples:\n  dme deblur photo.png -o sharp.png                 (estimates the map first)\n  \
dme deblur photo.png --map map.exr -o sharp.png --timings\n  \
dme deblur photo.jpg -o sharp.jpg"
)]
pub struct Args {
    #[command(flatten)]
    source: MapSource,
    /// Output image (.png, .tif/.tiff, .jpg/.jpeg).
    #[arg(short, long)]
    output: PathBuf,
    /// Weight λ of the gradient prior.
    #[arg(long, default_value_t = DeblurConfig::default().lambda)]
    lambda: f32,
    /// Exponent α of the hyper-Laplacian prior.
    #[arg(long, default_value_t = DeblurConfig::default().alpha)]
    alpha: f32,
    /// IRLS passes.
    #[arg(long, default_value_t = DeblurConfig::default().irls_passes)]
    passes: usize,
    /// CG stops at this residual relative to ‖Bᵀy‖ (or after --cg-iterations).
    #[arg(long, default_value_t = DeblurConfig::default().cg_tolerance)]
    cg_tolerance: f32,
    /// CG iterations per IRLS pass at most.
    #[arg(long, default_value_t = DeblurConfig::default().cg_max_iterations)]
    cg_iterations: usize,
    /// Build the blur from the map's minimum over a (2K+1)² window: a radius overestimated near
    /// a depth edge rings, one underestimated leaves a little blur (0 = the map as given).
    #[arg(long, value_name = "K", default_value_t = DeblurConfig::default().map_erosion)]
    erosion: usize,
    /// B uses √(r² − C²) for radius r: a map estimated from a photograph reads its in-focus
    /// parts as blurred by about this much, which deconvolving would only sharpen into halos
    /// (0 = the radii as given, e.g. for a map known to be exact).
    #[arg(long, value_name = "C", default_value_t = DeblurConfig::default().in_focus_blur)]
    in_focus_blur: f32,
    /// Print the time of each stage (and CG iterations) to stderr.
    #[arg(long)]
    timings: bool,
}

/// The photograph, and where its map comes from: `--map`, or an estimate (shared with
/// `dme detect` and `dme magnify`).
#[derive(clap::Args)]
pub struct MapSource {
    /// Input photograph: PNG, JPEG or TIFF; 8/16-bit; grey, RGB or RGBA.
    pub input: PathBuf,
    /// Defocus map of the photograph (.exr, .png radius × 1000, .npy); default: estimate it.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Method that estimates the map when --map is not given: full, rtf, ml, ml1, zhuo-sim,
    /// variance-ratio, structure [default: as `dme estimate`].
    #[arg(short, long)]
    method: Option<Method>,
    /// Model file for the rtf/full methods (default: the model shipped inside dme).
    #[arg(long)]
    model: Option<PathBuf>,
    #[command(flatten)]
    pub read: super::ReadArgs,
    #[command(flatten)]
    pub pyramid: super::PyramidArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The output name and the settings are checked before the photograph is even read, the
    // output format against the photograph before its map is estimated.
    dme::internals::imageio::PhotoFormat::from_path(&args.output)?;
    let cfg = DeblurConfig {
        lambda: args.lambda,
        alpha: args.alpha,
        irls_passes: args.passes,
        cg_tolerance: args.cg_tolerance,
        cg_max_iterations: args.cg_iterations,
        map_erosion: args.erosion,
        in_focus_blur: args.in_focus_blur,
        ..DeblurConfig::default()
    };
    check_deblur_flags(&cfg, "")?;
    args.source.check_output(&args.output, "deblurred image")?;
    let mut timings = Timings::default();
    let input = &args.source.input;
    let image = timings.time("load", || args.source.read.load(input))?;
    dme::internals::imageio::check_writable(&args.output, &image)?;
    let map = args.source.obtain_map(&image, &mut timings)?;
    let (sharp, stats) = timings
        .time("deblur", || {
            dme::internals::apps::deblur_image(&image, &map, &cfg)
        })
        .with_context(|| format!("{}", input.display()))?;
    timings.time("write", || {
        dme::internals::imageio::write_image(&args.output, &sharp)
    })?;
    if args.timings {
        eprintln!(
            "{}:\n{}CG iterations per IRLS pass: {:?}",
            input.display(),
            timings.report(),
            stats.cg_iterations
        );
    }
    Ok(())
}

/// The deblurring settings, refused with the name of the flag that set the first bad one
/// (`prefix` is "deblur-" for `dme eval`'s flags).
pub(super) fn check_deblur_flags(cfg: &DeblurConfig, prefix: &str) -> anyhow::Result<()> {
    if let Err((field, rule)) = cfg.check() {
        let flag = match (field, prefix) {
            ("irls_passes", _) => "passes",
            ("cg_max_iterations", "") => "cg-iterations",
            ("map_erosion", _) => "erosion",
            ("in_focus_blur", _) => "in-focus-blur",
            ("cg_tolerance", _) => "cg-tolerance",
            (f, _) => f,
        };
        bail!("--{prefix}{flag} {rule}");
    }
    Ok(())
}

pub(super) fn require_png(path: &Path) -> anyhow::Result<()> {
    if dme::internals::imageio::lowercase_extension(path).as_deref() != Some("png") {
        bail!(
            "{}: the output is written as PNG: use a .png name",
            path.display()
        );
    }
    Ok(())
}

impl MapSource {
    /// Refuse `output` if it is the photograph, the map or the model.
    pub(super) fn check_output(&self, output: &Path, role: &str) -> anyhow::Result<()> {
        let mut guard = dme::internals::imageio::Protected::new();
        guard.input(&self.input, "input photograph");
        if let Some(m) = &self.map {
            guard.input(m, "map");
        }
        if let Some(m) = &self.model {
            guard.input(m, "model");
        }
        dme::internals::imageio::check_output_path(output)?;
        guard.check_output(output, role)?;
        if self.map.is_some() && (self.method.is_some() || self.model.is_some()) {
            bail!("--map gives the map: --method and --model are for estimating one instead");
        }
        Ok(())
    }

    /// The map from `--map` (checked as a map of the image's size, from its header before
    /// its pixels) or estimated with the chosen method.
    pub(super) fn obtain_map(
        &self,
        image: &dme::internals::imageio::ColorImage,
        timings: &mut Timings,
    ) -> anyhow::Result<Plane> {
        let input = &self.input;
        if let Some(path) = &self.map {
            let check = dme::internals::imageio::MapCheck::of_size(image.width(), image.height());
            return Ok(timings.time("load map", || {
                dme::internals::imageio::read_map(path, check)
            })?);
        }
        let method = self.method.unwrap_or_else(super::estimate::default_method);
        let model = super::estimate::load_model(method, self.model.as_deref())?;
        let luminance = self.read.luminance(image);
        let options = EstimateOptions {
            quantisation: image.quantisation(&self.read.input_transfer),
            pyramid: self.pyramid.options(),
            ..EstimateOptions::default()
        };
        let map = dme::estimate(&luminance, method, &options, model.as_ref(), timings)
            .with_context(|| format!("{}", input.display()))?;
        Ok(map.into_radii())
    }
}

//! `dme estimate`: photograph(s) in, defocus map(s) out.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dme::{EstimateOptions, Method, Timings};

#[derive(clap::Args)]
#[command(
    after_long_help = "Output format by the extension of -o: .exr (float, channel Y), \
.png (16-bit grey, value = radius × 1000), .npy (float32).\n\nExamples:\n  \
dme estimate photo.png -o map.exr\n  dme estimate photo.jpg -o map.png --preview preview.png --timings\n  \
dme estimate a.png b.png c.png -o maps/        (batch: maps/a.exr, maps/b.exr, …)"
)]
pub struct Args {
    /// Input photograph(s): PNG, JPEG or TIFF; 8/16-bit; grey, RGB or RGBA.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output map (.exr, .png, .npy), or a directory when several inputs are given.
    #[arg(short, long)]
    output: PathBuf,
    /// Method: rtf (L2oris+RTF_K), full (L2oris+RTF_K+Basis), ml (ML_2oris), ml1 (ML_1ori),
    /// zhuo-sim, variance-ratio, structure [default: full, the best measured shipped model].
    #[arg(short, long)]
    method: Option<Method>,
    /// Model file for the rtf/full methods (default: the model shipped inside dme).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Also write a colour-mapped picture of the map, with a legend.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Print the time of each stage to stderr.
    #[arg(long)]
    timings: bool,
    /// Output extension in batch mode (exr, png, npy).
    #[arg(long, default_value = "exr")]
    format: String,
    #[command(flatten)]
    likelihood: super::LikelihoodArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = args.likelihood.options();
    let method = args.method.unwrap_or_else(default_method);
    let model = load_model(method, args.model.as_deref())?;
    let batch = args.inputs.len() > 1 || args.output.is_dir();
    if !batch {
        return estimate_one(
            &args.inputs[0],
            &args.output,
            args.preview.as_deref(),
            method,
            &args,
            &options,
            model.as_ref(),
        );
    }
    if args.preview.is_some() {
        bail!("--preview takes one input, not a batch");
    }
    if !args.output.is_dir() {
        bail!(
            "{}: with several inputs, -o must be an existing directory",
            args.output.display()
        );
    }
    let mut failed = 0;
    for input in &args.inputs {
        let stem = input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "map".into());
        let out = args.output.join(format!("{stem}.{}", args.format));
        match estimate_one(input, &out, None, method, &args, &options, model.as_ref()) {
            Ok(()) => eprintln!("{} → {}", input.display(), out.display()),
            Err(e) => {
                failed += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    eprintln!(
        "{} of {} images done, {failed} failed",
        args.inputs.len() - failed,
        args.inputs.len()
    );
    if failed > 0 {
        bail!("{failed} of {} inputs failed", args.inputs.len());
    }
    Ok(())
}

/// The default method: the full method (L2oris+RTF_K+Basis) with the shipped model, else
/// RTF_K, else ML_2oris. The shipped full model measured lower MSE than RTF_K on the
/// synthetic test split (0.230 vs 0.262) and the realistic RGB-D set (0.769 vs 0.904; README);
/// `--method rtf` is about three times as fast (no edge maps).
pub fn default_method() -> Method {
    if dme::rtf::Model::embedded(true).is_some() {
        Method::Full
    } else if dme::rtf::Model::embedded(false).is_some() {
        Method::Rtf
    } else {
        Method::Ml
    }
}

fn load_model(method: Method, path: Option<&Path>) -> anyhow::Result<Option<dme::rtf::Model>> {
    if !method.needs_model() {
        if let Some(p) = path {
            bail!(
                "{}: --model is only used by the rtf and full methods, not '{method}'",
                p.display()
            );
        }
        return Ok(None);
    }
    if let Some(p) = path {
        return Ok(Some(dme::rtf::Model::load(p)?));
    }
    match dme::rtf::Model::embedded(method == Method::Full) {
        Some(m) => Ok(Some(m)),
        None => bail!(
            "method '{method}' needs a model: this build ships none, give one with --model FILE"
        ),
    }
}

fn estimate_one(
    input: &Path,
    output: &Path,
    preview: Option<&Path>,
    method: Method,
    args: &Args,
    options: &EstimateOptions,
    model: Option<&dme::rtf::Model>,
) -> anyhow::Result<()> {
    // Check the output before the work, so a bad path fails fast.
    dme::imageio::MapFormat::from_path(output)?;
    if let Some(p) = preview {
        if dme::imageio::lowercase_extension(p).as_deref() != Some("png") {
            bail!(
                "{}: the preview is written as PNG: use a .png name",
                p.display()
            );
        }
    }
    let start = std::time::Instant::now();
    let mut timings = Timings::default();
    let image = timings.time("load", || dme::imageio::load_luminance(input))?;
    let map = dme::estimate(&image, method, options, model, &mut timings)
        .with_context(|| format!("{}", input.display()))?;
    timings.time("write", || dme::imageio::write_map(output, &map))?;
    if let Some(p) = preview {
        timings.time("preview", || dme::preview::write_preview(p, &map))?;
    }
    if args.timings {
        eprintln!(
            "{}:\n{}",
            input.display(),
            timings.report_with_total(start.elapsed())
        );
    }
    Ok(())
}

//! `dme estimate`: photograph(s) in, defocus map(s) out.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dme::imageio::{MapFormat, Protected};
use dme::{EstimateOptions, Method, Timings};

#[derive(clap::Args)]
#[command(
    after_long_help = "Output format by the extension of -o: .exr (float, channel Y), \
.png (16-bit grey, value = radius × 1000), .npy (float32). No output may be one of the inputs; \
with several inputs, -o is a folder and each map keeps its photograph's path relative to their \
common folder.\n\nExamples:\n  \
dme estimate fixtures/coffee.png -o map.exr\n  \
dme estimate photo.jpg -o map.png --preview preview.png --timings\n  \
dme estimate a.png b.png c.png -o maps/        (batch: maps/a.exr, maps/b.exr, …)"
)]
pub struct Args {
    /// Input photograph(s): PNG, JPEG or TIFF; 8/16-bit; grey, RGB or RGBA.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output map (.exr, .png, .npy), or an existing folder when several inputs are given.
    #[arg(short, long)]
    output: PathBuf,
    /// Method: rtf (L2oris+RTF_K), full (L2oris+RTF_K+Basis), ml (ML_2oris), ml1 (ML_1ori),
    /// zhuo-sim, variance-ratio, structure [default: full, the best measured shipped model].
    #[arg(short, long)]
    method: Option<Method>,
    /// Model file for the rtf/full methods (default: the model shipped inside dme).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Also write a colour-mapped picture of the map, with a legend (.png; one input only).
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
    #[command(flatten)]
    read: super::ReadArgs,
}

/// One photograph's job: where its map (and preview) go.
struct Job {
    input: PathBuf,
    output: PathBuf,
    preview: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = args.likelihood.options();
    let method = args.method.unwrap_or_else(default_method);
    let batch = args.inputs.len() > 1 || args.output.is_dir();
    let jobs = plan(&args, batch)?;
    let model = load_model(method, args.model.as_deref())?;
    if !batch {
        return estimate_one(&jobs[0], method, &args, &options, model.as_ref());
    }
    let mut failed = 0;
    for job in &jobs {
        match estimate_one(job, method, &args, &options, model.as_ref()) {
            Ok(()) => eprintln!("{} → {}", job.input.display(), job.output.display()),
            Err(e) => {
                failed += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    eprintln!(
        "{} of {} images done, {failed} failed",
        jobs.len() - failed,
        jobs.len()
    );
    if failed > 0 {
        bail!("{failed} of {} inputs failed", jobs.len());
    }
    Ok(())
}

/// Every output of the run, checked before any work: formats, folders, and that none is an
/// input, the model, or another output.
fn plan(args: &Args, batch: bool) -> anyhow::Result<Vec<Job>> {
    let mut guard = Protected::new();
    for input in &args.inputs {
        guard.input(input, "input photograph");
    }
    if let Some(m) = &args.model {
        guard.input(m, "model");
    }
    let jobs: Vec<Job> = if batch {
        if args.preview.is_some() {
            bail!("--preview takes one input, not a batch");
        }
        if !args.output.is_dir() {
            bail!(
                "{}: with several inputs, -o must be an existing folder",
                args.output.display()
            );
        }
        if !matches!(args.format.as_str(), "exr" | "png" | "npy") {
            bail!("--format {}: use exr, png or npy", args.format);
        }
        let outputs = dme::batch::output_paths(&args.inputs, &args.output, &args.format);
        args.inputs
            .iter()
            .zip(outputs)
            .map(|(input, output)| Job {
                input: input.clone(),
                output,
                preview: None,
            })
            .collect()
    } else {
        MapFormat::from_path(&args.output)?;
        dme::imageio::check_output_path(&args.output)?;
        if let Some(p) = &args.preview {
            if dme::imageio::lowercase_extension(p).as_deref() != Some("png") {
                bail!(
                    "{}: the preview is written as PNG: use a .png name",
                    p.display()
                );
            }
            dme::imageio::check_output_path(p)?;
        }
        vec![Job {
            input: args.inputs[0].clone(),
            output: args.output.clone(),
            preview: args.preview.clone(),
        }]
    };
    for job in &jobs {
        guard.check_output(&job.output, "map")?;
        if let Some(p) = &job.preview {
            guard.check_output(p, "preview")?;
        }
    }
    Ok(jobs)
}

/// The default method: the full method (L2oris+RTF_K+Basis) with the shipped model, else
/// RTF_K, else ML_2oris. The shipped full model measured lower MSE than RTF_K on the
/// synthetic test split and the realistic sets (docs/RESULTS.md); `--method rtf` is faster
/// (no edge maps).
pub fn default_method() -> Method {
    if dme::rtf::Model::embedded(true).is_some() {
        Method::Full
    } else if dme::rtf::Model::embedded(false).is_some() {
        Method::Rtf
    } else {
        Method::Ml
    }
}

/// The model of an RTF method: `path`, or the shipped one. A model file must be of the
/// method's kind (the full method's has the edge basis, RTF_K's does not).
pub fn load_model(method: Method, path: Option<&Path>) -> anyhow::Result<Option<dme::rtf::Model>> {
    if !method.needs_model() {
        if let Some(p) = path {
            bail!(
                "{}: --model is only used by the rtf and full methods, not '{method}'",
                p.display()
            );
        }
        return Ok(None);
    }
    let Some(p) = path else {
        return match dme::rtf::Model::embedded(method == Method::Full) {
            Some(m) => Ok(Some(m)),
            None => bail!(
                "method '{method}' needs a model: this build ships none, give one with --model FILE"
            ),
        };
    };
    let model = dme::rtf::Model::load(p)?;
    let has_edges = model.config.basis.uses_edges();
    if has_edges != (method == Method::Full) {
        let (is, other) = if has_edges {
            ("a full-method model (edge basis)", "full")
        } else {
            ("an RTF_K model (no edge basis)", "rtf")
        };
        bail!(
            "{}: {is}, not a '{method}' model: use --method {other}",
            p.display()
        );
    }
    Ok(Some(model))
}

fn estimate_one(
    job: &Job,
    method: Method,
    args: &Args,
    options: &EstimateOptions,
    model: Option<&dme::rtf::Model>,
) -> anyhow::Result<()> {
    let start = std::time::Instant::now();
    let mut timings = Timings::default();
    let image = timings.time("load", || args.read.load(&job.input))?;
    let image = args.read.luminance(&image);
    let map = dme::estimate(&image, method, options, model, &mut timings)
        .with_context(|| format!("{}", job.input.display()))?;
    if let Some(dir) = job.output.parent() {
        if !dir.as_os_str().is_empty() && !dir.is_dir() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("{}: cannot create its folder", job.output.display()))?;
        }
    }
    // The preview first: if it fails, no map claims the run succeeded.
    if let Some(p) = &job.preview {
        timings.time("preview", || dme::preview::write_preview(p, &map))?;
    }
    timings.time("write", || dme::imageio::write_map(&job.output, &map))?;
    if args.timings {
        eprintln!(
            "{}:\n{}",
            job.input.display(),
            timings.report_with_total(start.elapsed())
        );
    }
    Ok(())
}

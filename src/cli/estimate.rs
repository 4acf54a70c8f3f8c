//! `dme estimate`: photograph(s) in, defocus map(s) out.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dme::internals::batch::{Job, Shard};
use dme::internals::imageio::{MapFormat, MapMetadata, Protected, Units};
use dme::{EstimateOptions, Method, Timings};

#[derive(clap::Args)]
#[command(
    after_long_help = "Output format by the extension of -o: .exr (float, channel Y), \
.png (16-bit grey, value × 1000), .npy (float32, metadata in NAME.npy.json). Every map records \
its units, method, model, input transfer, dme version and source photograph (`dme info MAP`). \
No output may be one of the inputs.\n\n\
Many photographs: give several files or folders (searched recursively) and -o a folder; each \
map keeps its photograph's path relative to the folder it was found in. A failure is reported \
and the rest go on; the run ends with a summary and exits non-zero if any failed.\n\n\
Examples:\n  \
dme estimate fixtures/coffee.png -o map.exr\n  \
dme estimate photo.jpg -o map.png --preview preview.png --timings\n  \
dme estimate photo.jpg -o map.exr --confidence confidence.exr\n  \
dme estimate photos/ -o maps/ --skip-existing                (resumable)\n  \
dme estimate photos/ -o maps/ --shard 2/4                    (the 2nd of 4 machines)"
)]
pub struct Args {
    /// Input photographs (PNG, JPEG, TIFF, EXR; 8/16-bit or float; grey, RGB or RGBA), or
    /// folders of them.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output map (.exr, .png, .npy), or an existing folder for several inputs or a folder.
    #[arg(short, long)]
    output: PathBuf,
    /// Method: rtf (L2oris+RTF_K), full (L2oris+RTF_K+Basis), ml (ML_2oris), ml1 (ML_1ori),
    /// zhuo-sim, variance-ratio, structure [default: full, the best measured shipped model].
    #[arg(short, long)]
    method: Option<Method>,
    /// Model file for the rtf/full methods (default: the model shipped inside dme).
    #[arg(long)]
    model: Option<PathBuf>,
    /// What the map's values measure: radius (of the disk blur, px), sigma (of the Gaussian
    /// that blurs alike) or diameter (of the circle of confusion, px).
    #[arg(long, default_value = "radius")]
    units: Units,
    /// Also write a colour-mapped picture of the map, with a legend (.png; one input only);
    /// with --confidence, the confidence beside it in grey.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Also write how far to trust each pixel of the map, in [0, 1] (1 = most trusted), in
    /// the format its extension names (.exr, .npy; .png stores confidence × 1000). For many
    /// photographs: an existing folder, which receives the confidences in -o's layout.
    #[arg(long, value_name = "FILE|DIR")]
    confidence: Option<PathBuf>,
    /// Print the time of each stage to stderr.
    #[arg(long)]
    timings: bool,
    /// Output extension for many photographs (exr, png, npy).
    #[arg(long, default_value = "exr")]
    format: String,
    /// With a folder or several inputs: only files whose path relative to their folder (or
    /// whose name) matches this glob, e.g. '**/*.jpg'.
    #[arg(long, value_name = "GLOB")]
    glob: Option<String>,
    /// Skip photographs whose map already exists (resume an interrupted run; maps are written
    /// atomically, so one that exists is whole).
    #[arg(long)]
    skip_existing: bool,
    /// Take only the I-th of N shares of the sorted input list (I = 1…N), so that N machines
    /// or jobs split a collection with no coordination.
    #[arg(long, value_name = "I/N")]
    shard: Option<Shard>,
    /// Stop at the first failure instead of going on with the rest.
    #[arg(long)]
    fail_fast: bool,
    #[command(flatten)]
    likelihood: super::LikelihoodArgs,
    #[command(flatten)]
    pyramid: super::PyramidArgs,
    #[command(flatten)]
    read: super::ReadArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = EstimateOptions {
        pyramid: args.pyramid.options(),
        confidence: args
            .confidence
            .iter()
            .map(|_| dme::internals::confidence::Cue::default())
            .collect(),
        ..args.likelihood.options()
    };
    let method = args.method.unwrap_or_else(default_method);
    let batch =
        args.inputs.len() > 1 || args.output.is_dir() || args.inputs.iter().any(|p| p.is_dir());
    let (jobs, preview) = plan(&args, batch)?;
    let mut model = load_model(method, args.model.as_deref())?;
    args.likelihood.apply_to(&mut model);
    let context = RunContext {
        method,
        model_name: model.as_ref().map(|m| {
            let from = args
                .model
                .as_ref()
                .map_or("shipped".to_string(), |p| p.display().to_string());
            format!("{from} ({})", m.id())
        }),
        args: &args,
        options: &options,
        model: model.as_ref(),
    };
    if !batch {
        // One photograph: its own bar, in pixels analysed over the pyramid's levels.
        let options = EstimateOptions {
            progress: Some(dme::internals::progress::percent_bar("estimate")),
            ..options.clone()
        };
        let context = RunContext {
            options: &options,
            ..context
        };
        return context.estimate_one(&jobs[0], preview.as_deref());
    }
    run_batch(&context, jobs)
}

/// What every job of a run shares.
struct RunContext<'a> {
    method: Method,
    model_name: Option<String>,
    args: &'a Args,
    options: &'a EstimateOptions,
    model: Option<&'a dme::internals::rtf::Model>,
}

fn run_batch(context: &RunContext, jobs: Vec<Job>) -> anyhow::Result<()> {
    let args = context.args;
    let total = jobs.len();
    let (todo, skipped): (Vec<Job>, Vec<Job>) = jobs
        .into_iter()
        .partition(|j| !(args.skip_existing && j.output.is_file()));
    let bar = dme::internals::progress::progress_bar(true, todo.len() as u64, "estimate");
    let say = |line: String| {
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    };
    let (mut done, mut failed) = (0usize, 0usize);
    for job in &todo {
        match context.estimate_one(job, None) {
            Ok(()) => {
                done += 1;
                say(format!(
                    "{} → {}",
                    job.input.display(),
                    job.output.display()
                ));
            }
            Err(e) => {
                failed += 1;
                say(format!("error: {}", super::one_line(&e)));
                if args.fail_fast {
                    break;
                }
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    eprintln!(
        "{done} done, {} skipped, {failed} failed, of {total}",
        skipped.len()
    );
    if failed > 0 {
        bail!("{failed} of {total} inputs failed");
    }
    Ok(())
}

/// Every output of the run, checked before any work: formats, folders, and that none is an
/// input, the model, or another output. Returns the jobs (this shard's) and the preview.
fn plan(args: &Args, batch: bool) -> anyhow::Result<(Vec<Job>, Option<PathBuf>)> {
    let mut guard = Protected::new();
    if let Some(m) = &args.model {
        guard.input(m, "model");
    }
    let jobs: Vec<Job> = if batch {
        if args.preview.is_some() {
            bail!("--preview takes one input, not a batch");
        }
        if let Some(c) = &args.confidence {
            if !c.is_dir() {
                bail!(
                    "{}: with several inputs or a folder, --confidence must be an existing folder",
                    c.display()
                );
            }
        }
        if !args.output.is_dir() {
            let why = match args.inputs.iter().find(|p| p.is_dir()) {
                Some(folder) => format!("the input {} is a folder", folder.display()),
                None => "there are several inputs".to_string(),
            };
            bail!(
                "{}: {why}, so -o must be an existing folder",
                args.output.display()
            );
        }
        if !matches!(args.format.as_str(), "exr" | "png" | "npy") {
            bail!("--format {}: use exr, png or npy", args.format);
        }
        let inputs = dme::internals::batch::collect_inputs(&args.inputs, args.glob.as_deref())?;
        if inputs.is_empty() {
            bail!("no photographs found in the inputs (PNG, JPEG, TIFF or EXR files)");
        }
        let jobs = dme::internals::batch::plan(&inputs, &args.output, &args.format)?;
        match args.shard {
            Some(shard) => shard.take(jobs),
            None => jobs,
        }
    } else {
        if args.glob.is_some() || args.shard.is_some() || args.skip_existing {
            bail!("--glob, --shard and --skip-existing are for several inputs or a folder");
        }
        MapFormat::from_path(&args.output)?;
        dme::internals::imageio::check_output_path(&args.output)?;
        if let Some(p) = &args.preview {
            if dme::internals::imageio::lowercase_extension(p).as_deref() != Some("png") {
                bail!(
                    "{}: the preview is written as PNG: use a .png name",
                    p.display()
                );
            }
            dme::internals::imageio::check_output_path(p)?;
        }
        if let Some(c) = &args.confidence {
            MapFormat::from_path(c)?;
            dme::internals::imageio::check_output_path(c)?;
        }
        vec![Job {
            input: args.inputs[0].clone(),
            output: args.output.clone(),
        }]
    };
    for job in &jobs {
        guard.input(&job.input, "input photograph");
    }
    for job in &jobs {
        guard.check_output(&job.output, "map")?;
        if MapFormat::from_path(&job.output)? == MapFormat::Npy {
            guard.check_output(
                &dme::internals::imageio::npy_sidecar(&job.output),
                "map's metadata",
            )?;
        }
    }
    if let Some(p) = &args.preview {
        guard.check_output(p, "preview")?;
    }
    for job in &jobs {
        if let Some(c) = confidence_path(args, job) {
            guard.check_output(&c, "confidence")?;
            if MapFormat::from_path(&c)? == MapFormat::Npy {
                guard.check_output(
                    &dme::internals::imageio::npy_sidecar(&c),
                    "confidence's metadata",
                )?;
            }
        }
    }
    Ok((jobs, args.preview.clone()))
}

/// Where a job's confidence goes: the --confidence file, or in batch mode the job's map path
/// moved from -o's folder to the --confidence folder.
fn confidence_path(args: &Args, job: &Job) -> Option<PathBuf> {
    let c = args.confidence.as_ref()?;
    if !c.is_dir() {
        return Some(c.clone());
    }
    let rel = job.output.strip_prefix(&args.output).unwrap_or(&job.output);
    Some(c.join(rel))
}

/// The default method: the full method (L2oris+RTF_K+Basis) with the shipped model, else
/// RTF_K, else ML_2oris: the shipped full model measures the lowest error (docs/RESULTS.md);
/// `--method rtf` is faster (no edge maps).
pub fn default_method() -> Method {
    if dme::internals::rtf::Model::embedded(true).is_some() {
        Method::Full
    } else if dme::internals::rtf::Model::embedded(false).is_some() {
        Method::Rtf
    } else {
        Method::Ml
    }
}

/// The model of an RTF method: `path`, or the shipped one. A model file must be of the
/// method's kind (the full method's has the edge basis, RTF_K's does not).
pub fn load_model(
    method: Method,
    path: Option<&Path>,
) -> anyhow::Result<Option<dme::internals::rtf::Model>> {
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
        return match dme::internals::rtf::Model::embedded(method == Method::Full) {
            Some(m) => Ok(Some(m)),
            None => bail!(
                "method '{method}' needs a model: this build ships none, give one with --model FILE"
            ),
        };
    };
    let model = dme::internals::rtf::Model::load(p)?;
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

/// What the map's metadata records of how it was estimated beyond the method.
fn details(
    method: Method,
    options: &EstimateOptions,
    model: Option<&dme::internals::rtf::Model>,
    levels: &[dme::internals::pyramid::LevelReport],
) -> serde_json::Map<String, serde_json::Value> {
    let mut d = serde_json::Map::new();
    d.insert("max_radius".into(), options.pyramid.max_radius.into());
    if !matches!(method, Method::Ml | Method::Ml1 | Method::Rtf) {
        d.insert(
            "edge_grid".into(),
            options.pyramid.edge_grid.to_string().into(),
        );
        let edge = model.map_or(&options.edge, |m| &m.config.edge);
        let how = if edge.subtract_noise {
            "subtract"
        } else {
            "ignore"
        };
        d.insert("edge_noise".into(), how.into());
    }
    if let Some(px) = options.pyramid.work_pixels {
        d.insert("work_pixels".into(), px.into());
    }
    if !levels.is_empty() {
        d.insert(
            "pyramid".into(),
            serde_json::to_value(levels).unwrap_or_default(),
        );
    }
    d
}

impl RunContext<'_> {
    fn estimate_one(&self, job: &Job, preview: Option<&Path>) -> anyhow::Result<()> {
        let args = self.args;
        let start = std::time::Instant::now();
        let mut timings = Timings::default();
        let photo = timings.time("load", || args.read.load(&job.input))?;
        let image = args.read.luminance(&photo);
        let options = EstimateOptions {
            quantisation: photo.quantisation(&args.read.input_transfer),
            ..self.options.clone()
        };
        let input_transfer = photo
            .transfer_as(&args.read.input_transfer)
            .map_or("encoded".to_string(), |t| t.to_string());
        // The colour planes are not needed again: a 24-megapixel RGB photograph holds 288 MB.
        drop(photo);
        let mut levels = Vec::new();
        let dme::Estimate { map, confidence } = dme::internals::pipeline::estimate_with_confidence(
            &image,
            self.method,
            &options,
            self.model,
            &mut timings,
            &mut levels,
        )
        .with_context(|| format!("{}", job.input.display()))?;
        let map = map.into_radii();
        let confidence_file = confidence_path(args, job);
        for out in std::iter::once(&job.output).chain(confidence_file.as_ref()) {
            if let Some(dir) = out.parent() {
                if !dir.as_os_str().is_empty() && !dir.is_dir() {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("{}: cannot create its folder", out.display()))?;
                }
            }
        }
        // The preview and the confidence first: if they fail, no map claims the run
        // succeeded.
        if let Some(p) = preview {
            timings.time("preview", || {
                dme::internals::preview::write_preview_with(p, &map, confidence.first())
            })?;
        }
        let meta = MapMetadata {
            units: args.units,
            method: self.method.name().to_string(),
            model: self.model_name.clone(),
            input_transfer: Some(input_transfer),
            dme_version: env!("CARGO_PKG_VERSION").to_string(),
            source: Some(job.input.display().to_string()),
            width: map.width,
            height: map.height,
            details: details(self.method, &options, self.model, &levels),
        };
        if let (Some(path), Some(confidence)) = (&confidence_file, confidence.first()) {
            let meta = MapMetadata {
                units: Units::Confidence,
                ..meta.clone()
            };
            timings.time("write", || {
                dme::internals::imageio::write_map_with(path, confidence, &meta)
            })?;
        }
        timings.time("write", || {
            dme::internals::imageio::write_map_with(&job.output, &map, &meta)
        })?;
        if args.timings {
            eprintln!(
                "{}:\n{}",
                job.input.display(),
                timings.report_with_total(start.elapsed())
            );
        }
        Ok(())
    }
}

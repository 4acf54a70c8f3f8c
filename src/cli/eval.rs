//! `dme eval`: run methods over a dataset and print the paper's error tables.
//!
//! Structure: `run` resolves the dataset folder(s) and the shared settings, then hands each set
//! to one evaluation flavour: defocus-map error, or with `--deblur` / `--detect` the
//! applications.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dme::internals::dataset::realistic::{noisy_name, space_name};
use dme::internals::dataset::Dataset;
use dme::internals::eval::{
    condition_table, evaluate, kind_table, per_image_table, radius_table, sparsification_table,
    summary_table, EvalReport, Models,
};
use dme::internals::rtf::Model;
use dme::{EstimateOptions, Method};

#[derive(clap::Args)]
#[command(
    after_long_help = "Prints a per-image table (rows = images, cells MAE/MSE, like the \
paper's Tables 6-7), the mean MAE/MSE per image kind when there are several kinds, and one \
summary row per method (MAE mean/std, MSE mean/std as in Table 5, \
plus the mean seconds per image). The std is the sample standard deviation (n - 1).\n\n\
Then the confidence's sparsification table: per method, the MAE of the most confident \
10 %, 20 %, … 100 % of each image's pixels (means over the images), the same for the oracle \
that orders pixels by their true error, the area between the two curves (AUSE, px; 0 is \
perfect) and the top half's MAE over the MAE of all pixels.\n\n\
Examples:\n  dme eval --dataset synth/ --methods ml1,ml\n  \
dme eval --dataset synth/ --split all --methods ml --window 31     (window ablation, Table 1)\n  \
dme eval --realistic --json realistic.json\n  dme eval --realistic --noisy --methods ml,full\n  \
dme eval --realistic --detect --methods full --rules beta:0.2,radius:1.25,otsu"
)]
pub struct Args {
    /// Dataset folder (with manifest.json). With --realistic: a folder holding clean/ and noisy/.
    #[arg(long, required_unless_present = "realistic")]
    dataset: Option<PathBuf>,
    /// Split to evaluate: test, train, val, … or all [default: test; with --realistic: all].
    #[arg(long)]
    split: Option<String>,
    /// Comma-separated methods: ml1, ml, rtf, full, zhuo-sim, variance-ratio, structure
    /// [default: ml1,ml; with --realistic: every method whose model is available].
    #[arg(long, value_parser = parse_method_list)]
    methods: Option<MethodList>,
    /// Write every per-image value, the summary and the settings as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Model for the rtf method (default: the model shipped inside dme).
    #[arg(long)]
    model_rtf: Option<PathBuf>,
    /// Model for the full method (default: the model shipped inside dme).
    #[arg(long)]
    model_full: Option<PathBuf>,
    #[command(flatten)]
    likelihood: super::LikelihoodArgs,
    #[command(flatten)]
    pyramid: super::PyramidArgs,
    /// Evaluate on the realistic set (the bundled one, built and cached on first use, or
    /// --dataset): both its clean and noisy versions unless --clean or --noisy.
    #[arg(long)]
    realistic: bool,
    /// With --realistic: which of the bundled set's blur spaces: linear (light, as a lens
    /// blurs; its noisy version is a camera's: sensor noise, then JPEG) or encoded (the
    /// stored values, as the paper's Tables 6-7; its noisy version has white noise σ = 1/255).
    #[arg(
        long,
        value_name = "SPACE",
        requires = "realistic",
        default_value = "linear"
    )]
    blur_space: dme::internals::dataset::synthetic::BlurSpace,
    /// With --realistic: only the noisy version (camera/ or noisy/).
    #[arg(long, requires = "realistic", conflicts_with = "clean")]
    noisy: bool,
    /// With --realistic: only the clean version.
    #[arg(long, requires = "realistic")]
    clean: bool,
    /// Print only the summary rows, not the per-image table.
    #[arg(long)]
    summary_only: bool,
    /// Deblurring evaluation instead (paper Tables 9-10): PSNR/SSIM of the blurry input and of
    /// each method's deblurred result against the dataset's sharp images, and the mean gain.
    #[arg(long, conflicts_with = "detect")]
    deblur: bool,
    /// With --deblur: the blur is built from each map's minimum over a (2K+1)² window, for
    /// every method and the true map alike (0 = the maps as given; with
    /// --deblur-in-focus-blur 0 too, DESIGN.md §7's B).
    #[arg(long, value_name = "K", requires = "deblur",
          default_value_t = dme::internals::apps::DeblurConfig::default().map_erosion)]
    deblur_erosion: usize,
    /// With --deblur: B uses √(r² − C²), for every method and the true map alike: the blur an
    /// estimated map reads at best focus is not deconvolved (0 = the radii as given).
    #[arg(long, value_name = "C", requires = "deblur",
          default_value_t = dme::internals::apps::DeblurConfig::default().in_focus_blur)]
    deblur_in_focus_blur: f32,
    /// With --deblur: weight λ of the gradient prior (the paper's 2e-3).
    #[arg(long, value_name = "λ", requires = "deblur",
          default_value_t = dme::internals::apps::DeblurConfig::default().lambda)]
    deblur_lambda: f32,
    /// With --deblur: IRLS passes.
    #[arg(long, value_name = "N", requires = "deblur",
          default_value_t = dme::internals::apps::DeblurConfig::default().irls_passes)]
    deblur_passes: usize,
    /// With --deblur: CG stops at this residual relative to ‖Bᵀy‖.
    #[arg(long, value_name = "TOL", requires = "deblur",
          default_value_t = dme::internals::apps::DeblurConfig::default().cg_tolerance)]
    deblur_cg_tolerance: f32,
    /// Blur-detection evaluation instead (paper Tables 11-12): best-β accuracy and area under
    /// the precision-recall curve per method. Ground truth: the dataset's maps (r > 1.5 px =
    /// defocused) or --masks.
    #[arg(long)]
    detect: bool,
    /// With --detect: comma-separated rules whose accuracy is reported beside each image's
    /// best threshold: beta[:B], radius[:PX], otsu (as `dme detect --rule`)
    /// [default: beta:0.2, radius at 1, the default τ and 2 px, otsu].
    #[arg(long, value_name = "RULES", requires = "detect", value_parser = parse_rules)]
    rules: Option<RuleList>,
    /// With --detect: folder of binary ground-truth masks (255 = blurred, the CUHK convention),
    /// matched to the images by file stem.
    #[arg(long, requires = "detect")]
    masks: Option<PathBuf>,
    /// Draw the curves into this PNG: the confidence's sparsification curves (with
    /// --detect: the precision-recall curves) of all methods; with several sets, one file
    /// each, NAME-clean.png, NAME-camera.png, …
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Comma-separated cues of the confidences whose sparsification is reported, or all:
    /// combined (what `dme estimate --confidence` writes), likelihood-2, likelihood-8,
    /// likelihood-32, texture, precision (rtf, full), edges (full), radius, agreement, flat,
    /// textureless, smoothness-5/9/17/33, or a product of them such as precision*texture.
    #[arg(long, value_name = "CUES", default_value = "combined", value_parser = parse_cues)]
    confidence_cue: CueList,
}

/// A comma-separated cue list as one argument.
#[derive(Clone, Debug)]
struct CueList(Vec<dme::internals::confidence::Cue>);

fn parse_cues(s: &str) -> Result<CueList, String> {
    if s.trim() == "all" {
        return Ok(CueList(dme::internals::confidence::Cue::all()));
    }
    comma_list(s, "cue").map(CueList)
}

/// A comma-separated detection rule list as one argument.
#[derive(Clone, Debug)]
struct RuleList(Vec<dme::internals::apps::detect::Rule>);

fn parse_rules(s: &str) -> Result<RuleList, String> {
    comma_list(s, "rule").map(RuleList)
}

/// The non-empty items of a comma-separated list, each parsed; at least one.
fn comma_list<T: std::str::FromStr<Err = String>>(s: &str, what: &str) -> Result<Vec<T>, String> {
    let items = s
        .split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| p.parse())
        .collect::<Result<Vec<T>, _>>()?;
    if items.is_empty() {
        return Err(format!("no {what} given"));
    }
    Ok(items)
}

/// A comma-separated method list as one argument (a bare `Vec` would make clap expect many).
#[derive(Clone, Debug)]
struct MethodList(Vec<Method>);

fn parse_method_list(s: &str) -> Result<MethodList, String> {
    super::parse_methods(s).map(MethodList)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = EstimateOptions {
        pyramid: args.pyramid.options(),
        confidence: args.confidence_cue.0.clone(),
        ..args.likelihood.options()
    };
    // Everything that can be refused is refused before the realistic set is built.
    if args.deblur {
        super::deblur::check_deblur_flags(&deblur_config(&args), "deblur-")?;
    }
    if args.deblur && !args.detect && args.plot.is_some() {
        bail!("--plot draws the sparsification or (with --detect) the precision-recall curves, not deblurring results");
    }
    let (methods, models) = methods_and_models(&args)?;
    check_outputs(&args, &dataset_dirs(&args, false)?)?;
    let sets = dataset_dirs(&args, true)?;
    let split = match args.split.as_deref() {
        Some("all") => None,
        Some(s) => Some(s.to_string()),
        None if args.realistic => None,
        None => Some("test".to_string()),
    };
    if args.deblur || args.detect {
        return run_applications(&args, &sets, &methods, &models, &options, split);
    }
    let mut stdout = super::Stdout::default();
    let mut reports: Vec<(String, EvalReport)> = Vec::new();
    for (label, dir) in &sets {
        let dataset = Dataset::open(dir)?;
        let report = evaluate(
            &dataset,
            split.as_deref(),
            &methods,
            &options,
            &models,
            true,
        )?;
        stdout.print(&report_text(label, &report, args.summary_only))?;
        if let Some(plot) = &args.plot {
            let path = if sets.len() > 1 {
                suffixed(plot, label)
            } else {
                plot.clone()
            };
            dme::internals::apps::plot::write_sparsification_plot(&path, &report)?;
            eprintln!("wrote {}", path.display());
        }
        reports.push((label.clone(), report));
    }
    if let Some(path) = &args.json {
        write_json(path, &reports)?;
    }
    Ok(())
}

/// `--deblur` / `--detect`: the application tables of paper §5 on each set, maps estimated
/// once per (image, method) and shared by the two.
fn run_applications(
    args: &Args,
    sets: &[(String, PathBuf)],
    methods: &[Method],
    models: &Models,
    options: &EstimateOptions,
    split: Option<String>,
) -> anyhow::Result<()> {
    use dme::internals::eval::apps::*;
    let mut stdout = super::Stdout::default();
    let mut json = serde_json::Map::new();
    for (label, dir) in sets {
        let dataset = Dataset::open(dir)?;
        let cache = std::cell::RefCell::new(std::collections::HashMap::new());
        let maps = |e: &dme::internals::dataset::Entry, m: Method| -> dme::Result<dme::Plane> {
            if let Some(p) = cache.borrow().get(&(e.id.clone(), m)) {
                return Ok(dme::Plane::clone(p));
            }
            let (img, quantisation) = dme::internals::imageio::load_for_estimate(
                &dataset.image_path(e),
                &dataset.input_transfer(),
            )?;
            let options = EstimateOptions {
                quantisation,
                ..options.clone()
            };
            let map = dme::estimate(
                &img,
                m,
                &options,
                models.get(m),
                &mut dme::Timings::default(),
            )?
            .into_radii();
            cache.borrow_mut().insert((e.id.clone(), m), map.clone());
            Ok(map)
        };
        let title = if label.is_empty() {
            dir.display().to_string()
        } else {
            format!("{} [{label}]", dir.display())
        };
        if args.deblur {
            let opts = DeblurEvalOptions {
                split: split.clone(),
                include_true_map: true,
                deblur: deblur_config(args),
            };
            let report = deblur_evaluation(&dataset, &maps, methods, &opts)?;
            stdout.print(&format!(
                "{title}: deblurring, PSNR/SSIM against the sharp images\n\n{}",
                report.table()
            ))?;
            json.insert(format!("{label}deblur"), serde_json::to_value(&report)?);
        }
        if args.detect {
            let truth = match &args.masks {
                Some(d) => TruthMasks::Folder(d.clone()),
                None => TruthMasks::default(),
            };
            let defaults = DetectEvalOptions::default();
            let opts = DetectEvalOptions {
                split: split.clone(),
                truth,
                rules: args
                    .rules
                    .as_ref()
                    .map_or(defaults.rules.clone(), |r| r.0.clone()),
                ..defaults
            };
            let report = detect_evaluation(&dataset, &maps, methods, &opts)?;
            stdout.print(&format!("{title}: blur detection\n\n{}", report.table()))?;
            if let Some(plot) = &args.plot {
                let path = if sets.len() > 1 {
                    suffixed(plot, label)
                } else {
                    plot.clone()
                };
                dme::internals::apps::plot::write_pr_plot(&path, &report)?;
                eprintln!("wrote {}", path.display());
            }
            json.insert(format!("{label}detect"), serde_json::to_value(&report)?);
        }
        stdout.print("\n")?;
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&serde_json::Value::Object(json))?;
        dme::internals::imageio::write_atomic(path, |w| {
            use std::io::Write;
            w.write_all(text.as_bytes())
                .map_err(|e| dme::DmeError::output(path, e.to_string()).with_source(e))
        })?;
    }
    Ok(())
}

fn deblur_config(args: &Args) -> dme::internals::apps::DeblurConfig {
    dme::internals::apps::DeblurConfig {
        map_erosion: args.deblur_erosion,
        in_focus_blur: args.deblur_in_focus_blur,
        lambda: args.deblur_lambda,
        irls_passes: args.deblur_passes,
        cg_tolerance: args.deblur_cg_tolerance,
        ..Default::default()
    }
}

/// `--json` and `--plot`, checked before the (long) evaluation: their folders exist, and
/// neither lies inside a dataset evaluated (datasets are read-only to eval) or is a model.
fn check_outputs(args: &Args, sets: &[(String, PathBuf)]) -> anyhow::Result<()> {
    let mut guard = dme::internals::imageio::Protected::new();
    for (_, dir) in sets {
        guard.folder(dir, "dataset");
    }
    if let Some(m) = &args.masks {
        guard.folder(m, "mask folder");
    }
    for m in [&args.model_rtf, &args.model_full].into_iter().flatten() {
        guard.input(m, "model");
    }
    if let Some(json) = &args.json {
        dme::internals::imageio::check_output_path(json)?;
        guard.check_output(json, "JSON report")?;
    }
    if let Some(plot) = &args.plot {
        let plots: Vec<PathBuf> = if sets.len() > 1 {
            sets.iter().map(|(l, _)| suffixed(plot, l)).collect()
        } else {
            vec![plot.clone()]
        };
        super::deblur::require_png(plot)?;
        for p in plots {
            dme::internals::imageio::check_output_path(&p)?;
            guard.check_output(&p, "plot")?;
        }
    }
    Ok(())
}

/// `pr.png` + `noisy` → `pr-noisy.png`.
fn suffixed(path: &Path, label: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "png".into());
    path.with_file_name(format!("{stem}-{label}.{ext}"))
}

/// The dataset folders to evaluate, each with a label for the printed tables.
/// With `build` false, the bundled set's folders are named but not built yet.
fn dataset_dirs(args: &Args, build: bool) -> anyhow::Result<Vec<(String, PathBuf)>> {
    if !args.realistic {
        let dir = args.dataset.clone().expect("clap requires --dataset");
        return Ok(vec![(String::new(), dir)]);
    }
    let base = match &args.dataset {
        Some(d) => d.clone(),
        None if !build => dme::internals::dataset::realistic::default_cache_dir(),
        None => dme::internals::dataset::realistic::bundled_realistic_set(None)
            .context("cannot build the bundled realistic set")?,
    };
    // The bundled set holds both blur spaces; a --dataset holds the one it was made in.
    let base = if args.dataset.is_none() {
        base.join(space_name(args.blur_space))
    } else {
        base
    };
    let noisy = if base.join("camera").is_dir() {
        "camera"
    } else {
        noisy_name(args.blur_space)
    };
    let versions: Vec<&str> = if args.noisy {
        vec![noisy]
    } else if args.clean {
        vec!["clean"]
    } else {
        vec!["clean", noisy]
    };
    Ok(versions
        .iter()
        .map(|v| (v.to_string(), base.join(v)))
        .collect())
}

/// The methods to run and the models they need. Explicitly requested methods must be runnable;
/// the --realistic default skips the ones without a model, with a note.
fn methods_and_models(args: &Args) -> anyhow::Result<(Vec<Method>, Models)> {
    let wanted: Vec<Method> = match &args.methods {
        Some(MethodList(m)) if m.is_empty() => bail!("--methods lists no method"),
        Some(MethodList(m)) => m.clone(),
        None if args.realistic => Method::ALL.to_vec(),
        None => vec![Method::Ml1, Method::Ml],
    };
    let load = |path: &Option<PathBuf>, method: Method| -> anyhow::Result<Option<Model>> {
        match path {
            Some(p) => super::estimate::load_model(method, Some(p)),
            None => Ok(Model::embedded(method == Method::Full)),
        }
    };
    let mut models = Models::default();
    if wanted.contains(&Method::Rtf) {
        models.rtf = load(&args.model_rtf, Method::Rtf)?;
    }
    if wanted.contains(&Method::Full) {
        models.full = load(&args.model_full, Method::Full)?;
    }
    args.likelihood.apply_to(&mut models.rtf);
    args.likelihood.apply_to(&mut models.full);
    let mut methods = Vec::new();
    for m in wanted {
        if models.available(m) {
            methods.push(m);
        } else if args.methods.is_none() {
            eprintln!(
                "note: skipping method '{m}': no trained model is shipped or given (--model-{m})"
            );
        } else {
            bail!("method '{m}' needs a trained model: none is shipped, give one with --model-{m}");
        }
    }
    if methods.is_empty() {
        bail!("no method can run");
    }
    Ok((methods, models))
}

/// The tables of one set's report, as `dme eval` prints them.
fn report_text(label: &str, report: &EvalReport, summary_only: bool) -> String {
    let title = if label.is_empty() {
        String::new()
    } else {
        format!(" [{label}]")
    };
    let mut text = format!(
        "{}{title}: split {}, {} images\n",
        report.dataset,
        report.split,
        report.images.len()
    );
    if !summary_only {
        text += "\n";
        text += &per_image_table(report);
    }
    if report.by_kind.len() > 1 {
        text += "\n";
        text += &kind_table(report);
    }
    if !report.by_condition.is_empty() {
        text += "\n";
        text += &condition_table(report);
    }
    if !report.by_radius.is_empty() {
        text += "\nError by true radius, MAE/bias (estimate − truth), pixels pooled:\n";
        text += &radius_table(report);
    }
    text += "\n";
    text += &summary_table(report);
    let sparsification = sparsification_table(report);
    if !sparsification.is_empty() {
        text += "\nConfidence: MAE of the most confident share of each image's pixels:\n";
        text += &sparsification;
    }
    text += "\n";
    text
}

fn write_json(path: &Path, reports: &[(String, EvalReport)]) -> anyhow::Result<()> {
    let value = if reports.len() == 1 {
        serde_json::to_value(&reports[0].1)?
    } else {
        let sets: serde_json::Map<String, serde_json::Value> = reports
            .iter()
            .map(|(l, r)| Ok((l.clone(), serde_json::to_value(r)?)))
            .collect::<anyhow::Result<_>>()?;
        serde_json::json!({ "sets": sets })
    };
    let text = serde_json::to_string_pretty(&value)?;
    dme::internals::imageio::write_atomic(path, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes())
            .map_err(|e| dme::DmeError::output(path, e.to_string()).with_source(e))
    })?;
    Ok(())
}

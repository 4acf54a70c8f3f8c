//! `dme train`: fit a stacked RTF on a dataset folder (features cached next to the dataset).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use dme::internals::dataset::Dataset;
use dme::internals::rtf::{self, BasisKind, Preset, TrainSample};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

#[derive(clap::Args)]
#[command(
    after_long_help = "Examples:\n  dme train --dataset synth/ -o model.rtf\n  \
dme train --dataset synth/ -o paper.rtf --preset paper\n  \
dme train --dataset synth/ -o d4.rtf --stages 1 --depth 4      (Tables 3-4 ablations)\n  \
dme train --dataset synth2/ -o two.rtf --on-top-of one.rtf      (one more stage, fresh images)"
)]
pub struct Args {
    /// Dataset folder with manifest.json (from `dme synth`).
    #[arg(long)]
    dataset: PathBuf,
    /// Output model file.
    #[arg(short, long)]
    output: PathBuf,
    /// Configuration preset: default (each stage of the shipped models; stack a second with
    /// --on-top-of), paper (the paper's settings), tiny (tests).
    #[arg(long, default_value = "default")]
    preset: Preset,
    /// Full configuration as JSON (an `RtfConfig`; missing fields take the preset's defaults
    /// of `default`); the other flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Linear basis: none (b = [1], RTF_K), feature ([1, f1]), edge ([1, e1, e2, e3], the
    /// paper's full method), feature-edge ([1, f1, e1, e2, e3]).
    #[arg(long)]
    basis: Option<BasisKind>,
    /// Stack depth D_S.
    #[arg(long)]
    stages: Option<usize>,
    /// Maximum tree depth D_T (validation picks the depth used).
    #[arg(long)]
    depth: Option<usize>,
    /// Pairwise connectivity: 1, 3, 5 or 7.
    #[arg(long)]
    connectivity: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    /// Manifest split to train on.
    #[arg(long, default_value = "train")]
    split: String,
    /// Manifest split for validation (default: hold out some training images).
    #[arg(long, default_value = "val")]
    val_split: String,
    /// With --on-top-of: keep only the model's first N stages and train the rest anew.
    #[arg(long, value_name = "N", requires = "on_top_of")]
    keep_stages: Option<usize>,
    /// The new stages also read the image's noise: its log noise variance and the log ratio
    /// of the local gradient energy to it (with --on-top-of, the given stages keep their
    /// channels).
    #[arg(long)]
    noise_channels: bool,
    /// Use at most this many training images (in manifest order).
    #[arg(long)]
    max_images: Option<usize>,
    /// Do not cache features on disk (the cache is `features/` in dme's cache folder,
    /// `$XDG_CACHE_HOME/dme` or `~/.cache/dme`, keyed by image content and settings).
    #[arg(long)]
    no_cache: bool,
    /// Keep this model's stages and train new ones on top (one more unless --stages says how
    /// many in all), with its configuration. The dataset must be new to the model: its
    /// predictions here feed the new stage without cross-fitting.
    #[arg(long, value_name = "MODEL", conflicts_with_all = ["preset", "config", "basis", "connectivity"])]
    on_top_of: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The model's name is checked before hours of training, and it may not be anything
    // training reads.
    let mut guard = dme::internals::imageio::Protected::new();
    guard.folder(&args.dataset, "dataset");
    if let Some(m) = &args.on_top_of {
        guard.input(m, "base model (--on-top-of)");
    }
    if let Some(c) = &args.config {
        guard.input(c, "configuration (--config)");
    }
    dme::internals::imageio::check_output_path(&args.output)?;
    guard.check_output(&args.output, "model")?;
    let mut base = args
        .on_top_of
        .as_ref()
        .map(|p| rtf::Model::load(p))
        .transpose()?;
    if let (Some(model), Some(keep)) = (base.as_mut(), args.keep_stages) {
        if keep == 0 || keep > model.stages.len() {
            bail!(
                "--keep-stages {keep}: the model has {} stage(s); keep 1 to {0}",
                model.stages.len()
            );
        }
        model.stages.truncate(keep);
        model.config.stages = keep;
    }
    let mut cfg = match (&base, &args.config) {
        (Some(base), _) => rtf::RtfConfig {
            stages: base.stages.len() + 1,
            ..base.config.clone()
        },
        (None, Some(p)) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
            serde_json::from_str::<rtf::RtfConfig>(&text)
                .with_context(|| format!("{}: invalid RTF configuration", p.display()))?
        }
        (None, None) => args.preset.config(),
    };
    if let Some(b) = args.basis {
        cfg.basis = b;
        if b == BasisKind::One {
            cfg.basis_prev_stage = false;
        }
    }
    if let Some(s) = args.stages {
        cfg.stages = s;
    }
    if args.noise_channels && cfg.channels.noise_from_stage.is_none() {
        cfg.channels.noise_from_stage = Some(base.as_ref().map_or(0, |b| b.stages.len()));
    }
    if let Some(d) = args.depth {
        cfg.train.depth = d;
    }
    if let Some(c) = args.connectivity {
        cfg.connectivity = c;
    }
    if let Some(s) = args.seed {
        cfg.train.seed = s;
    }
    cfg.validate()?;
    let ds = Dataset::open(&args.dataset)?;
    let mut train_entries: Vec<_> = ds.split(Some(&args.split)).cloned().collect();
    if let Some(m) = args.max_images {
        train_entries.truncate(m);
    }
    let mut val_entries: Vec<_> = ds.split(Some(&args.val_split)).cloned().collect();
    if train_entries.is_empty() {
        bail!(
            "{}: no images in split '{}'",
            args.dataset.display(),
            args.split
        );
    }
    if val_entries.is_empty() && train_entries.len() >= 4 {
        // Hold out every n-th training image, deterministically.
        let every = (1.0 / cfg.train.validation_fraction.clamp(0.02, 0.5)).round() as usize;
        let (mut keep, mut held) = (Vec::new(), Vec::new());
        for (i, e) in train_entries.into_iter().enumerate() {
            if i % every == every - 1 {
                held.push(e);
            } else {
                keep.push(e);
            }
        }
        train_entries = keep;
        val_entries = held;
    }
    let cache_dir = (!args.no_cache).then(rtf::data::default_cache_dir);
    let start = Instant::now();
    let all: Vec<_> = train_entries.iter().chain(&val_entries).collect();
    let bar = ProgressBar::new(all.len() as u64).with_style(
        ProgressStyle::with_template("features {bar:30} {pos}/{len} [{elapsed}<{eta}]")
            .expect("valid template"),
    );
    let samples: Vec<TrainSample> = all
        .par_iter()
        .map(|e| -> anyhow::Result<TrainSample> {
            let base = rtf::data::cached_base_inputs(
                &ds.image_path(e),
                &e.id,
                &ds.input_transfer(),
                cache_dir.as_deref(),
                &cfg,
            )?;
            let gt = ds.ground_truth(e)?;
            if (gt.width, gt.height) != (base.width(), base.height()) {
                bail!(
                    "{}: the ground truth is {}×{} but its image {} is {}×{}",
                    ds.dir.join(&e.ground_truth).display(),
                    gt.width,
                    gt.height,
                    e.image,
                    base.width(),
                    base.height()
                );
            }
            bar.inc(1);
            Ok(TrainSample {
                id: e.id.clone(),
                base,
                ground_truth: gt,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_and_clear();
    let mut train = samples;
    let val = train.split_off(train_entries.len());
    eprintln!(
        "features of {} images in {:.1} s; training on {} images, validating on {}",
        train.len() + val.len(),
        start.elapsed().as_secs_f64(),
        train.len(),
        val.len()
    );
    // One bar per stage (or cross-fitting model), a step per growth round: the rounds cost about
    // the same (every round solves on all pixels and searches splits on the same samples), so
    // the rate gives a fair ETA.
    let bar = ProgressBar::new(1).with_style(
        ProgressStyle::with_template("{msg} {bar:30} round {pos}/{len} [{elapsed}<{eta}]")
            .expect("valid template"),
    );
    let mut current: Option<(usize, Option<usize>)> = None;
    let mut progress = |ev: &rtf::TrainEvent| {
        if current != Some((ev.stage, ev.fold)) {
            // The first stage's clock started with the training; later ones start now.
            if current.is_some() {
                bar.reset();
            }
            current = Some((ev.stage, ev.fold));
            bar.set_length(ev.rounds as u64 + 1);
        }
        bar.set_position(ev.round as u64 + 1);
        let who = match ev.fold {
            Some(f) => format!("stage {} (fold {f})", ev.stage + 1),
            None => format!("stage {}", ev.stage + 1),
        };
        let val = ev
            .val_loss
            .map_or(String::new(), |v| format!(" val {v:.4}"));
        let line = format!(
            "{who} depth {}/{}: train {:.4}{val} ({} leaves, CG ≤ {} it)",
            ev.round, ev.rounds, ev.train_loss, ev.leaves, ev.cg_max_iterations
        );
        // indicatif draws nothing when stderr is not a terminal: keep the log then.
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
        bar.set_message(who);
    };
    let t0 = Instant::now();
    bar.reset();
    let (model, report) = match &base {
        Some(base) => rtf::train_on_top(base, &cfg, train, val, &mut progress)?,
        None => rtf::train(&cfg, train, val, &mut progress)?,
    };
    bar.finish_and_clear();
    model
        .save(&args.output)
        .with_context(|| "saving the model")?;
    let given = base.as_ref().map_or(0, |b| b.stages.len());
    for (i, s) in report.stages.iter().enumerate() {
        eprintln!(
            "stage {}{}: depth {} kept, train MSE {:.4}{}",
            i + 1,
            if i < given { " (given)" } else { "" },
            s.depth_used,
            s.train_loss,
            s.val_loss
                .map_or(String::new(), |v| format!(", val MSE {v:.4}"))
        );
    }
    eprintln!(
        "trained in {:.1} s on {} pixels → {}",
        t0.elapsed().as_secs_f64(),
        report.train_pixels,
        args.output.display()
    );
    Ok(())
}

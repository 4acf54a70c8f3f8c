//! Command-line interface: one file per subcommand, each with its `Args` and `run`.

mod deblur;
mod detect;
mod estimate;
mod eval;
mod synth;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "dme", version, about = "Defocus map estimation from a single photograph", long_about = None)]
#[command(
    after_long_help = "Examples:\n  dme estimate photo.png -o map.exr --preview map-preview.png\n  dme synth --out synth/ --sources ../shared/data/sharp/cbsd68\n  dme eval --dataset synth/ --methods ml1,ml\n  dme train --dataset synth/ -o model.rtf"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Estimate the defocus map of one or more photographs.
    Estimate(estimate::Args),
    /// Generate a synthetic (or realistic) dataset.
    Synth(synth::Args),
    /// Train a Regression Tree Field model on a dataset.
    Train(train::Args),
    /// Measure methods on a dataset: MAE/MSE tables like the paper's Tables 5-7.
    Eval(eval::Args),
    /// Deblur a photograph with its defocus map.
    Deblur(deblur::Args),
    /// Detect out-of-focus regions from a defocus map.
    Detect(detect::Args),
}

pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = match cli.command {
        Command::Estimate(a) => estimate::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Deblur(a) => deblur::run(a),
        Command::Detect(a) => detect::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Parse a comma-separated method list.
pub fn parse_methods(s: &str) -> Result<Vec<dme::Method>, String> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| p.parse())
        .collect()
}

/// The likelihood settings the ML methods take from the command line (`estimate`, `eval`).
#[derive(clap::Args)]
pub struct LikelihoodArgs {
    /// Likelihood window size N (ML methods; a model carries its own).
    #[arg(long, default_value_t = 41)]
    window: usize,
    /// Radius grid step of the likelihood (ML methods).
    #[arg(long, default_value_t = 0.1)]
    r_step: f32,
    /// Noise σ on [0, 1] intensities (default: estimated from each image).
    #[arg(long)]
    noise_sigma: Option<f32>,
}

impl LikelihoodArgs {
    pub fn options(&self) -> dme::EstimateOptions {
        dme::EstimateOptions {
            likelihood: dme::likelihood::LikelihoodConfig {
                window: self.window,
                r_step: self.r_step,
                noise_sigma: self.noise_sigma,
                ..Default::default()
            },
            ..Default::default()
        }
    }
}

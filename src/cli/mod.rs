//! Command-line interface: one file per subcommand, each with its `Args` and `run`.

mod deblur;
mod detect;
mod estimate;
mod eval;
mod info;
mod magnify;
mod synth;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "dme", version, about = "Defocus map estimation from a single photograph", long_about = None)]
#[command(
    after_long_help = "Examples:\n  dme estimate fixtures/coffee.png -o map.exr --preview map-preview.png\n  dme synth --out synth/ --camera\n  dme eval --dataset synth/ --methods ml,full\n  dme train --dataset synth/ -o model.rtf"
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
    /// Magnify the defocus blur of a photograph.
    Magnify(magnify::Args),
    /// Show what a map file holds: size, units, how it was made, its values.
    Info(info::Args),
}

pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", one_line_usage_error(&e));
            return ExitCode::from(2);
        }
    };
    dme::internals::imageio::remove_in_progress_on_interrupt();
    let result = match cli.command {
        Command::Estimate(a) => estimate::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Deblur(a) => deblur::run(a),
        Command::Detect(a) => detect::run(a),
        Command::Magnify(a) => magnify::run(a),
        Command::Info(a) => info::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(_) if dme::internals::imageio::atomic::interrupted() => {
            // The handler is removing the partial outputs and ends the process with 130 when
            // done; returning now would cut that short.
            std::thread::sleep(std::time::Duration::from_secs(30));
            ExitCode::from(130)
        }
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error in one line: the context added on the way up, then the library's message. A
/// [`dme::DmeError`] already says in its message what its source means; the source itself is
/// kept for programs, so the line stops there.
pub fn one_line(e: &anyhow::Error) -> String {
    let mut parts = Vec::new();
    for cause in e.chain() {
        parts.push(cause.to_string());
        if cause.is::<dme::DmeError>() {
            break;
        }
    }
    parts.join(": ")
}

/// clap's usage error as one line: what is wrong with which flag, without the usage block.
fn one_line_usage_error(e: &clap::Error) -> String {
    let text = e.to_string();
    let parts: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .filter(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .collect();
    let line = parts.join(" ");
    let line = line.strip_prefix("error: ").unwrap_or(&line).to_string();
    format!("error: {line} (see --help)")
}

/// Standard output for reports and tables. A reader that stops early (`dme eval … | head`)
/// is not an error: what follows is dropped and the command goes on (its files still get
/// written); any other write error is one.
#[derive(Default)]
pub struct Stdout {
    closed: bool,
}

impl Stdout {
    pub fn print(&mut self, text: &str) -> anyhow::Result<()> {
        use std::io::Write as _;
        if self.closed {
            return Ok(());
        }
        let mut out = std::io::stdout().lock();
        match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                self.closed = true;
                Ok(())
            }
            other => Ok(other?),
        }
    }

    /// Whether the reader has gone.
    pub fn closed(&self) -> bool {
        self.closed
    }
}

/// Parse a comma-separated method list.
pub fn parse_methods(s: &str) -> Result<Vec<dme::Method>, String> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| p.parse())
        .collect()
}

/// Limits of what reading a photograph may cost (`estimate`, `deblur`, `detect`, `magnify`).
#[derive(clap::Args, Clone)]
pub struct ReadArgs {
    /// Largest photograph accepted, in megapixels (checked from the file's header).
    #[arg(long, value_name = "MP", default_value_t = 200.0, value_parser = parse_max_pixels)]
    max_pixels: f64,
    /// Decode a JPEG whose data ends early (its missing part grey) instead of refusing it.
    #[arg(long)]
    allow_truncated: bool,
    /// How stored values become light: auto (the file's own tone curve: PNG cICP/iCCP/sRGB/
    /// gAMA chunks, an ICC profile; sRGB when it names none; float TIFF and EXR are linear),
    /// srgb, linear, gamma=G, or encoded (the stored values as they are, Rec.601 luminance:
    /// the protocol of the paper's benchmark).
    #[arg(long, value_name = "T", default_value = "auto")]
    pub input_transfer: dme::internals::imageio::InputTransfer,
}

fn parse_max_pixels(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(0.001..=10_000.0).contains(&v) {
        return Err(format!("{v} MP is outside [0.001, 10000]"));
    }
    Ok(v)
}

impl ReadArgs {
    pub fn options(&self) -> dme::internals::imageio::ReadOptions {
        dme::internals::imageio::ReadOptions {
            max_pixels: (self.max_pixels * 1e6).round() as u64,
            allow_truncated: self.allow_truncated,
        }
    }

    /// The luminance the estimator reads from `image`, as --input-transfer says.
    pub fn luminance(&self, image: &dme::internals::imageio::ColorImage) -> dme::Plane {
        image.luminance_as(&self.input_transfer)
    }

    /// Load a photograph within these limits, warning when a truncated JPEG was decoded.
    pub fn load(&self, path: &std::path::Path) -> dme::Result<dme::internals::imageio::ColorImage> {
        let image = dme::internals::imageio::load_image_with(path, &self.options())?;
        if image.truncated {
            eprintln!(
                "warning: {}: JPEG data ends early; its missing part is grey and its map \
                 meaningless there",
                path.display()
            );
        }
        Ok(image)
    }
}

/// The likelihood settings the ML methods take from the command line (`estimate`, `eval`).
#[derive(clap::Args)]
pub struct LikelihoodArgs {
    /// Likelihood window size N, odd, 5-201 (ML methods; a model carries its own).
    #[arg(long, default_value_t = 41, value_parser = parse_window)]
    window: usize,
    /// Radius grid step of the likelihood, 0.01-1 px (ML methods).
    #[arg(long, default_value_t = 0.1, value_parser = parse_r_step)]
    r_step: f32,
    /// Noise σ on [0, 1] intensities, 0-0.5, for every pixel (default: as --noise-model).
    #[arg(long, value_parser = parse_noise_sigma)]
    noise_sigma: Option<f32>,
    /// Noise the likelihood assumes: camera (a noise-level function of the intensity plus the
    /// file's rounding, estimated from each image) or global (one σ per image, the paper's)
    /// [default: camera; for rtf and full, what the model file says]
    #[arg(long, value_name = "MODEL")]
    noise_model: Option<dme::internals::likelihood::NoiseModel>,
    /// Pixels between the likelihood curves computed, 1-4: the curves between are interpolated
    /// [default: 2; for rtf and full, what the model file says]
    #[arg(long, value_name = "PX", value_parser = parse_curve_step)]
    curve_step: Option<usize>,
    /// How the edge-based estimators treat the image's noise: subtract (measure every edge net
    /// of the noise the likelihood measures, and only edges above it) or ignore (as if the
    /// image were noise-free) [default: subtract; for full, what the model file says]
    #[arg(long, value_name = "HOW")]
    edge_noise: Option<EdgeNoiseArg>,
}

/// `--edge-noise`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EdgeNoiseArg {
    Subtract,
    Ignore,
}

fn parse_curve_step(s: &str) -> Result<usize, String> {
    let v: usize = s
        .parse()
        .map_err(|_| format!("'{s}' is not a whole number"))?;
    let (lo, hi) = dme::internals::likelihood::CURVE_STEP_RANGE;
    if !(lo..=hi).contains(&v) {
        return Err(format!("{v} is outside {lo}-{hi}"));
    }
    Ok(v)
}

fn parse_window(s: &str) -> Result<usize, String> {
    let v: usize = s
        .parse()
        .map_err(|_| format!("'{s}' is not a whole number"))?;
    let (lo, hi) = dme::internals::likelihood::WINDOW_RANGE;
    if !(lo..=hi).contains(&v) || v.is_multiple_of(2) {
        return Err(format!("{v} is not an odd number in {lo}-{hi}"));
    }
    Ok(v)
}

fn parse_r_step(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    let (lo, hi) = dme::internals::likelihood::R_STEP_RANGE;
    if !(lo..=hi).contains(&v) {
        return Err(format!("{v} is outside {lo}-{hi} px"));
    }
    Ok(v)
}

fn parse_noise_sigma(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(0.0..=0.5).contains(&v) {
        return Err(format!("{v} is outside 0-0.5"));
    }
    Ok(v)
}

/// How far the scale pyramid reaches (`estimate`, `eval`, `deblur`, `detect`, `magnify`).
#[derive(clap::Args, Clone)]
pub struct PyramidArgs {
    /// Largest blur radius to read, px of the photograph: the photograph is also analysed
    /// halved, quartered, … until the coarsest level reads it (6 keeps one level, 6-256).
    #[arg(long, value_name = "PX", default_value_t = dme::internals::pyramid::DEFAULT_MAX_RADIUS, value_parser = parse_max_radius)]
    max_radius: f32,
    /// Largest working size analysed, in megapixels: a larger photograph is reduced to it and
    /// its map brought back to full size, following the photograph's edges.
    #[arg(long, value_name = "MP", value_parser = parse_work_size)]
    work_size: Option<f64>,
    /// Grid of the edge maps' propagation: auto (halved on levels over 1.3 MP, where it is the
    /// largest cost), full (every level's own) or halved (every level's halved).
    #[arg(long, value_name = "GRID", default_value = "auto")]
    edge_grid: dme::internals::pyramid::EdgeGrid,
}

fn parse_max_radius(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(6.0..=dme::internals::imageio::MAX_MAP_RADIUS).contains(&v) {
        return Err(format!(
            "{v} px is outside 6-{} px",
            dme::internals::imageio::MAX_MAP_RADIUS
        ));
    }
    Ok(v)
}

fn parse_work_size(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(0.01..=10_000.0).contains(&v) {
        return Err(format!("{v} MP is outside 0.01-10000"));
    }
    Ok(v)
}

impl PyramidArgs {
    pub fn options(&self) -> dme::internals::pyramid::PyramidOptions {
        dme::internals::pyramid::PyramidOptions {
            max_radius: self.max_radius,
            work_pixels: self.work_size.map(|mp| (mp * 1e6) as u64),
            edge_grid: self.edge_grid,
        }
    }
}

impl LikelihoodArgs {
    pub fn options(&self) -> dme::EstimateOptions {
        dme::EstimateOptions {
            likelihood: dme::internals::likelihood::LikelihoodConfig {
                window: self.window,
                r_step: self.r_step,
                noise_sigma: self.noise_sigma,
                noise: self
                    .noise_model
                    .unwrap_or(dme::internals::likelihood::NoiseModel::Camera),
                curve_step: self
                    .curve_step
                    .unwrap_or(dme::internals::likelihood::LikelihoodConfig::default().curve_step),
                ..Default::default()
            },
            edge: dme::internals::edge::EdgeConfig {
                subtract_noise: self.edge_noise != Some(EdgeNoiseArg::Ignore),
                ..Default::default()
            },
            ..Default::default()
        }
    }

    /// `model` made to assume the noise model and curve step the command line names, if any.
    pub fn apply_to(&self, model: &mut Option<dme::internals::rtf::Model>) {
        if let (Some(noise), Some(m)) = (self.noise_model, model.as_mut()) {
            m.config.likelihood.noise = noise;
        }
        if let (Some(step), Some(m)) = (self.curve_step, model.as_mut()) {
            m.config.likelihood.curve_step = step;
        }
        if let (Some(how), Some(m)) = (self.edge_noise, model.as_mut()) {
            m.config.edge.subtract_noise = how == EdgeNoiseArg::Subtract;
        }
    }
}

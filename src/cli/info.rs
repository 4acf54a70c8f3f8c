//! `dme info`: what a map file holds: its size, units, how it was made, and its values.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use dme::internals::imageio::{read_map, read_map_metadata, MapCheck, MapFormat};

#[derive(clap::Args)]
#[command(after_long_help = "Examples:\n  dme info map.exr\n  dme info maps/*.png")]
pub struct Args {
    /// Map files (.exr, .png, .npy).
    #[arg(required = true)]
    maps: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut stdout = super::Stdout::default();
    for (k, path) in args.maps.iter().enumerate() {
        let mut text = if k > 0 {
            "\n".to_string()
        } else {
            String::new()
        };
        describe(path, &mut text)?;
        stdout.print(&text)?;
        if stdout.closed() {
            break;
        }
    }
    Ok(())
}

/// What `path` holds, as `dme info` prints it.
fn describe(path: &Path, out: &mut String) -> anyhow::Result<()> {
    // Only a map's formats can be read here; say so as a reading error, not a writing one.
    let format = MapFormat::from_path(path).map_err(|_| {
        anyhow::anyhow!(
            "{}: not a map (dme info reads .exr, .png or .npy maps)",
            path.display()
        )
    })?;
    let meta = read_map_metadata(path)?;
    let is_confidence = meta
        .as_ref()
        .is_some_and(|m| m.units == dme::internals::imageio::Units::Confidence);
    let radii = if is_confidence {
        dme::internals::imageio::read_confidence(path, MapCheck::default())?
    } else {
        read_map(path, MapCheck::default())?
    };
    writeln!(out, "{}", path.display())?;
    writeln!(
        out,
        "  format        {}",
        match format {
            MapFormat::Exr => "OpenEXR, float channel Y",
            MapFormat::Png16 => "PNG, 16-bit grey, value × 1000",
            MapFormat::Npy => "NumPy float32 (height, width)",
        }
    )?;
    writeln!(out, "  size          {} × {}", radii.width, radii.height)?;
    match &meta {
        Some(m) => {
            let unit = m.units;
            let stats = radii.map(|r| unit.from_radius(r));
            let (lo, hi) = stats.min_max();
            let mean = stats.data.iter().map(|&v| v as f64).sum::<f64>() / stats.len() as f64;
            let px = match unit {
                dme::internals::imageio::Units::Sigma => "px (σ)",
                dme::internals::imageio::Units::Confidence => "(1 = most trusted)",
                _ => "px",
            };
            writeln!(out, "  units         {unit}")?;
            writeln!(
                out,
                "  values        min {lo:.3}, mean {mean:.3}, max {hi:.3} {px}"
            )?;
            writeln!(out, "  method        {}", m.method)?;
            if let Some(model) = &m.model {
                writeln!(out, "  model         {model}")?;
            }
            if let Some(t) = &m.input_transfer {
                writeln!(out, "  input         {t}")?;
            }
            if let Some(src) = &m.source {
                writeln!(out, "  source        {src}")?;
            }
            writeln!(out, "  dme version   {}", m.dme_version)?;
            for (key, value) in &m.details {
                writeln!(out, "  {key:<13} {value}")?;
            }
        }
        None => {
            let (lo, hi) = radii.min_max();
            let mean = radii.data.iter().map(|&v| v as f64).sum::<f64>() / radii.len() as f64;
            writeln!(out, "  units         radius (no dme metadata: assumed)")?;
            writeln!(
                out,
                "  values        min {lo:.3}, mean {mean:.3}, max {hi:.3} px"
            )?;
        }
    }
    Ok(())
}

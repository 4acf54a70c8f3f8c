//! `dme info`: what a map file holds: its size, units, how it was made, and its values.

use std::path::PathBuf;

use dme::internals::imageio::{read_map, read_map_metadata, MapCheck, MapFormat};

#[derive(clap::Args)]
#[command(after_long_help = "Examples:\n  dme info map.exr\n  dme info maps/*.png")]
pub struct Args {
    /// Map files (.exr, .png, .npy).
    #[arg(required = true)]
    maps: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    for (k, path) in args.maps.iter().enumerate() {
        if k > 0 {
            println!();
        }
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
        println!("{}", path.display());
        println!(
            "  format        {}",
            match format {
                MapFormat::Exr => "OpenEXR, float channel Y",
                MapFormat::Png16 => "PNG, 16-bit grey, value × 1000",
                MapFormat::Npy => "NumPy float32 (height, width)",
            }
        );
        println!("  size          {} × {}", radii.width, radii.height);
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
                println!("  units         {unit}");
                println!("  values        min {lo:.3}, mean {mean:.3}, max {hi:.3} {px}");
                println!("  method        {}", m.method);
                if let Some(model) = &m.model {
                    println!("  model         {model}");
                }
                if let Some(t) = &m.input_transfer {
                    println!("  input         {t}");
                }
                if let Some(src) = &m.source {
                    println!("  source        {src}");
                }
                println!("  dme version   {}", m.dme_version);
                for (key, value) in &m.details {
                    println!("  {key:<13} {value}");
                }
            }
            None => {
                let (lo, hi) = radii.min_max();
                let mean = radii.data.iter().map(|&v| v as f64).sum::<f64>() / radii.len() as f64;
                println!("  units         radius (no dme metadata: assumed)");
                println!("  values        min {lo:.3}, mean {mean:.3}, max {hi:.3} px");
            }
        }
    }
    Ok(())
}

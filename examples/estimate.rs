//! Estimate the defocus map of a photograph with the library, as `dme estimate` does with its
//! defaults: the full method with the shipped model, the map written as EXR.
//!
//! ```sh
//! cargo run --release --example estimate -- [photo.png] [map.exr]
//! ```

use std::path::PathBuf;

fn main() -> Result<(), dme::DmeError> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let input = args.next().unwrap_or_else(|| "fixtures/coffee.png".into());
    let output = args.next().unwrap_or_else(|| "map.exr".into());

    // The photograph's luminance, read through its own tone curve, and how its file rounded
    // the values (for the camera noise model).
    let photo = dme::load_image(&input)?;
    let how = dme::InputTransfer::Auto;
    let options = dme::EstimateOptions {
        quantisation: photo.quantisation(&how),
        ..Default::default()
    };

    // The full method needs a model: the one shipped inside the library.
    let method = dme::Method::Full;
    let model = dme::Model::embedded(true);
    let mut timings = dme::Timings::default();
    let map = dme::estimate(
        &photo.luminance_as(&how),
        method,
        &options,
        model.as_ref(),
        &mut timings,
    )?;

    // The map with metadata saying what its values are and where they came from.
    let mut meta = map.metadata(method);
    meta.source = Some(input.display().to_string());
    map.write_with(&output, &meta)?;

    let (lo, hi) = map.range();
    println!(
        "{}: {}×{} map, radii {lo:.2}–{hi:.2} px, in {:.1} s → {}",
        input.display(),
        map.width(),
        map.height(),
        timings.total().as_secs_f64(),
        output.display()
    );
    Ok(())
}

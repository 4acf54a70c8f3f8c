//! `dme synth`: write the synthetic dataset (DESIGN.md §6) or, with --realistic, the realistic one.

use std::path::PathBuf;

use anyhow::bail;
use dme::internals::dataset::camera::CameraOptions;
use dme::internals::dataset::realistic::{write_realistic_set, RealisticOptions};
use dme::internals::dataset::synthetic::{
    test_count_for, write_synthetic_set, BlurSpace, SynthOptions,
};

#[derive(clap::Args)]
#[command(
    after_long_help = "Writes DIR/manifest.json, DIR/images/<id>.png (blurred: 8-bit sRGB, or \
.jpg when the camera saved a JPEG; 16-bit with --blur-space encoded), DIR/gt/<id>.exr (radius \
map) and DIR/sharp/<id>.png (the unblurred crop, 16-bit). Maps are uniform, \
piecewise uniform (2-4 regions) or gradual, in equal numbers (with --layered, a fourth kind: \
objects in front of a background, rendered with occlusion); radii in [0.5, 6] on a 0.05 grid. \
The same --seed gives byte-identical files whatever the number of threads.\n\nExamples:\n  \
dme synth --out synth/            (125 dead-leaves images, 100 train / 25 test)\n  \
dme synth --out synth/ --sources photos/ --camera         (crops of your sharp photographs)\n  \
dme synth --out paper/ --blur-space encoded --noise 0.004   (the paper's protocol)\n  \
dme synth --out big/ --sources photos/ --camera --train 4000 --test 200\n  \
dme synth --out realistic/ --realistic"
)]
pub struct Args {
    /// Output folder: new, or empty (never written over; created when complete).
    #[arg(long)]
    out: PathBuf,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of images (at most 100000).
    #[arg(long, default_value_t = 125)]
    count: usize,
    /// Side of the square images, in pixels (16-4096).
    #[arg(long, default_value_t = 239)]
    size: usize,
    /// The same scenes S times larger (1-8): images of size·S pixels and radii 0.5·S to 6·S px,
    /// for testing large blur (procedural sources render the same scene; photographs give
    /// crops S times larger, so they must be that large).
    #[arg(long, value_name = "S", default_value_t = 1)]
    scale: usize,
    /// Fraction of the images in the test split (stratified by map kind).
    #[arg(long, default_value_t = 0.2)]
    test_fraction: f64,
    /// Number of training images; the rest of --count is test (with --test: replaces --count).
    #[arg(long)]
    train: Option<usize>,
    /// Number of test images (replaces --test-fraction).
    #[arg(long)]
    test: Option<usize>,
    /// Where the lens blurs: linear (light: sources decoded from sRGB, the result developed by
    /// a camera and stored as 8-bit sRGB) or encoded (the stored values, 16-bit, as the
    /// paper's benchmark does).
    #[arg(long, value_name = "SPACE", default_value = "linear")]
    blur_space: BlurSpace,
    /// Develop each image with its own camera: Poisson-Gaussian sensor noise from base ISO to
    /// a phone at high ISO, sometimes sharpening, sometimes JPEG (quality 70-100); each image's
    /// camera is in the manifest (linear blur only). Without it, linear-light images are only
    /// encoded to 8-bit sRGB.
    #[arg(long)]
    camera: bool,
    /// With --camera: share of images with no sensor noise.
    #[arg(long, value_name = "P", default_value_t = CameraOptions::default().clean_share, requires = "camera")]
    clean_share: f64,
    /// With --camera: share of images saved as JPEG.
    #[arg(long, value_name = "P", default_value_t = CameraOptions::default().jpeg_share, requires = "camera")]
    jpeg_share: f64,
    /// With --camera: share of images sharpened by the camera.
    #[arg(long, value_name = "P", default_value_t = CameraOptions::default().sharpen_share, requires = "camera")]
    sharpen_share: f64,
    /// Standard deviation of white noise added to the stored values, on [0, 1] intensities
    /// (--blur-space encoded; the paper's noisy benchmark).
    #[arg(long, default_value_t = 0.0)]
    noise: f32,
    /// Share of the radius draws that fall inside the depth of field and are clamped to 0.5 px,
    /// as in photographs with a subject in focus (0 = radii uniform on [0.5, 6]; at most 0.5).
    #[arg(long, default_value_t = 0.0)]
    in_focus: f32,
    /// Add a fourth kind, in equal numbers with the paper's three: a foreground object cut
    /// from one crop in front of a background from another, each at its own depth, rendered
    /// with occlusion like the RGB-D set (so depth edges are object outlines).
    #[arg(long)]
    layered: bool,
    /// Folder of sharp photographs (searched recursively for PNG/JPEG/TIFF); crops are screened
    /// for sharpness. Default: procedural dead-leaves images.
    #[arg(long)]
    sources: Option<PathBuf>,
    /// Write the realistic set (light-field / RGB-D defocus, clean and noisy) instead.
    #[arg(long, conflicts_with_all = [
        "count", "size", "scale", "test_fraction", "train", "test", "noise", "in_focus", "layered",
        "sources",
        "camera",
    ])]
    realistic: bool,
    /// With --realistic: HCI light-field scenes to refocus (default: the bundled RGB-D scenes).
    #[arg(long, requires = "realistic")]
    lightfield: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The set is written under a temporary name and renamed into place when complete: an
    // interrupted or failed run (a full disk) leaves no half dataset. It never goes into a
    // folder that has files, nor inside the folder it takes its sources from.
    let mut guard = dme::internals::imageio::Protected::new();
    for src in [&args.sources, &args.lightfield].into_iter().flatten() {
        guard.folder(src, "source folder");
    }
    guard.check_output(&args.out, "dataset")?;
    let out = dme::internals::imageio::AtomicDir::create(&args.out)?;
    run_into(&args, out.path())?;
    out.commit()?;
    Ok(())
}

fn run_into(args: &Args, dir: &std::path::Path) -> anyhow::Result<()> {
    if args.realistic {
        let opts = RealisticOptions {
            seed: args.seed,
            lightfield_dir: args.lightfield.clone(),
            blur_space: args.blur_space,
            ..Default::default()
        };
        write_realistic_set(dir, &opts, true)?;
        eprintln!(
            "wrote {}/clean and {}/{}",
            args.out.display(),
            args.out.display(),
            dme::internals::dataset::realistic::noisy_name(args.blur_space)
        );
        return Ok(());
    }
    let (count, test_count) = match (args.train, args.test) {
        (Some(tr), Some(te)) => match tr.checked_add(te) {
            Some(n) => (n, te),
            None => bail!("--train {tr} plus --test {te} is too many images"),
        },
        (Some(tr), None) => {
            if tr > args.count {
                bail!("--train {tr} exceeds --count {}", args.count);
            }
            (args.count, args.count - tr)
        }
        (None, Some(te)) => (args.count, te),
        (None, None) => {
            if !(0.0..=1.0).contains(&args.test_fraction) {
                bail!(
                    "--test-fraction must be within [0, 1], got {}",
                    args.test_fraction
                );
            }
            (args.count, test_count_for(args.count, args.test_fraction))
        }
    };
    let camera = args.camera.then(|| CameraOptions {
        clean_share: args.clean_share,
        jpeg_share: args.jpeg_share,
        sharpen_share: args.sharpen_share,
        ..CameraOptions::default()
    });
    let opts = SynthOptions {
        seed: args.seed,
        blur_space: args.blur_space,
        camera,
        count,
        test_count,
        size: args.size,
        scale: args.scale,
        noise_sigma: args.noise,
        in_focus: args.in_focus,
        layered: args.layered,
        sources: args.sources.clone(),
        ..SynthOptions::default()
    };
    let manifest = write_synthetic_set(dir, &opts, true)?;
    let tests = manifest
        .entries
        .iter()
        .filter(|e| e.split == "test")
        .count();
    eprintln!(
        "wrote {} images ({} train, {tests} test) to {}",
        manifest.entries.len(),
        manifest.entries.len() - tests,
        args.out.display()
    );
    Ok(())
}

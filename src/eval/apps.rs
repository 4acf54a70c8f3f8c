//! Evaluation of the applications on a dataset: deblurring quality (paper Tables 9–10) and
//! blur detection accuracy and precision–recall (Tables 11–12, Figure 13).
//!
//! The maps come from the caller (`maps(entry, method)`), so `dme eval` can reuse maps it
//! already estimated and tests can pass known ones.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::apps::deblur::{deblur_planes, DeblurConfig};
use crate::apps::detect::{
    detection_mask, mask_by_rule, read_mask, truth_mask_from_map, Rule, BLURRED_ABOVE_RADIUS,
    DEFAULT_BETA, DEFAULT_RADIUS,
};
use crate::apps::metrics::{pr_auc, psnr, ssim, Confusion, PrPoint};
use crate::dataset::{Dataset, Entry};
use crate::error::{DmeError, Result};
use crate::imageio::load_image;
use crate::pipeline::Method;
use crate::plane::Plane;

/// Where the maps of the evaluated methods come from.
pub type MapSource<'a> = dyn Fn(&Entry, Method) -> Result<Plane> + 'a;

/// PSNR (dB) and SSIM of one image against its sharp source.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Quality {
    pub psnr: f64,
    pub ssim: f64,
}

impl Quality {
    fn of(test: &[Plane], sharp: &[Plane]) -> Quality {
        Quality {
            psnr: psnr(test, sharp),
            ssim: ssim(test, sharp),
        }
    }

    fn mean(items: impl Iterator<Item = Quality>) -> Quality {
        let (mut p, mut s, mut n) = (0.0, 0.0, 0usize);
        for q in items {
            p += q.psnr;
            s += q.ssim;
            n += 1;
        }
        let n = n.max(1) as f64;
        Quality {
            psnr: p / n,
            ssim: s / n,
        }
    }

    fn cell(&self) -> String {
        format!("{:.2}/{:.3}", self.psnr, self.ssim)
    }
}

/// Settings of [`deblur_evaluation`].
#[derive(Clone, Debug, Default)]
pub struct DeblurEvalOptions {
    /// Only entries of this split (`None` = all entries that have a sharp image).
    pub split: Option<String>,
    pub deblur: DeblurConfig,
    /// Also deblur with the ground-truth map: the best any estimated map can do.
    pub include_true_map: bool,
}

/// One image's row: the blurry input, then one result per column of the report.
#[derive(Clone, Debug, Serialize)]
pub struct DeblurRow {
    pub id: String,
    pub blurry: Quality,
    pub deblurred: Vec<Quality>,
}

/// Deblurring results (Tables 9–10): per image and on average, with the gain over the input.
#[derive(Clone, Debug, Serialize)]
pub struct DeblurReport {
    /// Column names: the methods' names, and "true map" when requested.
    pub columns: Vec<String>,
    pub rows: Vec<DeblurRow>,
    pub mean_blurry: Quality,
    pub mean: Vec<Quality>,
    /// mean − mean_blurry per column.
    pub gain: Vec<Quality>,
    /// The deconvolution's settings (λ, α, solver, map erosion, in-focus blur).
    pub settings: DeblurConfig,
    /// PSNR over the pixels whose true radius lies in one bin, pooled over the images: where
    /// deblurring gains or loses.
    pub by_radius: Vec<DeblurBin>,
}

/// One bin of true radii ([`crate::eval::RADIUS_BIN_EDGES`]): its share of the pixels and the
/// PSNR of the blurry input and of each column over those pixels.
#[derive(Clone, Debug, Serialize)]
pub struct DeblurBin {
    pub bin: String,
    pub share: f64,
    pub blurry_psnr: f64,
    pub psnr: Vec<f64>,
}

/// Squared errors summed per true-radius bin (over pixels and channels), and the counts.
#[derive(Clone, Debug)]
struct BinnedError {
    sq: Vec<f64>,
    samples: Vec<u64>,
}

impl BinnedError {
    fn new() -> BinnedError {
        let n = crate::eval::RADIUS_BIN_EDGES.len() + 1;
        BinnedError {
            sq: vec![0.0; n],
            samples: vec![0; n],
        }
    }

    /// Add the squared errors of `test` against `sharp` (clamped to [0, 1], as PSNR does).
    fn add(&mut self, test: &[Plane], sharp: &[Plane], truth: &Plane) {
        for (t, s) in test.iter().zip(sharp) {
            for ((&p, &q), &r) in t.data.iter().zip(&s.data).zip(&truth.data) {
                let k = crate::eval::RadiusBins::bin_of(r);
                let d = p.clamp(0.0, 1.0) as f64 - q.clamp(0.0, 1.0) as f64;
                self.sq[k] += d * d;
                self.samples[k] += 1;
            }
        }
    }

    fn psnr(&self, k: usize) -> f64 {
        -10.0 * (self.sq[k] / self.samples[k].max(1) as f64).log10()
    }
}

/// Deblur every entry that has a `sharp` image with every method's map and score the results.
pub fn deblur_evaluation(
    ds: &Dataset,
    maps: &MapSource,
    methods: &[Method],
    options: &DeblurEvalOptions,
) -> Result<DeblurReport> {
    let mut columns: Vec<String> = methods.iter().map(|m| m.name().to_string()).collect();
    if options.include_true_map {
        columns.push("true map".into());
    }
    let mut rows = Vec::new();
    let mut binned_blurry = BinnedError::new();
    let mut binned = vec![BinnedError::new(); columns.len()];
    for entry in ds.split(options.split.as_deref()) {
        let Some(sharp_file) = &entry.sharp else {
            continue;
        };
        let blurry = load_image(&ds.image_path(entry))?;
        let sharp_path = ds.dir.join(sharp_file);
        let sharp = load_image(&sharp_path)?;
        if sharp.channels.len() != blurry.channels.len()
            || !sharp.channels[0].same_size(&blurry.channels[0])
        {
            return Err(DmeError::dataset(
                &sharp_path,
                format!(
                    "entry '{}': sharp image is {}×{}×{}, the input {}×{}×{}",
                    entry.id,
                    sharp.width(),
                    sharp.height(),
                    sharp.channels.len(),
                    blurry.width(),
                    blurry.height(),
                    blurry.channels.len()
                ),
            ));
        }
        let truth = ds.ground_truth(entry)?;
        binned_blurry.add(&blurry.channels, &sharp.channels, &truth);
        let mut deblurred = Vec::with_capacity(columns.len());
        let mut score = |map: Plane| -> Result<()> {
            let (out, _) = deblur_planes(&blurry.channels, &map, &options.deblur)?;
            deblurred.push(Quality::of(&out, &sharp.channels));
            binned[deblurred.len() - 1].add(&out, &sharp.channels, &truth);
            Ok(())
        };
        for &m in methods {
            score(maps(entry, m)?)?;
        }
        if options.include_true_map {
            score(truth.clone())?;
        }
        rows.push(DeblurRow {
            id: entry.id.clone(),
            blurry: Quality::of(&blurry.channels, &sharp.channels),
            deblurred,
        });
    }
    if rows.is_empty() {
        return Err(DmeError::dataset(
            &ds.dir,
            "no entry has a 'sharp' image: deblurring cannot be scored",
        ));
    }
    let mean_blurry = Quality::mean(rows.iter().map(|r| r.blurry));
    let mean: Vec<Quality> = (0..columns.len())
        .map(|c| Quality::mean(rows.iter().map(|r| r.deblurred[c])))
        .collect();
    let gain = mean
        .iter()
        .map(|q| Quality {
            psnr: q.psnr - mean_blurry.psnr,
            ssim: q.ssim - mean_blurry.ssim,
        })
        .collect();
    let all: u64 = binned_blurry.samples.iter().sum();
    let by_radius = (0..binned_blurry.samples.len())
        .filter(|&k| binned_blurry.samples[k] > 0)
        .map(|k| DeblurBin {
            bin: crate::eval::RadiusBins::label(k),
            share: binned_blurry.samples[k] as f64 / all.max(1) as f64,
            blurry_psnr: binned_blurry.psnr(k),
            psnr: binned.iter().map(|b| b.psnr(k)).collect(),
        })
        .collect();
    Ok(DeblurReport {
        columns,
        rows,
        mean_blurry,
        mean,
        gain,
        settings: options.deblur.clone(),
        by_radius,
    })
}

impl DeblurReport {
    /// The report as a text table, PSNR/SSIM per cell, like the paper's Tables 9–10.
    pub fn table(&self) -> String {
        let mut header = vec!["image".to_string(), "blurry".to_string()];
        header.extend(self.columns.iter().cloned());
        let mut lines: Vec<Vec<String>> = vec![header];
        for r in &self.rows {
            let mut l = vec![r.id.clone(), r.blurry.cell()];
            l.extend(r.deblurred.iter().map(Quality::cell));
            lines.push(l);
        }
        let mut mean = vec!["mean".to_string(), self.mean_blurry.cell()];
        mean.extend(self.mean.iter().map(Quality::cell));
        lines.push(mean);
        let mut gain = vec!["gain".to_string(), "-/-".to_string()];
        gain.extend(
            self.gain
                .iter()
                .map(|g| format!("{:+.2}/{:+.3}", g.psnr, g.ssim)),
        );
        lines.push(gain);
        let mut bins = vec![{
            let mut h = vec!["true r".to_string(), "blurry".to_string()];
            h.extend(self.columns.iter().cloned());
            h
        }];
        for b in &self.by_radius {
            let mut l = vec![
                format!("{} ({:.0} %)", b.bin, 100.0 * b.share),
                format!("{:.2}", b.blurry_psnr),
            ];
            l.extend(
                b.psnr
                    .iter()
                    .map(|p| format!("{p:.2} ({:+.2})", p - b.blurry_psnr)),
            );
            bins.push(l);
        }
        let c = &self.settings;
        let b_from = match c.map_erosion {
            0 => "the map as given".to_string(),
            k => format!("the map eroded over {0}×{0}", 2 * k + 1),
        };
        format!(
            "Deblurring (λ = {}, α = {}, {} IRLS passes; B from {b_from}, in-focus blur {} px), \
             PSNR (dB)/SSIM against the sharp image\n{}\n\
             PSNR (dB) over the pixels of each true-radius bin, all images pooled (gain)\n{}",
            c.lambda,
            c.alpha,
            c.irls_passes,
            c.in_focus_blur,
            layout(&lines),
            layout(&bins)
        )
    }
}

/// Where the ground-truth detection masks come from.
#[derive(Clone, Debug)]
pub enum TruthMasks {
    /// From the dataset's ground-truth maps: blurred where r > the radius.
    FromMaps { blurred_above: f32 },
    /// Binary mask images in a folder (255 = blurred, CUHK), matched by the file stem of the
    /// entry's image (or its id).
    Folder(PathBuf),
}

impl Default for TruthMasks {
    fn default() -> Self {
        TruthMasks::FromMaps {
            blurred_above: BLURRED_ABOVE_RADIUS,
        }
    }
}

/// Settings of [`detect_evaluation`].
#[derive(Clone, Debug)]
pub struct DetectEvalOptions {
    pub split: Option<String>,
    pub truth: TruthMasks,
    /// β is swept over `steps + 1` evenly spaced values in [0, 1].
    pub beta_steps: usize,
    /// The rules whose accuracy is reported beside each image's best threshold.
    pub rules: Vec<Rule>,
}

impl Default for DetectEvalOptions {
    fn default() -> Self {
        DetectEvalOptions {
            split: None,
            truth: TruthMasks::default(),
            beta_steps: 100,
            rules: vec![
                Rule::Beta(DEFAULT_BETA),
                Rule::Radius(1.0),
                Rule::Radius(DEFAULT_RADIUS),
                Rule::Radius(2.0),
                Rule::Otsu,
            ],
        }
    }
}

/// Mean accuracy of one rule, and its distance to the best threshold of every image.
#[derive(Clone, Debug, Serialize)]
pub struct RuleAccuracy {
    pub rule: String,
    pub accuracy: f64,
}

/// One method's detection results: the β of best mean accuracy (Table 11), the area under the
/// mean precision–recall curve (Table 12) and the curve itself (Figure 13).
#[derive(Clone, Debug, Serialize)]
pub struct MethodDetection {
    pub method: String,
    pub best_beta: f64,
    pub best_accuracy: f64,
    pub auc: f64,
    pub curve: Vec<PrPoint>,
    /// Mean accuracy of each rule at its fixed setting.
    pub rules: Vec<RuleAccuracy>,
    /// Mean over images of each image's best accuracy over every threshold (an oracle).
    pub per_image_best: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct DetectReport {
    pub images: usize,
    /// How the ground truth was made, in words.
    pub truth: String,
    pub methods: Vec<MethodDetection>,
}

/// Sweep β for every method over the dataset; precision, recall and accuracy are averaged over
/// the images at each β (the paper's "average" curves).
pub fn detect_evaluation(
    ds: &Dataset,
    maps: &MapSource,
    methods: &[Method],
    options: &DetectEvalOptions,
) -> Result<DetectReport> {
    let betas: Vec<f64> = (0..=options.beta_steps.max(1))
        .map(|i| i as f64 / options.beta_steps.max(1) as f64)
        .collect();
    let entries: Vec<&Entry> = ds.split(options.split.as_deref()).collect();
    if entries.is_empty() {
        return Err(DmeError::dataset(&ds.dir, "no entries to evaluate"));
    }
    let truths = entries
        .iter()
        .map(|e| truth_mask(ds, e, &options.truth))
        .collect::<Result<Vec<Plane>>>()?;
    let mut results = Vec::new();
    for &method in methods {
        // Sums over images of precision, recall, accuracy at every β.
        let mut sums = vec![[0.0f64; 3]; betas.len()];
        let mut rule_sums = vec![0.0f64; options.rules.len()];
        let mut oracle = 0.0f64;
        for (entry, truth) in entries.iter().zip(&truths) {
            let map = maps(entry, method)?;
            if !map.same_size(truth) {
                return Err(DmeError::dataset(
                    ds.image_path(entry),
                    format!(
                        "entry '{}': {method} map is {}×{}, the ground-truth mask {}×{}",
                        entry.id, map.width, map.height, truth.width, truth.height
                    ),
                ));
            }
            for (s, &beta) in sums.iter_mut().zip(&betas) {
                let c = Confusion::of(&detection_mask(&map, beta as f32), truth);
                s[0] += c.precision();
                s[1] += c.recall();
                s[2] += c.accuracy();
            }
            for (s, rule) in rule_sums.iter_mut().zip(&options.rules) {
                *s += Confusion::of(&mask_by_rule(&map, rule), truth).accuracy();
            }
            oracle += best_threshold_accuracy(&map, truth);
        }
        let n = entries.len() as f64;
        let curve: Vec<PrPoint> = sums
            .iter()
            .zip(&betas)
            .map(|(s, &beta)| PrPoint {
                beta,
                precision: s[0] / n,
                recall: s[1] / n,
                accuracy: s[2] / n,
            })
            .collect();
        let best = curve
            .iter()
            .copied()
            .reduce(|a, b| if b.accuracy > a.accuracy { b } else { a })
            .expect("at least one β");
        results.push(MethodDetection {
            method: method.name().to_string(),
            best_beta: best.beta,
            best_accuracy: best.accuracy,
            auc: pr_auc(&curve),
            curve,
            rules: options
                .rules
                .iter()
                .zip(&rule_sums)
                .map(|(r, s)| RuleAccuracy {
                    rule: r.name(),
                    accuracy: s / n,
                })
                .collect(),
            per_image_best: oracle / n,
        });
    }
    let truth = match &options.truth {
        TruthMasks::FromMaps { blurred_above } => {
            format!("blurred where the true radius > {blurred_above} px")
        }
        TruthMasks::Folder(dir) => format!("masks in {}", dir.display()),
    };
    Ok(DetectReport {
        images: entries.len(),
        truth,
        methods: results,
    })
}

/// The best accuracy any threshold reaches on one image (every distinct map value tried, by
/// sorting the pixels once).
fn best_threshold_accuracy(map: &Plane, truth: &Plane) -> f64 {
    let mut pairs: Vec<(f32, bool)> = map
        .data
        .iter()
        .zip(&truth.data)
        .map(|(&d, &t)| (d, t > 0.5))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = pairs.len() as f64;
    let blurred = pairs.iter().filter(|p| p.1).count() as f64;
    // τ below every value: everything blurred, accuracy = share of blurred pixels.
    let (mut correct, mut best) = (blurred, blurred);
    let mut i = 0;
    while i < pairs.len() {
        let v = pairs[i].0;
        while i < pairs.len() && pairs[i].0 == v {
            correct += if pairs[i].1 { -1.0 } else { 1.0 };
            i += 1;
        }
        best = best.max(correct);
    }
    best / n
}

fn truth_mask(ds: &Dataset, entry: &Entry, truth: &TruthMasks) -> Result<Plane> {
    match truth {
        TruthMasks::FromMaps { blurred_above } => Ok(truth_mask_from_map(
            &ds.ground_truth(entry)?,
            *blurred_above,
        )),
        TruthMasks::Folder(dir) => {
            let path = find_mask(dir, entry).ok_or_else(|| {
                DmeError::dataset(
                    dir,
                    format!(
                        "no mask for entry '{}' (looked for {}.png/.bmp/.jpg/.tif and {}.*)",
                        entry.id,
                        stem(&entry.image),
                        entry.id
                    ),
                )
            })?;
            read_mask(&path)
        }
    }
}

fn stem(file: &str) -> String {
    Path::new(file)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn find_mask(dir: &Path, entry: &Entry) -> Option<PathBuf> {
    const EXTS: [&str; 6] = ["png", "bmp", "jpg", "jpeg", "tif", "tiff"];
    [stem(&entry.image), entry.id.clone()]
        .iter()
        .flat_map(|s| EXTS.iter().map(move |e| dir.join(format!("{s}.{e}"))))
        .find(|p| p.is_file())
}

impl DetectReport {
    /// Tables 11–12 in one: best β, its mean accuracy, and the PR-curve area per method.
    pub fn table(&self) -> String {
        let mut lines = vec![vec![
            "method".to_string(),
            "best β".to_string(),
            "accuracy".to_string(),
            "PR-AUC".to_string(),
        ]];
        for m in &self.methods {
            lines.push(vec![
                m.method.clone(),
                format!("{:.2}", m.best_beta),
                format!("{:.3}", m.best_accuracy),
                format!("{:.3}", m.auc),
            ]);
        }
        // Accuracy of every rule at its fixed setting, beside each image's best threshold.
        let mut rules = vec![vec!["method".to_string()]];
        if let Some(first) = self.methods.first() {
            rules[0].extend(first.rules.iter().map(|r| r.rule.clone()));
            rules[0].push("best per image".into());
        }
        for m in &self.methods {
            let mut row = vec![m.method.clone()];
            row.extend(m.rules.iter().map(|r| format!("{:.3}", r.accuracy)));
            row.push(format!("{:.3}", m.per_image_best));
            rules.push(row);
        }
        format!(
            "Blur detection on {} images (ground truth: {})\n{}\nAccuracy by rule (dme detect --rule):\n{}",
            self.images,
            self.truth,
            layout(&lines),
            layout(&rules)
        )
    }
}

/// The rows as a Markdown table, the first row its header: every `dme eval` table is built
/// by the same function.
fn layout(lines: &[Vec<String>]) -> String {
    match lines.split_first() {
        Some((header, rows)) => super::table::markdown(header, rows),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blur::SpatialBlur;
    use crate::dataset::Manifest;
    use crate::imageio::{write_color_png, write_exr};

    /// Two RGB entries: left half in focus (r 0.5), right half blurred (r 3), with sharp sources.
    fn tiny_dataset(dir: &Path) -> Dataset {
        let (w, h) = (40, 32);
        let map = Plane::from_fn(w, h, |x, _| if x < w / 2 { 0.5 } else { 3.0 });
        let blur = SpatialBlur::new(&map).unwrap();
        let mut entries = Vec::new();
        for i in 0..2 {
            let sharp: Vec<Plane> = (0..3)
                .map(|c| {
                    Plane::from_fn(w, h, |x, y| {
                        if ((x + i) / 5 + y / 4 + c) % 2 == 0 {
                            0.8
                        } else {
                            0.2
                        }
                    })
                })
                .collect();
            let blurry: Vec<Plane> = sharp.iter().map(|p| blur.blur(p)).collect();
            let id = format!("img{i}");
            write_color_png(&dir.join(format!("{id}.png")), &blurry, 8).unwrap();
            write_color_png(&dir.join(format!("{id}-sharp.png")), &sharp, 8).unwrap();
            write_exr(&dir.join(format!("{id}.exr")), &map).unwrap();
            entries.push(Entry {
                id: id.clone(),
                image: format!("{id}.png"),
                ground_truth: format!("{id}.exr"),
                kind: "piecewise".into(),
                split: "test".into(),
                sharp: Some(format!("{id}-sharp.png")),
                noise_sigma: 0.0,
                condition: None,
                camera: None,
            });
        }
        let manifest = Manifest {
            version: crate::dataset::manifest::MANIFEST_VERSION,
            transfer: None,
            name: "tiny".into(),
            generator: serde_json::Value::Null,
            entries,
        };
        Dataset::write_manifest(dir, &manifest).unwrap();
        Dataset::open(dir).unwrap()
    }

    /// `ml` gets the true map, `ml1` a flat map (no blur, nothing detectable).
    fn maps(ds: &Dataset) -> impl Fn(&Entry, Method) -> Result<Plane> + '_ {
        move |e: &Entry, m: Method| {
            let truth = ds.ground_truth(e)?;
            Ok(match m {
                Method::Ml => truth,
                _ => Plane::filled(truth.width, truth.height, 0.5),
            })
        }
    }

    #[test]
    fn deblurring_with_the_true_map_gains_and_a_flat_map_does_not() {
        let dir = tempfile::tempdir().unwrap();
        let ds = tiny_dataset(dir.path());
        let opts = DeblurEvalOptions {
            include_true_map: true,
            ..DeblurEvalOptions::default()
        };
        let report = deblur_evaluation(&ds, &maps(&ds), &[Method::Ml, Method::Ml1], &opts).unwrap();
        assert_eq!(report.columns, vec!["ml", "ml1", "true map"]);
        assert_eq!(report.rows.len(), 2);
        assert!(report.gain[0].psnr > 1.0, "{}", report.table());
        assert!(report.gain[1].psnr.abs() < 0.5, "{}", report.table());
        assert_eq!(report.mean[0], report.mean[2]);
        // Per true-radius bin: half the pixels in focus, half at r = 3. The true map gains on
        // the blurred half; the flat map leaves the blurred half as it was, and both keep the
        // in-focus half (exact in the gather-blurred input) within rounding.
        let bins = &report.by_radius;
        assert_eq!(bins.len(), 2, "{}", report.table());
        assert_eq!(
            (bins[0].bin.as_str(), bins[1].bin.as_str()),
            ("< 1", "3–4.5")
        );
        assert!(bins.iter().all(|b| (b.share - 0.5).abs() < 1e-12));
        assert!(
            bins[1].psnr[0] > bins[1].blurry_psnr + 1.0,
            "{}",
            report.table()
        );
        assert!(
            (bins[1].psnr[1] - bins[1].blurry_psnr).abs() < 0.5,
            "{}",
            report.table()
        );
        assert!(
            bins[0].psnr[0] > 50.0 && bins[0].psnr[1] > 50.0,
            "{}",
            report.table()
        );
        let table = report.table();
        assert!(table.contains("gain") && table.contains("img1"), "{table}");
        assert!(
            table.contains("true-radius bin") && table.contains("3–4.5 (50 %)"),
            "{table}"
        );
        serde_json::to_string(&report).unwrap();
    }

    #[test]
    fn detection_with_the_true_map_is_perfect_and_a_flat_map_finds_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let ds = tiny_dataset(dir.path());
        let report = detect_evaluation(
            &ds,
            &maps(&ds),
            &[Method::Ml, Method::Ml1],
            &DetectEvalOptions::default(),
        )
        .unwrap();
        let (truth, flat) = (&report.methods[0], &report.methods[1]);
        assert_eq!(truth.best_accuracy, 1.0);
        // Any β < 1 separates 0.5 from 3; the first best one is β = 0.
        assert_eq!(truth.best_beta, 0.0);
        assert!((truth.auc - 1.0).abs() < 1e-12, "{}", report.table());
        // A flat map detects nothing: accuracy = the sharp half, recall 0, precision 1 → AUC 0.
        assert!((flat.best_accuracy - 0.5).abs() < 1e-12);
        assert!(flat.auc.abs() < 1e-12, "{}", report.table());
        assert_eq!(truth.curve.len(), 101);
    }

    #[test]
    fn masks_from_a_folder_are_matched_by_stem() {
        let dir = tempfile::tempdir().unwrap();
        let ds = tiny_dataset(dir.path());
        let masks = dir.path().join("masks");
        std::fs::create_dir(&masks).unwrap();
        // Mark everything blurred in img0 only: ml's detection is then half right there.
        crate::apps::detect::write_mask(&masks.join("img0.png"), &Plane::filled(40, 32, 1.0))
            .unwrap();
        let opts = DetectEvalOptions {
            truth: TruthMasks::Folder(masks.clone()),
            ..DetectEvalOptions::default()
        };
        let err = detect_evaluation(&ds, &maps(&ds), &[Method::Ml], &opts).unwrap_err();
        assert!(err.to_string().contains("img1"), "{err}");
        let truth = ds.ground_truth(&ds.manifest.entries[1]).unwrap();
        crate::apps::detect::write_mask(
            &masks.join("img1.png"),
            &truth_mask_from_map(&truth, BLURRED_ABOVE_RADIUS),
        )
        .unwrap();
        let report = detect_evaluation(&ds, &maps(&ds), &[Method::Ml], &opts).unwrap();
        // β = 0 marks the right half: img0 half right, img1 all right → 0.75 mean accuracy.
        assert!((report.methods[0].best_accuracy - 0.75).abs() < 1e-12);
    }
}

//! Growing the trees: the gradient-norm split criterion of docs/DESIGN.md §5 on a pixel
//! sub-sample, with random candidate tests and thresholds from the node's data,
//! histogram-binned.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::factors::{anchor_range, factor_gradient, project_leaf, FactorLayout};
use super::objective::ImageState;
use super::tree::{SplitTest, Tree};

/// Deterministic 64-bit mix (splitmix64 finaliser).
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What the split search of one round needs to know.
pub struct SplitSettings {
    pub seed: u64,
    pub candidates: usize,
    pub thresholds: usize,
    pub min_samples_unary: usize,
    pub min_samples_pairwise: usize,
    pub sample_rate: f32,
    /// Most samples a leaf's split search reads (0: all); a larger leaf is thinned evenly.
    pub samples_per_leaf: usize,
    pub lambda_min: f32,
    pub lambda_max: f32,
    pub channels: usize,
}

/// Factor samples of one leaf: (image, pixel) and their gradient contributions.
#[derive(Default)]
struct LeafSamples {
    at: Vec<(u32, u32)>,
    grads: Vec<f32>,
}

/// Find the best split of every splittable leaf of type `t`. The μ and λ stored in `images`
/// must be those of the current parameters.
pub fn best_splits(
    images: &[ImageState],
    layout: &FactorLayout,
    t: usize,
    tree: &Tree,
    s: &SplitSettings,
) -> Vec<(u32, SplitTest)> {
    let pd = layout.param_dim(t);
    let mut per_leaf: Vec<LeafSamples> =
        (0..tree.leaves()).map(|_| LeafSamples::default()).collect();
    let mut contrib = vec![0.0f32; pd];
    let (dx, dy) = layout.offsets[t];
    let threshold = (s.sample_rate as f64 * u64::MAX as f64) as u64;
    for (i, img) in images.iter().enumerate() {
        let (w, h) = (img.width, img.height);
        let (x0, x1, y0, y1) = anchor_range(dx, dy, w, h);
        let shift = dy as isize * w as isize + dx as isize;
        let key = mix(s.seed ^ mix((t as u64) << 32 | i as u64));
        for y in y0..y1 {
            for x in x0..x1 {
                let p = y * w + x;
                if s.sample_rate < 1.0 && mix(key ^ p as u64) > threshold {
                    continue;
                }
                let q = (p as isize + shift) as usize;
                factor_gradient(
                    layout,
                    t,
                    &img.inputs.basis_maps,
                    &img.mu,
                    &img.lambda,
                    p,
                    q,
                    &mut contrib,
                );
                let ls = &mut per_leaf[img.leaves[t][p] as usize];
                ls.at.push((i as u32, p as u32));
                ls.grads.extend_from_slice(&contrib);
            }
        }
    }
    let min_full = if t == 0 {
        s.min_samples_unary
    } else {
        s.min_samples_pairwise
    };
    let min_sampled = ((min_full as f32 * s.sample_rate).ceil() as usize).max(4);
    per_leaf
        .into_par_iter()
        .enumerate()
        .filter_map(|(leaf, ls)| {
            if ls.at.len() < 2 * min_sampled {
                return None;
            }
            let theta = &tree.params[leaf * pd..][..pd];
            let rng_seed = mix(s.seed ^ mix(((t as u64) << 40) ^ (leaf as u64) ^ 0xA5A5));
            let (ls, kept) = thin(ls, pd, s.samples_per_leaf);
            let min_sampled = ((min_sampled as f64 * kept).ceil() as usize).max(2);
            let rate = s.sample_rate as f64 * kept;
            best_split_of_leaf(
                images,
                &ls,
                theta,
                t == 0,
                pd,
                min_sampled,
                rate,
                rng_seed,
                s,
            )
            .map(|test| (leaf as u32, test))
        })
        .collect()
}

/// Every k-th sample of a leaf with more than `cap` (k = ⌈n / cap⌉), and the share kept. The
/// root's split statistics are as well estimated from a few thousand samples as from the
/// hundreds of thousands a large dataset gives it; the deep rounds' small leaves are kept whole.
fn thin(ls: LeafSamples, pd: usize, cap: usize) -> (LeafSamples, f64) {
    let n = ls.at.len();
    if cap == 0 || n <= cap {
        return (ls, 1.0);
    }
    let stride = n.div_ceil(cap);
    let at: Vec<(u32, u32)> = ls.at.iter().step_by(stride).copied().collect();
    let mut grads = Vec::with_capacity(at.len() * pd);
    for k in (0..n).step_by(stride) {
        grads.extend_from_slice(&ls.grads[k * pd..(k + 1) * pd]);
    }
    let kept = at.len() as f64 / n as f64;
    (LeafSamples { at, grads }, kept)
}

/// ‖P(θ − G) − θ‖² for one side of a split.
fn side_score(
    theta: &[f32],
    g: &[f64],
    inv_rate: f64,
    unary: bool,
    lo: f32,
    hi: f32,
    buf: &mut [f32],
) -> f64 {
    for ((b, &th), &gi) in buf.iter_mut().zip(theta).zip(g) {
        *b = (th as f64 - gi * inv_rate) as f32;
    }
    project_leaf(buf, unary, lo, hi);
    buf.iter()
        .zip(theta)
        .map(|(&b, &th)| ((b - th) as f64).powi(2))
        .sum()
}

fn best_split_of_leaf(
    images: &[ImageState],
    ls: &LeafSamples,
    theta: &[f32],
    unary: bool,
    pd: usize,
    min_sampled: usize,
    sample_rate: f64,
    rng_seed: u64,
    s: &SplitSettings,
) -> Option<SplitTest> {
    let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
    let n = ls.at.len();
    let inv_rate = 1.0 / sample_rate;
    let mut values = vec![0.0f32; n];
    let mut buf = vec![0.0f32; pd];
    let nb = s.thresholds + 1;
    let mut hist = vec![0.0f64; nb * pd];
    let mut counts = vec![0usize; nb];
    let mut total = vec![0.0f64; pd];
    for k in 0..n {
        for j in 0..pd {
            total[j] += ls.grads[k * pd + j] as f64;
        }
    }
    // Each sample's image and coordinates, once: every candidate reads them.
    let coords: Vec<(u32, u32, u32)> = ls
        .at
        .iter()
        .map(|&(img, p)| {
            let w = images[img as usize].width as u32;
            (img, p % w, p / w)
        })
        .collect();
    let mut best: Option<(f64, SplitTest)> = None;
    let offset = |rng: &mut ChaCha8Rng| -> (i8, i8) {
        if rng.random_bool(0.5) {
            (0, 0)
        } else {
            (rng.random_range(-10..=10), rng.random_range(-10..=10))
        }
    };
    for _ in 0..s.candidates {
        let channel = rng.random_range(0..s.channels) as u16;
        let o1 = offset(&mut rng);
        let o2 = if rng.random_bool(0.5) {
            let mut o = offset(&mut rng);
            if o == o1 {
                o = (o1.0.wrapping_add(1).clamp(-10, 10), o1.1);
            }
            Some(o)
        } else {
            None
        };
        let mut test = SplitTest {
            channel,
            o1,
            o2,
            threshold: 0.0,
        };
        for (v, &(img, x, y)) in values.iter_mut().zip(&coords) {
            *v = test.value(
                &images[img as usize].inputs.channels,
                x as usize,
                y as usize,
            );
        }
        // Thresholds: quantiles of (a strided subset of) the node's values.
        let stride = (n / 1024).max(1);
        let mut sub: Vec<f32> = values.iter().step_by(stride).copied().collect();
        sub.sort_by(|a, b| a.total_cmp(b));
        let mut ths: Vec<f32> = (0..s.thresholds)
            .map(|j| {
                sub[((j as f64 + 0.5) / s.thresholds as f64 * sub.len() as f64) as usize
                    % sub.len()]
            })
            .collect();
        ths.dedup();
        if ths.is_empty() || sub[0] == *sub.last().unwrap() {
            continue;
        }
        hist[..(ths.len() + 1) * pd]
            .iter_mut()
            .for_each(|v| *v = 0.0);
        counts[..ths.len() + 1].iter_mut().for_each(|v| *v = 0);
        for (k, &v) in values.iter().enumerate() {
            let b = ths.partition_point(|&th| th <= v);
            counts[b] += 1;
            let row = &mut hist[b * pd..(b + 1) * pd];
            for (h, &g) in row.iter_mut().zip(&ls.grads[k * pd..(k + 1) * pd]) {
                *h += g as f64;
            }
        }
        // Threshold j sends bins 0..=j left.
        let mut left = vec![0.0f64; pd];
        let mut right = vec![0.0f64; pd];
        let mut nl = 0usize;
        for (j, &th) in ths.iter().enumerate() {
            nl += counts[j];
            for d in 0..pd {
                left[d] += hist[j * pd + d];
            }
            let nr = n - nl;
            if nl < min_sampled || nr < min_sampled {
                continue;
            }
            for d in 0..pd {
                right[d] = total[d] - left[d];
            }
            let score = (side_score(
                theta,
                &left,
                inv_rate,
                unary,
                s.lambda_min,
                s.lambda_max,
                &mut buf,
            ) + side_score(
                theta,
                &right,
                inv_rate,
                unary,
                s.lambda_min,
                s.lambda_max,
                &mut buf,
            ))
            .sqrt();
            if best.as_ref().is_none_or(|(b, _)| score > *b) {
                test.threshold = th;
                best = Some((score, test));
            }
        }
    }
    best.filter(|(score, _)| *score > 1e-12).map(|(_, t)| t)
}

/// Apply the chosen splits of type `t` to its tree and to the leaf maps of every image.
pub fn apply_splits(
    tree: &mut Tree,
    t: usize,
    splits: &[(u32, SplitTest)],
    image_sets: &mut [&mut [ImageState]],
) {
    let mut route: Vec<Option<(SplitTest, u32)>> = vec![None; tree.leaves()];
    for &(leaf, test) in splits {
        let right = tree.split_leaf(leaf, test);
        route[leaf as usize] = Some((test, right));
    }
    for set in image_sets.iter_mut() {
        set.par_iter_mut().for_each(|img| {
            let w = img.width;
            let channels = &img.inputs.channels;
            for (p, leaf) in img.leaves[t].iter_mut().enumerate() {
                if let Some(Some((test, right))) = route.get(*leaf as usize) {
                    if !test.goes_left(channels, p % w, p / w) {
                        *leaf = *right as super::tree::LeafIndex;
                    }
                }
            }
        });
    }
}

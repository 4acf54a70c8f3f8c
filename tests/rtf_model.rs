//! RTF training on a tiny constructed problem: uniform-blur accuracy, monotone growth,
//! eigenvalue bounds, determinism across thread counts, and the model file format.

use dme::internals::rtf::factors::leaf_eigenvalues;
use dme::internals::rtf::{self, BaseInputs, Model, Preset, RtfConfig, TrainSample};
use dme::Plane;

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// An image of uniform blur `r` whose feature is r plus noise, with a decoy second maximum.
fn sample(id: usize, r: f32, size: usize) -> TrainSample {
    let mut rng = Lcg(id as u64 * 7919 + 13);
    let noisy = |rng: &mut Lcg, s: f32| {
        Plane::from_fn(size, size, |_, _| (r + s * rng.next()).clamp(0.5, 6.0))
    };
    TrainSample {
        id: format!("img{id}"),
        base: BaseInputs::compute_from_parts(
            vec![
                noisy(&mut rng, 0.6),
                Plane::from_fn(size, size, |_, _| 3.25 + 2.75 * rng.next()),
            ],
            vec![
                Plane::new(size, size),
                Plane::from_fn(size, size, |_, _| -1.0 + 0.5 * rng.next()),
            ],
        ),
        ground_truth: Plane::filled(size, size, r),
    }
}

/// A split test on the first channel at the factor's own pixel.
fn tree_test() -> rtf::tree::SplitTest {
    rtf::tree::SplitTest {
        channel: 0,
        o1: (0, 0),
        o2: None,
        threshold: 2.0,
    }
}

fn tiny_config() -> RtfConfig {
    let mut cfg = Preset::Tiny.config();
    cfg.likelihood.k = 2;
    cfg.channels.local_stats = false;
    cfg
}

fn tiny_data() -> (Vec<TrainSample>, Vec<TrainSample>) {
    let radii = [0.8f32, 1.5, 2.2, 3.0, 3.7, 4.5, 5.2, 5.8];
    let train = radii
        .iter()
        .enumerate()
        .map(|(i, &r)| sample(i, r, 20))
        .collect();
    let val = [1.2f32, 4.0]
        .iter()
        .enumerate()
        .map(|(i, &r)| sample(100 + i, r, 20))
        .collect();
    (train, val)
}

fn train_tiny(cfg: &RtfConfig) -> (Model, rtf::TrainReport) {
    let (train, val) = tiny_data();
    rtf::train(cfg, train, val, &mut |_| {}).expect("training succeeds")
}

#[test]
fn tiny_model_predicts_uniform_blur_and_obeys_its_invariants() {
    let cfg = tiny_config();
    let (model, report) = train_tiny(&cfg);

    // Adding a level never raises the training loss.
    for st in &report.stages {
        for w in st.history.windows(2) {
            assert!(
                w[1].train_loss <= w[0].train_loss * (1.0 + 1e-5),
                "loss rose: {:?}",
                st.history
            );
        }
        assert!(st.history.len() >= 2, "trees grew at least one level");
    }
    assert!(
        report.stages[0].history.last().unwrap().train_loss
            < report.stages[0].history[0].train_loss
    );

    // Every Q within its eigenvalue bounds (up to f32 storage of the entries).
    for stage in &model.stages {
        for (t, tree) in stage.trees.iter().enumerate() {
            for leaf in tree.params.chunks(tree.param_dim) {
                let n = leaf.len();
                let slack = 2.4e-7
                    * leaf[n.saturating_sub(3)..]
                        .iter()
                        .map(|v| v.abs() as f64)
                        .sum::<f64>();
                for ev in leaf_eigenvalues(leaf, t == 0) {
                    assert!(
                        ev >= cfg.lambda_min as f64 - slack && ev <= cfg.lambda_max as f64 + slack,
                        "{ev}"
                    );
                }
            }
        }
    }

    // Uniform blur on unseen images, within 0.3.
    for (i, &r) in [1.0f32, 2.7, 4.9].iter().enumerate() {
        let s = sample(500 + i, r, 24);
        let (map, stats) = model.predict_base(&s.base);
        assert!(
            stats.iter().all(|st| st.relative_residual <= 1e-6),
            "{stats:?}"
        );
        let mae = map.data.iter().map(|v| (v - r).abs()).sum::<f32>() / map.len() as f32;
        assert!(mae <= 0.3, "r = {r}: MAE {mae}");
        assert!(map
            .data
            .iter()
            .all(|v| v.is_finite() && (0.5..=6.0).contains(v)));
    }

    // File round trip is exact, and bad files are refused with a reason.
    let bytes = rtf::file::encode(&model);
    assert_eq!(rtf::file::decode(&bytes).unwrap(), model);
    assert!(bytes.len() < 10 << 20);
    let mut corrupt = bytes.clone();
    let mid = corrupt.len() / 2;
    corrupt[mid] ^= 0x40;
    assert!(rtf::file::decode(&corrupt).unwrap_err().contains("corrupt"));
    assert!(rtf::file::decode(&bytes[..bytes.len() - 9])
        .unwrap_err()
        .contains("truncated"));
    assert!(rtf::file::decode(b"PNG\r\n\x1a\n....")
        .unwrap_err()
        .contains("magic"));
    // A tree with more leaves than a leaf map can name is refused, not walked.
    let mut huge = model.clone();
    let tree = &mut huge.stages[0].trees[0];
    let leaves = rtf::tree::MAX_LEAVES + 1;
    let split = |i: u32| rtf::tree::Node::Split {
        test: tree_test(),
        left: i + 1,
        right: i + 2,
    };
    // A comb: split i keeps leaf i/2 on its left and the next split on its right.
    tree.nodes = (0..2 * leaves as u32 - 1)
        .map(|i| match i {
            i if i % 2 == 1 => rtf::tree::Node::Leaf(i / 2),
            i if i == 2 * leaves as u32 - 2 => rtf::tree::Node::Leaf(leaves as u32 - 1),
            i => split(i),
        })
        .collect();
    tree.params = tree.params[..tree.param_dim].repeat(leaves);
    let err = rtf::file::decode(&rtf::file::encode(&huge)).unwrap_err();
    assert!(err.contains("65537 leaves, more than 65536"), "{err}");
    let mut other = bytes.clone();
    other[8] = 99;
    assert!(rtf::file::decode(&other)
        .unwrap_err()
        .contains("version 99"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.rtf");
    model.save(&path).unwrap();
    assert_eq!(Model::load(&path).unwrap(), model);
    std::fs::write(&path, &corrupt).unwrap();
    let err = Model::load(&path).unwrap_err().to_string();
    assert!(err.contains("m.rtf") && err.contains("corrupt"), "{err}");
}

#[test]
fn same_seed_gives_identical_model_with_one_or_two_threads() {
    let mut cfg = tiny_config();
    cfg.stages = 2; // exercises the cross-fitting too
    cfg.train.depth = 2;
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| rtf::file::encode(&train_tiny(&cfg).0))
    };
    let one = run(1);
    let two = run(2);
    assert!(one == two, "models differ between 1 and 2 threads");
    cfg.train.seed += 1;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let other = pool.install(|| rtf::file::encode(&train_tiny(&cfg).0));
    assert!(
        other != two,
        "a different seed should give a different model"
    );
}

#[test]
fn a_stage_stacked_on_a_model_keeps_it_and_learns_from_its_predictions() {
    let mut cfg = tiny_config();
    cfg.train.depth = 2;
    let (base, _) = train_tiny(&cfg);
    // A fresh dataset: other noise, other radii.
    let radii = [0.6f32, 1.1, 1.9, 2.6, 3.4, 4.2, 4.9, 5.6];
    let fresh: Vec<TrainSample> = radii
        .iter()
        .enumerate()
        .map(|(i, &r)| sample(300 + i, r, 20))
        .collect();
    let val = vec![sample(400, 2.2, 20), sample(401, 5.0, 20)];
    let on_top = RtfConfig {
        stages: 2,
        ..cfg.clone()
    };
    let (model, report) =
        rtf::train_on_top(&base, &on_top, fresh.clone(), val.clone(), &mut |_| {})
            .expect("stacking succeeds");
    assert_eq!(model.stages.len(), 2);
    assert_eq!(
        model.stages[0], base.stages[0],
        "the given stage is kept as it is"
    );
    assert!(
        report.stages[0].history.is_empty(),
        "the given stage is not retrained"
    );
    // The given stage's loss on the fresh set is the new stage's starting point; the new stage
    // sees that prediction, so it fits the fresh set at least as well.
    let before = report.stages[0].train_loss;
    let after = report.stages[1].train_loss;
    assert!(
        after <= before * 1.05,
        "stage 2 {after} vs stage 1 {before}"
    );
    for (i, &r) in [1.0f32, 2.7, 4.9].iter().enumerate() {
        let (map, _) = model.predict_base(&sample(600 + i, r, 24).base);
        let mae = map.data.iter().map(|v| (v - r).abs()).sum::<f32>() / map.len() as f32;
        assert!(mae <= 0.3, "r = {r}: MAE {mae}");
    }

    // Stacking needs the model's own configuration and more stages than it has.
    let mut other = on_top.clone();
    other.connectivity = 5;
    let err =
        rtf::train_on_top(&base, &other, fresh.clone(), val.clone(), &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("configuration"), "{err}");
    let err = rtf::train_on_top(&base, &cfg, fresh.clone(), val.clone(), &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("--stages 2"), "{err}");
}

#[test]
fn embedded_rtf_model_decodes_and_predicts_a_valid_map() {
    let model = Model::embedded(false).expect("the RTF_K model ships in the binary");
    let k = model.config.likelihood.k;
    let size = 16;
    let base = BaseInputs {
        radii: (0..k)
            .map(|i| Plane::filled(size, size, 2.0 + i as f32 * 0.1))
            .collect(),
        rel_loglik: (0..k)
            .map(|i| Plane::filled(size, size, -(i as f32)))
            .collect(),
        stats: vec![
            Plane::filled(size, size, -3.0),
            Plane::filled(size, size, 0.05),
        ],
        edge: Vec::new(),
        noise: Vec::new(),
    };
    let (map, stats) = model.predict_base(&base);
    assert_eq!((map.width, map.height), (size, size));
    assert!(map
        .data
        .iter()
        .all(|v| v.is_finite() && (0.5..=6.0).contains(v)));
    assert!(stats.iter().all(|s| s.relative_residual <= 1e-6));
}

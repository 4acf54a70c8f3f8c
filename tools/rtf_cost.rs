// Probe: RTF inference alone (the stages on cached inputs), for timing and for
// `valgrind --tool=callgrind --toggle-collect='*predict_base*'` with RAYON_NUM_THREADS=1.
//   cargo run --release --example rtf_cost -- IMAGE CACHE [MODEL] [REPS]
use std::path::Path;
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let model = match a.get(3).filter(|m| !m.is_empty()) {
        Some(m) => dme::internals::rtf::Model::load(Path::new(m)).unwrap(),
        None => dme::internals::rtf::Model::embedded(false).unwrap(),
    };
    let reps: usize = a.get(4).map_or(5, |r| r.parse().unwrap());
    let base = dme::internals::rtf::data::cached_base_inputs(
        Path::new(&a[1]),
        "probe",
        &dme::internals::imageio::InputTransfer::Encoded,
        Some(Path::new(&a[2])),
        &model.config,
    )
    .unwrap();
    let mut times = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        let (_, stats) = std::hint::black_box(model.predict_base(&base));
        times.push(t.elapsed().as_secs_f64());
        if times.len() == 1 {
            let its: Vec<usize> = stats.iter().map(|s| s.iterations).collect();
            println!("CG iterations per stage: {its:?}");
        }
    }
    times.sort_by(f64::total_cmp);
    for (m, stage) in model.stages.iter().enumerate() {
        let depth = stage.trees.iter().map(|t| t.depth()).max().unwrap_or(0);
        let leaves: usize = stage.trees.iter().map(|t| t.leaves()).sum();
        let nodes: usize = stage.trees.iter().map(|t| t.nodes.len()).sum();
        println!(
            "stage {}: depth {depth}, {leaves} leaves, {nodes} nodes",
            m + 1
        );
    }
    println!(
        "{} stage(s): median {:.1} ms over {reps}",
        model.stages.len(),
        times[reps / 2] * 1e3
    );
}

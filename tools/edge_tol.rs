//! Accuracy and speed probe of the edge-based bases: for each image, the maps at the default
//! solver settings against a tight (1e-8) solve of the same system (mean and max absolute
//! difference in px), then the median wall and CPU time of each basis over REPS runs.
//!
//! `cargo run --release --example edge_tol -- REPS IMAGE...` (REPS = 0: accuracy only). The
//! tight reference is cached as /tmp/edge_ref_<name>_<w>x<h>.bin; delete it to recompute.
use dme::internals::edge::{all_bases, structure_guided, variance_ratio, zhuo_sim, EdgeConfig};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// Process CPU seconds (user + system) from /proc/self/stat.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 3 {
        eprintln!("usage: edge_tol REPS IMAGE...");
        std::process::exit(2);
    }
    let reps: usize = a[1].parse().expect("REPS must be a number");
    for path in &a[2..] {
        let img = dme::internals::imageio::load_luminance(std::path::Path::new(path)).unwrap();
        let name = std::path::Path::new(path)
            .file_stem()
            .unwrap()
            .to_string_lossy()
            .to_string();
        let cache = format!("/tmp/edge_ref_{name}_{}x{}.bin", img.width, img.height);
        let reference: Vec<Vec<f32>> = match std::fs::read(&cache) {
            Ok(bytes) => {
                let f: Vec<f32> = bytes
                    .chunks(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect();
                f.chunks(img.len()).map(|c| c.to_vec()).collect()
            }
            Err(_) => {
                let cfg = EdgeConfig {
                    solver_tolerance: 1e-8,
                    solver_max_iterations: 3000,
                    ..Default::default()
                };
                let m = all_bases(&img, None, &cfg);
                let mut bytes = Vec::new();
                for p in &m {
                    for v in &p.data {
                        bytes.extend_from_slice(&v.to_le_bytes());
                    }
                }
                std::fs::write(&cache, bytes).unwrap();
                m.iter().map(|p| p.data.clone()).collect()
            }
        };
        // EDGE_TOL overrides the solver tolerance under test.
        let cfg = EdgeConfig {
            solver_tolerance: std::env::var("EDGE_TOL")
                .ok()
                .map_or(EdgeConfig::default().solver_tolerance, |t| {
                    t.parse().expect("EDGE_TOL must be a number")
                }),
            ..Default::default()
        };
        let m = all_bases(&img, None, &cfg);
        for k in 0..3 {
            let d = m[k]
                .data
                .iter()
                .zip(&reference[k])
                .map(|(a, b)| (a - b).abs());
            let (mut s, mut mx) = (0f64, 0f32);
            for v in d {
                s += v as f64;
                mx = mx.max(v);
            }
            println!(
                "{name} basis {k}: mean {:.5} max {:.4}",
                s / m[k].len() as f64,
                mx
            );
        }
        if reps == 0 {
            continue;
        }
        let fns: [(&str, &dyn Fn()); 4] = [
            ("zhuo_sim", &|| drop(zhuo_sim(&img, None, &cfg))),
            ("variance_ratio", &|| drop(variance_ratio(&img, None, &cfg))),
            ("structure_guided", &|| {
                drop(structure_guided(&img, None, &cfg))
            }),
            ("all_bases", &|| drop(all_bases(&img, None, &cfg))),
        ];
        let mut times = vec![Vec::new(); 4];
        let mut cpu = vec![Vec::new(); 4];
        for _ in 0..reps {
            for (i, (_, f)) in fns.iter().enumerate() {
                let (t, c) = (Instant::now(), cpu_seconds());
                f();
                times[i].push(t.elapsed().as_secs_f64());
                cpu[i].push(cpu_seconds() - c);
            }
        }
        for (i, (label, _)) in fns.iter().enumerate() {
            println!(
                "{name} {label}: wall median {:.3} s (min {:.3}), cpu median {:.3} s",
                median(times[i].clone()),
                times[i].iter().cloned().fold(f64::MAX, f64::min),
                median(cpu[i].clone())
            );
        }
    }
}

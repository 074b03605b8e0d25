//! The survival matrix: every non-empty subset once, in binary order, fractions that add up,
//! and the same bytes whatever the number of threads.

use clap::Parser;
use firmware_sim::cli::{execute, Cli};

fn matrix_json(threads: usize) -> serde_json::Value {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let cli = Cli::try_parse_from([
        "firmware-sim",
        "matrix",
        "--runs",
        "2",
        "--seed",
        "3",
        "--duration",
        "2",
        "--json",
    ])
    .unwrap();
    let mut out = Vec::new();
    pool.install(|| execute(&cli, &mut out));
    serde_json::from_slice(&out).unwrap()
}

#[test]
fn every_subset_once_and_thread_independent() {
    let v = matrix_json(1);
    let subsets = v["subsets"].as_array().unwrap();
    assert_eq!(subsets.len(), 31);
    assert_eq!(
        subsets[0]["scales"],
        serde_json::json!([1.0, 0.0, 0.0, 0.0, 0.0])
    );
    assert_eq!(
        subsets[30]["scales"],
        serde_json::json!([1.0, 1.0, 1.0, 1.0, 1.0])
    );
    let mean: f64 = subsets
        .iter()
        .map(|s| s["completed_fraction"].as_f64().unwrap())
        .sum::<f64>()
        / 31.0;
    assert!(
        (mean - v["completed_fraction"].as_f64().unwrap()).abs() < 1e-12,
        "{v}"
    );
    assert_eq!(v["runs_per_subset"], 2);
    assert_eq!(v, matrix_json(2));
}

#[test]
fn the_matrix_sets_its_own_disturbances() {
    let cli = Cli::try_parse_from(["firmware-sim", "matrix", "--no-disturbances"]).unwrap();
    assert_eq!(execute(&cli, &mut Vec::new()), 2);
}

//! `--identify` and `--identify-drag`: the firmware identifies the vehicle's thrust factor, and
//! its drag factor, from its accelerometer and flies with them; the log, the JSON and the table
//! show them.

use std::process::{Command, Output};

fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .expect("firmware-sim runs")
}

/// The 25 s mismatched flight of draw 1 on `mocap` with `flag`: its run JSON, and its log.
fn identified_flight(flag: &str) -> (serde_json::Value, String) {
    let dir = std::env::temp_dir().join(format!("bctt-{flag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("id.csv");
    let out = sim(&[
        "run",
        "--sensors",
        "mocap",
        "--no-disturbances",
        "--mismatch",
        "0.2",
        "--fault-seed",
        "1",
        flag,
        "--duration",
        "25",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    // Exit 1 would be a constraint violation: this mismatched draw overshoots the motor-speed
    // bound on 83 ticks (the speed guard of (28) uses the nominal motor constants).
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["completed"], true, "{v}");
    (v, std::fs::read_to_string(&log).unwrap())
}

fn field(id: &serde_json::Value, k: &str) -> f64 {
    id[k]
        .as_f64()
        .unwrap_or_else(|| panic!("identified.{k}: {id}"))
}

#[test]
fn the_thrust_factor_is_identified_to_the_effective_one_and_logged() {
    let (v, text) = identified_flight("--identify");
    let id = &v["identified"];
    let f = |k: &str| field(id, k);
    // The nominal b of this draw is 1.2 % off the plant's, the effective 3 % (mass and
    // propeller-estimate errors): the identified one must find the effective, within 3 %
    // (measured 0.8 % over 100 s), and leave the nominal.
    assert!(f("max_error_after_settle") < 0.03, "{id}");
    assert!((f("b_final") / f("b_effective") - 1.0).abs() < 0.03, "{id}");
    assert!((f("b_final") / f("b_nominal") - 1.0).abs() > 0.01, "{id}");
    assert_eq!(f("b"), f("b_final"));
    // Without `--identify-drag` the drag factor is not identified, and its column is empty.
    assert!(
        id["k"].is_null() && id["k_max_error_after_settle"].is_null(),
        "{id}"
    );
    let mut lines = text.lines();
    assert!(lines.next().unwrap().ends_with(",est_b,est_k"));
    let last: Vec<&str> = lines.last().unwrap().rsplit(',').take(2).collect();
    assert_eq!(last[0], "");
    let b: f64 = last[1].parse().unwrap();
    assert!((b / f("b_final") - 1.0).abs() < 1e-6, "{b}");
}

#[test]
fn the_drag_factor_is_identified_with_the_propeller_inertia_it_sees_and_logged() {
    let (v, text) = identified_flight("--identify-drag");
    let id = &v["identified"];
    let f = |k: &str| field(id, k);
    // This draw's nominal k is 12.9 % above the plant's and its propeller inertia 9.2 % below:
    // the transients see the two together, and the identified k lands 8.3 % below the plant's
    // (README, "Identifying the vehicle"). The bounds: nearer the plant than the nominal
    // is, and the thrust factor still within 3 % of the effective one.
    let k_error = (f("k") / f("k_plant") - 1.0).abs();
    assert!(k_error < 0.1, "{id}");
    assert!(
        k_error < (f("k_nominal") / f("k_plant") - 1.0).abs(),
        "{id}"
    );
    assert!(f("k_max_error_after_settle") < 0.1, "{id}");
    assert!(f("max_error_after_settle") < 0.03, "{id}");
    // The log's last column is the identified k.
    let last: f64 = text
        .lines()
        .last()
        .unwrap()
        .rsplit(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((last / f("k") - 1.0).abs() < 1e-6, "{last}");
}

#[test]
fn identification_without_an_accelerometer_is_refused() {
    let out = sim(&["run", "--identify", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--identify"));
}

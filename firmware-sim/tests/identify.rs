//! `--identify`: the firmware identifies the vehicle's thrust factor from its accelerometer and
//! flies with it; the log, the JSON and the table show it.

use std::process::{Command, Output};

fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .expect("firmware-sim runs")
}

#[test]
fn the_thrust_factor_is_identified_to_the_effective_one_and_logged() {
    let dir = std::env::temp_dir().join(format!("bctt-identify-{}", std::process::id()));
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
        "--identify",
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
    let id = &v["identified"];
    let f = |k: &str| {
        id[k]
            .as_f64()
            .unwrap_or_else(|| panic!("identified.{k}: {id}"))
    };
    // The nominal b of this draw is 1.2 % off the plant's, the effective 3 % (mass and
    // propeller-estimate errors): the identified one must find the effective, within 3 %
    // (measured 0.8 % over 100 s), and leave the nominal.
    assert!(f("max_error_after_settle") < 0.03, "{id}");
    assert!((f("b_final") / f("b_effective") - 1.0).abs() < 0.03, "{id}");
    assert!((f("b_final") / f("b_nominal") - 1.0).abs() > 0.01, "{id}");
    assert!(id["k"].is_null());
    // The log's last column is the identified b, on every tick the firmware ran.
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().ends_with(",est_b"));
    let last: f64 = lines
        .last()
        .unwrap()
        .rsplit(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((last / f("b_final") - 1.0).abs() < 1e-6, "{last}");
}

#[test]
fn identification_without_an_accelerometer_is_refused() {
    let out = sim(&["run", "--identify", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--identify"));
}

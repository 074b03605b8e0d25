//! Injected faults: each one flies, seeded and repeatable; the battery-following limits keep
//! every command under the measured supply.

use clap::Parser;
use firmware_sim::cli::{execute, Cli};
use firmware_sim::faults::{parse_list, FaultSpec, ALL};

fn json(args: &[&str]) -> (u8, serde_json::Value) {
    let cli =
        Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied())).unwrap();
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    let text = String::from_utf8(out).unwrap();
    (
        code,
        serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
    )
}

#[test]
fn battery_sag_flight_completes_under_the_measured_supply() {
    // 14.8 V falling to 11.5 V: below 14 V the controller's voltage limit follows the battery,
    // and below 11.77 V even 3000 rpm is out of reach, so every level of Proposition 1 shrinks.
    let (code, v) = json(&["run", "--no-disturbances", "--faults", "battery", "--json"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["completed"], true);
    assert_eq!(v["violations"]["voltage"], 0, "{v}");
    assert!(v["iae"]["z"].as_f64().unwrap() < 6.9);
}

#[test]
fn a_weak_motor_stale_samples_and_jitter_are_flown_through() {
    for f in ["motor", "stale", "jitter"] {
        let (code, v) = json(&["run", "--no-disturbances", "--faults", f, "--json"]);
        assert_eq!(code, 0, "{f}: {v}");
        assert!(
            v["max_abs_after_20s"]["z"].as_f64().unwrap() < 0.5,
            "{f}: {v}"
        );
    }
}

#[test]
fn faults_are_seeded() {
    let a = json(&[
        "run",
        "--no-disturbances",
        "--faults",
        "noise,jitter,gust",
        "--duration",
        "2",
        "--json",
    ])
    .1;
    let b = json(&[
        "run",
        "--no-disturbances",
        "--faults",
        "noise,jitter,gust",
        "--duration",
        "2",
        "--json",
    ])
    .1;
    let c = json(&[
        "run",
        "--no-disturbances",
        "--faults",
        "noise,jitter,gust",
        "--duration",
        "2",
        "--fault-seed",
        "9",
        "--json",
    ])
    .1;
    assert_eq!(a["iae"], b["iae"]);
    assert_ne!(a["iae"], c["iae"]);
}

#[test]
fn fault_lists_are_checked() {
    assert_eq!(parse_list("all").unwrap(), ALL.to_vec());
    assert_eq!(parse_list("motor, gust").unwrap(), vec!["motor", "gust"]);
    assert!(parse_list("motor,lightning").is_err());
    assert!(FaultSpec::named(&["motor"], 1).unwrap().motor.is_some());
    let (code, _) = json(&["run", "--faults", "lightning"]);
    assert_eq!(code, 2);
    let (code, _) = json(&["run", "--mismatch", "2"]);
    assert_eq!(code, 2);
}

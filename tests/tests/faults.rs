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
    // Exit 2 (refused input) prints no JSON; every other answer must be JSON, or the test
    // fails here with what was printed instead of on a missing field later.
    let v = match serde_json::from_str(&text) {
        Ok(v) => v,
        Err(_) if code == 2 => serde_json::Value::Null,
        Err(e) => panic!("exit {code}, not JSON ({e}): {text}"),
    };
    (code, v)
}

/// `measured` within 10 %: a seeded flight lands on the same tick every run, so a loss or an
/// error that moves by a tenth has changed the flight.
fn near(measured: f64, got: f64) -> bool {
    (got / measured - 1.0).abs() < 0.1
}

#[test]
fn battery_sag_flight_completes_under_the_measured_supply() {
    // 14.8 V falling to 11.5 V: below 14 V the controller's voltage limit follows the battery,
    // and below 11.77 V even 3000 rpm is out of reach, so every level of Proposition 1 shrinks.
    let (code, v) = json(&["run", "--no-disturbances", "--faults", "battery", "--json"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["completed"], true);
    assert_eq!(v["violations"]["voltage"], 0, "{v}");
    // The sag costs the flight (almost) nothing: z IAE within 1 % of the same flight on a full
    // battery.
    let (_, full) = json(&["run", "--no-disturbances", "--json"]);
    let ratio = v["iae"]["z"].as_f64().unwrap() / full["iae"]["z"].as_f64().unwrap();
    assert!((ratio - 1.0).abs() < 0.01, "{ratio}");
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
        "--sensors",
        "mocap",
        "--faults",
        "jitter,gust",
        "--duration",
        "2",
        "--json",
    ])
    .1;
    let b = json(&[
        "run",
        "--no-disturbances",
        "--sensors",
        "mocap",
        "--faults",
        "jitter,gust",
        "--duration",
        "2",
        "--json",
    ])
    .1;
    let c = json(&[
        "run",
        "--no-disturbances",
        "--sensors",
        "mocap",
        "--faults",
        "jitter,gust",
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

#[test]
fn sensors_gusts_and_mismatch_defeat_the_baseline_and_say_so() {
    // Lost at 1.486 s (its 10 ms inner filters on mocap sensors), 22.253 s and 1.892 s
    // (docs/book/src/errata/measured.md), each within 10 % ([`near`]).
    for (args, lost_at) in [
        (&["--sensors", "mocap"][..], 1.486),
        (&["--faults", "gust"], 22.253),
        (&["--mismatch", "0.2"], 1.892),
    ] {
        let mut a = vec!["run", "--gains", "baseline", "--no-disturbances", "--json"];
        a.extend_from_slice(args);
        let (code, v) = json(&a);
        assert_eq!(code, 1, "{args:?}: {v}");
        assert_eq!(v["completed"], false);
        assert!(near(lost_at, v["diverged_at_s"].as_f64().unwrap()), "{v}");
    }
}

/// The seed-1 mismatch loses the vehicle with the `tuned` gains (exit 1, lost at 1.682 s) and is
/// flown by the default (`robust-id`) gains, with zero violations; gusts are flown through by
/// both, with position errors near a metre (`robust`, measured 0.83 and 0.87 m in x and y) or
/// half a metre (`tuned`, 0.57 m). The old `noise` fault is refused, pointing at the sensor
/// profiles.
#[test]
fn mismatch_defeats_the_tuned_gains_gusts_do_not() {
    let mismatch = ["run", "--no-disturbances", "--mismatch", "0.2", "--json"];
    let (code, v) = json(&[&mismatch[..], &["--gains", "tuned"]].concat());
    assert_eq!(code, 1, "{v}");
    assert!(near(1.682, v["diverged_at_s"].as_f64().unwrap()), "{v}");
    let (code, v) = json(&mismatch);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["gains"], "robust-id");
    let (code, _) = json(&["run", "--faults", "noise"]);
    assert_eq!(code, 2);
    assert!(firmware_sim::faults::parse_list("noise")
        .unwrap_err()
        .contains("--sensors mocap"));
    // Measured: `tuned` 0.575 and 0.574 m, `robust` 0.835 and 0.870 m; each within 10 %.
    for (gains, measured) in [("tuned", [0.575, 0.574]), ("robust", [0.835, 0.870])] {
        let a = [
            "run",
            "--no-disturbances",
            "--faults",
            "gust",
            "--json",
            "--gains",
            gains,
        ];
        let (code, v) = json(&a);
        assert_eq!(code, 0, "{v}");
        for (axis, m) in ["x", "y"].into_iter().zip(measured) {
            let e = v["max_abs_after_20s"][axis].as_f64().unwrap();
            assert!(near(m, e), "{gains} {axis}: {e}");
        }
    }
}

#[test]
fn a_non_finite_sensor_value_in_flight_latches_a_fault() {
    use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
    use firmware_sim::observe::{Observer, Row};
    use firmware_sim::sim::{self, Outcome};
    // An observer cannot corrupt the sensors; a NaN initial state reaches them on the first tick.
    let a = FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        duration: Some(1.0),
        ..FlightArgs::default()
    };
    let mut spec = flight_spec(&a, ControllerKind::Bcttc).unwrap();
    spec.initial.rates[1] = f64::NAN;
    struct Count(usize);
    impl Observer for Count {
        fn row(&mut self, r: &Row) -> std::io::Result<()> {
            assert!(
                r.u.iter().all(|u| *u == 0.0),
                "zero throttle after the fault"
            );
            self.0 += 1;
            Ok(())
        }
    }
    let mut c = Count(0);
    let r = sim::fly(&spec, &mut c, &mut |_, _| {}).unwrap();
    match r.outcome {
        Outcome::Diverged { reason, .. } => {
            assert!(reason.contains("firmware fault latched"), "{reason}")
        }
        o => panic!("{o:?}"),
    }
    assert_eq!(c.0, 1);
}

#[test]
fn a_scenario_file_names_its_faults() {
    let dir = std::env::temp_dir().join(format!("bctt-fault-scn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("sag.toml");
    std::fs::write(&p, "duration_s = 5.0\nfaults = [\"battery\", \"stale\"]\nfault_seed = 3\n[disturbances]\nd1 = 0.0\nd2 = 0.0\nd3 = 0.0\nd4 = 0.0\nd5 = 0.0\n").unwrap();
    let (code, v) = json(&["run", "--scenario", p.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["faults"], serde_json::json!(["battery", "stale"]));
    // The flag wins over the file.
    let (_, v) = json(&[
        "run",
        "--scenario",
        p.to_str().unwrap(),
        "--faults",
        "motor",
        "--json",
    ]);
    assert_eq!(v["faults"], serde_json::json!(["motor"]));
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "duration_s = 5.0\nfaults = [\"lightning\"]\n").unwrap();
    let err = firmware_sim::scenario::Scenario::resolve(bad.to_str().unwrap()).unwrap_err();
    assert_eq!(
        (err.line, err.field.as_deref()),
        (Some(2), Some("faults")),
        "{err}"
    );
}

/// A first-order low-pass on the measured position and velocity (`--position-filter 0.05`)
/// lets the baseline gains fly the clean paper flight on `mocap` in some of the sensor draws:
/// of the seeds 1 to 10, five complete with it, none without (each lost by tilt within 2.2 s);
/// of the seeds 1 to 24, seven with it. Exact: each flight is seeded; 10 s cover every loss.
#[test]
fn a_position_low_pass_rides_out_the_sensor_noise_in_some_draws() {
    let flies = |filter: bool| {
        (1..=10)
            .filter(|seed| {
                let seed = seed.to_string();
                let mut args = vec![
                    "run",
                    "--gains",
                    "baseline",
                    "--no-disturbances",
                    "--sensors",
                    "mocap",
                    "--duration",
                    "10",
                    "--fault-seed",
                    &seed,
                    "--json",
                ];
                if filter {
                    args.extend(["--position-filter", "0.05"]);
                }
                json(&args).1["completed"] == true
            })
            .count()
    };
    assert_eq!((flies(true), flies(false)), (5, 0));
}

/// The recorded mismatch figure: all 200 seeded draws of a 20 % model mismatch complete
/// without disturbances. A deterministic figure of the seeded batch; a change in the
/// controller or the draws that moves it must move the record (docs/book/src/errata/measured.md) with it.
#[test]
fn the_readme_mismatch_batch_figure_holds() {
    let (code, v) = json(&[
        "batch",
        "--runs",
        "200",
        "--seed",
        "1",
        "--mismatch",
        "0.2",
        "--no-disturbances",
        "--json",
    ]);
    assert_eq!(code, 0, "every flight completes: {v}");
    // Exact: the batch is seeded (the `tuned` gains: 0.715).
    assert_eq!(v["completed_fraction"], 1.0, "{v}");
    assert_eq!(v["panics"], 0);
    assert_eq!(v["commands_out_of_range"], 0);
}

/// d1, d3, d4 and d5 at full size, d2 off, 200 randomized flights on `mocap` sensors, with
/// `gains` (the default without): the completed and tracked fractions, with no panic and no
/// command out of range.
fn d2_off_on_mocap(gains: &[&str]) -> (f64, f64) {
    let args = [
        "batch",
        "--runs",
        "200",
        "--seed",
        "1",
        "--dist-scale",
        "d2=0",
        "--sensors",
        "mocap",
        "--json",
    ];
    let (_, v) = json(&[&args[..], gains].concat());
    assert_eq!(v["panics"], 0);
    assert_eq!(v["commands_out_of_range"], 0);
    let f = |k: &str| v[k].as_f64().unwrap();
    (f("completed_fraction"), f("tracked_fraction"))
}

/// The recorded figures of that batch, each seeded and deterministic: with the default,
/// `robust-id`, every flight completes and 193 track; with `robust` 199 complete and 184
/// track (195 and 186 on `libm`'s trigonometry, before the f32 mathematics). Before the speed margin (`firmware_sim::sim::controller_model`) they were 200 and
/// 197, and 200 and 191 (`tuned`: 39 complete). Exact: the batch is seeded, and which flights
/// fail to track moves with the last bits of the estimate.
#[test]
fn robust_and_the_default_fly_the_physical_disturbances_on_sensors() {
    assert_eq!(d2_off_on_mocap(&["--gains", "robust"]), (0.995, 0.92));
    assert_eq!(d2_off_on_mocap(&[]), (1.0, 0.965));
}

/// The paper flight with every disturbance at full size completes, at the recorded IAE, with
/// the default gains and with `robust`.
#[test]
fn the_default_completes_the_paper_flight() {
    let (code, v) = json(&["run", "--json"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["gains"], "robust-id");
    let iae = |a: &str| v["iae"][a].as_f64().unwrap();
    // The record prints two decimals.
    for (a, want) in [("x", 5.00), ("y", 10.88), ("z", 9.58)] {
        assert!((iae(a) - want).abs() < 0.005, "{a}: {}", iae(a));
    }
}

#[test]
fn robust_completes_the_paper_flight() {
    let (code, v) = json(&["run", "--gains", "robust", "--json"]);
    assert_eq!(code, 0, "{v}");
    let iae = |a: &str| v["iae"][a].as_f64().unwrap();
    // The record prints two decimals.
    for (a, want) in [("x", 5.56), ("y", 10.54), ("z", 11.91)] {
        assert!((iae(a) - want).abs() < 0.005, "{a}: {}", iae(a));
    }
}

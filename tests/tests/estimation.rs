//! Flying on sensors: the firmware's estimator in the loop, the controller fed its estimate.
//! Each figure is the run JSON of the command line.

use firmware_sim::cli::{execute, Cli};

fn json(args: &[&str]) -> (u8, serde_json::Value) {
    use clap::Parser;
    let cli = Cli::try_parse_from(
        std::iter::once("firmware-sim")
            .chain(args.iter().copied())
            .chain(["--json"]),
    )
    .unwrap();
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    (code, serde_json::from_slice(&out).unwrap())
}

fn f(v: &serde_json::Value, path: &[&str]) -> f64 {
    path.iter()
        .fold(v, |v, k| &v[*k])
        .as_f64()
        .unwrap_or_else(|| panic!("{path:?} in {v}"))
}

/// `ideal` is the truth handed through: the estimate equals it, to the f32 rounding of the
/// firmware's measurement (a relative 6e-8; the largest figure here, the propeller speed near
/// 300 rad/s, rounds by at most 2e-5 rad/s).
#[test]
fn ideal_sensors_estimate_the_truth_exactly() {
    let (code, v) = json(&["run", "--no-disturbances", "--duration", "10"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["sensors"], "ideal");
    for k in [
        "position_m",
        "velocity_mps",
        "attitude_rad",
        "rates_radps",
        "prop_speed_radps",
    ] {
        assert!(f(&v, &["estimation_rms", k]) < 3e-5, "{k}: {v}");
    }
}

/// The clean paper flight on `mocap` sensors, against the sensor acceptance: it completes with
/// no violation, each axis's IAE within 15 % of the `ideal` flight's, the position within
/// 0.1 m after 20 s, the voltage chatter within 0.3 V, and the estimate within 0.01 m,
/// 0.05 m/s and 0.005 rad RMS after 2 s. Measured with the default (`robust-id`) gains: IAE
/// +6 %, +7 %, -3 %; 0.051 m; 0.166 V; 3.9 mm, 0.012 m/s, 1.1 mrad (before the speed margin:
/// `robust` +12 %, +8 %, -2 %; `tuned` +13 %, +4 %, +2 %, 0.070 m, 0.15 V).
#[test]
fn the_clean_flight_on_mocap_sensors_meets_its_figures() {
    let (_, ideal) = json(&["run", "--no-disturbances"]);
    let (code, v) = json(&["run", "--sensors", "mocap", "--no-disturbances"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["passed"], true, "{v}");
    for axis in ["x", "y", "z"] {
        let ratio = f(&v, &["iae", axis]) / f(&ideal, &["iae", axis]);
        assert!(ratio <= 1.15, "{axis}: IAE ratio {ratio}");
        assert!(f(&v, &["max_abs_after_20s", axis]) < 0.1, "{axis}: {v}");
    }
    assert!(f(&v, &["voltage_chatter_v"]) <= 0.3, "{v}");
    let e = |k| f(&v, &["estimation_rms", k]);
    assert!(e("position_m") <= 0.01, "{v}");
    assert!(e("velocity_mps") <= 0.05, "{v}");
    assert!(e("attitude_rad") <= 0.005, "{v}");
}

/// On `mocap` the speed guard of (28) holds the estimate, which lies from the motor by the
/// telemetry's filtered noise; the controller's top motor speed is `w_e^m` less the
/// estimator's margin (`estimator::Config::motor_speed_margin`, 2.44 rad/s), so that the
/// motors stay below `w_e^m`. Without the margin 21 of the 200 flights of this batch passed
/// the bound by more than its 0.5 % tolerance, flights 0 and 9 among them (up to 316.55 rad/s,
/// 0.76 % over, at the take-off); with it none does (the batch's fastest motor 313.72 rad/s).
#[test]
fn on_sensors_the_motors_stay_below_their_top_speed() {
    let (code, v) = json(&[
        "batch",
        "--runs",
        "12",
        "--seed",
        "1",
        "--no-disturbances",
        "--sensors",
        "mocap",
    ]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["completed_fraction"], 1.0, "{v}");
    assert!(v["worst_violation"].is_null(), "{v}");
}

/// The same seed gives the same flight; another seed another draw of biases and noise.
#[test]
fn sensor_flights_are_seeded() {
    let base = [
        "run",
        "--sensors",
        "mocap",
        "--no-disturbances",
        "--duration",
        "5",
    ];
    let (_, a) = json(&base);
    let (_, b) = json(&base);
    let mut other = base.to_vec();
    other.extend(["--fault-seed", "2"]);
    let (_, c) = json(&other);
    assert_eq!(a["iae"], b["iae"]);
    assert_eq!(a["estimation_rms"], b["estimation_rms"]);
    assert_ne!(a["iae"], c["iae"]);
}

/// Take-off with the motors stopped completes on `mocap`, and hover holds its point.
#[test]
fn take_off_and_hover_on_mocap_sensors() {
    let (code, v) = json(&[
        "run",
        "--scenario",
        "paper-cold-start",
        "--sensors",
        "mocap",
        "--no-disturbances",
    ]);
    assert_eq!(code, 0, "{v}");
    let (code, v) = json(&["run", "--scenario", "hover", "--sensors", "mocap"]);
    assert_eq!(code, 0, "{v}");
    // The hover flight's RMS per axis (m) over the whole flight, as a vector norm: within
    // 0.02 m. Measured 0.0119 m (`tuned`: 0.0114 m).
    let n = ["x", "y", "z"]
        .iter()
        .map(|a| f(&v, &["rms", a]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(n < 0.02, "{v}");
}

/// Bad sensor input: an unknown profile, a file field, a negative scale, and scaling `ideal`.
#[test]
fn bad_sensor_arguments_exit_2() {
    for args in [
        &["run", "--sensors", "lidar"][..],
        &["run", "--sensors", "mocap", "--sensor-noise-scale=-1"],
        &["run", "--sensor-noise-scale", "2"],
    ] {
        let (code, _) = {
            use clap::Parser;
            let cli =
                Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied()))
                    .unwrap();
            let mut out = Vec::new();
            (execute(&cli, &mut out), out)
        };
        assert_eq!(code, 2, "{args:?}");
    }
    let dir = std::env::temp_dir().join(format!("bctt-sensors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    for (text, line, field) in [
        ("gyro_noise = 0.01\nbarometer = 3\n", 2, "barometer"),
        ("gyro_noise = -0.01\n", 1, "gyro_noise"),
    ] {
        std::fs::write(&bad, text).unwrap();
        let err = firmware_sim::sensors::resolve(bad.to_str().unwrap(), 1.0).unwrap_err();
        assert_eq!(
            (err.line, err.field.as_deref()),
            (Some(line), Some(field)),
            "{err}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `examples/mocap-dshot.toml`: the telemetry through bidirectional DShot replies and the
/// board's decoder (`crates/drivers`), 7 pole pairs, in place of `mocap`'s 1.5 rad/s step. The
/// clean paper flight completes with no violation; measured against `mocap`, the IAE moves by
/// -0.02, -0.18 and +0.39 % (x, y, z; bounded at 1 %), and the propeller-speed estimate's RMS
/// error grows from 0.13 to 0.44 rad/s (bounded at 0.6): the reply's period truncates to its
/// 9-bit mantissa, so the speeds read high by up to 0.39 %, which the noise does not average
/// out.
#[test]
fn telemetry_through_dshot_replies_flies_the_clean_flight() {
    let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/mocap-dshot.toml");
    let (code, dshot) = json(&["run", "--no-disturbances", "--sensors", file]);
    assert_eq!(code, 0, "{dshot}");
    let (_, mocap) = json(&["run", "--no-disturbances", "--sensors", "mocap"]);
    for (name, count) in dshot["violations"].as_object().unwrap() {
        assert_eq!(count, 0, "{name}");
    }
    for axis in ["x", "y", "z"] {
        let ratio = f(&dshot, &["iae", axis]) / f(&mocap, &["iae", axis]);
        assert!((ratio - 1.0).abs() < 0.01, "{axis}: {ratio}");
    }
    let prop = |v: &serde_json::Value| f(v, &["estimation_rms", "prop_speed_radps"]);
    assert!(
        prop(&mocap) < 0.2 && prop(&dshot) < 0.6,
        "{} {}",
        prop(&mocap),
        prop(&dshot)
    );
    assert!(prop(&dshot) > prop(&mocap));
}

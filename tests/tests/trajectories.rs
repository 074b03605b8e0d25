//! Trajectories of one's own: every kind from a scenario file, setpoints from a CSV file, the
//! tracking envelope, and bad input refused with the file, the line and the field.

use clap::Parser;
use firmware_sim::cli::{execute, Cli};
use std::path::PathBuf;

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("bctt-traj-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(name: &str, text: &str) -> PathBuf {
    let p = dir().join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn run(args: &[&str]) -> (u8, String) {
    let cli =
        Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied())).unwrap();
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    (code, String::from_utf8(out).unwrap())
}

const CALM: &str = "[initial]\nposition = [0.0, 0.0, 1.0]\n[disturbances]\nd1 = 0.0\nd2 = 0.0\nd3 = 0.0\nd4 = 0.0\nd5 = 0.0\n";

fn scenario(name: &str, duration: f64, trajectory: &str) -> PathBuf {
    write(
        name,
        &format!("duration_s = {duration}\n{CALM}[trajectory]\n{trajectory}"),
    )
}

/// The examples as shipped in `examples/`, with the figures docs/book/src/errata/measured.md recorded (default
/// gains). The flights are deterministic; the tolerances are the last digit docs/book/src/errata/measured.md recorded.
#[test]
fn the_readme_examples_fly_with_their_figures() {
    let ex = |f: &str| {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../examples")
            .join(f);
        let (code, out) = run(&["run", "--scenario", p.to_str().unwrap(), "--json"]);
        assert_eq!(code, 0, "{f}: {out}");
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    // The step through `robust`'s setpoint shaper: the acceptance bounds (overshoot at most
    // 15 %, settled to 2 cm within 5 s), and the figures recorded there.
    let step = ex("step.toml");
    let figure = |k: &str| step["step"][k].as_f64().unwrap();
    assert!(
        figure("overshoot") <= 0.15 && figure("settling_s") <= 5.0,
        "{step}"
    );
    assert!(figure("overshoot") < 0.001, "{step}");
    assert!((figure("rise_s") - 2.26).abs() < 0.01, "{step}");
    assert!((figure("settling_s") - 4.15).abs() < 0.01, "{step}");
    // RMS per axis, m, within the last digit docs/book/src/errata/measured.md recorded.
    for (f, x, y, digit) in [
        ("circle.toml", 0.193, 0.073, 1e-3),
        ("figure-eight.toml", 0.148, 0.134, 1e-3),
        ("waypoints.toml", 0.0006, 0.0006, 1e-4),
    ] {
        let v = ex(f);
        let rms = |a: &str| v["rms"][a].as_f64().unwrap();
        assert!(
            (rms("x") - x).abs() < digit && (rms("y") - y).abs() < digit,
            "{f}: {v}"
        );
        // No voltage bangs: segments whose jerk jumped at a waypoint (quintics) asked the rate
        // loop for a step of the body rate there, and the voltages swung by up to 14 V within a
        // tick (chatter 0.240 V); the figure-eight's 0.001 V and the waypoints' 0.020 V are
        // what tracking alone leaves.
        let chatter = v["voltage_chatter_v"].as_f64().unwrap();
        assert!(chatter < 0.05, "{f}: {chatter}");
    }
}

/// The step on `mocap`, over the sensor seeds 1 to 20: the overshoot bound holds for every
/// seed (measured at most 2.0 %), and the 2 cm band (3-D) is reached within 5 s for 16 of the
/// 20 (the others meet an excursion of the hover's own wander after settling: errata, "The
/// ESC dead zone inverted, and the tilt from the position fixes"). Deterministic: the count is
/// pinned as measured.
#[test]
fn the_step_on_mocap_over_twenty_sensor_seeds() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples/step.toml");
    let mut settled = 0;
    for seed in 1..=20 {
        let s = seed.to_string();
        let (code, out) = run(&[
            "run",
            "--scenario",
            p.to_str().unwrap(),
            "--sensors",
            "mocap",
            "--fault-seed",
            &s,
            "--json",
        ]);
        assert_eq!(code, 0, "seed {seed}: {out}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let step = &v["step"];
        assert!(
            step["overshoot"].as_f64().unwrap() <= 0.15,
            "seed {seed}: {step}"
        );
        if step["settling_s"].as_f64().is_some_and(|t| t <= 5.0) {
            settled += 1;
        }
    }
    assert_eq!(settled, 16);
}

#[test]
fn the_readme_setpoint_example_flies_with_its_figures() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples/setpoints.csv");
    let (code, out) = run(&[
        "run",
        "--trajectory",
        p.to_str().unwrap(),
        "--no-disturbances",
        "--duration",
        "30",
        "--json",
    ]);
    assert_eq!(code, 0, "{out}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for (axis, want) in [("x", 0.010), ("y", 0.051), ("z", 0.206)] {
        let rms = v["rms"][axis].as_f64().unwrap();
        assert!((rms - want).abs() < 0.001, "{axis}: {rms}");
    }
}

#[test]
fn every_kind_flies_from_a_scenario_file() {
    for (name, t) in [
        (
            "step.toml",
            "kind = \"step\"\nfrom = [0.0, 0.0, 1.0]\nto = [1.0, 0.0, 1.0]\nat_s = 0.5\n",
        ),
        (
            "circle.toml",
            "kind = \"circle\"\nradius_m = 0.5\nspeed = 0.3\n",
        ),
        (
            "eight.toml",
            "kind = \"figure-eight\"\nwidth_m = 1.0\nspeed = 0.5\n",
        ),
        (
            "liss.toml",
            "kind = \"lissajous\"\namplitude = [0.3, 0.2, 0.1]\nomega = [0.5, 1.0, 0.25]\n",
        ),
    ] {
        let p = scenario(name, 3.0, t);
        let (code, out) = run(&["run", "--scenario", p.to_str().unwrap()]);
        assert_eq!(code, 0, "{name}: {out}");
        assert!(out.contains("completed"), "{name}: {out}");
    }
}

#[test]
fn five_waypoints_from_a_file_are_flown_and_their_error_printed() {
    let p = scenario(
        "waypoints.toml",
        14.0,
        "kind = \"waypoints\"\npoints = [\n  { t_s = 0.0, position = [0.0, 0.0, 1.0] },\n  { t_s = 3.0, position = [1.0, 0.0, 1.5], yaw = 0.5 },\n  { t_s = 6.0, position = [1.0, 1.0, 1.5] },\n  { t_s = 9.0, position = [0.0, 1.0, 1.0] },\n  { t_s = 12.0, position = [0.0, 0.0, 1.0] },\n]\n",
    );
    let (code, out) = run(&["run", "--scenario", p.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{out}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    // Measured 0.58, 0.57 and 3.4 mm RMS: each bounded at three times its figure, so that a
    // waypoint flown late, a leg cut short or a spline that overshoots fails (the legs are a
    // metre; a tenth of a second late on the 0.33 m/s leg is 3 cm).
    for (axis, measured) in [("x", 0.58e-3), ("y", 0.57e-3), ("z", 3.4e-3)] {
        let rms = v["rms"][axis].as_f64().unwrap();
        assert!(rms > 0.0 && rms < 3.0 * measured, "{axis}: {rms}");
    }
}

#[test]
fn setpoints_of_the_paper_curve_fly_as_the_curve_itself() {
    // The Section VI curve sampled at 50 Hz, interpolated by the not-a-knot cubic spline: the
    // IAE within 5 % of the analytic curve's (measured with the default gains: within 0.6 %).
    let mut csv = String::from("t,x,y,z,yaw\n");
    for k in 0..=100 * 50 {
        let t = f64::from(k) / 50.0;
        let half_pi = core::f64::consts::FRAC_PI_2;
        csv.push_str(&format!(
            "{t},{},{},{},{}\n",
            -2.0 * (0.1 * t).sin(),
            (0.3 * t).cos(),
            2.0 * (0.2 * t).sin() + 3.0,
            half_pi * (0.2 * t).sin()
        ));
    }
    let p = write("paper50.csv", &csv);
    let (_, a) = run(&["run", "--no-disturbances", "--json"]);
    let (code, b) = run(&[
        "run",
        "--no-disturbances",
        "--trajectory",
        p.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{b}");
    let (a, b): (serde_json::Value, serde_json::Value) = (
        serde_json::from_str(&a).unwrap(),
        serde_json::from_str(&b).unwrap(),
    );
    for axis in ["x", "y", "z", "psi"] {
        let (x, y) = (
            a["iae"][axis].as_f64().unwrap(),
            b["iae"][axis].as_f64().unwrap(),
        );
        assert!((y / x - 1.0).abs() < 0.05, "{axis}: {y} vs {x}");
    }
}

#[test]
fn bad_trajectories_exit_2_naming_the_file_line_and_field() {
    let p = scenario(
        "back.toml",
        3.0,
        "kind = \"waypoints\"\npoints = [{ t_s = 1.0, position = [0.0, 0.0, 1.0] }, { t_s = 0.5, position = [1.0, 0.0, 1.0] }]\n",
    );
    let e = firmware_sim::scenario::Scenario::resolve(p.to_str().unwrap()).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("trajectory"), "{e}");
    assert!(e.line.is_some() && e.message.contains("not later"), "{e}");
    let p = scenario("unknown.toml", 3.0, "kind = \"spiral\"\n");
    let e = firmware_sim::scenario::Scenario::resolve(p.to_str().unwrap()).unwrap_err();
    assert!(e.message.contains("unknown kind `spiral`"), "{e}");
    let p = scenario("missing.toml", 3.0, "kind = \"circle\"\nspeed = 1.0\n");
    let e = firmware_sim::scenario::Scenario::resolve(p.to_str().unwrap()).unwrap_err();
    assert!(e.message.contains("radius_m"), "{e}");
    let p = write("bad.csv", "t,x,y,z,yaw\n0,0,0,1,0\n1,0,zero,1,0\n");
    let (code, _) = run(&["run", "--trajectory", p.to_str().unwrap()]);
    assert_eq!(code, 2);
    let e = firmware_sim::setpoints::Setpoints::read(&p).unwrap_err();
    assert_eq!((e.line, e.field.as_deref()), (Some(3), Some("y")), "{e}");
}

#[test]
fn the_envelope_gives_every_speed_and_the_thrust_edge() {
    let (_, out) = run(&["envelope", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let pts = v["points"].as_array().unwrap();
    assert_eq!(pts.len(), 6);
    assert_eq!(pts[0]["peak_speed_mps"], 0.5);
    // The edge of (T_cap/m)^2 = g^2 + (2.125 v^2 / w)^2 with the tuned reserve 0.778: 2.28 m/s.
    let edge = v["edge_speed_mps"].as_f64().unwrap();
    assert!((edge - 2.28).abs() < 0.01, "{edge}");
    // The same options, the same bytes.
    assert_eq!(run(&["envelope", "--json"]).1, out);
}

/// `examples/feedforward.toml`, the reference fed past the filters (66) and (75): the envelope
/// figures recorded in docs/book/src/errata/measured.md. The figures are deterministic flights; 5e-4 m is the recorded last
/// printed digit (they print 0.0045, 0.0133 and 0.075), and anything else is a change of the
/// law. 2 m/s is lost, as the record says.
#[test]
fn the_feedforward_example_tracks_the_figure_eight() {
    let gains = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples/feedforward.toml");
    let (code, out) = run(&["envelope", "--gains", gains.to_str().unwrap(), "--json"]);
    assert_eq!(code, 1, "a point is lost: {out}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let pts = v["points"].as_array().unwrap();
    for (i, want) in [(0, 0.0045), (1, 0.0133), (2, 0.075)] {
        let rms = pts[i]["rms_m"].as_f64().unwrap();
        assert!((rms - want).abs() < 5e-4, "{}: {rms}", pts[i]);
        assert_eq!(pts[i]["completed"], true);
    }
    assert_eq!(pts[3]["completed"], false, "{}", pts[3]);
    // A lost point says when and why.
    assert!(pts[3]["lost_s"].as_f64().unwrap() > 0.0, "{}", pts[3]);
    assert!(
        pts[3]["lost_reason"].as_str().unwrap().contains("tilt"),
        "{}",
        pts[3]
    );
    assert!(pts[1]["lost_s"].is_null() && pts[1]["lost_reason"].is_null());
    // The acceptance bound of the figure-eight at 1 m/s, 0.1 m, with room to spare.
    assert!(pts[1]["rms_m"].as_f64().unwrap() < 0.1);
}

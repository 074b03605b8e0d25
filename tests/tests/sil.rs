//! Closed-loop software-in-the-loop flights through the real firmware loop and the CLI.

use clap::Parser;
use firmware_sim::cli::{execute, flight_spec, Cli, ControllerKind, FlightArgs};
use firmware_sim::observe::{CsvLog, Observer, CSV_HEADER};
use firmware_sim::sim::{self, Outcome};
use nalgebra::Vector4;
use plant::{PaperDisturbances, Plant, State};
use std::path::{Path, PathBuf};

fn run_cli(args: &[&str]) -> (u8, String) {
    let cli = Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied()))
        .expect("arguments parse");
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    (code, String::from_utf8(out).expect("utf-8 output"))
}

fn json(args: &[&str]) -> (u8, serde_json::Value) {
    let (code, out) = run_cli(args);
    (
        code,
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}")),
    )
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bctt-sil-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn baseline_flies_the_paper_scenario_without_disturbances() {
    let (code, v) = json(&[
        "run",
        "--scenario",
        "paper",
        "--params",
        "consistent",
        "--gains",
        "baseline",
        "--no-disturbances",
        "--json",
    ]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["completed"], true);
    assert_eq!(v["rate_hz"], 1000.0);
    assert_eq!(v["duration_s"], 100.0);
    no_violations(&v);
    // The ceilings: the errata's figures (2.43, 4.13, 6.82, 0.36) with a few per cent
    // for a different discretisation.
    for (axis, max) in [("x", 2.5), ("y", 4.2), ("z", 6.9), ("psi", 0.37)] {
        let iae = v["iae"][axis].as_f64().unwrap();
        assert!(iae <= max, "IAE {axis} = {iae} > {max}");
    }
}

#[test]
fn paper_gains_diverge_and_say_when() {
    let (code, v) = json(&["run", "--gains", "paper", "--no-disturbances", "--json"]);
    assert_eq!(code, 1);
    assert_eq!(v["completed"], false);
    let t = v["diverged_at_s"].as_f64().unwrap();
    assert!(t > 0.5 && t < 100.0, "{t}");
    assert!(v["divergence_reason"]
        .as_str()
        .unwrap()
        .contains("position error"));
    let (code, _) = run_cli(&["run", "--gains", "paper"]);
    assert_eq!(code, 1);
}

#[test]
fn both_pd_presets_fly_through_the_harness() {
    let (code, v) = json(&[
        "run",
        "--controller",
        "pd",
        "--pd-gains",
        "flying",
        "--no-disturbances",
        "--json",
    ]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["controller"], "pd");
    let (_, v) = json(&[
        "run",
        "--controller",
        "pd",
        "--pd-gains",
        "paper",
        "--no-disturbances",
        "--json",
    ]);
    assert_eq!(
        v["completed"], false,
        "the paper's PD gains do not fly: {v}"
    );
    assert!(v["violations"]["negative_square_demand"].as_u64().unwrap() > 0);
}

#[test]
fn compare_prints_both_controllers_and_their_ratio() {
    let (code, v) = json(&["compare", "--no-disturbances", "--duration", "30", "--json"]);
    assert_eq!(code, 0);
    for c in ["bcttc", "pd"] {
        assert_eq!(v[c]["controller"], c);
        assert!(v[c]["iae"]["x"].as_f64().unwrap() > 0.0);
    }
    let (_, table) = run_cli(&["compare", "--no-disturbances", "--duration", "30"]);
    assert!(
        table.contains("IAE ratio") && table.contains("negative rotor squares"),
        "{table}"
    );
}

#[test]
fn identical_runs_write_identical_logs() {
    let a = tmp("a.csv");
    let b = tmp("b.csv");
    for p in [&a, &b] {
        let (code, _) = run_cli(&[
            "run",
            "--gains",
            "baseline",
            "--duration",
            "5",
            "--dist-scale",
            "d2=0.3,d3=0.3",
            "--log",
            p.to_str().unwrap(),
        ]);
        assert_eq!(code, 0);
    }
    let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(ba.len() > 100_000);
    assert!(ba == bb, "logs differ");
    assert!(String::from_utf8_lossy(&ba).starts_with(CSV_HEADER));
}

fn parse_rows(path: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[..29],
        &CSV_HEADER.split(',').collect::<Vec<_>>()[..29]
    );
    lines
        .map(|l| l.split(',').take(25).map(|v| v.parse().unwrap()).collect())
        .collect()
}

/// The log is the physics: from each logged row (state at t, applied voltages over the tick),
/// one plant tick reproduces the next logged state to 1e-9 relative.
#[test]
fn the_log_reintegrates_to_the_next_row() {
    let path = tmp("physics.csv");
    let (code, _) = run_cli(&[
        "run",
        "--duration",
        "3",
        "--dist-scale",
        "d2=0.3,d3=0.3",
        "--log",
        path.to_str().unwrap(),
    ]);
    assert_eq!(code, 0);
    let rows = parse_rows(&path);
    let spec = flight_spec(
        &FlightArgs {
            dist_scale: Some("d2=0.3,d3=0.3".into()),
            ..default_args()
        },
        ControllerKind::Bcttc,
    )
    .unwrap();
    let plant = Plant::new(spec.params, PaperDisturbances::scaled(spec.disturbances));
    let dt = 1.0 / spec.rate_hz;
    let mut worst = 0.0f64;
    for w in rows.windows(2) {
        let x = State::from_array(w[0][1..21].try_into().unwrap());
        let u = Vector4::new(w[0][21], w[0][22], w[0][23], w[0][24]);
        let next = plant.step(w[0][0], &x, &u, dt, spec.substeps).to_array();
        for (a, b) in next.iter().zip(&w[1][1..21]) {
            worst = worst.max((a - b).abs() / b.abs().max(1.0));
        }
    }
    assert!(worst <= 1e-9, "worst relative mismatch {worst}");
}

fn default_args() -> FlightArgs {
    FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        ..FlightArgs::default()
    }
}

/// The default substeps keep every tick within 1e-6 relative of four times as many: each
/// logged state of a disturbed flight re-integrated over one tick both ways, with every
/// disturbance at full size in the re-integration (the harder case). Components are
/// compared relative to max(|value|, its scale): 1 for positions, velocities, angles and
/// rates; w^m for the speeds.
#[test]
fn default_substeps_converge() {
    let spec = flight_spec(
        &FlightArgs {
            gains: Some("baseline".into()),
            dist_scale: Some("d2=0.3,d3=0.3".into()),
            duration: Some(20.0),
            ..default_args()
        },
        ControllerKind::Bcttc,
    )
    .unwrap();
    let mut rows = Vec::new();
    struct Keep<'a>(&'a mut Vec<(f64, State, [f64; 4])>);
    impl Observer for Keep<'_> {
        fn row(&mut self, r: &firmware_sim::observe::Row) -> std::io::Result<()> {
            self.0.push((r.t, r.x, r.u));
            Ok(())
        }
    }
    let r = sim::fly(&spec, &mut Keep(&mut rows), &mut |_, _| {}).unwrap();
    assert_eq!(r.outcome, Outcome::Completed);
    let plant = Plant::new(spec.params, PaperDisturbances::FULL);
    let dt = 1.0 / spec.rate_hz;
    let n = spec.substeps;
    let scale: Vec<f64> = (0..20)
        .map(|i| if i < 12 { 1.0 } else { spec.params.w_max })
        .collect();
    let mut worst = 0.0f64;
    for (t, x, u) in &rows {
        let a = plant.step(*t, x, &Vector4::from(*u), dt, n).to_array();
        let b = plant.step(*t, x, &Vector4::from(*u), dt, 4 * n).to_array();
        for i in 0..20 {
            worst = worst.max((a[i] - b[i]).abs() / b[i].abs().max(scale[i]));
        }
    }
    println!(
        "substeps {n}: worst one-tick relative difference to {}: {worst:e}",
        4 * n
    );
    assert!(worst <= 1e-6, "{worst}");
}

#[test]
fn default_substeps_follow_the_rate() {
    use firmware_sim::scenario::default_substeps;
    assert_eq!(default_substeps(1000.0), 2);
    assert_eq!(default_substeps(500.0), 4);
    assert_eq!(default_substeps(2000.0), 1);
    assert_eq!(default_substeps(300.0), 7);
}

#[test]
fn a_log_that_cannot_be_written_fails_before_the_flight() {
    let (code, _) = run_cli(&["run", "--log", "/nonexistent-dir/x.csv"]);
    assert_eq!(code, 2);
}

#[test]
fn csv_log_writes_a_header_and_a_row_per_tick() {
    let mut buf = Vec::new();
    let spec = flight_spec(
        &FlightArgs {
            duration: Some(0.01),
            ..default_args()
        },
        ControllerKind::Bcttc,
    )
    .unwrap();
    {
        let mut log = CsvLog::new(&mut buf).unwrap();
        sim::fly(&spec, &mut log, &mut |_, _| {}).unwrap();
        log.finish().unwrap();
    }
    let text = String::from_utf8(buf).unwrap();
    assert_eq!(text.lines().count(), 1 + 10);
    assert!(text
        .lines()
        .skip(1)
        .all(|l| l.split(',').count() == CSV_HEADER.split(',').count()));
}

#[test]
fn yaw_last_flies_every_disturbance_at_full_size() {
    let (code, v) = json(&["run", "--gains", "yaw-last", "--json"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["disturbances"], true);
    no_violations(&v);
    // The ceilings for the full-size flight.
    for (axis, max) in [("x", 8.0), ("y", 40.0), ("z", 16.0)] {
        let iae = v["iae"][axis].as_f64().unwrap();
        assert!(iae <= max, "IAE {axis} = {iae} > {max}");
        assert!(v["max_abs_after_20s"][axis].as_f64().unwrap() < 1.0, "{v}");
    }
    // Yaw let go settles where d2's yaw component is stable, +-pi/2.
    let yaw = v["final_yaw_rad"].as_f64().unwrap();
    assert!(
        (yaw.abs() - core::f64::consts::FRAC_PI_2).abs() < 0.3,
        "{yaw}"
    );
}

fn iae(v: &serde_json::Value, axis: &str) -> f64 {
    v["iae"][axis].as_f64().unwrap()
}

fn no_violations(v: &serde_json::Value) {
    for k in [
        "voltage",
        "motor_speed",
        "propeller_speed",
        "negative_square_demand",
        "non_finite",
    ] {
        assert_eq!(v["violations"][k], 0, "{k}: {v}");
    }
}

/// The designed preset flies every disturbance at full size inside the ceilings
/// (IAE x 8, y 40, z 16 m s), and the same flight at 500 Hz and 2 kHz gives the same IAE to
/// within 10 % per axis.
#[test]
fn tuned_flies_every_disturbance_at_full_size_at_any_rate() {
    let (code, at_1k) = json(&["run", "--gains", "tuned", "--json"]);
    assert_eq!(code, 0, "{at_1k}");
    assert_eq!(at_1k["disturbances"], true);
    no_violations(&at_1k);
    for (axis, max) in [("x", 8.0), ("y", 40.0), ("z", 16.0)] {
        assert!(iae(&at_1k, axis) <= max, "IAE {axis}: {at_1k}");
        assert!(
            at_1k["max_abs_after_20s"][axis].as_f64().unwrap() < 1.0,
            "{at_1k}"
        );
    }
    for rate in ["500", "2000"] {
        let (code, v) = json(&["run", "--gains", "tuned", "--rate", rate, "--json"]);
        assert_eq!(code, 0, "{rate} Hz: {v}");
        no_violations(&v);
        for axis in ["x", "y", "z"] {
            let ratio = iae(&v, axis) / iae(&at_1k, axis);
            assert!(
                (ratio - 1.0).abs() < 0.1,
                "{rate} Hz, {axis}: ratio {ratio}"
            );
        }
    }
}

/// Without disturbances the designed preset tracks yaw from the first second (its yaw IAE is
/// below the baseline's) and completes without a violation; its position IAE is within 15 % of
/// the baseline's (it is stiffer against d1 and d2, not faster on a clean flight).
#[test]
fn tuned_tracks_yaw_without_disturbances() {
    let (code, tuned) = json(&["run", "--gains", "tuned", "--no-disturbances", "--json"]);
    let (_, base) = json(&["run", "--gains", "baseline", "--no-disturbances", "--json"]);
    assert_eq!(code, 0, "{tuned}");
    no_violations(&tuned);
    assert!(iae(&tuned, "psi") < iae(&base, "psi"), "{tuned}");
    assert!(tuned["max_abs_after_20s"]["psi"].as_f64().unwrap() < 0.05);
    for axis in ["x", "y", "z"] {
        let ratio = iae(&tuned, axis) / iae(&base, axis);
        assert!(ratio < 1.15, "{axis}: {ratio}");
    }
}

/// `margin --gains tuned`: it survived d2 and d3 at every scale of the grid up to full size on
/// `libm`'s trigonometry, and survives to 0.572 of full size on the f32 mathematics, whose
/// results differ from `libm`'s in the last bits: `tuned`, chosen on one flight, is fragile in
/// that way (`docs/ERRATA.md`, "Gain design"). Seeded and deterministic; the default survives
/// every scale on both.
#[test]
fn tuned_survival_moves_with_round_off() {
    let (code, v) = json(&["margin", "--gains", "tuned", "--json"]);
    assert_eq!(code, 0, "{v}");
    let survive = v["survive"].as_f64().unwrap();
    assert!((survive - 0.571875).abs() < 1e-9, "{v}");
    let (code, v) = json(&["margin", "--json"]);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["survive"].as_f64().unwrap(), 1.0, "{v}");
}

#[test]
fn gains_reports_theorem_1() {
    let (code, v) = json(&["gains", "--gains", "paper", "--json"]);
    assert_eq!(code, 0);
    assert!((v["alpha"].as_f64().unwrap() - 0.5).abs() < 1e-6, "{v}");
    assert!(v["limiting"].as_str().unwrap().starts_with("gamma12"));
    assert_eq!(
        v["conditions"].as_array().unwrap().len(),
        bctt_core::theorem::CONDITIONS
    );
}

#[test]
fn batch_summaries_do_not_depend_on_the_thread_count() {
    for sensors in ["ideal", "mocap"] {
        same_summary_on_one_and_two_threads(sensors);
    }
}

fn same_summary_on_one_and_two_threads(sensors: &str) {
    use firmware_sim::batch;
    let spec = flight_spec(
        &FlightArgs {
            duration: Some(3.0),
            dist_scale: Some("d2=0.3,d3=0.3".into()),
            sensors: Some(sensors.into()),
            ..default_args()
        },
        ControllerKind::Bcttc,
    )
    .unwrap();
    let summary = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = pool.install(|| batch::run(&spec, 12, 7, &|_| {}));
        let mut v = batch::summary(&out, 12, 7, &[], 0.0, 1.0, 3000);
        v.timing = batch::Timing::default();
        v.to_json().to_string()
    };
    let one = summary(1);
    assert_eq!(one, summary(2));
    assert!(one.contains("\"runs\":12"), "{one}");
}

/// Every failed flight of a batch is counted once in `failure_modes`: a lost flight by what
/// ended it, a completed one that did not track as `untracked`; `error_after_20s` agrees. The paper's gains are unstable
/// at hover (every flight lost), 2 m/s^2 gusts leave the default gains completed but off by
/// more than 0.5 m (docs/book/src/errata/measured.md, "Faults and bad input"), and the default gains on a clean start fly
/// and track every flight.
#[test]
fn batch_failure_modes_count_every_failed_flight_once() {
    for (args, lost_all, untracked) in [
        (
            &["--gains", "paper", "--no-disturbances", "--duration", "5"][..],
            true,
            false,
        ),
        (
            &["--faults", "gust", "--no-disturbances", "--duration", "30"][..],
            false,
            true,
        ),
        (&["--no-disturbances", "--duration", "25"][..], false, false),
    ] {
        let runs = 6.0;
        let mut cmd = vec!["batch", "--runs", "6", "--seed", "1", "--json"];
        cmd.extend_from_slice(args);
        let (_, v) = json(&cmd);
        let f = &v["failure_modes"];
        let n = |k: &str| f[k].as_u64().unwrap_or_else(|| panic!("{k}: {f}")) as f64;
        let lost = n("tilt") + n("position") + n("non_finite") + n("firmware_fault") + n("link");
        let completed = v["completed_fraction"].as_f64().unwrap() * runs;
        let tracked = v["tracked_fraction"].as_f64().unwrap() * runs;
        assert_eq!(lost, runs - completed, "{args:?}: {v}");
        assert_eq!(n("untracked"), completed - tracked, "{args:?}: {v}");
        assert_eq!(lost == runs, lost_all, "{args:?}: {v}");
        assert_eq!(n("untracked") > 0.0, untracked, "{args:?}: {v}");
        // The largest error after 20 s is what tracking is held against: null when no flight
        // flew past 20 s, at or beyond the 0.5 m limit exactly when a completed flight did not
        // track.
        let e = &v["error_after_20s"];
        if lost_all {
            assert!(e.is_null(), "{v}");
        } else {
            let p = |k: &str| e[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
            assert!(
                0.0 < p("p50") && p("p50") <= p("p95") && p("p95") <= p("max"),
                "{v}"
            );
            assert_eq!(p("max") >= 0.5, untracked, "{args:?}: {v}");
        }
        let when = &f["lost_at_s"];
        if lost == 0.0 {
            assert!(when.is_null(), "{v}");
        } else {
            let t = |k: &str| when[k].as_f64().unwrap();
            let duration: f64 = args[args.len() - 1].parse().unwrap();
            assert!(0.0 < t("p50") && t("p50") <= t("p95"), "{v}");
            assert!(t("p95") <= t("max") && t("max") <= duration, "{v}");
        }
    }
    let (_, text) = text_of(&[
        "batch",
        "--runs",
        "2",
        "--seed",
        "1",
        "--gains",
        "paper",
        "--no-disturbances",
        "--duration",
        "5",
    ]);
    assert!(text.contains("lost 2 (at p50 "), "{text}");
    assert!(
        !text.contains("largest position error after 20 s"),
        "{text}"
    );
}

/// The margin is the largest scale at and below which every flown scale passes: `yaw-last`
/// survives full size and most of the grid, but is lost at 0.15 (and 0.6, 0.75, 0.85), so its
/// survive margin lies in [0.1, 0.15), found by bisection between those two grid points.
#[test]
fn margin_flies_a_grid_and_bisects_below_the_first_failure() {
    let (code, v) = json(&["margin", "--gains", "yaw-last", "--json"]);
    assert_eq!(code, 0);
    let flown = v["survive_flown"].as_array().unwrap();
    assert_eq!(flown.len(), 21 + 4, "{v}");
    assert_eq!(
        flown[20],
        serde_json::json!([1.0, true]),
        "full size passes"
    );
    assert_eq!(flown[3], serde_json::json!([0.15, false]));
    let s = v["survive"].as_f64().unwrap();
    assert!((0.1..0.15).contains(&s), "{v}");
    assert!(v["survive_iae"]["x"].as_f64().unwrap() < 8.0);
    // Yaw-last takes yaw only at a capture after 20 s, so it never tracks by the criterion.
    assert_eq!(v["track"], 0.0, "{v}");
    assert!(v["track_iae"].is_null());
    // Tracking the position alone asks less than tracking with the yaw and more than
    // surviving: track <= track_position <= survive.
    let tp = v["track_position"].as_f64().unwrap();
    assert!(tp <= s, "{v}");
    assert_eq!(v["track_position_flown"].as_array().unwrap()[0][0], 0.0);
}

/// Text output of a command line.
fn text_of(args: &[&str]) -> (u8, String) {
    let cli =
        Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied())).unwrap();
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    (code, String::from_utf8(out).unwrap())
}

#[test]
fn a_flight_lost_before_20_s_has_no_after_20_s_figure() {
    for args in [
        &["run", "--gains", "paper", "--no-disturbances"][..],
        &[
            "run",
            "--gains",
            "baseline",
            "--sensors",
            "mocap",
            "--no-disturbances",
        ],
    ] {
        let (code, table) = text_of(args);
        assert_eq!(code, 1, "{table}");
        // One dash per axis in the after-20 s column, and no zero posing as a figure there.
        assert_eq!(table.matches('—').count(), 4, "{table}");
        assert!(table.contains("cover the"), "{table}");
        let mut json_args = args.to_vec();
        json_args.push("--json");
        let (_, out) = text_of(&json_args);
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        for axis in ["x", "y", "z", "psi"] {
            assert!(v["max_abs_after_20s"][axis].is_null(), "{v}");
        }
    }
}

#[test]
fn compare_takes_no_ratio_over_flights_of_different_length() {
    // With every disturbance the PD is lost (at 1.888 s) and the BCTTC flies the 100 s: the
    // table says when, and the common interval is the PD's, to the tick.
    let (code, table) = text_of(&["compare"]);
    assert_eq!(code, 0, "{table}");
    assert!(!table.contains("IAE ratio ITAE ratio"), "{table}");
    let (_, out) = text_of(&["compare", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["bcttc"]["completed"], true, "{v}");
    assert_eq!(v["pd"]["completed"], false, "{v}");
    let lost = v["pd"]["diverged_at_s"].as_f64().unwrap();
    assert!(
        table.contains(&format!("PD lost at {lost:.3} s: no ratio")),
        "{table}"
    );
    let rate = v["pd"]["rate_hz"].as_f64().unwrap();
    assert_eq!(v["common"]["ticks"], (lost * rate).round() as u64, "{v}");
    assert_eq!(v["common"]["t_s"], lost, "{v}");
    // Over the interval both flew, the BCTTC is ahead on every axis.
    for axis in ["x", "y", "z", "psi"] {
        let b = v["common"]["bcttc_iae"][axis].as_f64().unwrap();
        let p = v["common"]["pd_iae"][axis].as_f64().unwrap();
        assert!(b < p, "{axis}: {b} vs {p}");
    }
    // Without disturbances both fly the 100 s, and the ratio is printed.
    let (_, table) = text_of(&["compare", "--no-disturbances"]);
    assert!(table.contains("IAE ratio ITAE ratio"), "{table}");
    let (_, out) = text_of(&["compare", "--no-disturbances", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["common"].is_null(), "{v}");
}

/// `examples/fast-position.toml` flies the paper's flights to completion without a violation,
/// inside the robust-flight issue's IAE bounds on x and z with every disturbance (x 5, z 8 m s)
/// and on every axis without (no worse than `baseline` on x, y, z, and better than `robust`,
/// its base). With every disturbance its y is at the 8 m s: 8.16 as measured, and 7.48
/// to 8.16 over reacquire rates of 0.1 to 0.3 rad/s, so the test bounds it at 8.5, what that
/// spread allows and no more. Without disturbances it yields yaw at the take-off's thrust cap
/// and takes it back at 0.93 s through the reacquire turn (`YawYield::reacquire_rate`): its
/// yaw IAE is bounded at 1 rad s, against 0.41 measured (0.39 to 0.57 over the same rates)
/// and 15.7 when yaw waited for the reference to come round (docs/book/src/errata/measured.md, "A faster position
/// loop"). The flights are deterministic; the bounds are the issue's or stated here, not the
/// measured values (3.63, 8.16, 6.71 and 2.21, 1.94, 5.14).
#[test]
fn the_fast_position_example_flies_the_paper_inside_the_iae_bounds() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/fast-position.toml");
    let gains = file.to_str().unwrap();
    let (code, all) = json(&["run", "--gains", gains, "--json"]);
    assert_eq!(code, 0, "{all}");
    no_violations(&all);
    for (axis, max) in [("x", 5.0), ("y", 8.5), ("z", 8.0)] {
        assert!(iae(&all, axis) <= max, "IAE {axis}: {all}");
    }
    let (code, clean) = json(&["run", "--gains", gains, "--no-disturbances", "--json"]);
    let (_, base) = json(&["run", "--gains", "baseline", "--no-disturbances", "--json"]);
    let (_, robust) = json(&["run", "--gains", "robust", "--no-disturbances", "--json"]);
    assert_eq!(code, 0, "{clean}");
    no_violations(&clean);
    for axis in ["x", "y", "z"] {
        assert!(iae(&clean, axis) <= iae(&base, axis), "{axis}: {clean}");
        assert!(iae(&clean, axis) < iae(&robust, axis), "{axis}: {clean}");
    }
    assert!(iae(&clean, "psi") < 1.0, "{clean}");
}

/// The default, `robust-id` (the identified example with half the yaw torque level given up
/// while a motor voltage is at its top, and the yaw-rate feedback within 0.25 rad/s),
/// completes at least nine in ten flights of everything at once (the robust-flight issue's
/// bound: every disturbance at full size, every fault, a 20 % mismatch), here over the
/// batch's first 100 flights, and more than the identified example completes of the same
/// flights. Measured: 97 and 76 of the 100 (docs/book/src/errata/measured.md, "Yaw last at the motors' top"); the bound
/// is the issue's, and the flights are deterministic. Every command is in range and finite.
#[test]
fn the_default_completes_nine_in_ten_of_everything_at_once() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let completed = |file: Option<&str>| {
        let gains = file.map(|f| dir.join(f));
        let gains: Vec<&str> = gains
            .iter()
            .flat_map(|g| ["--gains", g.to_str().unwrap()])
            .collect();
        let args = [
            "batch",
            "--runs",
            "100",
            "--seed",
            "1",
            "--faults",
            "all",
            "--mismatch",
            "0.2",
            "--json",
        ];
        let (_, v) = json(&[&args[..], &gains].concat());
        for k in [
            "panics",
            "refused",
            "non_finite_commands",
            "commands_out_of_range",
        ] {
            assert_eq!(v[k], 0, "{file:?} {k}: {v}");
        }
        v["completed_fraction"].as_f64().unwrap()
    };
    let default = completed(None);
    assert!(default >= 0.9, "{default}");
    let identified = completed(Some("identified.toml"));
    assert!(default > identified, "{default} vs {identified}");
}

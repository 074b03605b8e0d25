//! `params`, parameter files, scenario files and gains files: the numbers, and refusals that
//! name the file, the line and the field.

use clap::Parser;
use firmware_sim::cli::{execute, Cli};
use firmware_sim::params_file;
use firmware_sim::scenario::Scenario;
use std::path::{Path, PathBuf};

fn run_cli(args: &[&str]) -> (u8, String) {
    let cli =
        Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied())).unwrap();
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    (code, String::from_utf8(out).unwrap())
}

fn write(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bctt-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn near(v: &serde_json::Value, key: &str, want: f64, tol: f64) {
    let got = v[key].as_f64().unwrap_or_else(|| panic!("{key} missing"));
    assert!(
        (got - want).abs() <= tol,
        "{key} = {got}, want {want} +- {tol}"
    );
}

#[test]
fn params_json_reports_the_consistent_set() {
    let (code, out) = run_cli(&["params", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    near(&v, "thrust_to_weight", 1.94, 0.01);
    near(&v, "hover_voltage", 8.51, 0.02);
    near(&v, "we_at_full_voltage", 368.3, 0.5);
    near(&v, "w_max", 314.16, 0.005);
    near(&v, "we_max", 314.16, 0.005);
    assert_eq!(v["feasible"], true);
    assert_eq!(v["g5_includes_inertia"], true);
    for k in [
        "g",
        "m",
        "b",
        "l",
        "c",
        "n",
        "k",
        "r",
        "Cm",
        "Ce",
        "Jm",
        "Jr",
        "Ra",
        "Ir",
        "Dx",
        "Dy",
        "Dz",
        "Jx",
        "Jy",
        "Jz",
        "eta",
        "u5_dead",
        "u5_max",
        "w_at_full_voltage",
        "thrust_max",
        "hover_nominal_voltage",
    ] {
        assert!(v[k].is_number(), "{k} missing");
    }
}

#[test]
fn params_paper_literal_is_refused_for_its_thrust() {
    let (code, out) = run_cli(&["params", "--params", "paper-literal", "--json"]);
    assert_eq!(code, 1);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["feasible"], false);
    let reasons = v["reasons"].as_array().unwrap();
    assert!(
        reasons
            .iter()
            .any(|r| r.as_str().unwrap().contains("maximum thrust")),
        "{reasons:?}"
    );
    let (code, table) = run_cli(&["params", "--params", "paper-literal"]);
    assert_eq!(code, 1);
    assert!(table.contains("cannot hover"));
}

const FULL: &str = "g = 9.806\nm = 0.65\nb = 3.13e-5\nl = 0.232\nc = 1e-5\nn = 7.0365e-7\nk = 7.5e-7\nr = 1\nCm = 0.08\nCe = 0.0415\nJm = 4e-4\nJr = 6e-3\nRa = 0.036\nIr = 6e-5\nDx = 1e-6\nDy = 1e-6\nDz = 1e-4\nJx = 0.015\nJy = 0.015\nJz = 0.026\neta = 0.9\nw_max = 314.159\nwe_max = 314.159\nu5_dead = 0.2\nu5_max = 14\ng5_includes_inertia = true\n";

fn refused(path: &Path, field: &str, line: Option<usize>) {
    let err = params_file::resolve(path.to_str().unwrap()).unwrap_err();
    assert_eq!(err.field.as_deref(), Some(field), "{err}");
    assert_eq!(err.line, line, "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains(path.to_str().unwrap()) && msg.contains(field),
        "{msg}"
    );
    let (code, _) = run_cli(&["params", "--params", path.to_str().unwrap()]);
    assert_eq!(code, 2);
}

#[test]
fn a_complete_parameter_file_is_accepted() {
    let p = write("full.toml", FULL);
    let np = params_file::resolve(p.to_str().unwrap()).unwrap();
    assert!((np.params.b - 3.13e-5).abs() < 1e-12);
    assert!(np.params.feasibility([1.0; 5]).is_feasible());
}

#[test]
fn parameter_files_with_bad_fields_are_refused_naming_file_line_field() {
    // Missing: no line to point at.
    refused(
        &write("missing.toml", &FULL.replace("Ir = 6e-5\n", "")),
        "Ir",
        None,
    );
    // Unknown, line 27.
    refused(
        &write("unknown.toml", &format!("{FULL}Iz = 3\n")),
        "Iz",
        Some(27),
    );
    // Non-finite, line 2.
    refused(
        &write("nan.toml", &FULL.replace("m = 0.65", "m = nan")),
        "m",
        Some(2),
    );
    // Non-positive, line 14.
    refused(
        &write("neg.toml", &FULL.replace("Ir = 6e-5", "Ir = -6e-5")),
        "Ir",
        Some(14),
    );
    refused(
        &write("zero.toml", &FULL.replace("Jz = 0.026", "Jz = 0")),
        "Jz",
        Some(20),
    );
    // Mistyped, line 5.
    refused(
        &write("type.toml", &FULL.replace("c = 1e-5", "c = \"small\"")),
        "c",
        Some(5),
    );
}

#[test]
fn a_based_parameter_file_overrides_some_fields() {
    let p = write("based.toml", "base = \"consistent\"\nm = 0.7\n");
    let np = params_file::resolve(p.to_str().unwrap()).unwrap();
    assert_eq!(np.params.m, 0.7);
    assert_eq!(np.params.b, 3.13e-5);
}

#[test]
fn scenario_files_are_read_and_checked() {
    let p = write(
        "hover.toml",
        "trajectory = \"hover\"\nhover_position = [0.0, 0.0, 2.0]\nduration_s = 2.0\n[initial]\nposition = [0.0, 0.0, 2.0]\n[disturbances]\nd1 = 0.0\nd2 = 0.0\nd3 = 0.0\nd4 = 0.0\nd5 = 0.0\n",
    );
    let (code, out) = run_cli(&["run", "--scenario", p.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{out}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    // A 2 s flight has no error after 20 s: null, not a perfect zero.
    assert!(v["max_abs_after_20s"]["x"].is_null(), "{v}");
    // Holding the start point: no lateral error at all; z sags about a centimetre while mu_5
    // learns the dead zone (v_5 of (112) starts at the applied, not the nominal, voltage).
    assert!(v["iae"]["x"].as_f64().unwrap() < 1e-6, "{v}");
    assert!(v["iae"]["z"].as_f64().unwrap() < 0.05, "{v}");

    let bad = write(
        "bad.toml",
        "duration_s = 10\nrate_hz = 1000\n[initial]\nposition = [1.0, 0.0]\n",
    );
    let err = Scenario::resolve(bad.to_str().unwrap()).unwrap_err();
    assert_eq!(err.line, Some(4), "{err}");
    assert_eq!(err.field.as_deref(), Some("position"), "{err}");
    let bad = write("bad2.toml", "duration_s = -1\n");
    let err = Scenario::resolve(bad.to_str().unwrap()).unwrap_err();
    assert_eq!(
        (err.line, err.field.as_deref()),
        (Some(1), Some("duration_s")),
        "{err}"
    );
    let bad = write("bad3.toml", "rate_hz = 1000\nwind = 3\n");
    let err = Scenario::resolve(bad.to_str().unwrap()).unwrap_err();
    assert_eq!(
        (err.line, err.field.as_deref()),
        (Some(2), Some("wind")),
        "{err}"
    );
    let (code, _) = run_cli(&["run", "--scenario", bad.to_str().unwrap()]);
    assert_eq!(code, 2);
}

#[test]
fn gains_files_are_validated_by_the_controller() {
    let ok = write(
        "g.toml",
        "base = \"baseline\"\np2 = [4.0, 4.0, 2.0]\n[options]\npriority = \"yaw-first\"\n",
    );
    let (code, _) = run_cli(&[
        "run",
        "--gains",
        ok.to_str().unwrap(),
        "--duration",
        "1",
        "--no-disturbances",
    ]);
    assert_eq!(code, 0);
    let bad = write(
        "gbad.toml",
        "base = \"baseline\"\n\np3 = [10.0, -1.0, 10.0]\n",
    );
    let (code, _) = run_cli(&["run", "--gains", bad.to_str().unwrap()]);
    assert_eq!(code, 2);
    let model = bctt_core::NominalModel::consistent();
    let err = firmware_sim::gains_file::resolve(bad.to_str().unwrap(), &model).unwrap_err();
    assert_eq!(
        (err.line, err.field.as_deref()),
        (Some(3), Some("p3")),
        "{err}"
    );
}

#[test]
fn the_setpoint_shaper_is_set_turned_off_or_refused_by_line_and_field() {
    let model = bctt_core::NominalModel::consistent();
    let resolve = |name: &str, text: &str| {
        firmware_sim::gains_file::resolve(write(name, text).to_str().unwrap(), &model)
    };
    // `robust` has it on; a file turns it off with `false`, or sets its poles.
    let on = resolve("s0.toml", "base = \"robust\"\n").unwrap();
    assert_eq!(
        on.options.reference_shaping,
        Some(bctt_core::design::ROBUST_SHAPING)
    );
    let off = resolve("s1.toml", "[options]\nreference_shaping = false\n").unwrap();
    assert_eq!(off.options.reference_shaping, None);
    let set = resolve("s2.toml", "[options]\nreference_shaping = 3\n").unwrap();
    assert_eq!(set.options.reference_shaping, Some(3.0));
    // A word, or poles that are not positive: refused at the line and the field.
    for (text, why) in [
        (
            "[options]\n\nreference_shaping = \"fast\"\n",
            "a number or false",
        ),
        ("[options]\n\nreference_shaping = -2.0\n", "positive"),
    ] {
        let err = resolve("s3.toml", text).unwrap_err();
        assert_eq!(
            (err.line, err.field.as_deref()),
            (Some(3), Some("reference_shaping")),
            "{err}"
        );
        assert!(err.to_string().contains(why), "{err}");
    }
}

#[test]
fn the_back_emf_and_drag_identifications_are_the_defaults_and_a_file_sets_or_refuses_them() {
    let model = bctt_core::NominalModel::consistent();
    let resolve = |name: &str, text: &str| {
        firmware_sim::gains_file::resolve(write(name, text).to_str().unwrap(), &model)
    };
    let robust = resolve("e0.toml", "base = \"robust\"\n").unwrap();
    let default = resolve("e4.toml", "").unwrap();
    type Get = fn(&bctt_core::Options) -> Option<f32>;
    let keys: [(&str, Get); 2] = [
        ("back_emf_identification", |o| o.back_emf_identification),
        ("drag_identification", |o| o.drag_identification),
    ];
    for (key, get) in keys {
        assert_eq!(get(&robust.options), None, "{key}");
        // The default, `robust-id`, identifies both with a time constant of 1 s.
        assert_eq!(get(&default.options), Some(1.0), "{key}");
        let set = resolve("e1.toml", &format!("[options]\n{key} = 1.5\n")).unwrap();
        assert_eq!(get(&set.options), Some(1.5), "{key}");
        let off = resolve("e2.toml", &format!("[options]\n{key} = false\n")).unwrap();
        assert_eq!(get(&off.options), None, "{key}");
        let err = resolve("e3.toml", &format!("[options]\n\n{key} = 0\n")).unwrap_err();
        assert_eq!(
            (err.line, err.field.as_deref()),
            (Some(3), Some(key)),
            "{err}"
        );
        assert!(err.to_string().contains("positive"), "{err}");
    }
    // `examples/identified.toml`: `robust` with both at 1 s, nothing else moved.
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/identified.toml");
    let both = firmware_sim::gains_file::resolve(file.to_str().unwrap(), &model).unwrap();
    let mut want = robust.options;
    want.back_emf_identification = Some(1.0);
    want.drag_identification = Some(1.0);
    assert_eq!(both.options, want);
    assert_eq!(both.gains, robust.gains);
    // `examples/yaw-desaturation.toml`: the identified example with half the yaw level given
    // up at a motor's top voltage. The default `robust-id` is that with the yaw-rate feedback
    // held within 0.25 rad/s: the same gains, as the bound is an option.
    let file =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/yaw-desaturation.toml");
    let desat = firmware_sim::gains_file::resolve(file.to_str().unwrap(), &model).unwrap();
    want.yaw_desaturation = Some(0.5);
    assert_eq!(desat.options, want);
    assert_eq!(desat.gains, robust.gains);
    want.max_yaw_rate = Some(bctt_core::design::ROBUST_ID_MAX_YAW_RATE);
    assert_eq!((default.options, default.gains), (want, robust.gains));
    let named = firmware_sim::gains_file::resolve("robust-id", &model).unwrap();
    assert_eq!((named.options, named.gains), (want, robust.gains));
    // `examples/nominal-constants.toml`: the default with its four additions off: `robust`.
    let file =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/nominal-constants.toml");
    let nominal = firmware_sim::gains_file::resolve(file.to_str().unwrap(), &model).unwrap();
    assert_eq!(
        (nominal.options, nominal.gains),
        (robust.options, robust.gains)
    );
}

#[test]
fn the_yaw_desaturation_is_the_defaults_and_a_file_sets_or_refuses_it() {
    let model = bctt_core::NominalModel::consistent();
    let resolve = |name: &str, text: &str| {
        firmware_sim::gains_file::resolve(write(name, text).to_str().unwrap(), &model)
    };
    let key = "yaw_desaturation";
    let robust = resolve("y0.toml", "base = \"robust\"\n").unwrap();
    assert_eq!(robust.options.yaw_desaturation, None);
    let default = resolve("y4.toml", "").unwrap();
    assert_eq!(default.options.yaw_desaturation, Some(0.5));
    let set = resolve("y1.toml", &format!("[options]\n{key} = 0.25\n")).unwrap();
    assert_eq!(set.options.yaw_desaturation, Some(0.25));
    let off = resolve("y2.toml", &format!("[options]\n{key} = false\n")).unwrap();
    assert_eq!(off.options.yaw_desaturation, None);
    for (value, says) in [("0", "positive"), ("1.0", "range")] {
        let err = resolve("y3.toml", &format!("[options]\n\n{key} = {value}\n")).unwrap_err();
        assert_eq!(
            (err.line, err.field.as_deref()),
            (Some(3), Some(key)),
            "{err}"
        );
        assert!(err.to_string().contains(says), "{value}: {err}");
    }
}

#[test]
fn the_dead_zone_inverse_is_robusts_and_a_file_sets_it() {
    let model = bctt_core::NominalModel::consistent();
    let resolve = |name: &str, text: &str| {
        firmware_sim::gains_file::resolve(write(name, text).to_str().unwrap(), &model)
    };
    assert!(
        resolve("z0.toml", "base = \"robust\"\n")
            .unwrap()
            .options
            .dead_zone_inverse
    );
    assert!(
        !resolve("z1.toml", "base = \"tuned\"\n")
            .unwrap()
            .options
            .dead_zone_inverse
    );
    let off = resolve("z2.toml", "[options]\ndead_zone_inverse = false\n").unwrap();
    assert!(!off.options.dead_zone_inverse);
    let err = resolve("z3.toml", "[options]\n\ndead_zone_inverse = 1\n").unwrap_err();
    assert_eq!(err.line, Some(3), "{err}");
    assert!(err.to_string().contains("dead_zone_inverse"), "{err}");
}

#[test]
fn the_attitude_observer_and_drift_lost_are_robusts_and_a_file_sets_them() {
    let model = bctt_core::NominalModel::consistent();
    let resolve = |name: &str, text: &str| {
        firmware_sim::gains_file::resolve(write(name, text).to_str().unwrap(), &model)
    };
    let robust = resolve("o0.toml", "base = \"robust\"\n").unwrap().options;
    assert_eq!(
        robust.attitude_observer,
        Some(bctt_core::design::ROBUST_ATTITUDE_OBSERVER)
    );
    let drift = |o: &bctt_core::Options| o.yaw_yield.unwrap().drift_lost;
    assert_eq!(drift(&robust), bctt_core::design::ROBUST_DRIFT_LOST);
    let tuned = resolve("o1.toml", "base = \"tuned\"\n").unwrap().options;
    assert_eq!(tuned.attitude_observer, None);
    assert_eq!(drift(&tuned), f32::MAX);
    // A partial yaw_yield table keeps the base's other fields.
    let text = "[options]\nattitude_observer = 2.5\nyaw_yield = { drift_lost = 0.3 }\n";
    let set = resolve("o2.toml", text).unwrap().options;
    assert_eq!(set.attitude_observer, Some(2.5));
    assert_eq!(drift(&set), 0.3);
    assert_eq!(
        set.yaw_yield.unwrap().rate_lost,
        robust.yaw_yield.unwrap().rate_lost
    );
    // lambda dt >= 1 at the 1 kHz the file is validated at is refused, with its line.
    let err = resolve("o3.toml", "[options]\n\nattitude_observer = 1000.0\n").unwrap_err();
    assert!(err.to_string().contains("attitude_observer"), "{err}");
    let err = resolve("o4.toml", "[options]\nyaw_yield = { drift_lost = -1.0 }\n").unwrap_err();
    assert!(err.to_string().contains("drift_lost"), "{err}");
}

#[test]
fn bad_flags_exit_2() {
    for args in [
        &["run", "--rate", "0"][..],
        &["run", "--dist-scale", "d9=1"],
        &["run", "--dist-scale", "d1=x"],
        &["run", "--scenario", "nowhere"],
        &["run", "--gains", "fast"],
        &["run", "--pd-gains", "fast", "--controller", "pd"],
    ] {
        let (code, _) = run_cli(args);
        assert_eq!(code, 2, "{args:?}");
    }
}

/// The gains files the errata cite as evidence stay valid.
#[test]
fn the_errata_evidence_files_resolve() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/evidence");
    let model = bctt_core::NominalModel::consistent();
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            firmware_sim::gains_file::resolve(path.to_str().unwrap(), &model)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert_eq!(n, 8);
}

/// A `[design]` table is checked like any other field: it designs from `tuned` only, and a
/// spec the vehicle cannot hover with is refused with exit 2, naming the table.
#[test]
fn design_tables_are_refused_with_the_field_named() {
    let model = bctt_core::NominalModel::consistent();
    let dir = std::env::temp_dir().join(format!("bctt-design-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, text, field) in [
        (
            "d1.toml",
            "base = \"baseline\"\n[design]\nvelocity_ratio = 1.0\n",
            "base",
        ),
        ("d2.toml", "[design]\nthrust_reserve = 0.4\n", "design"),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let err = firmware_sim::gains_file::resolve(path.to_str().unwrap(), &model).unwrap_err();
        assert_eq!(err.field.as_deref(), Some(field), "{err:?}");
    }
    let ok = dir.join("d3.toml");
    std::fs::write(&ok, "[design]\nvelocity_ratio = 1.3\n").unwrap();
    let g = firmware_sim::gains_file::resolve(ok.to_str().unwrap(), &model).unwrap();
    assert!(g.design.is_some());
}

/// `examples/fast-position.toml`: the design's `vertical_ratio` and the yaw supervisor's
/// `thrust_hold_s` and `reacquire_rate`, set over `robust`, and each refused out of its domain
/// with its line.
#[test]
fn the_fast_position_example_sets_the_vertical_ratio_and_the_thrust_hold() {
    let model = bctt_core::NominalModel::consistent();
    let resolve = |name: &str, text: &str| {
        firmware_sim::gains_file::resolve(write(name, text).to_str().unwrap(), &model)
    };
    let robust = resolve("f0.toml", "base = \"robust\"\n").unwrap();
    assert_eq!(robust.gains.p11[2], robust.gains.p11[0]);
    assert_eq!(robust.options.yaw_yield.unwrap().thrust_hold_s, 0.0);
    assert_eq!(robust.options.yaw_yield.unwrap().reacquire_rate, 0.0);
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/fast-position.toml");
    let fast = firmware_sim::gains_file::resolve(path.to_str().unwrap(), &model).unwrap();
    let (g, r) = (&fast.gains, &robust.gains);
    // P_12 = P_11 (velocity_ratio 1), z 1.5 times x and y.
    assert_eq!(g.p11[0], r.p11[0]);
    assert_eq!(g.p12[0], g.p11[0]);
    assert_eq!(g.p11[2], 1.5 * g.p11[0]);
    assert_eq!(g.p12[2], 1.5 * g.p12[0]);
    // epsilon_1 = 1 / (2 P_11).
    assert!(
        (g.filter_tc[0] * 2.0 * g.p11[0] - 1.0).abs() < 1e-6,
        "{}",
        g.filter_tc[0]
    );
    let y = fast.options.yaw_yield.unwrap();
    assert_eq!(y.thrust_hold_s, 0.5);
    assert_eq!(y.reacquire_rate, 0.2);
    assert_eq!(y.drift_lost, robust.options.yaw_yield.unwrap().drift_lost);
    for (text, field) in [
        ("[design]\n\nvertical_ratio = 0.0\n", "vertical_ratio"),
        (
            "[options]\n\nyaw_yield = { thrust_hold_s = -0.5 }\n",
            "thrust_hold_s",
        ),
        (
            "[options]\n\nyaw_yield = { reacquire_rate = -0.1 }\n",
            "reacquire_rate",
        ),
    ] {
        let err = resolve("f1.toml", text).unwrap_err();
        assert!(err.to_string().contains(field), "{err}");
    }
}

/// A malformed `--rc` script: exit 2, and the error names the file, the line and the column.
#[test]
fn a_bad_rc_script_exits_2_naming_the_line_and_the_column() {
    let path = write(
        "bad-rc.csv",
        "t,roll,pitch,throttle,yaw,arm,kill,mode\n0,0,0,0,0,0,0,hold\n1,0,0,0,0,1,0,climb\n",
    );
    let err = firmware_sim::rc::RcScript::read(&path).unwrap_err();
    assert_eq!(
        (err.line, err.field.as_deref()),
        (Some(3), Some("mode")),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains(path.to_str().unwrap()) && msg.contains(":3: field `mode`: column 8"),
        "{msg}"
    );
    let (code, _) = run_cli(&["run", "--duration", "1", "--rc", path.to_str().unwrap()]);
    assert_eq!(code, 2);
    let (code, _) = run_cli(&["run", "--duration", "1", "--rc", "/nonexistent/rc.csv"]);
    assert_eq!(code, 2);
}

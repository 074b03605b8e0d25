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
/// The estimator's identifications (`--identify`, `--identify-drag`) over `robust`, whose
/// controller identifies nothing itself.
fn identified_flight(flag: &str) -> (serde_json::Value, String) {
    let (v, log, _) = flight(
        flag,
        &[
            "--gains",
            "robust",
            "--sensors",
            "mocap",
            "--no-disturbances",
            "--fault-seed",
            "1",
            flag,
        ],
    );
    (v, log)
}

/// A 25 s flight with a 20 % mismatch and `args`, with its figures: the run JSON, the log, and
/// the figures' directory (`tag` names the scratch directory).
fn flight(tag: &str, args: &[&str]) -> (serde_json::Value, String, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("bctt-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("id.csv");
    let plots = dir.join("plots");
    let mut all = vec![
        "run",
        "--mismatch",
        "0.2",
        "--duration",
        "25",
        "--json",
        "--log",
        log.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    let out = sim(&all);
    // Exit 0: completed with no constraint violation (exit 1 is a violation). These draws
    // keep every motor under its bound since the speed guard of (28) leaves the estimate's
    // margin (`estimator::Config::motor_speed_margin`); before it, the first draw on `mocap`
    // broke it.
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(out.status.code(), Some(0), "{v}");
    assert_eq!(v["completed"], true, "{v}");
    for (name, count) in v["violations"].as_object().expect("violations") {
        assert_eq!(count, 0, "{name}: {v}");
    }
    (v, std::fs::read_to_string(&log).unwrap(), plots)
}

/// The log's header ends with the identified factors, `est_b,est_k,est_ce`: their values on
/// the last row (`None` for an empty field).
fn last_factors(log: &str) -> [Option<f64>; 3] {
    let mut lines = log.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.last().unwrap().split(',').collect();
    ["est_b", "est_k", "est_ce"].map(|name| {
        let i = header.iter().position(|h| *h == name).unwrap();
        let v = row[i];
        (!v.is_empty()).then(|| v.parse().unwrap())
    })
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
    let [b, k, ce] = last_factors(&text);
    assert!((b.unwrap() / f("b_final") - 1.0).abs() < 1e-6, "{b:?}");
    assert_eq!((k, ce), (None, None));
}

#[test]
fn the_drag_factor_is_identified_with_the_propeller_inertia_it_sees_and_logged() {
    let (v, text) = identified_flight("--identify-drag");
    let id = &v["identified"];
    let f = |k: &str| field(id, k);
    // This draw's nominal k is 12.9 % above the plant's and its propeller inertia 9.2 % below:
    // the transients see the two together, and the identified k lands 8.3 % below the plant's
    // (docs/book/src/errata/measured.md, "Identifying the vehicle"). The bounds: nearer the plant than the nominal
    // is, and the thrust factor still within 3 % of the effective one.
    let k_error = (f("k") / f("k_plant") - 1.0).abs();
    assert!(k_error < 0.1, "{id}");
    assert!(
        k_error < (f("k_nominal") / f("k_plant") - 1.0).abs(),
        "{id}"
    );
    assert!(f("k_max_error_after_settle") < 0.1, "{id}");
    assert!(f("max_error_after_settle") < 0.03, "{id}");
    // The log's `est_k` is the identified k.
    let [_, k, _] = last_factors(&text);
    assert!((k.unwrap() / f("k") - 1.0).abs() < 1e-6, "{k:?}");
}

/// `examples/identified.toml` on the true state: the BCTTC finds `k` itself from the measured
/// motor and propeller speeds, and `C_e` from its voltages and the motor speeds, and the log,
/// the JSON, the text and the figures show them.
#[test]
fn the_controllers_own_factors_are_logged_reported_and_drawn() {
    let gains = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/identified.toml");
    let (v, text, plots) = flight(
        "own-drag",
        &["--fault-seed", "3", "--gains", gains, "--no-disturbances"],
    );
    let id = &v["identified"];
    let f = |k: &str| field(id, k);
    // Draw 3's nominal k is 6.6 % below the plant's. On measured rotor speeds without
    // disturbances the identification is within 1 % of the plant's after 5 s over 200 draws
    // (docs/book/src/errata/measured.md, "The drag factor, identified from the rotor speeds"; this draw 1.8 % with
    // every disturbance over 100 s); 3 % leaves room for the rebuild step and still asks for
    // under half the nominal's error.
    assert!((f("k_nominal") / f("k_plant") - 1.0).abs() > 0.06, "{id}");
    assert!(f("k_max_error_after_settle") < 0.03, "{id}");
    assert!((f("k") / f("k_plant") - 1.0).abs() < 0.03, "{id}");
    // The thrust factor is not identified here: its fields are null, its column empty.
    assert!(
        id["b"].is_null() && id["max_error_after_settle"].is_null(),
        "{id}"
    );
    // Its nominal C_e is 4.1 % above the plant's; measured within 0.50 % after 5 s. The
    // identification's own bound without disturbances is the load term, 0.2 % at hover
    // (`bctt_core::emf`); 2 % asks for under half the nominal's error.
    assert!((f("ce_nominal") / f("ce_plant") - 1.0).abs() > 0.04, "{id}");
    assert!(f("ce_max_error_after_settle") < 0.02, "{id}");
    let [b, k, ce] = last_factors(&text);
    assert_eq!(b, None, "est_b");
    assert!((k.unwrap() / f("k") - 1.0).abs() < 1e-6, "{k:?}");
    assert!((ce.unwrap() / f("ce") - 1.0).abs() < 1e-6, "{ce:?}");
    let figure = std::fs::read_to_string(plots.join("bcttc_identified.svg")).unwrap();
    assert!(figure.contains("drag factor k") && figure.contains("back-EMF constant C_e"));
    // Without the options (`robust`) nothing is identified: no `identified`, no figure.
    let (v, _, plots) = flight(
        "no-drag",
        &[
            "--fault-seed",
            "3",
            "--no-disturbances",
            "--gains",
            "robust",
        ],
    );
    assert!(v["identified"].is_null(), "{v}");
    assert!(!plots.join("bcttc_identified.svg").exists());
}

#[test]
fn identification_without_an_accelerometer_is_refused() {
    let out = sim(&["run", "--identify", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--identify"));
}

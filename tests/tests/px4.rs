//! The peer (PX4's cascade) in closed loop on the plant: its structure checked by what it does,
//! and the acceptance of its flights.

use bctt_core::NominalModel;
use clap::Parser;
use firmware_sim::cli::{execute, flight_spec, Cli, ControllerKind, FlightArgs};
use firmware_sim::observe::{Observer, Row};
use firmware_sim::px4_tune::{attitude_step, Stage};
use firmware_sim::sim;

fn run_cli(args: &[&str]) -> (u8, String) {
    let cli =
        Cli::try_parse_from(std::iter::once("firmware-sim").chain(args.iter().copied())).unwrap();
    let mut out = Vec::new();
    let code = execute(&cli, &mut out);
    (code, String::from_utf8(out).unwrap())
}

fn write(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("bctt-px4-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The 0.2 rad attitude step settles as PX4's first-order attitude law predicts once the rate
/// loop is much faster than the attitude loop: `phi' = P (phi_sp - phi)` with `P` =
/// `MC_ROLL_P` (the quaternion error 2 sin(e/2) is e to 0.2 % at 0.2 rad), so after the rate
/// loop's lag the remaining error decays as `exp(-P t)`. With the tuned rate loop (crossover
/// near 8 rad/s behind the propellers' 0.17 s and the motors' 0.08 s) and `MC_ROLL_P` = 1, the
/// decay rate from 40 % to 10 % of the step left is P within 10 %; the start is late by the
/// rate loop's lag. At the tuned `MC_ROLL_P` = 3 the two loops are only about 3 times apart
/// and the step is second order, which the tuning's own acceptance (overshoot at most 5 %,
/// settled) judges instead.
#[test]
fn the_attitude_step_settles_as_the_first_order_law_predicts() {
    let mut params = firmware_sim::px4_gains::tuned(&NominalModel::consistent());
    params.mc_roll_p = 1.0;
    let roll = attitude_step(&params, Stage::Roll);
    let cross = |frac: f64| {
        roll.iter()
            .position(|r| *r >= frac * 0.2)
            .map(|k| (k + 1) as f64 * 1e-3)
            .expect("reaches the level")
    };
    let decay = 4.0f64.ln() / (cross(0.9) - cross(0.6));
    let lag = cross(1.0 - (-0.25f64).exp()) - 0.25;
    eprintln!("MC_ROLL_P 1: decay rate {decay:.3} 1/s, lag {lag:.3} s");
    assert!((decay - 1.0).abs() < 0.1, "decay rate {decay}");
    assert!(lag > 0.0 && lag < 0.2, "lag {lag}");
    // PX4's default rate gains, which assume a far stiffer airframe, do not hold the step.
    let default = attitude_step(&bctt_core::Px4Params::px4_default(), Stage::Roll);
    let r = firmware_sim::px4_tune::response(&default, Stage::Roll);
    assert!(r.settling_s.is_none(), "{r:?}");
}

/// The paper flight without disturbances: completed, no negative rotor square and no
/// constraint violation.
#[test]
fn px4_flies_the_paper_flight_within_the_constraints() {
    let (code, out) = run_cli(&[
        "run",
        "--controller",
        "px4",
        "--px4-gains",
        "tuned",
        "--no-disturbances",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(code, 0, "{out}");
    assert_eq!(v["completed"], true, "{out}");
    for (k, n) in v["violations"].as_object().unwrap() {
        assert_eq!(n.as_u64(), Some(0), "{k}: {out}");
    }
    assert_eq!(v["violations"]["negative_square_demand"], 0);
}

/// RMS of the position error after `from_s`.
struct Rms {
    from_s: f64,
    sq: f64,
    n: u64,
}

impl Observer for Rms {
    fn row(&mut self, row: &Row) -> std::io::Result<()> {
        if row.t >= self.from_s {
            let e: f64 = (0..3)
                .map(|i| (row.x.position[i] - f64::from(row.reference.position[i])).powi(2))
                .sum();
            self.sq += e;
            self.n += 1;
        }
        Ok(())
    }
}

/// Hover on `mocap` (IMU, 100 Hz pose 10 ms late, through the firmware's estimator): within
/// 2 cm RMS of the setpoint after 5 s.
#[test]
fn px4_holds_hover_on_mocap() {
    let args = FlightArgs {
        scenario: "hover".into(),
        pd_gains: "flying".into(),
        sensors: Some("mocap".into()),
        px4_gains: Some("tuned".into()),
        ..FlightArgs::default()
    };
    let spec = flight_spec(&args, ControllerKind::Px4).unwrap();
    let mut rms = Rms {
        from_s: 5.0,
        sq: 0.0,
        n: 0,
    };
    let r = sim::fly(&spec, &mut rms, &mut |_, _| {}).unwrap();
    assert_eq!(r.outcome, sim::Outcome::Completed);
    let rms = (rms.sq / rms.n as f64).sqrt();
    eprintln!("hover on mocap, RMS after 5 s: {rms:.4} m");
    assert!(rms < 0.02, "{rms}");
}

/// A QGroundControl file with a changed `MPC_XY_P` changes the flight; one with a misspelt
/// name exits 2 naming the file, the line and the name.
#[test]
fn a_qgc_params_file_changes_the_flight_and_a_misspelt_name_is_refused() {
    let iae = |gains: &str| {
        let (code, out) = run_cli(&[
            "run",
            "--controller",
            "px4",
            "--px4-gains",
            gains,
            "--scenario",
            "hover",
            "--duration",
            "5",
            "--sensors",
            "mocap",
            "--json",
        ]);
        assert_eq!(code, 0, "{out}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        v["iae"]["x"].as_f64().unwrap()
    };
    // The tuned set as a vehicle's file holds it, then MPC_XY_P.
    let tuned = firmware_sim::px4_gains::tuned(&NominalModel::consistent());
    let mut header = String::from(
        "# Onboard parameters for Vehicle 1\n# Vehicle-Id\tComponent-Id\tName\tValue\tType\n",
    );
    for n in bctt_core::Px4Params::names().filter(|n| *n != "MPC_XY_P") {
        if let Some(v) = tuned.get(n) {
            header.push_str(&format!("1\t1\t{n}\t{v}\t9\n"));
        }
    }
    let own = tuned.mpc_xy_p;
    let same = write(
        "same.params",
        &format!("{header}1\t1\tMPC_XY_P\t{own}\t9\n"),
    );
    let changed = write(
        "changed.params",
        &format!("{header}1\t1\tMPC_XY_P\t0.6\t9\n"),
    );
    let (a, b) = (iae(same.to_str().unwrap()), iae(changed.to_str().unwrap()));
    assert_eq!(a, iae("tuned"), "the tuned set's own value changes nothing");
    assert!((a - b).abs() > 1e-3 * a, "{a} {b}");
    let bad = write(
        "bad.params",
        "# Vehicle-Id\tComponent-Id\tName\tValue\tType\n1\t1\tMPC_XY_P\t0.95\t9\n\n1\t1\tMPC_XYP\t1\t9\n",
    );
    let cli = Cli::try_parse_from([
        "firmware-sim",
        "run",
        "--controller",
        "px4",
        "--px4-gains",
        bad.to_str().unwrap(),
    ])
    .unwrap();
    let mut out = Vec::new();
    assert_eq!(execute(&cli, &mut out), 2);
    let e =
        firmware_sim::px4_gains::resolve(bad.to_str(), &NominalModel::consistent()).unwrap_err();
    assert_eq!(e.line, Some(4));
    assert_eq!(e.field.as_deref(), Some("MPC_XYP"));
    assert!(
        e.to_string().contains("bad.params:4: field `MPC_XYP`"),
        "{e}"
    );
}

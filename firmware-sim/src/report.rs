//! The metrics JSON of INTERFACES.md and the tables people read.

use crate::metrics::{Metrics, AXES};
use crate::sim::{FlightResult, Outcome};
use crate::spec::FlightSpec;
use serde_json::{json, Value};
use std::fmt::Write;

/// Whether a flight passes: completed, and no constraint violated. A negative rotor square
/// demanded counts against the BCTTC (its constraints forbid it) but not against the PD, whose
/// open-loop ESC mapping clips it: that count is what the comparison shows.
pub fn passed(spec: &FlightSpec, r: &FlightResult) -> bool {
    let v = &r.metrics.violations;
    let physical = v.voltage + v.motor_speed + v.propeller_speed + v.non_finite;
    let neg = if spec.controller.kind() == "bcttc" {
        v.negative_square_demand
    } else {
        0
    };
    r.outcome == Outcome::Completed && physical + neg == 0
}

/// The `run --json` object.
pub fn to_json(spec: &FlightSpec, r: &FlightResult, wall_s: f64) -> Value {
    let m = &r.metrics;
    let (diverged_at, reason) = match &r.outcome {
        Outcome::Completed => (Value::Null, Value::Null),
        Outcome::Diverged { t_s, reason } => (json!(t_s), json!(reason)),
    };
    json!({
        "controller": spec.controller.kind(),
        "gains": spec.controller.gains_name(),
        "scenario": spec.scenario,
        "params": spec.params_name,
        "rate_hz": spec.rate_hz,
        "duration_s": spec.duration_s,
        "disturbances": spec.disturbances.iter().any(|s| *s != 0.0),
        "disturbance_scales": {"d1": spec.disturbances[0], "d2": spec.disturbances[1],
            "d3": spec.disturbances[2], "d4": spec.disturbances[3], "d5": spec.disturbances[4]},
        "completed": r.outcome == Outcome::Completed,
        "passed": passed(spec, r),
        "diverged_at_s": diverged_at,
        "divergence_reason": reason,
        "flown_s": r.ticks as f64 / spec.rate_hz,
        "iae": Metrics::axes(&m.iae),
        "itae": Metrics::axes(&m.itae),
        "rms": Metrics::axes(&m.rms),
        "max_abs_after_20s": Metrics::axes(&m.max_abs_after_20s),
        "violations": m.violations_json(),
        "max_tilt_rad": m.max_tilt,
        "max_motor_speed": m.max_motor,
        "max_prop_speed": m.max_prop,
        "final_yaw_rad": r.final_state.euler[2],
        "substeps": spec.substeps,
        "faults": spec.fault_names,
        "mismatch": spec.mismatch,
        "wall_s": wall_s,
    })
}

fn headline(spec: &FlightSpec, r: &FlightResult) -> String {
    let dist = if spec.disturbances.iter().all(|s| *s == 0.0) {
        "no disturbances".to_owned()
    } else if spec.disturbances.iter().all(|s| *s == 1.0) {
        "every disturbance at full size".to_owned()
    } else {
        let d = &spec.disturbances;
        format!(
            "disturbances d1..d5 at {} {} {} {} {}",
            d[0], d[1], d[2], d[3], d[4]
        )
    };
    let outcome = match &r.outcome {
        Outcome::Completed => "completed".to_owned(),
        Outcome::Diverged { t_s, reason } => format!("DIVERGED at t = {t_s:.3} s ({reason})"),
    };
    format!(
        "{} (gains {}) on `{}`, params {}, {} Hz, {} s, {}: {}",
        spec.controller.kind().to_uppercase(),
        spec.controller.gains_name(),
        spec.scenario,
        spec.params_name,
        spec.rate_hz,
        spec.duration_s,
        dist,
        outcome
    )
}

/// The `run` table.
pub fn to_table(spec: &FlightSpec, r: &FlightResult, wall_s: f64) -> String {
    let m = &r.metrics;
    let mut s = String::new();
    let _ = writeln!(s, "{}", headline(spec, r));
    let _ = writeln!(
        s,
        "{:<5} {:>12} {:>14} {:>10} {:>16}",
        "axis", "IAE", "ITAE", "RMS", "max|e| t>=20s"
    );
    for (i, a) in AXES.iter().enumerate() {
        let unit = if i == 3 { "rad" } else { "m" };
        let _ = writeln!(
            s,
            "{:<5} {:>12.4} {:>14.3} {:>10.4} {:>12.4} {unit}",
            a, m.iae[i], m.itae[i], m.rms[i], m.max_abs_after_20s[i]
        );
    }
    let v = &m.violations;
    let _ = writeln!(
        s,
        "violations (ticks): voltage {}, motor speed {}, propeller speed {}, negative square demand {}, non-finite {}",
        v.voltage, v.motor_speed, v.propeller_speed, v.negative_square_demand, v.non_finite
    );
    let _ = writeln!(
        s,
        "max tilt {:.3} rad, max motor speed {:.2} rad/s, max propeller speed {:.2} rad/s, final yaw {:.3} rad",
        m.max_tilt, m.max_motor, m.max_prop, r.final_state.euler[2]
    );
    let _ = writeln!(
        s,
        "IAE in m s (psi: rad s), ITAE in m s^2 (rad s^2); wall time {wall_s:.3} s"
    );
    s
}

/// The `compare` table: a Table II analog, with the BCTTC/PD ratio per axis.
pub fn compare_table(b: (&FlightSpec, &FlightResult), p: (&FlightSpec, &FlightResult)) -> String {
    let (mb, mp) = (&b.1.metrics, &p.1.metrics);
    let mut s = String::new();
    let _ = writeln!(s, "{}", headline(b.0, b.1));
    let _ = writeln!(s, "{}", headline(p.0, p.1));
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "{:<5} | {:>10} {:>12} | {:>10} {:>12} | {:>9} {:>9}",
        "", "BCTTC IAE", "BCTTC ITAE", "PD IAE", "PD ITAE", "IAE ratio", "ITAE ratio"
    );
    for (i, a) in AXES.iter().enumerate() {
        let _ = writeln!(
            s,
            "{:<5} | {:>10.4} {:>12.3} | {:>10.4} {:>12.3} | {:>9.3} {:>9.3}",
            format!("{a}_e"),
            mb.iae[i],
            mb.itae[i],
            mp.iae[i],
            mp.itae[i],
            mb.iae[i] / mp.iae[i],
            mb.itae[i] / mp.itae[i]
        );
    }
    let _ = writeln!(
        s,
        "negative rotor squares demanded (ticks): BCTTC {}, PD {} of {} ticks",
        mb.violations.negative_square_demand, mp.violations.negative_square_demand, p.1.ticks
    );
    let _ = writeln!(s, "IAE in m s (psi: rad s), ITAE in m s^2 (rad s^2), SI units over the flight; ratio = BCTTC / PD");
    s
}

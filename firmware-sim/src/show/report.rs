//! The metrics JSON of `docs/INTERFACES.md` and the tables people read.

use crate::flight::metrics::{IaeHistory, Metrics, AXES};
use crate::flight::sim::{FlightResult, Outcome};
use crate::flight::spec::FlightSpec;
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
        Outcome::Diverged { t_s, reason, .. } => (json!(t_s), json!(reason)),
    };
    let physical = spec.faults.physical(spec.duration_s);
    let mut v = json!({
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
        "max_abs_after_20s": Metrics::axes_or_null(m.after_20s()),
        "violations": m.violations_json(),
        "max_tilt_rad": m.max_tilt,
        "max_motor_speed": m.max_motor,
        "max_prop_speed": m.max_prop,
        "final_yaw_rad": r.final_state.euler[2],
        "substeps": spec.substeps,
        "faults": spec.fault_names,
        "mismatch": spec.mismatch,
        "wall_s": wall_s,
        "sensors": spec.sensors.name(),
        "voltage_chatter_v": m.voltage_chatter_v(),
        "estimation_rms": m.estimation_rms(),
        "identified": r.identified,
    });
    v["wind"] = json!(spec.wind.or(physical.wind));
    v["wind_rms_mps"] = json!(m.wind_rms_mps());
    v["physical"] = json!(physical);
    v["position_rms_after_10s_m"] = json!(m.position_rms_after_10s());
    v["max_position_error_m"] = json!(m.max_position_error_m);
    v["last_beyond_5cm_s"] = json!(m.last_beyond_5cm_s);
    v
}

/// One sentence on the identified thrust and drag factors and back-EMF constant.
pub fn identification_summary(id: &crate::flight::sim::Identified) -> String {
    let settle = crate::flight::sim::IDENTIFY_SETTLE_S;
    let drag = match (id.k, id.k_max_error_after_settle) {
        (Some(k), Some(e)) => format!(
            "identified drag factor k {k:.4e} N m s^2 (nominal {:.4e}, plant {:.4e}; after \
             {settle} s within {:.2} % of the plant's)",
            id.k_nominal,
            id.k_plant,
            100.0 * e
        ),
        (Some(k), None) => format!(
            "identified drag factor k {k:.4e} N m s^2 (nominal {:.4e}, plant {:.4e}; the \
             flight ended before {settle} s, where it is judged)",
            id.k_nominal, id.k_plant
        ),
        (None, _) => "the drag factor k is not identified (`--identify-drag`: from the \
                      propeller's transients, which see it together with the propeller \
                      inertia; `options.drag_identification`: from measured rotor speeds)"
            .to_owned(),
    };
    let rest = match (id.ce, id.ce_max_error_after_settle) {
        (Some(ce), e) => {
            let judged = e.map_or_else(
                || format!("the flight ended before {settle} s, where it is judged"),
                |e| format!("after {settle} s within {:.2} % of the plant's", 100.0 * e),
            );
            format!(
                "{drag}; identified back-EMF constant C_e {ce:.4e} V s/rad (nominal {:.4e}, \
                 plant {:.4e}; {judged})",
                id.ce_nominal, id.ce_plant
            )
        }
        (None, _) => drag,
    };
    let Some(b) = id.b_final else {
        return format!("the thrust factor b is not identified (`--identify`); {rest}");
    };
    let judged = match (id.b_effective, id.max_error_after_settle) {
        (Some(e), Some(err)) => format!(
            "effective {e:.4e}: the plant's scaled by the mass and propeller-estimate errors); \
             after {settle} s within {:.2} % of the effective",
            100.0 * err
        ),
        _ => format!("the flight ended before {settle} s, where it is judged)"),
    };
    format!(
        "identified thrust factor b {b:.4e} N s^2 (nominal {:.4e}, plant {:.4e}, {judged}; {rest}",
        id.b_nominal, id.b_plant,
    )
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
    let wind = spec.wind.or(spec.faults.physical(spec.duration_s).wind);
    let dist = match wind {
        Some(w) => format!("{dist}, wind {}", w.describe()),
        None => dist,
    };
    let outcome = match &r.outcome {
        Outcome::Completed => "completed".to_owned(),
        Outcome::Diverged { t_s, reason, .. } => format!("DIVERGED at t = {t_s:.3} s ({reason})"),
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

/// The voltage chatter and the estimate's error, one sentence for the table and the review
/// page.
pub fn sensing_summary(m: &Metrics) -> String {
    let e = m.estimation_rms();
    format!(
        "voltage chatter (RMS tick-to-tick change of the applied voltages after 2 s) {:.3} V; \
         estimate minus truth, RMS after 2 s: position {:.4} m, velocity {:.4} m/s, attitude \
         {:.4} rad, body rates {:.4} rad/s, propeller speeds {:.2} rad/s",
        m.voltage_chatter_v(),
        e.position_m,
        e.velocity_mps,
        e.attitude_rad,
        e.rates_radps,
        e.prop_speed_radps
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
    let after = m.after_20s();
    for (i, a) in AXES.iter().enumerate() {
        let unit = if i == 3 { "rad" } else { "m" };
        let late = after.map_or_else(|| "—".to_owned(), |v| format!("{:.4}", v[i]));
        let _ = writeln!(
            s,
            "{:<5} {:>12.4} {:>14.3} {:>10.4} {:>12} {unit}",
            a, m.iae[i], m.itae[i], m.rms[i], late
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
    let _ = writeln!(s, "sensors {}: {}", spec.sensors.name(), sensing_summary(m));
    if let Some(id) = &r.identified {
        let _ = writeln!(s, "{}", identification_summary(id));
    }
    let _ = writeln!(
        s,
        "IAE in m s (psi: rad s), ITAE in m s^2 (rad s^2); wall time {wall_s:.3} s"
    );
    if let Outcome::Diverged { t_s, .. } = &r.outcome {
        let _ = writeln!(
            s,
            "IAE, ITAE and RMS cover the {t_s:.3} s flown; no figure after 20 s where it was lost before"
        );
    }
    s
}

/// One side of a comparison: the flight, its result and its running IAE.
#[derive(Clone, Copy)]
pub struct Side<'a> {
    /// The flight.
    pub spec: &'a FlightSpec,
    /// What happened.
    pub result: &'a FlightResult,
    /// Its IAE tick by tick.
    pub history: &'a IaeHistory,
}

impl Side<'_> {
    fn lost_at(&self) -> Option<f64> {
        match &self.result.outcome {
            Outcome::Completed => None,
            Outcome::Diverged { t_s, .. } => Some(*t_s),
        }
    }
}

/// When the two flights flew different lengths (one was lost): the ticks both flew, and each
/// side's IAE over them.
fn common_interval(b: &Side, p: &Side) -> Option<(u64, [f64; 4], [f64; 4])> {
    let n = b.result.ticks.min(p.result.ticks);
    (b.result.ticks != p.result.ticks).then(|| {
        let k = n as usize;
        (n, b.history.iae_over(k), p.history.iae_over(k))
    })
}

/// The `compare --json` object: each flight's metrics, and where the two flew different
/// lengths, both IAE over the interval both flew (`common`).
/// Keys are the two controllers' names (`bcttc` and `pd` unless told otherwise).
pub fn compare_json(b: Side, p: Side, wall_b: f64, wall_p: f64) -> Value {
    let (kb, kp) = (b.spec.controller.kind(), p.spec.controller.kind());
    let common = common_interval(&b, &p).map(|(n, ib, ip)| {
        let mut c = serde_json::Map::new();
        c.insert("ticks".into(), json!(n));
        c.insert("t_s".into(), json!(n as f64 / b.spec.rate_hz));
        c.insert(format!("{kb}_iae"), Metrics::axes(&ib));
        c.insert(format!("{kp}_iae"), Metrics::axes(&ip));
        Value::Object(c)
    });
    let mut o = serde_json::Map::new();
    o.insert(kb.into(), to_json(b.spec, b.result, wall_b));
    o.insert(kp.into(), to_json(p.spec, p.result, wall_p));
    o.insert("common".into(), common.unwrap_or(Value::Null));
    Value::Object(o)
}

/// The `compare` table: a Table II analog. The BCTTC/PD ratio per axis is given only for two
/// flights of the same length; where one was lost, the table says where, and compares both over
/// the interval both flew.
pub fn compare_table(b: Side, p: Side) -> String {
    let (mb, mp) = (&b.result.metrics, &p.result.metrics);
    let (nb, np) = (
        b.spec.controller.kind().to_uppercase(),
        p.spec.controller.kind().to_uppercase(),
    );
    let (ib_head, it_b, ip_head, it_p) = (
        format!("{nb} IAE"),
        format!("{nb} ITAE"),
        format!("{np} IAE"),
        format!("{np} ITAE"),
    );
    let mut s = String::new();
    let _ = writeln!(s, "{}", headline(b.spec, b.result));
    let _ = writeln!(s, "{}", headline(p.spec, p.result));
    let _ = writeln!(s);
    let common = common_interval(&b, &p);
    let ratio_head = match common {
        None => format!(" | {:>9} {:>9}", "IAE ratio", "ITAE ratio"),
        Some(_) => String::new(),
    };
    let _ = writeln!(
        s,
        "{:<5} | {:>10} {:>12} | {:>10} {:>12}{ratio_head}",
        "", ib_head, it_b, ip_head, it_p
    );
    for (i, a) in AXES.iter().enumerate() {
        let ratios = match common {
            None => format!(
                " | {:>9.3} {:>9.3}",
                mb.iae[i] / mp.iae[i],
                mb.itae[i] / mp.itae[i]
            ),
            Some(_) => String::new(),
        };
        let _ = writeln!(
            s,
            "{:<5} | {:>10.4} {:>12.3} | {:>10.4} {:>12.3}{ratios}",
            format!("{a}_e"),
            mb.iae[i],
            mb.itae[i],
            mp.iae[i],
            mp.itae[i],
        );
    }
    let _ = writeln!(
        s,
        "negative rotor squares demanded (ticks): {nb} {} of {}, {np} {} of {} ticks",
        mb.violations.negative_square_demand,
        b.result.ticks,
        mp.violations.negative_square_demand,
        p.result.ticks
    );
    if let Some((n, ib, ip)) = common {
        let t = n as f64 / b.spec.rate_hz;
        let lost: Vec<String> = [(nb.as_str(), &b), (np.as_str(), &p)]
            .iter()
            .filter_map(|(name, side)| side.lost_at().map(|t| format!("{name} lost at {t:.3} s")))
            .collect();
        let _ = writeln!(
            s,
            "{}: no ratio over flights of different length. Over the first {t:.3} s, which both flew:",
            lost.join(", ")
        );
        let _ = writeln!(
            s,
            "{:<5} | {:>10} | {:>10} | {:>9}",
            "", ib_head, ip_head, "IAE ratio"
        );
        for (i, a) in AXES.iter().enumerate() {
            let _ = writeln!(
                s,
                "{:<5} | {:>10.4} | {:>10.4} | {:>9.3}",
                format!("{a}_e"),
                ib[i],
                ip[i],
                ib[i] / ip[i]
            );
        }
    }
    let _ = writeln!(s, "IAE in m s (psi: rad s), ITAE in m s^2 (rad s^2), SI units over each flight; ratio = {nb} / {np}");
    s
}

/// What the arming machine said in a period, in the board's words: its event, and a pre-arm
/// check newly failing while disarmed.
pub fn said(a: &crate::flight::sim::Supervision) -> String {
    let words: Vec<String> = a
        .event
        .map(|e| e.to_string())
        .into_iter()
        .chain(a.refusal.map(|f| format!("{f} (while disarmed)")))
        .collect();
    words.join("; ")
}

/// The arming machine's events and refusals, one line each: `arming: T s STATE: WORDS`.
pub fn arming_lines(r: &FlightResult) -> String {
    let mut out = String::new();
    for (t, a) in &r.arming {
        let words = said(a);
        let sep = if words.is_empty() { "" } else { ": " };
        let _ = writeln!(out, "arming: {t:.3} s {}{sep}{words}", a.state.name());
    }
    out
}

/// The same as JSON: `[{"t_s": .., "state": "..", "event": ".." or null, "refusal": .. or
/// null}]`.
pub fn arming_json(r: &FlightResult) -> Value {
    Value::Array(
        r.arming
            .iter()
            .map(|(t, a)| {
                serde_json::json!({
                    "t_s": t,
                    "state": a.state.name(),
                    "event": a.event.map(|e| e.to_string()),
                    "refusal": a.refusal.map(|f| f.to_string()),
                })
            })
            .collect(),
    )
}

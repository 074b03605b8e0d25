//! Tracking metrics (IAE, ITAE, RMS, worst error after 20 s) and constraint counters.

use crate::observe::Row;
use plant::Params;
use serde_json::{json, Value};

/// Axis names as in the JSON.
pub const AXES: [&str; 4] = ["x", "y", "z", "psi"];

/// After this time the worst error is recorded (`max_abs_after_20s`), s.
pub const SETTLE_S: f64 = 20.0;

/// Constraint counters: ticks in which each constraint was broken.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Violations {
    /// A commanded voltage outside `[0, u_5^m]` or above the supply.
    pub voltage: u64,
    /// A motor speed above `w_e^m` (beyond the tolerance) or below zero.
    pub motor_speed: u64,
    /// A propeller speed above `w^m` (beyond the tolerance) or below zero.
    pub propeller_speed: u64,
    /// A rotor square demanded below zero (beyond f32 round-off, 1e-5 of `(w^m)^2`).
    pub negative_square_demand: u64,
    /// A non-finite command or state.
    pub non_finite: u64,
}

impl Violations {
    /// Constraint violations proper (negative-square demands are reported apart: they are
    /// what the PD does and the BCTTC must not).
    pub fn total(&self) -> u64 {
        self.voltage
            + self.motor_speed
            + self.propeller_speed
            + self.negative_square_demand
            + self.non_finite
    }
}

/// After this time the voltage chatter and the estimation error are recorded, s (the start's
/// transients are not what they measure).
pub const QUIET_AFTER_S: f64 = 2.0;

/// The RMS after [`QUIET_AFTER_S`] of estimate minus truth, vector norms per group.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct EstimationRms {
    /// Position, m.
    pub position_m: f64,
    /// Velocity, m/s.
    pub velocity_mps: f64,
    /// Roll, pitch, yaw (each wrapped into [-pi, pi]), rad.
    pub attitude_rad: f64,
    /// Body rates, rad/s.
    pub rates_radps: f64,
    /// Propeller speeds, rad/s.
    pub prop_speed_radps: f64,
}

/// Sums behind the voltage chatter and [`EstimationRms`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Quiet {
    last_u: Option<[f64; 4]>,
    du_sq: f64,
    du_n: u64,
    est_sq: [f64; 5],
    est_n: u64,
}

/// An angle (rad) wrapped into [-pi, pi): a heading a full turn away is the same heading.
pub fn wrap_pi(a: f64) -> f64 {
    let pi = core::f64::consts::PI;
    a - 2.0 * pi * ((a + pi) / (2.0 * pi)).floor()
}

impl Quiet {
    fn record(&mut self, row: &Row) {
        if row.t < QUIET_AFTER_S {
            self.last_u = Some(row.u);
            return;
        }
        if let Some(last) = self.last_u {
            for (a, b) in row.u.iter().zip(last) {
                self.du_sq += (a - b) * (a - b);
            }
            self.du_n += 4;
        }
        self.last_u = Some(row.u);
        let Some(m) = &row.estimate else { return };
        let x = &row.x;
        let sq = |e: &[f32], t: &[f64], wrapped: bool| -> f64 {
            e.iter()
                .zip(t)
                .map(|(e, t)| {
                    let d = f64::from(*e) - t;
                    let d = if wrapped { wrap_pi(d) } else { d };
                    d * d
                })
                .sum()
        };
        let groups = [
            sq(&m.position, x.position.as_slice(), false),
            sq(&m.velocity, x.velocity.as_slice(), false),
            sq(&m.euler, x.euler.as_slice(), true),
            sq(&m.rates, x.rates.as_slice(), false),
            sq(&m.prop, x.prop.as_slice(), false),
        ];
        for (acc, g) in self.est_sq.iter_mut().zip(groups) {
            *acc += g;
        }
        self.est_n += 1;
    }
}

/// Metrics of one flight.
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    dt: f64,
    w_sq_tol: f64,
    /// Integral of |e| dt per axis (m s, rad s).
    pub iae: [f64; 4],
    /// Integral of t |e| dt per axis (m s^2, rad s^2).
    pub itae: [f64; 4],
    sq: [f64; 4],
    /// Root mean square error per axis.
    pub rms: [f64; 4],
    /// Largest |e| after [`SETTLE_S`] per axis; read it through [`Metrics::after_20s`], which
    /// is `None` for a flight that never reached [`SETTLE_S`].
    pub max_abs_after_20s: [f64; 4],
    /// Ticks recorded at or after [`SETTLE_S`].
    settled_ticks: u64,
    /// Largest |e| over the whole flight.
    pub max_abs: [f64; 4],
    /// Constraint counters.
    pub violations: Violations,
    /// Ticks recorded.
    pub ticks: u64,
    /// Largest roll or pitch seen, rad.
    pub max_tilt: f64,
    /// Largest motor and propeller speeds seen, rad/s.
    pub max_motor: f64,
    /// Largest propeller speed seen, rad/s.
    pub max_prop: f64,
    quiet: Quiet,
    /// The air: sum of |wind|^2 over the ticks, (m/s)^2.
    wind_sq: f64,
    /// Sum of |e_position|^2 over the ticks at or after 10 s, m^2, and their count.
    pos_sq_after_10s: (f64, u64),
    /// The largest position error, as a distance, m.
    pub max_position_error_m: f64,
    /// The last tick's time at which the position error was beyond 5 cm, s.
    pub last_beyond_5cm_s: Option<f64>,
}

impl Metrics {
    /// Empty metrics for ticks of `dt` seconds.
    pub fn new(dt: f64, w_max_sq: f64) -> Self {
        Self {
            dt,
            w_sq_tol: 1e-5 * w_max_sq,
            iae: [0.0; 4],
            itae: [0.0; 4],
            sq: [0.0; 4],
            rms: [0.0; 4],
            max_abs_after_20s: [0.0; 4],
            settled_ticks: 0,
            max_abs: [0.0; 4],
            violations: Violations::default(),
            ticks: 0,
            max_tilt: 0.0,
            max_motor: 0.0,
            max_prop: 0.0,
            quiet: Quiet::default(),
            wind_sq: 0.0,
            pos_sq_after_10s: (0.0, 0),
            max_position_error_m: 0.0,
            last_beyond_5cm_s: None,
        }
    }

    /// The RMS over ticks after [`QUIET_AFTER_S`] of the tick-to-tick change of the applied
    /// voltages, all four motors, V (zero before then).
    pub fn voltage_chatter_v(&self) -> f64 {
        let q = &self.quiet;
        if q.du_n == 0 {
            0.0
        } else {
            (q.du_sq / q.du_n as f64).sqrt()
        }
    }

    /// Estimate against truth after [`QUIET_AFTER_S`] (zeros before then).
    pub fn estimation_rms(&self) -> EstimationRms {
        let q = &self.quiet;
        let r = |i: usize| {
            if q.est_n == 0 {
                0.0
            } else {
                (q.est_sq[i] / q.est_n as f64).sqrt()
            }
        };
        EstimationRms {
            position_m: r(0),
            velocity_mps: r(1),
            attitude_rad: r(2),
            rates_radps: r(3),
            prop_speed_radps: r(4),
        }
    }

    /// Axis errors of a row: actual minus reference for x, y, z, psi; the yaw error wrapped
    /// into [-pi, pi] (a heading a full turn away is the same heading).
    pub fn errors(row: &Row) -> [f64; 4] {
        let r = &row.reference;
        let e = |a: f64, b: f32| a - f64::from(b);
        let yaw = wrap_pi(e(row.x.euler[2], r.yaw));
        [
            e(row.x.position[0], r.position[0]),
            e(row.x.position[1], r.position[1]),
            e(row.x.position[2], r.position[2]),
            yaw,
        ]
    }

    /// Record one tick (rectangle rule: the state at the start of the tick holds over it).
    pub fn record(&mut self, row: &Row, p: &Params, supply_v: f64, speed_tol: f64) {
        let e = Self::errors(row);
        for (i, ei) in e.iter().enumerate() {
            let a = ei.abs();
            self.iae[i] += a * self.dt;
            self.itae[i] += row.t * a * self.dt;
            self.sq[i] += a * a * self.dt;
            self.max_abs[i] = self.max_abs[i].max(a);
            if row.t >= SETTLE_S {
                self.max_abs_after_20s[i] = self.max_abs_after_20s[i].max(a);
            }
        }
        self.ticks += 1;
        self.quiet.record(row);
        self.wind_sq += row.wind.iter().map(|w| w * w).sum::<f64>();
        let d2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
        if row.t >= 10.0 {
            self.pos_sq_after_10s.0 += d2;
            self.pos_sq_after_10s.1 += 1;
        }
        let d = d2.sqrt();
        self.max_position_error_m = self.max_position_error_m.max(d);
        if d > 0.05 {
            self.last_beyond_5cm_s = Some(row.t);
        }
        if row.t >= SETTLE_S {
            self.settled_ticks += 1;
        }
        let x = &row.x;
        self.max_tilt = self.max_tilt.max(x.euler[0].abs()).max(x.euler[1].abs());
        self.max_motor = self.max_motor.max(x.motor.max());
        self.max_prop = self.max_prop.max(x.prop.max());
        let v = &mut self.violations;
        if !x.is_finite() {
            v.non_finite += 1;
        }
        if x.motor
            .iter()
            .any(|w| *w > p.we_max * (1.0 + speed_tol) || *w < -speed_tol * p.we_max)
        {
            v.motor_speed += 1;
        }
        if x.prop
            .iter()
            .any(|w| *w > p.w_max * (1.0 + speed_tol) || *w < -speed_tol * p.w_max)
        {
            v.propeller_speed += 1;
        }
        if let Some(o) = &row.output {
            if o.voltages.iter().any(|u| !u.is_finite()) {
                v.non_finite += 1;
            } else if o.voltages.iter().any(|u| {
                let u = f64::from(*u);
                u < 0.0 || u > p.u5_max || u > supply_v
            }) {
                v.voltage += 1;
            }
            if o.rotor_squares
                .iter()
                .any(|q| f64::from(*q) < -self.w_sq_tol)
            {
                v.negative_square_demand += 1;
            }
        }
    }

    /// Finish the RMS figures.
    pub fn finish(&mut self) {
        let t = self.ticks as f64 * self.dt;
        for i in 0..4 {
            self.rms[i] = if t > 0.0 {
                (self.sq[i] / t).sqrt()
            } else {
                0.0
            };
        }
    }

    /// The RMS of the wind's speed at the vehicle over the flight, m/s.
    pub fn wind_rms_mps(&self) -> f64 {
        if self.ticks == 0 {
            0.0
        } else {
            (self.wind_sq / self.ticks as f64).sqrt()
        }
    }

    /// The RMS of the position error's length over the ticks from 10 s on, m (`None` for a
    /// flight that never got there).
    pub fn position_rms_after_10s(&self) -> Option<f64> {
        let (sq, n) = self.pos_sq_after_10s;
        (n > 0).then(|| (sq / n as f64).sqrt())
    }

    /// The largest |e| per axis after [`SETTLE_S`] (m; psi rad), or `None` when the flight
    /// never got there (lost before 20 s, or shorter): a figure that was never measured must
    /// not read as a perfect one.
    pub fn after_20s(&self) -> Option<&[f64; 4]> {
        (self.settled_ticks > 0).then_some(&self.max_abs_after_20s)
    }

    /// The flight's largest position error after [`SETTLE_S`] is below `limit_m` on every
    /// axis (false when it never got there).
    pub fn position_within_after_20s(&self, limit_m: f64) -> bool {
        self.after_20s()
            .is_some_and(|m| m[..3].iter().all(|e| *e < limit_m))
    }

    /// Per-axis object `{"x": .., "y": .., "z": .., "psi": ..}`.
    pub fn axes(v: &[f64; 4]) -> Value {
        json!({"x": v[0], "y": v[1], "z": v[2], "psi": v[3]})
    }

    /// [`Metrics::axes`] of a figure that may be missing: `null` on every axis then.
    pub fn axes_or_null(v: Option<&[f64; 4]>) -> Value {
        match v {
            Some(v) => Self::axes(v),
            None => json!({"x": null, "y": null, "z": null, "psi": null}),
        }
    }

    /// The `violations` object.
    pub fn violations_json(&self) -> Value {
        let v = &self.violations;
        json!({
            "voltage": v.voltage,
            "motor_speed": v.motor_speed,
            "propeller_speed": v.propeller_speed,
            "negative_square_demand": v.negative_square_demand,
            "non_finite": v.non_finite,
        })
    }
}

/// The running IAE of a flight, tick by tick, so that two flights of different lengths can be
/// compared over the interval both flew. Same rectangle rule as [`Metrics::record`].
#[derive(Clone, Debug, Default)]
pub struct IaeHistory {
    dt: f64,
    cumulative: Vec<[f64; 4]>,
}

impl IaeHistory {
    /// An empty history for ticks of `dt` s.
    pub fn new(dt: f64) -> Self {
        Self {
            dt,
            cumulative: Vec::new(),
        }
    }

    /// The IAE per axis over the first `ticks` ticks (m s; psi rad s).
    pub fn iae_over(&self, ticks: usize) -> [f64; 4] {
        match ticks.min(self.cumulative.len()) {
            0 => [0.0; 4],
            n => self.cumulative[n - 1],
        }
    }
}

impl crate::observe::Observer for IaeHistory {
    fn row(&mut self, row: &Row) -> std::io::Result<()> {
        let mut c = self.cumulative.last().copied().unwrap_or([0.0; 4]);
        for (i, e) in Metrics::errors(row).iter().enumerate() {
            c[i] += e.abs() * self.dt;
        }
        self.cumulative.push(c);
        Ok(())
    }
}

/// Settling band of a step response, m.
pub const STEP_SETTLE_BAND_M: f64 = 0.02;

/// The response to a position step along its largest axis: 10-90 % rise time, overshoot, and
/// the time after the step from which the error stays within [`STEP_SETTLE_BAND_M`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StepResponse {
    /// The axis that steps (0 x, 1 y, 2 z).
    pub axis: usize,
    /// The step, m.
    pub size_m: f64,
    /// 10 % to 90 % of the step, s (none: never reached 90 %).
    pub rise_s: Option<f64>,
    /// Largest excursion past the target, as a fraction of the step.
    pub overshoot: f64,
    /// From the step until the error last left the band, s (none: never inside it at the end).
    pub settling_s: Option<f64>,
}

/// Watches a flight for [`StepResponse`].
#[derive(Clone, Debug)]
pub struct StepWatch {
    step: bctt_core::Step,
    axis: usize,
    t10: Option<f64>,
    t90: Option<f64>,
    peak: f64,
    last_out: Option<f64>,
    inside_at_end: bool,
}

impl StepWatch {
    /// For `step`.
    pub fn new(step: bctt_core::Step) -> Self {
        let d = |i: usize| (step.to[i] - step.from[i]).abs();
        let axis = (0..3).fold(0, |a, i| if d(i) > d(a) { i } else { a });
        Self {
            step,
            axis,
            t10: None,
            t90: None,
            peak: 0.0,
            last_out: None,
            inside_at_end: false,
        }
    }

    /// The response seen.
    pub fn response(&self) -> StepResponse {
        let a = self.axis;
        let size = f64::from(self.step.to[a] - self.step.from[a]);
        let at = f64::from(self.step.at_s);
        StepResponse {
            axis: a,
            size_m: size,
            rise_s: self.t10.zip(self.t90).map(|(a, b)| b - a),
            overshoot: (self.peak - 1.0).max(0.0),
            settling_s: self
                .inside_at_end
                .then(|| self.last_out.map_or(0.0, |t| t - at).max(0.0)),
        }
    }
}

impl crate::observe::Observer for StepWatch {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        let a = self.axis;
        let (from, to) = (f64::from(self.step.from[a]), f64::from(self.step.to[a]));
        if r.t < f64::from(self.step.at_s) || to == from {
            return Ok(());
        }
        // Progress along the step: 0 at the start, 1 at the target.
        let q = (r.x.position[a] - from) / (to - from);
        if q >= 0.1 && self.t10.is_none() {
            self.t10 = Some(r.t);
        }
        if q >= 0.9 && self.t90.is_none() {
            self.t90 = Some(r.t);
        }
        self.peak = self.peak.max(q);
        let err = (r.x.position - nalgebra::Vector3::from(self.step.to.map(f64::from))).norm();
        self.inside_at_end = err <= STEP_SETTLE_BAND_M;
        if !self.inside_at_end {
            self.last_out = Some(r.t);
        }
        Ok(())
    }
}

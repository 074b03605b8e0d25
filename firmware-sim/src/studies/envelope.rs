//! The tracking envelope: a figure-eight 1 m across, flown from hover at rising peak speeds;
//! RMS and largest position error after the first lap against speed, and where the thrust or
//! the tilt first saturates. Every point is one deterministic flight (no random draw: the same
//! options give the same bytes).
//!
//! The physical edge: the figure `x = (w/2) sin(W t)`, `y = (w/4) sin(2 W t)` at peak speed
//! `v` asks for a horizontal acceleration of up to `K v^2 / w`, with
//! `K = max |(sin s, 2 sin 2s)| = 2.125`; the thrust cap `T_cap = reserve * 4 b (w^m)^2` allows
//! `sqrt((T_cap / m)^2 - g^2)` while holding altitude. Above the speed where the two meet no
//! controller can fly the figure.

use crate::flight::metrics::Metrics;
use crate::flight::observe::{Observer, Row};
use crate::flight::sim::{self, Outcome};
use crate::flight::spec::{ControllerSpec, FlightSpec, SimError, Traj};
use serde::Serialize;

/// The peak speeds flown, m/s.
pub const SPEEDS: [f64; 6] = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0];
/// Width of the figure, m.
pub const WIDTH_M: f64 = 1.0;
/// Laps flown; the errors are taken over all but the first.
pub const LAPS: f64 = 3.0;
/// Where the figure is flown, m.
pub const CENTER: [f32; 3] = [0.0, 0.0, 1.0];

/// One point of the envelope.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Point {
    /// Peak speed of the figure, m/s.
    pub peak_speed_mps: f64,
    /// RMS position error after the first lap, m (`null` when lost before).
    pub rms_m: Option<f64>,
    /// Largest position error after the first lap, m.
    pub max_m: Option<f64>,
    /// The thrust cap or the tilt limit saturated after the first lap.
    pub saturated: bool,
    /// When the thrust or the tilt first saturated, s (none: never).
    pub first_saturation_s: Option<f64>,
    /// Flew every lap.
    pub completed: bool,
    /// When the flight was lost, s (none: it completed).
    pub lost_s: Option<f64>,
    /// Why it was lost (the harness's loss criterion).
    pub lost_reason: Option<String>,
}

/// The envelope.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Envelope {
    /// The gains flown.
    pub gains: String,
    /// One point per speed.
    pub points: Vec<Point>,
    /// The peak speed above which the figure asks for more horizontal acceleration than the
    /// thrust cap allows, m/s.
    pub edge_speed_mps: f64,
    /// Thrust to weight at the cap (the reserve times `4 b (w^m)^2 / (m g)`).
    pub thrust_to_weight_at_cap: f64,
}

/// `max |(sin s, 2 sin 2s)|` over a turn, the figure-eight's acceleration factor.
fn acceleration_factor() -> f64 {
    (0..10_000)
        .map(|k| {
            let s = core::f64::consts::TAU * f64::from(k) / 10_000.0;
            s.sin().hypot(2.0 * (2.0 * s).sin())
        })
        .fold(0.0, f64::max)
}

/// Errors after `from_s`, and saturation.
struct Track {
    from_s: f64,
    max_tilt: f32,
    sq: f64,
    n: u64,
    max: f64,
    saturated: bool,
    first_saturation_s: Option<f64>,
}

impl Observer for Track {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        let sat = r.output.is_some_and(|o| {
            o.saturation.thrust
                || o.chi2d[..2]
                    .iter()
                    .any(|a| a.abs() >= self.max_tilt * 0.999)
        });
        if sat && self.first_saturation_s.is_none() {
            self.first_saturation_s = Some(r.t);
        }
        if r.t >= self.from_s {
            let e = Metrics::errors(r);
            let d = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
            self.sq += d * d;
            self.n += 1;
            self.max = self.max.max(d);
            self.saturated |= sat;
        }
        Ok(())
    }
}

/// The figure at `speed`, from `base` (a hover flight: its start, plant, controller).
pub fn point(base: &FlightSpec, speed: f64) -> Result<Point, SimError> {
    let fig = bctt_core::Lissajous::figure_eight(CENTER, WIDTH_M as f32, speed as f32)
        .map_err(|e| SimError::Spec(format!("figure-eight: {e}")))?;
    let lap = f64::from(fig.period_s());
    let mut spec = base.clone();
    spec.trajectory = Traj::Lissajous(fig);
    spec.initial.position = CENTER.map(f64::from).into();
    spec.duration_s = LAPS * lap;
    let max_tilt = match &spec.controller {
        ControllerSpec::Bcttc { options, .. } => options.max_tilt,
        ControllerSpec::Pd { .. } => bctt_core::config::DEFAULT_MAX_TILT,
        ControllerSpec::Px4 { params, .. } => params.mpc_tiltmax_air.to_radians(),
    };
    let mut t = Track {
        from_s: lap,
        max_tilt,
        sq: 0.0,
        n: 0,
        max: 0.0,
        saturated: false,
        first_saturation_s: None,
    };
    let r = sim::fly(&spec, &mut t, &mut |_, _| {})?;
    let flown = t.n > 0;
    let (lost_s, lost_reason) = match r.outcome {
        Outcome::Completed => (None, None),
        Outcome::Diverged { t_s, reason, .. } => (Some(t_s), Some(reason)),
    };
    Ok(Point {
        peak_speed_mps: speed,
        rms_m: flown.then(|| (t.sq / t.n as f64).sqrt()),
        max_m: flown.then_some(t.max),
        saturated: t.saturated,
        first_saturation_s: t.first_saturation_s,
        completed: lost_s.is_none(),
        lost_s,
        lost_reason,
    })
}

/// Every point, flown on every core, and the physical edge.
pub fn envelope(base: &FlightSpec) -> Result<Envelope, SimError> {
    use rayon::prelude::*;
    let points = SPEEDS
        .par_iter()
        .with_max_len(1)
        .map(|v| point(base, *v))
        .collect::<Result<Vec<_>, _>>()?;
    let p = &base.params;
    let reserve = match &base.controller {
        ControllerSpec::Bcttc { options, .. } => f64::from(options.thrust_reserve),
        ControllerSpec::Pd { .. } => 1.0,
        ControllerSpec::Px4 { params, .. } => f64::from(params.mpc_thr_max),
    };
    let a_cap = reserve * 4.0 * p.b * p.w_max * p.w_max / p.m;
    let a_h = (a_cap * a_cap - p.g * p.g).max(0.0).sqrt();
    Ok(Envelope {
        gains: base.controller.gains_name().to_owned(),
        points,
        edge_speed_mps: (a_h * WIDTH_M / acceleration_factor()).sqrt(),
        thrust_to_weight_at_cap: a_cap / p.g,
    })
}

/// The envelope as a table.
pub fn table(e: &Envelope) -> String {
    use std::fmt::Write;
    let mut s = format!(
        "tracking envelope of `{}`: figure-eight {WIDTH_M} m across, {LAPS} laps from hover, errors after the first lap\n",
        e.gains
    );
    let _ = writeln!(
        s,
        "{:>10} {:>9} {:>9}  thrust or tilt saturated",
        "peak m/s", "RMS m", "max m"
    );
    for p in &e.points {
        let f = |v: Option<f64>| v.map_or_else(|| "—".to_owned(), |v| format!("{v:.4}"));
        let sat = match (p.saturated || !p.completed, p.first_saturation_s) {
            (true, Some(t)) => format!("yes (first at {t:.2} s)"),
            (false, Some(t)) => format!("only in the first lap (at {t:.2} s)"),
            _ => "no".to_owned(),
        };
        let lost = match (&p.lost_s, &p.lost_reason) {
            (Some(t), Some(why)) => format!(", LOST at {t:.2} s ({why})"),
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "{:>10.2} {:>9} {:>9}  {sat}{lost}",
            p.peak_speed_mps,
            f(p.rms_m),
            f(p.max_m)
        );
    }
    let _ = writeln!(
        s,
        "physical edge: above {:.2} m/s the figure asks for more horizontal acceleration than the thrust cap allows (thrust/weight {:.2} at the cap)",
        e.edge_speed_mps, e.thrust_to_weight_at_cap
    );
    s
}

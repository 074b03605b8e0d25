//! Disturbance margins: the largest common scale `s` of d2 and d3 (d1, d4, d5 at full size) at
//! which the 100 s paper flight survives, and at which it tracks, found by bisection.
//!
//! `survive`: the flight completes with zero constraint violations and every position error
//! below 1 m after 20 s. `track`: every position error below 0.5 m and the yaw error below
//! 0.5 rad after 20 s (and it survives). Bisection assumes that a flight that passes at `s`
//! passes below it; the scales actually flown are reported so a reader can check.

use crate::metrics::Metrics;
use crate::sim::{self, FlightResult, FlightSpec, Outcome};
use serde_json::{json, Value};

/// Bisection steps: the margin is known to within 2^-7 = 0.0078.
pub const STEPS: u32 = 7;

/// Survive: completed, no violation, position errors after 20 s below 1 m.
pub fn survives(r: &FlightResult) -> bool {
    r.outcome == Outcome::Completed
        && r.metrics.violations.total() == 0
        && r.metrics.max_abs_after_20s[..3].iter().all(|e| *e < 1.0)
}

/// Track: survives, position errors after 20 s below 0.5 m, yaw error below 0.5 rad.
pub fn tracks(r: &FlightResult) -> bool {
    survives(r)
        && r.metrics.max_abs_after_20s[..3].iter().all(|e| *e < 0.5)
        && r.metrics.max_abs_after_20s[3] < 0.5
}

fn fly_at(base: &FlightSpec, s: f64) -> Result<FlightResult, sim::SimError> {
    let mut spec = base.clone();
    spec.disturbances = [1.0, s, s, 1.0, 1.0];
    sim::fly(&spec, &mut (), &mut |_, _| {})
}

/// One margin found by [`bisect`].
pub struct Margin {
    /// The largest scale that passed.
    pub scale: f64,
    /// The flight at that scale (none when even `s = 0` fails).
    pub flight: Option<FlightResult>,
    /// Every scale flown, with its verdict.
    pub flown: Vec<(f64, bool)>,
}

/// One margin: the largest `s` in [0, 1] passing `ok`.
pub fn bisect(base: &FlightSpec, ok: fn(&FlightResult) -> bool) -> Result<Margin, sim::SimError> {
    let mut flown = Vec::new();
    let top = fly_at(base, 1.0)?;
    flown.push((1.0, ok(&top)));
    if ok(&top) {
        return Ok(Margin {
            scale: 1.0,
            flight: Some(top),
            flown,
        });
    }
    let bottom = fly_at(base, 0.0)?;
    flown.push((0.0, ok(&bottom)));
    if !ok(&bottom) {
        return Ok(Margin {
            scale: 0.0,
            flight: None,
            flown,
        });
    }
    let (mut lo, mut hi, mut best) = (0.0, 1.0, bottom);
    for _ in 0..STEPS {
        let mid = 0.5 * (lo + hi);
        let r = fly_at(base, mid)?;
        let pass = ok(&r);
        flown.push((mid, pass));
        if pass {
            lo = mid;
            best = r;
        } else {
            hi = mid;
        }
    }
    Ok(Margin {
        scale: lo,
        flight: Some(best),
        flown,
    })
}

/// The `margin --json` object.
pub fn report(base: &FlightSpec) -> Result<Value, sim::SimError> {
    let Margin {
        scale: s1,
        flight: r1,
        flown: f1,
    } = bisect(base, survives)?;
    let Margin {
        scale: s2,
        flight: r2,
        flown: f2,
    } = bisect(base, tracks)?;
    let iae = |r: &Option<FlightResult>| {
        r.as_ref()
            .map_or(Value::Null, |r| Metrics::axes(&r.metrics.iae))
    };
    Ok(json!({
        "gains": base.controller.gains_name(),
        "survive": s1,
        "track": s2,
        "survive_iae": iae(&r1),
        "track_iae": iae(&r2),
        "survive_flown": f1.iter().map(|(s, p)| json!([s, p])).collect::<Vec<_>>(),
        "track_flown": f2.iter().map(|(s, p)| json!([s, p])).collect::<Vec<_>>(),
    }))
}

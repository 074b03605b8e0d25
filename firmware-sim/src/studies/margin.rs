//! Disturbance margins: the largest common scale `s` of d2 and d3 (d1, d4, d5 at full size) at
//! which the 100 s paper flight survives, and at which it tracks.
//!
//! `survive`: the flight completes with zero constraint violations and every position error
//! below 1 m after 20 s. `track`: every position error below 0.5 m and the yaw error below
//! 0.5 rad after 20 s (and it survives). `track_position`: the same without the yaw, as the
//! survival matrix counts tracking. A margin is the largest `s` such that every scale flown
//! at or below it passes: the flight is flown on a grid of `s` in steps of 1/20 (a controller
//! may survive at 0.25 and 0.5 and be lost in between, which a bisection over [0, 1] would not
//! see), then bisected between the last grid point that passes and the first that fails. Every
//! scale flown is reported with its verdict.

use crate::flight::metrics::Metrics;
use crate::flight::sim::{self, FlightResult, Outcome};
use crate::flight::spec::{FlightSpec, SimError};
use serde_json::{json, Value};

/// Grid intervals over [0, 1]: every 0.05.
pub const GRID: u32 = 20;

/// Bisection steps inside the failing grid interval: the margin is known to within
/// 0.05 / 2^4 = 0.0031.
pub const STEPS: u32 = 4;

/// Survive: completed, no violation, position errors after 20 s below 1 m.
pub fn survives(r: &FlightResult) -> bool {
    r.outcome == Outcome::Completed
        && r.metrics.violations.total() == 0
        && r.metrics.position_within_after_20s(1.0)
}

/// Track: survives, position errors after 20 s below 0.5 m, yaw error below 0.5 rad.
pub fn tracks(r: &FlightResult) -> bool {
    survives(r)
        && r.metrics.position_within_after_20s(0.5)
        && r.metrics.after_20s().is_some_and(|m| m[3] < 0.5)
}

/// Track the position: survives, and position errors after 20 s below 0.5 m, yaw aside (as
/// the survival matrix counts tracking). Yaw under d2 is the paper's test signal, not a
/// requirement of the vehicle.
pub fn tracks_position(r: &FlightResult) -> bool {
    survives(r) && r.metrics.position_within_after_20s(0.5)
}

fn fly_at(base: &FlightSpec, s: f64) -> Result<FlightResult, SimError> {
    let mut spec = base.clone();
    spec.disturbances = [1.0, s, s, 1.0, 1.0];
    sim::fly(&spec, &mut (), &mut |_, _| {})
}

/// One margin.
pub struct Margin {
    /// The largest scale at and below which every flown scale passed.
    pub scale: f64,
    /// The flight at that scale (none when even `s = 0` fails).
    pub flight: Option<FlightResult>,
    /// Every scale flown, with its verdict.
    pub flown: Vec<(f64, bool)>,
}

/// The grid flights, `s = k / GRID` for `k = 0..=GRID`, flown on every core (each flight is
/// independent, so the results do not depend on the thread count).
pub fn grid(base: &FlightSpec) -> Result<Vec<(f64, FlightResult)>, SimError> {
    use rayon::prelude::*;
    (0..GRID + 1)
        .into_par_iter()
        .with_max_len(1)
        .map(|k| {
            let s = f64::from(k) / f64::from(GRID);
            fly_at(base, s).map(|r| (s, r))
        })
        .collect()
}

/// One margin from the grid flights: the first grid scale that fails `ok`, then bisection
/// between it and the grid scale below.
pub fn margin(
    base: &FlightSpec,
    grid: &[(f64, FlightResult)],
    ok: fn(&FlightResult) -> bool,
) -> Result<Margin, SimError> {
    let mut flown: Vec<(f64, bool)> = grid.iter().map(|(s, r)| (*s, ok(r))).collect();
    let Some(first_fail) = flown.iter().position(|(_, pass)| !pass) else {
        let (s, r) = grid.last().expect("the grid holds s = 1");
        return Ok(Margin {
            scale: *s,
            flight: Some(r.clone()),
            flown,
        });
    };
    if first_fail == 0 {
        return Ok(Margin {
            scale: 0.0,
            flight: None,
            flown,
        });
    }
    let (mut lo, mut best) = (grid[first_fail - 1].0, grid[first_fail - 1].1.clone());
    let mut hi = grid[first_fail].0;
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
pub fn report(base: &FlightSpec) -> Result<Value, SimError> {
    let flights = grid(base)?;
    let Margin {
        scale: s1,
        flight: r1,
        flown: f1,
    } = margin(base, &flights, survives)?;
    let Margin {
        scale: s2,
        flight: r2,
        flown: f2,
    } = margin(base, &flights, tracks)?;
    let Margin {
        scale: s3,
        flown: f3,
        ..
    } = margin(base, &flights, tracks_position)?;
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
        "track_position": s3,
        "track_position_flown": f3.iter().map(|(s, p)| json!([s, p])).collect::<Vec<_>>(),
    }))
}

//! Monte Carlo batches: many flights in parallel, each randomized from its own seed, so the
//! summary is the same whatever the number of threads.

use crate::flight::metrics::AXES;
use crate::flight::sim::{self, FlightResult, Loss, Outcome};
use crate::flight::spec::FlightSpec;
use crate::rng::Rng;
use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// How far the initial position of a batch flight is moved from the scenario's, per axis, m.
pub const INITIAL_POSITION_SPREAD_M: f64 = 0.5;
/// How far the initial yaw is moved, rad.
pub const INITIAL_YAW_SPREAD_RAD: f64 = 0.3;

/// The randomized spec of flight `index`: initial position and yaw moved, and the phases of
/// d1, d4 and d5 drawn over a full turn (d2 and d3 keep the paper's phase, so their structure
/// at the origin is the paper's).
///
/// Each flight also gets its own fault seed (the faulty motor drawn among the four) and a
/// nominal model off by up to `mismatch` of each parameter.
pub fn randomize(base: &FlightSpec, seed: u64, index: u64, mismatch: f64) -> FlightSpec {
    let mut rng = Rng::for_flight(seed, index);
    let mut s = base.clone();
    s.faults.seed = rng.next_u64();
    if let Some((_, factor)) = s.faults.motor {
        s.faults.motor = Some((rng.index(4), factor));
    }
    s.nominal = crate::flight::faults::mismatch(&base.nominal, mismatch, rng.next_u64());
    for i in 0..3 {
        s.initial.position[i] += rng.range(-INITIAL_POSITION_SPREAD_M, INITIAL_POSITION_SPREAD_M);
    }
    s.initial.euler[2] += rng.range(-INITIAL_YAW_SPREAD_RAD, INITIAL_YAW_SPREAD_RAD);
    let pi = core::f64::consts::PI;
    s.disturbance_phase = [
        rng.range(-pi, pi),
        0.0,
        0.0,
        rng.range(-pi, pi),
        rng.range(-pi, pi),
    ];
    s
}

/// The outcome of one batch flight.
#[derive(Clone, Debug)]
pub enum FlightOutcome {
    /// The flight ran (completed or diverged).
    Flown(Box<FlightResult>),
    /// The simulation panicked (a bug): its message.
    Panicked(String),
    /// The spec was refused.
    Refused(String),
}

/// Fly `runs` randomized variants of `base` on every core, calling `progress(done)` as flights
/// finish; results in flight order.
pub fn run(
    base: &FlightSpec,
    runs: u64,
    seed: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> Vec<FlightOutcome> {
    run_with(base, runs, seed, 0.0, progress)
}

/// [`run`] with a model mismatch of up to `mismatch` per parameter.
pub fn run_with(
    base: &FlightSpec,
    runs: u64,
    seed: u64,
    mismatch: f64,
    progress: &(dyn Fn(u64) + Sync),
) -> Vec<FlightOutcome> {
    let done = AtomicU64::new(0);
    (0..runs)
        .collect::<Vec<u64>>()
        .into_par_iter()
        // One flight per job, so that no core waits on another's run of flights.
        .with_max_len(1)
        .map(|i| {
            let out = fly_one(&randomize(base, seed, i, mismatch));
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            out
        })
        .collect()
}

/// Fly one spec; a panic of the simulation is caught and reported, not propagated.
pub fn fly_one(spec: &FlightSpec) -> FlightOutcome {
    let r = std::panic::catch_unwind(AssertUnwindSafe(|| sim::fly(spec, &mut (), &mut |_, _| {})));
    match r {
        Ok(Ok(res)) => FlightOutcome::Flown(Box::new(res)),
        Ok(Err(e)) => FlightOutcome::Refused(e.to_string()),
        Err(p) => FlightOutcome::Panicked(
            p.downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "panic".into()),
        ),
    }
}

/// Percentile `q` in [0, 1] of sorted values (nearest rank); 0 for none.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q * sorted.len() as f64).ceil().max(1.0) as usize;
    sorted[rank.min(sorted.len()) - 1]
}

/// The flight's errors after 20 s are all below `limit_m` (position) — the batch's tracking
/// criterion.
pub fn tracked(r: &FlightResult, limit_m: f64) -> bool {
    r.outcome == Outcome::Completed && r.metrics.position_within_after_20s(limit_m)
}

/// Position error after 20 s below which a batch flight counts as tracking, m.
pub const TRACK_LIMIT_M: f64 = 0.5;

/// One failed flight of a batch (the first 20 are kept).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Failure {
    /// Its index in the batch.
    pub run: u64,
    /// When it was lost, s (none for a flight that completed but did not track, or never ran).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    /// What happened.
    pub reason: String,
}

/// The flight with the most ticks of one violated constraint.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WorstViolation {
    /// Its index in the batch.
    pub run: u64,
    /// Which constraint: `voltage`, `motor_speed`, `propeller_speed`, `negative_square_demand`
    /// or `non_finite`.
    pub kind: &'static str,
    /// Ticks in which it was broken.
    pub ticks: u64,
}

/// Nearest-rank percentiles of one figure over the flights it is taken on, in its units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

/// How the flights that failed failed: each lost flight once, by what ended it
/// ([`crate::flight::sim::Loss`]), and the completed flights that did not track.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FailureModes {
    /// Lost with roll or pitch past 1.5 rad.
    pub tilt: u64,
    /// Lost with the position error past 10 m.
    pub position: u64,
    /// Lost with a non-finite plant state.
    pub non_finite: u64,
    /// Lost to a latched firmware fault.
    pub firmware_fault: u64,
    /// Lost to a silent link.
    pub link: u64,
    /// Completed, with a position error after 20 s at or above [`TRACK_LIMIT_M`].
    pub untracked: u64,
    /// When the lost flights were lost, s (nearest rank); `None` (JSON `null`) when none was.
    pub lost_at_s: Option<Percentiles>,
}

impl FailureModes {
    fn lose(&mut self, loss: Loss) {
        *match loss {
            Loss::Tilt => &mut self.tilt,
            Loss::Position => &mut self.position,
            Loss::NonFinite => &mut self.non_finite,
            Loss::FirmwareFault => &mut self.firmware_fault,
            Loss::Link => &mut self.link,
        } += 1;
    }
}

/// The IAE percentiles of each axis; `None` (JSON `null`) when no flight completed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct IaePercentiles {
    /// x, m s.
    pub x: Option<Percentiles>,
    /// y, m s.
    pub y: Option<Percentiles>,
    /// z, m s.
    pub z: Option<Percentiles>,
    /// psi, rad s.
    pub psi: Option<Percentiles>,
}

/// How long the batch took: the only figures that depend on the machine and the thread count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    /// Wall time, s.
    pub wall_s: f64,
    /// Flights per wall second.
    pub flights_per_s: f64,
    /// Control ticks per wall second.
    pub ticks_per_s: f64,
}

/// The batch summary of `docs/INTERFACES.md`. Everything but [`Timing`] depends only on the
/// flights, never on the thread count.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Flights.
    pub runs: u64,
    /// The batch seed.
    pub seed: u64,
    /// The faults every flight carries.
    pub faults: Vec<String>,
    /// The mismatch fraction each flight's nominal model is drawn with.
    pub mismatch: f64,
    /// What the firmware measures (`ideal`, `mocap` or a file).
    pub sensors: String,
    /// The largest voltage chatter of a completed flight, V (as in the run JSON).
    pub max_voltage_chatter_v: f64,
    /// Flights that flew the whole duration.
    pub completed_fraction: f64,
    /// Flights that completed with every position error below [`TRACK_LIMIT_M`] after 20 s.
    pub tracked_fraction: f64,
    /// Flights whose simulation panicked (a bug).
    pub panics: u64,
    /// Flights whose spec was refused.
    pub refused: u64,
    /// Ticks with a non-finite command or state, over every flight.
    pub non_finite_commands: u64,
    /// Ticks with a command outside the ESC range, over every flight.
    pub commands_out_of_range: u64,
    /// Flights that ended with a latched firmware fault.
    pub faults_latched: u64,
    /// IAE percentiles over the completed flights.
    pub iae_percentiles: IaePercentiles,
    /// Percentiles of each completed flight's largest position error after 20 s, the worst of
    /// x, y and z, m: what [`TRACK_LIMIT_M`] is held against, so that a bound of one's own can
    /// be read off (every flight within `b` when `max < b`). `None` (JSON `null`) when no
    /// completed flight flew past 20 s.
    pub error_after_20s: Option<Percentiles>,
    /// Percentiles of each completed flight's RMS position error (its length) from 10 s on,
    /// m: how a flight holds in turbulence. `None` when no completed flight flew past 10 s.
    pub position_rms_after_10s: Option<Percentiles>,
    /// The worst constraint violation, if any.
    pub worst_violation: Option<WorstViolation>,
    /// The first 20 failures.
    pub failures: Vec<Failure>,
    /// Every failure, counted by kind.
    pub failure_modes: FailureModes,
    /// Ticks flown, over every flight.
    pub ticks: u64,
    /// Ticks of a flight that completes.
    pub ticks_per_flight: u64,
    /// How long it took.
    #[serde(flatten)]
    pub timing: Timing,
}

/// Failures kept in a summary.
const FAILURES_KEPT: usize = 20;

impl Summary {
    /// The `batch --json` object (keys sorted, as every JSON object of the CLI).
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).unwrap_or(Value::Null)
    }

    /// No panic, no refused flight, no non-finite or out-of-range command, every flight
    /// completed.
    pub fn clean(&self) -> bool {
        self.panics == 0
            && self.refused == 0
            && self.non_finite_commands == 0
            && self.commands_out_of_range == 0
            && self.completed_fraction == 1.0
    }

    fn fail(&mut self, run: usize, t_s: Option<f64>, reason: String) {
        if self.failures.len() < FAILURES_KEPT {
            self.failures.push(Failure {
                run: run as u64,
                t_s,
                reason,
            });
        }
    }

    /// Count one flown flight; its completed IAE go to `iae`, and its largest position error
    /// after 20 s to `error`.
    fn flown(&mut self, i: usize, r: &FlightResult, lists: &mut Lists) {
        let Lists {
            iae,
            lost_at,
            error,
            rms10,
        } = lists;
        self.ticks += r.ticks;
        let v = &r.metrics.violations;
        self.non_finite_commands += v.non_finite;
        self.commands_out_of_range += v.voltage;
        if let Outcome::Diverged { reason, t_s, loss } = &r.outcome {
            if *loss == Loss::FirmwareFault {
                self.faults_latched += 1;
            }
            self.failure_modes.lose(*loss);
            lost_at.push(*t_s);
            self.fail(i, Some(*t_s), reason.clone());
        } else {
            for (a, list) in iae.iter_mut().enumerate() {
                list.push(r.metrics.iae[a]);
            }
            if let Some(m) = r.metrics.after_20s() {
                error.push(m[0].max(m[1]).max(m[2]));
            }
            if let Some(rms) = r.metrics.position_rms_after_10s() {
                rms10.push(rms);
            }
            self.max_voltage_chatter_v = self
                .max_voltage_chatter_v
                .max(r.metrics.voltage_chatter_v());
        }
        if tracked(r, TRACK_LIMIT_M) {
            self.tracked_fraction += 1.0;
        } else if r.outcome == Outcome::Completed {
            let why = match r.metrics.after_20s() {
                Some(m) => format!(
                    "completed, but position error after 20 s up to [{:.3}, {:.3}, {:.3}] m",
                    m[0], m[1], m[2]
                ),
                None => "completed, but shorter than 20 s: no tracking figure".to_owned(),
            };
            self.failure_modes.untracked += 1;
            self.fail(i, None, why);
        }
        for (kind, n) in [
            ("voltage", v.voltage),
            ("motor_speed", v.motor_speed),
            ("propeller_speed", v.propeller_speed),
            ("negative_square_demand", v.negative_square_demand),
            ("non_finite", v.non_finite),
        ] {
            if n > 0 && self.worst_violation.as_ref().is_none_or(|w| n > w.ticks) {
                let run = i as u64;
                self.worst_violation = Some(WorstViolation {
                    run,
                    kind,
                    ticks: n,
                });
            }
        }
    }
}

/// What a summary takes percentiles of, gathered flight by flight.
#[derive(Default)]
struct Lists {
    /// IAE of the completed flights, per axis.
    iae: [Vec<f64>; 4],
    /// When the lost flights were lost, s.
    lost_at: Vec<f64>,
    /// The completed flights' largest position error after 20 s, m.
    error: Vec<f64>,
    /// The completed flights' RMS position error from 10 s on, m.
    rms10: Vec<f64>,
}

/// The summary of a batch's outcomes.
pub fn summary(
    outcomes: &[FlightOutcome],
    runs: u64,
    seed: u64,
    faults: &[String],
    mismatch: f64,
    wall_s: f64,
    ticks_per_flight: u64,
) -> Summary {
    let mut s = Summary {
        runs,
        seed,
        faults: faults.to_vec(),
        mismatch,
        sensors: "ideal".to_owned(),
        max_voltage_chatter_v: 0.0,
        completed_fraction: 0.0,
        tracked_fraction: 0.0,
        panics: 0,
        refused: 0,
        non_finite_commands: 0,
        commands_out_of_range: 0,
        faults_latched: 0,
        iae_percentiles: IaePercentiles::default(),
        error_after_20s: None,
        position_rms_after_10s: None,
        worst_violation: None,
        failures: Vec::new(),
        failure_modes: FailureModes::default(),
        ticks: 0,
        ticks_per_flight,
        timing: Timing::default(),
    };
    let mut lists = Lists::default();
    for (i, o) in outcomes.iter().enumerate() {
        match o {
            FlightOutcome::Flown(r) => s.flown(i, r, &mut lists),
            FlightOutcome::Panicked(msg) => {
                s.panics += 1;
                s.fail(i, None, format!("panic: {msg}"));
            }
            FlightOutcome::Refused(msg) => {
                s.refused += 1;
                s.fail(i, None, format!("refused: {msg}"));
            }
        }
    }
    let Lists {
        mut iae,
        mut lost_at,
        mut error,
        mut rms10,
    } = lists;
    let completed = iae[0].len();
    let pct = |list: &mut Vec<f64>| {
        list.sort_by(f64::total_cmp);
        list.last().map(|max| Percentiles {
            p50: percentile(list, 0.5),
            p95: percentile(list, 0.95),
            max: *max,
        })
    };
    s.failure_modes.lost_at_s = pct(&mut lost_at);
    s.error_after_20s = pct(&mut error);
    s.position_rms_after_10s = pct(&mut rms10);
    let [x, y, z, psi] = &mut iae;
    s.iae_percentiles = IaePercentiles {
        x: pct(x),
        y: pct(y),
        z: pct(z),
        psi: pct(psi),
    };
    let n = runs.max(1) as f64;
    s.completed_fraction = completed as f64 / n;
    s.tracked_fraction /= n;
    s.timing = Timing {
        wall_s,
        flights_per_s: runs as f64 / wall_s.max(1e-9),
        ticks_per_s: s.ticks as f64 / wall_s.max(1e-9),
    };
    s
}

/// The summary as a table.
pub fn table(v: &Summary) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let faults = serde_json::to_string(&v.faults).unwrap_or_default();
    let _ = writeln!(
        s,
        "batch: {} flights, seed {}, faults {faults}, mismatch {}",
        v.runs, v.seed, v.mismatch
    );
    let _ = writeln!(
        s,
        "completed {:.1} %, tracking (position error < {} m after 20 s) {:.1} %",
        100.0 * v.completed_fraction,
        TRACK_LIMIT_M,
        100.0 * v.tracked_fraction
    );
    let _ = writeln!(
        s,
        "panics {}, refused {}, non-finite commands {}, commands out of range {}, faults latched {}",
        v.panics, v.refused, v.non_finite_commands, v.commands_out_of_range, v.faults_latched
    );
    let _ = writeln!(
        s,
        "IAE over completed flights (m s; psi rad s; — where none completed):"
    );
    let _ = writeln!(
        s,
        "  {:<4} {:>10} {:>10} {:>10}",
        "axis", "p50", "p95", "max"
    );
    let p = &v.iae_percentiles;
    for (a, p) in AXES.iter().zip([p.x, p.y, p.z, p.psi]) {
        let _ = match p {
            Some(p) => writeln!(
                s,
                "  {:<4} {:>10.4} {:>10.4} {:>10.4}",
                a, p.p50, p.p95, p.max
            ),
            None => writeln!(s, "  {a:<4} {:>10} {:>10} {:>10}", "—", "—", "—"),
        };
    }
    if let Some(p) = v.error_after_20s {
        let _ = writeln!(
            s,
            "largest position error after 20 s over completed flights: p50 {:.3}, p95 {:.3}, max {:.3} m",
            p.p50, p.p95, p.max
        );
    }
    let f = &v.failure_modes;
    let lost = f.tilt + f.position + f.non_finite + f.firmware_fault + f.link;
    let when = f.lost_at_s.map_or(String::new(), |p| {
        format!(
            " (at p50 {:.2} s, p95 {:.2} s, latest {:.2} s)",
            p.p50, p.p95, p.max
        )
    });
    let _ = writeln!(
        s,
        "lost {lost}{when}: tilt {}, position {}, non-finite {}, firmware fault {}, link {}; completed but not tracked {}",
        f.tilt, f.position, f.non_finite, f.firmware_fault, f.link, f.untracked
    );
    let worst = serde_json::to_value(&v.worst_violation).unwrap_or(Value::Null);
    let _ = writeln!(s, "worst violation: {worst}");
    if !v.failures.is_empty() {
        let _ = writeln!(s, "first failures:");
        for x in v.failures.iter().take(10) {
            let _ = writeln!(s, "  {}", serde_json::to_value(x).unwrap_or(Value::Null));
        }
    }
    let t = &v.timing;
    let _ = writeln!(
        s,
        "wall {:.2} s: {:.1} flights/s, {:.3e} ticks/s",
        t.wall_s, t.flights_per_s, t.ticks_per_s
    );
    s
}

/// A progress bar over `total` flights, labelled `label`, on stderr.
pub fn flights_bar(label: &str, total: u64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{label} [{{bar:40}}] {{pos}}/{{len}} flights {{elapsed_precise}} (eta {{eta}})"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}

/// Run a batch with a progress bar and return the summary.
pub fn run_with_progress(
    base: &FlightSpec,
    runs: u64,
    seed: u64,
    faults: &[String],
    mismatch: f64,
) -> Summary {
    let bar = flights_bar("batch", runs);
    let t0 = Instant::now();
    let outcomes = run_with(base, runs, seed, mismatch, &|d| bar.set_position(d));
    bar.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let ticks_per_flight = (base.duration_s * base.rate_hz).round() as u64;
    let mut s = summary(
        &outcomes,
        runs,
        seed,
        faults,
        mismatch,
        wall,
        ticks_per_flight,
    );
    s.sensors = base.sensors.name().to_owned();
    s
}

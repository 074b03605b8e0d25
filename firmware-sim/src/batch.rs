//! Monte Carlo batches: many flights in parallel, each randomized from its own seed, so the
//! summary is the same whatever the number of threads.

use crate::metrics::AXES;
use crate::sim::{self, FlightResult, FlightSpec, Outcome};
use rayon::prelude::*;
use serde_json::{json, Value};
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// SplitMix64: small, fast, and good enough to draw test conditions.
#[derive(Clone, Copy, Debug)]
pub struct Rng(u64);

impl Rng {
    /// The generator of flight `index` of a batch seeded with `seed`.
    pub fn for_flight(seed: u64, index: u64) -> Self {
        let mut r = Rng(seed ^ 0x9e37_79b9_7f4a_7c15);
        let mix = r.next_u64() ^ index.wrapping_mul(0xbf58_476d_1ce4_e5b9);
        Rng(mix)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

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
        s.faults.motor = Some(((rng.next_u64() % 4) as usize, factor));
    }
    s.nominal = crate::faults::mismatch(&base.nominal, mismatch, rng.next_u64());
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
        .into_par_iter()
        .map(|i| {
            let spec = randomize(base, seed, i, mismatch);
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                sim::fly(&spec, &mut (), &mut |_, _| {})
            }));
            let out = match r {
                Ok(Ok(res)) => FlightOutcome::Flown(Box::new(res)),
                Ok(Err(e)) => FlightOutcome::Refused(e.to_string()),
                Err(p) => FlightOutcome::Panicked(
                    p.downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| p.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "panic".into()),
                ),
            };
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            out
        })
        .collect()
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
    r.outcome == Outcome::Completed
        && r.metrics.max_abs_after_20s[..3]
            .iter()
            .all(|e| *e < limit_m)
}

/// Position error after 20 s below which a batch flight counts as tracking, m.
pub const TRACK_LIMIT_M: f64 = 0.5;

/// The batch summary of INTERFACES.md (everything but the timing figures depends only on the
/// flights, never on the thread count).
pub fn summary(
    outcomes: &[FlightOutcome],
    runs: u64,
    seed: u64,
    faults: &[String],
    mismatch: f64,
    wall_s: f64,
    ticks_per_flight: u64,
) -> Value {
    let mut completed = 0u64;
    let mut tracked_n = 0u64;
    let mut panics = 0u64;
    let mut refused = 0u64;
    let mut non_finite = 0u64;
    let mut out_of_range = 0u64;
    let mut faults_latched = 0u64;
    let mut ticks = 0u64;
    let mut iae: [Vec<f64>; 4] = Default::default();
    let mut worst: Option<(u64, u64, &'static str)> = None;
    let mut failures: Vec<Value> = Vec::new();
    for (i, o) in outcomes.iter().enumerate() {
        match o {
            FlightOutcome::Flown(r) => {
                ticks += r.ticks;
                let v = &r.metrics.violations;
                non_finite += v.non_finite;
                out_of_range += v.voltage;
                if let Outcome::Diverged { reason, t_s } = &r.outcome {
                    if reason.starts_with("firmware fault") {
                        faults_latched += 1;
                    }
                    if failures.len() < 20 {
                        failures.push(json!({"run": i, "t_s": t_s, "reason": reason}));
                    }
                } else {
                    completed += 1;
                    for (a, list) in iae.iter_mut().enumerate() {
                        list.push(r.metrics.iae[a]);
                    }
                }
                if tracked(r, TRACK_LIMIT_M) {
                    tracked_n += 1;
                } else if r.outcome == Outcome::Completed && failures.len() < 20 {
                    let m = &r.metrics.max_abs_after_20s;
                    failures.push(json!({"run": i, "reason": format!(
                        "completed, but position error after 20 s up to [{:.3}, {:.3}, {:.3}] m", m[0], m[1], m[2])}));
                }
                for (kind, n) in [
                    ("voltage", v.voltage),
                    ("motor_speed", v.motor_speed),
                    ("propeller_speed", v.propeller_speed),
                    ("negative_square_demand", v.negative_square_demand),
                    ("non_finite", v.non_finite),
                ] {
                    if n > 0 && worst.is_none_or(|(_, w, _)| n > w) {
                        worst = Some((i as u64, n, kind));
                    }
                }
            }
            FlightOutcome::Panicked(msg) => {
                panics += 1;
                if failures.len() < 20 {
                    failures.push(json!({"run": i, "reason": format!("panic: {msg}")}));
                }
            }
            FlightOutcome::Refused(msg) => {
                refused += 1;
                if failures.len() < 20 {
                    failures.push(json!({"run": i, "reason": format!("refused: {msg}")}));
                }
            }
        }
    }
    let mut pct = serde_json::Map::new();
    for (a, list) in iae.iter_mut().enumerate() {
        list.sort_by(f64::total_cmp);
        pct.insert(
            AXES[a].into(),
            json!({"p50": percentile(list, 0.5), "p95": percentile(list, 0.95), "max": list.last().copied().unwrap_or(0.0)}),
        );
    }
    let n = runs.max(1) as f64;
    json!({
        "runs": runs,
        "seed": seed,
        "faults": faults,
        "mismatch": mismatch,
        "completed_fraction": completed as f64 / n,
        "tracked_fraction": tracked_n as f64 / n,
        "panics": panics,
        "refused": refused,
        "non_finite_commands": non_finite,
        "commands_out_of_range": out_of_range,
        "faults_latched": faults_latched,
        "iae_percentiles": Value::Object(pct),
        "worst_violation": worst.map(|(run, ticks, kind)| json!({"run": run, "kind": kind, "ticks": ticks})),
        "failures": failures,
        "ticks": ticks,
        "ticks_per_flight": ticks_per_flight,
        "wall_s": wall_s,
        "flights_per_s": runs as f64 / wall_s.max(1e-9),
        "ticks_per_s": ticks as f64 / wall_s.max(1e-9),
    })
}

/// The summary as a table.
pub fn table(v: &Value) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "batch: {} flights, seed {}, faults {}, mismatch {}",
        v["runs"], v["seed"], v["faults"], v["mismatch"]
    );
    let _ = writeln!(
        s,
        "completed {:.1} %, tracking (position error < {} m after 20 s) {:.1} %",
        100.0 * v["completed_fraction"].as_f64().unwrap_or(0.0),
        TRACK_LIMIT_M,
        100.0 * v["tracked_fraction"].as_f64().unwrap_or(0.0)
    );
    let _ = writeln!(
        s,
        "panics {}, refused {}, non-finite commands {}, commands out of range {}, faults latched {}",
        v["panics"], v["refused"], v["non_finite_commands"], v["commands_out_of_range"], v["faults_latched"]
    );
    let _ = writeln!(s, "IAE over completed flights (m s; psi rad s):");
    let _ = writeln!(
        s,
        "  {:<4} {:>10} {:>10} {:>10}",
        "axis", "p50", "p95", "max"
    );
    for a in AXES {
        let p = &v["iae_percentiles"][a];
        let _ = writeln!(
            s,
            "  {:<4} {:>10.4} {:>10.4} {:>10.4}",
            a,
            p["p50"].as_f64().unwrap_or(0.0),
            p["p95"].as_f64().unwrap_or(0.0),
            p["max"].as_f64().unwrap_or(0.0)
        );
    }
    let _ = writeln!(s, "worst violation: {}", v["worst_violation"]);
    if let Some(f) = v["failures"].as_array().filter(|f| !f.is_empty()) {
        let _ = writeln!(s, "first failures:");
        for x in f.iter().take(10) {
            let _ = writeln!(s, "  {x}");
        }
    }
    let _ = writeln!(
        s,
        "wall {:.2} s: {:.1} flights/s, {:.3e} ticks/s",
        v["wall_s"].as_f64().unwrap_or(0.0),
        v["flights_per_s"].as_f64().unwrap_or(0.0),
        v["ticks_per_s"].as_f64().unwrap_or(0.0)
    );
    s
}

/// Run a batch with a progress bar and return the summary.
pub fn run_with_progress(
    base: &FlightSpec,
    runs: u64,
    seed: u64,
    faults: &[String],
    mismatch: f64,
) -> Value {
    let bar = indicatif::ProgressBar::new(runs);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "batch [{bar:40}] {pos}/{len} flights {elapsed_precise} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let outcomes = run_with(base, runs, seed, mismatch, &|d| bar.set_position(d));
    bar.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let ticks_per_flight = (base.duration_s * base.rate_hz).round() as u64;
    summary(
        &outcomes,
        runs,
        seed,
        faults,
        mismatch,
        wall,
        ticks_per_flight,
    )
}

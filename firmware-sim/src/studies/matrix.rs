//! The survival matrix: every non-empty subset of d1..d5 at full size, `N` randomized batch
//! flights each (random phases and starts, [`crate::studies::batch::randomize`]), and per subset and
//! overall the fractions that complete and that track. Flight `i` of every subset draws from
//! `(seed, i)`: the subsets are compared on the same starts and phases, and the result does not
//! depend on the thread count.

use crate::flight::spec::FlightSpec;
use crate::studies::batch::{fly_one, randomize, tracked, FlightOutcome, TRACK_LIMIT_M};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};

/// Non-empty subsets of the five disturbances.
pub const SUBSETS: u32 = 31;

/// One subset's row.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Subset {
    /// Scales of d1..d5 (each 0 or 1).
    pub scales: [f64; 5],
    /// Flights that flew the whole duration.
    pub completed_fraction: f64,
    /// Flights that completed and tracked (position error below 0.5 m after 20 s).
    pub tracked_fraction: f64,
}

/// The matrix (`docs/INTERFACES.md`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Matrix {
    /// Flights per subset.
    pub runs_per_subset: u64,
    /// The batch seed.
    pub seed: u64,
    /// The gains flown.
    pub gains: String,
    /// What the firmware measures.
    pub sensors: String,
    /// Over every flight of every subset.
    pub completed_fraction: f64,
    /// Over every flight of every subset.
    pub tracked_fraction: f64,
    /// One row per subset, d1 alone first, all five last (binary order of d1..d5).
    pub subsets: Vec<Subset>,
    /// Flights whose simulation panicked or whose spec was refused.
    pub panics_or_refused: u64,
}

/// The scales of subset `mask` (bit `k` is d`k+1`).
pub fn scales(mask: u32) -> [f64; 5] {
    core::array::from_fn(|k| f64::from((mask >> k) & 1))
}

/// Fly the matrix of `base` with `runs` flights per subset, calling `progress(done)` as flights
/// finish.
pub fn matrix(
    base: &FlightSpec,
    runs: u64,
    seed: u64,
    mismatch: f64,
    progress: &(dyn Fn(u64) + Sync),
) -> Matrix {
    let done = AtomicU64::new(0);
    let flights: Vec<(u32, u64)> = (1..=SUBSETS)
        .flat_map(|m| (0..runs).map(move |i| (m, i)))
        .collect();
    let outcomes: Vec<(u32, bool, bool, bool)> = flights
        .par_iter()
        // One flight per job: flights last from a fraction of a second (lost at the start)
        // to the whole flight, and rayon's default hands a core runs of them, the last of
        // which leaves the other core idle (`RAYON_NUM_THREADS` changes no result).
        .with_max_len(1)
        .map(|&(mask, i)| {
            let mut spec = randomize(base, seed, i, mismatch);
            spec.disturbances = scales(mask);
            let out = fly_one(&spec);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            match out {
                FlightOutcome::Flown(r) => (
                    mask,
                    r.outcome == crate::flight::sim::Outcome::Completed,
                    tracked(&r, TRACK_LIMIT_M),
                    false,
                ),
                _ => (mask, false, false, true),
            }
        })
        .collect();
    let n = runs.max(1) as f64;
    let subsets = (1..=SUBSETS)
        .map(|m| {
            let mine = outcomes.iter().filter(|o| o.0 == m);
            let (c, t) = mine.fold((0u64, 0u64), |(c, t), o| {
                (c + u64::from(o.1), t + u64::from(o.2))
            });
            Subset {
                scales: scales(m),
                completed_fraction: c as f64 / n,
                tracked_fraction: t as f64 / n,
            }
        })
        .collect::<Vec<_>>();
    let all = (SUBSETS as f64 * n).max(1.0);
    Matrix {
        runs_per_subset: runs,
        seed,
        gains: base.controller.gains_name().to_owned(),
        sensors: base.sensors.name().to_owned(),
        completed_fraction: outcomes.iter().filter(|o| o.1).count() as f64 / all,
        tracked_fraction: outcomes.iter().filter(|o| o.2).count() as f64 / all,
        subsets,
        panics_or_refused: outcomes.iter().filter(|o| o.3).count() as u64,
    }
}

/// The matrix as a table.
pub fn table(m: &Matrix) -> String {
    use std::fmt::Write;
    let mut s = format!(
        "survival matrix of `{}`: every subset of d1..d5 at full size, {} randomized flights each, seed {}\n",
        m.gains, m.runs_per_subset, m.seed
    );
    let _ = writeln!(
        s,
        "{:<16} {:>10} {:>9}",
        "disturbances", "completed", "tracked"
    );
    for r in &m.subsets {
        let name: Vec<String> = (0..5)
            .filter(|k| r.scales[*k] > 0.0)
            .map(|k| format!("d{}", k + 1))
            .collect();
        let _ = writeln!(
            s,
            "{:<16} {:>9.1}% {:>8.1}%",
            name.join("+"),
            100.0 * r.completed_fraction,
            100.0 * r.tracked_fraction
        );
    }
    let every = m
        .subsets
        .iter()
        .filter(|r| r.completed_fraction == 1.0)
        .count();
    let _ = writeln!(
        s,
        "overall: completed {:.1} %, tracked (position error < {TRACK_LIMIT_M} m after 20 s) {:.1} %; {every} of {} subsets complete every flight; {} panicked or refused",
        100.0 * m.completed_fraction,
        100.0 * m.tracked_fraction,
        m.subsets.len(),
        m.panics_or_refused
    );
    s
}

//! `firmware-sim scoreboard`: the same studies on the same seeds for every controller named,
//! one table, rows studies, columns controllers (`docs/INTERFACES.md`).
//!
//! Every study is defined by the `firmware-sim` command line that reproduces it alone; the
//! scoreboard parses that very line to build its flights, so the two cannot drift apart.

use crate::flight::metrics::StepWatch;
use crate::flight::sim::{self, FlightResult, Outcome};
use crate::flight::spec::{FlightSpec, SimError, Traj};
use crate::studies::batch::{self, Summary};
use serde::Serialize;
use std::time::Instant;

/// What a study's command line flies, as the command line's own parser builds it
/// (`cli::scoreboard_flight`).
pub enum Flight {
    /// `run`: one flight.
    Run(FlightSpec),
    /// `batch`: randomized variants of the spec (its nominal model the plant's own).
    Batch {
        /// The base flight.
        spec: FlightSpec,
        /// Flights.
        runs: u64,
        /// Seed.
        seed: u64,
    },
    /// `matrix`: every subset of d1..d5.
    Matrix {
        /// The base flight.
        spec: FlightSpec,
        /// Flights per subset.
        runs: u64,
        /// Seed.
        seed: u64,
    },
    /// `envelope`: the figure-eight at rising speeds from this hover flight.
    Envelope(FlightSpec),
}

/// Turns a command line (without `firmware-sim`) into what it flies.
pub type Resolve<'a> = &'a dyn Fn(&str) -> Result<Flight, String>;

/// One controller's figure on one study.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Cell {
    /// The figure, in the study's unit; `None` where no flight gave one (lost before it).
    pub value: Option<f64>,
    /// The share of the study's flights that flew to the end.
    pub completed_fraction: f64,
}

/// One row.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Study {
    /// What is flown.
    pub name: String,
    /// The command that reproduces it, for the first controller (`--controller` names the
    /// others).
    pub command: String,
    /// What the figure is.
    pub metric: String,
    /// Its unit.
    pub unit: String,
    /// Whether less is better (`true`) or more.
    pub lower_is_better: bool,
    /// Per controller, by name.
    pub results: serde_json::Map<String, serde_json::Value>,
}

/// The board.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Board {
    /// The rows.
    pub studies: Vec<Study>,
    /// Wall time of the whole board, s.
    pub wall_s: f64,
}

/// Speeds at or below which the figure-eight counts as tracked: RMS after the first lap below a
/// quarter of the figure's 1 m width, m.
pub const ENVELOPE_RMS_M: f64 = 0.25;

/// What a group of rows computes from one command.
enum Kind {
    /// One flight (`run`): IAE of x, y, z summed; position RMS; or the step's figures.
    Run(RunFigure),
    /// A batch: percentiles of the largest error after 20 s, or the completed and tracked
    /// shares.
    Batch(BatchFigure),
    /// The matrix: completed and tracked shares.
    Matrix,
    /// The envelope: RMS at 1 m/s and the fastest speed tracked.
    Envelope,
}

#[derive(Clone, Copy)]
enum RunFigure {
    Iae,
    Rms,
    Step,
    /// A step of the wind at [`WIND_STEP_AT_S`]: the largest deviation, and how long after the
    /// step the error was last beyond 5 cm.
    WindStep,
}

#[derive(Clone, Copy)]
enum BatchFigure {
    ErrorAfter20s,
    Shares,
    ErrorAndWall,
    /// Percentiles of the RMS position error from 10 s on.
    Rms10,
}

/// When the scoreboard's step of the wind comes, s.
pub const WIND_STEP_AT_S: f64 = 20.0;

/// The scoreboard's turbulent air: a 5 m/s mean wind with moderate Dryden turbulence.
pub const TURBULENT_AIR: &str = "mean=5,turbulence=moderate";

/// A command, what it measures, and the rows it fills: `(name, metric, unit, lower is better)`.
struct Group {
    args: String,
    kind: Kind,
    rows: Vec<(&'static str, &'static str, &'static str, bool)>,
}

fn groups(runs: u64, seed: u64) -> Vec<Group> {
    let b = |extra: &str| format!("batch --runs {runs} --seed {seed} {extra}");
    let matrix_runs = (runs / 5).max(1);
    vec![
        Group {
            args: "run".into(),
            kind: Kind::Run(RunFigure::Iae),
            rows: vec![(
                "paper flight, every disturbance",
                "IAE x + y + z",
                "m s",
                true,
            )],
        },
        Group {
            args: "run --no-disturbances".into(),
            kind: Kind::Run(RunFigure::Iae),
            rows: vec![("paper flight, no disturbance", "IAE x + y + z", "m s", true)],
        },
        Group {
            args: "run --scenario hover --sensors mocap".into(),
            kind: Kind::Run(RunFigure::Rms),
            rows: vec![("hover on mocap", "position RMS", "m", true)],
        },
        Group {
            args: "run --scenario step".into(),
            kind: Kind::Run(RunFigure::Step),
            rows: vec![
                ("1 m step in x", "overshoot", "%", true),
                ("1 m step in x", "settled to 2 cm after", "s", true),
            ],
        },
        Group {
            args: "envelope".into(),
            kind: Kind::Envelope,
            rows: vec![
                (
                    "figure-eight at 1 m/s",
                    "RMS after the first lap",
                    "m",
                    true,
                ),
                (
                    "figure-eight, the envelope's edge",
                    "fastest peak speed with RMS < 0.25 m",
                    "m/s",
                    false,
                ),
            ],
        },
        Group {
            args: b("--faults gust --no-disturbances"),
            kind: Kind::Batch(BatchFigure::ErrorAndWall),
            rows: vec![
                (
                    "gust on ideal",
                    "p50 of the largest error after 20 s",
                    "m",
                    true,
                ),
                (
                    "gust on ideal",
                    "max of the largest error after 20 s",
                    "m",
                    true,
                ),
                (
                    "wall time per 100 s flight (one core; not deterministic)",
                    "wall",
                    "ms",
                    true,
                ),
            ],
        },
        Group {
            args: b("--faults gust --no-disturbances --sensors mocap"),
            kind: Kind::Batch(BatchFigure::ErrorAfter20s),
            rows: vec![
                (
                    "gust on mocap",
                    "p50 of the largest error after 20 s",
                    "m",
                    true,
                ),
                (
                    "gust on mocap",
                    "max of the largest error after 20 s",
                    "m",
                    true,
                ),
            ],
        },
        Group {
            args: b(&format!(
                "--scenario hover --duration 40 --wind {TURBULENT_AIR} --sensors mocap"
            )),
            kind: Kind::Batch(BatchFigure::Rms10),
            rows: vec![
                (
                    "hover in a 5 m/s wind, moderate turbulence, mocap",
                    "p50 of the RMS error after 10 s",
                    "m",
                    true,
                ),
                (
                    "hover in a 5 m/s wind, moderate turbulence, mocap",
                    "max of the RMS error after 10 s",
                    "m",
                    true,
                ),
            ],
        },
        Group {
            args: b(&format!(
                "--scenario figure-eight --duration 40 --wind {TURBULENT_AIR} --sensors mocap"
            )),
            kind: Kind::Batch(BatchFigure::Rms10),
            rows: vec![
                (
                    "figure-eight at 1 m/s in the same air",
                    "p50 of the RMS error after 10 s",
                    "m",
                    true,
                ),
                (
                    "figure-eight at 1 m/s in the same air",
                    "max of the RMS error after 10 s",
                    "m",
                    true,
                ),
            ],
        },
        Group {
            args: format!("run --scenario hover --duration 40 --wind step=8@{WIND_STEP_AT_S}"),
            kind: Kind::Run(RunFigure::WindStep),
            rows: vec![
                (
                    "an 8 m/s step of wind in hover",
                    "largest deviation",
                    "m",
                    true,
                ),
                (
                    "an 8 m/s step of wind in hover",
                    "last beyond 5 cm, after the step (20 = to the end)",
                    "s",
                    true,
                ),
            ],
        },
        Group {
            args: b("--mismatch 0.2 --no-disturbances --sensors mocap"),
            kind: Kind::Batch(BatchFigure::ErrorAfter20s),
            rows: vec![
                (
                    "model off by up to 20 %, mocap",
                    "p50 of the largest error after 20 s",
                    "m",
                    true,
                ),
                (
                    "model off by up to 20 %, mocap",
                    "max of the largest error after 20 s",
                    "m",
                    true,
                ),
            ],
        },
        Group {
            args: format!("matrix --runs {matrix_runs} --seed {seed}"),
            kind: Kind::Matrix,
            rows: vec![
                ("survival matrix (d1..d5 subsets)", "completed", "%", false),
                ("survival matrix (d1..d5 subsets)", "tracked", "%", false),
            ],
        },
        Group {
            args: b("--faults all --mismatch 0.2"),
            kind: Kind::Batch(BatchFigure::Shares),
            rows: vec![
                ("everything at once", "completed", "%", false),
                ("everything at once", "tracked", "%", false),
            ],
        },
    ]
}

fn cell(value: Option<f64>, completed_fraction: f64) -> Cell {
    Cell {
        value: value.filter(|v| v.is_finite()),
        completed_fraction,
    }
}

fn completed(r: &FlightResult) -> f64 {
    f64::from(u8::from(r.outcome == Outcome::Completed))
}

fn run_cells(spec: &FlightSpec, figure: RunFigure) -> Result<Vec<Cell>, SimError> {
    let mut watch = match &spec.trajectory {
        Traj::Step(s) => Some(StepWatch::new(*s)),
        _ => None,
    };
    let r = match watch.as_mut() {
        Some(w) => sim::fly(spec, w, &mut |_, _| {}),
        None => sim::fly(spec, &mut (), &mut |_, _| {}),
    }?;
    let done = completed(&r);
    let m = &r.metrics;
    let flown = (done == 1.0).then_some(());
    Ok(match figure {
        RunFigure::Iae => vec![cell(flown.map(|_| m.iae[0] + m.iae[1] + m.iae[2]), done)],
        RunFigure::Rms => {
            let rms = (m.rms[0].powi(2) + m.rms[1].powi(2) + m.rms[2].powi(2)).sqrt();
            vec![cell(flown.map(|_| rms), done)]
        }
        RunFigure::WindStep => vec![
            cell(flown.map(|_| m.max_position_error_m), done),
            cell(
                flown.map(|_| {
                    m.last_beyond_5cm_s.map_or(0.0, |t| {
                        (t + spec.rate_hz.recip() - WIND_STEP_AT_S).max(0.0)
                    })
                }),
                done,
            ),
        ],
        RunFigure::Step => {
            let s = watch.map(|w| w.response());
            vec![
                cell(flown.and(s.map(|s| 100.0 * s.overshoot)), done),
                cell(flown.and(s.and_then(|s| s.settling_s)), done),
            ]
        }
    })
}

fn batch_cells(spec: &FlightSpec, runs: u64, seed: u64, figure: BatchFigure) -> Vec<Cell> {
    let names: Vec<String> = spec.fault_names.iter().map(|s| s.to_string()).collect();
    let t0 = Instant::now();
    let outcomes = batch::run_with(spec, runs, seed, spec.mismatch, &|_| {});
    let wall = t0.elapsed().as_secs_f64();
    let ticks = (spec.duration_s * spec.rate_hz).round() as u64;
    let v: Summary = batch::summary(&outcomes, runs, seed, &names, spec.mismatch, wall, ticks);
    let c = v.completed_fraction;
    let err = |f: fn(&batch::Percentiles) -> f64| cell(v.error_after_20s.as_ref().map(f), c);
    match figure {
        BatchFigure::ErrorAfter20s => vec![err(|p| p.p50), err(|p| p.max)],
        BatchFigure::Rms10 => {
            let rms = |f: fn(&batch::Percentiles) -> f64| {
                cell(v.position_rms_after_10s.as_ref().map(f), c)
            };
            vec![rms(|p| p.p50), rms(|p| p.max)]
        }
        BatchFigure::Shares => vec![
            cell(Some(100.0 * c), c),
            cell(Some(100.0 * v.tracked_fraction), c),
        ],
        BatchFigure::ErrorAndWall => {
            let cores = rayon::current_num_threads() as f64;
            let per_flight_ms = 1e3 * wall * cores / runs as f64 * 100.0 / spec.duration_s;
            vec![err(|p| p.p50), err(|p| p.max), cell(Some(per_flight_ms), c)]
        }
    }
}

fn matrix_cells(spec: &FlightSpec, runs: u64, seed: u64) -> Vec<Cell> {
    let m = crate::studies::matrix::matrix(spec, runs, seed, spec.mismatch, &|_| {});
    let c = m.completed_fraction;
    vec![
        cell(Some(100.0 * c), c),
        cell(Some(100.0 * m.tracked_fraction), c),
    ]
}

fn envelope_cells(base: &FlightSpec) -> Result<Vec<Cell>, SimError> {
    let e = crate::studies::envelope::envelope(base)?;
    let at1 = e.points.iter().find(|p| p.peak_speed_mps == 1.0);
    let edge = e
        .points
        .iter()
        .take_while(|p| p.completed && p.rms_m.is_some_and(|r| r < ENVELOPE_RMS_M))
        .last()
        .map(|p| p.peak_speed_mps);
    // The edge is a figure of the whole envelope, whether or not the faster points were flown
    // to the end: its share is 1.
    Ok(vec![
        cell(
            at1.and_then(|p| p.rms_m),
            at1.map_or(0.0, |p| f64::from(u8::from(p.completed))),
        ),
        cell(edge.or(Some(0.0)), 1.0),
    ])
}

/// The cells of one group for one controller.
fn cells(g: &Group, controller: &str, resolve: Resolve<'_>) -> Result<Vec<Cell>, String> {
    let line = format!("{} --controller {controller}", g.args);
    let e = |e: SimError| format!("`firmware-sim {line}`: {e}");
    match (&g.kind, resolve(&line)?) {
        (Kind::Run(f), Flight::Run(spec)) => run_cells(&spec, *f).map_err(e),
        (Kind::Batch(f), Flight::Batch { spec, runs, seed }) => {
            Ok(batch_cells(&spec, runs, seed, *f))
        }
        (Kind::Matrix, Flight::Matrix { spec, runs, seed }) => Ok(matrix_cells(&spec, runs, seed)),
        (Kind::Envelope, Flight::Envelope(base)) => envelope_cells(&base).map_err(e),
        _ => Err(format!(
            "scoreboard: `{line}` is not the command its study expects"
        )),
    }
}

/// Fly every study for every controller (by name: `bcttc`, `px4`, `pd`), each command line
/// turned into flights by `resolve`, reporting `progress(done, total, what)` per study and
/// controller.
pub fn board(
    controllers: &[&str],
    runs: u64,
    seed: u64,
    resolve: Resolve<'_>,
    progress: &mut dyn FnMut(u64, u64, &str),
) -> Result<Board, String> {
    let t0 = Instant::now();
    let groups = groups(runs, seed);
    let total = (groups.len() * controllers.len()) as u64;
    let mut studies = Vec::new();
    let mut done = 0;
    for g in &groups {
        let mut per: Vec<Vec<Cell>> = Vec::new();
        for c in controllers {
            progress(done, total, &format!("{c} {}", g.args));
            per.push(cells(g, c, resolve)?);
            done += 1;
        }
        for (i, (name, metric, unit, lower)) in g.rows.iter().enumerate() {
            let mut results = serde_json::Map::new();
            for (c, cs) in controllers.iter().zip(&per) {
                results.insert((*c).into(), serde_json::to_value(cs[i]).unwrap_or_default());
            }
            studies.push(Study {
                name: (*name).into(),
                command: format!("firmware-sim {} --controller {}", g.args, controllers[0]),
                metric: (*metric).into(),
                unit: (*unit).into(),
                lower_is_better: *lower,
                results,
            });
        }
    }
    progress(total, total, "");
    Ok(Board {
        studies,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

fn value_of(s: &Study, c: &str) -> (Option<f64>, f64) {
    let r = &s.results[c];
    (
        r["value"].as_f64(),
        r["completed_fraction"].as_f64().unwrap_or(0.0),
    )
}

/// The leader of a row: the best value among the controllers that flew the most of the
/// study's flights to the end (a figure over fewer flights is not a better one), then among
/// the rest; on a row of shares (%) the share alone. `None` on a tie or where no controller
/// has a value.
pub fn leader<'a>(s: &Study, controllers: &[&'a str]) -> Option<&'a str> {
    let better = |a: f64, b: f64| if s.lower_is_better { a < b } else { a > b };
    let share = s.unit == "%";
    let mut best: Option<(&str, f64, f64)> = None;
    let mut tie = false;
    for c in controllers {
        let (Some(v), done) = value_of(s, c) else {
            continue;
        };
        let done = if share { 1.0 } else { done };
        match best {
            None => best = Some((c, v, done)),
            Some((_, bv, bd)) => {
                if done > bd || (done == bd && better(v, bv)) {
                    best = Some((c, v, done));
                    tie = false;
                } else if done == bd && v == bv {
                    tie = true;
                }
            }
        }
    }
    if tie {
        None
    } else {
        best.map(|b| b.0)
    }
}

fn format_cell(s: &Study, c: &str) -> String {
    let (v, done) = value_of(s, c);
    let v = match v {
        Some(v) if s.unit == "%" => format!("{v:.1}"),
        Some(v) if v.abs() >= 100.0 => format!("{v:.0}"),
        Some(v) if v.abs() >= 10.0 => format!("{v:.2}"),
        Some(v) => format!("{v:.3}"),
        None => return "lost".into(),
    };
    if done < 1.0 && s.unit != "%" {
        format!("{v} ({:.0} % flown)", 100.0 * done)
    } else {
        v
    }
}

/// The board as a Markdown table: a row per study, a column per controller, the leader and the
/// command.
pub fn markdown(b: &Board, controllers: &[&str]) -> String {
    let mut s = String::from("| study | figure |");
    for c in controllers {
        s.push_str(&format!(" {c} |"));
    }
    s.push_str(" leads | command |\n|---|---|");
    for _ in controllers {
        s.push_str("---:|");
    }
    s.push_str("---|---|\n");
    for st in &b.studies {
        s.push_str(&format!("| {} | {} ({}) |", st.name, st.metric, st.unit));
        for c in controllers {
            s.push_str(&format!(" {} |", format_cell(st, c)));
        }
        let lead = leader(st, controllers).unwrap_or("tie");
        s.push_str(&format!(" {lead} | `{}` |\n", st.command));
    }
    s
}

/// The board as a plain table for the terminal.
pub fn table(b: &Board, controllers: &[&str]) -> String {
    let label = |st: &Study| format!("{}: {} ({})", st.name, st.metric, st.unit);
    let w = b
        .studies
        .iter()
        .map(|st| label(st).len())
        .max()
        .unwrap_or(20);
    let mut s = format!("{:<w$}", "study: figure (unit)");
    for c in controllers {
        s.push_str(&format!(" {c:>18}"));
    }
    s.push_str("  leads\n");
    for st in &b.studies {
        s.push_str(&format!("{:<w$}", label(st)));
        for c in controllers {
            s.push_str(&format!(" {:>18}", format_cell(st, c)));
        }
        s.push_str(&format!("  {}\n", leader(st, controllers).unwrap_or("tie")));
    }
    s.push_str(&format!("wall {:.1} s\n", b.wall_s));
    s
}

#[cfg(test)]
mod tests;

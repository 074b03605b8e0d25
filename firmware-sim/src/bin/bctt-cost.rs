//! The workload `scripts/cost.sh` measures under callgrind: one of
//! `bctt` (10 000 `Bctt::step`, each followed by the identifications of
//! `FlightController::observe` the flight loop runs after it), `pd` (10 000 PD steps),
//! `px4` (10 000 steps of PX4's cascade, the tuned set),
//! `plant` (10 000 RK4 substeps) or
//! `estimator` (10 000 estimator steps on the flight's ideal sensor readings, a pose fix every
//! tenth tick), each
//! replaying inputs recorded from a paper flight after a 5 s warm-up, so the controller state
//! and the inputs are those of real flight. The measured loops are the `#[inline(never)]`
//! functions `measure_*`; callgrind collects only inside them.

use bctt_core::{Bctt, Measurement, Pd, PdGains, Px4, Reference};
use firmware::FlightController;
use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
use firmware_sim::observe::{Observer, Row};
use firmware_sim::sim::{self, measure};
use firmware_sim::spec::FlightSpec;
use nalgebra::Vector4;
use plant::{PaperDisturbances, Plant, State};
use std::hint::black_box;

/// Steps measured.
const N: usize = 10_000;
/// Warm-up ticks before the measured window (5 s at 1 kHz).
const WARMUP: usize = 5_000;

struct Record(Vec<(Measurement, Reference, State, [f64; 4], f64)>);

impl Observer for Record {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        self.0.push((measure(&r.x), r.reference, r.x, r.u, r.t));
        Ok(())
    }
}

#[inline(never)]
fn measure_bctt(c: &mut Bctt, inputs: &[(Measurement, Reference, State, [f64; 4], f64)]) -> f32 {
    let mut acc = 0.0;
    for (m, r, ..) in inputs {
        if let Ok(cmd) = c.step(black_box(m), black_box(r)) {
            // The identifications that run after the command, as the flight loop calls them.
            FlightController::observe(c, m, &cmd.voltages);
            acc += cmd.voltages[0];
        }
    }
    acc
}

#[inline(never)]
fn measure_pd(c: &mut Pd, inputs: &[(Measurement, Reference, State, [f64; 4], f64)]) -> f32 {
    let mut acc = 0.0;
    for (m, r, ..) in inputs {
        if let Ok(cmd) = c.step(black_box(m), black_box(r)) {
            acc += cmd.voltages[0];
        }
    }
    acc
}

#[inline(never)]
fn measure_px4(c: &mut Px4, inputs: &[(Measurement, Reference, State, [f64; 4], f64)]) -> f32 {
    let mut acc = 0.0;
    for (m, r, ..) in inputs {
        if let Ok(cmd) = c.step(black_box(m), black_box(r)) {
            acc += cmd.voltages[0];
        }
    }
    acc
}

#[inline(never)]
fn measure_plant(
    p: &Plant<PaperDisturbances>,
    inputs: &[(Measurement, Reference, State, [f64; 4], f64)],
    h: f64,
) -> f64 {
    let mut acc = 0.0;
    for (_, _, x, u, t) in inputs {
        let next = p.rk4(*t, black_box(x), &Vector4::from(*u), black_box(h));
        acc += next.position[2];
    }
    acc
}

/// One tick of sensor samples.
type Samples = (estimator::ImuSample, Option<estimator::PoseFix>, [f32; 4]);

#[inline(never)]
fn measure_estimator(e: &mut estimator::Estimator<12>, inputs: &[Samples]) -> f32 {
    let mut acc = 0.0;
    for (imu, pose, tel) in inputs {
        if let Ok(est) = e.step(black_box(imu), pose.as_ref(), black_box(tel)) {
            acc += est.position[2];
        }
    }
    acc
}

/// The ideal sensor readings of the recorded rows, a pose fix every tenth tick.
fn samples(
    spec: &FlightSpec,
    rows: &[(Measurement, Reference, State, [f64; 4], f64)],
) -> Vec<Samples> {
    let p = Plant::new(spec.params, PaperDisturbances::scaled(spec.disturbances));
    let f3 = |v: &nalgebra::Vector3<f64>| [v[0] as f32, v[1] as f32, v[2] as f32];
    rows.iter()
        .enumerate()
        .map(|(k, (_, _, x, u, t))| {
            let r =
                plant::sensors::read(x, &p.derivative(*t, x, &Vector4::from(*u)), spec.params.g);
            let imu = estimator::ImuSample {
                gyro: f3(&r.rates),
                accel: f3(&r.specific_force),
            };
            let pose = (k % 10 == 0).then(|| estimator::PoseFix {
                position: f3(&r.position),
                euler: f3(&r.euler),
            });
            (imu, pose, r.motor.map(|w| w as f32).into())
        })
        .collect()
}

fn main() {
    let what = std::env::args().nth(1).unwrap_or_else(|| "bctt".into());
    // The paper flight, every disturbance at full size but d2 and d3 at 0.3 (what the baseline
    // gains survive).
    let args = FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        dist_scale: Some("d2=0.3,d3=0.3".into()),
        duration: Some(((WARMUP + N) as f64 + 1.0) / 1000.0),
        ..FlightArgs::default()
    };
    let spec = flight_spec(&args, ControllerKind::Bcttc).expect("paper scenario");
    let mut rec = Record(Vec::with_capacity(WARMUP + N + 2));
    sim::fly(&spec, &mut rec, &mut |_, _| {}).expect("flight");
    let rows = &rec.0;
    let dt = 1.0 / spec.rate_hz;
    let out = match what.as_str() {
        "bctt" => {
            let mut c = build(&spec, dt);
            for (m, r, ..) in &rows[..WARMUP] {
                let _ = c.step(m, r);
            }
            f64::from(measure_bctt(&mut c, &rows[WARMUP..WARMUP + N]))
        }
        "pd" => {
            let mut pd = Pd::new(spec.nominal, PdGains::flying());
            f64::from(measure_pd(&mut pd, &rows[WARMUP..WARMUP + N]))
        }
        "px4" => {
            let params = firmware_sim::px4_gains::tuned(&spec.nominal);
            let mut c = Px4::new(spec.nominal, params, dt as f32).expect("px4");
            for (m, r, ..) in &rows[..WARMUP] {
                let _ = c.step(m, r);
            }
            f64::from(measure_px4(&mut c, &rows[WARMUP..WARMUP + N]))
        }
        "plant" => {
            let p = Plant::new(spec.params, PaperDisturbances::scaled(spec.disturbances));
            measure_plant(&p, &rows[WARMUP..WARMUP + N], dt / f64::from(spec.substeps))
        }
        "estimator" | "estimator-identify" | "estimator-identify-drag" => {
            let s = samples(&spec, &rows[..WARMUP + N]);
            let n = &spec.nominal;
            let rotor = firmware_sim::sensors::rotor_model(n);
            let mut cfg = estimator::Config::mocap(dt as f32, n.g, rotor);
            if what != "estimator" {
                // `--identify`: the thrust-factor filter runs too; `--identify-drag`: with the
                // drag factor and the propellers' sensitivities to it.
                cfg.thrust_per_square = n.b / n.m;
                cfg.drag_identification = what == "estimator-identify-drag";
            }
            let m = &rows[0].0;
            let start = estimator::Start {
                position: m.position,
                velocity: m.velocity,
                euler: m.euler,
                motor: m.motor,
            };
            let mut e = estimator::Estimator::<12>::new(cfg, &start).expect("estimator");
            for (imu, pose, tel) in &s[..WARMUP] {
                let _ = e.step(imu, pose.as_ref(), tel);
            }
            f64::from(measure_estimator(&mut e, &s[WARMUP..WARMUP + N]))
        }
        other => {
            eprintln!(
                "unknown workload `{other}` (bctt, pd, px4, plant, estimator, estimator-identify or estimator-identify-drag)"
            );
            std::process::exit(2);
        }
    };
    println!("{what} {N} {out}");
}

/// A BCTTC at the flight's start, as the harness builds it.
fn build(spec: &FlightSpec, dt: f64) -> Box<Bctt> {
    match sim::build_controller(spec, dt as f32).expect("controller") {
        sim::AnyController::Bctt(c) => c,
        sim::AnyController::Pd(_) | sim::AnyController::Px4(_) => {
            unreachable!("the spec is a BCTTC flight")
        }
    }
}

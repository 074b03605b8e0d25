//! Whole flights through the firmware loop and the plant, logging off: the 100 s paper flight
//! with every disturbance at full size (yaw-last gains) and without disturbances (baseline
//! gains), a batch of 8 randomized flights on every core, and the 100 s flight with the default
//! gains on `ideal` and on `mocap` sensors, in the same run so that the cost of the sensor
//! models and the estimator reads as their ratio: without disturbances, and with every
//! physical disturbance (d2, which no sensor can fly, off: with it the `mocap` flight is lost
//! at 3.1 s and would time a shorter flight).
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
use firmware_sim::{batch, sim};
use std::hint::black_box;

fn spec(gains: &str, no_dist: bool) -> firmware_sim::spec::FlightSpec {
    spec_on(gains, no_dist, "ideal", None)
}

fn spec_on(
    gains: &str,
    no_dist: bool,
    sensors: &str,
    dist_scale: Option<&str>,
) -> firmware_sim::spec::FlightSpec {
    let a = FlightArgs {
        scenario: "paper".into(),
        gains: Some(gains.into()),
        sensors: Some(sensors.into()),
        pd_gains: "flying".into(),
        no_disturbances: no_dist,
        dist_scale: dist_scale.map(Into::into),
        ..FlightArgs::default()
    };
    flight_spec(&a, ControllerKind::Bcttc).unwrap()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("flight_100s");
    g.sample_size(10);
    let full = spec("yaw-last", false);
    g.bench_function("paper_every_disturbance_yaw_last", |b| {
        b.iter(|| black_box(sim::fly(black_box(&full), &mut (), &mut |_, _| {}).unwrap()))
    });
    let calm = spec("baseline", true);
    g.bench_function("paper_no_disturbances_baseline", |b| {
        b.iter(|| black_box(sim::fly(black_box(&calm), &mut (), &mut |_, _| {}).unwrap()))
    });
    let default = firmware_sim::gains_file::DEFAULT_GAINS;
    for (flight, no_dist, scale) in [
        ("no_disturbances", true, None),
        ("physical_disturbances", false, Some("d2=0")),
    ] {
        for sensors in ["ideal", "mocap"] {
            let s = spec_on(default, no_dist, sensors, scale);
            g.bench_function(format!("paper_{flight}_{default}_{sensors}"), |b| {
                b.iter(|| black_box(sim::fly(black_box(&s), &mut (), &mut |_, _| {}).unwrap()))
            });
        }
    }
    g.bench_function("batch_8_flights", |b| {
        b.iter(|| black_box(batch::run(black_box(&full), 8, 1, &|_| {})))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

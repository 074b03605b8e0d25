//! One RK4 substep of the full model with every Section VI disturbance on.
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Vector3, Vector4};
use plant::{PaperDisturbances, Params, Plant, State};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let p = Params::consistent();
    let d = p.derived();
    let plant = Plant::new(p, PaperDisturbances::FULL);
    let mut x = State::at_rest(Vector3::new(1.0, 0.5, 3.0), d.hover_w, d.hover_we);
    x.velocity = Vector3::new(0.2, -0.1, 0.3);
    x.euler = Vector3::new(0.05, -0.04, 0.3);
    x.rates = Vector3::new(0.1, -0.2, 0.05);
    let u = Vector4::repeat(d.hover_voltage);
    c.bench_function("plant_rk4_substep", |b| {
        b.iter(|| black_box(plant.rk4(0.0, black_box(&x), black_box(&u), black_box(5e-4))))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

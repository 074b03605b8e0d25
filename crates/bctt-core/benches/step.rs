//! One BCTTC step and one PD step on flight-like inputs: the paper's reference, and a
//! measurement that follows it with small errors, varying every tick.
#![allow(missing_docs)]

use bctt_core::{
    Bctt, Config, Gains, Measurement, NominalModel, Options, PaperTrajectory, Pd, PdGains,
    Trajectory,
};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn inputs(n: usize) -> Vec<(Measurement, bctt_core::Reference)> {
    let model = NominalModel::consistent();
    let h = model.hover();
    (0..n)
        .map(|k| {
            let t = k as f32 * 1e-3;
            let r = PaperTrajectory.sample(t);
            let e = 0.05 * libm::sinf(3.0 * t);
            let m = Measurement {
                position: [
                    r.position[0] + e,
                    r.position[1] - e,
                    r.position[2] + 0.5 * e,
                ],
                velocity: [r.velocity[0], r.velocity[1] + e, r.velocity[2]],
                euler: [
                    0.02 * libm::sinf(5.0 * t),
                    -0.03 * libm::cosf(4.0 * t),
                    r.yaw + e,
                ],
                rates: [
                    0.1 * libm::cosf(5.0 * t),
                    0.12 * libm::sinf(4.0 * t),
                    r.yaw_rate,
                ],
                prop: [h.w + 2.0 * e, h.w - e, h.w + e, h.w - 2.0 * e],
                motor: [h.we + 2.0 * e, h.we - e, h.we + e, h.we - 2.0 * e],
            };
            (m, r)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let model = NominalModel::consistent();
    let cfg = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3).unwrap();
    let data = inputs(1024);
    let mut bctt = Bctt::new(cfg, &data[0].0);
    let mut pd = Pd::new(model, PdGains::flying());
    let mut i = 0usize;
    c.bench_function("bctt_step", |b| {
        b.iter(|| {
            let (m, r) = &data[i & 1023];
            i = i.wrapping_add(1);
            black_box(bctt.step(black_box(m), black_box(r)))
        })
    });
    let cfg = Config::try_new(model, Gains::yaw_last(), Options::yaw_last(), 1e-3).unwrap();
    let mut yl = Bctt::new(cfg, &data[0].0);
    c.bench_function("bctt_step_yaw_last", |b| {
        b.iter(|| {
            let (m, r) = &data[i & 1023];
            i = i.wrapping_add(1);
            black_box(yl.step(black_box(m), black_box(r)))
        })
    });
    c.bench_function("pd_step", |b| {
        b.iter(|| {
            let (m, r) = &data[i & 1023];
            i = i.wrapping_add(1);
            black_box(pd.step(black_box(m), black_box(r)))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

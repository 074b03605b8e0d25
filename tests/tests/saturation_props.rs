//! Properties of the backpropagated constraints over the whole input domain.
//!
//! Each property runs `PROPTEST_CASES` cases (at least 10 000; the slow tier sets more, e.g.
//! `PROPTEST_CASES=200000 cargo test -p bctt-tests --release --test saturation_props`).

use bctt_core::constraints::{extract, rotor_squares, torque_levels};
use bctt_core::nalgebra::Vector3;
use bctt_core::{
    Bctt, Config, Extraction, Gains, Measurement, NominalModel, Options, Priority, Reference,
    StepError,
};
use core::f32::consts::FRAC_PI_2;
use proptest::prelude::*;

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000)
        .max(10_000)
}

fn config() -> ProptestConfig {
    let cases = cases();
    ProptestConfig {
        cases,
        max_global_rejects: cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn model() -> NominalModel {
    NominalModel::consistent()
}

/// f32 round-off allowance on a rotor square: 1e-5 of (w^m)^2 (the tolerance; the
/// largest term of (100) is (w^m)^2 itself and f32 carries 6e-8 relative per operation).
fn square_tol() -> f32 {
    1e-5 * model().w_max * model().w_max
}

/// Uniform over `[lo, hi)`, drawn from a `u32`. Proptest's own f32 range sampler is not used:
/// its debug assertion (`self.low - result < initial.step`, `float_samplers.rs` of proptest
/// 1.12) fails on some seeds in debug builds, in 2 of 40 runs of this file's unoptimized test
/// binary, whatever the property. Shrinks towards `lo`.
fn span(lo: f32, hi: f32) -> impl Strategy<Value = f32> + Clone {
    any::<u32>().prop_map(move |u| {
        let x = (f64::from(lo) + (f64::from(hi) - f64::from(lo)) * (f64::from(u) / 4_294_967_296.0))
            as f32;
        // Rounding to f32 can land on `hi`: the range stays half-open.
        if x < hi {
            x
        } else {
            lo
        }
    })
}

/// Uniform over `[lo, hi]`, both ends included, as [`span`].
fn span_inclusive(lo: f32, hi: f32) -> impl Strategy<Value = f32> + Clone {
    any::<u32>().prop_map(move |u| {
        let t = f64::from(u) / f64::from(u32::MAX);
        ((f64::from(lo) + (f64::from(hi) - f64::from(lo)) * t) as f32).clamp(lo, hi)
    })
}

fn arr3(r: f32) -> impl Strategy<Value = [f32; 3]> {
    [span(-r, r), span(-r, r), span(-r, r)]
}
fn arr4(lo: f32, hi: f32) -> impl Strategy<Value = [f32; 4]> {
    [span(lo, hi), span(lo, hi), span(lo, hi), span(lo, hi)]
}

/// Finite measurements across the flight envelope and well beyond it.
fn measurement() -> impl Strategy<Value = Measurement> {
    let w = model().w_max;
    let tilt = FRAC_PI_2 - 1e-3;
    (
        arr3(1e3),
        arr3(1e2),
        ([span(-tilt, tilt), span(-tilt, tilt), span(-10.0, 10.0)]),
        arr3(50.0),
        arr4(0.0, 1.5 * w),
        arr4(0.0, 1.5 * w),
    )
        .prop_map(
            |(position, velocity, euler, rates, prop, motor)| Measurement {
                position,
                velocity,
                euler,
                rates,
                prop,
                motor,
            },
        )
}

fn reference() -> impl Strategy<Value = Reference> {
    (
        arr3(1e3),
        arr3(1e2),
        arr3(1e2),
        arr3(1e3),
        span(-10.0, 10.0),
        span(-10.0, 10.0),
    )
        .prop_map(
            |(position, velocity, acceleration, jerk, yaw, yaw_rate)| Reference {
                position,
                velocity,
                acceleration,
                jerk,
                yaw,
                yaw_rate,
            },
        )
}

/// Gains anywhere in [0.01, 100] (1/s), filter constants in [1 ms, 1 s], tanh width in
/// [0.01, 10]; both priorities, both extractions, any reserve in (0.3, 1], and every other
/// option on or off (speed guard, measured-yaw extraction, conditional integration, direct yaw
/// reference, yaw robust terms, vertical-first thrust, yaw-rate limit, reference
/// feed-forward, yaw supervisor).
fn config_strategy() -> impl Strategy<Value = Config> {
    let g = span(0.01, 100.0);
    (
        (
            [g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone(), g.clone()],
        ),
        (
            [g.clone(), g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone(), g.clone(), g.clone()],
            [g.clone(), g.clone(), g.clone()],
            [
                span(1e-3, 1.0),
                span(1e-3, 1.0),
                span(1e-3, 1.0),
                span(1e-3, 1.0),
                span(1e-3, 1.0),
            ],
            span(0.01, 10.0),
            span(0.01, 1.0),
        ),
        (any::<bool>(), any::<bool>(), span_inclusive(0.3, 1.0)),
        (
            any::<[bool; 5]>(),
            prop::option::of(span(1.0, 1.5)),
            prop::option::of(span(0.2, 3.0)),
            prop::option::of(span(0.1, 5.0)),
            prop::option::of((
                span(0.01, 1.0),
                span(0.1, 20.0),
                span(0.05, 0.5),
                span(0.2, 1.0),
                any::<bool>(),
            )),
        ),
    )
        .prop_map(|(a, b, o, x)| {
            let mut gains = Gains::baseline();
            (gains.p11, gains.p12, gains.p2, gains.p3, gains.p4, gains.p5) = a;
            let k = b.6;
            gains.k11 = [k; 3];
            gains.k12 = [k; 3];
            gains.k2 = [k; 3];
            gains.k4 = [k; 4];
            gains.k5 = [k; 4];
            (
                gains.beta,
                gains.gamma_l,
                gains.kappa_l,
                gains.kappa_rho,
                gains.filter_tc,
            ) = (b.0, b.1, b.2, b.3, b.4);
            gains.tanh_width = b.5;
            let (flags, vertical, yaw_rate, feedforward, yield_) = x;
            let options = Options {
                speed_guard: flags[0],
                yaw_from_measurement: flags[1],
                anti_windup: flags[2],
                yaw_reference_direct: flags[3],
                yaw_robust: flags[4],
                vertical_priority: vertical,
                max_yaw_rate: yaw_rate,
                reference_feedforward: feedforward,
                yaw_yield: yield_.map(|(after_s, retry_s, capture_rad, lost_rad, from_start)| {
                    bctt_core::YawYield {
                        after_s,
                        retry_s,
                        capture_rad,
                        lost_rad,
                        rate_lost: 2.0,
                        drift_lost: f32::MAX,
                        with_thrust: from_start,
                        thrust_hold_s: 0.0,
                        reacquire_rate: 0.0,
                        from_start,
                    }
                }),
                priority: if o.0 {
                    Priority::YawFirst
                } else {
                    Priority::RollPitchFirst
                },
                extraction: if o.1 {
                    Extraction::Paper74
                } else {
                    Extraction::Nonsingular
                },
                thrust_reserve: o.2,
                ..Options::baseline()
            };
            Config::try_new(model(), gains, options, 1e-3).expect("valid by construction")
        })
}

proptest! {
    #![proptest_config(config())]

    /// Every intermediate signal and the output stay inside their backpropagated bounds,
    /// through several steps from a random start (so filters, compensators and estimates are
    /// away from their initial values).
    #[test]
    fn every_step_respects_every_bound(
        cfg in config_strategy(),
        start in measurement(),
        steps in prop::collection::vec((measurement(), reference()), 1..4),
    ) {
        let m = cfg.model();
        let reserve = cfg.options().thrust_reserve;
        let t_cap = reserve * m.thrust_max();
        let w_sq = m.w_max * m.w_max;
        let u4_max = m.u4_max();
        let mut ctrl = Bctt::new(cfg, &start);
        for (meas, r) in &steps {
            let cmd = match ctrl.step(meas, r) {
                Ok(c) => c,
                // Finite inputs this size never overflow f32: any error is a failure.
                Err(e) => return Err(TestCaseError::fail(format!("{e:?}"))),
            };
            prop_assert!(cmd.t_d >= 0.0 && cmd.t_d <= t_cap * (1.0 + 1e-6), "T_d {}", cmd.t_d);
            for q in cmd.rotor_squares {
                prop_assert!(q >= -square_tol() && q <= w_sq + square_tol(), "radicand {q}");
            }
            for w in cmd.chi4d {
                prop_assert!((0.0..=m.w_max).contains(&w), "w_d {w}");
            }
            for u in cmd.u4d {
                prop_assert!(u >= 0.0 && u <= u4_max, "u_4d {u}");
            }
            for we in cmd.chi5d {
                prop_assert!((0.0..=m.we_max).contains(&we), "w_ed {we}");
            }
            prop_assert!(cmd.chi2d[0].abs() < FRAC_PI_2 && cmd.chi2d[1].abs() < FRAC_PI_2);
            for v in cmd.voltages {
                prop_assert!(v.is_finite() && (0.0..=m.u_max).contains(&v), "voltage {v}");
            }
        }
    }

    /// The torque levels (34)-(36) and the allocation (100) keep every rotor square in
    /// [0, (w^m)^2] for any thrust in range and any torque demand, with either priority.
    #[test]
    fn levels_keep_every_square_feasible(
        t_frac in span_inclusive(0.0, 1.0),
        v3d in arr3(1e3),
        yaw_first in any::<bool>(),
    ) {
        let m = model();
        let t_max = m.thrust_max();
        let t_d = t_frac * t_max;
        let v = Vector3::from(v3d);
        let priority = if yaw_first { Priority::YawFirst } else { Priority::RollPitchFirst };
        let lv = torque_levels(t_d, t_max, m.b / m.k, 0.5 * m.l, priority, &v);
        prop_assert!(lv.iter().all(|x| *x >= 0.0));
        let u3d = Vector3::from_fn(|i, _| v[i].clamp(-lv[i], lv[i]));
        let q = rotor_squares(t_d, &u3d, m.b, m.k, m.l);
        for x in q.iter() {
            prop_assert!(*x >= -square_tol() && *x <= m.w_max * m.w_max + square_tol(), "{x}");
        }
    }

    /// The nonsingular extraction agrees with the printed (74) wherever (74) is well
    /// conditioned: |cos psi_d| > 0.05, |cos phi_d| > 0.05 and T_d unsaturated; to 1e-4 rad.
    #[test]
    fn nonsingular_extraction_equals_74(
        frac in span(1e-4, 0.999),
        polar in span_inclusive(0.0, FRAC_PI_2),
        azimuth in span(-core::f32::consts::PI, core::f32::consts::PI),
        psi in span(-10.0, 10.0),
    ) {
        // u_1d in the upper half ball below the thrust cap: unsaturated by construction.
        let m = model();
        let cap = m.thrust_max();
        let r = frac * cap / m.m;
        let u = Vector3::new(
            r * polar.sin() * azimuth.cos(),
            r * polar.sin() * azimuth.sin(),
            r * polar.cos(),
        );
        // The controller's own tilt limit (cos theta_d >= 0.05). Beyond it (74)'s asin is at
        // its singular edge: T_d's f32 round-off (6e-8) becomes sqrt(2 * 6e-8) = 3.5e-4 rad
        // in theta_d, which says nothing about either formula; both clamp there anyway.
        let tilt = bctt_core::config::DEFAULT_MAX_TILT;
        let a = extract(&u, psi, m.m, cap, Extraction::Nonsingular, tilt);
        let b = extract(&u, psi, m.m, cap, Extraction::Paper74, tilt);
        let well = libm::cosf(psi).abs() > 0.05 && libm::cosf(a.phi_d).abs() > 0.05 && !a.saturated;
        prop_assume!(well);
        prop_assert!((a.t_d - b.t_d).abs() <= 1e-6 * a.t_d.max(1.0));
        prop_assert!((a.phi_d - b.phi_d).abs() < 1e-4, "phi {} vs {}", a.phi_d, b.phi_d);
        prop_assert!((a.theta_d - b.theta_d).abs() < 1e-4, "theta {} vs {}", a.theta_d, b.theta_d);
    }

    /// Arbitrary f32 inputs, NaN and infinities included, never panic; an error leaves the
    /// controller bit-identical to before the call; success gives voltages in range.
    #[test]
    fn arbitrary_inputs_never_panic_and_errors_change_nothing(
        start in measurement(),
        raw in prop::array::uniform32(any::<f32>()),
        pick in prop::array::uniform32(any::<bool>()),
        good in (measurement(), reference()),
    ) {
        // With the reference fed forward, so that the jerk is read too.
        let options = Options { reference_feedforward: Some(1.0), ..Options::baseline() };
        let cfg = Config::try_new(model(), Gains::baseline(), options, 1e-3).unwrap();
        let mut ctrl = Bctt::new(cfg, &start);
        // Mix arbitrary bit patterns into otherwise valid inputs, field by field.
        let (mut meas, mut r) = good;
        {
            let mut fields: Vec<&mut f32> = Vec::new();
            fields.extend(meas.position.iter_mut());
            fields.extend(meas.velocity.iter_mut());
            fields.extend(meas.euler.iter_mut());
            fields.extend(meas.rates.iter_mut());
            fields.extend(meas.prop.iter_mut());
            fields.extend(meas.motor.iter_mut());
            fields.extend(r.position.iter_mut());
            fields.extend(r.velocity.iter_mut());
            fields.extend(r.acceleration.iter_mut());
            fields.extend(r.jerk.iter_mut());
            fields.push(&mut r.yaw);
            fields.push(&mut r.yaw_rate);
            for (i, f) in fields.into_iter().enumerate() {
                if pick[i % 32] {
                    *f = raw[i % 32];
                }
            }
        }
        let before = format!("{ctrl:?}");
        match ctrl.step(&meas, &r) {
            Ok(cmd) => {
                for v in cmd.voltages {
                    prop_assert!(v.is_finite() && (0.0..=model().u_max).contains(&v));
                }
            }
            Err(StepError::NonFinite(_)) | Err(StepError::OutOfDomain(_)) => {
                prop_assert_eq!(before, format!("{ctrl:?}"));
            }
            Err(e) => return Err(TestCaseError::fail(format!("unexpected {e:?}"))),
        }
    }
}

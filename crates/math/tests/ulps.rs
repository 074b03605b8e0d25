//! The worst error of each function in ulps against the f64 result, over sweeps of its domain,
//! and the bound each must keep (the table in the crate's docs). `--nocapture` prints the
//! measured worst and where it occurs.

use std::thread;

/// The error of `got` against `exact` in units in the last place of the f32 nearest `exact`
/// (the subnormal spacing below the normal range).
fn ulps(got: f32, exact: f64) -> f64 {
    if got.is_nan() || exact.is_nan() {
        return if got.is_nan() && exact.is_nan() {
            0.0
        } else {
            f64::INFINITY
        };
    }
    let e = (exact as f32).abs();
    let ulp = if e < f32::MIN_POSITIVE {
        f64::from(f32::from_bits(1))
    } else {
        // The spacing of the binade of |exact| (its lower end counts as inside, as in libm's tests).
        let exponent = (e.to_bits() >> 23) as i32 - 127;
        2f64.powi(exponent - 23)
    };
    (f64::from(got) - exact).abs() / ulp
}

/// The worst error and its argument over every `step`-th f32 bit pattern in `[lo, hi)`, on
/// every core (the sweep is deterministic: each worst is the largest over a fixed set).
fn sweep<F: Fn(f32) -> (f32, f64) + Copy + Send>(lo: f32, hi: f32, step: u32, f: F) -> (f64, f32) {
    let (a, b) = (lo.to_bits(), hi.to_bits());
    let threads = thread::available_parallelism().map_or(1, |n| n.get()) as u32;
    let chunk = (b - a).div_ceil(threads);
    thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                s.spawn(move || {
                    let start = a + t * chunk;
                    let end = (start + chunk).min(b);
                    let mut worst = (0.0f64, 0.0f32);
                    let mut bits = start;
                    while bits < end {
                        let x = f32::from_bits(bits);
                        let (got, exact) = f(x);
                        let e = ulps(got, exact);
                        if e > worst.0 {
                            worst = (e, x);
                        }
                        bits = bits.saturating_add(step);
                    }
                    worst
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("sweep thread"))
            .fold((0.0, 0.0), |w, x| if x.0 > w.0 { x } else { w })
    })
}

fn report(name: &str, worst: (f64, f32), bound: f64) {
    println!(
        "{name}: worst {:.3} ulp at x = {:e} (bound {bound} ulp)",
        worst.0, worst.1
    );
    assert!(
        worst.0 <= bound,
        "{name}: {:.3} ulp at x = {:e} exceeds {bound}",
        worst.0,
        worst.1
    );
}

const TINY: f32 = 1.0 / 4096.0;

#[test]
fn sin_every_float_up_to_the_fast_range() {
    let f = |x: f32| (bctt_math::sin(x), f64::from(x).sin());
    report("sin [2^-12, 4096]", sweep(TINY, 4096.0, 1, f), 1.1);
    report("sin (0, 2^-12)", sweep(f32::from_bits(1), TINY, 97, f), 1.1);
}

#[test]
fn cos_every_float_up_to_the_fast_range() {
    let f = |x: f32| (bctt_math::cos(x), f64::from(x).cos());
    report("cos [2^-12, 4096]", sweep(TINY, 4096.0, 1, f), 1.1);
    report("cos (0, 2^-12)", sweep(f32::from_bits(1), TINY, 97, f), 1.1);
}

#[test]
fn sincos_is_sin_and_cos_bit_for_bit() {
    for bits in (0..0x4600_0000u32).step_by(37) {
        for x in [f32::from_bits(bits), -f32::from_bits(bits)] {
            let (s, c) = bctt_math::sincos(x);
            assert_eq!(s.to_bits(), bctt_math::sin(x).to_bits(), "sin {x:e}");
            assert_eq!(c.to_bits(), bctt_math::cos(x).to_bits(), "cos {x:e}");
        }
    }
}

#[test]
fn odd_and_even_symmetry_is_exact() {
    for bits in (0..0x4600_0000u32).step_by(13) {
        let x = f32::from_bits(bits);
        assert_eq!(
            (-bctt_math::sin(x)).to_bits(),
            bctt_math::sin(-x).to_bits(),
            "sin {x:e}"
        );
        assert_eq!(
            bctt_math::cos(x).to_bits(),
            bctt_math::cos(-x).to_bits(),
            "cos {x:e}"
        );
        if x <= 1.0 {
            assert_eq!(
                (-bctt_math::asin(x)).to_bits(),
                bctt_math::asin(-x).to_bits(),
                "asin {x:e}"
            );
        }
    }
}

#[test]
fn tan_on_a_stride_of_the_fast_range() {
    let f = |x: f32| (bctt_math::tan(x), f64::from(x).tan());
    report("tan [2^-12, 4096]", sweep(TINY, 4096.0, 61, f), 3.0);
    report("tan (0, 2^-12)", sweep(f32::from_bits(1), TINY, 97, f), 3.0);
}

#[test]
fn asin_every_float_of_its_domain() {
    let f = |x: f32| (bctt_math::asin(x), f64::from(x).asin());
    report(
        "asin [2^-14, 1]",
        sweep(TINY / 4.0, f32::from_bits(1.0f32.to_bits() + 1), 1, f),
        1.0,
    );
    report(
        "asin (0, 2^-14)",
        sweep(f32::from_bits(1), TINY / 4.0, 97, f),
        1.0,
    );
}

#[test]
fn acos_every_float_of_its_domain() {
    let f = |x: f32| (bctt_math::acos(x), f64::from(x).acos());
    let g = |x: f32| (bctt_math::acos(-x), (-f64::from(x)).acos());
    let end = f32::from_bits(1.0f32.to_bits() + 1);
    report("acos [2^-14, 1]", sweep(TINY / 4.0, end, 1, f), 1.5);
    report("acos [-1, -2^-14]", sweep(TINY / 4.0, end, 1, g), 1.5);
    report(
        "acos (0, 2^-14)",
        sweep(f32::from_bits(1), TINY / 4.0, 97, f),
        1.5,
    );
}

#[test]
fn atan2_on_grids_of_angle_and_radius() {
    let mut worst = (0.0f64, 0.0f32, 0.0f32);
    for i in 0..20_000 {
        let angle = -3.2 + 6.4 * f64::from(i) / 20_000.0;
        for r in [1e-30, 1e-6, 0.01, 0.7, 1.0, 3.0, 1e3, 1e20] {
            let (y, x) = ((r * angle.sin()) as f32, (r * angle.cos()) as f32);
            let e = ulps(bctt_math::atan2(y, x), f64::from(y).atan2(f64::from(x)));
            if e > worst.0 {
                worst = (e, y, x);
            }
        }
    }
    println!(
        "atan2: worst {:.3} ulp at (y, x) = ({:e}, {:e}) (bound 2 ulp)",
        worst.0, worst.1, worst.2
    );
    assert!(worst.0 <= 2.0, "atan2 {worst:?}");
}

#[test]
fn atan2_on_every_7th_ratio_in_every_octant() {
    for (sy, sx, swap) in [
        (1.0f32, 1.0f32, false),
        (1.0, 1.0, true),
        (1.0, -1.0, false),
        (1.0, -1.0, true),
    ] {
        for sign in [1.0f32, -1.0] {
            let f = move |r: f32| {
                let (y, x) = if swap { (1.0, r) } else { (r, 1.0) };
                let (y, x) = (sign * sy * y, sx * x);
                (bctt_math::atan2(y, x), f64::from(y).atan2(f64::from(x)))
            };
            let name = format!("atan2 octant ({sy}, {sx}, swap {swap}, sign {sign})");
            report(&name, sweep(f32::from_bits(0x3380_0000), 1.0, 7, f), 2.0);
        }
    }
}

#[test]
fn atan2_special_values_are_libm_s() {
    let v = [
        0.0f32,
        -0.0,
        1.0,
        -1.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        1e-40,
        f32::MAX,
    ];
    for y in v {
        for x in v {
            let (a, b) = (bctt_math::atan2(y, x), libm::atan2f(y, x));
            let e = ulps(a, f64::from(y).atan2(f64::from(x)));
            assert!(
                a.to_bits() == b.to_bits() || e <= 2.0,
                "atan2({y}, {x}) = {a}, libm {b}"
            );
        }
    }
}

#[test]
fn non_finite_and_out_of_domain_inputs_behave_as_libm() {
    for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert!(
            bctt_math::sin(x).is_nan() && bctt_math::cos(x).is_nan() && bctt_math::tan(x).is_nan()
        );
        let (s, c) = bctt_math::sincos(x);
        assert!(s.is_nan() && c.is_nan());
        assert!(bctt_math::asin(x).is_nan() && bctt_math::acos(x).is_nan());
    }
    for x in [1.000_001f32, -1.5, 2.0, 1e30] {
        assert!(
            bctt_math::asin(x).is_nan() && bctt_math::acos(x).is_nan(),
            "{x}"
        );
    }
    assert!(bctt_math::atan2(f32::NAN, 1.0).is_nan());
    assert_eq!(bctt_math::sqrt(f32::INFINITY), f32::INFINITY);
    assert!(bctt_math::sqrt(-1.0).is_nan());
    // Signed zeros and the domain's ends.
    assert_eq!(bctt_math::sin(-0.0).to_bits(), (-0.0f32).to_bits());
    assert_eq!(bctt_math::asin(-0.0).to_bits(), (-0.0f32).to_bits());
    assert_eq!(bctt_math::cos(0.0), 1.0);
    assert_eq!(bctt_math::acos(1.0), 0.0);
    assert_eq!(bctt_math::asin(1.0), core::f32::consts::FRAC_PI_2);
    assert_eq!(bctt_math::acos(-1.0), core::f32::consts::PI);
}

#[test]
fn beyond_the_fast_range_it_is_libm() {
    for x in [4096.001f32, -5000.0, 1e6, -3e38, f32::MAX] {
        assert_eq!(bctt_math::sin(x).to_bits(), libm::sinf(x).to_bits());
        assert_eq!(bctt_math::cos(x).to_bits(), libm::cosf(x).to_bits());
        assert_eq!(bctt_math::sincos(x), libm::sincosf(x));
    }
}

#[test]
fn min_and_max_are_libm_fminf_and_fmaxf_bit_for_bit() {
    let values = [
        0.0f32,
        -0.0,
        1.0,
        -1.0,
        2.5,
        f32::MIN_POSITIVE,
        f32::MAX,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        1e-45,
    ];
    for x in values {
        for y in values {
            let (a, b) = (bctt_math::min(x, y), libm::fminf(x, y));
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "min({x}, {y})"
            );
            let (a, b) = (bctt_math::max(x, y), libm::fmaxf(x, y));
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "max({x}, {y})"
            );
            // And f32's own, up to the sign of a zero that minNum leaves open.
            assert!(
                bctt_math::min(x, y) == x.min(y)
                    || (x.min(y).is_nan() && bctt_math::min(x, y).is_nan())
            );
            assert!(
                bctt_math::max(x, y) == x.max(y)
                    || (x.max(y).is_nan() && bctt_math::max(x, y).is_nan())
            );
        }
    }
}

mod properties {
    use super::ulps;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        #[test]
        fn trigonometry_within_its_bounds(x in -4096.0f32..4096.0) {
            prop_assert!(ulps(bctt_math::sin(x), f64::from(x).sin()) <= 1.1);
            prop_assert!(ulps(bctt_math::cos(x), f64::from(x).cos()) <= 1.1);
            prop_assert!(ulps(bctt_math::tan(x), f64::from(x).tan()) <= 3.0);
        }

        #[test]
        fn inverses_within_their_bounds(x in -1.0f32..=1.0) {
            prop_assert!(ulps(bctt_math::asin(x), f64::from(x).asin()) <= 1.0);
            prop_assert!(ulps(bctt_math::acos(x), f64::from(x).acos()) <= 1.5);
        }

        #[test]
        fn atan2_within_its_bound(y in -1e6f32..1e6, x in -1e6f32..1e6) {
            prop_assert!(ulps(bctt_math::atan2(y, x), f64::from(y).atan2(f64::from(x))) <= 2.0);
        }

        #[test]
        fn sqrt_is_correctly_rounded(x in 0.0f32..f32::MAX) {
            prop_assert_eq!(bctt_math::sqrt(x).to_bits(), (f64::from(x).sqrt() as f32).to_bits());
        }
    }
}

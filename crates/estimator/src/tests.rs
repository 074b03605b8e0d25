//! The estimator against the plant's own ideal sensor readings (`plant::sensors`), with the
//! consistent parameters.

use super::*;
use plant::nalgebra::{Vector3 as P3, Vector4 as P4};
use plant::{NoDisturbance, Params, Plant, State};

const DT: f32 = 1e-3;
const D: usize = 12;

fn rotor(p: &Params) -> RotorModel {
    let f = |x: f64| x as f32;
    RotorModel {
        n: f(p.n),
        r: f(p.r),
        eta: f(p.eta),
        k: f(p.k),
        c: f(p.c),
        ir: f(p.ir),
    }
}

fn f3(v: &P3<f64>) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// Ideal samples of state `x` under voltages `u`.
fn samples(
    plant: &Plant<NoDisturbance>,
    p: &Params,
    x: &State,
    u: &P4<f64>,
) -> (ImuSample, PoseFix, [f32; 4]) {
    let r = plant::sensors::read(x, &plant.derivative(0.0, x, u), p.g);
    let imu = ImuSample {
        gyro: f3(&r.rates),
        accel: f3(&r.specific_force),
    };
    let pose = PoseFix {
        position: f3(&r.position),
        euler: f3(&r.euler),
    };
    let m = r.motor;
    (
        imu,
        pose,
        [m[0] as f32, m[1] as f32, m[2] as f32, m[3] as f32],
    )
}

fn hover() -> (Params, Plant<NoDisturbance>, State, P4<f64>, Estimator<D>) {
    let p = Params::consistent();
    let d = p.derived();
    let plant = Plant::new(p, NoDisturbance);
    let x = State::at_rest(P3::new(0.5, -0.3, 1.0), d.hover_w, d.hover_we);
    let u = P4::repeat(d.hover_voltage);
    let cfg = Config::mocap(DT, p.g as f32, rotor(&p));
    let start = Start {
        position: f3(&x.position),
        velocity: [0.0; 3],
        euler: [0.0; 3],
        motor: [d.hover_we as f32; 4],
    };
    let e = Estimator::new(cfg, &start).unwrap();
    (p, plant, x, u, e)
}

#[test]
fn hover_on_ideal_samples_stays_on_the_truth() {
    let (p, plant, x, u, mut e) = hover();
    let (imu, pose, tel) = samples(&plant, &p, &x, &u);
    let mut last = e.last;
    for k in 0..5000 {
        last = e.step(&imu, (k % 10 == 0).then_some(&pose), &tel).unwrap();
    }
    for i in 0..3 {
        assert!(
            (last.position[i] - pose.position[i]).abs() < 1e-5,
            "{last:?}"
        );
        assert!(
            last.velocity[i].abs() < 1e-5 && last.euler[i].abs() < 1e-6,
            "{last:?}"
        );
    }
    // The propeller speed the motor holds: the hover propeller speed of the plant, to f32.
    let w = p.derived().hover_w as f32;
    assert!(
        last.prop.iter().all(|v| (v - w).abs() < 1e-3 * w),
        "{last:?} vs {w}"
    );
    assert!(
        (last.specific_force[2] - p.g as f32).abs() < 1e-4,
        "{last:?}"
    );
}

#[test]
fn a_gyro_bias_is_learned_and_the_attitude_held() {
    let (p, plant, x, u, mut e) = hover();
    let (mut imu, pose, tel) = samples(&plant, &p, &x, &u);
    let bias = [0.01, -0.007, 0.005];
    for (g, b) in imu.gyro.iter_mut().zip(bias) {
        *g += b;
    }
    let mut last = e.last;
    for k in 0..120_000 {
        last = e.step(&imu, (k % 10 == 0).then_some(&pose), &tel).unwrap();
    }
    // After 120 s at ki = 1 1/s^2 with kp = 3 1/s (a bias loop of about 3 s, run forty times
    // over): the bias to 2 %, the attitude to 0.1 mrad.
    for (i, b) in bias.iter().enumerate() {
        assert!((last.gyro_bias[i] - b).abs() < 0.02 * 0.01, "{last:?}");
        assert!(last.euler[i].abs() < 1e-4, "{last:?}");
        assert!(last.rates[i].abs() < 2e-4, "{last:?}");
    }
}

#[test]
fn a_delayed_fix_of_a_moving_vehicle_gives_the_present_position() {
    // At 1 m/s along x with no acceleration; the fix is 10 ticks (10 ms) old, 1 cm behind.
    let (p, plant, x0, u, _) = hover();
    let cfg = Config::mocap(DT, p.g as f32, rotor(&p));
    let d = p.derived();
    let mut x = x0;
    x.velocity = P3::new(1.0, 0.0, 0.0);
    let start = Start {
        position: f3(&x.position),
        velocity: f3(&x.velocity),
        euler: [0.0; 3],
        motor: [d.hover_we as f32; 4],
    };
    let mut e: Estimator<D> = Estimator::new(cfg, &start).unwrap();
    let (imu, _, tel) = samples(&plant, &p, &x0, &u);
    for k in 0..3000u32 {
        // Step k estimates the instant t = k dt; its fix describes the instant 10 ms before.
        let t = f64::from(k) * 1e-3;
        let seen = t - 0.01;
        let fix = PoseFix {
            position: [
                (x0.position[0] + seen) as f32,
                x0.position[1] as f32,
                x0.position[2] as f32,
            ],
            euler: [0.0; 3],
        };
        let last = e.step(&imu, (k % 10 == 9).then_some(&fix), &tel).unwrap();
        if k == 2999 {
            let now = (x0.position[0] + t) as f32;
            // The present, not the fix: within 1 mm (the fix itself is 10 mm behind).
            assert!(
                (last.position[0] - now).abs() < 1e-3,
                "{} vs {now}",
                last.position[0]
            );
            assert!((last.velocity[0] - 1.0).abs() < 0.01, "{last:?}");
        }
    }
}

#[test]
fn bad_samples_are_refused_and_change_nothing() {
    let (p, plant, x, u, mut e) = hover();
    let (imu, pose, tel) = samples(&plant, &p, &x, &u);
    e.step(&imu, Some(&pose), &tel).unwrap();
    let before = *e.last();
    let mut bad = imu;
    bad.gyro[1] = f32::NAN;
    assert_eq!(
        e.step(&bad, None, &tel),
        Err(EstimateError::NonFinite(Input::Gyro))
    );
    bad = imu;
    bad.accel[0] = 200.0;
    assert_eq!(
        e.step(&bad, None, &tel),
        Err(EstimateError::OutOfRange(Input::Accel))
    );
    let mut far = pose;
    far.position[2] = f32::INFINITY;
    assert_eq!(
        e.step(&imu, Some(&far), &tel),
        Err(EstimateError::NonFinite(Input::Pose))
    );
    assert_eq!(
        e.step(&imu, None, &[0.0, -2e4, 0.0, 0.0]),
        Err(EstimateError::OutOfRange(Input::Telemetry))
    );
    assert_eq!(*e.last(), before);
    // And the next good step is the one that would have come.
    let mut twin = e;
    assert_eq!(e.step(&imu, None, &tel), twin.step(&imu, None, &tel));
}

#[test]
fn configurations_out_of_range_are_refused() {
    let p = Params::consistent();
    let good = Config::mocap(DT, p.g as f32, rotor(&p));
    let s = Start::default();
    assert!(Estimator::<D>::new(good, &s).is_ok());
    let delay = Config {
        pose_delay_ticks: D,
        ..good
    };
    assert_eq!(
        Estimator::<D>::new(delay, &s).unwrap_err().field,
        "pose_delay_ticks"
    );
    let nyquist = Config {
        gyro_cutoff_hz: 600.0,
        ..good
    };
    assert_eq!(
        Estimator::<D>::new(nyquist, &s).unwrap_err().field,
        "gyro_cutoff_hz"
    );
    let kp = Config {
        kp: f32::NAN,
        ..good
    };
    assert_eq!(Estimator::<D>::new(kp, &s).unwrap_err().field, "kp");
}

#[test]
fn size_of_the_estimator() {
    let n = core::mem::size_of::<Estimator<D>>();
    std::println!("size_of::<Estimator<{D}>>() = {n} bytes");
    assert!(n <= 2048, "{n}");
}

#[test]
fn an_accelerometer_bias_is_learned_and_leaves_no_position_error() {
    let (p, plant, x, u, mut e) = hover();
    let (mut imu, pose, tel) = samples(&plant, &p, &x, &u);
    // Level and heading zero: body axes are earth axes, so the earth-frame bias the filter
    // learns is the body-frame bias added here.
    let bias = [0.05, -0.08, 0.1];
    for (a, b) in imu.accel.iter_mut().zip(bias) {
        *a += b;
    }
    let mut last = e.last;
    for k in 0..60_000 {
        last = e.step(&imu, (k % 10 == 0).then_some(&pose), &tel).unwrap();
    }
    // After 60 s (the bias state's own time constant with these noise figures is a few
    // seconds): the bias to 2 %, the position to 0.1 mm, the velocity to 0.1 mm/s.
    for (i, b) in bias.iter().enumerate() {
        assert!((last.accel_bias[i] - b).abs() < 0.02 * 0.1, "{last:?}");
        assert!(
            (last.position[i] - pose.position[i]).abs() < 1e-4,
            "{last:?}"
        );
        assert!(last.velocity[i].abs() < 1e-4, "{last:?}");
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(10_000))]

    /// Any sample, NaN, infinities and huge values included: never a panic; a refused one
    /// leaves the estimate as it was; an accepted one gives a finite estimate.
    #[test]
    fn any_sample_is_refused_or_estimated(
        g in proptest::array::uniform3(proptest::num::f32::ANY),
        a in proptest::array::uniform3(proptest::num::f32::ANY),
        t in proptest::array::uniform4(proptest::num::f32::ANY),
        pos in proptest::array::uniform3(proptest::num::f32::ANY),
        fix in proptest::bool::ANY,
    ) {
        let (p, plant, x, u, mut e) = hover();
        let twin = e;
        let (good_imu, good_pose, good_tel) = samples(&plant, &p, &x, &u);
        let imu = ImuSample { gyro: g, accel: a };
        let pose = PoseFix { position: pos, euler: [0.0; 3] };
        match e.step(&imu, fix.then_some(&pose), &t) {
            Ok(est) => {
                let all = est.position.iter().chain(&est.velocity).chain(&est.euler)
                    .chain(&est.rates).chain(&est.prop).chain(&est.motor);
                for v in all {
                    proptest::prop_assert!(v.is_finite(), "{est:?}");
                }
            }
            Err(_) => {
                // Nothing changed: the refused estimator and an untouched copy answer the
                // next valid sample alike.
                let mut twin = twin;
                let next = e.step(&good_imu, Some(&good_pose), &good_tel).unwrap();
                let same = twin.step(&good_imu, Some(&good_pose), &good_tel).unwrap();
                proptest::prop_assert_eq!(next, same);
            }
        }
    }
}

/// Hover on ideal samples of a vehicle whose thrust factor is `scale` times the nominal one
/// (the nominal `b / m` is the consistent model's): the factor identified after `ticks`.
fn identified_after(scale: f32, ticks: usize) -> Estimate {
    let (p, plant, x, u, _) = hover();
    let mut cfg = Config::mocap(DT, p.g as f32, rotor(&p));
    cfg.thrust_per_square = (p.b / p.m) as f32;
    let start = Start {
        position: f3(&x.position),
        velocity: [0.0; 3],
        euler: [0.0; 3],
        motor: [p.derived().hover_we as f32; 4],
    };
    let mut e = Estimator::<D>::new(cfg, &start).unwrap();
    let (mut imu, pose, tel) = samples(&plant, &p, &x, &u);
    // The vehicle's thrust is `scale` times what the model predicts from these rotor speeds.
    imu.accel[2] *= scale;
    let mut last = e.last;
    for k in 0..ticks {
        last = e.step(&imu, (k % 10 == 0).then_some(&pose), &tel).unwrap();
    }
    last
}

#[test]
fn the_thrust_factor_is_identified_within_a_few_seconds() {
    // Off by 15 % either way: within 1 % after 5 s (time constant 2 s, started at 30 % sigma).
    for scale in [0.85f32, 1.15] {
        let f = identified_after(scale, 5000).thrust_factor;
        assert!((f / scale - 1.0).abs() < 0.01, "{scale}: {f}");
    }
    // An exact model stays exact.
    let f = identified_after(1.0, 5000).thrust_factor;
    assert!((f - 1.0).abs() < 1e-4, "{f}");
}

#[test]
fn the_thrust_factor_stays_bounded_and_is_off_unless_asked() {
    let f = identified_after(3.0, 5000).thrust_factor;
    assert_eq!(f, 1.0 + thrust::BOUND);
    let f = identified_after(0.1, 5000).thrust_factor;
    assert_eq!(f, 1.0 - thrust::BOUND);
    // `Config::mocap` leaves the identification off: the factor reads 1.
    let (p, plant, x, u, mut e) = hover();
    let (mut imu, _, tel) = samples(&plant, &p, &x, &u);
    imu.accel[2] *= 1.2;
    let last = (0..1000).fold(e.last, |_, _| e.step(&imu, None, &tel).unwrap());
    assert_eq!(last.thrust_factor, 1.0);
}

#[test]
fn the_ground_teaches_the_thrust_factor_nothing() {
    // Motors stopped, the accelerometer reading the ground's reaction: no update.
    let (p, plant, x, u, _) = hover();
    let mut cfg = Config::mocap(DT, p.g as f32, rotor(&p));
    cfg.thrust_per_square = (p.b / p.m) as f32;
    let start = Start {
        position: f3(&x.position),
        ..Start::default()
    };
    let mut e = Estimator::<D>::new(cfg, &start).unwrap();
    let (imu, _, _) = samples(&plant, &p, &x, &u);
    let last = (0..2000).fold(e.last, |_, _| e.step(&imu, None, &[0.0; 4]).unwrap());
    assert_eq!(last.thrust_factor, 1.0);
}

/// Uniform noise in `[-a, a]` from a fixed xorshift sequence (standard deviation `a / sqrt 3`).
struct Noise(u64);

impl Noise {
    fn next(&mut self, a: f32) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        let u = (self.0 >> 40) as f32 / (1u64 << 24) as f32;
        a * (2.0 * u - 1.0)
    }
}

/// RMS of the roll and pitch of the estimate and of the attitude filter alone over 20 s of
/// hover after 5 s, with the pose's attitude noisy (5 mrad per axis) and every other sample
/// ideal, plus position noise of `sigma_p` m.
fn tilt_errors(sigma_p: f32, accel_noise: f32) -> (f32, f32) {
    let (p, plant, x, u, e0) = hover();
    let mut cfg = e0.cfg;
    cfg.accel_noise = accel_noise;
    cfg.position_noise = sigma_p.max(1e-4);
    let start = Start {
        position: e0.last.position,
        velocity: [0.0; 3],
        euler: [0.0; 3],
        motor: e0.last.motor,
    };
    let mut e = Estimator::<D>::new(cfg, &start).unwrap();
    let (imu, pose, tel) = samples(&plant, &p, &x, &u);
    let mut n = Noise(0x2545_F491_4F6C_DD1D);
    let a = 0.005 * 3f32.sqrt();
    let (mut fused, mut alone, mut count) = (0.0, 0.0, 0);
    for k in 0..25_000 {
        let fix = (k % 10 == 0).then(|| PoseFix {
            position: pose.position.map(|v| v + n.next(sigma_p * 3f32.sqrt())),
            euler: [n.next(a), n.next(a), n.next(a)],
        });
        let est = e.step(&imu, fix.as_ref(), &tel).unwrap();
        if k >= 5_000 {
            let (r, pt, _) = e.att.output(e.cfg.spread_ticks).euler_angles();
            fused += est.euler[0].powi(2) + est.euler[1].powi(2);
            alone += r * r + pt * pt;
            count += 2;
        }
    }
    ((fused / count as f32).sqrt(), (alone / count as f32).sqrt())
}

#[test]
fn the_position_fixes_take_part_of_the_pose_attitude_noise_out_of_the_tilt() {
    // The position fixes know the tilt better than the pose's attitude below about 0.35 Hz;
    // the accelerometer bias, which walks, takes part of what they tell. Measured (a fixed
    // noise sequence, so the figures are exact): 0.44 against 0.63 mrad with exact position
    // fixes and an accelerometer modelled nearly exact (0.01 m/s^2), 0.51 against 0.63 mrad
    // with the `mocap` position noise of 1 cm and the accelerometer noise the harness's
    // `mocap` profile tells the filter (0.15 m/s^2). The bounds keep most of each gain.
    for (sigma_p, accel_noise, most) in [(0.0, 0.01, 0.75), (0.01, 0.15, 0.9)] {
        let (fused, alone) = tilt_errors(sigma_p, accel_noise);
        assert!(alone > 5e-4 && fused < most * alone, "{fused} vs {alone}");
    }
}

/// A vehicle whose propellers have `k_scale` times the nominal drag factor, its motors stepped
/// by 10 % about hover every second (the collective changes a position loop asks for), read by an
/// ideal accelerometer: the drag and thrust factors identified after `ticks`, with the drag
/// identification on when `drag`.
fn drag_identified_after(k_scale: f32, ticks: usize, drag: bool) -> Estimate {
    drag_identified_through(&[(k_scale, ticks)], drag)[0]
}

/// [`drag_identified_after`] on a vehicle whose drag factor is each `(k_scale, ticks)` of
/// `phases` in turn (the propellers changed in flight): the estimate at the end of each phase.
fn drag_identified_through(phases: &[(f32, usize)], drag: bool) -> Vec<Estimate> {
    let p = Params::consistent();
    let d = p.derived();
    let nominal = rotor(&p);
    let truth_of = |k_scale: f32| RotorModel {
        k: nominal.k * k_scale,
        ..nominal
    };
    let truth = truth_of(phases[0].0);
    let mut cfg = Config::mocap(DT, p.g as f32, nominal);
    cfg.thrust_per_square = (p.b / p.m) as f32;
    cfg.drag_identification = drag;
    // The motor speed that holds the hover propeller speed against the true drag: the
    // vehicle starts in hover, as the accelerometer's low-pass does.
    let wh = d.hover_w as f32;
    let we0 = libm::sqrtf((truth.k * wh * wh + truth.c * wh) * truth.eta / (truth.n * truth.r));
    let start = Start {
        position: [0.0, 0.0, 1.0],
        motor: [we0; 4],
        ..Start::default()
    };
    let mut e = Estimator::<D>::new(cfg, &start).unwrap();
    let mut w = truth.steady(we0);
    let mut k = 0usize;
    let mut ends = Vec::new();
    for &(k_scale, ticks) in phases {
        let truth = truth_of(k_scale);
        let mut last = e.last;
        for _ in 0..ticks {
            let t = k as f32 * DT;
            // Steps of +-10 % every second.
            let we = we0 * if (t as u32) % 2 == 0 { 1.1 } else { 0.9 };
            let imu = ImuSample {
                gyro: [0.0; 3],
                accel: [0.0, 0.0, cfg.thrust_per_square * 4.0 * w * w],
            };
            last = e.step(&imu, None, &[we; 4]).unwrap();
            w = truth.step(w, we, DT);
            k += 1;
        }
        ends.push(last);
    }
    ends
}

#[test]
fn the_drag_factor_is_identified_from_the_propellers_transients() {
    // 15 % off either way, and exact: within 4 % after 5 s, and the thrust factor too.
    // Measured: +2.7, +1.7 and -0.9 % for 0.85, 1 and 1.15 (the thrust factor +2.6, +1.7,
    // -0.9 %). The common +1.7 % is the telemetry's 150 Hz low-pass: the estimate's torque
    // lags the motor's by about 1.5 ms, which a faster propeller makes up for.
    for scale in [0.85f32, 1.0, 1.15] {
        let e = drag_identified_after(scale, 5000, true);
        assert!((e.drag_factor / scale - 1.0).abs() < 0.04, "{scale}: {e:?}");
        assert!((e.thrust_factor - 1.0).abs() < 0.04, "{scale}: {e:?}");
    }
    // Without it, the drag factor reads 1 and the thrust factor takes the steady error of the
    // propeller estimate: the hover propeller speed against the one the nominal drag gives.
    let e = drag_identified_after(1.15, 5000, false);
    assert_eq!(e.drag_factor, 1.0);
    assert!((e.thrust_factor - 1.0).abs() > 0.05, "{e:?}");
}

/// The bounds on what the identification may believe, by what they do: a drag 30 % above the
/// model's, inside them, is mostly found in 5 s (measured 1.21: the thrust factor takes 7 % of
/// it meanwhile, 0.93), and propellers three times as draggy as the model are not followed:
/// the thrust factor reaches its bound (0.6) first, after which the transients teach nothing
/// of the drag factor, held at 1.32 (its own bound is 1.4), above what 1.3 gives, with a
/// finite estimate and positive propeller speeds. Bounded at 10 % of 1.3, and at half the way
/// from 1.3 to 3.
#[test]
fn the_drag_factor_is_found_near_its_bound_and_not_followed_beyond() {
    let near_edge = drag_identified_after(1.3, 5000, true);
    assert!(
        (near_edge.drag_factor / 1.3 - 1.0).abs() < 0.1,
        "{near_edge:?}"
    );
    let beyond = drag_identified_after(3.0, 5000, true);
    assert!(
        beyond.prop.iter().all(|w| w.is_finite() && *w > 0.0),
        "{beyond:?}"
    );
    assert!(beyond.drag_factor > near_edge.drag_factor, "{beyond:?}");
    assert!(beyond.drag_factor < 2.15, "not followed to 3: {beyond:?}");
}

/// The motor-speed margin is four standard deviations of the telemetry error that the
/// estimate keeps. Telemetry of the hover speed with seeded normal noise of 1 rad/s, quantized
/// to 1.5 rad/s (the harness's `mocap` figures), through the estimator: over 100 000 ticks the
/// estimate's motor speeds lie from the truth by a standard deviation within 2 % of a quarter
/// of the margin (seeds 1, 2, 3 and 7 gave 0.998 to 1.002 of it). The ticks are correlated
/// over the low-pass's few-tick memory, so the sample's own standard error is near 0.3 %;
/// the quantization's error is uniform only on average over the noise, which is what the rest
/// of the 2 % leaves room for.
#[test]
fn the_motor_speed_margin_is_four_deviations_of_the_estimate() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let (p, plant, x, u, mut e) = hover();
    let (imu, pose, tel) = samples(&plant, &p, &x, &u);
    let cfg = Config::mocap(DT, p.g as f32, rotor(&p));
    let (noise, step) = (1.0f32, 1.5f32);
    let margin = cfg.motor_speed_margin(noise, step).unwrap();
    // By hand: sqrt(1 + 1.5^2 / 12) = 1.0897 rad/s before the filter; a second-order
    // Butterworth at 150 Hz of 1 kHz keeps about 0.56 of white noise (its noise bandwidth,
    // near 1.1 times the cutoff, over the Nyquist rate, square-rooted): 2.44 rad/s.
    assert!(margin > 2.3 && margin < 2.6, "{margin}");
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
    let normal = Normal::new(0.0f32, noise).unwrap();
    let (mut sum, mut sq, mut n) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..101_000 {
        let reading = tel.map(|w| ((w + normal.sample(&mut rng)) / step).round() * step);
        let last = e
            .step(&imu, (k % 10 == 0).then_some(&pose), &reading)
            .unwrap();
        if k >= 1000 {
            for (m, w) in last.motor.iter().zip(tel) {
                let d = f64::from(m - w);
                sum += d;
                sq += d * d;
                n += 1.0;
            }
        }
    }
    let sd = (sq / n - (sum / n).powi(2)).sqrt();
    let expect = f64::from(margin / MOTOR_SPEED_MARGIN_SIGMAS);
    assert!((sd / expect - 1.0).abs() < 0.02, "{sd} against {expect}");
}

/// A figure that is negative or not finite is refused by name.
#[test]
fn the_motor_speed_margin_refuses_bad_figures() {
    let p = Params::consistent();
    let cfg = Config::mocap(DT, p.g as f32, rotor(&p));
    assert_eq!(cfg.motor_speed_margin(0.0, 0.0), Ok(0.0));
    for (noise, step, field) in [
        (-1.0, 0.0, "telemetry noise"),
        (f32::NAN, 0.0, "telemetry noise"),
        (1.0, f32::INFINITY, "telemetry step"),
    ] {
        assert_eq!(
            cfg.motor_speed_margin(noise, step),
            Err(ConfigError { field }),
            "{noise} {step}"
        );
    }
    let mut slow = cfg;
    slow.telemetry_cutoff_hz = 600.0;
    assert_eq!(
        slow.motor_speed_margin(1.0, 0.0),
        Err(ConfigError {
            field: "telemetry_cutoff_hz"
        })
    );
}

/// Propellers changed in flight for ones 15 % draggier (docs/ERRATA.md, "A propeller change in
/// flight is taken by the thrust factor first"): at the same motor speeds the propellers slow
/// and the thrust drops, which the accelerometer sees at once and the thrust factor (time
/// constant 2 s) takes, while the drag factor, from the transients, follows slowly. Measured
/// 5 s after the change: drag factor 0.968, thrust factor 0.851 (the truth 1.15 and 1); 40 s
/// after a start three times too draggy, the drag factor 1.054 and the thrust factor 0.918.
/// Each within 0.02 of its figure.
#[test]
fn a_propeller_change_in_flight_is_taken_by_the_thrust_factor_first() {
    let ends = drag_identified_through(&[(1.0, 5000), (1.15, 5000)], true);
    let e = ends[1];
    assert!((e.drag_factor - 0.968).abs() < 0.02, "{e:?}");
    assert!((e.thrust_factor - 0.851).abs() < 0.02, "{e:?}");
    let e = drag_identified_through(&[(3.0, 5000), (1.15, 40_000)], true)[1];
    assert!((e.drag_factor - 1.054).abs() < 0.02, "{e:?}");
    assert!((e.thrust_factor - 0.918).abs() < 0.02, "{e:?}");
}

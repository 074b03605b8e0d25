//! Physics checks of the plant against its own equations and the derived limits.

use nalgebra::{Vector3, Vector4};
use plant::{esc, Disturbance, Infeasible, NoDisturbance, PaperDisturbances, Params, Plant, State};

fn hover_state(p: &Params) -> State {
    let d = p.derived();
    State::at_rest(Vector3::new(1.0, 0.0, 3.0), d.hover_w, d.hover_we)
}

/// A small deterministic generator (xorshift64*) for random states in plain tests.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (v >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn random_state(rng: &mut Rng) -> State {
    let mut a = [0.0; 20];
    for v in a.iter_mut().take(6) {
        *v = rng.range(-20.0, 20.0);
    }
    for v in a.iter_mut().skip(6).take(2) {
        *v = rng.range(-1.4, 1.4);
    }
    a[8] = rng.range(-3.0, 3.0);
    for v in a.iter_mut().skip(9).take(3) {
        *v = rng.range(-10.0, 10.0);
    }
    for v in a.iter_mut().skip(12) {
        *v = rng.range(0.0, 400.0);
    }
    State::from_array(&a)
}

#[test]
fn consistent_derived_limits_match_the_errata() {
    let d = Params::consistent().derived();
    // ERRATA.md: thrust/weight 1.94, hover w 225.6, w_e 227.4, 8.51 V applied; full voltage
    // 13.8 V gives about 368.3 rad/s; 3000 rpm at 11.77 V.
    assert!(
        (d.thrust_to_weight - 1.94).abs() < 0.01,
        "{}",
        d.thrust_to_weight
    );
    assert!((d.hover_w - 225.63).abs() < 0.01, "{}", d.hover_w);
    assert!((d.hover_we - 227.43).abs() < 0.01, "{}", d.hover_we);
    assert!((d.hover_voltage - 8.51).abs() < 0.01, "{}", d.hover_voltage);
    assert!(
        (d.we_at_full_voltage - 368.3).abs() < 0.5,
        "{}",
        d.we_at_full_voltage
    );
    assert!(
        (d.voltage_at_we_max - 11.77).abs() < 0.01,
        "{}",
        d.voltage_at_we_max
    );
    assert!((d.hover_nominal_voltage - d.hover_voltage - 0.2).abs() < 1e-12);
    // With n = eta (k + c / w^m) and r = 1 the propeller sits at w^m when the motor does.
    let p = Params::consistent();
    assert!((p.prop_steady_speed(p.we_max) - p.w_max).abs() < 1e-9 * p.w_max);
    // G5 with the inertia: 349.4 rad/s^2 per volt.
    assert!((p.g5() - 349.4).abs() < 0.05, "{}", p.g5());
}

#[test]
fn hover_point_is_an_equilibrium() {
    let p = Params::consistent();
    let plant = Plant::new(p, NoDisturbance);
    let d = p.derived();
    let x = hover_state(&p);
    let u = Vector4::repeat(d.hover_voltage);
    let dx = plant.derivative(0.0, &x, &u);
    // Scales: g for the acceleration; the load torque / I_r for the propellers; G5 u for the
    // motors. The kinematic rows are exactly zero at rest.
    let acc_scale = p.g;
    let prop_scale = p.prop_drag(d.hover_w) / p.ir;
    let motor_scale = p.g5() * d.hover_voltage;
    assert_eq!(dx.position, Vector3::zeros());
    assert_eq!(dx.euler, Vector3::zeros());
    assert_eq!(dx.rates, Vector3::zeros());
    assert!(dx.velocity.amax() < 1e-9 * acc_scale, "{:?}", dx.velocity);
    assert!(dx.prop.amax() < 1e-9 * prop_scale, "{:?}", dx.prop);
    assert!(dx.motor.amax() < 1e-9 * motor_scale, "{:?}", dx.motor);
}

#[test]
fn full_voltage_steady_state_matches_the_derived_limits() {
    let p = Params::consistent();
    let plant = Plant::new(p, NoDisturbance);
    let d = p.derived();
    let u = Vector4::repeat(p.applied_voltage_max());
    // Slowest actuator mode: the propeller, (2 k w + c) / I_r ~ 9.4 1/s; 12 s is > 100 time
    // constants, so the transient is far below the 1e-6 tolerance.
    let mut x = State::at_rest(Vector3::zeros(), 0.0, 0.0);
    for i in 0..1200 {
        x = plant.step(f64::from(i) * 0.01, &x, &u, 0.01, 4);
    }
    for i in 0..4 {
        let rel_we = (x.motor[i] - d.we_at_full_voltage).abs() / d.we_at_full_voltage;
        let rel_w = (x.prop[i] - d.w_at_full_voltage).abs() / d.w_at_full_voltage;
        assert!(
            rel_we < 1e-6,
            "motor {} vs {}",
            x.motor[i],
            d.we_at_full_voltage
        );
        assert!(
            rel_w < 1e-6,
            "prop {} vs {}",
            x.prop[i],
            d.w_at_full_voltage
        );
    }
}

/// Max-norm distance between two states, each block scaled by a typical magnitude.
fn dist(a: &State, b: &State) -> f64 {
    let (a, b) = (a.to_array(), b.to_array());
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn rk4_is_fourth_order() {
    let p = Params::consistent();
    let plant = Plant::new(p, PaperDisturbances::FULL);
    let d = p.derived();
    // A busy state: tilted, rotating, moving, actuators off hover, unequal voltages.
    let mut x0 = hover_state(&p);
    x0.velocity = Vector3::new(1.0, -0.5, 0.3);
    x0.euler = Vector3::new(0.2, -0.1, 0.4);
    x0.rates = Vector3::new(0.5, -0.3, 0.2);
    x0.prop += Vector4::new(10.0, -5.0, 3.0, -8.0);
    let u = Vector4::new(d.hover_voltage + 1.0, d.hover_voltage - 0.5, 9.0, 8.0);
    let fly = |n: u32| {
        let mut x = x0;
        let h = 1.0 / f64::from(n);
        for i in 0..n {
            x = plant.rk4(f64::from(i) * h, &x, &u, h);
        }
        x
    };
    // d4 = 100 sin^2(w) cos(w) turns once per 2 pi rad/s of propeller speed, so it varies
    // in time at up to ~50 Hz here: steps of 2.5 ms and 1.25 ms are in RK4's asymptotic
    // range, 20 ms is not. The reference uses a step 16 times finer still.
    let reference = fly(12800);
    let e1 = dist(&fly(400), &reference);
    let e2 = dist(&fly(800), &reference);
    let ratio = e1 / e2;
    // Fourth order: 2^4 = 16; the stated band 14..18 allows the next-order term.
    println!("RK4 error ratio {ratio} ({e1} / {e2})");
    assert!(
        (14.0..=18.0).contains(&ratio),
        "error ratio {ratio} ({e1} / {e2})"
    );
}

#[test]
fn equal_speeds_give_no_torque_and_pure_yaw_no_roll_or_pitch() {
    let plant = Plant::new(Params::consistent(), NoDisturbance);
    for w in [0.0, 100.0, 225.63, 314.0] {
        assert_eq!(plant.torques(&Vector4::repeat(w)), Vector3::zeros());
    }
    // w1 = w3, w2 = w4: the diagonal pairs differ, so only yaw.
    let t = plant.torques(&Vector4::new(200.0, 250.0, 200.0, 250.0));
    assert_eq!(t[0], 0.0);
    assert_eq!(t[1], 0.0);
    let p = Params::consistent();
    let expect = p.k * 2.0 * (250.0f64.powi(2) - 200.0f64.powi(2));
    assert!((t[2] - expect).abs() < 1e-12 * expect.abs());
}

#[test]
fn esc_dead_zone_and_saturation_match_18_19() {
    let (u0, um) = (0.2, 14.0);
    let eps = 1e-9;
    let f = |v| esc::applied_voltage(v, u0, um);
    // Below and at the dead zone: nothing.
    for v in [-100.0, -u0 - eps, -u0, -0.1, 0.0, 0.1, u0] {
        assert_eq!(f(v), 0.0, "v = {v}");
    }
    // Just past the lower corner: linear with unit slope, offset by u0.
    assert!((f(u0 + eps) - eps).abs() < 1e-15);
    assert!((f(5.0) - 4.8).abs() < 1e-15);
    // Around the upper corner.
    assert!((f(um - eps) - (um - u0 - eps)).abs() < 1e-12);
    assert_eq!(f(um), um - u0);
    assert_eq!(f(um + eps), um - u0);
    assert_eq!(f(1e6), um - u0);
    // The dead zone alone, (19).
    assert_eq!(esc::dead_zone(-0.5, u0), -0.3);
    assert_eq!(esc::dead_zone(0.15, u0), 0.0);
}

#[test]
fn each_disturbance_equals_its_section_vi_formula() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for _ in 0..1000 {
        let x = random_state(&mut rng);
        let scale = [
            rng.range(0.0, 2.0),
            rng.range(0.0, 2.0),
            rng.range(0.0, 2.0),
            rng.range(0.0, 2.0),
            rng.range(0.0, 2.0),
        ];
        // Half the draws at the paper's zero phases, half at random ones.
        let phase: [f64; 5] = if rng.next() < 0.5 {
            [0.0; 5]
        } else {
            core::array::from_fn(|_| rng.range(-3.2, 3.2))
        };
        let [f1, f2, f3, f4, f5] = phase;
        let paper = PaperDisturbances { scale, phase };
        let d = paper.eval(0.0, &x);
        // What the accelerometer path evaluates alone is the same d1, bit for bit; with every
        // other scale off as well.
        assert_eq!(paper.d1(0.0, &x), d.d1);
        let only_d1 = PaperDisturbances {
            scale: [scale[0], 0.0, 0.0, 0.0, 0.0],
            phase,
        };
        assert_eq!(only_d1.eval(0.0, &x).d1, d.d1);
        let s = x.position.dot(&x.velocity);
        let d1 = Vector3::new(
            (0.01 * s + f1).sin(),
            (0.02 * s + f1).cos(),
            (0.05 * s + f1).sin() * (0.03 * s + f1).cos(),
        ) * 5.0
            * scale[0];
        let d2 = x.euler.map(|v| 5.0 * (v + f2).sin() * (v + f2).cos()) * scale[1];
        let d3 = x.rates.map(|v| 5.0 * (v + f3).sin() * (v + f3).cos()) * scale[2];
        let d4 = x
            .prop
            .map(|v| 100.0 * (v + f4).sin().powi(2) * (v + f4).cos())
            * scale[3];
        let d5 = x.motor.map(|v| 100.0 * (0.01 * v + f5).cos()) * scale[4];
        // Absolute 1e-12 of amplitudes up to 200: the formulas differ only by round-off
        // (2.5 sin 2x against 5 sin x cos x).
        assert!((d.d1 - d1).amax() < 1e-12);
        assert!((d.d2 - d2).amax() < 1e-12);
        assert!((d.d3 - d3).amax() < 1e-12);
        assert!((d.d4 - d4).amax() < 1e-10);
        assert!((d.d5 - d5).amax() < 1e-10);
    }
    assert_eq!(
        PaperDisturbances::OFF.eval(0.0, &random_state(&mut rng)),
        Default::default()
    );
}

#[test]
fn paper_literal_is_infeasible_for_lack_of_thrust() {
    let p = Params::paper_literal();
    let f = p.feasibility([1.0; 5]);
    assert!(!f.is_feasible());
    assert!(f
        .reasons()
        .any(|r| matches!(r, Infeasible::CannotHover { .. })));
    let d = p.derived();
    // ERRATA.md: 0.296 N against 6.374 N; the motor reaches 2.34 rad/s; hover ~7900 V.
    assert!((d.thrust_max - 0.296).abs() < 1e-3);
    assert!(
        (d.we_at_full_voltage - 2.34).abs() < 0.01,
        "{}",
        d.we_at_full_voltage
    );
    assert!((d.hover_w - 1458.0).abs() < 1.0);
    assert!(
        d.hover_voltage > 7800.0 && d.hover_voltage < 8000.0,
        "{}",
        d.hover_voltage
    );
}

#[test]
fn consistent_is_feasible_with_every_disturbance() {
    let p = Params::consistent();
    let f = p.feasibility([1.0; 5]);
    assert!(f.is_feasible(), "{:?}", f.reasons().collect::<Vec<_>>());
    // d4 with the printed I_r = 1e-3 exceeds the propeller margin (ERRATA.md).
    let mut q = p;
    q.ir = 1e-3;
    assert!(q
        .feasibility([1.0; 5])
        .reasons()
        .any(|r| matches!(r, Infeasible::Disturbance { index: 4, .. })));
}

#[test]
fn state_round_trips_through_its_array() {
    let mut rng = Rng(7);
    let x = random_state(&mut rng);
    assert_eq!(State::from_array(&x.to_array()), x);
    println!(
        "size_of::<plant::State>() = {}",
        core::mem::size_of::<State>()
    );
    assert_eq!(core::mem::size_of::<State>(), 20 * 8);
}

#[test]
fn rotor_drag_is_the_hummingbirds_per_unit_mass_at_this_vehicles_hover() {
    let p = Params::consistent();
    let d = p.derived();
    let per_mass = 4.0 * p.rotor_drag * d.hover_w / p.m;
    // ROTOR_DRAG is rounded to three figures: 0.2 % of the Hummingbird's 0.447 1/s.
    assert!(
        (per_mass / plant::HUMMINGBIRD_DRAG_PER_MASS - 1.0).abs() < 2e-3,
        "{per_mass} against {}",
        plant::HUMMINGBIRD_DRAG_PER_MASS
    );
}

#[test]
fn a_wind_pushes_a_level_hover_by_rotor_and_frame_drag() {
    let p = Params::consistent();
    let mut plant = Plant::new(p, NoDisturbance);
    let x = hover_state(&p);
    let d = p.derived();
    let u = Vector4::repeat(d.hover_voltage);
    let still = plant.derivative(0.0, &x, &u);
    // No wind, and a calm air model on a vehicle at rest: the same derivative.
    plant.set_wind(Some(Vector3::zeros()));
    assert_eq!(plant.derivative(0.0, &x, &u), still);
    // 5 m/s along y: rotor drag 4 k_d w_h 5 / m, frame drag c_Dy 25 / m, the paper's D_y 25
    // / m, all along +y; nothing vertical on a level vehicle.
    plant.set_wind(Some(Vector3::new(0.0, 5.0, 0.0)));
    let windy = plant.derivative(0.0, &x, &u);
    let expect = (4.0 * p.rotor_drag * d.hover_w * 5.0 + (p.body_drag[1] + p.dy) * 25.0) / p.m;
    let a = windy.velocity - still.velocity;
    assert!((a[1] - expect).abs() < 1e-12, "{} against {expect}", a[1]);
    assert!(a[0].abs() < 1e-12 && a[2].abs() < 1e-12, "{a:?}");
    // 2.23 m/s^2 of rotor drag and 0.23 of the frame's.
    assert!((expect - 2.465).abs() < 0.001, "{expect}");
    // The accelerometer feels it: the specific force's y is the same push.
    let f = plant.specific_force(0.0, &x);
    assert!((f[1] - expect).abs() < 1e-12, "{f:?}");
    // Moving with the air is still air.
    let mut drift = x;
    drift.velocity = Vector3::new(0.0, 5.0, 0.0);
    let with_air = plant.derivative(0.0, &drift, &u);
    assert!((with_air.velocity - still.velocity).norm() < 1e-12);
}

#[test]
fn rotor_drag_acts_in_the_rotor_plane_only() {
    let p = Params::consistent();
    let mut plant = Plant::new(p, NoDisturbance);
    let x = hover_state(&p);
    // A downdraft on a level vehicle: frame drag along body z only, downwards, no rotor drag.
    plant.set_wind(Some(Vector3::new(0.0, 0.0, -3.0)));
    let f = plant.air_force(&x);
    let expect = -p.body_drag[2] * 9.0 / p.m;
    assert!(
        (f[2] - expect).abs() < 1e-12 && f[0] == 0.0 && f[1] == 0.0,
        "{f:?}"
    );
}

#[test]
fn a_damaged_propeller_and_an_offset_centre_of_mass_push_as_their_formulas() {
    let p = Params::consistent();
    let mut plant = Plant::new(p, NoDisturbance);
    let w = Vector4::repeat(p.derived().hover_w);
    let t = plant.thrust(&w);
    plant.set_prop_factor(0, 0.8);
    assert!((plant.thrust(&w) - 0.95 * t).abs() < 1e-12);
    // Rotor 0 (front, +x) is weaker: pitch torque -l b (0.8 - 1) w^2 > 0 ... (13): tau_y =
    // l b (-sq0 + sq2).
    let tau = plant.torques(&w);
    let sq = w[0] * w[0];
    assert!((tau[1] - p.l * p.b * 0.2 * sq).abs() < 1e-12, "{tau:?}");
    assert!((tau[2] - p.k * 0.2 * sq).abs() < 1e-12, "{tau:?}");
    plant.set_prop_factor(0, 1.0);
    plant.set_com_offset([0.01, -0.02]);
    let tau = plant.torques(&w);
    assert!(
        (tau[0] + 0.02 * t).abs() < 1e-12 && (tau[1] + 0.01 * t).abs() < 1e-12,
        "{tau:?}"
    );
}

#[test]
fn the_steadiest_wind_held_uses_the_thrust_left_over() {
    let p = Params::consistent();
    let d = p.derived();
    let side = (d.thrust_max * d.thrust_max - d.weight * d.weight).sqrt();
    let u = d.wind_hold_max;
    let drag = 4.0 * p.rotor_drag * d.hover_w * u + p.body_drag[0] * u * u;
    assert!((drag - side).abs() < 1e-9, "{drag} {side}");
    assert!(u > 10.0 && u < 40.0, "{u}");
}

//! The ground contact model (`Plant::set_ground`): at rest it stays, coming down it stops, with
//! thrust enough it lifts off; without a ground nothing changes.

use nalgebra::{Vector3, Vector4};
use plant::{NoDisturbance, Params, Plant, State, GROUND_RATE};

/// How far the gear sinks under the weight, m.
fn sink(p: &Params) -> f64 {
    p.g / (GROUND_RATE * GROUND_RATE)
}

fn plant(ground: Option<f64>) -> Plant<NoDisturbance> {
    let mut p = Plant::new(Params::consistent(), NoDisturbance);
    p.set_ground(ground);
    p
}

/// The voltage that holds the motors at the speed whose thrust is `factor` times the weight.
fn voltage_for(p: &Params, factor: f64) -> (f64, f64, f64) {
    let d = p.derived();
    let w = d.hover_w * factor.sqrt();
    let we = p.motor_speed_for_prop(w);
    (w, we, p.motor_steady_voltage(we) + p.u5_dead)
}

fn fly(p: &Plant<NoDisturbance>, x: State, volts: f64, seconds: f64) -> State {
    let u = plant::esc::applied_voltage(volts, p.params.u5_dead, p.params.u5_max);
    let mut s = x;
    let dt = 0.001;
    for k in 0..(seconds / dt).round() as u32 {
        s = p.step(f64::from(k) * dt, &s, &Vector4::from_element(u), dt, 2);
    }
    s
}

#[test]
fn a_vehicle_at_rest_on_the_ground_stays_there() {
    let p = plant(Some(0.0));
    let x = State::at_rest(Vector3::new(1.0, 2.0, 0.0), 0.0, 0.0);
    let (_, _, half) = voltage_for(&p.params, 0.5);
    let s = fly(&p, x, 0.0, 3.0);
    // Sunk under its weight, and still: the spring's sink is 6.1 mm, and after 3 s of a
    // critically damped 40 rad/s the transient is below e^-120.
    assert!(
        (s.position[2] + sink(&p.params)).abs() < 1e-9,
        "{}",
        s.position
    );
    assert_eq!((s.position[0], s.position[1]), (1.0, 2.0));
    assert!(
        s.velocity.norm() < 1e-9 && s.rates.norm() < 1e-9,
        "{}",
        s.velocity
    );
    // The accelerometer reads the ground's push, gravity's reaction: g up.
    let f = p.specific_force(0.0, &s);
    assert!(
        (f - Vector3::new(0.0, 0.0, p.params.g)).norm() < 1e-6,
        "{f}"
    );
    // With half the weight in thrust it stands as still, a little less sunk.
    let s = fly(&p, x, half, 3.0);
    assert!(s.prop[0] > 100.0, "{}", s.prop[0]);
    assert!(
        s.position[2] < 0.0 && s.position[2] > -sink(&p.params),
        "{}",
        s.position
    );
    assert!(s.velocity.norm() < 1e-6, "{}", s.velocity);
}

#[test]
fn a_vehicle_coming_down_stops_on_the_ground() {
    let p = plant(Some(0.0));
    let x = State::at_rest(Vector3::new(0.0, 0.0, 1.0), 0.0, 0.0);
    // Motors off: a free fall of 1 m takes 0.45 s; 1.5 s later it is at rest on its gear.
    let s = fly(&p, x, 0.0, 2.0);
    assert!(
        (s.position[2] + sink(&p.params)).abs() < 1e-6,
        "{}",
        s.position
    );
    assert!(s.velocity.norm() < 1e-6, "{}", s.velocity);
    // A landing at 0.5 m/s: stopped within 0.1 s at a deceleration its accelerometer reads,
    // and no bounce (critically damped: it never leaves the ground).
    let mut s = State::at_rest(Vector3::new(0.0, 0.0, 0.0), 0.0, 0.0);
    s.velocity[2] = -0.5;
    let (mut peak, mut lowest) = (0.0f64, 0.0f64);
    for k in 0..100 {
        s = p.step(f64::from(k) * 0.001, &s, &Vector4::zeros(), 0.001, 2);
        peak = peak.max(p.specific_force(0.0, &s)[2]);
        lowest = lowest.min(s.position[2]);
        assert!(s.position[2] < 0.0, "bounced at {k}: {}", s.position);
    }
    assert!(s.velocity[2].abs() < 0.01, "{}", s.velocity);
    assert!(peak > 20.0 && peak < 45.0, "{peak}");
    assert!(lowest > -0.03, "{lowest}");
    // Without the ground it falls on: 4.9 m in 1 s.
    let free = fly(&plant(None), x, 0.0, 1.0);
    assert!(
        (free.position[2] - (1.0 - 0.5 * p.params.g)).abs() < 0.01,
        "{}",
        free.position
    );
}

#[test]
fn thrust_above_the_weight_lifts_off() {
    let p = plant(Some(0.0));
    let (w, we, volts) = voltage_for(&p.params, 1.2);
    let x = State::at_rest(Vector3::zeros(), w, we);
    let s = fly(&p, x, volts, 1.0);
    assert!(s.position[2] > 0.5, "{}", s.position);
    // The same in free flight from the same place: the ground does not hold a climb.
    let f = fly(&plant(None), x, volts, 1.0);
    assert_eq!(s.position, f.position);
    // And with no ground nothing changes, to the bit.
    let a = fly(
        &plant(None),
        State::at_rest(Vector3::new(0.0, 0.0, 3.0), 0.0, 0.0),
        0.0,
        0.5,
    );
    let b = fly(
        &Plant::new(Params::consistent(), NoDisturbance),
        State::at_rest(Vector3::new(0.0, 0.0, 3.0), 0.0, 0.0),
        0.0,
        0.5,
    );
    assert_eq!(a, b);
}

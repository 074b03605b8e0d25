//! What ideal sensors read from a state `x` and its derivative `x'` ([`crate::Plant::derivative`]):
//! an accelerometer's specific force and a gyro's body rates, a pose fix (position and Euler
//! angles), and ESC telemetry's motor speeds. No noise, bias, delay or quantization: those are
//! the harness's sensor models, added on top.
//!
//! The specific force is what an accelerometer at the centre of mass measures, in body axes:
//! `f = R^T (v' + g e_3)`, with `R` the body-to-earth rotation of the Euler angles (ZYX, the
//! matrix whose third column is the thrust direction of (4)-(7)). Everything that accelerates
//! the body is in it: thrust, drag, d1 and gusts, but not gravity. At rest it reads `+g` along
//! the body z axis; in free fall it reads zero.

use crate::State;
use nalgebra::{Vector3, Vector4};

/// The readings of ideal sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Readings {
    /// Specific force in body axes, m/s^2.
    pub specific_force: Vector3<f64>,
    /// Body rates p, q, r, rad/s.
    pub rates: Vector3<f64>,
    /// Position, earth frame, z up, m.
    pub position: Vector3<f64>,
    /// Roll, pitch, yaw, rad.
    pub euler: Vector3<f64>,
    /// Motor speeds, rad/s.
    pub motor: Vector4<f64>,
}

pub use crate::frame::rotation;

/// What ideal sensors read at state `x` with derivative `dx`, under gravity `g` (m/s^2).
pub fn read(x: &State, dx: &State, g: f64) -> Readings {
    let accel = dx.velocity + Vector3::new(0.0, 0.0, g);
    read_with(x, rotation(&x.euler).transpose() * accel)
}

/// What ideal sensors read at state `x` whose specific force is already known
/// ([`crate::Plant::specific_force`], m/s^2, body axes).
pub fn read_with(x: &State, specific_force: Vector3<f64>) -> Readings {
    Readings {
        specific_force,
        rates: x.rates,
        position: x.position,
        euler: x.euler,
        motor: x.motor,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{NoDisturbance, PaperDisturbances, Params, Plant};
    use nalgebra::Matrix3;

    fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
        (a - b).norm() <= tol
    }

    #[test]
    fn hover_reads_plus_g_along_body_z() {
        let p = Params::consistent();
        let d = p.derived();
        let plant = Plant::new(p, NoDisturbance);
        let x = State::at_rest(Vector3::new(0.0, 0.0, 1.0), d.hover_w, d.hover_we);
        let u = Vector4::repeat(d.hover_voltage);
        let r = read(&x, &plant.derivative(0.0, &x, &u), p.g);
        // Hover: thrust balances gravity, v' = 0 to 1e-9 of g (the plant's own hover test).
        assert!(
            close(&r.specific_force, &Vector3::new(0.0, 0.0, p.g), 1e-8),
            "{r:?}"
        );
    }

    #[test]
    fn free_fall_reads_zero() {
        let p = Params::consistent();
        let plant = Plant::new(p, NoDisturbance);
        // Rotors stopped, at rest, tilted and turned: only gravity acts.
        let mut x = State::at_rest(Vector3::new(0.0, 0.0, 5.0), 0.0, 0.0);
        x.euler = Vector3::new(0.3, -0.2, 1.0);
        let r = read(&x, &plant.derivative(0.0, &x, &Vector4::zeros()), p.g);
        assert!(r.specific_force.norm() < 1e-12, "{r:?}");
    }

    #[test]
    fn a_level_vehicle_at_rest_reads_g_and_a_rolled_one_sees_it_sideways() {
        // Worked by hand: R^T e_3 = (-sin theta, sin phi cos theta, cos phi cos theta).
        let x = State::at_rest(Vector3::zeros(), 0.0, 0.0);
        let at_rest = State {
            velocity: Vector3::zeros(),
            ..x
        };
        let mut rolled = x;
        rolled.euler = Vector3::new(0.1, 0.0, 0.7);
        let g = 9.81;
        let r = read(&rolled, &at_rest, g);
        let want = Vector3::new(0.0, libm::sin(0.1), libm::cos(0.1)) * g;
        assert!(close(&r.specific_force, &want, 1e-12), "{r:?}");
        let mut pitched = x;
        pitched.euler = Vector3::new(0.0, 0.2, 0.0);
        let r = read(&pitched, &at_rest, g);
        let want = Vector3::new(-libm::sin(0.2), 0.0, libm::cos(0.2)) * g;
        assert!(close(&r.specific_force, &want, 1e-12), "{r:?}");
    }

    #[test]
    fn the_rotation_is_orthonormal_and_its_third_column_is_the_thrust_direction() {
        let e = Vector3::new(0.4, -0.3, 2.2);
        let r = rotation(&e);
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
        let (sphi, cphi) = libm::sincos(e[0]);
        let (sth, cth) = libm::sincos(e[1]);
        let (spsi, cpsi) = libm::sincos(e[2]);
        let thrust = Vector3::new(
            cphi * sth * cpsi + sphi * spsi,
            cphi * sth * spsi - sphi * cpsi,
            cphi * cth,
        );
        assert!(close(&r.column(2).into(), &thrust, 1e-12));
    }

    #[test]
    fn the_plants_specific_force_is_the_derivatives() {
        // Tilted, turning, moving, every disturbance on: Plant::specific_force agrees with
        // R^T (v' + g e_3) from the full derivative to f64 round-off.
        let p = Params::consistent();
        let d = p.derived();
        let mut x = State::at_rest(Vector3::new(1.0, -2.0, 3.0), d.hover_w, d.hover_we);
        x.velocity = Vector3::new(1.5, -0.7, 0.4);
        x.euler = Vector3::new(0.2, -0.3, 1.1);
        x.prop[1] += 20.0;
        let plant = Plant::new(p, PaperDisturbances::FULL);
        let u = Vector4::repeat(d.hover_voltage);
        let t = 4.2;
        let want = read(&x, &plant.derivative(t, &x, &u), p.g).specific_force;
        let got = plant.specific_force(t, &x);
        assert!(close(&got, &want, 1e-12), "{got} vs {want}");
    }

    #[test]
    fn d1_is_in_the_specific_force() {
        // d1 accelerates the body: with every disturbance on, the specific force differs from
        // the undisturbed one by R^T d1.
        let p = Params::consistent();
        let d = p.derived();
        let x = State::at_rest(Vector3::new(1.0, 0.0, 0.0), d.hover_w, d.hover_we);
        let u = Vector4::repeat(d.hover_voltage);
        let t = 3.0;
        let calm = Plant::new(p, NoDisturbance).derivative(t, &x, &u);
        let paper = PaperDisturbances::FULL;
        let windy = Plant::new(p, paper).derivative(t, &x, &u);
        let d1 = crate::Disturbance::eval(&paper, t, &x).d1;
        let diff = read(&x, &windy, p.g).specific_force - read(&x, &calm, p.g).specific_force;
        assert!(close(&diff, &d1, 1e-9), "{diff} vs {d1}");
    }
}

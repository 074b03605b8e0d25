//! The plant state `chi_1 .. chi_5` of (4)-(20).

use core::ops::{Add, Mul};
use nalgebra::{Vector3, Vector4};

/// The full state of the quadrotor with its actuators.
///
/// Positions and velocities are in the earth frame with z up (Fig. 2); the Euler angles are
/// roll, pitch, yaw; the body rates are in the body frame. Also used for time derivatives
/// (every field then per second).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct State {
    /// `chi_11 = [x, y, z]`, m.
    pub position: Vector3<f64>,
    /// `chi_12 = [x', y', z']`, m/s.
    pub velocity: Vector3<f64>,
    /// `chi_2 = [phi, theta, psi]`, rad.
    pub euler: Vector3<f64>,
    /// `chi_3 = [p, q, r]`, rad/s.
    pub rates: Vector3<f64>,
    /// `chi_4 = [w_1 .. w_4]`, propeller speeds, rad/s.
    pub prop: Vector4<f64>,
    /// `chi_5 = [w_e1 .. w_e4]`, motor speeds, rad/s.
    pub motor: Vector4<f64>,
}

impl State {
    /// A state at rest at `position`, level, with every propeller at `w` and motor at `we`.
    pub fn at_rest(position: Vector3<f64>, w: f64, we: f64) -> Self {
        Self {
            position,
            prop: Vector4::repeat(w),
            motor: Vector4::repeat(we),
            ..Self::default()
        }
    }

    /// The 20 components in the order of the CSV log: position, velocity, Euler angles, body
    /// rates, propeller speeds, motor speeds.
    pub fn to_array(&self) -> [f64; 20] {
        let mut a = [0.0; 20];
        a[0..3].copy_from_slice(self.position.as_slice());
        a[3..6].copy_from_slice(self.velocity.as_slice());
        a[6..9].copy_from_slice(self.euler.as_slice());
        a[9..12].copy_from_slice(self.rates.as_slice());
        a[12..16].copy_from_slice(self.prop.as_slice());
        a[16..20].copy_from_slice(self.motor.as_slice());
        a
    }

    /// The inverse of [`State::to_array`].
    pub fn from_array(a: &[f64; 20]) -> Self {
        Self {
            position: Vector3::new(a[0], a[1], a[2]),
            velocity: Vector3::new(a[3], a[4], a[5]),
            euler: Vector3::new(a[6], a[7], a[8]),
            rates: Vector3::new(a[9], a[10], a[11]),
            prop: Vector4::new(a[12], a[13], a[14], a[15]),
            motor: Vector4::new(a[16], a[17], a[18], a[19]),
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

impl Add for State {
    type Output = State;
    #[inline]
    fn add(self, o: State) -> State {
        State {
            position: self.position + o.position,
            velocity: self.velocity + o.velocity,
            euler: self.euler + o.euler,
            rates: self.rates + o.rates,
            prop: self.prop + o.prop,
            motor: self.motor + o.motor,
        }
    }
}

impl Mul<f64> for State {
    type Output = State;
    #[inline]
    fn mul(self, h: f64) -> State {
        State {
            position: self.position * h,
            velocity: self.velocity * h,
            euler: self.euler * h,
            rates: self.rates * h,
            prop: self.prop * h,
            motor: self.motor * h,
        }
    }
}

//! A Mahony complementary filter with gyro-bias estimation (Mahony, Hamel and Pflimlin 2008):
//! the gyro propagates the attitude every tick; a pose fix's attitude corrects it, with a
//! proportional gain `kp` (1/s) on the attitude error and an integral gain `ki` (1/s^2) that
//! learns the gyro bias. The fix is `delay` ticks old: it is compared with the estimate of that
//! time, kept in a ring of `D` past attitudes, and the correction is applied to the present
//! estimate and to every attitude kept (all of them were off by the same small rotation).
//!
//! As in the position filter, each fix's step is handed out spread: the attitude handed out is
//! the present one turned back by the last step, which decays linearly to nothing over
//! `spread` ticks.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

type V3 = Vector3<f32>;
type Q = UnitQuaternion<f32>;

/// The filter's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Attitude<const D: usize> {
    /// The present attitude, body to earth.
    pub q: Q,
    /// The gyro bias estimate, rad/s.
    pub bias: V3,
    /// The previous tick's gyro sample, rad/s.
    last_gyro: V3,
    /// The attitudes of the last `D` ticks, the newest at `head`.
    past: [Q; D],
    head: usize,
    /// The last fix's step (rotation vector, body axes, rad) still to be spread, and the
    /// ticks left.
    step: V3,
    left: u16,
}

impl<const D: usize> Attitude<D> {
    /// At `q`, no bias known.
    pub fn new(q: Q) -> Self {
        Self {
            q,
            bias: V3::zeros(),
            last_gyro: V3::zeros(),
            past: [q; D],
            head: 0,
            step: V3::zeros(),
            left: 0,
        }
    }

    /// Propagate by the previous sample's rate for `dt_s` (the present becomes this tick's
    /// instant) and keep `gyro` (rad/s, body) for the next tick.
    pub fn propagate(&mut self, gyro: &V3, dt_s: f32) {
        let w = (self.last_gyro - self.bias) * (0.5 * dt_s);
        self.last_gyro = *gyro;
        // The rotation of one tick as the normalized quaternion `(1, w dt / 2)`: it differs
        // from the exact `(cos(a/2), sin(a/2) w/|w|)` by `a^3 / 48` rad for a turn of `a`, below
        // 1e-6 rad at the gyro's full scale over 1 ms (a = 0.035) and 3e-12 rad at 0.5 rad/s.
        self.q *= crate::rot::normalize(Quaternion::new(1.0, w[0], w[1], w[2]));
        self.head = (self.head + 1) % D;
        self.past[self.head] = self.q;
        self.left = self.left.saturating_sub(1);
    }

    /// The attitude handed out: the present, turned back by the part of the last step not yet
    /// spread (a small rotation, so its quaternion is normalized from `(1, -v/2)`).
    pub fn output(&self, spread: u16) -> Q {
        if self.left == 0 {
            return self.q;
        }
        let v = self.step * (-0.5 * f32::from(self.left) / f32::from(spread.max(1)));
        self.q * crate::rot::normalize(Quaternion::new(1.0, v[0], v[1], v[2]))
    }

    /// The attitude `ago` ticks back (`ago < D`).
    pub fn at(&self, ago: usize) -> Q {
        self.past[(self.head + D - ago % D) % D]
    }

    /// Correct with an attitude `measured` `ago` ticks ago; `interval_s` since the last fix;
    /// the step is spread over `spread` ticks. Returns the innovation (the rotation from the
    /// estimate of that time to the measurement) and the turn applied, both body axes, rad.
    pub fn correct(
        &mut self,
        measured: &Q,
        ago: usize,
        gains: (f32, f32),
        interval_s: f32,
        spread: u16,
    ) -> (V3, V3) {
        let (kp, ki) = gains;
        // The rotation, in body axes, that takes the estimate of that time to the measurement.
        let e = crate::rot::scaled_axis(&(self.at(ago).inverse() * measured));
        let fraction = 1.0 - libm::expf(-kp * interval_s);
        let turn = e * fraction;
        let fix = crate::rot::from_scaled_axis(&turn);
        self.q *= fix;
        for q in &mut self.past {
            *q *= fix;
        }
        // What is still to be spread of the last step, plus this one.
        let left = f32::from(self.left) / f32::from(spread.max(1));
        self.step = turn + self.step * left;
        self.left = spread;
        // A gyro reading high makes the estimate run ahead (e against the motion): the bias
        // follows -e.
        self.bias -= e * (ki * interval_s);
        (e, turn)
    }
}

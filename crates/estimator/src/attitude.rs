//! A Mahony complementary filter with gyro-bias estimation (Mahony, Hamel and Pflimlin 2008):
//! the gyro propagates the attitude every tick; a pose fix's attitude corrects it, with a
//! proportional gain `kp` (1/s) on the attitude error and an integral gain `ki` (1/s^2) that
//! learns the gyro bias. The fix is `delay` ticks old: it is compared with the estimate of that
//! time, kept in a ring of `D` past attitudes, and the correction is applied to the present
//! estimate and to every attitude kept (all of them were off by the same small rotation).

use nalgebra::{UnitQuaternion, Vector3};

type V3 = Vector3<f32>;
type Q = UnitQuaternion<f32>;

/// The filter's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Attitude<const D: usize> {
    /// The present attitude, body to earth.
    pub q: Q,
    /// The gyro bias estimate, rad/s.
    pub bias: V3,
    /// The attitudes of the last `D` ticks, the newest at `head`.
    past: [Q; D],
    head: usize,
}

impl<const D: usize> Attitude<D> {
    /// At `q`, no bias known.
    pub fn new(q: Q) -> Self {
        Self {
            q,
            bias: V3::zeros(),
            past: [q; D],
            head: 0,
        }
    }

    /// Propagate by the rate `gyro` (rad/s, body) for `dt_s`.
    pub fn propagate(&mut self, gyro: &V3, dt_s: f32) {
        let w = gyro - self.bias;
        self.q *= Q::from_scaled_axis(w * dt_s);
        self.head = (self.head + 1) % D;
        self.past[self.head] = self.q;
    }

    /// The attitude `ago` ticks back (`ago < D`).
    pub fn at(&self, ago: usize) -> Q {
        self.past[(self.head + D - ago % D) % D]
    }

    /// Correct with an attitude `measured` `ago` ticks ago; `interval_s` since the last fix.
    pub fn correct(&mut self, measured: &Q, ago: usize, kp: f32, ki: f32, interval_s: f32) {
        // The rotation, in body axes, that takes the estimate of that time to the measurement.
        let e = (self.at(ago).inverse() * measured).scaled_axis();
        let fraction = 1.0 - libm::expf(-kp * interval_s);
        let fix = Q::from_scaled_axis(e * fraction);
        self.q *= fix;
        for q in &mut self.past {
            *q *= fix;
        }
        // A gyro reading high makes the estimate run ahead (e against the motion): the bias
        // follows -e.
        self.bias -= e * (ki * interval_s);
    }
}

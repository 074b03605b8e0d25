//! The vehicle's own thrust factor, identified in flight: how much specific force the rotors
//! give per unit of the model's thrust. This is PX4's hover-thrust estimator
//! (`mc_hover_thrust_estimator`) in the form of (7): a one-state Kalman filter on the factor
//! `theta` of
//!
//! `f_z = theta * (b / m) * sum(w_i^2)`,
//!
//! the body-z specific force the accelerometer reads against the thrust the nominal model
//! (`b / m`) predicts from the propeller estimate. Both sides pass through the same 30 Hz
//! low-pass, so that the model term is filtered identically and the two stay in sync.
//!
//! What it observes, and what it cannot:
//! - `theta` lumps every error on the path from motor speed to acceleration: the thrust
//!   factor, the mass, and the propeller speed the estimator infers from the motor speed
//!   through (14)-(16) with the nominal drag factor. Off hover, `theta` is the factor by which
//!   the controller's `b` must be scaled so that its thrust is the vehicle's. It is that
//!   effective factor, `b_eff = b (m_nom / m) (k_nom / k)` in steady state, that is identified,
//!   not `b` alone: an accelerometer cannot tell a heavier vehicle from weaker propellers.
//! - The drag factor `k` is not observable from motor telemetry in steady state: the drag
//!   torque the propeller feels equals the torque the motor delivers, so the yaw reaction
//!   `k w^2` is `(n r / eta) w_e^2` whatever `k` is. Only propeller transients carry it, and
//!   the estimate of the propeller speed is built on the nominal `k` itself.
//! - On the ground the accelerometer reads the ground's reaction, not thrust: the filter
//!   updates only while the predicted thrust exceeds [`MIN_THRUST_G`] of gravity.
//!
//! The factor is bounded to `[1 - BOUND, 1 + BOUND]` ([`BOUND`]), as PX4 bounds its hover
//! thrust.

use crate::filter::LowPass;

/// The largest relative error of the nominal thrust the factor may correct.
pub const BOUND: f32 = 0.4;

/// The filter updates only above this predicted thrust, in units of `g`.
pub const MIN_THRUST_G: f32 = 0.5;

/// Time constant of the filter's steady tracking, s. Slow against the position loop (a
/// period of several seconds), fast against a flight: the factor settles within a few seconds
/// and the paper's d1, whose body-z component it also sees, is averaged over its period.
pub const TIME_CONSTANT_S: f32 = 2.0;

/// The standard deviation the factor starts with (the mismatch a vehicle may have).
const INITIAL_SIGMA: f32 = 0.3;

/// The thrust-factor filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Thrust {
    /// Nominal `b / m`, m/s^2 per (rad/s)^2.
    per_square: f32,
    lp: LowPass<1>,
    theta: f32,
    p: f32,
    /// Process noise per tick, and measurement noise, (m/s^2)^2.
    q: f32,
    r: f32,
    min_h: f32,
}

impl Thrust {
    /// A filter for a nominal `b / m` of `per_square`, ticking every `dt_s` with the
    /// accelerometer's low-pass `lp`, started at `squares` (the sum of the propeller speeds
    /// squared) and the factor 1.
    pub fn new(per_square: f32, dt_s: f32, gravity: f32, lp: LowPass<1>, squares: f32) -> Self {
        let mut lp = lp;
        lp.settle([per_square * squares]);
        // The steady Kalman gain of a random-walk state is about sqrt(q / r) per tick; the
        // measurement noise r (1 (m/s^2)^2: the filtered accelerometer noise is a few
        // hundredths, drag and d1 up to a few tenths) then sets q so that the factor tracks
        // with TIME_CONSTANT_S at hover (h = g).
        let r = 1.0;
        let gain = dt_s / TIME_CONSTANT_S;
        let q = gain * gain * r / (gravity * gravity);
        Self {
            per_square,
            lp,
            theta: 1.0,
            p: INITIAL_SIGMA * INITIAL_SIGMA,
            q,
            r,
            min_h: MIN_THRUST_G * gravity,
        }
    }

    /// One tick: the body-z specific force, low-passed (m/s^2), and the propeller speeds.
    pub fn step(&mut self, specific_force_z: f32, prop: &[f32; 4]) -> f32 {
        let squares: f32 = prop.iter().map(|w| w * w).sum();
        let [h] = self.lp.run([self.per_square * squares]);
        self.p += self.q;
        if h > self.min_h {
            let s = h * h * self.p + self.r;
            let k = self.p * h / s;
            let theta = self.theta + k * (specific_force_z - self.theta * h);
            self.theta = theta.clamp(1.0 - BOUND, 1.0 + BOUND);
            self.p *= 1.0 - k * h;
        }
        self.theta
    }

    /// The factor now.
    pub fn factor(&self) -> f32 {
        self.theta
    }
}

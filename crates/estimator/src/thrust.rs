//! The vehicle's own thrust and drag factors, identified in flight.
//!
//! **The thrust factor** is PX4's hover-thrust estimator (`mc_hover_thrust_estimator`) in the
//! form of (7): a Kalman filter on the factor `theta` of
//!
//! `f_z = theta * (b / m) * sum(w_i^2)`,
//!
//! the body-z specific force the accelerometer reads against the thrust the nominal model
//! (`b / m`) predicts from the propeller estimate. Both sides pass through the same 30 Hz
//! low-pass, so that the model term is filtered identically and the two stay in sync.
//!
//! **The drag factor** `k` of (13) and (15), when asked for ([`Config::drag_identification`]),
//! is the second state `kappa` of the same filter, `k = kappa k_nom`, and the propeller
//! estimate runs on it. It is an output-error identification: the filter carries the
//! sensitivities `s_i = dw_i / dkappa` of the propeller speeds to it, from (14)-(15)
//! differentiated,
//!
//! `I_r s_i' = -k_nom w_i |w_i| - (2 kappa k_nom |w_i| + c) s_i`,
//!
//! so that the measurement's Jacobian is `[(b/m) sum(w^2), theta (b/m) sum(2 w s)]`, both
//! columns through the same low-pass. Each update of `kappa` moves the propeller estimate by
//! `s_i` times its step, so that the estimate stays the one the new `kappa` would have given.
//!
//! What it observes, and what it cannot:
//! - In steady state the propeller settles where its drag `k w^2 + c w` equals the shaft
//!   torque, so the thrust carries only `b / k`, and the two columns of the Jacobian are
//!   parallel: the filter then learns only `theta / kappa`, and its covariance holds the rest.
//!   The propeller's transients, with time constant `I_r / (2 k w + c)` (about 0.17 s at
//!   hover), carry `k` alone: the thrust rises faster behind a larger `k`. Every change of the
//!   collective thrust the position loop asks for is such a transient.
//! - `theta` lumps what the accelerometer cannot tell apart: the thrust factor and the mass
//!   (`b_eff = b m_nom / m`), and, without the drag identification, the propeller estimate's
//!   error as well (`b_eff = b (m_nom / m) (k_nom / k)` in steady state).
//! - On the ground the accelerometer reads the ground's reaction, not thrust: the filter
//!   updates only while the predicted thrust exceeds [`MIN_THRUST_G`] of gravity.
//!
//! Both factors are bounded to `[1 - BOUND, 1 + BOUND]` ([`BOUND`]), as PX4 bounds its hover
//! thrust.
//!
//! [`Config::drag_identification`]: crate::Config::drag_identification

use crate::filter::LowPass;
use crate::RotorModel;
use bctt_math::MinMax;

/// The largest relative error of the nominal thrust (and drag) factor the filter may correct.
pub const BOUND: f32 = 0.4;

/// The filter updates only above this predicted thrust, in units of `g`.
pub const MIN_THRUST_G: f32 = 0.5;

/// Time constant of the filter's steady tracking, s. Slow against the position loop (a
/// period of several seconds), fast against a flight: the factor settles within a few seconds
/// and the paper's d1, whose body-z component it also sees, is averaged over its period.
pub const TIME_CONSTANT_S: f32 = 2.0;

/// The standard deviation the factors start with (the mismatch a vehicle may have).
const INITIAL_SIGMA: f32 = 0.3;

/// The drag factor's state: its factor, its covariances with `theta` and itself, and the
/// propeller speeds' sensitivities to it.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Drag {
    kappa: f32,
    /// `P[theta][kappa]`, `P[kappa][kappa]`.
    p01: f32,
    p11: f32,
    /// `dw_i / dkappa`, rad/s.
    s: [f32; 4],
    /// The model force's derivative in `kappa` (m/s^2), through the accelerometer's low-pass.
    lp: LowPass<1>,
}

/// The thrust-factor filter, with the drag factor when asked for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Thrust {
    /// Nominal `b / m`, m/s^2 per (rad/s)^2.
    per_square: f32,
    /// The model's specific force (m/s^2), low-passed.
    lp: LowPass<1>,
    theta: f32,
    /// `P[theta][theta]`.
    p: f32,
    /// Process noise per tick, and measurement noise, (m/s^2)^2.
    q: f32,
    r: f32,
    min_h: f32,
    drag: Option<Drag>,
}

impl Thrust {
    /// A filter for a nominal `b / m` of `per_square`, ticking every `dt_s` with the
    /// accelerometer's low-pass `lp`, started at the propeller speeds `prop` (steady at the
    /// motor speeds, on the nominal `rotor`) and the factors 1; with the drag factor when
    /// `drag`.
    pub fn new(
        per_square: f32,
        dt_s: f32,
        gravity: f32,
        lp: LowPass<1>,
        prop: &[f32; 4],
        rotor: &RotorModel,
        drag: bool,
    ) -> Self {
        let drag = drag.then(|| {
            // dw/dk of the steady state k w^2 + c w = tau, times k.
            let s = prop.map(|w| -rotor.k * w * w / (2.0 * rotor.k * w + rotor.c));
            let mut lp = lp;
            lp.settle([per_square * cross(prop, &s)]);
            Drag {
                kappa: 1.0,
                p01: 0.0,
                p11: INITIAL_SIGMA * INITIAL_SIGMA,
                s,
                lp,
            }
        });
        let mut lp = lp;
        lp.settle([per_square * prop.iter().map(|w| w * w).sum::<f32>()]);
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
            drag,
        }
    }

    /// One tick: the body-z specific force, low-passed (m/s^2), and the propeller speeds that
    /// made it (rad/s), which a step of the drag factor moves with it.
    pub fn step(&mut self, specific_force_z: f32, prop: &mut [f32; 4]) {
        let squares: f32 = prop.iter().map(|w| w * w).sum();
        let [h] = self.lp.run([self.per_square * squares]);
        let Some(d) = &mut self.drag else {
            self.p += self.q;
            if h > self.min_h {
                let s = h * h * self.p + self.r;
                let k = self.p * h / s;
                let theta = self.theta + k * (specific_force_z - self.theta * h);
                self.theta = theta.clamp(1.0 - BOUND, 1.0 + BOUND);
                self.p *= 1.0 - k * h;
            }
            return;
        };
        let [g] = d.lp.run([self.per_square * cross(prop, &d.s)]);
        self.p += self.q;
        d.p11 += self.q;
        if h > self.min_h {
            // The two-state update with H = [h, theta g]; P symmetric, P -= K H P.
            let h1 = self.theta * g;
            let ph0 = self.p * h + d.p01 * h1;
            let ph1 = d.p01 * h + d.p11 * h1;
            let s = h * ph0 + h1 * ph1 + self.r;
            let (k0, k1) = (ph0 / s, ph1 / s);
            let innovation = specific_force_z - self.theta * h;
            let theta = self.theta + k0 * innovation;
            self.theta = theta.clamp(1.0 - BOUND, 1.0 + BOUND);
            if self.theta != theta {
                // A thrust factor at its bound cannot take its share of the innovation, and
                // the transients cannot tell the rest from it: nothing is learnt of kappa.
                return;
            }
            let kappa = (d.kappa + k1 * innovation).clamp(1.0 - BOUND, 1.0 + BOUND);
            let step = kappa - d.kappa;
            d.kappa = kappa;
            for (w, s) in prop.iter_mut().zip(d.s) {
                *w += s * step;
            }
            // The model's force as the propellers moved with it would have made it.
            self.lp.shift(0, g * step);
            // In f32 the update can leave P indefinite along the ridge where only
            // theta / kappa is seen (a correlation within 1e-4 of 1): keep it a covariance.
            self.p = (self.p - k0 * ph0).fmax(0.0);
            d.p11 = (d.p11 - k1 * ph1).fmax(0.0);
            let bound = bctt_math::sqrt(self.p * d.p11);
            d.p01 = (d.p01 - k0 * ph1).clamp(-bound, bound);
        }
    }

    /// The propeller speeds `prop` one tick of `dt_s` on, at the motor speeds `motor`, on the
    /// nominal `rotor` with the drag factor identified, and their sensitivities with them.
    pub fn propagate(
        &mut self,
        prop: &mut [f32; 4],
        motor: [f32; 4],
        rotor: &RotorModel,
        dt_s: f32,
    ) {
        let Some(d) = &mut self.drag else {
            rotor.step_all(prop, motor, dt_s);
            return;
        };
        let k = rotor.k * d.kappa;
        for (w, s) in prop.iter().zip(&mut d.s) {
            let a = w.abs();
            *s -= dt_s * (rotor.k * w * a + (2.0 * k * a + rotor.c) * *s) / rotor.ir;
        }
        RotorModel { k, ..*rotor }.step_all(prop, motor, dt_s);
    }

    /// The thrust factor now.
    pub fn factor(&self) -> f32 {
        self.theta
    }

    /// The drag factor now (1 when it is not identified).
    pub fn drag_factor(&self) -> f32 {
        self.drag.map_or(1.0, |d| d.kappa)
    }
}

/// `sum(2 w_i s_i)`: the derivative of `sum(w_i^2)` along the sensitivities `s`.
fn cross(prop: &[f32; 4], s: &[f32; 4]) -> f32 {
    prop.iter().zip(s).map(|(w, s)| 2.0 * w * s).sum()
}

//! The discrete-time pieces every stage is built from.
//!
//! Every continuous first-order law `x' = a (u - x)` of the controller (the command filters
//! (66), (75), (91), (101), (108), the compensators `mu_1 .. mu_5`, the adaptive laws of `L_i`
//! and `rho_i`) is stepped with its exact zero-order-hold form
//! `x+ = e^(-a dt) x + (1 - e^(-a dt)) u`, with `e^(-a dt)` computed once from the
//! configuration. Forward Euler would sit on the edge of stability for `mu_4`, whose rate
//! `1 / I_r` is 16 667 1/s on the consistent plant.

use bctt_math::MinMax;
use nalgebra::{Vector3, Vector4};

/// Three-axis vectors of the position, Euler-angle and body-rate stages.
pub(crate) type V3 = Vector3<f32>;
/// Per-rotor vectors of the propeller and motor stages.
pub(crate) type V4 = Vector4<f32>;

/// `x+ = a x + (1 - a) u`: the exact zero-order-hold step of `x' = rate (u - x)` with
/// `a = e^(-rate dt)`.
#[inline(always)]
pub(crate) fn zoh(x: f32, a: f32, target: f32) -> f32 {
    target + a * (x - target)
}

/// Feed a command filter's input's known derivative `rate` past the filter: its output
/// derivative `dot` and its next state `next` both lead by it, so the filter lags only the
/// rest of its input ([`crate::Options::reference_feedforward`] in (66) and (75)).
#[inline(always)]
pub(crate) fn feed_forward(dot: &mut V3, next: &mut V3, rate: &V3, dt: f32) {
    *dot += rate;
    *next += rate * dt;
}

/// [`zoh`] for each axis.
#[inline(always)]
pub(crate) fn zoh3(x: &V3, a: f32, target: &V3) -> V3 {
    target + (x - target) * a
}

/// [`zoh`] for each rotor.
#[inline(always)]
pub(crate) fn zoh4(x: &V4, a: f32, target: &V4) -> V4 {
    target + (x - target) * a
}

/// `e^(-rate dt)`, the decay of a first-order law of `rate` (1/s) over one period `dt` (s).
#[inline]
pub(crate) fn decay(rate: f32, dt: f32) -> f32 {
    libm::expf(-rate * dt)
}

/// `a` wrapped into [-pi, pi], rad.
#[inline]
pub(crate) fn wrap_pi(a: f32) -> f32 {
    use core::f32::consts::PI;
    if (-PI..=PI).contains(&a) {
        a
    } else {
        a - 2.0 * PI * libm::floorf((a + PI) / (2.0 * PI))
    }
}

/// Two signals low-passed with one time constant, and their ratio: what an identification
/// from a steady-state balance takes (`crate::emf`, `crate::drag`). The transients of the two
/// enter both low-passes alike and average out over the time constant. A start below the
/// least denominator (motors at rest) takes no sample until the denominator has been above it
/// for one time constant, and then starts the low-passes at that sample: a spin-up from
/// rest is one transient that does not average out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LowPassRatio {
    /// `1 - e^(-dt / tau)`.
    gain: f32,
    /// The low-passed numerator.
    num: f32,
    /// The low-passed denominator.
    den: f32,
    /// Periods still to wait with the denominator above its least before the first sample
    /// (0: sampling).
    wait: u32,
    /// The least denominator at which the ratio is taken.
    min_den: f32,
}

impl LowPassRatio {
    /// Time constant `tau_s` at a period of `dt` (s), started at `num` and `den`; when `den`
    /// is below `min_den`, sampling waits as the type says.
    pub fn new(tau_s: f32, dt: f32, num: f32, den: f32, min_den: f32) -> Self {
        let wait = if den >= min_den {
            0
        } else {
            // At least one period; a time constant of many periods fits u32 for any tau_s a
            // configuration accepts (both are validated positive and finite).
            libm::ceilf(tau_s / dt).fmax(1.0) as u32
        };
        Self {
            gain: 1.0 - libm::expf(-dt / tau_s),
            num,
            den,
            wait,
            min_den,
        }
    }

    /// One period on the samples `num` and `den`; their low-passed ratio, `None` while the
    /// low-passed denominator is below its least or the start waits.
    #[inline]
    pub fn step(&mut self, num: f32, den: f32) -> Option<f32> {
        let min_den = self.min_den;
        if self.wait > 0 {
            if den >= min_den {
                self.wait -= 1;
            }
            if self.wait > 0 {
                return None;
            }
            (self.num, self.den) = (num, den);
        }
        self.num += self.gain * (num - self.num);
        self.den += self.gain * (den - self.den);
        (self.den >= min_den).then(|| self.num / self.den)
    }
}

/// A first-order command filter `epsilon_i xbar' = chi_id - xbar`, (66), (75), (91), (101),
/// (108). Its own derivative `(chi_id - xbar) / epsilon_i` is the feed-forward of the stage:
/// nothing is differentiated numerically.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct CommandFilter {
    /// `1 / epsilon_i`, 1/s.
    pub inv_eps: f32,
    /// `e^(-dt / epsilon_i)`.
    pub decay: f32,
}

impl CommandFilter {
    /// The filter of time constant `tc_s` (s) stepped every `dt` (s).
    pub fn new(tc_s: f32, dt: f32) -> Self {
        Self {
            inv_eps: 1.0 / tc_s,
            decay: decay(1.0 / tc_s, dt),
        }
    }
}

/// An adaptive estimate with leakage, `x' = -gamma x + kappa s^T tanh(s / epsilon)`, as the
/// laws of `L_i` and `rho_i` in (70), (80), (93), (106), (113); stepped exactly toward
/// `(kappa / gamma) sigma`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Adaptive {
    /// `e^(-gamma dt)`.
    decay: f32,
    /// `kappa / gamma`.
    gain: f32,
}

impl Adaptive {
    /// The law of leakage `gamma` (1/s) and adaptation gain `kappa`, stepped every `dt` (s).
    pub fn new(gamma: f32, kappa: f32, dt: f32) -> Self {
        Self {
            decay: decay(gamma, dt),
            gain: kappa / gamma,
        }
    }

    /// The estimate one period after `x`, for `sigma = s^T tanh(s / epsilon)`.
    #[inline(always)]
    pub fn next(&self, x: f32, sigma: f32) -> f32 {
        zoh(x, self.decay, self.gain * sigma)
    }
}

/// Conditional integration of a saturated stage: an adaptive estimate may decay, never grow.
#[inline(always)]
pub(crate) fn decay_only(new: f32, old: f32) -> f32 {
    new.fmin(old)
}

/// `tanh(x / epsilon)` of (69), (79), (92), (105), (112), with `inv_width = 1 / epsilon`.
#[inline(always)]
pub(crate) fn smooth_sign(x: f32, inv_width: f32) -> f32 {
    crate::sat::tanh_f32(x * inv_width)
}

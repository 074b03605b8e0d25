//! Stage B, the Euler-angle virtual controller (75)-(80).
//!
//! Subsystem (8)-(10): `chi_2 = [phi, theta, psi]` driven by the body rates through `G_2` of
//! (9). The desired attitude `chi_2d = [phi_d, theta_d, psi_d]` from the extraction (74) is
//! filtered by (75); the surface (78) gives the desired body rates `chi_3d = u_2d` of (79),
//! through the inverse of `G_2`, which is polynomial in the sines and cosines (no division).
//!
//! Yaw may be let go by the supervisor ([`crate::yaw`]): while it has yielded, the desired yaw
//! is wherever yaw is, the yaw row carries no feed-forward, surface or robust term, and the
//! body yaw rate is held at zero.

use crate::config::{Gains, Options};
use crate::io::Reference;
use crate::law::{
    decay_only, feed_forward, smooth_sign, wrap_pi, zoh3, Adaptive, CommandFilter, V3,
};
use nalgebra::Matrix3;

/// The stage's constants, computed once from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Consts {
    /// Filter (75), time constant `epsilon_2`.
    filter: CommandFilter,
    /// `L_2` of (80).
    l: Adaptive,
    /// `1 / epsilon` of `tanh(s / epsilon)`.
    inv_width: f32,
    /// `beta_2` of (79), 1/s.
    beta: f32,
    /// Control period, s.
    dt: f32,
    /// [`Options::yaw_reference_direct`].
    yaw_reference_direct: bool,
    /// [`Options::yaw_robust`].
    yaw_robust: bool,
    /// [`Options::max_yaw_rate`], rad/s.
    max_yaw_rate: Option<f32>,
    /// [`Options::attitude_observer`] `lambda`, 1/s.
    observer: Option<f32>,
}

impl Consts {
    /// The constants of `g` and `o` for a period of `dt` s.
    pub fn new(g: &Gains, o: &Options, dt: f32) -> Self {
        Self {
            filter: CommandFilter::new(g.filter_tc[1], dt),
            l: Adaptive::new(g.gamma_l[1], g.kappa_l[1], dt),
            inv_width: 1.0 / g.tanh_width,
            beta: g.beta[0],
            dt,
            yaw_reference_direct: o.yaw_reference_direct,
            yaw_robust: o.yaw_robust,
            max_yaw_rate: o.max_yaw_rate,
            observer: o.attitude_observer,
        }
    }
}

/// The stage's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    /// `xbar_2d`, the filtered desired attitude of (75), rad.
    pub xbar2: V3,
    /// `int e_2 dt` of (78), rad s.
    pub int2: V3,
    /// `L_2` of (80).
    pub l2: f32,
    /// The attitude observer's estimate of `d_2`, rad/s ([`Options::attitude_observer`]).
    pub d2: V3,
    /// The measured attitude of the last period, rad, and `G_2 chi_3` there, rad/s.
    pub last: (V3, V3),
}

impl State {
    /// At the measured attitude `euler` (rad) and body rates `rates` (rad/s): `e_2` starts at
    /// zero, and the attitude observer at `d_2 = 0`.
    pub fn at(euler: V3, rates: V3) -> Self {
        let (g2, _) = g2_and_inverse(&tilt_sc(&euler));
        Self {
            xbar2: euler,
            last: (euler, g2 * rates),
            ..Self::default()
        }
    }

    /// Anti-windup: an axis whose torque saturates holds its integral; `L_2` may only decay
    /// while any torque saturates.
    pub fn hold(&mut self, prev: &Self, torque: &[bool; 3]) {
        for (i, saturated) in torque.iter().enumerate() {
            if *saturated {
                self.int2[i] = prev.int2[i];
            }
        }
        if torque.iter().any(|t| *t) {
            self.l2 = decay_only(self.l2, prev.l2);
        }
    }

    /// The yaw integral at zero: held there while yaw is not tracked, restarted there when
    /// tracking resumes.
    pub fn clear_yaw_integral(&mut self) {
        self.int2[2] = 0.0;
    }

    /// The sum of every value (see `position::State::sum`).
    pub fn sum(&self) -> f32 {
        self.xbar2.sum()
            + self.int2.sum()
            + self.l2
            + self.d2.sum()
            + self.last.0.sum()
            + self.last.1.sum()
    }
}

/// What the stage hands the body-rate stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Output {
    /// `chi_2d = [phi_d, theta_d, psi_d]`, rad.
    pub chi2d: V3,
    /// `chi_3d = u_2d` of (79), rad/s (yaw at zero while yielded).
    pub chi3d: V3,
    /// The body yaw rate (79) asked for before a yield zeroed it, rad/s.
    pub yaw_rate_demand: f32,
    /// The body yaw rate that cancelling the whole of the attitude observer's `d_2` would ask
    /// for, the third row of `G_2^-1` on it, rad/s (zero without the observer).
    pub yaw_drift: f32,
    /// `G_2^T s_2`, the cross term the body-rate law (92) cancels, rad/s.
    pub coupling: V3,
}

/// The stage's input.
pub(crate) struct Input<'a> {
    /// `chi_2`, the measured attitude, rad.
    pub euler: V3,
    /// `chi_3`, the measured body rates, rad/s (for the attitude observer).
    pub rates: V3,
    /// `(sin, cos)` of the measured roll and pitch, for `G_2` of (9).
    pub tilt_sc: [(f32, f32); 2],
    /// `phi_d`, `theta_d` from (74), rad.
    pub tilt: [f32; 2],
    /// `psi_d` and its derivative.
    pub reference: &'a Reference,
    /// Yaw has yielded.
    pub yielded: bool,
    /// `[phi_r', theta_r']`, the rate of the attitude the reference asks for, rad/s, added to
    /// (75) ([`Options::reference_feedforward`]).
    pub tilt_rate_ff: Option<[f32; 2]>,
}

/// One period of (75)-(80): the output and the next state.
#[inline(always)]
pub(crate) fn step_into(k: &Consts, g: &Gains, s: &State, x: &Input, next: &mut State) -> Output {
    let (p2, k2) = (V3::from(g.p2), V3::from(g.k2));
    let (chi2, r, yielded) = (&x.euler, x.reference, x.yielded);
    let direct = k.yaw_reference_direct && !yielded;
    // While yaw has yielded, its desired value is wherever yaw is.
    let psi_d = if yielded { chi2[2] } else { r.yaw };
    let chi2d = V3::new(x.tilt[0], x.tilt[1], psi_d);
    // (76), with the yaw component wrapped into [-pi, pi]: an attitude estimate reports yaw
    // modulo a turn, and a heading one turn away is the same heading. Identical to (76)
    // while |psi - xbar_psi| < pi, as on every flight the paper considers (Assumption 1).
    let mut e2 = chi2 - s.xbar2;
    if direct {
        e2[2] = chi2[2] - r.yaw;
    }
    e2[2] = wrap_pi(e2[2]);
    let mut y2 = s.xbar2 - chi2d; // (77)
    let mut s2 = e2 + k2.component_mul(&s.int2); // (78)
    if yielded {
        // No yaw feed-forward, surface or robust term: yaw is not tracked.
        e2[2] = 0.0;
        y2[2] = 0.0;
        s2[2] = 0.0;
    }
    let mut xbar2_dot = -y2 * k.filter.inv_eps; // (75)
    let mut xbar2 = zoh3(&s.xbar2, k.filter.decay, &chi2d);
    if let Some(ff) = x.tilt_rate_ff {
        // The reference's own attitude rate, fed past the filter.
        feed_forward(
            &mut xbar2_dot,
            &mut xbar2,
            &V3::new(ff[0], ff[1], 0.0),
            k.dt,
        );
    }
    if direct {
        // The yaw row tracks the reference itself: xbar_psi = psi_d, its rate psi_d'.
        y2[2] = 0.0;
        xbar2_dot[2] = r.yaw_rate;
    }
    let mut th2 = s2.map(|v| smooth_sign(v, k.inv_width));
    if !k.yaw_robust {
        th2[2] = 0.0;
    }
    let (g2, g2_inv) = g2_and_inverse(&x.tilt_sc);
    let d2 = observe(k, s, chi2);
    // (79).
    let law = xbar2_dot - k2.component_mul(&e2) - p2.component_mul(&s2) + y2 * k.beta - th2 * s.l2;
    let mut chi3d = g2_inv * bound_and_cancel(k, law, xbar2_dot[2], &d2);
    let yaw_rate_demand = chi3d[2];
    if yielded {
        // Body yaw rate held at zero.
        chi3d[2] = 0.0;
    }
    *next = State {
        l2: k.l.next(s.l2, s2.dot(&th2)), // (80)
        xbar2,
        int2: s.int2 + e2 * k.dt,
        d2,
        last: (*chi2, g2 * x.rates),
    };
    if yielded {
        // Keep the yaw filter on the measured yaw, so tracking resumes without a jump.
        next.xbar2[2] = chi2[2];
    } else if k.yaw_reference_direct {
        next.xbar2[2] = r.yaw;
    }
    Output {
        chi2d,
        chi3d,
        yaw_rate_demand,
        yaw_drift: g2_inv.row(2).transpose().dot(&d2),
        coupling: g2.transpose() * s2,
    }
}

/// [`step_into`], returning the next state: the stage's tests call it.
#[cfg(test)]
pub(crate) fn step(k: &Consts, g: &Gains, s: &State, x: &Input) -> (Output, State) {
    let mut next = *s;
    let out = step_into(k, g, s, x, &mut next);
    (out, next)
}

/// (79)'s Euler-rate command `law` with its yaw feedback bounded ([`Options::max_yaw_rate`]:
/// the yaw command's own rate `own` passes) and the attitude observer's `d2` cancelled on roll
/// and pitch. Not on yaw: holding a heading against `d_2` asks for a body yaw rate whose torque
/// takes the thrust (docs/ERRATA.md); the yaw supervisor lets yaw go instead.
#[inline(always)]
fn bound_and_cancel(k: &Consts, mut law: V3, own: f32, d2: &V3) -> V3 {
    if let Some(limit) = k.max_yaw_rate {
        law[2] = law[2].clamp(own - limit, own + limit);
    }
    law - V3::new(d2[0], d2[1], 0.0)
}

/// The attitude observer ([`Options::attitude_observer`] `lambda`), Chen's form as on the
/// propellers, in discrete time: `d2_hat += lambda (chi_2 - chi_2,last - dt (G_2 chi_3 +
/// d2_hat)_last)`, the yaw's step wrapped into [-pi, pi]. It is a first-order lag of bandwidth
/// `lambda` on what (8) adds to `G_2 chi_3`, with no derivative of a measurement. Without the
/// observer, zero.
#[inline(always)]
fn observe(k: &Consts, s: &State, chi2: &V3) -> V3 {
    let Some(lambda) = k.observer else {
        return V3::zeros();
    };
    let (chi2_last, rate_last) = &s.last;
    let mut moved = chi2 - chi2_last;
    moved[2] = wrap_pi(moved[2]);
    s.d2 + (moved - (rate_last + s.d2) * k.dt) * lambda
}

/// `(sin, cos)` of the roll and pitch of `chi2`.
#[inline(always)]
pub(crate) fn tilt_sc(chi2: &V3) -> [(f32, f32); 2] {
    [bctt_math::sincos(chi2[0]), bctt_math::sincos(chi2[1])]
}

/// `G_2` of (9) at the attitude whose roll and pitch have the sines and cosines `sc`, and its
/// inverse (no division: the inverse of (9) is polynomial in the sines and cosines).
fn g2_and_inverse(sc: &[(f32, f32); 2]) -> (Matrix3<f32>, Matrix3<f32>) {
    let [(sphi, cphi), (sth, cth)] = *sc;
    let tth = sth / cth;
    #[rustfmt::skip]
    let g2 = Matrix3::new(
        1.0, sphi * tth, cphi * tth,
        0.0, cphi, -sphi,
        0.0, sphi / cth, cphi / cth,
    );
    #[rustfmt::skip]
    let g2_inv = Matrix3::new(
        1.0, 0.0, -sth,
        0.0, cphi, sphi * cth,
        0.0, -sphi, cphi * cth,
    );
    (g2, g2_inv)
}

#[cfg(test)]
mod tests {
    //! The stage alone, against values worked by hand from (75)-(80), with the baseline gains:
    //! P2 = diag(5, 5, 2), K2 = 0.01, epsilon_2 = 0.01, beta = 1.
    use super::*;
    use crate::testutil::{close, DT};

    fn stage(o: Options) -> (Consts, Gains) {
        let g = Gains::baseline();
        (Consts::new(&g, &o, DT), g)
    }

    fn input(euler: [f32; 3], r: &Reference, yielded: bool) -> Input<'_> {
        Input {
            euler: euler.into(),
            rates: V3::zeros(),
            tilt_sc: tilt_sc(&euler.into()),
            tilt: [0.0, 0.0],
            reference: r,
            yielded,
            tilt_rate_ff: None,
        }
    }

    #[test]
    fn the_yaw_rate_bound_holds_the_feedback_and_passes_the_reference() {
        // A yaw reference turning at 1 rad/s, tracked directly, with the vehicle 1 rad behind:
        // unbounded, (79) asks for 1 + (K2 + P2) 1 = 3.01 rad/s; bounded at 0.5 rad/s around
        // the reference's own rate, for 1.5 rad/s. Level, so the body yaw rate is psi'.
        let mut o = Options::baseline();
        o.yaw_reference_direct = true;
        let mut r = Reference::hover([0.0; 3], 1.0);
        r.yaw_rate = 1.0;
        let (k, g) = stage(o);
        let (free, _) = step(&k, &g, &State::default(), &input([0.0; 3], &r, false));
        assert!(
            close(free.chi3d[2], 1.0 + (0.01 + 2.0) * 1.0, 1e-5),
            "{free:?}"
        );
        o.max_yaw_rate = Some(0.5);
        let (k, g) = stage(o);
        let (held, _) = step(&k, &g, &State::default(), &input([0.0; 3], &r, false));
        assert!(close(held.chi3d[2], 1.5, 1e-6), "{held:?}");
        // On the reference, the bound leaves its rate untouched: 1 rad/s, not 0.5.
        let (on, _) = step(
            &k,
            &g,
            &State::default(),
            &input([0.0, 0.0, 1.0], &r, false),
        );
        assert!(close(on.chi3d[2], 1.0, 1e-6), "{on:?}");
    }

    #[test]
    fn a_roll_error_by_hand() {
        let (k, g) = stage(Options::baseline());
        let r = Reference::hover([0.0; 3], 0.0);
        let (out, next) = step(
            &k,
            &g,
            &State::default(),
            &input([0.05, 0.0, 0.0], &r, false),
        );
        // (76) e2 = [0.05, 0, 0], (77) y2 = 0, (78) s2 = e2; (79):
        // u_2d = G_2^-1 [-(K2 + P2) e2] and the first column of G_2^-1 is [1, 0, 0].
        assert!(close(out.chi3d[0], -(0.01 + 5.0) * 0.05, 1e-5), "{out:?}");
        assert!(out.chi3d[1].abs() < 1e-6 && out.chi3d[2].abs() < 1e-6);
        // (80): L_2 = (1 - e^(-dt)) (kappa/gamma) s2^T tanh(s2).
        let sigma = 0.05 * libm::tanhf(0.05);
        assert!(close(next.l2, (1.0 - libm::expf(-DT)) * sigma, 1e-4));
        // G_2 is the identity's first row at phi = 0.05, theta = 0: G_2^T s_2 = s_2 there.
        assert!(close(out.coupling[0], 0.05, 1e-6), "{out:?}");
    }

    #[test]
    fn the_attitude_observer_finds_what_the_body_rates_do_not_explain_and_cancels_it() {
        // Body rates zero and the attitude moving at d_2 = [0.3, -0.2, 0.5] rad/s, the yaw
        // through the wrap at pi: (8) with G_2 chi_3 = 0. After 2 s, ten time constants of an
        // observer at 5 1/s, e^-10 = 4.5e-5 of the step is left: the estimate is d_2 within
        // 1e-4 rad/s (the rest is f32 round-off of 2000 angle differences near 3 rad).
        let mut o = Options::baseline();
        o.attitude_observer = Some(5.0);
        let (k, g) = stage(o);
        let r = Reference::hover([0.0; 3], 0.0);
        let d = V3::new(0.3, -0.2, 0.5);
        let mut chi = V3::new(0.0, 0.0, 3.0);
        let mut s = State::at(chi, V3::zeros());
        for _ in 0..2000 {
            chi += d * DT;
            chi[2] = wrap_pi(chi[2]);
            s = step(&k, &g, &s, &input(chi.into(), &r, false)).1;
        }
        assert!(chi[2] < 0.0, "the yaw wrapped: {chi}");
        assert!((s.d2 - d).amax() < 1e-4, "{:?}", s.d2);
        // (79) cancels it on roll and pitch, not on yaw: against the same state without the
        // observer, the body rates differ by G_2^-1 [-d2_hat_phi, -d2_hat_theta, 0].
        let plain = Consts::new(&g, &Options::baseline(), DT);
        let at = input(chi.into(), &r, false);
        let (with, next) = step(&k, &g, &s, &at);
        let (without, _) = step(&plain, &g, &s, &at);
        let (_, g2_inv) = g2_and_inverse(&at.tilt_sc);
        let want = g2_inv * V3::new(-next.d2[0], -next.d2[1], 0.0);
        assert!(
            (with.chi3d - without.chi3d - want).amax() < 1e-5,
            "{with:?} {without:?} {want}"
        );
        // Without the observer the estimate stays at zero.
        assert_eq!(
            step(&plain, &g, &State::at(chi, V3::zeros()), &at).1.d2,
            V3::zeros()
        );
    }

    #[test]
    fn g2_inverse_is_the_inverse() {
        let (g2, inv) = g2_and_inverse(&tilt_sc(&V3::new(0.4, -0.7, 2.0)));
        let id = g2 * inv;
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((id[(i, j)] - want).abs() < 1e-5, "{id}");
            }
        }
    }

    #[test]
    fn a_yielded_yaw_is_held_where_it_is() {
        let (k, g) = stage(Options::baseline());
        let r = Reference::hover([0.0; 3], 0.5);
        let (out, next) = step(&k, &g, &State::default(), &input([0.0, 0.0, 1.0], &r, true));
        assert_eq!(out.chi2d[2], 1.0, "desired yaw is the yaw");
        assert_eq!(out.chi3d[2], 0.0, "body yaw rate held at zero");
        assert_eq!(next.xbar2[2], 1.0, "the filter stays on the yaw");
        assert_eq!(next.int2[2], 0.0);
    }

    #[test]
    fn hold_keeps_only_the_saturated_axis() {
        let prev = State {
            int2: V3::new(1.0, 2.0, 3.0),
            l2: 0.5,
            ..State::default()
        };
        let mut next = State {
            int2: V3::new(7.0, 8.0, 9.0),
            l2: 0.6,
            ..State::default()
        };
        next.hold(&prev, &[false, true, false]);
        assert_eq!(next.int2, V3::new(7.0, 2.0, 9.0));
        assert_eq!(next.l2, 0.5);
        next.clear_yaw_integral();
        assert_eq!(next.int2[2], 0.0);
    }
}

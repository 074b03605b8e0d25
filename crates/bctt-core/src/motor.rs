//! Stage E, the BLDC motor-speed actual controller (108)-(113).
//!
//! Subsystem (17)-(20): motor speeds `chi_5 = w_e` driven by the armature voltage through
//! `G_5`. The desired motor speed `chi_5d = sqrt(eta u_4d / (n r))` from (16) is filtered by
//! (108); (112) gives the nominal voltage `v_5`, which the ESC model (18)-(19) turns into the
//! applied `u_5`, and `mu_5` of (113) compensates the dead zone and the saturation. The
//! voltages returned lie in `[0, min(u_5^m, supply)]`, and with the speed guard they never ask
//! the motor past `w_e^m` (28).

use crate::config::{Gains, Options};
use crate::law::{decay, decay_only, smooth_sign, zoh4, Adaptive, CommandFilter, V4};
use crate::limits::Limits;
use crate::model::NominalModel;
use crate::sat::esc;
use bctt_math::MinMax;

/// The stage's constants, computed once from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Consts {
    /// Filter (108), time constant `epsilon_5`.
    filter: CommandFilter,
    /// `e^(-dt G_5)`: `mu_5` of (113).
    mu_decay: f32,
    /// `L_5` of (113).
    l: Adaptive,
    /// `1 / epsilon` of `tanh(s / epsilon)`.
    inv_width: f32,
    /// `beta_5` of (112), 1/s.
    beta: f32,
    /// `eta / (n r)`, for `chi_5d` from (16).
    eta_over_nr: f32,
    /// `C_m C_e eta / R_a`, N m s.
    back_emf: f32,
    /// `n r`, the load torque factor of (20).
    nr: f32,
    /// `1 / J_eq`, the motor's inertia with the reflected propeller.
    inv_jeq: f32,
    /// `G_5`, rad/s^2 per V.
    g5: f32,
    /// `1 / (G_5 dt)`, V per rad/s.
    inv_g5_dt: f32,
    /// ESC dead zone `u_5^0`, V.
    u_dead: f32,
    /// What is added to `v_5` before the ESC: `u_5^0` with [`Options::dead_zone_inverse`],
    /// else 0, V.
    dead_zone_offset: f32,
    /// Control period, s.
    dt: f32,
    /// [`Options::speed_guard`]: enforce (28) on the command.
    speed_guard: bool,
}

impl Consts {
    /// The constants of `g`, `o` and `m` for a period of `dt` s.
    pub fn new(g: &Gains, o: &Options, m: &NominalModel, dt: f32) -> Self {
        Self {
            filter: CommandFilter::new(g.filter_tc[4], dt),
            mu_decay: decay(m.g5(), dt),
            l: Adaptive::new(g.gamma_l[4], g.kappa_l[4], dt),
            inv_width: 1.0 / g.tanh_width,
            beta: g.beta[3],
            eta_over_nr: m.eta / (m.n * m.r),
            back_emf: m.cm * m.ce * m.eta / m.ra,
            nr: m.n * m.r,
            inv_jeq: 1.0 / m.motor_inertia(),
            g5: m.g5(),
            inv_g5_dt: 1.0 / (m.g5() * dt),
            u_dead: m.u_dead,
            dead_zone_offset: if o.dead_zone_inverse { m.u_dead } else { 0.0 },
            dt,
            speed_guard: o.speed_guard,
        }
    }

    /// These constants for the model `m`, where it differs from the one they were built for
    /// in `b`, `k` or `C_e` alone (the identifications'): the terms of `C_e` rebuilt, `e^(-dt
    /// G_5)` only when `G_5` moved. [`Consts::new`] of the new model, bit for bit.
    pub fn rescaled(&self, m: &NominalModel, dt: f32) -> Self {
        let g5 = m.g5();
        Self {
            mu_decay: if g5 == self.g5 {
                self.mu_decay
            } else {
                decay(g5, dt)
            },
            back_emf: m.cm * m.ce * m.eta / m.ra,
            g5,
            inv_g5_dt: 1.0 / (g5 * dt),
            ..*self
        }
    }
}

/// The stage's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    /// `xbar_5d`, the filtered desired motor speeds of (108), rad/s.
    pub xbar5: V4,
    /// `mu_5` of (113), V.
    pub mu5: V4,
    /// `int e_5 dt` of (111), rad.
    pub int5: V4,
    /// `L_5` of (113).
    pub l5: f32,
}

impl State {
    /// At the measured motor speeds `motor` (rad/s): `e_5` starts at zero.
    pub fn at(motor: V4) -> Self {
        Self {
            xbar5: motor,
            ..Self::default()
        }
    }

    /// Anti-windup while a voltage saturates: the integral holds, `L_5` may only decay.
    pub fn hold(&mut self, prev: &Self) {
        self.int5 = prev.int5;
        self.l5 = decay_only(self.l5, prev.l5);
    }

    /// The sum of every value (see `position::State::sum`).
    pub fn sum(&self) -> f32 {
        self.xbar5.sum() + self.mu5.sum() + self.int5.sum() + self.l5
    }
}

/// What the stage hands the ESCs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Output {
    /// `chi_5d`, rad/s, in `[0, w_e^m]`.
    pub chi5d: V4,
    /// The armature voltages, V, in `[0, min(u_5^m, supply)]`.
    pub voltages: V4,
    /// Some `v_5i` outside that range (or cut by the speed guard).
    pub saturated: bool,
}

/// One period of (108)-(113) for the measured motor speeds `chi5` (rad/s) and the shaft
/// torques `u4d` (N m): the output and the next state.
#[inline(always)]
pub(crate) fn step_into(
    k: &Consts,
    g: &Gains,
    lim: &Limits,
    s: &State,
    chi5: &V4,
    u4d: &V4,
    next: &mut State,
) -> Output {
    let (p5, k5) = (V4::from(g.p5), V4::from(g.k5));
    // chi_5d from (16): w_ed = sqrt(eta u_4d / (n r)), in [0, w_e^m].
    let chi5d = u4d.map(|u| bctt_math::sqrt(u * k.eta_over_nr).fmin(lim.we_max));
    let e5 = chi5 - s.xbar5 - s.mu5; // (109)
    let y5 = s.xbar5 + s.mu5 - chi5d; // (110)
    let s5 = e5 + k5.component_mul(&s.int5); // (111)
    let xbar5_dot = (chi5d - s.xbar5) * k.filter.inv_eps; // (108)
    let th5 = s5.map(|v| smooth_sign(v, k.inv_width));
    // (20).
    let f5 = chi5.map(|we| -(k.back_emf * we + k.nr * we * we.abs()) * k.inv_jeq);
    // (112).
    let v5 = (xbar5_dot - f5 - k5.component_mul(&e5) - p5.component_mul(&s5) - s.mu5 * k.g5
        + y5 * k.beta
        - th5 * s.l5)
        / k.g5;
    // The command the ESC is sent: v_5, or v_5 + u_5^0 with the dead zone inverted.
    let command = v5.add_scalar(k.dead_zone_offset);
    // (113): mu_5' = G_5 (u_5(v_5) - v_5 - mu_5), with u_5 the ESC model (18)-(19) applied
    // to the command: with the dead zone inverted, u_5 - v_5 is what the saturation cuts.
    let u5 = command.map(|v| esc(v, k.u_dead, lim.u_top));
    *next = State {
        mu5: zoh4(&s.mu5, k.mu_decay, &(u5 - v5)),
        l5: k.l.next(s.l5, s5.dot(&th5)),
        xbar5: zoh4(&s.xbar5, k.filter.decay, &chi5d),
        int5: s.int5 + e5 * k.dt,
    };
    let voltages = V4::from_fn(|i, _| {
        let mut v = command[i];
        if k.speed_guard {
            // (28) enforced: the applied voltage that holds w_e^m, plus what closes the
            // remaining gap in one tick, plus the dead zone the ESC will subtract.
            let cap = k.u_dead + lim.v_hold_we_max + (lim.we_max - chi5[i]) * k.inv_g5_dt;
            v = v.fmin(cap);
        }
        v.clamp(0.0, lim.u_top)
    });
    Output {
        chi5d,
        voltages,
        saturated: voltages != command,
    }
}

/// [`step_into`], returning the next state: the stage's tests call it.
#[cfg(test)]
pub(crate) fn step(
    k: &Consts,
    g: &Gains,
    lim: &Limits,
    s: &State,
    chi5: &V4,
    u4d: &V4,
) -> (Output, State) {
    let mut next = *s;
    let out = step_into(k, g, lim, s, chi5, u4d, &mut next);
    (out, next)
}

#[cfg(test)]
mod tests {
    //! The stage alone, against values worked by hand from (108)-(113), with the baseline
    //! gains: P5 = 10, K5 = 0.01, epsilon_5 = 0.01, L_5 = 0.
    use super::*;
    use crate::testutil::{close, DT};

    fn stage() -> (Consts, Gains, Limits, NominalModel) {
        let m = NominalModel::consistent();
        let g = Gains::baseline();
        let k = Consts::new(&g, &Options::baseline(), &m, DT);
        (k, g, Limits::new(&m, 0.85, None), m)
    }

    /// The shaft torque that holds `we` (rad/s) in steady state, from (16).
    fn u4_for(m: &NominalModel, we: f32) -> f32 {
        m.n * m.r * we * we / m.eta
    }

    #[test]
    fn hover_voltage_and_mu5_by_hand() {
        let (k, g, lim, m) = stage();
        let h = m.hover();
        let s = State::at(V4::repeat(h.we));
        let u4 = V4::repeat(u4_for(&m, h.we));
        let (out, next) = step(&k, &g, &lim, &s, &V4::repeat(h.we), &u4);
        for i in 0..4 {
            // (16): chi_5d = w_e; (112): v_5 = -f_5(w_e) / G_5, the applied hover voltage.
            assert!(close(out.chi5d[i], h.we, 1e-5));
            assert!(close(out.voltages[i], h.voltage, 1e-4), "{out:?}");
            assert!(close(out.voltages[i], 8.511, 1e-3));
            // (113), stepped exactly: mu_5 = (1 - e^(-G5 dt)) (u_5(v_5) - v_5), the dead zone.
            let expect = -(1.0 - libm::expf(-m.g5() * DT)) * m.u_dead;
            assert!(
                close(next.mu5[i], expect, 1e-3),
                "{} vs {expect}",
                next.mu5[i]
            );
        }
        assert!(!out.saturated);
    }

    #[test]
    fn the_dead_zone_inverted_holds_hover_from_the_first_tick() {
        let (_, g, lim, m) = stage();
        let mut o = Options::baseline();
        o.dead_zone_inverse = true;
        let k = Consts::new(&g, &o, &m, DT);
        let h = m.hover();
        let mut s = State::at(V4::repeat(h.we));
        let u4 = V4::repeat(u4_for(&m, h.we));
        for _ in 0..100 {
            let (out, next) = step(&k, &g, &lim, &s, &V4::repeat(h.we), &u4);
            for i in 0..4 {
                // The ESC is sent v_5 + u_5^0 and applies v_5, the hover voltage of (112):
                // u_5(v_5 + u_5^0) - v_5 = 0, so mu_5 of (113) stays at zero.
                assert!(
                    close(out.voltages[i], h.voltage + m.u_dead, 1e-4),
                    "{out:?}"
                );
                assert!(next.mu5[i].abs() < 1e-4, "{next:?}");
            }
            assert!(!out.saturated);
            s = next;
        }
    }

    #[test]
    fn at_full_voltage_the_inverted_dead_zone_leaves_mu5_the_saturation_only() {
        let (_, g, lim, m) = stage();
        let mut o = Options::baseline();
        o.dead_zone_inverse = true;
        o.speed_guard = false;
        let k = Consts::new(&g, &o, &m, DT);
        let s = State::at(V4::repeat(100.0));
        let (out, next) = step(&k, &g, &lim, &s, &V4::repeat(100.0), &V4::repeat(10.0));
        // Asked far past the supply: the command is clipped to u_top, the ESC applies
        // u_top - u_5^0, and mu_5 moves towards that minus v_5, the part the saturation cut.
        for i in 0..4 {
            assert!(close(out.voltages[i], lim.u_top, 1e-6), "{out:?}");
            assert!(next.mu5[i] < 0.0, "{next:?}");
        }
        assert!(out.saturated);
    }

    #[test]
    fn one_rad_s_fast_by_hand() {
        let (k, g, lim, m) = stage();
        let h = m.hover();
        let s = State::at(V4::repeat(h.we));
        let mut chi5 = V4::repeat(h.we);
        chi5[2] += 1.0;
        let (out, _) = step(&k, &g, &lim, &s, &chi5, &V4::repeat(u4_for(&m, h.we)));
        // (109) e5 = 1 = s5 (111), y5 = 0; (112) with L5 = 0:
        // v_5 = (-f_5(w_e) - K5 - P5) / G5 = V_steady(w_e) - 10.01 / G5.
        let v5 = m.steady_voltage(h.we + 1.0) - 10.01 / m.g5();
        assert!(
            close(out.voltages[2], v5, 1e-4),
            "{} vs {v5}",
            out.voltages[2]
        );
        assert!(close(out.voltages[0], h.voltage, 1e-4));
    }

    #[test]
    fn the_speed_guard_keeps_28() {
        let (k, g, lim, m) = stage();
        // At w_e^m, asked for far more, with mu_5 wound up by 5 V as after a full-voltage
        // climb: (112) alone would ask about 5 V more than holds w_e^m, and the guard holds
        // the voltage that keeps w_e^m.
        let chi5 = V4::repeat(lim.we_max);
        let s = State {
            mu5: V4::repeat(-5.0),
            ..State::at(chi5)
        };
        let (out, _) = step(&k, &g, &lim, &s, &chi5, &V4::repeat(10.0));
        let cap = m.u_dead + lim.v_hold_we_max;
        for v in out.voltages.iter() {
            assert!(*v <= cap * (1.0 + 1e-6) && *v <= lim.u_top, "{out:?}");
        }
        assert!(out.saturated);
        assert!(out.chi5d.iter().all(|w| *w <= lim.we_max));
    }
}

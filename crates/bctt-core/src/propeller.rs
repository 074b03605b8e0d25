//! Stage D, the propeller-speed virtual controller (95)-(106), with the allocation (100).
//!
//! Subsystem (14)-(16): propeller speeds `chi_4` driven by the shaft torque `u_4` through
//! `G_4 = 1 / I_r`. The thrust `T_d` and the torques `u_3d` become desired rotor squares by
//! (100) (the radicands stay in `[0, (w^m)^2]` by Proposition 1); their roots are filtered by
//! (101); (105) gives the shaft-torque demand `v_4d`, saturated to `[0, u_4^m]` (49), and `mu_4`
//! of (106) compensates what the saturation took.

use crate::config::Gains;
use crate::constraints::rotor_squares;
use crate::law::{decay, decay_only, smooth_sign, zoh4, Adaptive, CommandFilter, V3, V4};
use crate::limits::Limits;
use crate::model::NominalModel;
use crate::sat::{sat, sat_a};

/// The stage's constants, computed once from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Consts {
    /// Filter (101), time constant `epsilon_4`.
    filter: CommandFilter,
    /// `e^(-dt / I_r)`: `mu_4` of (106) runs at `G_4 = 1 / I_r` (16 667 1/s on the consistent
    /// set, hence the exact step).
    mu_decay: f32,
    /// `L_4` of (106).
    l: Adaptive,
    /// `rho_4` of (106).
    rho: Adaptive,
    /// `1 / epsilon` of `tanh(s / epsilon)`.
    inv_width: f32,
    /// `beta_4` of (105), 1/s.
    beta: f32,
    /// Propeller inertia `I_r`, kg m^2.
    ir: f32,
    /// `1 / I_r`.
    inv_ir: f32,
    /// Control period, s.
    dt: f32,
}

impl Consts {
    /// The constants of `g` and `m` for a period of `dt` s. (The thrust, drag and friction
    /// factors and the arm are read from the model at each step: the thrust factor follows the
    /// identification, and the controller stays within its size.)
    pub fn new(g: &Gains, m: &NominalModel, dt: f32) -> Self {
        Self {
            filter: CommandFilter::new(g.filter_tc[3], dt),
            mu_decay: decay(1.0 / m.ir, dt),
            l: Adaptive::new(g.gamma_l[3], g.kappa_l[3], dt),
            rho: Adaptive::new(g.gamma_rho[2], g.kappa_rho[2], dt),
            inv_width: 1.0 / g.tanh_width,
            beta: g.beta[2],
            ir: m.ir,
            inv_ir: 1.0 / m.ir,
            dt,
        }
    }
}

/// The stage's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    /// `xbar_4d`, the filtered desired propeller speeds of (101), rad/s.
    pub xbar4: V4,
    /// `mu_4` of (106), rad/s.
    pub mu4: V4,
    /// `int e_4 dt` of (104), rad.
    pub int4: V4,
    /// `L_4` of (106).
    pub l4: f32,
    /// `rho_4` of (106).
    pub rho4: f32,
    /// The observer's internal state `z`, rad/s^2: `d_4 = z + lambda chi_4`.
    pub z4: V4,
}

impl State {
    /// At the measured propeller speeds `prop` (rad/s): `e_4` starts at zero, and the
    /// observer at `d_4 = 0`.
    pub fn at(prop: V4, observer: Option<f32>) -> Self {
        Self {
            xbar4: prop,
            z4: -prop * observer.unwrap_or(0.0),
            ..Self::default()
        }
    }

    /// Anti-windup while the shaft torque (49) or the ESC range saturates: the integral holds,
    /// `L_4` and `rho_4` may only decay.
    pub fn hold(&mut self, prev: &Self) {
        self.int4 = prev.int4;
        self.l4 = decay_only(self.l4, prev.l4);
        self.rho4 = decay_only(self.rho4, prev.rho4);
    }

    /// The sum of every value (see `position::State::sum`).
    pub fn sum(&self) -> f32 {
        self.xbar4.sum() + self.mu4.sum() + self.int4.sum() + self.z4.sum() + self.l4 + self.rho4
    }
}

/// What the stage reads.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Input {
    /// Measured propeller speeds `chi_4`, rad/s.
    pub chi4: V4,
    /// Measured motor speeds `chi_5`, rad/s (the shaft torque (16) for the observer).
    pub chi5: V4,
    /// Desired thrust `T_d`, N.
    pub t_d: f32,
    /// Saturated torque demand `u_3d`, N m.
    pub u3d: V3,
}

impl Input {
    /// The measured speeds of `meas`, with the demands of the stages above.
    #[inline(always)]
    pub fn of(meas: &crate::io::Measurement, t_d: f32, u3d: V3) -> Self {
        Self {
            chi4: V4::from(meas.prop),
            chi5: V4::from(meas.motor),
            t_d,
            u3d,
        }
    }
}

/// What the stage hands the motor stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Output {
    /// The radicands of (100) before any clamp, rad^2/s^2.
    pub squares: V4,
    /// `chi_4d`, their roots clamped to `[0, w^m]`, rad/s.
    pub chi4d: V4,
    /// `u_4d` of (49), saturated to `[0, u_4^m]`, N m.
    pub u4d: V4,
    /// Some `v_4id` outside (49).
    pub saturated: bool,
}

/// One period of (100)-(106) for the measured propeller speeds `chi4` and motor speeds `chi5`
/// (rad/s), the thrust `t_d` (N) and the torques `u3d` (N m): the output and the next state.
///
/// With [`crate::Options::prop_observer`] `lambda`, a nonlinear disturbance observer (Chen's
/// form) runs beside (105): `d4_hat = z + lambda chi_4`, `z' = -lambda (f_4 + G_4 u_4 +
/// d4_hat)` with `u_4` the shaft torque (16) of the measured motor speeds, so that
/// `d4_hat' = lambda (d_4 - d4_hat)`: a first-order lag on `d_4` with no derivative of a
/// measurement. (105) then subtracts `d4_hat`.
#[inline(always)]
pub(crate) fn step_into(
    k: &Consts,
    (g, m, observer): (&Gains, &NominalModel, Option<f32>),
    lim: &Limits,
    s: &State,
    inp: &Input,
    next: &mut State,
) -> Output {
    let Input {
        chi4,
        chi5,
        t_d,
        u3d,
    } = inp;
    let (chi4, t_d) = (*chi4, *t_d);
    let (p4, k4) = (V4::from(g.p4), V4::from(g.k4));
    let squares = rotor_squares(t_d, u3d, m.b, m.k, m.l);
    let chi4d = squares.map(|q| bctt_math::sqrt(q.clamp(0.0, lim.w_max_sq)));
    let e4 = chi4 - s.xbar4 - s.mu4; // (102)
    let y4 = s.xbar4 + s.mu4 - chi4d; // (103)
    let s4 = e4 + k4.component_mul(&s.int4); // (104)
    let xbar4_dot = (chi4d - s.xbar4) * k.filter.inv_eps; // (101)
    let th4 = s4.map(|v| smooth_sign(v, k.inv_width));
    // (15), squares as w|w| (identical for w >= 0).
    let f4 = chi4.map(|w| -(m.k * w * w.abs() + m.c * w) * k.inv_ir);
    // The observer's estimate of d_4, and its next state.
    let (d4, z4) = match observer {
        Some(lambda) => {
            let d4 = s.z4 + chi4 * lambda;
            let shaft = m.n * m.r / m.eta * k.inv_ir;
            let u4 = chi5.map(|we| shaft * we * we.abs());
            (d4, s.z4 - (f4 + u4 + d4) * (lambda * k.dt))
        }
        None => (V4::zeros(), s.z4),
    };
    // (105): G_4^-1 = I_r.
    let v4d = (xbar4_dot - f4 - k4.component_mul(&e4) - p4.component_mul(&s4) - s.mu4 * k.inv_ir
        + y4 * k.beta
        - th4 * (s.l4 + s.rho4)
        - d4)
        * k.ir;
    let half4 = 0.5 * lim.u4_max;
    let u4d = v4d.map(|v| sat(v, half4, half4)); // (49)
    let g4 = v4d.map(|v| sat_a(v, half4, half4)); // (95)
    let sigma4 = s4.dot(&th4);
    *next = State {
        // (106): mu_4' = G_4 (g_4 - v_4d - mu_4), exact.
        mu4: zoh4(&s.mu4, k.mu_decay, &(g4 - v4d)),
        l4: k.l.next(s.l4, sigma4),
        rho4: k.rho.next(s.rho4, sigma4),
        xbar4: zoh4(&s.xbar4, k.filter.decay, &chi4d),
        int4: s.int4 + e4 * k.dt,
        z4,
    };
    Output {
        squares,
        chi4d,
        u4d,
        saturated: u4d != v4d,
    }
}

/// [`step_into`], returning the next state: the stage's tests call it.
#[cfg(test)]
pub(crate) fn step(
    k: &Consts,
    with: (&Gains, &NominalModel, Option<f32>),
    lim: &Limits,
    s: &State,
    inp: &Input,
) -> (Output, State) {
    let mut next = *s;
    let out = step_into(k, with, lim, s, inp, &mut next);
    (out, next)
}

#[cfg(test)]
mod tests {
    //! The stage alone, against values worked by hand from (100)-(106), with the baseline
    //! gains: P4 = 1, K4 = 0.01, epsilon_4 = 0.01, beta = 1.
    use super::*;
    use crate::testutil::{close, DT};

    fn stage() -> (Consts, Gains, Limits, NominalModel) {
        let m = NominalModel::consistent();
        let g = Gains::baseline();
        (Consts::new(&g, &m, DT), g, Limits::new(&m, 0.85, None), m)
    }

    fn input(chi4: V4, chi5: V4, t_d: f32, u3d: V3) -> Input {
        Input {
            chi4,
            chi5,
            t_d,
            u3d,
        }
    }

    #[test]
    fn one_rad_s_fast_by_hand() {
        let (k, g, lim, m) = stage();
        let h = m.hover();
        let s = State::at(V4::repeat(h.w), None);
        let mut chi4 = V4::repeat(h.w);
        chi4[0] += 1.0;
        let inp = input(chi4, V4::repeat(h.we), m.m * m.g, V3::zeros());
        let (out, _) = step(&k, (&g, &m, None), &lim, &s, &inp);
        // (100): w_d^2 = T_d / (4 b) on every rotor.
        for q in out.squares.iter() {
            assert!(close(*q, m.m * m.g / (4.0 * m.b), 1e-5));
        }
        // (102) e4 = 1 = s4 (104); y4 = 0; (105):
        // v_4d = I_r [-f_4(w) - K4 e4 - P4 s4] = k w^2 + c w - I_r (1.01).
        let w = h.w + 1.0;
        let v4 = m.k * w * w + m.c * w - m.ir * 1.01;
        assert!(close(out.u4d[0], v4, 1e-5), "{} vs {v4}", out.u4d[0]);
        assert!(!out.saturated);
    }

    #[test]
    fn a_roll_torque_moves_rotors_2_and_4() {
        let (k, g, lim, m) = stage();
        let t_d = m.m * m.g;
        let inp = input(V4::zeros(), V4::zeros(), t_d, V3::new(-0.015, 0.0, 0.0));
        let (out, _) = step(&k, (&g, &m, None), &lim, &State::default(), &inp);
        // (100): the roll torque moves w2^2 and w4^2 by -+ u31 / (2 l b).
        let base = t_d / (4.0 * m.b);
        let roll = -0.015 / (2.0 * m.l * m.b);
        assert!(close(out.squares[1], base - roll, 1e-4));
        assert!(close(out.squares[3], base + roll, 1e-4));
        assert!(close(out.squares[0], base, 1e-5));
    }

    #[test]
    fn the_observer_finds_a_constant_d4_and_cancels_it() {
        // Propellers and motors at hover speed: f_4 + G_4 u_4 = 0, so the speeds hold only if
        // d_4 = 0. Feed the observer a propeller that accelerates with a constant d_4 = 20
        // rad/s^2 on top: it must converge with its bandwidth, 50 1/s (a 20 ms time constant:
        // within 1 % after 0.1 s), and (105) must then ask I_r d_4 less torque.
        let (k, g, lim, m) = stage();
        let lambda = Some(50.0);
        let h = m.hover();
        let d4 = 20.0;
        let mut w = h.w;
        let mut s = State::at(V4::repeat(w), lambda);
        let mut est = 0.0;
        for _ in 0..100 {
            let chi4 = V4::repeat(w);
            est = (s.z4 + chi4 * 50.0)[0];
            let inp = input(chi4, V4::repeat(h.we), m.m * m.g, V3::zeros());
            s = step(&k, (&g, &m, lambda), &lim, &s, &inp).1;
            // The true propeller: the hover balance plus d_4 (the drag changes with w).
            let f4 = -(m.k * w * w + m.c * w) / m.ir;
            let u4 = m.n * m.r / m.eta * h.we * h.we / m.ir;
            w += DT * (f4 + u4 + d4);
        }
        assert!((est - d4).abs() < 0.01 * d4, "{est}");
        // At the hover speed with the estimate d_4 in place, against no observer.
        let chi4 = V4::repeat(h.w);
        let inp = input(chi4, V4::repeat(h.we), m.m * m.g, V3::zeros());
        let plain = State::at(chi4, None);
        let (base, _) = step(&k, (&g, &m, None), &lim, &plain, &inp);
        let observed = State {
            z4: V4::repeat(d4) - chi4 * 50.0,
            ..plain
        };
        let (out, _) = step(&k, (&g, &m, lambda), &lim, &observed, &inp);
        assert!(
            close(base.u4d[0] - out.u4d[0], m.ir * d4, 1e-4),
            "{} {}",
            base.u4d[0],
            out.u4d[0]
        );
    }

    #[test]
    fn hold_keeps_the_integral() {
        let prev = State {
            int4: V4::repeat(1.0),
            l4: 0.1,
            rho4: 0.1,
            ..State::default()
        };
        let mut next = State {
            int4: V4::repeat(2.0),
            l4: 0.3,
            rho4: 0.05,
            ..State::default()
        };
        next.hold(&prev);
        assert_eq!((next.int4, next.l4, next.rho4), (prev.int4, 0.1, 0.05));
    }
}

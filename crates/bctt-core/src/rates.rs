//! Stage C, the body-rate virtual controller (83)-(93), with the torque levels (34)-(36) of
//! Proposition 1.
//!
//! Subsystem (11)-(13): body rates `chi_3 = [p, q, r]` driven by the torques `u_3` through
//! `G_3 = diag(1 / J)`. The desired rates from (79) are filtered by (91); (92) gives the torque
//! demand `v_3d`, saturated per axis by the levels (34)-(36) that the thrust `T_d` leaves, so
//! that every rotor square of (100) stays in `[0, (w^m)^2]`; `mu_3` of (93) compensates what
//! the saturation took. With [`crate::Options::yaw_desaturation`] the yaw level gives up a
//! share of itself while a motor voltage is at its top.

use crate::config::{
    Gains, Options, Priority, YAW_DESATURATION_ONSET_S, YAW_DESATURATION_RELEASE_S,
};
use crate::constraints::torque_levels;
use crate::law::{decay, decay_only, smooth_sign, zoh, zoh3, Adaptive, CommandFilter, V3};
use crate::limits::Limits;
use crate::model::NominalModel;
use crate::sat::{sat, sat_a};
use bctt_math::MinMax;

/// The stage's constants, computed once from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Consts {
    /// Filter (91), time constant `epsilon_3`.
    filter: CommandFilter,
    /// `e^(-dt / J_i)`: `mu_3` of (93) runs at the rate `G_3`.
    mu_decay: V3,
    /// `L_3` of (93).
    l: Adaptive,
    /// `rho_3` of (93).
    rho: Adaptive,
    /// `1 / epsilon` of `tanh(s / epsilon)`.
    inv_width: f32,
    /// `beta_3` of (92), 1/s.
    beta: f32,
    /// `J_x, J_y, J_z`, kg m^2: `G_3^-1`.
    inertia: V3,
    /// `1 / J`.
    inv_inertia: V3,
    /// `b / k`, 1/m.
    b_over_k: f32,
    /// `l / 2`, m.
    half_l: f32,
    /// Which axis claims the thrust margin first.
    priority: Priority,
    /// [`Options::yaw_robust`].
    yaw_robust: bool,
}

impl Consts {
    /// The constants of `g`, `o` and `m` for a period of `dt` s.
    pub fn new(g: &Gains, o: &Options, m: &NominalModel, dt: f32) -> Self {
        let inertia = V3::from(m.inertia);
        Self {
            filter: CommandFilter::new(g.filter_tc[2], dt),
            mu_decay: inertia.map(|j| decay(1.0 / j, dt)),
            l: Adaptive::new(g.gamma_l[2], g.kappa_l[2], dt),
            rho: Adaptive::new(g.gamma_rho[1], g.kappa_rho[1], dt),
            inv_width: 1.0 / g.tanh_width,
            beta: g.beta[1],
            inertia,
            inv_inertia: inertia.map(|j| 1.0 / j),
            b_over_k: m.b / m.k,
            half_l: 0.5 * m.l,
            priority: o.priority,
            yaw_robust: o.yaw_robust,
        }
    }

    /// These constants for the model `m`, where it differs from the one they were built for
    /// in the thrust factor `b` or the drag factor `k` alone (the identifications'): only
    /// `b / k` reads them. [`Consts::new`] of the new model, without its exponentials.
    pub fn rescaled(&self, m: &NominalModel) -> Self {
        Self {
            b_over_k: m.b / m.k,
            ..*self
        }
    }
}

/// The stage's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    /// `xbar_3d`, the filtered desired rates of (91), rad/s.
    pub xbar3: V3,
    /// `mu_3` of (93), rad/s.
    pub mu3: V3,
    /// `L_3` of (93).
    pub l3: f32,
    /// `rho_3` of (93).
    pub rho3: f32,
    /// The share of the yaw torque level of (34)-(36) given up now
    /// ([`crate::Options::yaw_desaturation`]), in `[0, 1)`.
    pub yaw_cut: f32,
}

impl State {
    /// At the measured rates `rates` (rad/s): `e_3` starts at zero.
    pub fn at(rates: V3) -> Self {
        Self {
            xbar3: rates,
            ..Self::default()
        }
    }

    /// Anti-windup while any torque saturates: `L_3` and `rho_3` may only decay.
    pub fn hold(&mut self, prev: &Self) {
        self.l3 = decay_only(self.l3, prev.l3);
        self.rho3 = decay_only(self.rho3, prev.rho3);
    }

    /// The sum of every value (see `position::State::sum`).
    pub fn sum(&self) -> f32 {
        self.xbar3.sum() + self.mu3.sum() + self.l3 + self.rho3 + self.yaw_cut
    }

    /// One period of [`crate::Options::yaw_desaturation`] `most` after the motor stage:
    /// while some motor voltage is at its top (`top`), the share of the yaw level given up
    /// grows towards `most` by `dt / YAW_DESATURATION_ONSET_S` a period; otherwise it falls
    /// towards zero by `dt / YAW_DESATURATION_RELEASE_S`.
    pub fn desaturate_yaw(&mut self, top: bool, most: f32, dt: f32) {
        self.yaw_cut = if top {
            (self.yaw_cut + dt / YAW_DESATURATION_ONSET_S).fmin(most)
        } else {
            (self.yaw_cut - dt / YAW_DESATURATION_RELEASE_S).fmax(0.0)
        };
    }
}

/// What the stage hands the propeller stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Output {
    /// `u_3d` of (50), saturated, N m.
    pub u3d: V3,
    /// `[roll, pitch, yaw]` demand `v_3id` outside its level (34)-(36).
    pub saturated: [bool; 3],
}

/// The stage's input.
pub(crate) struct Input {
    /// `chi_3`, the measured body rates, rad/s.
    pub rates: V3,
    /// `chi_3d` from (79), rad/s.
    pub chi3d: V3,
    /// `G_2^T s_2` from the Euler-angle stage, rad/s.
    pub coupling: V3,
    /// `T_d`, N: the levels (34)-(36) are what it leaves.
    pub t_d: f32,
    /// Yaw has yielded: no robust term on the yaw rate.
    pub yielded: bool,
}

/// One period of (88)-(93) and (34)-(36): the output and the next state.
#[inline(always)]
pub(crate) fn step_into(
    k: &Consts,
    g: &Gains,
    lim: &Limits,
    s: &State,
    x: &Input,
    next: &mut State,
) -> Output {
    let p3 = V3::from(g.p3);
    let (chi3, chi3d) = (&x.rates, &x.chi3d);
    let e3 = chi3 - s.xbar3 - s.mu3; // (89)
    let y3 = s.xbar3 + s.mu3 - chi3d; // (90)
    let s3 = e3; // (88)
    let xbar3_dot = (chi3d - s.xbar3) * k.filter.inv_eps; // (91), the filter's own derivative
    let mut th3 = s3.map(|v| smooth_sign(v, k.inv_width));
    if x.yielded || !k.yaw_robust {
        th3[2] = 0.0;
    }
    let j = &k.inertia;
    // (12).
    let f3 = V3::new(
        (j[1] - j[2]) / j[0] * chi3[1] * chi3[2],
        (j[2] - j[0]) / j[1] * chi3[0] * chi3[2],
        (j[0] - j[1]) / j[2] * chi3[0] * chi3[1],
    );
    // (92): G_3^-1 = diag(J).
    let v3d =
        (xbar3_dot - f3 - x.coupling - p3.component_mul(&s3) - k.inv_inertia.component_mul(&s.mu3)
            + y3 * k.beta
            - th3 * (s.l3 + s.rho3))
            .component_mul(j);
    // (34)-(36), (50), (83).
    let mut u3m = torque_levels(x.t_d, lim.t_max, k.b_over_k, k.half_l, k.priority, &v3d);
    // Yaw last against the motors' real top (`Options::yaw_desaturation`); exact without it.
    u3m[2] *= 1.0 - s.yaw_cut;
    let u3d = V3::from_fn(|i, _| sat(v3d[i], 0.0, u3m[i]));
    let g3 = V3::from_fn(|i, _| sat_a(v3d[i], 0.0, u3m[i]));
    let sigma3 = s3.dot(&th3);
    *next = State {
        // (93): mu_3' = G_3 (g_3 - v_3d - mu_3), exact per axis.
        mu3: V3::from_fn(|i, _| zoh(s.mu3[i], k.mu_decay[i], g3[i] - v3d[i])),
        l3: k.l.next(s.l3, sigma3),
        rho3: k.rho.next(s.rho3, sigma3),
        xbar3: zoh3(&s.xbar3, k.filter.decay, chi3d),
        yaw_cut: s.yaw_cut,
    };
    Output {
        u3d,
        saturated: core::array::from_fn(|i| u3d[i] != v3d[i]),
    }
}

/// [`step_into`], returning the next state: the stage's tests call it.
#[cfg(test)]
pub(crate) fn step(k: &Consts, g: &Gains, lim: &Limits, s: &State, x: &Input) -> (Output, State) {
    let mut next = *s;
    let out = step_into(k, g, lim, s, x, &mut next);
    (out, next)
}

#[cfg(test)]
mod tests {
    //! The stage alone, against values worked by hand from (88)-(93) and (36), with the
    //! baseline gains: P3 = 10, epsilon_3 = 0.01, roll/pitch first.
    use super::*;
    use crate::config::Config;
    use crate::testutil::{close, DT};

    fn stage() -> (Consts, Gains, Limits, NominalModel) {
        let m = NominalModel::consistent();
        let cfg = Config::try_new(m, Gains::baseline(), Options::baseline(), DT).unwrap();
        let k = Consts::new(cfg.gains(), cfg.options(), &m, DT);
        (k, *cfg.gains(), Limits::new(&m, 0.85, None), m)
    }

    fn at_hover(rates: [f32; 3], m: &NominalModel) -> Input {
        Input {
            rates: rates.into(),
            chi3d: V3::zeros(),
            coupling: V3::zeros(),
            t_d: m.m * m.g,
            yielded: false,
        }
    }

    #[test]
    fn a_roll_rate_by_hand() {
        let (k, g, lim, m) = stage();
        let (out, next) = step(
            &k,
            &g,
            &lim,
            &State::default(),
            &at_hover([0.1, 0.0, 0.0], &m),
        );
        // (89) e3 = [0.1, 0, 0] = s3 (88); chi_3d = 0, y3 = 0, f3 = 0 (q = r = 0);
        // (92) v_3d = J_x (-P3 s3) = 0.015 * -1 = -0.015 N m, inside its level (36).
        assert!(close(out.u3d[0], -0.015, 1e-4), "{out:?}");
        assert_eq!(out.saturated, [false; 3]);
        // (93): mu_3 = (1 - e^(-dt/Jx)) (g_3 - v_3d); g_3 = sat_a(v_3d; 0, u31m).
        let u31m = 0.5 * m.l * (m.m * m.g).fmin(m.thrust_max() - m.m * m.g);
        let g3 = u31m * libm::tanhf(-0.015 / u31m);
        let expect = (1.0 - libm::expf(-DT / 0.015)) * (g3 + 0.015);
        assert!(
            close(next.mu3[0], expect, 1e-3),
            "{} vs {expect}",
            next.mu3[0]
        );
    }

    #[test]
    fn a_torque_beyond_its_level_saturates_there() {
        let (k, g, lim, m) = stage();
        // 100 rad/s of roll rate asks for 15 N m; (36) allows (l/2) min(T_d, T_max - T_d).
        let (out, _) = step(
            &k,
            &g,
            &lim,
            &State::default(),
            &at_hover([100.0, 0.0, 0.0], &m),
        );
        let t_d = m.m * m.g;
        let level = 0.5 * m.l * t_d.fmin(lim.t_max - t_d);
        assert!(out.saturated[0], "{out:?}");
        assert!(close(out.u3d[0], -level, 1e-5), "{} vs {level}", out.u3d[0]);
    }

    #[test]
    fn the_cross_term_enters_92() {
        let (k, g, lim, m) = stage();
        let mut x = at_hover([0.0; 3], &m);
        x.coupling = V3::new(0.1, 0.0, 0.0);
        let (out, _) = step(&k, &g, &lim, &State::default(), &x);
        // v_31d = J_x (-G_2^T s_2) = -0.015 * 0.1.
        assert!(close(out.u3d[0], -0.0015, 1e-4), "{out:?}");
    }

    /// [`crate::Options::yaw_desaturation`]: a yaw torque demand beyond its level saturates at
    /// the level less the share given up, and the share follows the motors' top: it grows by
    /// `dt / YAW_DESATURATION_ONSET_S` a period up to the most, and falls by
    /// `dt / YAW_DESATURATION_RELEASE_S` once no voltage is at the top.
    #[test]
    fn a_yaw_level_gives_up_its_share_while_a_voltage_is_at_the_top() {
        let (k, g, lim, m) = stage();
        let spin = at_hover([0.0, 0.0, 100.0], &m);
        let (whole, _) = step(&k, &g, &lim, &State::default(), &spin);
        assert!(whole.saturated[2], "{whole:?}");
        let cut = State {
            yaw_cut: 0.5,
            ..State::default()
        };
        let (half, next) = step(&k, &g, &lim, &cut, &spin);
        assert!(half.saturated[2], "{half:?}");
        assert!(close(half.u3d[2], 0.5 * whole.u3d[2], 1e-6), "{half:?}");
        // Roll and pitch keep their levels; the share is carried to the next period.
        assert_eq!(half.u3d[0], whole.u3d[0]);
        assert_eq!(next.yaw_cut, 0.5);

        // `n` periods at the top voltage (`top`) or off it, with 0.8 of the level at most.
        let periods = |s: &mut State, n: usize, top: bool| {
            (0..n).for_each(|_| s.desaturate_yaw(top, 0.8, DT));
            s.yaw_cut
        };
        let mut s = State::default();
        let onset = libm::roundf(YAW_DESATURATION_ONSET_S / DT) as usize;
        let cut = periods(&mut s, onset / 2, true);
        assert!(close(cut, 0.5, 1e-3), "{cut}");
        assert_eq!(
            periods(&mut s, onset, true),
            0.8,
            "at most the share asked for"
        );
        let release = libm::roundf(YAW_DESATURATION_RELEASE_S / DT) as usize;
        let cut = periods(&mut s, release / 2, false);
        assert!(close(cut, 0.3, 1e-3), "{cut}");
        periods(&mut s, release, false);
        assert_eq!(s.yaw_cut, 0.0, "all of it taken back");
        assert!(s.sum().is_finite());
    }
}

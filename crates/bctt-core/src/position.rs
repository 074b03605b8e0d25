//! Stage A, the position virtual controller (58)-(70), and the thrust and attitude extraction
//! (73)-(74) that turns its acceleration demand into `T_d`, `phi_d` and `theta_d`.
//!
//! Subsystem (4)-(7): `chi_11` position and `chi_12` velocity (earth frame, z up), input
//! `u_1 = R e_3 T / m`. The virtual velocity (68) is filtered by (66); the velocity surface
//! (69) gives `v_1d`, saturated by the levels (51) of Proposition 1 (`u_11d`, `u_12d` within
//! `+-4 b (w^m)^2 / m`, `u_13d` within `[0, 4 b (w^m)^2 / m]`), and `mu_1` of (70) compensates
//! what the saturation took.

use crate::config::{Extraction, Gains, Options};
use crate::constraints::{extract_at, Attitude};
use crate::io::{Measurement, Reference};
use crate::law::{decay, decay_only, feed_forward, smooth_sign, zoh3, Adaptive, CommandFilter, V3};
use crate::limits::Limits;
use crate::model::NominalModel;
use crate::sat::{sat, sat_a};
use bctt_math::MinMax;

/// The stage's constants, computed once from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Consts {
    /// Filter (66), time constant `epsilon_1`.
    filter: CommandFilter,
    /// `e^(-dt)`: `mu_1` of (70) has unit rate.
    mu_decay: f32,
    /// `L_1` of (70).
    l: Adaptive,
    /// `rho_1` of (70).
    rho: Adaptive,
    /// `1 / epsilon` of `tanh(s / epsilon)`.
    inv_width: f32,
    /// `1 / m`, 1/kg.
    inv_m: f32,
    /// Control period, s.
    dt: f32,
    /// Thrust shared vertical-first up to this many g ([`Options::vertical_priority`]).
    vertical_priority: Option<f32>,
    /// How (74) is evaluated.
    extraction: Extraction,
    /// The largest desired roll or pitch, rad.
    max_tilt: f32,
    /// The force observer's gains per period ([`Options::force_observer`] `w`):
    /// `2 w dt` (1) and `w^2 dt` (1/s).
    observer: Option<[f32; 2]>,
}

impl Consts {
    /// The constants of `g`, `o` and `m` for a period of `dt` s.
    pub fn new(g: &Gains, o: &Options, m: &NominalModel, dt: f32) -> Self {
        Self {
            filter: CommandFilter::new(g.filter_tc[0], dt),
            mu_decay: decay(1.0, dt),
            l: Adaptive::new(g.gamma_l[0], g.kappa_l[0], dt),
            rho: Adaptive::new(g.gamma_rho[0], g.kappa_rho[0], dt),
            inv_width: 1.0 / g.tanh_width,
            inv_m: 1.0 / m.m,
            dt,
            vertical_priority: o.vertical_priority,
            extraction: o.extraction,
            max_tilt: o.max_tilt,
            observer: o.force_observer.map(|w| [2.0 * w * dt, w * w * dt]),
        }
    }
}

/// The stage's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    /// `xbar_12d`, the filtered virtual velocity of (66), m/s.
    pub xbar12: V3,
    /// `mu_1` of (70), m/s.
    pub mu1: V3,
    /// `int e_11 dt` of (67), m s.
    pub int11: V3,
    /// `int e_12 dt` of (67), m.
    pub int12: V3,
    /// `L_1` of (70).
    pub l1: f32,
    /// `rho_1` of (70).
    pub rho1: f32,
    /// The force observer's velocity, m/s, and its estimate `d1_hat`, m/s^2.
    pub v_hat: V3,
    pub d1_hat: V3,
}

impl State {
    /// At rest on the measured velocity `velocity` (m/s): `e_12` starts at zero, and the
    /// force observer on the velocity with `d1_hat = 0`.
    pub fn at(velocity: V3) -> Self {
        Self {
            xbar12: velocity,
            v_hat: velocity,
            ..Self::default()
        }
    }

    /// Anti-windup while the position levels (51) or the thrust cap saturate: the integrals
    /// hold, `L_1` and `rho_1` may only decay.
    pub fn hold(&mut self, prev: &Self) {
        self.int11 = prev.int11;
        self.int12 = prev.int12;
        self.l1 = decay_only(self.l1, prev.l1);
        self.rho1 = decay_only(self.rho1, prev.rho1);
    }

    /// The sum of every value: finite exactly when they all are and it does not overflow
    /// (`io::finite`); the controller checks its whole state's in one comparison.
    pub fn sum(&self) -> f32 {
        self.xbar12.sum()
            + self.mu1.sum()
            + self.int11.sum()
            + self.int12.sum()
            + self.v_hat.sum()
            + self.d1_hat.sum()
            + self.l1
            + self.rho1
    }
}

/// What the stage hands the Euler-angle stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Output {
    /// `T_d`, `phi_d`, `theta_d` of (74) and whether `m |u_1d|` exceeded the thrust cap.
    pub attitude: Attitude,
    /// Some `v_1id` outside its level of (51).
    pub saturated: bool,
}

/// The stage's input: the measured position and velocity, the reference, and the yaw (74)
/// extracts with.
pub(crate) struct Input<'a> {
    /// `chi_11`, m.
    pub position: V3,
    /// `chi_12`, m/s.
    pub velocity: V3,
    /// `chi_11d` and its derivative.
    pub reference: &'a Reference,
    /// The yaw of the extraction (74), rad: `psi_d`, or the measured yaw.
    pub psi: f32,
    /// `(sin psi, cos psi)`, for (74) and the attitude rate fed forward.
    pub psi_sc: (f32, f32),
    /// What the force observer needs: the thrust acceleration `R e_3 b sum(chi_4^2) / m`
    /// of the measured attitude and propeller speeds, m/s^2 (zero without the observer).
    pub thrust_accel: V3,
    /// Feed the reference acceleration past (66) ([`Options::reference_feedforward`]).
    pub feedforward: bool,
    /// The model: `m` of (73)-(74), drag and gravity of (5).
    pub model: &'a NominalModel,
}

impl<'a> Input<'a> {
    /// The input of `meas` and `r` under the options `o`, with the yaw of the extraction
    /// chosen by [`Options::yaw_from_measurement`].
    /// `tilt_sc` holds the sines and cosines of the measured roll and pitch.
    pub fn of(
        meas: &Measurement,
        r: &'a Reference,
        o: &Options,
        model: &'a NominalModel,
        tilt_sc: &[(f32, f32); 2],
    ) -> Self {
        let psi = if o.yaw_from_measurement {
            meas.euler[2]
        } else {
            r.yaw
        };
        let psi_sc = bctt_math::sincos(psi);
        let thrust_accel = if o.force_observer.is_some() {
            let yaw_sc = if o.yaw_from_measurement {
                psi_sc
            } else {
                bctt_math::sincos(meas.euler[2])
            };
            let squares: f32 = meas.prop.iter().map(|w| w * w.abs()).sum();
            thrust_direction(tilt_sc, yaw_sc) * (model.b * squares / model.m)
        } else {
            V3::zeros()
        };
        Self {
            position: meas.position.into(),
            velocity: meas.velocity.into(),
            reference: r,
            psi,
            psi_sc,
            thrust_accel,
            feedforward: o.reference_feedforward.is_some(),
            model,
        }
    }
}

/// One period of (63)-(70) and (73)-(74): the output and the next state.
#[inline(always)]
pub(crate) fn step_into(
    k: &Consts,
    g: &Gains,
    lim: &Limits,
    s: &State,
    x: &Input,
    next: &mut State,
) -> Output {
    let (p11, p12) = (V3::from(g.p11), V3::from(g.p12));
    let (k11, k12) = (V3::from(g.k11), V3::from(g.k12));
    let (chi11, chi12) = (&x.position, &x.velocity);
    // (63), (64), (67): errors and integral sliding surfaces.
    let e11 = chi11 - V3::from(x.reference.position);
    let s11 = e11 + k11.component_mul(&s.int11);
    let e12 = chi12 - s.xbar12 - s.mu1;
    // (68): the virtual velocity.
    let chi12d =
        -p11.component_mul(&s11) + V3::from(x.reference.velocity) - k11.component_mul(&e11) - e12;
    // (66): the filter's own derivative, (chi_12d - xbar_12d) / epsilon_1. Fed forward, the
    // reference's own derivative `chi_11d''` is added: (66) then filters only the feedback
    // part `chi_12d - chi_11d'` of (68), and `chi_11d'` passes without lag.
    let mut xbar12_dot = (chi12d - s.xbar12) * k.filter.inv_eps;
    let mut xbar12 = zoh3(&s.xbar12, k.filter.decay, &chi12d);
    if x.feedforward {
        let ff = V3::from(x.reference.acceleration);
        feed_forward(&mut xbar12_dot, &mut xbar12, &ff, k.dt);
    }
    let s12 = e12 + k12.component_mul(&s.int12);
    // (5) with the errata: drag opposes motion, gravity not divided by m.
    let drag = &x.model.drag;
    let f1 = V3::new(
        -k.inv_m * drag[0] * chi12[0] * chi12[0].abs(),
        -k.inv_m * drag[1] * chi12[1] * chi12[1].abs(),
        -k.inv_m * drag[2] * chi12[2] * chi12[2].abs() - x.model.g,
    );
    let th12 = s12.map(|v| smooth_sign(v, k.inv_width));
    let d1 = if k.observer.is_some() {
        s.d1_hat
    } else {
        V3::zeros()
    };
    let a_model = x.thrust_accel + f1;
    let (v_hat, d1_hat) = observe_force(k, (s.v_hat, d1), chi12, &a_model);
    // (69), less the observed d1.
    let v1d = -p12.component_mul(&s12) - f1 + xbar12_dot
        - s.mu1
        - k12.component_mul(&e12)
        - th12 * (s.l1 + s.rho1)
        - d1;
    // (51) and (58): saturated and smooth desired position control.
    let lv = lim.u1_level;
    let centres = V3::new(0.0, 0.0, 0.5 * lv);
    let ranges = V3::new(lv, lv, 0.5 * lv);
    let mut u1d = V3::from_fn(|i, _| sat(v1d[i], centres[i], ranges[i]));
    let g1 = V3::from_fn(|i, _| sat_a(v1d[i], centres[i], ranges[i]));
    if let Some(tiers) = k.vertical_priority {
        share_vertical_first(&mut u1d, tiers * x.model.g, lim.t_cap * k.inv_m);
    }
    let sigma1 = s12.dot(&th12);
    *next = State {
        // (70), stepped exactly: mu_1' = -mu_1 + (g_1 - v_1d).
        mu1: zoh3(&s.mu1, k.mu_decay, &(g1 - v1d)),
        l1: k.l.next(s.l1, sigma1),
        rho1: k.rho.next(s.rho1, sigma1),
        xbar12,
        int11: s.int11 + e11 * k.dt,
        int12: s.int12 + e12 * k.dt,
        v_hat,
        d1_hat,
    };
    // (73)-(74).
    let yaw = (x.psi, x.psi_sc);
    let attitude = extract_at(&u1d, yaw, x.model.m, lim.t_cap, k.extraction, k.max_tilt);
    Output {
        attitude,
        saturated: u1d != v1d,
    }
}

/// [`step_into`], returning the next state: the stage's tests call it.
#[cfg(test)]
pub(crate) fn step(k: &Consts, g: &Gains, lim: &Limits, s: &State, x: &Input) -> (Output, State) {
    let mut next = *s;
    let out = step_into(k, g, lim, s, x, &mut next);
    (out, next)
}

/// The unit thrust direction `R e_3` of (4)-(7) at the roll and pitch of sines and cosines
/// `tilt_sc` and the yaw of `yaw_sc`.
#[inline(always)]
fn thrust_direction(tilt_sc: &[(f32, f32); 2], (spsi, cpsi): (f32, f32)) -> V3 {
    let [(sphi, cphi), (sth, cth)] = *tilt_sc;
    V3::new(
        cphi * sth * cpsi + sphi * spsi,
        cphi * sth * spsi - sphi * cpsi,
        cphi * cth,
    )
}

/// The force observer ([`Options::force_observer`] `w`): an extended-state observer (the
/// ADRC form) on the velocity (4)-(7), with the unknown acceleration as its second state:
///
/// `v_hat' = a_model + d1_hat + 2 w (chi_12 - v_hat)`, `d1_hat' = w^2 (chi_12 - v_hat)`,
///
/// where `a_model` is the model's acceleration, the thrust of the measured attitude and
/// propeller speeds plus `f_1` of (5). The estimate follows whatever accelerates the vehicle
/// beyond the model (d1, and every error of thrust, mass and drag) through two poles at `w`,
/// critically damped, with no derivative of a measurement: velocity noise reaches `d1_hat`
/// falling as `w^2 / s` above `w`. Stepped by Euler at the control period. Takes
/// `(v_hat, d1_hat)` and returns the next; without the observer, the same.
#[inline(always)]
fn observe_force(k: &Consts, (v_hat, d1): (V3, V3), chi12: &V3, a_model: &V3) -> (V3, V3) {
    match k.observer {
        Some([g1, g2]) => {
            let e = chi12 - v_hat;
            (v_hat + (a_model + d1) * k.dt + e * g1, d1 + e * g2)
        }
        None => (v_hat, d1),
    }
}

/// The largest share of the thrust cap the vertical tier of [`share_vertical_first`] takes:
/// the horizontal tier keeps `sqrt(1 - 0.95^2)` = 31 % of the cap, about 18 degrees of tilt.
const VERTICAL_TIER_MAX: f32 = 0.95;

/// Share the acceleration `a_max` (m/s^2) the thrust cap allows in three tiers: the vertical
/// demand up to `first` (m/s^2), then the horizontal demand, then the rest of the vertical.
/// A climb then never takes the authority to steer, and steering never drops the vehicle.
fn share_vertical_first(u1d: &mut V3, first: f32, a_max: f32) {
    let first = u1d[2].fmin(first).fmin(VERTICAL_TIER_MAX * a_max);
    let lat_max = bctt_math::sqrt((a_max * a_max - first * first).fmax(0.0));
    let lat = bctt_math::norm2(u1d[0], u1d[1]);
    if lat > lat_max {
        let shrink = lat_max / lat;
        u1d[0] *= shrink;
        u1d[1] *= shrink;
    }
    let lat = lat.fmin(lat_max);
    u1d[2] = u1d[2].fmin(bctt_math::sqrt((a_max * a_max - lat * lat).fmax(0.0)));
}

#[cfg(test)]
mod tests {
    //! The stage alone, against values worked by hand from (63)-(70) and (74), with the
    //! baseline gains: P11 = P12 = 1, K11 = K12 = 0.01, epsilon_1 = 0.5.
    use super::*;
    use crate::config::Config;
    use crate::law::zoh;
    use crate::testutil::{close, DT};

    fn stage() -> (Consts, Gains, Limits, NominalModel) {
        let m = NominalModel::consistent();
        let cfg = Config::try_new(m, Gains::baseline(), Options::baseline(), DT).unwrap();
        let k = Consts::new(cfg.gains(), cfg.options(), &m, DT);
        let lim = Limits::new(&m, cfg.options().thrust_reserve, None);
        (k, *cfg.gains(), lim, m)
    }

    fn input<'a>(r: &'a Reference, m: &'a NominalModel) -> Input<'a> {
        Input {
            position: V3::new(0.0, 0.0, 2.0),
            velocity: V3::zeros(),
            reference: r,
            psi: r.yaw,
            psi_sc: bctt_math::sincos(r.yaw),
            thrust_accel: V3::zeros(),
            feedforward: false,
            model: m,
        }
    }

    #[test]
    fn the_reference_acceleration_is_fed_past_the_filter() {
        let (k, g, lim, m) = stage();
        // On the reference, accelerating at 2 m/s^2 in x: the paper's (66) does not see the
        // acceleration; fed forward, (69) adds it to v_1d and the filter state moves with it.
        let mut r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        r.acceleration[0] = 2.0;
        let off = input(&r, &m);
        let on = Input {
            feedforward: true,
            ..input(&r, &m)
        };
        let (a, next_a) = step(&k, &g, &lim, &State::default(), &off);
        let (b, next_b) = step(&k, &g, &lim, &State::default(), &on);
        assert_eq!(a.attitude.theta_d, 0.0);
        // v_1d = [2, 0, g]: theta_d = atan2(2, g).
        assert!(
            close(b.attitude.theta_d, bctt_math::atan2(2.0, m.g), 1e-5),
            "{b:?}"
        );
        assert!(close(next_b.xbar12[0] - next_a.xbar12[0], 2.0 * DT, 1e-6));
    }

    #[test]
    fn the_force_observer_finds_an_unexplained_acceleration_and_cancels_it() {
        // A vehicle at hover thrust whose velocity grows at 1 m/s^2 in x that the model does
        // not explain: after 2 s, ten time constants of the observer's two poles at 10 1/s,
        // d1_hat is within 1e-3 of it, and (69) asks for that much less acceleration.
        let (mut k, g, lim, m) = stage();
        k.observer = Some([2.0 * 10.0 * DT, 100.0 * DT]);
        let r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        let hover = V3::new(0.0, 0.0, m.g);
        let mut s = State::at(V3::zeros());
        let mut v = V3::zeros();
        for _ in 0..2000 {
            let x = Input {
                velocity: v,
                thrust_accel: hover,
                ..input(&r, &m)
            };
            s = step(&k, &g, &lim, &s, &x).1;
            v[0] += DT;
        }
        assert!((s.d1_hat[0] - 1.0).abs() < 1e-3, "{s:?}");
        assert!(
            s.d1_hat[1].abs() < 1e-6 && s.d1_hat[2].abs() < 1e-3,
            "{s:?}"
        );
        // Without the observer the same state leaves (69) as the paper has it.
        let at = State {
            d1_hat: V3::new(1.0, 0.0, 0.0),
            ..State::default()
        };
        let off = step(&stage().0, &g, &lim, &at, &input(&r, &m)).0;
        let on = step(&k, &g, &lim, &at, &input(&r, &m)).0;
        assert!(off.attitude.theta_d.abs() < 1e-6, "{off:?}");
        assert!(
            close(on.attitude.theta_d, bctt_math::atan2(-1.0, m.g), 1e-4),
            "{on:?}"
        );
    }

    #[test]
    fn hover_asks_for_its_weight() {
        let (k, g, lim, m) = stage();
        let r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        let (out, next) = step(&k, &g, &lim, &State::default(), &input(&r, &m));
        // (69) with every error zero: v_1d = -f_1 = [0, 0, g], so T_d = m g (74).
        assert!(close(out.attitude.t_d, m.m * m.g, 1e-6), "{out:?}");
        assert_eq!((out.attitude.phi_d, out.attitude.theta_d), (0.0, 0.0));
        assert!(!out.saturated && !out.attitude.saturated);
        // Nothing moves but mu_1, by what the smooth saturation g_1 of (58) differs from
        // v_1d at the middle of its range: below 1e-6 m/s.
        assert_eq!(
            State {
                mu1: V3::zeros(),
                ..next
            },
            State::default()
        );
        assert!(next.mu1.norm() < 1e-6, "{next:?}");
    }

    #[test]
    fn one_metre_off_in_x_by_hand() {
        let (k, g, lim, m) = stage();
        // x one metre ahead of the reference, at rest.
        let mut r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        r.position[0] = -1.0;
        let (out, next) = step(&k, &g, &lim, &State::default(), &input(&r, &m));
        // (63) e11 = [1, 0, 0]; (67) s11 = e11; (68) chi_12d = -(P11 + K11) e11 = -1.01;
        // (66) xbar'_12d = -1.01 / 0.5 = -2.02; (69) v_1d = [-2.02, 0, g].
        let v1 = [-2.02f32, 0.0, m.g];
        let norm = bctt_math::sqrt(v1[0] * v1[0] + v1[2] * v1[2]);
        let a = out.attitude;
        assert!(close(a.t_d, m.m * norm, 1e-5), "{}", a.t_d); // 6.5077 N
        assert!(close(a.t_d, 6.5077, 1e-4));
        // Nonsingular (74) with psi_d = 0: phi_d = 0, theta_d = atan2(-2.02, g) = -0.20315.
        assert!(a.phi_d.abs() < 1e-7);
        assert!(close(a.theta_d, bctt_math::atan2(-2.02, m.g), 1e-5));
        assert!(close(a.theta_d, -0.203_15, 1e-4), "{}", a.theta_d);
        // The filter (66) moved by (1 - e^(-dt/0.5)) of the way to chi_12d, and the integral
        // of (67) by e11 dt.
        let f = 1.0 - libm::expf(-DT / 0.5);
        assert!(close(next.xbar12[0], -1.01 * f, 1e-5));
        assert!(close(next.int11[0], DT, 1e-6));
    }

    #[test]
    fn vertical_first_keeps_the_cap_and_leaves_room_sideways() {
        let (mut k, g, lim, m) = stage();
        k.vertical_priority = Some(1.1);
        // Far below and far aside: both demands saturate.
        let r = Reference::hover([50.0, 0.0, 100.0], 0.0);
        let (out, _) = step(&k, &g, &lim, &State::default(), &input(&r, &m));
        let cap = 0.85 * m.thrust_max();
        assert!(out.attitude.t_d <= cap * (1.0 + 1e-6), "{out:?}");
        assert!(out.saturated && !out.attitude.saturated);
        // The vertical tier gets 1.1 g, the rest goes sideways: a pitch toward +x.
        let lateral = bctt_math::sqrt((cap / m.m).powi(2) - (1.1 * m.g).powi(2));
        let theta = bctt_math::atan2(lateral, 1.1 * m.g);
        assert!((out.attitude.theta_d - theta).abs() < 1e-3, "{out:?}");
    }

    #[test]
    fn the_vertical_tier_leaves_room_to_steer_when_it_reaches_the_cap() {
        // A vertical tier of 2 g against a cap of 1.5 g: the tier takes 95 % of the cap and
        // the lateral demand gets the rest, sqrt(1 - 0.95^2) of it, instead of nothing.
        let g = 9.81;
        let a_max = 1.5 * g;
        let mut u = V3::new(20.0, 0.0, 30.0);
        share_vertical_first(&mut u, 2.0 * g, a_max);
        assert!(close(u[2], 0.95 * a_max, 1e-5), "{u:?}");
        let lateral = a_max * bctt_math::sqrt(1.0 - 0.95 * 0.95);
        assert!(close(u[0], lateral, 1e-3), "{u:?}");
        assert!(close(u.norm(), a_max, 1e-5), "{u:?}");
    }

    #[test]
    fn hold_keeps_the_integrals_and_lets_the_estimates_only_decay() {
        let prev = State {
            int11: V3::new(1.0, 2.0, 3.0),
            l1: 0.5,
            rho1: 0.5,
            ..State::default()
        };
        let mut next = State {
            int11: V3::new(9.0, 9.0, 9.0),
            l1: 0.7,
            rho1: 0.2,
            ..State::default()
        };
        next.hold(&prev);
        assert_eq!(next.int11, prev.int11);
        assert_eq!((next.l1, next.rho1), (0.5, 0.2));
        assert!(next.sum().is_finite());
        next.mu1[1] = f32::NAN;
        assert!(!next.sum().is_finite());
    }

    #[test]
    fn mu1_follows_70_exactly() {
        let (k, g, lim, m) = stage();
        // Ten metres below: v_13d exceeds its level and mu_1 takes (g_1 - v_1d) at unit rate.
        let r = Reference::hover([0.0, 0.0, 12.0], 0.0);
        let (out, next) = step(&k, &g, &lim, &State::default(), &input(&r, &m));
        assert!(out.saturated);
        let f = 1.0 - libm::expf(-DT);
        assert!(
            next.mu1[2] < 0.0 && next.mu1[2] > -f * 20.0,
            "{:?}",
            next.mu1
        );
        assert_eq!(zoh(0.0, k.mu_decay, 1.0), 1.0 - k.mu_decay);
    }
}

//! The BCTTC controller: five sub-controllers in cascade within one [`Bctt::step`].

use crate::config::{Config, Gains};
use crate::constraints::{extract, rotor_squares, torque_levels};
use crate::sat::{esc, sat, sat_a};
use core::fmt;
use nalgebra::{Matrix3, Vector3, Vector4};

type V3 = Vector3<f32>;
type V4 = Vector4<f32>;

/// A full-state measurement (the paper's controller is full-state feedback).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Measurement {
    /// `chi_11`: position, earth frame, z up, m.
    pub position: [f32; 3],
    /// `chi_12`: velocity, earth frame, m/s.
    pub velocity: [f32; 3],
    /// `chi_2`: roll, pitch, yaw, rad. Roll and pitch must lie strictly inside (-pi/2, pi/2)
    /// (Assumption 1); yaw may be any finite angle.
    pub euler: [f32; 3],
    /// `chi_3`: body rates p, q, r, rad/s.
    pub rates: [f32; 3],
    /// `chi_4`: propeller speeds, rad/s.
    pub prop: [f32; 4],
    /// `chi_5`: motor speeds, rad/s.
    pub motor: [f32; 4],
}

impl Measurement {
    /// At rest at `position`, level, propellers at `w` and motors at `we`.
    pub fn at_rest(position: [f32; 3], w: f32, we: f32) -> Self {
        Self {
            position,
            prop: [w; 4],
            motor: [we; 4],
            ..Self::default()
        }
    }
}

/// One sample of the reference trajectory (Assumption 2: bounded with bounded derivatives).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Reference {
    /// `chi_11d`: desired position, m.
    pub position: [f32; 3],
    /// `chi_11d'`: its derivative, m/s (the feed-forward of (68)).
    pub velocity: [f32; 3],
    /// `chi_11d''`: its second derivative, m/s^2 (used by no stage of the BCTTC, which filters
    /// instead; offered to other controllers).
    pub acceleration: [f32; 3],
    /// `psi_d`: desired yaw, rad.
    pub yaw: f32,
    /// `psi_d'`: its derivative, rad/s.
    pub yaw_rate: f32,
}

impl Reference {
    /// Hold `position` at yaw `yaw` (rad).
    pub fn hover(position: [f32; 3], yaw: f32) -> Self {
        Self {
            position,
            yaw,
            ..Self::default()
        }
    }
}

/// Which input was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Signal {
    /// `Measurement::position`.
    Position,
    /// `Measurement::velocity`.
    Velocity,
    /// `Measurement::euler`.
    Euler,
    /// `Measurement::rates`.
    Rates,
    /// `Measurement::prop`.
    Prop,
    /// `Measurement::motor`.
    Motor,
    /// Any field of the [`Reference`].
    Reference,
    /// The supply voltage given to [`Bctt::set_supply_voltage`].
    Supply,
    /// An internal value overflowed (inputs finite but so large that the control law did not
    /// stay finite).
    Internal,
}

/// Why a step was refused. The controller's state is left exactly as it was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum StepError {
    /// A NaN or infinite input, or an overflow inside the step.
    NonFinite(Signal),
    /// Finite but outside the model's domain: |roll| or |pitch| >= pi/2, where `G_2` of (9) is
    /// singular (Assumption 1).
    OutOfDomain(Signal),
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite(s) => write!(f, "non-finite {s:?}"),
            Self::OutOfDomain(s) => write!(f, "{s:?} outside the model's domain"),
        }
    }
}

impl core::error::Error for StepError {}

/// Which stages hit their saturation this step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Saturation {
    /// Some `v_1id` outside its level of (51).
    pub position: bool,
    /// `m |u_1d|` above the thrust cap, (74).
    pub thrust: bool,
    /// `[roll, pitch, yaw]` torque demand `v_3id` outside its level of (34)-(36), (50).
    pub torque: [bool; 3],
    /// Some `v_4id` outside its level of (49).
    pub propeller: bool,
    /// Some `v_5i` outside the ESC input range `[0, u_5^m]`.
    pub voltage: bool,
}

/// The output of one step: the motor commands and what led to them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Command {
    /// The four nominal armature voltages `v_5` of (112), V, inside `[0, u_5^m]` (and below the
    /// supply given to [`Bctt::set_supply_voltage`]).
    pub voltages: [f32; 4],
    /// Desired thrust `T_d`, N.
    pub t_d: f32,
    /// `chi_2d = [phi_d, theta_d, psi_d]`, rad.
    pub chi2d: [f32; 3],
    /// `chi_3d = u_2d` of (79), rad/s.
    pub chi3d: [f32; 3],
    /// Saturated torque demand `u_3d` of (50), N m.
    pub u3d: [f32; 3],
    /// Radicands of (100) before any clamp, rad^2/s^2.
    pub rotor_squares: [f32; 4],
    /// `chi_4d` of (100), rad/s.
    pub chi4d: [f32; 4],
    /// Saturated propeller torque demand `u_4d` of (49), N m.
    pub u4d: [f32; 4],
    /// `chi_5d = sqrt(eta u_4d / (n r))`, rad/s.
    pub chi5d: [f32; 4],
    /// Saturation flags.
    pub saturation: Saturation,
    /// Whether yaw is tracked or has yielded ([`crate::YawYield`]).
    pub yaw_mode: YawMode,
}

/// What the yaw channel is doing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum YawMode {
    /// Tracking `psi_d`.
    #[default]
    Tracking,
    /// Yielded: body yaw rate held at zero, yaw left to settle where the disturbances put it.
    Yielded,
}

/// The limits of Proposition 1 for the voltage the battery can deliver: recomputed when the
/// measured supply changes ([`Bctt::set_supply_voltage`]), so that no level asks for more than
/// the battery gives.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Limits {
    /// Top of the ESC input range: `min(u_5^m, supply)`, V.
    u_top: f32,
    /// Motor speed bound `w_e^m`: the rated speed, or the steady speed the supply reaches.
    we_max: f32,
    /// `4 b (w^m)^2` with `w^m` the propeller speed that motor bound holds, N.
    t_max: f32,
    /// `reserve * t_max`, N.
    t_cap: f32,
    /// Level of u_11d, u_12d and half-range of u_13d: `4 b (w^m)^2 / m` (51).
    u1_level: f32,
    /// `(w^m)^2`.
    w_max_sq: f32,
    /// `n r (w_e^m)^2 / eta` (31).
    u4_max: f32,
    /// Applied voltage that holds `w_e^m` against the nominal load, V.
    v_hold_we_max: f32,
}

impl Limits {
    /// The limits for a supply of `supply_v` volts (`None`: the rated ESC range).
    fn new(m: &crate::NominalModel, reserve: f32, supply_v: Option<f32>) -> Self {
        let u_top = supply_v.map_or(m.u_max, |v| v.min(m.u_max));
        let applied = (u_top - m.u_dead).max(0.0);
        // Steady motor speed at `applied`: C_e eta w + (R_a n r / C_m) w^2 = applied.
        let a = m.ra * m.n * m.r / m.cm;
        let b = m.ce * m.eta;
        let we_ss = 2.0 * applied / (b + libm::sqrtf(b * b + 4.0 * a * applied));
        let we_max = m.we_max.min(we_ss);
        // Propeller speed that motor speed holds: k w^2 + c w = (n r / eta) w_e^2.
        let load = m.n * m.r / m.eta * we_max * we_max;
        let w_ss = 2.0 * load / (m.c + libm::sqrtf(m.c * m.c + 4.0 * m.k * load));
        let w_max = m.w_max.min(w_ss);
        let t_max = 4.0 * m.b * w_max * w_max;
        Self {
            u_top,
            we_max,
            t_max,
            t_cap: reserve * t_max,
            u1_level: t_max / m.m,
            w_max_sq: w_max * w_max,
            u4_max: m.n * m.r * we_max * we_max / m.eta,
            v_hold_we_max: m.steady_voltage(we_max),
        }
    }
}

/// Constants of the discrete-time laws, computed once from the configuration.
///
/// Every first-order law `x' = a (u - x)` is stepped with its exact zero-order-hold form
/// `x+ = e^(-a dt) x + (1 - e^(-a dt)) u`; `decay` holds the `e^(-a dt)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Consts {
    /// `1 / epsilon_i`, the filters' own derivative gains.
    inv_eps: [f32; 5],
    /// `e^(-dt / epsilon_i)`, filters (66), (75), (91), (101), (108).
    filt: [f32; 5],
    /// `e^(-dt)`, mu_1 of (70).
    mu1: f32,
    /// `e^(-dt / J_i)`, mu_3 of (93) (rate G_3).
    mu3: V3,
    /// `e^(-dt / I_r)`, mu_4 of (106) (rate G_4 = 1/I_r, 16 667 1/s for the consistent set).
    mu4: f32,
    /// `e^(-dt G_5)`, mu_5 of (113).
    mu5: f32,
    /// `e^(-gamma_i1 dt)` for L_1..L_5 and their targets' gains `kappa_Li / gamma_i1`.
    l_decay: [f32; 5],
    l_gain: [f32; 5],
    /// The same for rho_1, rho_3, rho_4.
    rho_decay: [f32; 3],
    rho_gain: [f32; 3],
    inv_width: f32,
    beta: [f32; 4],
    /// Model terms.
    inv_m: f32,
    drag: V3,
    inertia: V3,
    inv_inertia: V3,
    /// The supply-dependent limits.
    lim: Limits,
    b_over_k: f32,
    half_l: f32,
    /// `eta / (n r)`, for `chi_5d` from (16).
    eta_over_nr: f32,
    inv_ir: f32,
    g5: f32,
    inv_jeq: f32,
    /// `C_m C_e eta / R_a`.
    back_emf: f32,
    /// `1 / (G_5 dt)`, V per rad/s.
    inv_g5_dt: f32,
    nr: f32,
}

impl Consts {
    fn new(cfg: &Config) -> Self {
        let m = cfg.model();
        let g: &Gains = cfg.gains();
        let dt = cfg.dt();
        let e = |rate: f32| libm::expf(-rate * dt);
        let inertia = V3::from(m.inertia);
        Self {
            inv_eps: g.filter_tc.map(|t| 1.0 / t),
            filt: g.filter_tc.map(|t| e(1.0 / t)),
            mu1: e(1.0),
            mu3: inertia.map(|j| e(1.0 / j)),
            mu4: e(1.0 / m.ir),
            mu5: e(m.g5()),
            l_decay: g.gamma_l.map(e),
            l_gain: core::array::from_fn(|i| g.kappa_l[i] / g.gamma_l[i]),
            rho_decay: g.gamma_rho.map(e),
            rho_gain: core::array::from_fn(|i| g.kappa_rho[i] / g.gamma_rho[i]),
            inv_width: 1.0 / g.tanh_width,
            beta: g.beta,
            inv_m: 1.0 / m.m,
            drag: m.drag.into(),
            inertia,
            inv_inertia: inertia.map(|j| 1.0 / j),
            lim: Limits::new(m, cfg.options().thrust_reserve, None),
            b_over_k: m.b / m.k,
            half_l: 0.5 * m.l,
            eta_over_nr: m.eta / (m.n * m.r),
            inv_ir: 1.0 / m.ir,
            g5: m.g5(),
            inv_jeq: 1.0 / m.motor_inertia(),
            back_emf: m.cm * m.ce * m.eta / m.ra,
            inv_g5_dt: 1.0 / (m.g5() * dt),
            nr: m.n * m.r,
        }
    }
}

/// The controller's dynamic state: filters, compensators, adaptive estimates, integrals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct State {
    // Position, (63)-(70).
    xbar12: V3,
    mu1: V3,
    int11: V3,
    int12: V3,
    l1: f32,
    rho1: f32,
    // Euler angles, (75)-(80).
    xbar2: V3,
    int2: V3,
    l2: f32,
    // Body rates, (88)-(93).
    xbar3: V3,
    mu3: V3,
    l3: f32,
    rho3: f32,
    // Propellers, (101)-(106).
    xbar4: V4,
    mu4: V4,
    int4: V4,
    l4: f32,
    rho4: f32,
    // Motors, (108)-(113).
    xbar5: V4,
    mu5: V4,
    int5: V4,
    l5: f32,
    // Yaw supervisor.
    yielded: bool,
    /// Time the yaw torque has been saturated without a break (tracking), or time yielded, s.
    yaw_timer: f32,
    /// Current wait before a retry, s.
    retry_s: f32,
    /// Time tracked since the last retry, s.
    tracked_s: f32,
    /// Tracking again after a yield, and not yet for long.
    retrying: bool,
    /// The current yield is the thrust's (`YawYield::with_thrust`), not a lost yaw.
    thrust_yield: bool,
}

/// `T_d` at or above this fraction of the cap counts as the thrust at its cap for the yaw
/// supervisor: the vertical-first sharing keeps `m |u_1d|` inside the cap, so the raw demand
/// alone does not show it.
const THRUST_AT_CAP: f32 = 0.999;

/// The BCTTC controller: a validated [`Config`], its precomputed constants, and its state.
#[derive(Clone, Debug, PartialEq)]
pub struct Bctt {
    config: Config,
    c: Consts,
    s: State,
}

/// `x+ = a x + (1 - a) u`: the exact zero-order-hold step of `x' = rate (u - x)` with
/// `a = e^(-rate dt)`.
#[inline(always)]
fn zoh(x: f32, a: f32, target: f32) -> f32 {
    target + a * (x - target)
}

#[inline(always)]
fn zoh3(x: &V3, a: f32, target: &V3) -> V3 {
    target + (x - target) * a
}

#[inline(always)]
fn zoh4(x: &V4, a: f32, target: &V4) -> V4 {
    target + (x - target) * a
}

/// `a` wrapped into [-pi, pi].
#[inline]
pub(crate) fn wrap_pi(a: f32) -> f32 {
    use core::f32::consts::PI;
    if (-PI..=PI).contains(&a) {
        a
    } else {
        a - 2.0 * PI * libm::floorf((a + PI) / (2.0 * PI))
    }
}

/// True when every value is finite: `x * 0` is 0 for finite `x` and NaN otherwise, and the sum
/// of zeros cannot overflow.
#[inline]
fn finite(v: &[f32]) -> bool {
    v.iter().fold(0.0f32, |a, x| a + x * 0.0) == 0.0
}

pub(crate) fn check(m: &Measurement, r: &Reference) -> Result<(), StepError> {
    use Signal::*;
    for (sig, v) in [
        (Position, &m.position[..]),
        (Velocity, &m.velocity[..]),
        (Euler, &m.euler[..]),
        (Rates, &m.rates[..]),
        (Prop, &m.prop[..]),
        (Motor, &m.motor[..]),
    ] {
        if !finite(v) {
            return Err(StepError::NonFinite(sig));
        }
    }
    if !(finite(&r.position)
        && finite(&r.velocity)
        && finite(&r.acceleration)
        && r.yaw.is_finite()
        && r.yaw_rate.is_finite())
    {
        return Err(StepError::NonFinite(Reference));
    }
    let half_pi = core::f32::consts::FRAC_PI_2;
    if m.euler[0].abs() >= half_pi || m.euler[1].abs() >= half_pi {
        return Err(StepError::OutOfDomain(Euler));
    }
    Ok(())
}

impl Bctt {
    /// A controller started at `initial`: every command filter's output at the measured
    /// value of its signal (so `e_12, e_2, e_3, e_4, e_5` start at zero), compensators,
    /// adaptive estimates and integrals at zero.
    pub fn new(config: Config, initial: &Measurement) -> Self {
        let mut b = Self {
            c: Consts::new(&config),
            config,
            s: State::default(),
        };
        b.reset(initial);
        b
    }

    /// Restart from `initial` as [`Bctt::new`] does.
    pub fn reset(&mut self, initial: &Measurement) {
        self.s = State {
            xbar12: initial.velocity.into(),
            xbar2: initial.euler.into(),
            xbar3: initial.rates.into(),
            xbar4: initial.prop.into(),
            xbar5: initial.motor.into(),
            retry_s: self.config.options().yaw_yield.map_or(0.0, |y| y.retry_s),
            yielded: self
                .config
                .options()
                .yaw_yield
                .is_some_and(|y| y.from_start),
            ..State::default()
        };
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Follow the battery: recompute the ESC input range, the motor and propeller speed bounds
    /// and every level of Proposition 1 built on them ((28)-(36), (49)-(51)) for a measured
    /// supply of `volts` V, so that no command exceeds what the battery can deliver. Above
    /// `u_5^m` the rated limits hold. A non-finite supply, or one at or below the dead zone
    /// (the motors cannot turn), is refused and nothing changes.
    pub fn set_supply_voltage(&mut self, volts: f32) -> Result<(), StepError> {
        let m = self.config.model();
        if !volts.is_finite() {
            return Err(StepError::NonFinite(Signal::Supply));
        }
        if volts <= m.u_dead {
            return Err(StepError::OutOfDomain(Signal::Supply));
        }
        if volts.min(m.u_max) != self.c.lim.u_top {
            self.c.lim = Limits::new(m, self.config.options().thrust_reserve, Some(volts));
        }
        Ok(())
    }

    /// The top of the ESC input range the commands respect now, V.
    pub fn voltage_limit(&self) -> f32 {
        self.c.lim.u_top
    }

    /// One control period: the five sub-controllers in cascade order, then every filter,
    /// compensator, adaptive law and integral advanced by `dt`.
    ///
    /// A non-finite or out-of-domain input returns an error and leaves the state exactly as
    /// it was; so does an internal overflow. The returned voltages always lie in
    /// `[0, u_5^m]`.
    pub fn step(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<Command, StepError> {
        check(meas, reference)?;
        let (cmd, next) = self.compute(meas, reference);
        let ok = finite(&cmd.voltages)
            && finite(&cmd.rotor_squares)
            && finite(&cmd.chi5d)
            && state_finite(&next);
        if !ok {
            return Err(StepError::NonFinite(Signal::Internal));
        }
        self.s = next;
        Ok(cmd)
    }

    /// The control law; pure: reads `self`, returns the command and the next state.
    fn compute(&self, meas: &Measurement, reference: &Reference) -> (Command, State) {
        let c = &self.c;
        let s = &self.s;
        let opt = self.config.options();
        let dt = self.config.dt();
        let model = self.config.model();
        let mut n = *s;
        let mut sat_flags = Saturation::default();
        // The gains are read from the configuration, not copied into the constants.
        let gn = self.config.gains();
        let (p11, p12, p2, p3) = (
            V3::from(gn.p11),
            V3::from(gn.p12),
            V3::from(gn.p2),
            V3::from(gn.p3),
        );
        let (p4, p5) = (V4::from(gn.p4), V4::from(gn.p5));
        let (k11, k12, k2) = (V3::from(gn.k11), V3::from(gn.k12), V3::from(gn.k2));
        let (k4, k5) = (V4::from(gn.k4), V4::from(gn.k5));
        let tanh_w = |v: f32| crate::sat::tanh_f32(v * c.inv_width);

        let chi11 = V3::from(meas.position);
        let chi12 = V3::from(meas.velocity);
        let chi2 = V3::from(meas.euler);
        let chi3 = V3::from(meas.rates);
        let chi4 = V4::from(meas.prop);
        let chi5 = V4::from(meas.motor);

        // ---- A. Position virtual controller, (58)-(70). ----
        // (63), (64), (67): errors and integral sliding surfaces.
        let e11 = chi11 - V3::from(reference.position);
        let s11 = e11 + k11.component_mul(&s.int11);
        let e12 = chi12 - s.xbar12 - s.mu1;
        // (68): the virtual velocity.
        let chi12d =
            -p11.component_mul(&s11) + V3::from(reference.velocity) - k11.component_mul(&e11) - e12;
        // (66): the filter's own derivative, (chi_12d - xbar_12d) / epsilon_1.
        let xbar12_dot = (chi12d - s.xbar12) * c.inv_eps[0];
        let s12 = e12 + k12.component_mul(&s.int12);
        // (5) with the errata: drag opposes motion, gravity not divided by m.
        let f1 = V3::new(
            -c.inv_m * c.drag[0] * chi12[0] * chi12[0].abs(),
            -c.inv_m * c.drag[1] * chi12[1] * chi12[1].abs(),
            -c.inv_m * c.drag[2] * chi12[2] * chi12[2].abs() - model.g,
        );
        let th12 = s12.map(tanh_w);
        // (69).
        let v1d = -p12.component_mul(&s12) - f1 + xbar12_dot
            - s.mu1
            - k12.component_mul(&e12)
            - th12 * (s.l1 + s.rho1);
        // (51) and (58): saturated and smooth desired position control.
        let lv = c.lim.u1_level;
        let centres = V3::new(0.0, 0.0, 0.5 * lv);
        let ranges = V3::new(lv, lv, 0.5 * lv);
        let mut u1d = V3::from_fn(|i, _| sat(v1d[i], centres[i], ranges[i]));
        let g1 = V3::from_fn(|i, _| sat_a(v1d[i], centres[i], ranges[i]));
        if let Some(k) = opt.vertical_priority {
            // Tier 1: vertical up to k g; tier 2: horizontal; tier 3: the rest of the vertical.
            let a_max = c.lim.t_cap * c.inv_m;
            let first = u1d[2].min(k * model.g).min(a_max);
            let lat_max = libm::sqrtf((a_max * a_max - first * first).max(0.0));
            let lat = libm::sqrtf(u1d[0] * u1d[0] + u1d[1] * u1d[1]);
            if lat > lat_max {
                let shrink = lat_max / lat;
                u1d[0] *= shrink;
                u1d[1] *= shrink;
            }
            let lat = lat.min(lat_max);
            u1d[2] = u1d[2].min(libm::sqrtf((a_max * a_max - lat * lat).max(0.0)));
        }
        sat_flags.position = u1d != v1d;
        // (70), stepped exactly: mu_1' = -mu_1 + (g_1 - v_1d).
        n.mu1 = zoh3(&s.mu1, c.mu1, &(g1 - v1d));
        let sigma1 = s12.dot(&th12);
        n.l1 = zoh(s.l1, c.l_decay[0], c.l_gain[0] * sigma1);
        n.rho1 = zoh(s.rho1, c.rho_decay[0], c.rho_gain[0] * sigma1);
        n.xbar12 = zoh3(&s.xbar12, c.filt[0], &chi12d);
        n.int11 = s.int11 + e11 * dt;
        n.int12 = s.int12 + e12 * dt;

        // ---- Thrust and attitude extraction, (73)-(74). ----
        let yielded = s.yielded;
        let psi_extract = if opt.yaw_from_measurement {
            chi2[2]
        } else {
            reference.yaw
        };
        let att = extract(
            &u1d,
            psi_extract,
            model.m,
            c.lim.t_cap,
            opt.extraction,
            opt.max_tilt,
        );
        sat_flags.thrust = att.saturated;
        let t_d = att.t_d;

        // ---- B. Euler angle virtual controller, (75)-(80). ----
        // While yaw has yielded, its desired value is wherever yaw is.
        let psi_d = if yielded { chi2[2] } else { reference.yaw };
        let chi2d = V3::new(att.phi_d, att.theta_d, psi_d);
        // (76), with the yaw component wrapped into [-pi, pi]: an attitude estimate reports yaw
        // modulo a turn, and a heading one turn away is the same heading. Identical to (76)
        // while |psi - xbar_psi| < pi, as on every flight the paper considers (Assumption 1).
        let mut e2 = chi2 - s.xbar2;
        if opt.yaw_reference_direct && !yielded {
            e2[2] = chi2[2] - reference.yaw;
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
        let mut xbar2_dot = -y2 * c.inv_eps[1]; // (75)
        if opt.yaw_reference_direct && !yielded {
            // The yaw row tracks the reference itself: xbar_psi = psi_d, its rate psi_d'.
            y2[2] = 0.0;
            xbar2_dot[2] = reference.yaw_rate;
        }
        let mut th2 = s2.map(tanh_w);
        if !opt.yaw_robust {
            th2[2] = 0.0;
        }
        let (sphi, cphi) = libm::sincosf(chi2[0]);
        let (sth, cth) = libm::sincosf(chi2[1]);
        // G_2 of (9) and its inverse (no division: the inverse of (9) is polynomial in the
        // sines and cosines).
        let tth = sth / cth;
        let g2 = Matrix3::new(
            1.0,
            sphi * tth,
            cphi * tth,
            0.0,
            cphi,
            -sphi,
            0.0,
            sphi / cth,
            cphi / cth,
        );
        let g2_inv = Matrix3::new(
            1.0,
            0.0,
            -sth,
            0.0,
            cphi,
            sphi * cth,
            0.0,
            -sphi,
            cphi * cth,
        );
        // (79).
        let mut euler_rate_cmd =
            xbar2_dot - k2.component_mul(&e2) - p2.component_mul(&s2) + y2 * c.beta[0] - th2 * s.l2;
        if let Some(r) = opt.max_yaw_rate {
            euler_rate_cmd[2] = euler_rate_cmd[2].clamp(-r, r);
        }
        let mut chi3d = g2_inv * euler_rate_cmd;
        let yaw_rate_demand = chi3d[2];
        if yielded {
            // Body yaw rate held at zero.
            chi3d[2] = 0.0;
        }
        n.l2 = zoh(s.l2, c.l_decay[1], c.l_gain[1] * s2.dot(&th2)); // (80)
        n.xbar2 = zoh3(&s.xbar2, c.filt[1], &chi2d);
        if yielded {
            // Keep the yaw filter on the measured yaw, so tracking resumes without a jump.
            n.xbar2[2] = chi2[2];
        } else if opt.yaw_reference_direct {
            n.xbar2[2] = reference.yaw;
        }
        n.int2 = s.int2 + e2 * dt;

        // ---- C. Angular velocity virtual controller, (83)-(93). ----
        let e3 = chi3 - s.xbar3 - s.mu3; // (89)
        let y3 = s.xbar3 + s.mu3 - chi3d; // (90)
        let s3 = e3; // (88)
        let xbar3_dot = (chi3d - s.xbar3) * c.inv_eps[2]; // (91), the filter's own derivative
        let mut th3 = s3.map(tanh_w);
        if yielded || !opt.yaw_robust {
            th3[2] = 0.0;
        }
        let j = &c.inertia;
        // (12).
        let f3 = V3::new(
            (j[1] - j[2]) / j[0] * chi3[1] * chi3[2],
            (j[2] - j[0]) / j[1] * chi3[0] * chi3[2],
            (j[0] - j[1]) / j[2] * chi3[0] * chi3[1],
        );
        // (92): G_3^-1 = diag(J).
        let v3d = (xbar3_dot
            - f3
            - g2.transpose() * s2
            - p3.component_mul(&s3)
            - c.inv_inertia.component_mul(&s.mu3)
            + y3 * c.beta[1]
            - th3 * (s.l3 + s.rho3))
            .component_mul(j);
        // (34)-(36), (50), (83).
        let u3m = torque_levels(t_d, c.lim.t_max, c.b_over_k, c.half_l, opt.priority, &v3d);
        let u3d = V3::from_fn(|i, _| sat(v3d[i], 0.0, u3m[i]));
        let g3 = V3::from_fn(|i, _| sat_a(v3d[i], 0.0, u3m[i]));
        sat_flags.torque = core::array::from_fn(|i| u3d[i] != v3d[i]);
        // (93): mu_3' = G_3 (g_3 - v_3d - mu_3), exact per axis.
        n.mu3 = V3::from_fn(|i, _| zoh(s.mu3[i], c.mu3[i], g3[i] - v3d[i]));
        let sigma3 = s3.dot(&th3);
        n.l3 = zoh(s.l3, c.l_decay[2], c.l_gain[2] * sigma3);
        n.rho3 = zoh(s.rho3, c.rho_decay[1], c.rho_gain[1] * sigma3);
        n.xbar3 = zoh3(&s.xbar3, c.filt[2], &chi3d);

        // ---- D. Propeller speed virtual controller, (95)-(106) with (100). ----
        let squares = rotor_squares(t_d, &u3d, model.b, model.k, model.l);
        let chi4d = squares.map(|q| libm::sqrtf(q.clamp(0.0, c.lim.w_max_sq)));
        let e4 = chi4 - s.xbar4 - s.mu4; // (102)
        let y4 = s.xbar4 + s.mu4 - chi4d; // (103)
        let s4 = e4 + k4.component_mul(&s.int4); // (104)
        let xbar4_dot = (chi4d - s.xbar4) * c.inv_eps[3]; // (101)
        let th4 = s4.map(tanh_w);
        // (15), squares as w|w| (identical for w >= 0).
        let f4 = chi4.map(|w| -(model.k * w * w.abs() + model.c * w) * c.inv_ir);
        // (105): G_4^-1 = I_r.
        let v4d =
            (xbar4_dot - f4 - k4.component_mul(&e4) - p4.component_mul(&s4) - s.mu4 * c.inv_ir
                + y4 * c.beta[2]
                - th4 * (s.l4 + s.rho4))
                * model.ir;
        let half4 = 0.5 * c.lim.u4_max;
        let u4d = v4d.map(|v| sat(v, half4, half4)); // (49)
        let g4 = v4d.map(|v| sat_a(v, half4, half4)); // (95)
        sat_flags.propeller = u4d != v4d;
        // (106): mu_4' = G_4 (g_4 - v_4d - mu_4); G_4 dt = 16.7 at 1 kHz, hence exact.
        n.mu4 = zoh4(&s.mu4, c.mu4, &(g4 - v4d));
        let sigma4 = s4.dot(&th4);
        n.l4 = zoh(s.l4, c.l_decay[3], c.l_gain[3] * sigma4);
        n.rho4 = zoh(s.rho4, c.rho_decay[2], c.rho_gain[2] * sigma4);
        n.xbar4 = zoh4(&s.xbar4, c.filt[3], &chi4d);
        n.int4 = s.int4 + e4 * dt;

        // ---- E. Servo motor actual controller, (108)-(113). ----
        // chi_5d from (16): w_ed = sqrt(eta u_4d / (n r)), in [0, w_e^m].
        let chi5d = u4d.map(|u| libm::sqrtf(u * c.eta_over_nr).min(c.lim.we_max));
        let e5 = chi5 - s.xbar5 - s.mu5; // (109)
        let y5 = s.xbar5 + s.mu5 - chi5d; // (110)
        let s5 = e5 + k5.component_mul(&s.int5); // (111)
        let xbar5_dot = (chi5d - s.xbar5) * c.inv_eps[4]; // (108)
        let th5 = s5.map(tanh_w);
        let f5 = chi5.map(|we| -(c.back_emf * we + c.nr * we * we.abs()) * c.inv_jeq); // (20)
                                                                                       // (112).
        let v5 = (xbar5_dot - f5 - k5.component_mul(&e5) - p5.component_mul(&s5) - s.mu5 * c.g5
            + y5 * c.beta[3]
            - th5 * s.l5)
            / c.g5;
        // (113): mu_5' = G_5 (u_5(v_5) - v_5 - mu_5), with u_5 the ESC model (18)-(19).
        let u5 = v5.map(|v| esc(v, model.u_dead, c.lim.u_top));
        n.mu5 = zoh4(&s.mu5, c.mu5, &(u5 - v5));
        n.l5 = zoh(s.l5, c.l_decay[4], c.l_gain[4] * s5.dot(&th5));
        n.xbar5 = zoh4(&s.xbar5, c.filt[4], &chi5d);
        n.int5 = s.int5 + e5 * dt;

        let voltages = V4::from_fn(|i, _| {
            let mut v = v5[i];
            if opt.speed_guard {
                // (28) enforced: the applied voltage that holds w_e^m, plus what closes the
                // remaining gap in one tick, plus the dead zone the ESC will subtract.
                let cap =
                    model.u_dead + c.lim.v_hold_we_max + (c.lim.we_max - chi5[i]) * c.inv_g5_dt;
                v = v.min(cap);
            }
            v.clamp(0.0, c.lim.u_top)
        });
        sat_flags.voltage = voltages != v5;

        if opt.anti_windup {
            hold_windup(s, &mut n, &sat_flags);
        }
        if yielded {
            // The yaw integral holds at zero while yaw is not tracked.
            n.int2[2] = 0.0;
        }
        let yaw_error = wrap_pi(chi2[2] - reference.yaw);
        let yaw_mode = self.supervise_yaw(
            &mut n,
            sat_flags.torque[2],
            t_d >= THRUST_AT_CAP * c.lim.t_cap,
            yaw_error,
            yaw_rate_demand,
            dt,
        );

        let cmd = Command {
            voltages: voltages.into(),
            t_d,
            chi2d: chi2d.into(),
            chi3d: chi3d.into(),
            u3d: u3d.into(),
            rotor_squares: squares.into(),
            chi4d: chi4d.into(),
            u4d: u4d.into(),
            chi5d: chi5d.into(),
            saturation: sat_flags,
            yaw_mode,
        };
        (cmd, n)
    }

    /// The yaw supervisor of [`crate::YawYield`]: yield after `after_s` of continuous yaw-torque
    /// saturation; retry once the current wait is over and the reference is within
    /// `capture_rad`; double the wait on a failed retry, and reset it once yaw has been tracked
    /// for eight times the base wait. Returns the mode of the next step.
    fn supervise_yaw(
        &self,
        n: &mut State,
        yaw_saturated: bool,
        thrust_saturated: bool,
        yaw_error: f32,
        yaw_rate_demand: f32,
        dt: f32,
    ) -> YawMode {
        let Some(y) = self.config.options().yaw_yield else {
            return YawMode::Tracking;
        };
        if n.yielded {
            n.yaw_timer += dt;
            let waited = if n.thrust_yield {
                !thrust_saturated
            } else {
                n.yaw_timer >= n.retry_s
            };
            if waited && yaw_error.abs() < y.capture_rad {
                n.yielded = false;
                n.yaw_timer = 0.0;
                n.tracked_s = 0.0;
                n.retrying = !n.thrust_yield;
                n.thrust_yield = false;
                // Restart the yaw integral from zero; the filter already sits at the yaw.
                n.int2[2] = 0.0;
            }
        } else {
            n.tracked_s += dt;
            // Yaw counts as lost while its torque saturates and its error is beyond capture: a
            // saturation that costs no heading (a full-thrust climb) is no reason to yield.
            let losing = (yaw_saturated && yaw_error.abs() >= y.capture_rad)
                || yaw_error.abs() >= y.lost_rad;
            n.yaw_timer = if losing { n.yaw_timer + dt } else { 0.0 };
            // A demanded spin beyond `rate_lost` is lost at once.
            if yaw_rate_demand.abs() >= y.rate_lost {
                n.yaw_timer = y.after_s;
            }
            if n.retrying && n.tracked_s >= 8.0 * y.retry_s {
                n.retrying = false;
                n.retry_s = y.retry_s;
            }
            if y.with_thrust && thrust_saturated && n.yaw_timer < y.after_s {
                // Yaw last: the thrust is at its cap, and yaw waits for it.
                n.yielded = true;
                n.thrust_yield = true;
                n.yaw_timer = 0.0;
            } else if n.yaw_timer >= y.after_s {
                n.yielded = true;
                n.thrust_yield = false;
                n.yaw_timer = 0.0;
                // A retry that saturates again before it has held waits twice as long.
                if n.retrying {
                    n.retry_s = (2.0 * n.retry_s).min(16.0 * y.retry_s);
                }
            }
        }
        if n.yielded {
            YawMode::Yielded
        } else {
            YawMode::Tracking
        }
    }
}

/// Conditional integration: a saturated stage's integrals hold and its adaptive estimates may
/// only decay. Position: its own levels (51) or the thrust cap; Euler angles: the torque of the
/// same axis; body rates: any torque; propellers: their torque levels (49) or the ESC range;
/// motors: the ESC range.
fn hold_windup(s: &State, n: &mut State, f: &Saturation) {
    let decay_only = |old: f32, new: &mut f32| *new = new.min(old);
    if f.position || f.thrust {
        n.int11 = s.int11;
        n.int12 = s.int12;
        decay_only(s.l1, &mut n.l1);
        decay_only(s.rho1, &mut n.rho1);
    }
    let any_torque = f.torque.iter().any(|t| *t);
    for i in 0..3 {
        if f.torque[i] {
            n.int2[i] = s.int2[i];
        }
    }
    if any_torque {
        decay_only(s.l2, &mut n.l2);
        decay_only(s.l3, &mut n.l3);
        decay_only(s.rho3, &mut n.rho3);
    }
    if f.propeller || f.voltage {
        n.int4 = s.int4;
        decay_only(s.l4, &mut n.l4);
        decay_only(s.rho4, &mut n.rho4);
    }
    if f.voltage {
        n.int5 = s.int5;
        decay_only(s.l5, &mut n.l5);
    }
}

fn state_finite(s: &State) -> bool {
    let v3 = [
        s.xbar12, s.mu1, s.int11, s.int12, s.xbar2, s.int2, s.xbar3, s.mu3,
    ];
    let v4 = [s.xbar4, s.mu4, s.int4, s.xbar5, s.mu5, s.int5];
    let sc = [s.l1, s.rho1, s.l2, s.l3, s.rho3, s.l4, s.rho4, s.l5];
    v3.iter().all(|v| finite(v.as_slice()))
        && v4.iter().all(|v| finite(v.as_slice()))
        && finite(&sc)
}

#[cfg(test)]
mod tests {
    //! Each sub-controller against values worked by hand from the paper's formulas, with the
    //! baseline gains: P11 = P12 = 1, K = 0.01, P2 = (5, 5, 2), P3 = 10, P4 = 1, P5 = 10,
    //! beta = 1, epsilon = 1, epsilon_1 = 0.5, epsilon_2..5 = 0.01.
    use super::*;
    use crate::{Gains, NominalModel, Options};

    const DT: f32 = 1e-3;

    fn model() -> NominalModel {
        NominalModel::consistent()
    }

    fn ctrl_at(meas: &Measurement) -> Bctt {
        let cfg = Config::try_new(model(), Gains::baseline(), Options::baseline(), DT).unwrap();
        Bctt::new(cfg, meas)
    }

    fn hover_meas() -> Measurement {
        let h = model().hover();
        Measurement::at_rest([0.0, 0.0, 2.0], h.w, h.we)
    }

    fn close(a: f32, b: f32, rel: f32) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-6)
    }

    #[test]
    fn hover_is_held_with_every_error_zero() {
        let m = model();
        let h = m.hover();
        let meas = hover_meas();
        let mut c = ctrl_at(&meas);
        let cmd = c
            .step(&meas, &Reference::hover([0.0, 0.0, 2.0], 0.0))
            .unwrap();
        // (69) with every error zero: v_1d = -f_1 = [0, 0, g], so T_d = m g (74).
        assert!(close(cmd.t_d, m.m * m.g, 1e-6), "{}", cmd.t_d);
        assert_eq!(cmd.chi2d, [0.0; 3]);
        assert_eq!(cmd.chi3d, [0.0; 3]);
        assert_eq!(cmd.u3d, [0.0; 3]);
        for i in 0..4 {
            // (100): w_d^2 = T_d / (4 b); (105): v_4d = k w^2 + c w; (16): chi_5d = w_e.
            assert!(close(cmd.rotor_squares[i], m.m * m.g / (4.0 * m.b), 1e-5));
            assert!(close(cmd.chi4d[i], h.w, 1e-5));
            assert!(close(cmd.chi5d[i], h.we, 1e-5));
            // (112): v_5 = -f_5(w_e) / G_5, the applied hover voltage (8.51 V).
            assert!(
                close(cmd.voltages[i], h.voltage, 1e-4),
                "{}",
                cmd.voltages[i]
            );
            assert!(close(cmd.voltages[i], 8.511, 1e-3));
        }
        // (113), stepped exactly: mu_5 = (1 - e^(-G5 dt)) (u_5(v_5) - v_5) = -(1 - e^-0.349) 0.2.
        let expect = -(1.0 - libm::expf(-m.g5() * DT)) * m.u_dead;
        for i in 0..4 {
            assert!(
                close(c.s.mu5[i], expect, 1e-3),
                "{} vs {}",
                c.s.mu5[i],
                expect
            );
        }
        assert_eq!(cmd.saturation, Saturation::default());
    }

    #[test]
    fn position_stage_and_extraction_by_hand() {
        let m = model();
        let meas = hover_meas();
        let mut c = ctrl_at(&meas);
        // x one metre ahead of the reference, at rest.
        let mut r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        r.position[0] = -1.0;
        let cmd = c.step(&meas, &r).unwrap();
        // (63) e11 = [1, 0, 0]; (67) s11 = e11; (68) chi_12d = -(P11 + K11) e11 = -1.01;
        // (66) xbar'_12d = -1.01 / 0.5 = -2.02; (69) v_1d = [-2.02, 0, g].
        let v1 = [-2.02f32, 0.0, m.g];
        let norm = libm::sqrtf(v1[0] * v1[0] + v1[2] * v1[2]);
        assert!(close(cmd.t_d, m.m * norm, 1e-5), "{}", cmd.t_d); // 6.5077 N
        assert!(close(cmd.t_d, 6.5077, 1e-4));
        // Nonsingular (74) with psi_d = 0: phi_d = 0, theta_d = atan2(-2.02, g) = -0.20315.
        assert!(cmd.chi2d[0].abs() < 1e-7);
        assert!(close(cmd.chi2d[1], libm::atan2f(-2.02, m.g), 1e-5));
        assert!(close(cmd.chi2d[1], -0.203_15, 1e-4), "{}", cmd.chi2d[1]);
        // The filter (66) moved by (1 - e^(-dt/0.5)) of the way to chi_12d.
        let a = 1.0 - libm::expf(-DT / 0.5);
        assert!(close(c.s.xbar12[0], -1.01 * a, 1e-5));
    }

    #[test]
    fn euler_stage_by_hand() {
        let meas0 = hover_meas();
        let mut c = ctrl_at(&meas0);
        let mut meas = meas0;
        meas.euler[0] = 0.05;
        let cmd = c
            .step(&meas, &Reference::hover([0.0, 0.0, 2.0], 0.0))
            .unwrap();
        // (76) e2 = [0.05, 0, 0], (77) y2 = 0, (78) s2 = e2; (79):
        // u_2d = G_2^-1 [-(K2 + P2) e2] and the first column of G_2^-1 is [1, 0, 0].
        assert!(
            close(cmd.chi3d[0], -(0.01 + 5.0) * 0.05, 1e-5),
            "{}",
            cmd.chi3d[0]
        );
        assert!(cmd.chi3d[1].abs() < 1e-6 && cmd.chi3d[2].abs() < 1e-6);
        // (80): L_2 = (1 - e^(-dt)) (kappa/gamma) s2^T tanh(s2).
        let sigma = 0.05 * libm::tanhf(0.05);
        assert!(close(c.s.l2, (1.0 - libm::expf(-DT)) * sigma, 1e-4));
    }

    #[test]
    fn rate_stage_levels_and_allocation_by_hand() {
        let m = model();
        let meas0 = hover_meas();
        let mut c = ctrl_at(&meas0);
        let mut meas = meas0;
        meas.rates[0] = 0.1;
        let cmd = c
            .step(&meas, &Reference::hover([0.0, 0.0, 2.0], 0.0))
            .unwrap();
        // (89) e3 = [0.1, 0, 0] = s3 (88); chi_3d = 0, y3 = 0, f3 = 0 (q = r = 0);
        // (92) v_3d = J_x (-P3 s3) = 0.015 * -1 = -0.015 N m, inside its level (36).
        assert!(close(cmd.u3d[0], -0.015, 1e-4), "{}", cmd.u3d[0]);
        // (100): the roll torque moves w2^2 and w4^2 by -+ u31 / (2 l b).
        let base = cmd.t_d / (4.0 * m.b);
        let roll = -0.015 / (2.0 * m.l * m.b);
        assert!(close(cmd.rotor_squares[1], base - roll, 1e-4));
        assert!(close(cmd.rotor_squares[3], base + roll, 1e-4));
        assert!(close(cmd.rotor_squares[0], base, 1e-5));
        // (93): mu_3 = (1 - e^(-dt/Jx)) (g_3 - v_3d); g_3 = sat_a(v_3d; 0, u31m).
        let u31m = 0.5 * m.l * (m.m * m.g).min(m.thrust_max() - m.m * m.g);
        let g3 = u31m * libm::tanhf(-0.015 / u31m);
        let expect = (1.0 - libm::expf(-DT / 0.015)) * (g3 + 0.015);
        assert!(
            close(c.s.mu3[0], expect, 1e-3),
            "{} vs {expect}",
            c.s.mu3[0]
        );
    }

    #[test]
    fn propeller_stage_by_hand() {
        let m = model();
        let h = m.hover();
        let meas0 = hover_meas();
        let mut c = ctrl_at(&meas0);
        let mut meas = meas0;
        meas.prop[0] = h.w + 1.0;
        let cmd = c
            .step(&meas, &Reference::hover([0.0, 0.0, 2.0], 0.0))
            .unwrap();
        // (102) e4 = 1 = s4 (104); y4 = 0; (105):
        // v_4d = I_r [-f_4(w) - K4 e4 - P4 s4 - tanh(s4) * 0] = k w^2 + c w - I_r (1.01).
        let w = h.w + 1.0;
        let v4 = m.k * w * w + m.c * w - m.ir * 1.01;
        assert!(close(cmd.u4d[0], v4, 1e-5), "{} vs {v4}", cmd.u4d[0]);
        // (16): chi_5d = sqrt(eta u_4d / (n r)).
        assert!(close(
            cmd.chi5d[0],
            libm::sqrtf(m.eta * v4 / (m.n * m.r)),
            1e-5
        ));
    }

    #[test]
    fn motor_stage_by_hand() {
        let m = model();
        let h = m.hover();
        let meas0 = hover_meas();
        let mut c = ctrl_at(&meas0);
        let mut meas = meas0;
        meas.motor[2] = h.we + 1.0;
        let cmd = c
            .step(&meas, &Reference::hover([0.0, 0.0, 2.0], 0.0))
            .unwrap();
        // (109) e5 = 1 = s5 (111), y5 = 0; (112) with L5 = 0:
        // v_5 = (-f_5(w_e) - K5 - P5) / G5 = V_steady(w_e) - 10.01 / G5.
        let v5 = m.steady_voltage(h.we + 1.0) - 10.01 / m.g5();
        assert!(
            close(cmd.voltages[2], v5, 1e-4),
            "{} vs {v5}",
            cmd.voltages[2]
        );
        assert!(close(cmd.voltages[0], h.voltage, 1e-4));
    }

    #[test]
    fn yaw_first_levels_follow_34_36() {
        let m = model();
        let t_max = m.thrust_max();
        let t_d = 0.5 * t_max;
        let bk = m.b / m.k;
        let v3d = Vector3::new(0.0, 0.0, 1.0);
        let u = torque_levels(t_d, t_max, bk, 0.5 * m.l, crate::Priority::YawFirst, &v3d);
        // (34): u33m = (k/b) min(T, Tmax - T) = (k/b) T_max / 2.
        assert!(close(u[2], t_max / (2.0 * bk), 1e-6));
        // (35)-(36) with the yaw demand saturated at u33m: one of the pair loses everything.
        assert!(u[0].abs() < 1e-6 && u[1].abs() < 1e-6, "{u:?}");
    }

    #[test]
    fn bad_input_is_refused_and_changes_nothing() {
        let meas = hover_meas();
        let mut c = ctrl_at(&meas);
        let r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        c.step(&meas, &r).unwrap();
        let before = c.clone();
        let mut bad = meas;
        bad.rates[1] = f32::NAN;
        assert_eq!(c.step(&bad, &r), Err(StepError::NonFinite(Signal::Rates)));
        bad = meas;
        bad.euler[1] = 1.6;
        assert_eq!(c.step(&bad, &r), Err(StepError::OutOfDomain(Signal::Euler)));
        let mut rb = r;
        rb.yaw = f32::INFINITY;
        assert_eq!(
            c.step(&meas, &rb),
            Err(StepError::NonFinite(Signal::Reference))
        );
        assert_eq!(c, before);
    }

    #[test]
    fn yaw_a_full_turn_away_is_the_same_heading() {
        use core::f32::consts::PI;
        assert_eq!(wrap_pi(0.5), 0.5);
        assert!((wrap_pi(0.5 + 2.0 * PI) - 0.5).abs() < 1e-6);
        assert!((wrap_pi(-0.5 - 4.0 * PI) + 0.5).abs() < 1e-5);
        assert!(wrap_pi(3.5).abs() <= PI && wrap_pi(-3.5).abs() <= PI);
        let meas = hover_meas();
        let mut a = ctrl_at(&meas);
        let mut b = a.clone();
        let r = Reference::hover([0.0, 0.0, 2.0], 0.1);
        let mut turned = meas;
        turned.euler[2] += 2.0 * PI;
        let ca = a.step(&meas, &r).unwrap();
        let cb = b.step(&turned, &r).unwrap();
        for i in 0..4 {
            assert!(
                (ca.voltages[i] - cb.voltages[i]).abs() < 1e-3,
                "{ca:?} {cb:?}"
            );
        }
    }

    fn ctrl_with(options: Options, meas: &Measurement) -> Bctt {
        let cfg = Config::try_new(model(), Gains::baseline(), options, DT).unwrap();
        Bctt::new(cfg, meas)
    }

    #[test]
    fn yaw_yields_when_lost_and_holds_zero_yaw_rate() {
        let y = TRACKING_FROM_START;
        let opts = Options {
            yaw_yield: Some(y),
            ..Options::baseline()
        };
        let meas = hover_meas();
        let mut c = ctrl_with(opts, &meas);
        // Yaw half a radian off its reference: lost, whatever the torque does.
        let r = Reference::hover([0.0, 0.0, 2.0], 0.5);
        let mut modes = std::vec::Vec::new();
        for _ in 0..60 {
            modes.push(c.step(&meas, &r).unwrap().yaw_mode);
        }
        // 50 ticks of 1 ms lost, then yielded.
        assert_eq!(modes[48], YawMode::Tracking);
        assert_eq!(modes[55], YawMode::Yielded);
        let cmd = c.step(&meas, &r).unwrap();
        assert_eq!(cmd.chi3d[2], 0.0, "body yaw rate held at zero");
        assert_eq!(cmd.chi2d[2], meas.euler[2], "desired yaw is the yaw");
        // Retry only at a capture: the reference moves to the yaw after the wait.
        let near = Reference::hover([0.0, 0.0, 2.0], 0.05);
        let mut resumed = None;
        for k in 0..400 {
            if c.step(&meas, &near).unwrap().yaw_mode == YawMode::Tracking {
                resumed = Some(k);
                break;
            }
        }
        let k = resumed.expect("tracking resumes at a capture");
        assert!((140..=260).contains(&k), "resumed after {k} ticks");
    }

    #[test]
    fn yaw_last_starts_yielded_and_a_climb_saturation_is_no_reason_to_yield() {
        let meas = hover_meas();
        let mut c = ctrl_with(Options::yaw_last(), &meas);
        assert_eq!(
            c.step(&meas, &Reference::hover([0.0, 0.0, 2.0], 0.0))
                .unwrap()
                .yaw_mode,
            YawMode::Yielded
        );
        let y = crate::YawYield {
            from_start: false,
            ..Options::yaw_last().yaw_yield.unwrap()
        };
        let mut c = ctrl_with(
            Options {
                yaw_yield: Some(y),
                ..Options::yaw_last()
            },
            &meas,
        );
        // Ten metres below the reference: thrust and torques saturate, yaw stays on target.
        let r = Reference::hover([0.0, 0.0, 12.0], 0.0);
        for _ in 0..2000 {
            assert_eq!(c.step(&meas, &r).unwrap().yaw_mode, YawMode::Tracking);
        }
    }

    fn with_yield(y: crate::YawYield) -> Options {
        Options {
            yaw_yield: Some(y),
            ..Options::yaw_last()
        }
    }

    const TRACKING_FROM_START: crate::YawYield = crate::YawYield {
        after_s: 0.05,
        retry_s: 0.2,
        capture_rad: 0.1,
        lost_rad: 0.3,
        rate_lost: f32::MAX,
        with_thrust: false,
        from_start: false,
    };

    #[test]
    fn yaw_waits_for_the_thrust_and_comes_back_at_once() {
        let meas = hover_meas();
        let y = crate::YawYield {
            with_thrust: true,
            retry_s: 100.0,
            ..TRACKING_FROM_START
        };
        let mut c = ctrl_with(with_yield(y), &meas);
        // Ten metres below the reference: the thrust sits at its cap and yaw waits for it.
        let climb = Reference::hover([0.0, 0.0, 12.0], 0.0);
        let cmd = c.step(&meas, &climb).unwrap();
        assert!(cmd.t_d >= THRUST_AT_CAP * c.c.lim.t_cap, "{}", cmd.t_d);
        assert_eq!(c.step(&meas, &climb).unwrap().yaw_mode, YawMode::Yielded);
        // At the reference the thrust leaves the cap: yaw is taken back within a few ticks,
        // without the 100 s wait of a lost yaw.
        let hold = Reference::hover(meas.position, 0.0);
        let back =
            (0..50).position(|_| c.step(&meas, &hold).unwrap().yaw_mode == YawMode::Tracking);
        assert!(back.is_some_and(|k| k < 10), "{back:?}");
        // Without the option the climb is no reason to yield.
        let mut c = ctrl_with(with_yield(TRACKING_FROM_START), &meas);
        for _ in 0..200 {
            assert_eq!(c.step(&meas, &climb).unwrap().yaw_mode, YawMode::Tracking);
        }
    }

    #[test]
    fn a_spin_demand_beyond_rate_lost_yields_at_once() {
        let meas = hover_meas();
        let y = crate::YawYield {
            rate_lost: 1.0,
            lost_rad: 10.0,
            capture_rad: 10.0,
            after_s: 1.0,
            ..TRACKING_FROM_START
        };
        // A yaw reference turning at 3 rad/s asks for a body yaw rate beyond 1 rad/s.
        let mut spin = Reference::hover([0.0, 0.0, 2.0], 0.0);
        spin.yaw_rate = 3.0;
        let mut c = ctrl_with(with_yield(y), &meas);
        let first = c.step(&meas, &spin).unwrap();
        assert!(first.chi3d[2].abs() >= 1.0, "{first:?}");
        assert_eq!(c.step(&meas, &spin).unwrap().yaw_mode, YawMode::Yielded);
        // Below the limit the same reference is tracked for the whole second of `after_s`.
        let mut c = ctrl_with(
            with_yield(crate::YawYield {
                rate_lost: 5.0,
                ..y
            }),
            &meas,
        );
        for _ in 0..500 {
            assert_eq!(c.step(&meas, &spin).unwrap().yaw_mode, YawMode::Tracking);
        }
    }

    #[test]
    fn conditional_integration_holds_a_saturated_stage() {
        let meas = hover_meas();
        let opts = Options {
            anti_windup: true,
            ..Options::baseline()
        };
        let mut c = ctrl_with(opts, &meas);
        let far = Reference::hover([0.0, 0.0, 1000.0], 0.0);
        let cmd = c.step(&meas, &far).unwrap();
        assert!(cmd.saturation.position || cmd.saturation.thrust);
        assert_eq!(c.s.int11, V3::zeros(), "the position integral holds");
        let mut free = ctrl_at(&meas);
        free.step(&meas, &far).unwrap();
        assert!(free.s.int11[2] < 0.0, "without the option it integrates");
    }

    #[test]
    fn vertical_priority_keeps_thrust_inside_the_cap_and_leaves_room_sideways() {
        let m = model();
        let meas = hover_meas();
        let opts = Options {
            vertical_priority: Some(1.1),
            ..Options::baseline()
        };
        let mut c = ctrl_with(opts, &meas);
        // Far below and far aside: both demands saturate.
        let r = Reference::hover([50.0, 0.0, 100.0], 0.0);
        let cmd = c.step(&meas, &r).unwrap();
        let cap = 0.85 * m.thrust_max();
        assert!(cmd.t_d <= cap * (1.0 + 1e-6), "{}", cmd.t_d);
        assert!(!cmd.saturation.thrust);
        // The vertical tier gets 1.1 g, the rest goes sideways: a pitch toward +x.
        let lateral = libm::sqrtf((cap / m.m).powi(2) - (1.1 * m.g).powi(2));
        let theta = libm::atan2f(lateral, 1.1 * m.g);
        assert!(
            (cmd.chi2d[1] - theta).abs() < 1e-3,
            "{} vs {theta}",
            cmd.chi2d[1]
        );
    }

    #[test]
    fn limits_follow_the_battery() {
        let m = model();
        let meas = hover_meas();
        let mut c = ctrl_at(&meas);
        assert_eq!(c.voltage_limit(), m.u_max);
        c.set_supply_voltage(11.5).unwrap();
        assert_eq!(c.voltage_limit(), 11.5);
        // At 11.3 V applied the motor cannot reach 3000 rpm (11.77 V): every bound shrinks.
        assert!(c.c.lim.we_max < m.we_max && c.c.lim.t_max < m.thrust_max());
        let far = Reference::hover([0.0, 0.0, 50.0], 0.0);
        for _ in 0..200 {
            let cmd = c.step(&meas, &far).unwrap();
            assert!(cmd.voltages.iter().all(|v| *v <= 11.5), "{cmd:?}");
            assert!(cmd.t_d <= 0.85 * c.c.lim.t_max * (1.0 + 1e-6));
            assert!(cmd.chi5d.iter().all(|w| *w <= c.c.lim.we_max));
        }
        // Above u_5^m the rated limits come back; nonsense is refused and changes nothing.
        c.set_supply_voltage(16.8).unwrap();
        assert_eq!(c.voltage_limit(), m.u_max);
        let before = c.clone();
        assert_eq!(
            c.set_supply_voltage(f32::NAN),
            Err(StepError::NonFinite(Signal::Supply))
        );
        assert_eq!(
            c.set_supply_voltage(0.1),
            Err(StepError::OutOfDomain(Signal::Supply))
        );
        assert_eq!(c, before);
    }

    #[test]
    fn size_of_the_controller() {
        let n = core::mem::size_of::<Bctt>();
        std::println!("size_of::<Bctt>() = {n} bytes");
        assert!(n <= 2048, "{n}");
    }
}

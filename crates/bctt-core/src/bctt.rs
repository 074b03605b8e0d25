//! The BCTTC: the five sub-controllers in cascade, as the paper's block diagram draws them.
//!
//! ```text
//! reference ─> shaper ─> position (58)-(70) ─> extraction (73)-(74) ─> Euler angles (75)-(80)
//!          ─> body rates (83)-(93), levels (34)-(36) ─> propellers (95)-(106), allocation (100)
//!          ─> motors (108)-(113) ─> armature voltages
//! ```
//!
//! Each stage is a module with its own constants, state and a pure `step` that returns its
//! output and its next state ([`crate::position`], [`crate::euler`], [`crate::rates`],
//! [`crate::propeller`], [`crate::motor`]); the yaw supervisor is [`crate::yaw`], and the
//! setpoint shaper ahead of them, when on, [`crate::shaper`]. The levels
//! every stage saturates to come from [`Limits`], recomputed from the measured supply:
//! constraints travel backwards from the motors (Proposition 1).

use crate::config::{Config, YawYield};
use crate::constraints::reference_tilt_rate;
use crate::io::{check, finite, Measurement, Reference, Signal, StepError};
use crate::law::{wrap_pi, V3};
use crate::limits::Limits;
use crate::model::NominalModel;
use crate::yaw::{self, YawMode, THRUST_AT_CAP};
use crate::{drag, emf, euler, motor, position, propeller, rates, shaper};
use bctt_math::MinMax;

/// Which stages hit their saturation this step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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

/// The stages' constants, computed once from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Consts {
    shaper: Option<shaper::Consts>,
    position: position::Consts,
    euler: euler::Consts,
    rates: rates::Consts,
    propeller: propeller::Consts,
    motor: motor::Consts,
}

impl Consts {
    fn new(cfg: &Config) -> Self {
        let (g, o, m, dt) = (cfg.gains(), cfg.options(), cfg.model(), cfg.dt());
        Self {
            shaper: shaper::Consts::new(o, dt),
            position: position::Consts::new(g, o, m, dt),
            euler: euler::Consts::new(g, o, dt),
            rates: rates::Consts::new(g, o, m, dt),
            propeller: propeller::Consts::new(g, m, dt),
            motor: motor::Consts::new(g, o, m, dt),
        }
    }

    /// These constants for `cfg`, whose model differs from theirs in `b`, `k` or `C_e` alone
    /// (what [`Bctt::rescale`] moves): the same values as [`Consts::new`], with only the terms
    /// that read those three rebuilt (`b / k` of the body rates, the motor stage's terms of
    /// `C_e`), so that a rebuild costs a fraction of a control period rather than a second one.
    fn rescaled(&self, cfg: &Config) -> Self {
        let m = cfg.model();
        Self {
            rates: self.rates.rescaled(m),
            motor: self.motor.rescaled(m, cfg.dt()),
            ..*self
        }
    }
}

/// The controller's dynamic state: each stage's filters, compensators, adaptive estimates and
/// integrals, and the yaw supervisor.
#[derive(Clone, Copy, Debug, PartialEq)]
struct State {
    shaper: shaper::State,
    position: position::State,
    euler: euler::State,
    rates: rates::State,
    propeller: propeller::State,
    motor: motor::State,
    yaw: yaw::Supervisor,
}

impl State {
    /// Conditional integration: a saturated stage's integrals hold and its adaptive estimates
    /// may only decay. Position: its own levels (51) or the thrust cap; Euler angles: the
    /// torque of the same axis; body rates: any torque; propellers: their torque levels (49)
    /// or the ESC range; motors: the ESC range.
    fn hold(&mut self, prev: &Self, f: &Saturation) {
        if f.position || f.thrust {
            self.position.hold(&prev.position);
        }
        self.euler.hold(&prev.euler, &f.torque);
        if f.torque.iter().any(|t| *t) {
            self.rates.hold(&prev.rates);
        }
        if f.propeller || f.voltage {
            self.propeller.hold(&prev.propeller);
        }
        if f.voltage {
            self.motor.hold(&prev.motor);
        }
    }

    /// One step of the yaw supervisor; a resumed yaw restarts its integral from zero (the
    /// filter already sits at the yaw).
    #[inline(always)]
    fn supervise_yaw(&mut self, y: &YawYield, signals: &yaw::Signals, dt: f32) {
        if self.yaw.update(y, signals, dt) {
            self.euler.clear_yaw_integral();
        }
    }

    /// Every value finite: one sum of them all, one comparison (`io::finite`).
    fn is_finite(&self) -> bool {
        finite(&[self.shaper.sum()
            + self.position.sum()
            + self.euler.sum()
            + self.rates.sum()
            + self.propeller.sum()
            + self.motor.sum()])
    }
}

/// The BCTTC controller: a validated [`Config`], its stages' constants, the supply-dependent
/// limits, and the state.
#[derive(Clone)]
pub struct Bctt {
    config: Config,
    k: Consts,
    lim: Limits,
    /// The state, `states[cur]`, and the slot the next step writes, the other: a step that is
    /// refused leaves the state where it was without a copy of it being kept or made (on the
    /// Cortex-M4F the copy cost a tenth of the step).
    states: [State; 2],
    cur: usize,
    /// The thrust factor `b` of (7) the configuration was given, N s^2, and the factor by
    /// which [`Bctt::set_thrust_factor`] scales it now.
    b_nominal: f32,
    thrust_factor: f32,
    /// The drag factor `k` of (13) and (15) the configuration was given, N m s^2, and the
    /// factor by which [`Bctt::set_drag_factor`] scales it now.
    k_nominal: f32,
    drag_factor: f32,
    /// The back-EMF constant `C_e` of (17) the configuration was given, V s, the factor by
    /// which [`Bctt::set_back_emf_factor`] scales it now, and its identification when on.
    ce_nominal: f32,
    back_emf_factor: f32,
    emf: Option<emf::Identifier>,
    /// The drag identification when on.
    drag: Option<drag::Identifier>,
}

impl core::fmt::Debug for Bctt {
    /// As a derived `Debug` with one `state`, the one the next step starts from (the spare slot
    /// does not count, as for [`PartialEq`]).
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Bctt")
            .field("config", &self.config)
            .field("k", &self.k)
            .field("lim", &self.lim)
            .field("state", self.state())
            .field("b_nominal", &self.b_nominal)
            .field("thrust_factor", &self.thrust_factor)
            .field("k_nominal", &self.k_nominal)
            .field("drag_factor", &self.drag_factor)
            .field("ce_nominal", &self.ce_nominal)
            .field("back_emf_factor", &self.back_emf_factor)
            .field("emf", &self.emf)
            .field("drag", &self.drag)
            .finish()
    }
}

impl PartialEq for Bctt {
    /// Two controllers are equal when they would command the same: the spare state slot,
    /// which holds whatever the step before last left in it, does not count.
    fn eq(&self, other: &Self) -> bool {
        self.config == other.config
            && self.k == other.k
            && self.lim == other.lim
            && self.state() == other.state()
            && self.b_nominal == other.b_nominal
            && self.thrust_factor == other.thrust_factor
            && self.k_nominal == other.k_nominal
            && self.drag_factor == other.drag_factor
            && self.ce_nominal == other.ce_nominal
            && self.back_emf_factor == other.back_emf_factor
            && self.emf == other.emf
            && self.drag == other.drag
    }
}

/// The least change of the thrust factor that rebuilds the constants, relative: finer steps
/// than the identification's own noise would only cost instructions.
pub const THRUST_FACTOR_STEP: f32 = 2e-3;

impl Bctt {
    /// A controller started at `initial`: every command filter's output at the measured
    /// value of its signal (so `e_12, e_2, e_3, e_4, e_5` start at zero), compensators,
    /// adaptive estimates and integrals at zero.
    pub fn new(config: Config, initial: &Measurement) -> Self {
        let lim = Limits::new(config.model(), config.options().thrust_reserve, None);
        Self {
            k: Consts::new(&config),
            states: [Self::start(&config, initial); 2],
            cur: 0,
            lim,
            b_nominal: config.model().b,
            thrust_factor: 1.0,
            k_nominal: config.model().k,
            drag_factor: 1.0,
            ce_nominal: config.model().ce,
            back_emf_factor: 1.0,
            emf: Self::identifier(&config, initial),
            drag: Self::drag_identifier(&config, initial),
            config,
        }
    }

    fn identifier(config: &Config, initial: &Measurement) -> Option<emf::Identifier> {
        let m = config.model();
        config
            .options()
            .back_emf_identification
            .map(|tau| emf::Identifier::new(tau, config.dt(), m, &initial.motor))
    }

    fn drag_identifier(config: &Config, initial: &Measurement) -> Option<drag::Identifier> {
        let (o, m) = (config.options(), config.model());
        o.drag_identification
            .map(|tau| drag::Identifier::new(tau, config.dt(), m, &initial.prop))
    }

    fn start(config: &Config, initial: &Measurement) -> State {
        State {
            shaper: shaper::State::default(),
            position: position::State::at(initial.velocity.into()),
            euler: euler::State::at(initial.euler.into(), initial.rates.into()),
            rates: rates::State::at(initial.rates.into()),
            propeller: propeller::State::at(initial.prop.into(), config.options().prop_observer),
            motor: motor::State::at(initial.motor.into()),
            yaw: yaw::Supervisor::new(config.options().yaw_yield.as_ref()),
        }
    }

    /// Restart from `initial` as [`Bctt::new`] does. An identified `C_e` or `k` is kept; its
    /// identification restarts from it.
    pub fn reset(&mut self, initial: &Measurement) {
        self.states[self.cur & 1] = Self::start(&self.config, initial);
        self.emf = Self::identifier(&self.config, initial);
        self.drag = Self::drag_identifier(&self.config, initial);
    }

    /// The state the next step starts from.
    #[inline(always)]
    fn state(&self) -> &State {
        &self.states[self.cur & 1]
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
        if volts.fmin(m.u_max) != self.lim.u_top {
            self.lim = Limits::new(m, self.config.options().thrust_reserve, Some(volts));
        }
        Ok(())
    }

    /// Follow the vehicle's identified thrust: scale the thrust factor `b` of (7) by `factor`
    /// (the specific force per unit of the nominal thrust, from an identification such as the
    /// estimator's), and recompute every constant and every level of Proposition 1 built on it:
    /// the allocation (100), the thrust cap of (74), the torque levels (34)-(36) and the
    /// position levels (51). The gains stay those designed for the nominal model. Changes below
    /// [`THRUST_FACTOR_STEP`] are ignored. A non-finite or non-positive factor, or one that
    /// makes the configuration invalid, is refused and nothing changes.
    pub fn set_thrust_factor(&mut self, factor: f32) -> Result<(), StepError> {
        let b = self.b_nominal * factor;
        if self.rescale(factor, self.thrust_factor, Signal::ThrustFactor, |m| {
            m.b = b
        })? {
            self.thrust_factor = factor;
        }
        Ok(())
    }

    /// Follow the vehicle's identified drag factor: scale `k` of (13) and (15) by `factor` (from
    /// an identification such as the estimator's, on whose propeller estimate the controller
    /// then runs), and recompute every constant and level built on it: the yaw allocation
    /// (100), the propeller stage's model `f_4` of (15), and the propeller speed each motor
    /// speed holds, on which the levels of Proposition 1 stand. Changes below
    /// [`THRUST_FACTOR_STEP`] are ignored. A non-finite or non-positive factor, or one that
    /// makes the configuration invalid, is refused and nothing changes.
    pub fn set_drag_factor(&mut self, factor: f32) -> Result<(), StepError> {
        let k = self.k_nominal * factor;
        if self.rescale(factor, self.drag_factor, Signal::DragFactor, |m| m.k = k)? {
            self.drag_factor = factor;
        }
        Ok(())
    }

    /// The drag factor applied now (1: the nominal `k`).
    pub fn drag_factor(&self) -> f32 {
        self.drag_factor
    }

    /// Follow the vehicle's identified back-EMF constant: scale `C_e` of (17) by `factor` and
    /// recompute every constant and level built on it: the motor stage's feed-forward `f_5`
    /// and, through the top motor speed each supply holds, every level of Proposition 1.
    /// [`Bctt::identify_back_emf`] calls it; a caller with an identification of its own may
    /// call it before any step. Changes below [`THRUST_FACTOR_STEP`] are ignored. A
    /// non-finite or non-positive factor, or one that makes the configuration invalid, is
    /// refused and nothing changes.
    pub fn set_back_emf_factor(&mut self, factor: f32) -> Result<(), StepError> {
        let ce = self.ce_nominal * factor;
        if self.rescale(factor, self.back_emf_factor, Signal::BackEmfFactor, |m| {
            m.ce = ce
        })? {
            self.back_emf_factor = factor;
        }
        Ok(())
    }

    /// A model parameter moved to `factor` of its nominal value (`now` applied): refused for a
    /// non-finite or non-positive factor (as `signal`), ignored below [`THRUST_FACTOR_STEP`]
    /// (false), else every constant and level rebuilt from the model `set` changes, the gains
    /// and options kept (true). A configuration that turns invalid is refused and nothing
    /// changes.
    #[inline(never)]
    fn rescale(
        &mut self,
        factor: f32,
        now: f32,
        signal: Signal,
        set: impl FnOnce(&mut NominalModel),
    ) -> Result<bool, StepError> {
        if !factor.is_finite() {
            return Err(StepError::NonFinite(signal));
        }
        if factor <= 0.0 {
            return Err(StepError::OutOfDomain(signal));
        }
        if (factor - now).abs() < THRUST_FACTOR_STEP {
            return Ok(false);
        }
        let mut model = *self.config.model();
        set(&mut model);
        let config = self
            .config
            .with_model(model)
            .map_err(|_| StepError::OutOfDomain(signal))?;
        self.k = self.k.rescaled(&config);
        let reserve = config.options().thrust_reserve;
        self.lim = Limits::new(config.model(), reserve, Some(self.lim.u_top));
        self.config = config;
        Ok(true)
    }

    /// The back-EMF factor applied now (1: the nominal `C_e`).
    pub fn back_emf_factor(&self) -> f32 {
        self.back_emf_factor
    }

    /// The most thrust the rotors give now, N: `4 b (w^m)^2` on the thrust factor applied and
    /// the propeller speed the supply holds (the cap of (74) is this times the reserve).
    pub fn thrust_cap(&self) -> f32 {
        self.lim.t_max
    }

    /// The thrust factor applied now (1: the nominal `b`).
    pub fn thrust_factor(&self) -> f32 {
        self.thrust_factor
    }

    /// The top of the ESC input range the commands respect now, V.
    pub fn voltage_limit(&self) -> f32 {
        self.lim.u_top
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
        let [first, second] = &mut self.states;
        let (s, next) = if self.cur & 1 == 0 {
            (&*first, second)
        } else {
            (&*second, first)
        };
        let stages = Stages {
            config: &self.config,
            k: &self.k,
            lim: &self.lim,
            s,
        };
        let cmd = stages.compute(next, meas, reference);
        let ok = finite(&cmd.voltages)
            && finite(&cmd.rotor_squares)
            && finite(&cmd.chi5d)
            && next.is_finite();
        if !ok {
            return Err(StepError::NonFinite(Signal::Internal));
        }
        self.cur ^= 1;
        Ok(cmd)
    }

    /// Whether [`crate::Options::drag_identification`] is on: a flight loop then hands each
    /// step's measured motor and propeller speeds to [`Bctt::identify_drag`].
    #[inline]
    pub fn identifies_drag(&self) -> bool {
        self.drag.is_some()
    }

    /// One period of the drag identification ([`crate::Options::drag_identification`];
    /// nothing without it), after a step: `motor` and `prop` are the motor and propeller
    /// speeds that step was fed (rad/s). The estimate, bounded to [`drag::FACTOR_RANGE`], is
    /// applied at once ([`Bctt::set_drag_factor`]). Non-finite values are ignored.
    #[inline(never)]
    pub fn identify_drag(&mut self, motor: &[f32; 4], prop: &[f32; 4]) {
        if !(finite(motor) && finite(prop)) {
            return;
        }
        let Some(id) = self.drag.as_mut() else {
            return;
        };
        if let Some(est) = id.step(self.config.model(), motor, prop) {
            let (lo, hi) = drag::FACTOR_RANGE;
            // As for the back-EMF factor: within the range the factor is never refused for its
            // value, and a refused rebuild leaves the factor in force.
            let _ = self.set_drag_factor((est / self.k_nominal).clamp(lo, hi));
        }
    }

    /// Whether [`crate::Options::back_emf_identification`] is on: a flight loop then hands each
    /// step's measured motor speeds and commanded voltages to [`Bctt::identify_back_emf`].
    #[inline]
    pub fn identifies_back_emf(&self) -> bool {
        self.emf.is_some()
    }

    /// One period of the back-EMF identification ([`crate::Options::back_emf_identification`];
    /// nothing without it), after a step: `motor` are the motor speeds that step was fed
    /// (rad/s), `voltages` its command (V), which less the ESC dead zone of (18) is the voltage
    /// applied over the period that follows. The estimate, bounded to [`emf::FACTOR_RANGE`],
    /// is applied at once ([`Bctt::set_back_emf_factor`]). Non-finite values are ignored.
    #[inline(never)]
    pub fn identify_back_emf(&mut self, motor: &[f32; 4], voltages: &[f32; 4]) {
        if !(finite(motor) && finite(voltages)) {
            return;
        }
        let m = self.config.model();
        let (dead, ce_eta) = (m.u_dead, self.ce_nominal * m.eta);
        let Some(id) = self.emf.as_mut() else {
            return;
        };
        let applied = voltages.iter().map(|v| (v - dead).fmax(0.0)).sum();
        if let Some(est) = id.step(motor, applied) {
            let (lo, hi) = emf::FACTOR_RANGE;
            // Within the range the factor is positive and finite, so it is never refused for
            // its value; a rebuild the configuration refused leaves the factor in force.
            let _ = self.set_back_emf_factor((est / ce_eta).clamp(lo, hi));
        }
    }
}

/// What one step reads: the configuration, the constants, the limits and the state.
struct Stages<'a> {
    config: &'a Config,
    k: &'a Consts,
    lim: &'a Limits,
    s: &'a State,
}

impl Stages<'_> {
    /// The reference the stages track when it differs from `raw` (`None`: `raw` itself); the
    /// setpoint shaper's next state goes to `next`. The shaper, when on, comes ahead of the cascade; while a
    /// thrust yield is being taken back at a rate, the reference yaw is turned back from where
    /// yaw was ([`crate::YawYield::reacquire_rate`]).
    #[inline(always)]
    fn shape(&self, raw: &Reference, next: &mut shaper::State) -> Option<Reference> {
        let s = self.s;
        let mut shaped = match &self.k.shaper {
            Some(ks) => shaper::step_into(ks, &s.shaper, raw, next),
            None => {
                *next = s.shaper;
                None
            }
        };
        if let (Some(y), true) = (&self.config.options().yaw_yield, s.yaw.turning()) {
            s.yaw.turn(y, shaped.get_or_insert(*raw), self.config.dt());
        }
        shaped
    }

    /// The cascade; pure but for `next`: reads the stages, writes the next state into `next`
    /// and returns the command.
    #[inline(always)]
    fn compute(&self, next: &mut State, meas: &Measurement, raw: &Reference) -> Command {
        let (k, lim, s) = (self.k, self.lim, self.s);
        let shaped = self.shape(raw, &mut next.shaper);
        let (g, opt) = (self.config.gains(), self.config.options());
        let reference = shaped.as_ref().unwrap_or(raw);
        let yielded = s.yaw.yielded();
        let chi2 = V3::from(meas.euler);
        let tilt_sc = euler::tilt_sc(&chi2);
        let pos_in = position::Input::of(meas, reference, opt, self.config.model(), &tilt_sc);
        let psi_sc = pos_in.psi_sc;
        let a = position::step_into(
            &k.position,
            g,
            lim,
            &s.position,
            &pos_in,
            &mut next.position,
        );
        let att = a.attitude;
        let euler_in = euler::Input {
            euler: chi2,
            rates: meas.rates.into(),
            tilt_sc,
            tilt: [att.phi_d, att.theta_d],
            reference,
            yielded,
            tilt_rate_ff: opt.reference_feedforward.map(|max| {
                reference_tilt_rate(reference, self.config.model().g, psi_sc, yielded, max)
            }),
        };
        let b = euler::step_into(&k.euler, g, &s.euler, &euler_in, &mut next.euler);
        let rates_in = rates::Input {
            rates: led_rates(meas, self.config.model(), opt.rate_lead),
            chi3d: b.chi3d,
            coupling: b.coupling,
            t_d: att.t_d,
            yielded,
        };
        let c = rates::step_into(&k.rates, g, lim, &s.rates, &rates_in, &mut next.rates);
        let prop_in = propeller::Input::of(meas, att.t_d, c.u3d);
        let with = (g, self.config.model(), opt.prop_observer);
        let p4 = &mut next.propeller;
        let d = propeller::step_into(&k.propeller, with, lim, &s.propeller, &prop_in, p4);
        let m5 = &mut next.motor;
        let e = motor::step_into(&k.motor, g, lim, &s.motor, &prop_in.chi5, &d.u4d, m5);
        let saturation = Saturation {
            position: a.saturated,
            thrust: att.saturated,
            torque: c.saturated,
            propeller: d.saturated,
            voltage: e.saturated,
        };
        next.yaw = s.yaw;
        self.hold(next, &saturation, &e, yielded);
        if let Some(y) = &opt.yaw_yield {
            let yaw_error = wrap_pi(chi2[2] - reference.yaw);
            let signals = yaw_signals(&b, &c, (att.t_d, lim.t_cap), &tilt_sc, yaw_error);
            next.supervise_yaw(y, &signals, self.config.dt());
        }
        let outputs = Outputs {
            position: a,
            euler: b,
            rates: c,
            propeller: d,
            motor: e,
        };
        outputs.command(saturation, next.yaw.mode())
    }
}

impl Stages<'_> {
    /// The next state's conditional integration of saturated stages (anti-windup), the share
    /// of yaw the desaturation gives up, and the yaw integral held at zero while yaw is not
    /// tracked.
    #[inline(always)]
    fn hold(&self, next: &mut State, saturation: &Saturation, e: &motor::Output, yielded: bool) {
        let opt = self.config.options();
        if opt.anti_windup {
            next.hold(self.s, saturation);
        }
        if let Some(most) = opt.yaw_desaturation {
            let top = e.voltages.iter().any(|v| *v >= self.lim.u_top);
            next.rates.desaturate_yaw(top, most, self.config.dt());
        }
        if yielded {
            next.euler.clear_yaw_integral();
        }
    }
}

/// What the yaw supervisor watches this period: the Euler-angle and body-rate stages'
/// outputs, `T_d` and the thrust cap (N), the sines and cosines of the measured roll and pitch,
/// and the yaw error (rad).
fn yaw_signals(
    b: &euler::Output,
    c: &rates::Output,
    (t_d, t_cap): (f32, f32),
    tilt_sc: &[(f32, f32); 2],
    yaw_error: f32,
) -> yaw::Signals {
    yaw::Signals {
        yaw_saturated: c.saturated[2],
        thrust_at_cap: t_d >= THRUST_AT_CAP * t_cap,
        yaw_error,
        yaw_rate_demand: b.yaw_rate_demand,
        yaw_drift: b.yaw_drift,
        level: tilt_sc[0].1 * tilt_sc[1].1,
        thrust_low: t_d < yaw::REACQUIRE_THRUST * t_cap,
    }
}

/// The outputs of the five stages of one step.
struct Outputs {
    position: position::Output,
    euler: euler::Output,
    rates: rates::Output,
    propeller: propeller::Output,
    motor: motor::Output,
}

impl Outputs {
    #[inline(always)]
    fn command(&self, saturation: Saturation, yaw_mode: YawMode) -> Command {
        Command {
            voltages: self.motor.voltages.into(),
            t_d: self.position.attitude.t_d,
            chi2d: self.euler.chi2d.into(),
            chi3d: self.euler.chi3d.into(),
            u3d: self.rates.u3d.into(),
            rotor_squares: self.propeller.squares.into(),
            chi4d: self.propeller.chi4d.into(),
            u4d: self.propeller.u4d.into(),
            chi5d: self.motor.chi5d.into(),
            saturation,
            yaw_mode,
        }
    }
}

/// The body rates the rate stage is fed ([`crate::Options::rate_lead`]): the measured ones, or with
/// roll and pitch taken `lead` s ahead on the angular acceleration of the torque (13) of the
/// measured propeller speeds.
#[inline(always)]
fn led_rates(meas: &Measurement, m: &NominalModel, lead: Option<f32>) -> V3 {
    let rates = V3::from(meas.rates);
    let Some(t) = lead else {
        return rates;
    };
    let sq: [f32; 4] = core::array::from_fn(|i| meas.prop[i] * meas.prop[i].abs());
    let lb = m.l * m.b;
    rates
        + V3::new(
            t * lb * (sq[3] - sq[1]) / m.inertia[0],
            t * lb * (sq[2] - sq[0]) / m.inertia[1],
            0.0,
        )
}

#[cfg(test)]
mod tests {
    //! The cascade as a whole: hover with every error zero, refused input, the wiring of the
    //! yaw supervisor and of conditional integration, limits that follow the battery. Each
    //! stage is checked by hand in its own module.
    use super::*;
    use crate::config::{Gains, Options, YawYield};

    use crate::testutil::{close, DT};

    fn model() -> NominalModel {
        NominalModel::consistent()
    }

    /// [`Options::rate_lead`]: equal propeller speeds give no lead; a front-back split of
    /// 20 rad/s about 225 rad/s gives the pitch acceleration of (13), `l b (w_3^2 - w_1^2) /
    /// J_y`, times the lead, and nothing on roll or yaw. Without the option, the measured rates.
    #[test]
    fn the_rate_lead_adds_the_measured_propellers_angular_acceleration() {
        let m = model();
        let mut meas = hover_meas();
        meas.rates = [0.1, -0.2, 0.3];
        let led = led_rates(&meas, &m, Some(0.1));
        assert_eq!(led, V3::new(0.1, -0.2, 0.3));
        meas.prop = [215.0, 225.0, 235.0, 225.0];
        let led = led_rates(&meas, &m, Some(0.1));
        let want = 0.1 * m.l * m.b * (235.0f32 * 235.0 - 215.0 * 215.0) / m.inertia[1];
        // 0.1 s x 0.232 m x 3.13e-5 N s^2 x 9000 rad^2/s^2 / 0.015 kg m^2 = 0.436 rad/s.
        assert!((want - 0.4357).abs() < 1e-3, "{want}");
        assert!(close(led[1], -0.2 + want, 1e-6), "{led:?}");
        assert_eq!((led[0], led[2]), (0.1, 0.3));
        assert_eq!(led_rates(&meas, &m, None), V3::new(0.1, -0.2, 0.3));
    }

    #[test]
    fn a_rate_lead_outside_0_1_s_is_refused() {
        for bad in [0.0, -0.1, 1.5, f32::NAN] {
            let mut o = Options::baseline();
            o.rate_lead = Some(bad);
            assert!(
                Config::try_new(model(), Gains::baseline(), o, DT).is_err(),
                "{bad}"
            );
        }
    }

    fn ctrl_at(meas: &Measurement) -> Bctt {
        let cfg = Config::try_new(model(), Gains::baseline(), Options::baseline(), DT).unwrap();
        Bctt::new(cfg, meas)
    }

    fn hover_meas() -> Measurement {
        let h = model().hover();
        Measurement::at_rest([0.0, 0.0, 2.0], h.w, h.we)
    }

    /// The rebuild of a rescale keeps the constants that do not read `b`, `k` or `C_e` and
    /// rebuilds those that do: for each of the three moved alone and all three together, on
    /// the baseline and on every design preset, the result is `Consts::new` of the moved
    /// model, bit for bit (so the identifications fly as a full rebuild would).
    #[test]
    fn a_rescale_rebuilds_the_constants_a_full_rebuild_would() {
        use crate::design::{design, DesignSpec};
        let m = model();
        let mut configs = vec![(Gains::baseline(), Options::baseline())];
        for spec in [
            DesignSpec::tuned(),
            DesignSpec::robust(),
            DesignSpec::robust_id(),
        ] {
            let d = design(&m, &spec).unwrap();
            configs.push((d.gains, d.options));
        }
        let moves: [&dyn Fn(&mut NominalModel); 4] = [
            &|m| m.b *= 1.13,
            &|m| m.k *= 0.87,
            &|m| m.ce *= 1.21,
            &|m| {
                m.b *= 0.9;
                m.k *= 1.1;
                m.ce *= 0.8
            },
        ];
        for (g, o) in configs {
            let cfg = Config::try_new(m, g, o, DT).unwrap();
            let before = Consts::new(&cfg);
            for mv in moves {
                let mut moved = m;
                mv(&mut moved);
                let cfg = Config::try_new(moved, g, o, DT).unwrap();
                assert_eq!(before.rescaled(&cfg), Consts::new(&cfg));
            }
        }
    }

    #[test]
    fn the_thrust_factor_scales_the_allocation_and_the_limits() {
        let m = model();
        let meas = hover_meas();
        let r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        let mut c = ctrl_at(&meas);
        let t_max = c.thrust_cap();
        // A vehicle whose rotors give 20 % more thrust: the same T_d takes 1/1.2 the squares
        // (100), and the cap of (74) rises with it.
        c.set_thrust_factor(1.2).unwrap();
        assert_eq!(c.thrust_factor(), 1.2);
        assert!(close(c.thrust_cap(), 1.2 * t_max, 1e-6));
        let cmd = c.step(&meas, &r).unwrap();
        for q in cmd.rotor_squares {
            assert!(close(q, m.m * m.g / (4.0 * 1.2 * m.b), 1e-5), "{q}");
        }
        // Below the step nothing is rebuilt; a bad factor is refused and changes nothing.
        let before = c.clone();
        c.set_thrust_factor(1.2 + 0.5 * THRUST_FACTOR_STEP).unwrap();
        assert_eq!(c, before);
        for (bad, e) in [
            (f32::NAN, StepError::NonFinite(Signal::ThrustFactor)),
            (0.0, StepError::OutOfDomain(Signal::ThrustFactor)),
            (-1.0, StepError::OutOfDomain(Signal::ThrustFactor)),
        ] {
            assert_eq!(c.set_thrust_factor(bad), Err(e));
            assert_eq!(c, before);
        }
        // Back to 1: the nominal constants exactly.
        c.set_thrust_factor(1.0).unwrap();
        assert_eq!(c.config().model(), ctrl_at(&meas).config().model());
    }

    /// More drag holds a lower propeller speed at the top motor speed: the thrust cap falls
    /// with the drag factor, the model follows it, and bad factors are refused and change
    /// nothing.
    #[test]
    fn the_drag_factor_moves_the_model_and_the_levels() {
        let meas = hover_meas();
        let mut c = ctrl_at(&meas);
        let cap = c.thrust_cap();
        c.set_drag_factor(1.2).unwrap();
        assert_eq!(c.drag_factor(), 1.2);
        assert_eq!(c.config().model().k, 1.2 * model().k);
        assert!(
            c.thrust_cap() < 0.95 * cap,
            "{} against {cap}",
            c.thrust_cap()
        );
        let before = c.clone();
        c.set_drag_factor(1.2 + 0.5 * THRUST_FACTOR_STEP).unwrap();
        assert_eq!(c, before);
        for (bad, e) in [
            (f32::NAN, StepError::NonFinite(Signal::DragFactor)),
            (0.0, StepError::OutOfDomain(Signal::DragFactor)),
            (-2.0, StepError::OutOfDomain(Signal::DragFactor)),
        ] {
            assert_eq!(c.set_drag_factor(bad), Err(e));
            assert_eq!(c, before);
        }
        let r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        let cmd = c.step(&meas, &r).unwrap();
        assert!(cmd
            .voltages
            .iter()
            .all(|v| (0.0..=model().u_max).contains(v)));
        c.set_drag_factor(1.0).unwrap();
        assert_eq!(c.config().model(), ctrl_at(&meas).config().model());
    }

    /// A lower back-EMF constant turns the motors faster at a given supply: on an 11 V
    /// battery (below the 11.77 V that holds the rated 3000 rpm of the consistent vehicle) the
    /// believed top speed `u / (C_e eta)` rises by 1/0.9 until the rated speed binds, and the
    /// thrust cap with its square. Bad factors are refused and change nothing.
    #[test]
    fn the_back_emf_factor_moves_the_levels_the_supply_holds() {
        let meas = hover_meas();
        let mut c = ctrl_at(&meas);
        c.set_supply_voltage(11.0).unwrap();
        let low = c.thrust_cap();
        c.set_back_emf_factor(0.9).unwrap();
        assert_eq!(c.back_emf_factor(), 0.9);
        assert_eq!(c.config().model().ce, 0.9 * model().ce);
        let rated = 4.0 * model().b * model().w_max * model().w_max;
        // (1/0.9)^2 = 1.235 unless the rated speed binds first.
        let want = (low / (0.9 * 0.9)).fmin(rated);
        assert!(
            c.thrust_cap() > 1.05 * low,
            "{} against {low}",
            c.thrust_cap()
        );
        assert!(
            close(c.thrust_cap(), want, 1e-3),
            "{} against {want}",
            c.thrust_cap()
        );
        let before = c.clone();
        c.set_back_emf_factor(0.9 + 0.5 * THRUST_FACTOR_STEP)
            .unwrap();
        assert_eq!(c, before);
        for (bad, e) in [
            (f32::INFINITY, StepError::NonFinite(Signal::BackEmfFactor)),
            (0.0, StepError::OutOfDomain(Signal::BackEmfFactor)),
            (-0.5, StepError::OutOfDomain(Signal::BackEmfFactor)),
        ] {
            assert_eq!(c.set_back_emf_factor(bad), Err(e));
            assert_eq!(c, before);
        }
        c.set_back_emf_factor(1.0).unwrap();
        assert_eq!(c.config().model(), ctrl_at(&meas).config().model());
    }

    /// With the identification on, a vehicle whose motors hold their speed at a lower voltage
    /// than the nominal `C_e` says is followed (each step handed on, as a flight loop does):
    /// the factor moves from 1 toward the truth, and stays inside [`emf::FACTOR_RANGE`] for a
    /// truth beyond it.
    #[test]
    fn the_identification_follows_the_motors_it_is_fed() {
        let mut o = Options::baseline();
        o.back_emf_identification = Some(0.5);
        let cfg = Config::try_new(model(), Gains::baseline(), o, DT).unwrap();
        let meas = hover_meas();
        let r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        let m = model();
        for (truth, want) in [(0.85, 0.85), (0.5, emf::FACTOR_RANGE.0)] {
            let mut c = Bctt::new(cfg, &meas);
            let mut fed = meas;
            // The motors turn as fast as the voltage held over the last period allows on a
            // motor whose C_e is `truth` times the nominal.
            for _ in 0..5000 {
                let cmd = c.step(&fed, &r).unwrap();
                c.identify_back_emf(&fed.motor, &cmd.voltages);
                for (w, v) in fed.motor.iter_mut().zip(cmd.voltages) {
                    *w = (v - m.u_dead).fmax(0.0) / (truth * m.ce * m.eta);
                }
            }
            let f = c.back_emf_factor();
            // Five seconds are ten time constants: the lag is gone; what is left is the step
            // below which nothing is rebuilt.
            assert!(
                (f - want).abs() <= 2.0 * THRUST_FACTOR_STEP,
                "{f} against {want}"
            );
        }
    }

    /// With the drag identification on, propellers that a motor speed holds slower (or
    /// faster) than the nominal `k` says are followed: the factor moves from 1 toward the
    /// truth, and stays inside [`drag::FACTOR_RANGE`] for a truth beyond it. The thrust cap
    /// follows the propeller speed the rated motor speed holds on the identified `k`, and
    /// never passes the rated propeller speed's. Without it nothing moves.
    #[test]
    fn the_drag_identification_follows_the_propellers_it_is_fed() {
        let m = model();
        let r = Reference::hover([0.0, 0.0, 2.0], 0.0);
        let on = |o: Options| Config::try_new(m, Gains::baseline(), o, DT).unwrap();
        let mut o = Options::baseline();
        o.drag_identification = Some(0.5);
        let rated = Bctt::new(on(o), &hover_meas()).thrust_cap();
        for (truth, want) in [(1.15, 1.15), (0.85, 0.85), (0.5, drag::FACTOR_RANGE.0)] {
            // The hover motor speeds, and the propeller speed each holds on a `k` that is
            // `truth` times the nominal: k w^2 + c w = (n r / eta) w_e^2.
            let mut fed = hover_meas();
            let k = truth * m.k;
            let load = m.n * m.r / m.eta * fed.motor[0] * fed.motor[0];
            let w = (-m.c + bctt_math::sqrt(m.c * m.c + 4.0 * k * load)) / (2.0 * k);
            fed.prop = [w; 4];
            let mut c = Bctt::new(on(o), &fed);
            for _ in 0..5000 {
                c.step(&fed, &r).unwrap();
                c.identify_drag(&fed.motor, &fed.prop);
            }
            let f = c.drag_factor();
            // Ten time constants: the start's lag is gone; what is left is the step below
            // which nothing is rebuilt.
            assert!(
                (f - want).abs() <= 2.0 * THRUST_FACTOR_STEP,
                "{f} against {want}"
            );
            // 4 b w^2 with w the propeller speed the rated motor speed holds: on the nominal
            // `k` that is the rated propeller speed (the consistent vehicle's n), above it the
            // thrust falls with the speed, below it the rated speed caps it.
            let cap = c.thrust_cap();
            if truth > 1.0 {
                assert!(cap < 0.95 * rated, "{cap} against {rated}");
            } else {
                assert_eq!(cap, rated);
            }
            let mut off = Bctt::new(on(Options::baseline()), &fed);
            for _ in 0..100 {
                off.step(&fed, &r).unwrap();
                off.identify_drag(&fed.motor, &fed.prop);
            }
            assert_eq!(off.drag_factor(), 1.0);
        }
    }

    #[test]
    fn a_jump_of_the_reference_reaches_the_stages_shaped() {
        let meas = hover_meas();
        let mut o = Options::baseline();
        o.reference_shaping = Some(2.0);
        let cfg = Config::try_new(model(), Gains::baseline(), o, DT).unwrap();
        let mut shaped = Bctt::new(cfg, &meas);
        let mut plain = ctrl_at(&meas);
        let here = Reference::hover([0.0, 0.0, 2.0], 0.0);
        let there = Reference::hover([1.0, 0.0, 2.0], 0.0);
        let same = shaped.step(&meas, &here).unwrap();
        assert_eq!(same, plain.step(&meas, &here).unwrap());
        // At the jump the shaped reference is still `here`, with every derivative zero: the
        // command is exactly the one for `here`. The paper's law pitches at once toward the
        // new setpoint: (68)-(69) ask for 2.02 m/s^2 (baseline gains), theta_d = 0.2 rad.
        let held = plain.clone().step(&meas, &here).unwrap();
        assert_eq!(shaped.step(&meas, &there).unwrap(), held);
        let jumped = plain.step(&meas, &there).unwrap();
        assert!(
            close(jumped.chi2d[1], bctt_math::atan2(2.02, model().g), 1e-3),
            "{jumped:?}"
        );
        // Then the shaped reference leaves `here` smoothly: after 0.1 s (w t = 0.2) it has
        // moved 6e-5 m ((w t)^4 / 24), and asks for a tilt of a few milliradians.
        for _ in 0..100 {
            shaped.step(&meas, &there).unwrap();
        }
        let later = shaped.step(&meas, &there).unwrap();
        assert!(later.chi2d[1] > 0.0 && later.chi2d[1] < 0.02, "{later:?}");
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
        assert_eq!(cmd.saturation, Saturation::default());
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
        let y = YawYield {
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

    fn with_yield(y: YawYield) -> Options {
        Options {
            yaw_yield: Some(y),
            ..Options::yaw_last()
        }
    }

    const TRACKING_FROM_START: YawYield = YawYield {
        after_s: 0.05,
        retry_s: 0.2,
        capture_rad: 0.1,
        lost_rad: 0.3,
        rate_lost: f32::MAX,
        drift_lost: f32::MAX,
        with_thrust: false,
        thrust_hold_s: 0.0,
        reacquire_rate: 0.0,
        from_start: false,
    };

    #[test]
    fn yaw_waits_for_the_thrust_and_comes_back_at_once() {
        let meas = hover_meas();
        let y = YawYield {
            with_thrust: true,
            retry_s: 100.0,
            ..TRACKING_FROM_START
        };
        let mut c = ctrl_with(with_yield(y), &meas);
        // Ten metres below the reference: the thrust sits at its cap and yaw waits for it.
        let climb = Reference::hover([0.0, 0.0, 12.0], 0.0);
        let cmd = c.step(&meas, &climb).unwrap();
        assert!(cmd.t_d >= THRUST_AT_CAP * c.lim.t_cap, "{}", cmd.t_d);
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
        let y = YawYield {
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
            with_yield(YawYield {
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
        assert_eq!(
            c.state().position.int11,
            V3::zeros(),
            "the position integral holds"
        );
        let mut free = ctrl_at(&meas);
        free.step(&meas, &far).unwrap();
        assert!(
            free.state().position.int11[2] < 0.0,
            "without the option it integrates"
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
        assert!(c.lim.we_max < m.we_max && c.lim.t_max < m.thrust_max());
        let far = Reference::hover([0.0, 0.0, 50.0], 0.0);
        for _ in 0..200 {
            let cmd = c.step(&meas, &far).unwrap();
            assert!(cmd.voltages.iter().all(|v| *v <= 11.5), "{cmd:?}");
            assert!(cmd.t_d <= 0.85 * c.lim.t_max * (1.0 + 1e-6));
            assert!(cmd.chi5d.iter().all(|w| *w <= c.lim.we_max));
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

//! The peer: PX4's multicopter cascade (PX4-Autopilot v1.13-v1.15), stage by stage from its
//! sources, on the same [`Measurement`] and [`Reference`] as the BCTTC and the PD.
//!
//! One [`Px4::step`] runs, at the loop's rate:
//! 1. `mc_pos_control` (`px4/position.rs`): position P with the reference's velocity and
//!    acceleration fed forward, the velocity PID in acceleration units, the thrust vector with
//!    the tilt limit, vertical priority and anti-windup;
//! 2. the thrust vector and the reference's yaw to an attitude setpoint (`bodyzToAttitude`);
//! 3. `mc_att_control` (`px4/attitude.rs`): the reduced-attitude quaternion law;
//! 4. the gyro through `IMU_GYRO_CUTOFF`, its difference quotient through `IMU_DGYRO_CUTOFF`
//!    (`px4/filter.rs`), and `mc_rate_control` (`px4/rate.rs`): the rate PID;
//! 5. `control_allocator` (`px4/allocation.rs`): sequential desaturation, airmode off, and the thrust
//!    model `THR_MDL_FAC`;
//! 6. the actuator outputs to ESC input voltages, as the airframe's output range sets them.
//!
//! PX4 runs the position loop at the estimator's rate (50-250 Hz) and the attitude and rate
//! loops at the gyro's; here all run every tick.
//!
//! # What 1.0 is on this vehicle
//!
//! PX4's controls are normalized. With rotor thrusts `t_i` in units of one rotor's full thrust
//! `b (w^m)^2` (the top of Proposition 1's propeller range) and PX4's normalization of the
//! plus layout's pseudo-inverse (`px4/allocation.rs`), each rotor gets
//! `t_i = T +- 0.707 tau_roll (or tau_pitch) +- tau_yaw`, so that:
//! - **thrust 1.0** is every rotor at full thrust, `4 b (w^m)^2` (12.36 N on the consistent
//!   vehicle, whose hover takes 0.516 of it);
//! - **roll or pitch torque 1.0** is `sqrt(2) l b (w^m)^2` (1.014 N m there);
//! - **yaw torque 1.0** is `4 k (w^m)^2` (0.296 N m there).
//!
//! # From actuator output to duty cycle
//!
//! The thrust model turns `t_i` into the actuator output `u_i` in [0, 1]; the airframe's output
//! range maps `u = 0` to the ESC's dead zone `u_5^0` (the motor just stopped, PX4's disarmed /
//! `PWM_MIN` end) and `u = 1` to the input voltage that holds a motor steady at `w_e^m`
//! (`u_5^0` plus [`NominalModel::steady_voltage`] at the rated speed): as a PX4 user sets
//! `PWM_MAX` (or the DShot range) to the motor's rated top. In between the voltage is linear in
//! `u`, capped at the measured supply; the firmware divides it by the battery voltage for the
//! duty cycle, as for every controller. The motors' steady speed is nearly linear in the
//! voltage (back-EMF dominates), so thrust goes nearly as `u^2`: `THR_MDL_FAC` near 1 describes
//! this vehicle, PX4's default 0 does not.

pub(crate) mod allocation;
pub(crate) mod attitude;
pub(crate) mod filter;
pub mod params;
pub(crate) mod position;
pub(crate) mod rate;

/// nalgebra's `norm` and `normalize` with the root from `bctt_math` (the M4F's `VSQRT.F32`):
/// nalgebra's reach `libm::sqrtf` on the MCU, a software routine. The same arithmetic
/// otherwise (the root of `norm_squared`, the vector divided by it), so the same bits.
pub(crate) trait Norms: Sized {
    /// The Euclidean norm.
    fn norm_f(&self) -> f32;
    /// Scaled to unit norm.
    fn normalized_f(&self) -> Self;
}

impl<const R: usize> Norms for nalgebra::SVector<f32, R> {
    #[inline]
    fn norm_f(&self) -> f32 {
        bctt_math::sqrt(self.norm_squared())
    }
    #[inline]
    fn normalized_f(&self) -> Self {
        self.unscale(self.norm_f())
    }
}

impl Norms for Quaternion<f32> {
    #[inline]
    fn norm_f(&self) -> f32 {
        self.coords.norm_f()
    }
    #[inline]
    fn normalized_f(&self) -> Self {
        Quaternion::from(self.coords.normalized_f())
    }
}

use crate::io::{Measurement, Reference, Signal, StepError};
use crate::model::NominalModel;
use allocation::Mixer;
use attitude::AttitudeGains;
use bctt_math::MinMax;
use filter::LowPass2;
use nalgebra::{Quaternion, Vector3};
pub use params::{ParamError, Px4Params};
use position::{Position, PositionGains, Setpoint};
use rate::{Rate, RateGains};

/// Why the peer cannot be built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Px4Error {
    /// The control period is not a positive finite number of seconds.
    Period,
    /// The vehicle's effectiveness matrix is singular (an arm or a drag factor of zero).
    Effectiveness,
    /// The vehicle cannot hover within its thrust: `m g` above `4 b (w^m)^2`.
    Hover,
}

impl core::fmt::Display for Px4Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Period => "the control period must be a positive number of seconds",
            Self::Effectiveness => "the vehicle's effectiveness matrix is singular",
            Self::Hover => "the vehicle cannot hover within its full thrust",
        })
    }
}

/// One step's output, with what each stage asked.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Px4Command {
    /// ESC input voltages, V, in `[0, min(u_5^m, supply)]`.
    pub voltages: [f32; 4],
    /// Actuator outputs in [0, 1] after the thrust model.
    pub outputs: [f32; 4],
    /// Rotor thrusts the allocator gave, in units of `b (w^m)^2`, in [0, 1].
    pub rotor_thrusts: [f32; 4],
    /// The thrust vector of the position stage, normalized, earth frame, z up.
    pub thrust_setpoint: [f32; 3],
    /// The collective thrust asked, N.
    pub thrust: f32,
    /// The attitude setpoint as `[phi, theta, psi]`, rad.
    pub chi2d: [f32; 3],
    /// The body-rate setpoint, rad/s.
    pub rate_setpoint: [f32; 3],
    /// The normalized torque the rate stage asked.
    pub torque: [f32; 3],
    /// The normalized torque the allocator could not give.
    pub unallocated: [f32; 3],
}

/// PX4's cascade on one vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Px4 {
    params: Px4Params,
    dt: f32,
    position: Position,
    attitude: AttitudeGains,
    rate: Rate,
    mixer: Mixer,
    gyro: [LowPass2; 3],
    dgyro: [LowPass2; 3],
    last_gyro: Option<Vector3<f32>>,
    /// Rotor speed of thrust 1, `w^m`, rad/s.
    w_max: f32,
    /// One rotor's full thrust `b (w^m)^2`, N.
    rotor_thrust_max: f32,
    u_dead: f32,
    /// ESC input at output 1, V.
    v_full: f32,
    /// Top of the ESC input range now: `min(u_5^m, supply)`, V.
    v_top: f32,
    hover: f32,
}

/// The collective thrust that hovers the nominal vehicle, in PX4's units (before the thrust
/// model `f`): the actuator output of the steady hover voltage, through `f u^2 + (1 - f) u`.
pub fn hover_thrust(model: &NominalModel, f: f32) -> Result<f32, Px4Error> {
    let h = model.hover();
    let full = model.steady_voltage(model.motor_speed_for_prop(model.w_max));
    if !(h.w <= model.w_max && full > 0.0) {
        return Err(Px4Error::Hover);
    }
    let u = h.voltage / full;
    Ok(f * u * u + (1.0 - f) * u)
}

impl Px4 {
    /// The cascade with `params` on the nominal `model`, stepped every `dt` s.
    pub fn new(model: NominalModel, params: Px4Params, dt: f32) -> Result<Self, Px4Error> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Px4Error::Period);
        }
        let hover = match params.mpc_thr_hover {
            Some(h) => h,
            None => hover_thrust(&model, params.thr_mdl_fac)?,
        };
        let mixer = Mixer::plus(model.l, model.k / model.b).ok_or(Px4Error::Effectiveness)?;
        let p = &params;
        let rates = [p.mc_rollrate_max, p.mc_pitchrate_max, p.mc_yawrate_max].map(f32::to_radians);
        let rate_gains = RateGains {
            p: Vector3::new(
                p.mc_rollrate_k * p.mc_rollrate_p,
                p.mc_pitchrate_k * p.mc_pitchrate_p,
                p.mc_yawrate_k * p.mc_yawrate_p,
            ),
            i: Vector3::new(
                p.mc_rollrate_k * p.mc_rollrate_i,
                p.mc_pitchrate_k * p.mc_pitchrate_i,
                p.mc_yawrate_k * p.mc_yawrate_i,
            ),
            d: Vector3::new(
                p.mc_rollrate_k * p.mc_rollrate_d,
                p.mc_pitchrate_k * p.mc_pitchrate_d,
                p.mc_yawrate_k * p.mc_yawrate_d,
            ),
            ff: Vector3::new(p.mc_rollrate_ff, p.mc_pitchrate_ff, p.mc_yawrate_ff),
            int_lim: Vector3::new(p.mc_rr_int_lim, p.mc_pr_int_lim, p.mc_yr_int_lim),
        };
        let full = model.steady_voltage(model.motor_speed_for_prop(model.w_max));
        Ok(Self {
            params,
            dt,
            position: Position::new(PositionGains::from_params(p, hover), dt, p.mpc_veld_lp),
            attitude: AttitudeGains::new(
                p.mc_roll_p,
                p.mc_pitch_p,
                p.mc_yaw_p,
                p.mc_yaw_weight,
                rates,
            ),
            rate: Rate::new(rate_gains),
            mixer,
            gyro: [LowPass2::new(p.imu_gyro_cutoff, dt); 3],
            dgyro: [LowPass2::new(p.imu_dgyro_cutoff, dt); 3],
            last_gyro: None,
            w_max: model.w_max,
            rotor_thrust_max: model.b * model.w_max * model.w_max,
            u_dead: model.u_dead,
            v_full: (model.u_dead + full).fmin(model.u_max),
            v_top: model.u_max,
            hover,
        })
    }

    /// The parameters flown.
    pub fn params(&self) -> &Px4Params {
        &self.params
    }

    /// The hover thrust flown (`MPC_THR_HOVER`), normalized.
    pub fn hover(&self) -> f32 {
        self.hover
    }

    /// Never command more than `volts` (the measured supply); refused unless finite and
    /// positive, and then nothing changes.
    pub fn set_supply_voltage(&mut self, volts: f32) -> Result<(), StepError> {
        if !(volts.is_finite() && volts > 0.0) {
            return Err(StepError::NonFinite(Signal::Supply));
        }
        self.v_top = volts;
        Ok(())
    }

    /// One period. Inputs are checked as by [`crate::Bctt::step`]; on error nothing changes.
    pub fn step(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<Px4Command, StepError> {
        crate::io::check(meas, reference)?;
        let mut next = *self;
        let cmd = next.advance(meas, reference);
        let cmd = next.commit(cmd)?;
        *self = next;
        Ok(cmd)
    }

    /// One period of the attitude and rate loops alone, as PX4 flies an attitude setpoint
    /// (offboard attitude, stabilized): turn toward the roll, pitch, yaw `euler_sp` (rad) with
    /// the normalized collective `thrust` (0..1) and `yaw_rate` (rad/s) fed forward. Inputs
    /// are checked as by [`Px4::step`]; on error nothing changes.
    pub fn step_attitude(
        &mut self,
        meas: &Measurement,
        euler_sp: [f32; 3],
        thrust: f32,
        yaw_rate: f32,
    ) -> Result<Px4Command, StepError> {
        let reference = Reference {
            yaw: euler_sp[2],
            yaw_rate,
            ..Reference::default()
        };
        crate::io::check(meas, &reference)?;
        if !(crate::io::finite(&euler_sp) && thrust.is_finite()) {
            return Err(StepError::NonFinite(Signal::Reference));
        }
        let mut next = *self;
        let qd = attitude::from_euler(&euler_sp);
        let thr = attitude::dcm_z(&qd) * thrust.clamp(0.0, 1.0);
        let cmd = next.inner(meas, &qd, thr, yaw_rate);
        let cmd = next.commit(cmd)?;
        *self = next;
        Ok(cmd)
    }

    fn commit(&self, cmd: Px4Command) -> Result<Px4Command, StepError> {
        let finite = crate::io::finite(&cmd.voltages)
            && crate::io::finite(&cmd.torque)
            && cmd.thrust.is_finite();
        if finite {
            Ok(cmd)
        } else {
            Err(StepError::NonFinite(Signal::Internal))
        }
    }

    fn advance(&mut self, meas: &Measurement, reference: &Reference) -> Px4Command {
        let sp = Setpoint {
            position: Vector3::from(reference.position),
            velocity: Vector3::from(reference.velocity),
            acceleration: Vector3::from(reference.acceleration),
        };
        let thr = self.position.update(
            &sp,
            &Vector3::from(meas.position),
            &Vector3::from(meas.velocity),
            self.dt,
        );
        let collective = thr.norm_f();
        let body_z = if collective > f32::EPSILON {
            thr / collective
        } else {
            Vector3::z()
        };
        let qd = attitude::thrust_to_attitude(&body_z, reference.yaw);
        self.inner(meas, &qd, thr, reference.yaw_rate)
    }

    /// The attitude, rate and allocation stages toward `qd` with the thrust vector `thr`.
    fn inner(
        &mut self,
        meas: &Measurement,
        qd: &Quaternion<f32>,
        thr: Vector3<f32>,
        yaw_rate: f32,
    ) -> Px4Command {
        let dt = self.dt;
        let collective = thr.norm_f();
        let q = attitude::from_euler(&meas.euler);
        let rate_sp = attitude::rate_setpoint(&self.attitude, &q, qd, yaw_rate);
        let gyro = Vector3::from(meas.rates);
        let accel_raw = match self.last_gyro {
            Some(last) => (gyro - last) / dt,
            None => Vector3::zeros(),
        };
        self.last_gyro = Some(gyro);
        let rates = Vector3::from_fn(|i, _| self.gyro[i].update(gyro[i]));
        let accel = Vector3::from_fn(|i, _| self.dgyro[i].update(accel_raw[i]));
        let torque = self.rate.update(&rates, &rate_sp, &accel, dt);
        let (t, unallocated) = self.mixer.allocate(&torque, collective);
        self.rate.set_unallocated(&unallocated);
        let outputs =
            t.map(|ti| allocation::thrust_to_output(ti, self.params.thr_mdl_fac).fmin(1.0));
        let top = self.v_full.fmin(self.v_top);
        let voltages = outputs.map(|u| {
            if top > self.u_dead {
                self.u_dead + u * (top - self.u_dead)
            } else {
                top.fmax(0.0)
            }
        });
        Px4Command {
            voltages: voltages.into(),
            outputs: outputs.into(),
            rotor_thrusts: t.into(),
            thrust_setpoint: thr.into(),
            thrust: collective * 4.0 * self.rotor_thrust_max,
            chi2d: euler_of(qd),
            rate_setpoint: rate_sp.into(),
            torque: torque.into(),
            unallocated: unallocated.into(),
        }
    }

    /// The rotor squares the allocation asks for, rad^2/s^2: `t_i (w^m)^2`.
    pub fn rotor_squares(&self, cmd: &Px4Command) -> [f32; 4] {
        let w2 = self.w_max * self.w_max;
        cmd.rotor_thrusts.map(|t| t * w2)
    }

    /// The propeller speeds the allocation asks for, rad/s: `sqrt(t_i) w^m`.
    pub fn propeller_speeds(&self, cmd: &Px4Command) -> [f32; 4] {
        cmd.rotor_thrusts.map(|t| bctt_math::sqrt(t) * self.w_max)
    }
}

/// Roll, pitch, yaw (rad) of a body-to-earth quaternion, `R_z R_y R_x`.
fn euler_of(q: &Quaternion<f32>) -> [f32; 3] {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    [
        bctt_math::atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
        bctt_math::asin((2.0 * (w * y - z * x)).clamp(-1.0, 1.0)),
        bctt_math::atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
    ]
}

/// Thrust per rotor at output `u` of the nominal vehicle in steady state, in units of
/// `b (w^m)^2`: the curve a static thrust test measures, from which `THR_MDL_FAC` is fitted.
pub fn static_thrust(model: &NominalModel, u: f32) -> f32 {
    let full = model.steady_voltage(model.motor_speed_for_prop(model.w_max));
    let v = u.clamp(0.0, 1.0) * full;
    // Invert steady_voltage (a quadratic in w_e) and the propeller's steady load.
    let a = model.ra * model.n * model.r / model.cm;
    let b = model.ce * model.eta;
    let we = if a > 0.0 {
        (-b + bctt_math::sqrt(b * b + 4.0 * a * v)) / (2.0 * a)
    } else {
        v / b
    };
    // u_4(w_e) = n r w_e^2 / eta = k w^2 + c w.
    let load = model.n * model.r * we * we / model.eta;
    let w =
        (-model.c + bctt_math::sqrt(model.c * model.c + 4.0 * model.k * load)) / (2.0 * model.k);
    (w / model.w_max) * (w / model.w_max)
}

/// The thrust model factor `f` that fits `f u^2 + (1 - f) u` to [`static_thrust`] at
/// `u = 0.1, 0.2, ..., 1.0` by least squares: PX4's documented procedure (a static thrust test
/// at ten outputs), on the nominal vehicle. Clamped to PX4's range [0, 1].
pub fn fit_thrust_model(model: &NominalModel) -> f32 {
    // t - u = f (u^2 - u): one unknown, least squares.
    let (mut num, mut den) = (0.0f32, 0.0f32);
    for i in 1..=10 {
        let u = i as f32 / 10.0;
        let x = u * u - u;
        num += x * (static_thrust(model, u) - u);
        den += x * x;
    }
    (num / den).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::DT;

    fn px4() -> Px4 {
        Px4::new(NominalModel::consistent(), Px4Params::px4_default(), DT).unwrap()
    }

    /// The vehicle's own hover thrust: at it the rotors give `m g`. With `THR_MDL_FAC` = 0
    /// the output is the thrust command, and steady thrust goes nearly as its square.
    #[test]
    fn hover_thrust_is_the_vehicles_own() {
        let m = NominalModel::consistent();
        for f in [0.0, fit_thrust_model(&m)] {
            let h = hover_thrust(&m, f).unwrap();
            let u = allocation::thrust_to_output(h, f);
            let thrust = 4.0 * static_thrust(&m, u) * m.b * m.w_max * m.w_max;
            assert!(
                (thrust - m.m * m.g).abs() < 1e-3 * m.m * m.g,
                "{f}: {thrust}"
            );
        }
    }

    /// The static thrust test of this vehicle fits `THR_MDL_FAC` near 1 (thrust nearly
    /// quadratic in the output), and the fitted curve lies within 2 % of full thrust of the
    /// measured at every tested output.
    #[test]
    fn the_thrust_model_fits_the_vehicle() {
        let m = NominalModel::consistent();
        let f = fit_thrust_model(&m);
        assert!(f > 0.9, "{f}");
        for i in 1..=10 {
            let u = i as f32 / 10.0;
            let fit = f * u * u + (1.0 - f) * u;
            assert!((fit - static_thrust(&m, u)).abs() < 0.02, "{u}");
        }
        assert!((static_thrust(&m, 1.0) - 1.0).abs() < 1e-4);
    }

    /// At rest on the setpoint the four voltages are equal and hold the hover.
    #[test]
    fn hover_on_the_setpoint_commands_the_hover_voltage() {
        let m = NominalModel::consistent();
        let mut c = Px4::new(m, Px4Params::px4_default(), DT).unwrap();
        let h = m.hover();
        let meas = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
        let cmd = c
            .step(&meas, &Reference::hover([0.0, 0.0, 1.0], 0.0))
            .unwrap();
        for v in cmd.voltages {
            assert!(
                (v - h.nominal_voltage).abs() < 1e-3,
                "{v} {}",
                h.nominal_voltage
            );
        }
    }

    /// A refused input leaves the state as it was.
    #[test]
    fn bad_input_changes_nothing() {
        let mut c = px4();
        let before = c;
        let mut meas = Measurement::at_rest([0.0; 3], 0.0, 0.0);
        meas.velocity[1] = f32::NAN;
        assert!(c.step(&meas, &Reference::hover([0.0; 3], 0.0)).is_err());
        meas.velocity[1] = 0.0;
        meas.euler[0] = 2.0;
        assert!(c.step(&meas, &Reference::hover([0.0; 3], 0.0)).is_err());
        assert_eq!(c, before);
        assert!(c.set_supply_voltage(f32::INFINITY).is_err());
        assert_eq!(c, before);
    }

    /// Whatever the input, the voltages stay inside `[0, min(u_5^m, supply)]`.
    #[test]
    fn voltages_stay_in_the_actuator_range() {
        let mut c = px4();
        c.set_supply_voltage(11.0).unwrap();
        for k in 0..200 {
            let s = k as f32;
            let mut meas = Measurement::at_rest([0.0; 3], 0.0, 0.0);
            meas.position = [
                bctt_math::sin(s) * 50.0,
                bctt_math::cos(s) * 30.0,
                s - 100.0,
            ];
            meas.velocity = [bctt_math::sin(3.0 * s) * 20.0, 0.0, bctt_math::cos(s) * 9.0];
            meas.euler = [bctt_math::sin(s) * 1.4, bctt_math::cos(2.0 * s) * 1.4, s];
            meas.rates = [bctt_math::sin(5.0 * s) * 30.0, 0.0, -10.0];
            let cmd = c.step(&meas, &Reference::hover([0.0; 3], 0.3)).unwrap();
            for v in cmd.voltages {
                assert!((0.0..=11.0).contains(&v), "{v}");
            }
        }
    }
}

//! The PD baseline of Section VI, made to mean what it evidently intends.
//!
//! As printed, `U_1 = K_p1 (chi_11 - chi_11d) + K_d1 (...)` is positive feedback and has no
//! gravity term, and the derivative term reads `chi_12' - chi_12d'` (accelerations). This
//! implementation uses negative feedback on the position and velocity errors with gravity
//! feed-forward, `U_1 = -K_p1 e_11 - K_d1 (chi_12 - chi_11d') + [0, 0, g]`; `T = m |U_1|`
//! saturated as (74)'s first line does, `phi_d` and `theta_d` from `U_1` by the nonsingular
//! form of (74); the attitude PD acts on the
//! Euler angles and their rates `G_2(chi_2) chi_3`, with `phi_d' = theta_d' = 0` (the PD has no
//! derivative of the extracted angles) and `psi_d'` from the reference, the yaw error wrapped
//! to [-pi, pi] as the BCTTC's is. The torques
//! `U_2, U_3, U_4` and `T` are mapped to rotor squares by the inverse of (7), (13), i.e. (100);
//! every negative square is counted (the paper's Fig. 15) and clipped to `[0, (w^m)^2]`. An
//! open-loop ESC mapping, the steady-state inverse of the motor and propeller chain, turns the
//! desired propeller speeds into voltages.

use crate::config::Extraction;
use crate::constraints::{extract, rotor_squares};
use crate::io::{Measurement, Reference, StepError};
use crate::model::NominalModel;
use bctt_math::MinMax;
use nalgebra::{Vector3, Vector4};

/// PD gains of Section VI. Units: `kp1` 1/s^2, `kd1` 1/s (accelerations per metre and per m/s);
/// `kp2..kp4` N m/rad, `kd2..kd4` N m s/rad.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PdGains {
    /// Position gain per axis.
    pub kp1: [f32; 3],
    /// Velocity gain per axis.
    pub kd1: [f32; 3],
    /// Roll proportional gain.
    pub kp2: f32,
    /// Roll derivative gain.
    pub kd2: f32,
    /// Pitch proportional gain.
    pub kp3: f32,
    /// Pitch derivative gain.
    pub kd3: f32,
    /// Yaw proportional gain.
    pub kp4: f32,
    /// Yaw derivative gain.
    pub kd4: f32,
}

impl PdGains {
    /// Section VI as printed. With the sign and gravity errata fixed they still diverge
    /// (about t = 15 s) behind an open-loop ESC and demand a negative rotor square in most
    /// ticks: what the paper compared against.
    pub const fn paper() -> Self {
        Self {
            kp1: [20.0, 100.0, 150.0],
            kd1: [10.0; 3],
            kp2: 1.0,
            kd2: 0.3,
            kp3: 1.0,
            kd3: 0.3,
            kp4: 1.5,
            kd4: 0.5,
        }
    }

    /// Gains that fly behind the open-loop ESC without disturbances (errata): the PD used for
    /// the Table II analog.
    pub const fn flying() -> Self {
        Self {
            kp1: [0.5; 3],
            kd1: [1.0; 3],
            kp2: 0.15,
            kd2: 0.1,
            kp3: 0.15,
            kd3: 0.1,
            kp4: 0.1,
            kd4: 0.1,
        }
    }
}

/// The output of one PD step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PdCommand {
    /// Nominal ESC input voltages, V, in `[0, u_5^m]`.
    pub voltages: [f32; 4],
    /// The rotor squares the PD asked for, before clipping, rad^2/s^2.
    pub rotor_squares: [f32; 4],
    /// Desired propeller speeds after clipping the squares, rad/s.
    pub propeller_speeds: [f32; 4],
    /// How many of the squares were negative.
    pub negative_squares: u8,
    /// Desired thrust `sat(m |U_1|)` of (74), N.
    pub thrust: f32,
    /// `[phi_d, theta_d, psi_d]`, rad.
    pub chi2d: [f32; 3],
}

/// The PD baseline controller. Stateless but for its counters.
#[derive(Clone, Debug, PartialEq)]
pub struct Pd {
    model: NominalModel,
    /// Top of the ESC input range now: `min(u_5^m, supply)`, V.
    u_top: f32,
    gains: PdGains,
    max_tilt: f32,
    negative_ticks: u32,
}

impl Pd {
    /// A PD with the given nominal model and gains.
    pub fn new(model: NominalModel, gains: PdGains) -> Self {
        Self {
            u_top: model.u_max,
            model,
            gains,
            max_tilt: crate::config::DEFAULT_MAX_TILT,
            negative_ticks: 0,
        }
    }

    /// Never command more than `volts` (the measured supply); non-finite or non-positive values
    /// are ignored.
    pub fn set_supply_voltage(&mut self, volts: f32) {
        if volts.is_finite() && volts > 0.0 {
            self.u_top = volts.fmin(self.model.u_max);
        }
    }

    /// How many steps demanded at least one negative rotor square.
    pub fn negative_square_ticks(&self) -> u32 {
        self.negative_ticks
    }

    /// One step. Inputs are checked as by [`crate::Bctt::step`]; on error nothing changes.
    pub fn step(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<PdCommand, StepError> {
        crate::io::check(meas, reference)?;
        let m = &self.model;
        let g = &self.gains;
        let e11 = Vector3::from(meas.position) - Vector3::from(reference.position);
        let e12 = Vector3::from(meas.velocity) - Vector3::from(reference.velocity);
        let u1 = -Vector3::from(g.kp1).component_mul(&e11)
            - Vector3::from(g.kd1).component_mul(&e12)
            + Vector3::new(0.0, 0.0, m.g);
        // T and the angles from U_1 "according to (74)": T = sat(m |U_1|; 2 b w^2, 2 b w^2).
        // The torques get no such care: the PD knows nothing of the rotor-square constraints.
        let att = extract(
            &u1,
            reference.yaw,
            m.m,
            m.thrust_max(),
            Extraction::Nonsingular,
            self.max_tilt,
        );
        let thrust = att.t_d;
        let [phi, theta, psi] = meas.euler;
        let [p, q, r] = meas.rates;
        let (sphi, cphi) = bctt_math::sincos(phi);
        let (sth, cth) = bctt_math::sincos(theta);
        // Euler rates G_2(chi_2) chi_3, (8)-(9).
        let phi_dot = p + (sphi * q + cphi * r) * sth / cth;
        let theta_dot = cphi * q - sphi * r;
        let psi_dot = (sphi * q + cphi * r) / cth;
        let u2 = -g.kp2 * (phi - att.phi_d) - g.kd2 * phi_dot;
        let u3 = -g.kp3 * (theta - att.theta_d) - g.kd3 * theta_dot;
        // The yaw error wrapped to [-pi, pi], as the BCTTC's: a heading that crosses +-pi is a
        // small error, not a full turn.
        let e_psi = crate::law::wrap_pi(psi - reference.yaw);
        let u4 = -g.kp4 * e_psi - g.kd4 * (psi_dot - reference.yaw_rate);
        let squares = rotor_squares(thrust, &Vector3::new(u2, u3, u4), m.b, m.k, m.l);
        let negative = squares.iter().filter(|q| **q < 0.0).count() as u8;
        let w_max_sq = m.w_max * m.w_max;
        let speeds: Vector4<f32> = squares.map(|sq| bctt_math::sqrt(sq.clamp(0.0, w_max_sq)));
        let volts: Vector4<f32> = speeds.map(|w| {
            let we = m.motor_speed_for_prop(w).fmin(m.we_max);
            let applied = m.steady_voltage(we);
            if applied > 0.0 {
                (applied + m.u_dead).fmin(self.u_top)
            } else {
                0.0
            }
        });
        let cmd = PdCommand {
            voltages: volts.into(),
            rotor_squares: squares.into(),
            propeller_speeds: speeds.into(),
            negative_squares: negative,
            thrust,
            chi2d: [att.phi_d, att.theta_d, reference.yaw],
        };
        if !(cmd.voltages.iter().all(|v| v.is_finite()) && thrust.is_finite()) {
            return Err(StepError::NonFinite(crate::io::Signal::Internal));
        }
        if negative > 0 {
            self.negative_ticks = self.negative_ticks.saturating_add(1);
        }
        Ok(cmd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A heading just past +pi with the reference just past -pi is a small error: the PD asks
    /// for the rotor squares of that small error, not of a turn the long way round (6.2 rad).
    #[test]
    fn the_yaw_error_is_wrapped_across_pi() {
        let m = NominalModel::consistent();
        let h = m.hover();
        let squares = |psi: f32, psi_ref: f32| {
            let mut meas = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
            meas.euler[2] = psi;
            let r = Reference::hover([0.0, 0.0, 1.0], psi_ref);
            let mut pd = Pd::new(m, PdGains::flying());
            pd.step(&meas, &r).unwrap().rotor_squares
        };
        // 3.1 - (-3.1) = 6.2 rad is -0.0832 rad wrapped.
        let across = squares(3.1, -3.1);
        let near = squares(6.2 - 2.0 * core::f32::consts::PI, 0.0);
        let level = squares(0.0, 0.0);
        for i in 0..4 {
            // The two small errors agree to the f32 rounding of the wrap (1e-6 rad of yaw,
            // about 0.05 of a square of 5e4 rad^2/s^2 at these gains; unwrapped, 6.2 rad asks
            // for 75 times the yaw torque); and they do turn the rotor pairs apart (2 800
            // rad^2/s^2 from the level hover's).
            assert!((across[i] - near[i]).abs() < 0.05, "{across:?} {near:?}");
            assert!(
                (across[i] - level[i]).abs() > 1000.0,
                "{across:?} {level:?}"
            );
        }
    }
}

//! The inputs and errors every controller of this crate shares: the full-state
//! [`Measurement`], the [`Reference`] sample, and why a step was refused. No controller owns
//! them; the BCTTC and the PD baseline both import them from here.

use core::fmt;

/// A full-state measurement (the paper's controller is full-state feedback).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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
    /// `chi_11d''`: its second derivative, m/s^2. The paper's (66) filters it out of (68);
    /// [`crate::Options::reference_feedforward`] feeds it to (69) exactly.
    pub acceleration: [f32; 3],
    /// `chi_11d'''`: its third derivative, m/s^3. With
    /// [`crate::Options::reference_feedforward`] it gives the rate of the attitude the
    /// reference asks for, fed past the filter (75).
    pub jerk: [f32; 3],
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
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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
    /// The supply voltage given to [`crate::Bctt::set_supply_voltage`].
    Supply,
    /// The thrust factor given to [`crate::Bctt::set_thrust_factor`].
    ThrustFactor,
    /// An internal value overflowed (inputs finite but so large that the control law did not
    /// stay finite).
    Internal,
    /// The back-EMF factor given to [`crate::Bctt::set_back_emf_factor`].
    BackEmfFactor,
    /// The drag factor given to [`crate::Bctt::set_drag_factor`].
    DragFactor,
}

/// Why a step was refused. The controller's state is left exactly as it was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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

/// True when every value is finite and their sum is: an infinity or a NaN anywhere makes the
/// sum an infinity or a NaN, and `s - s` is then NaN, where it is 0 for a finite sum. One
/// addition a value (on the Cortex-M4F a third fewer instructions than `x * 0` summed). A sum
/// beyond f32's range (3.4e38) counts as not finite too: no signal or state of the controller
/// comes within thirty orders of magnitude of it but one that has already diverged.
#[inline]
pub(crate) fn finite(v: &[f32]) -> bool {
    let sum = v.iter().fold(0.0f32, |a, x| a + x);
    #[allow(clippy::eq_op)] // The point: NaN for an infinite or NaN sum, 0 otherwise.
    let zero = sum - sum;
    zero == 0.0
}

/// Refuse a non-finite measurement or reference, or roll or pitch at or beyond pi/2
/// (Assumption 1).
pub(crate) fn check(m: &Measurement, r: &Reference) -> Result<(), StepError> {
    use Signal::*;
    let half_pi = core::f32::consts::FRAC_PI_2;
    // One sum over everything on the way every step takes; the signal is named only when it
    // fails.
    let sum = |v: &[f32]| v.iter().fold(0.0f32, |a, x| a + x);
    let all = sum(&m.position)
        + sum(&m.velocity)
        + sum(&m.euler)
        + sum(&m.rates)
        + sum(&m.prop)
        + sum(&m.motor)
        + sum(&r.position)
        + sum(&r.velocity)
        + sum(&r.acceleration)
        + sum(&r.jerk)
        + r.yaw
        + r.yaw_rate;
    let tilt_ok = m.euler[0].abs() < half_pi && m.euler[1].abs() < half_pi;
    if finite(&[all]) && tilt_ok {
        return Ok(());
    }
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
        && finite(&r.jerk)
        && r.yaw.is_finite()
        && r.yaw_rate.is_finite())
    {
        return Err(StepError::NonFinite(Reference));
    }
    if m.euler[0].abs() >= half_pi || m.euler[1].abs() >= half_pi {
        return Err(StepError::OutOfDomain(Euler));
    }
    Ok(())
}

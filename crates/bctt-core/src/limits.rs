//! The limits of Proposition 1 for the supply the battery delivers now: the ESC input range,
//! the motor and propeller speed bounds (28)-(31) and the thrust levels of (34)-(36), (49)-(51)
//! built on them. Every stage reads its levels from here, so constraints travel backwards from
//! the motors: no stage asks for more than the one below can deliver.

use crate::model::NominalModel;
use bctt_math::MinMax;

/// The limits of Proposition 1 for the voltage the battery can deliver: recomputed when the
/// measured supply changes ([`crate::Bctt::set_supply_voltage`]), so that no level asks for more than
/// the battery gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Limits {
    /// Top of the ESC input range: `min(u_5^m, supply)`, V.
    pub u_top: f32,
    /// Motor speed bound `w_e^m`: the rated speed, or the steady speed the supply reaches.
    pub we_max: f32,
    /// `4 b (w^m)^2` with `w^m` the propeller speed that motor bound holds, N.
    pub t_max: f32,
    /// `reserve * t_max`, N.
    pub t_cap: f32,
    /// Level of u_11d, u_12d and half-range of u_13d: `4 b (w^m)^2 / m` (51).
    pub u1_level: f32,
    /// `(w^m)^2`.
    pub w_max_sq: f32,
    /// `n r (w_e^m)^2 / eta` (31).
    pub u4_max: f32,
    /// Applied voltage that holds `w_e^m` against the nominal load, V.
    pub v_hold_we_max: f32,
}

impl Limits {
    /// The limits for a supply of `supply_v` volts (`None`: the rated ESC range).
    pub fn new(m: &NominalModel, reserve: f32, supply_v: Option<f32>) -> Self {
        let u_top = supply_v.map_or(m.u_max, |v| v.fmin(m.u_max));
        let applied = (u_top - m.u_dead).fmax(0.0);
        // Steady motor speed at `applied`: C_e eta w + (R_a n r / C_m) w^2 = applied.
        let a = m.ra * m.n * m.r / m.cm;
        let b = m.ce * m.eta;
        let we_ss = 2.0 * applied / (b + bctt_math::sqrt(b * b + 4.0 * a * applied));
        let we_max = m.we_max.fmin(we_ss);
        // Propeller speed that motor speed holds: k w^2 + c w = (n r / eta) w_e^2.
        let load = m.n * m.r / m.eta * we_max * we_max;
        let w_ss = 2.0 * load / (m.c + bctt_math::sqrt(m.c * m.c + 4.0 * m.k * load));
        let w_max = m.w_max.fmin(w_ss);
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

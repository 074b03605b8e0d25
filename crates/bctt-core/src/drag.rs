//! Online identification of the drag factor `k` of (13) and (15) from measured propeller and
//! motor speeds ([`crate::Options::drag_identification`]).
//!
//! In steady state, (14) with the drag of (15) and the load of (16) gives
//!
//! `k w^2 = (n r / eta) w_e^2 - c w - I_r d_4`:
//!
//! the torque the motor hands the propeller, less its linear drag, over the propeller speed
//! squared is `k`, whatever the thrust factor, the mass and the motor's electrical constants
//! are. `k` sets the propeller speed each motor speed holds, `w^m`, and with it the thrust
//! `4 b (w^m)^2` on which every level of Proposition 1 above the propellers stands: a `k`
//! believed 15 % high believes the top propeller speed 7 % low and the thrust cap 13 % low
//! (the project's errata, "Everything at once: the drag factor, from the rotor speeds in
//! steady state").
//!
//! The identifier low-passes two sums over the four rotors with one time constant: the
//! net load `(n r / eta) w_e^2 - c w` and `w^2`. Their ratio is the estimate; the propeller's
//! own acceleration `I_r w'` averages out over the time constant, and a `d_4` that does not
//! average out biases it by `I_r d_4 / w^2` (with d4 of Section VI at full size, up to 6 % at
//! hover). It needs the propeller speed measured, not estimated: a propeller speed estimated
//! from the motor speed through (14) with the nominal `k` holds that `k` in steady state, and
//! the ratio returns it. Below [`min_squares`] of the configured vehicle the ratio is not taken. The factor it hands on
//! is bounded to [`FACTOR_RANGE`] around the nominal `k`.

use crate::law::LowPassRatio;
use crate::model::NominalModel;

/// Least sum of the four squared propeller speeds (rad^2/s^2) at which the ratio is taken: a
/// quarter of the hover speed of the vehicle `m` on each propeller,
/// [`NominalModel::hover`]'s `w` (12 723 rad^2/s^2 on the consistent vehicle, 56.4 rad/s a
/// propeller). Below it the propeller's linear drag and its own acceleration are no longer
/// small against `k w^2`.
pub fn min_squares(m: &NominalModel) -> f32 {
    let quarter = 0.25 * m.hover().w;
    4.0 * quarter * quarter
}

/// The identified `k` stays within these factors of the nominal one.
pub const FACTOR_RANGE: (f32, f32) = (0.7, 1.3);

/// The identifier's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Identifier {
    /// The low-passed net load `sum (n r / eta) w_e^2 - c w` (N m) and `sum w^2`
    /// (rad^2/s^2).
    sums: LowPassRatio,
}

impl Identifier {
    /// An identifier of time constant `tau_s` at a period of `dt` s for the vehicle `m`,
    /// started at its nominal `k` (N m s^2) and the measured propeller speeds `prop` (rad/s).
    pub fn new(tau_s: f32, dt: f32, m: &NominalModel, prop: &[f32; 4]) -> Self {
        let squares: f32 = prop.iter().map(|w| w * w).sum();
        Self {
            sums: LowPassRatio::new(tau_s, dt, m.k * squares, squares, min_squares(m)),
        }
    }

    /// One period on the measured motor speeds `motor` and propeller speeds `prop` (rad/s),
    /// with `n`, `r`, `eta` and `c` of the model `m` (no identification moves them; they are
    /// read, not stored, so that `Bctt` does not carry them twice). The estimate of `k`
    /// (N m s^2), `None` while the propellers turn too slowly.
    pub fn step(&mut self, m: &NominalModel, motor: &[f32; 4], prop: &[f32; 4]) -> Option<f32> {
        let n_r_over_eta = m.n * m.r / m.eta;
        let (load, squares) = motor.iter().zip(prop).fold((0.0, 0.0), |(l, s), (we, w)| {
            (l + n_r_over_eta * we * we - m.c * w, s + w * w)
        });
        self.sums.step(load, squares)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f32 = 1e-3;

    /// The motor speed that holds propeller speed `w` against drag `k`: (16) equal to (15).
    fn motor_for(k: f32, w: f32) -> f32 {
        let m = NominalModel::consistent();
        bctt_math::sqrt((k * w * w + m.c * w) * m.eta / (m.n * m.r))
    }

    /// Propellers in steady state on a `k` 15 % below the nominal: the identifier finds it,
    /// and follows a change of the operating point.
    #[test]
    fn finds_the_steady_drag_factor() {
        let nominal = NominalModel::consistent();
        let truth = 0.85 * nominal.k;
        let mut w = [225.0; 4];
        let mut id = Identifier::new(1.0, DT, &nominal, &w);
        let mut last = None;
        for k in 0..20_000 {
            if k == 10_000 {
                w = [260.0, 250.0, 240.0, 230.0];
            }
            let motor = w.map(|w| motor_for(truth, w));
            last = id.step(&nominal, &motor, &w);
        }
        let got = last.unwrap();
        // 10 time constants after the change: e^-10 of the 15 % start is 7e-6; the f32 motor
        // speeds squared and summed over 10 000 periods leave about 1e-5 relative.
        assert!((got / truth - 1.0).abs() < 1e-4, "{got} against {truth}");
    }

    #[test]
    fn takes_no_ratio_while_the_propellers_are_slow() {
        let m = NominalModel::consistent();
        let mut id = Identifier::new(1.0, DT, &m, &[0.0; 4]);
        for _ in 0..100 {
            assert_eq!(id.step(&m, &[10.0; 4], &[10.0; 4]), None);
        }
    }

    /// The floor follows the vehicle configured: a vehicle of twice the mass hovers at
    /// sqrt(2) times the propeller speed (floor 79.8 against 56.4 rad/s a propeller), so
    /// propellers at 70 rad/s are above the consistent vehicle's floor and below the heavy
    /// one's: one identifies, the other waits.
    #[test]
    fn the_floor_is_a_quarter_of_the_configured_vehicles_hover_speed() {
        let light = NominalModel::consistent();
        let heavy = crate::testutil::heavy();
        let quarter = |m: &NominalModel| bctt_math::sqrt(min_squares(m) / 4.0);
        assert!((quarter(&light) - 0.25 * light.hover().w).abs() < 1e-3);
        assert!((quarter(&heavy) / quarter(&light) - core::f32::consts::SQRT_2).abs() < 1e-3);
        let w = [70.0; 4];
        let identifies = |m: &NominalModel| {
            let mut id = Identifier::new(0.05, DT, m, &w);
            let motor = w.map(|w| motor_for(m.k, w));
            (0..200).all(|_| id.step(m, &motor, &w).is_some())
        };
        assert!(identifies(&light));
        assert!(!identifies(&heavy));
    }
}

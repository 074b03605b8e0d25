//! Online identification of the back-EMF constant `C_e` of (17)
//! ([`crate::Options::back_emf_identification`]).
//!
//! In steady state, (17) with the load torque of the propeller gives
//!
//! `u_5 = C_e eta w_e + (R_a / C_m) (n r w_e^2 - J_eq d_5)`:
//!
//! the applied voltage over the motor speed is `C_e eta` whatever `C_m`, `R_a` and `J_eq` are,
//! to 0.2 % at hover (the load term, 0.016 V of 8.5 V on the consistent vehicle) and to 3.5 %
//! with d5 of Section VI at full size (0.30 V). `C_e` sets the top motor speed a supply holds,
//! `u / (C_e eta)`, and with it every level of Proposition 1 above the motors; a `C_e` believed
//! 20 % high believes 31 % less thrust than the rotors have, and as the battery sags the
//! believed thrust cap falls below what the vehicle needs (the project's errata, "Everything at
//! once").
//!
//! The identifier low-passes two sums over the four motors with one time constant: the applied
//! voltage the loop commanded for the period just flown (its command less the ESC dead zone of
//! (18)) and the motor speeds measured at its end. Their ratio over `eta` is the estimate; the
//! lag of the speed behind the voltage in a transient enters both low-passes alike and averages
//! out over the time constant. It needs no sensor the loop does not have: the voltage is its
//! own, the motor speeds are what it is fed (ESC telemetry on a vehicle). Below
//! [`min_speed_sum`] of the configured vehicle the ratio is not taken. The factor it hands on is bounded to
//! [`FACTOR_RANGE`] around the nominal `C_e`.

use crate::law::LowPassRatio;
use crate::model::NominalModel;

/// Least sum of the four measured motor speeds (rad/s) at which the ratio is taken: a quarter
/// of the hover speed of the vehicle `m` on each motor, [`NominalModel::hover`]'s `we`
/// (227.4 rad/s on the consistent vehicle, whose threshold is 227.4). Below it the dead zone
/// and the load term are no longer small against `C_e eta w_e`.
pub fn min_speed_sum(m: &NominalModel) -> f32 {
    m.hover().we
}

/// The identified `C_e` stays within these factors of the nominal one.
pub const FACTOR_RANGE: (f32, f32) = (0.7, 1.3);

/// The identifier's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Identifier {
    /// The low-passed sums of applied voltages (V) and motor speeds (rad/s).
    sums: LowPassRatio,
    /// The applied voltage summed over the motors for the period being flown, V.
    applied: f32,
}

impl Identifier {
    /// An identifier of time constant `tau_s` at a period of `dt` s for the vehicle `m`,
    /// started at its nominal `C_e eta` (V s) and the measured motor speeds `motor` (rad/s),
    /// with the voltage that holds them as the first period's.
    pub fn new(tau_s: f32, dt: f32, m: &NominalModel, motor: &[f32; 4]) -> Self {
        let speeds: f32 = motor.iter().sum();
        let volts = m.ce * m.eta * speeds;
        Self {
            sums: LowPassRatio::new(tau_s, dt, volts, speeds, min_speed_sum(m)),
            applied: volts,
        }
    }

    /// One period: the motor speeds measured now (rad/s) close the period flown with the
    /// voltage of the previous call; `applied` (V, summed over the motors) is the voltage for
    /// the next. The estimate of `C_e eta` (V s), `None` while the motors turn too slowly.
    pub fn step(&mut self, motor: &[f32; 4], applied: f32) -> Option<f32> {
        let sum: f32 = motor.iter().sum();
        let est = self.sums.step(self.applied, sum);
        self.applied = applied;
        est
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f32 = 1e-3;

    /// The consistent vehicle with `C_e eta` of `ce_eta` (V s).
    fn with_ce_eta(ce_eta: f32) -> NominalModel {
        let m = NominalModel::consistent();
        NominalModel {
            ce: ce_eta / m.eta,
            ..m
        }
    }

    /// A motor whose voltage is `ce_eta w` in steady state: the identifier finds `ce_eta`
    /// from a nominal one 20 % off, and it follows a step of the operating point.
    #[test]
    fn finds_the_steady_ratio_of_voltage_to_speed() {
        let (truth, nominal) = (0.0415 * 0.9, 0.0415 * 0.9 * 1.2);
        let mut w = [227.0; 4];
        let mut id = Identifier::new(1.0, DT, &with_ce_eta(nominal), &w);
        let mut last = None;
        for k in 0..20_000 {
            if k == 10_000 {
                w = [260.0, 250.0, 240.0, 230.0];
            }
            let applied: f32 = w.iter().map(|s| truth * s).sum();
            last = id.step(&w, applied);
        }
        let got = last.unwrap();
        // 10 time constants after the step: e^-10 of the 20 % start is 1e-5; f32 sums of
        // 10 000 periods leave about 1e-5 relative.
        assert!((got / truth - 1.0).abs() < 1e-4, "{got} against {truth}");
    }

    /// A start from rest: no ratio while the motors spin up, for one time constant above the
    /// floor (99 periods at 0.1 s), then the low-passes start at the 100th sample. A spin-up
    /// at twice the steady voltage, which a start at rest into the ratio would carry for
    /// seconds, is left out but for the one sample that starts them: its 100 % excess decays
    /// as `e^(-t / tau)`, 0.67 % after five time constants (within 1 %).
    #[test]
    fn a_start_from_rest_leaves_the_spin_up_out() {
        let truth = 0.0415 * 0.9;
        let w = [200.0; 4];
        let steady: f32 = w.iter().map(|s| truth * s).sum();
        let mut id = Identifier::new(0.1, DT, &with_ce_eta(truth), &[0.0; 4]);
        for k in 0..99 {
            assert_eq!(id.step(&w, 2.0 * steady), None, "period {k}");
        }
        let mut last = None;
        for _ in 0..500 {
            last = id.step(&w, steady);
        }
        let got = last.unwrap();
        assert!((got / truth - 1.0).abs() < 0.01, "{got} against {truth}");
    }

    #[test]
    fn takes_no_ratio_while_the_motors_are_slow() {
        let mut id = Identifier::new(1.0, DT, &with_ce_eta(0.037), &[0.0; 4]);
        for _ in 0..100 {
            assert_eq!(id.step(&[10.0; 4], 1.5), None);
        }
    }

    /// The floor follows the vehicle configured: a vehicle of twice the mass hovers at about
    /// sqrt(2) times the motor speed (1.403 times: the propeller's linear drag grows as `w`,
    /// not `w^2`), so its floor is 319.0 against 227.4 rad/s of motor speeds summed, and
    /// motors at 70 rad/s each (280 summed) are above the consistent vehicle's floor and below
    /// the heavy one's: one identifies, the other waits.
    #[test]
    fn the_floor_is_a_quarter_of_the_configured_vehicles_hover_speed() {
        let light = NominalModel::consistent();
        let heavy = crate::testutil::heavy();
        let ratio = heavy.hover().we / light.hover().we;
        assert!((ratio - 1.403).abs() < 1e-3, "{ratio}");
        assert_eq!(min_speed_sum(&light), light.hover().we);
        let w = [70.0; 4];
        let identifies = |m: &NominalModel| {
            let mut id = Identifier::new(0.05, DT, m, &w);
            (0..200).all(|_| id.step(&w, 4.0 * m.ce * m.eta * 70.0).is_some())
        };
        assert!(identifies(&light));
        assert!(!identifies(&heavy));
    }
}

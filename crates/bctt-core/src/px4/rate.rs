//! `RateControl.cpp` of `lib/rate_control`: a PID on the body rates with D on the filtered
//! angular acceleration, the integrator scaled down for large errors, frozen in the direction
//! the allocator reports saturated, and limited. The output is normalized torque (1 = the
//! allocator's full authority on that axis, see [`super`]).

use bctt_math::MinMax;
use nalgebra::Vector3;

/// The rate stage's parameters: P, I, D already multiplied by `MC_*RATE_K`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct RateGains {
    /// Per rad/s.
    pub(crate) p: Vector3<f32>,
    /// Per rad.
    pub(crate) i: Vector3<f32>,
    /// Per rad/s^2.
    pub(crate) d: Vector3<f32>,
    /// Per rad/s of the setpoint.
    pub(crate) ff: Vector3<f32>,
    /// The integrator's limit, normalized torque.
    pub(crate) int_lim: Vector3<f32>,
}

/// The integrator, and which directions the allocator could not give last time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Rate {
    pub(crate) gains: RateGains,
    pub(crate) integral: Vector3<f32>,
    pub(crate) saturated_positive: [bool; 3],
    pub(crate) saturated_negative: [bool; 3],
}

/// 400 deg/s: the rate error at which the integrator stops (`RateControl::updateIntegral`).
const I_FACTOR_RATE: f32 = 400.0 * core::f32::consts::PI / 180.0;

impl Rate {
    pub(crate) fn new(gains: RateGains) -> Self {
        Self {
            gains,
            integral: Vector3::zeros(),
            saturated_positive: [false; 3],
            saturated_negative: [false; 3],
        }
    }

    /// The torque of the rates `rate` (rad/s) toward `rate_sp` with angular acceleration
    /// `accel` (rad/s^2), then the integral's update over `dt` (s).
    pub(crate) fn update(
        &mut self,
        rate: &Vector3<f32>,
        rate_sp: &Vector3<f32>,
        accel: &Vector3<f32>,
        dt: f32,
    ) -> Vector3<f32> {
        let g = &self.gains;
        let error = rate_sp - rate;
        let torque = g.p.component_mul(&error) + self.integral - g.d.component_mul(accel)
            + g.ff.component_mul(rate_sp);
        for i in 0..3 {
            let mut e = error[i];
            if self.saturated_positive[i] {
                e = e.fmin(0.0);
            }
            if self.saturated_negative[i] {
                e = e.fmax(0.0);
            }
            let f = e / I_FACTOR_RATE;
            let factor = (1.0 - f * f).fmax(0.0);
            let next = self.integral[i] + factor * g.i[i] * e * dt;
            if next.is_finite() {
                self.integral[i] = next.clamp(-g.int_lim[i], g.int_lim[i]);
            }
        }
        torque
    }

    /// The allocator's report: the torque it could not give, per axis (normalized). A
    /// positive remainder freezes the integrator's growth upward on that axis, a negative one
    /// downward (`MulticopterRateControl`, `control_allocator_status.unallocated_torque`).
    pub(crate) fn set_unallocated(&mut self, unallocated: &Vector3<f32>) {
        for i in 0..3 {
            self.saturated_positive[i] = unallocated[i] > f32::EPSILON;
            self.saturated_negative[i] = unallocated[i] < -f32::EPSILON;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::DT;

    fn rate() -> Rate {
        Rate::new(RateGains {
            p: Vector3::new(0.15, 0.15, 0.2),
            i: Vector3::new(0.2, 0.2, 0.1),
            d: Vector3::new(0.003, 0.003, 0.0),
            ff: Vector3::zeros(),
            int_lim: Vector3::new(0.3, 0.3, 0.3),
        })
    }

    /// P on the error, D against the measured acceleration (not the error's derivative).
    #[test]
    fn torque_is_p_on_the_error_minus_d_on_the_acceleration() {
        let mut r = rate();
        let t = r.update(
            &Vector3::new(0.1, 0.0, 0.0),
            &Vector3::new(1.1, -1.0, 0.5),
            &Vector3::new(10.0, 0.0, 4.0),
            DT,
        );
        let want = Vector3::new(0.15 * 1.0 - 0.03, -0.15, 0.2 * 0.5);
        assert!((t - want).norm() < 1e-6, "{t}");
    }

    /// The integral grows as I e dt scaled by 1 - (e / 400 deg/s)^2 and stops at its limit.
    #[test]
    fn the_integral_is_scaled_and_limited() {
        let mut r = rate();
        let e = 2.0;
        r.update(
            &Vector3::zeros(),
            &Vector3::new(e, 0.0, 0.0),
            &Vector3::zeros(),
            DT,
        );
        let f = e / I_FACTOR_RATE;
        assert!((r.integral.x - (1.0 - f * f) * 0.2 * e * DT).abs() < 1e-8);
        for _ in 0..10_000 {
            r.update(
                &Vector3::zeros(),
                &Vector3::new(e, 0.0, 0.0),
                &Vector3::zeros(),
                DT,
            );
        }
        assert_eq!(r.integral.x, 0.3);
        // Past 400 deg/s of error it does not integrate at all.
        let mut r = rate();
        r.update(
            &Vector3::zeros(),
            &Vector3::new(8.0, 0.0, 0.0),
            &Vector3::zeros(),
            DT,
        );
        assert_eq!(r.integral.x, 0.0);
    }

    /// Saturated upward on roll, the integrator may only unwind there; pitch goes on.
    #[test]
    fn the_integrator_freezes_in_the_saturated_direction() {
        let mut r = rate();
        r.set_unallocated(&Vector3::new(0.2, 0.0, 0.0));
        let sp = Vector3::new(1.0, 1.0, 0.0);
        r.update(&Vector3::zeros(), &sp, &Vector3::zeros(), DT);
        assert_eq!(r.integral.x, 0.0);
        assert!(r.integral.y > 0.0);
        r.update(&Vector3::new(2.0, 0.0, 0.0), &sp, &Vector3::zeros(), DT);
        assert!(r.integral.x < 0.0, "{}", r.integral);
    }
}

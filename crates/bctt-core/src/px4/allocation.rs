//! `ControlAllocationSequentialDesaturation.cpp` of `control_allocator` with `MC_AIRMODE` = 0,
//! on the pseudo-inverse of this vehicle's effectiveness normalized as PX4 normalizes it
//! (`ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`), and the mixer
//! module's thrust model `THR_MDL_FAC`.
//!
//! Roll, pitch and thrust are mixed first; the result is desaturated along thrust (reduce
//! only), then roll, then pitch. Yaw is added last, desaturated along yaw with the upper bound
//! raised by 15 % of the range, and thrust reduced again if need be: yaw is given up first.

use bctt_math::MinMax;
use nalgebra::{Matrix4, Vector3, Vector4};

/// `MINIMUM_YAW_MARGIN`: the share of the range yaw may use past the top.
const MINIMUM_YAW_MARGIN: f32 = 0.15;

/// Actuators whose share of a desaturation direction is below this are not used to
/// desaturate along it (`computeDesaturationGain`).
const WEAK_EFFECTIVENESS: f32 = 0.2;

/// The normalized mix and effectiveness of one airframe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Mixer {
    /// Rows rotors, columns `[roll, pitch, yaw, thrust]`: each rotor's thrust (1 = `b (w^m)^2`)
    /// per unit of normalized control.
    pub(crate) mix: Matrix4<f32>,
    /// Rows `[roll, pitch, yaw, thrust]`: the normalized control the rotors' thrusts give.
    pub(crate) effectiveness: Matrix4<f32>,
}

impl Mixer {
    /// The mixer of the paper's plus layout ((7), (13)): rotor 1 on -x... in the order of
    /// [`crate::constraints::rotor_squares`]. `l` in m; `yaw_per_thrust` = `k / b`, m (the
    /// yaw torque per newton of rotor thrust). `None` if the effectiveness is singular.
    pub(crate) fn plus(l: f32, yaw_per_thrust: f32) -> Option<Self> {
        let (l, c) = (l, yaw_per_thrust);
        // Effectiveness per unit of each rotor's full thrust; the common factor b (w^m)^2
        // cancels in the normalization and is left out.
        #[rustfmt::skip]
        let raw = Matrix4::new(
            0.0, -l, 0.0, l,
            -l, 0.0, l, 0.0,
            -c, c, -c, c,
            1.0, 1.0, 1.0, 1.0,
        );
        let mix = raw.try_inverse()?;
        let scale = normalization(&mix);
        let mut norm_mix = mix;
        let mut effectiveness = raw;
        for (j, s) in scale.iter().enumerate() {
            if *s > f32::EPSILON {
                norm_mix.set_column(j, &(mix.column(j) / *s));
                effectiveness.set_row(j, &(raw.row(j) * *s));
            }
        }
        Some(Self {
            mix: norm_mix,
            effectiveness,
        })
    }

    /// Each rotor's thrust (0..1) for normalized `torque` and collective `thrust`, and the
    /// torque that could not be given (normalized, control minus allocated).
    pub(crate) fn allocate(
        &self,
        torque: &Vector3<f32>,
        thrust: f32,
    ) -> (Vector4<f32>, Vector3<f32>) {
        let col = |j: usize| -> Vector4<f32> { self.mix.column(j).into() };
        let (roll, pitch, yaw, thr) = (col(0), col(1), col(2), col(3));
        let mut sp = roll * torque.x + pitch * torque.y + thr * thrust;
        desaturate(&mut sp, &thr, true, 1.0);
        desaturate(&mut sp, &roll, false, 1.0);
        desaturate(&mut sp, &pitch, false, 1.0);
        sp += yaw * torque.z;
        desaturate(&mut sp, &yaw, false, 1.0 + MINIMUM_YAW_MARGIN);
        desaturate(&mut sp, &thr, true, 1.0);
        let out = sp.map(|t| t.clamp(0.0, 1.0));
        let given = self.effectiveness * out;
        let control = Vector3::new(torque.x, torque.y, torque.z);
        (out, control - given.xyz())
    }
}

/// PX4's scales of the pseudo-inverse's columns: roll and pitch share
/// `max(|col| / sqrt(n / 2))` over the two (n the rotors that act on the axis), yaw its
/// largest entry, thrust the mean of its entries' sizes over the rotors that give thrust.
fn normalization(mix: &Matrix4<f32>) -> [f32; 4] {
    let rp = |j: usize| {
        let n = mix.column(j).iter().filter(|v| v.abs() > 1e-3).count();
        if n == 0 {
            1.0
        } else {
            bctt_math::sqrt(mix.column(j).norm_squared() / (n as f32 / 2.0))
        }
    };
    let roll_pitch = rp(0).fmax(rp(1));
    let yaw = mix.column(2).max();
    let n = mix
        .column(3)
        .iter()
        .filter(|v| v.abs() > f32::EPSILON)
        .count();
    let thrust = if n > 0 {
        mix.column(3).iter().map(|v| v.abs()).sum::<f32>() / n as f32
    } else {
        1.0
    };
    [roll_pitch, roll_pitch, yaw, thrust]
}

/// `computeDesaturationGain`: the step along `d` that brings the setpoints back into
/// `[0, top]` as far as it can (the sum of the largest steps either way).
fn desaturation_gain(sp: &Vector4<f32>, d: &Vector4<f32>, top: f32) -> f32 {
    let (mut k_min, mut k_max) = (0.0f32, 0.0f32);
    for i in 0..4 {
        if d[i].abs() < WEAK_EFFECTIVENESS {
            continue;
        }
        for bound in [0.0, top] {
            if (bound == 0.0 && sp[i] < 0.0) || (bound == top && sp[i] > top) {
                let k = (bound - sp[i]) / d[i];
                k_min = k_min.fmin(k);
                k_max = k_max.fmax(k);
            }
        }
    }
    k_min + k_max
}

/// `desaturateActuators`: move along `d` by the gain, then by half the gain found again.
/// `reduce_only` refuses a step that would add to `d` (thrust is never raised to unsaturate).
fn desaturate(sp: &mut Vector4<f32>, d: &Vector4<f32>, reduce_only: bool, top: f32) {
    let gain = desaturation_gain(sp, d, top);
    if reduce_only && gain > 0.0 {
        return;
    }
    *sp += d * gain;
    let gain = 0.5 * desaturation_gain(sp, d, top);
    *sp += d * gain;
}

/// The mixer module's thrust model: the actuator output `u` whose thrust
/// `f u^2 + (1 - f) u` is `t` (0..1), `f` = `THR_MDL_FAC`.
pub(crate) fn thrust_to_output(t: f32, f: f32) -> f32 {
    let t = t.fmax(0.0);
    if f > f32::EPSILON {
        let a = (1.0 - f) / (2.0 * f);
        -a + bctt_math::sqrt(a * a + t / f)
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mixer() -> Mixer {
        // The consistent vehicle: l = 0.232 m, k / b = 7.5e-7 / 3.13e-5 m.
        Mixer::plus(0.232, 7.5e-7 / 3.13e-5).unwrap()
    }

    /// PX4's normalization of a plus layout: thrust 1 on every rotor, roll and pitch
    /// +-1/sqrt(2) on the two rotors of their axis, yaw +-1 on all four.
    #[test]
    fn the_normalized_mix_of_the_plus_layout() {
        let m = mixer().mix;
        let r = core::f32::consts::FRAC_1_SQRT_2;
        #[rustfmt::skip]
        let want = Matrix4::new(
            0.0, -r, -1.0, 1.0,
            -r, 0.0, 1.0, 1.0,
            0.0, r, -1.0, 1.0,
            r, 0.0, 1.0, 1.0,
        );
        assert!((m - want).abs().max() < 1e-5, "{m}");
    }

    /// Inside the range the allocation is exact: nothing is left unallocated.
    #[test]
    fn an_unsaturated_demand_is_given_exactly() {
        let (t, left) = mixer().allocate(&Vector3::new(0.1, -0.05, 0.02), 0.5);
        assert!(left.norm() < 1e-6, "{left}");
        assert!(t.iter().all(|v| (0.0..=1.0).contains(v)), "{t}");
    }

    /// Near full thrust with a yaw demand the allocation gives up yaw first: roll and pitch
    /// are given whole, yaw is left partly unallocated.
    #[test]
    fn a_saturated_allocation_gives_up_yaw_and_keeps_roll_and_pitch() {
        let torque = Vector3::new(0.2, 0.1, 0.6);
        let (t, left) = mixer().allocate(&torque, 0.9);
        assert!(left.x.abs() < 1e-5 && left.y.abs() < 1e-5, "{left}");
        assert!(left.z > 0.1, "{left}");
        assert!(t.iter().all(|v| (0.0..=1.0).contains(v)), "{t}");
    }

    /// A roll demand beyond what the thrust leaves room for: thrust comes down (it is never
    /// raised), and what still does not fit is taken off roll, never added to thrust.
    #[test]
    fn thrust_is_reduced_never_raised_to_unsaturate() {
        let m = mixer();
        let (t, _) = m.allocate(&Vector3::new(0.5, 0.0, 0.0), 0.9);
        let given = m.effectiveness * t;
        assert!(given.w < 0.9, "{given}");
        // At low thrust a roll demand clips at zero rather than raising thrust.
        let (t, left) = m.allocate(&Vector3::new(0.5, 0.0, 0.0), 0.1);
        let given = m.effectiveness * t;
        assert!(given.w <= 0.1 + 1e-6, "{given}");
        assert!(left.x > 0.0, "{left}");
    }

    /// The thrust model inverts `f u^2 + (1 - f) u`, and is the identity at `f = 0`.
    #[test]
    fn the_thrust_model_inverts_its_curve() {
        for f in [0.0f32, 0.3, 1.0] {
            for t in [0.0f32, 0.1, 0.5, 1.0] {
                let u = thrust_to_output(t, f);
                assert!((f * u * u + (1.0 - f) * u - t).abs() < 1e-6, "{f} {t} {u}");
            }
        }
    }
}

//! Backpropagating constraints: Proposition 1 levels (28)-(36), the thrust and attitude
//! extraction (73)-(74), and the allocation (100).

use crate::config::{Extraction, Priority};
use crate::io::Reference;
use crate::sat::sat;
use bctt_math::MinMax;
use nalgebra::{Vector3, Vector4};

/// Saturation levels of `u_3`, eqs. (34)-(36): each `u_3i` is confined to `[-u_3i^m, u_3i^m]`
/// by (32), (50).
///
/// `t_d` is the desired thrust (the errata: (34)-(36) must use `T_d`, not `T`), `t_max`
/// is `4 b (w^m)^2`, `b_over_k` the ratio of thrust to drag factor, `half_l` is `l / 2`, and
/// `v3d` the unsaturated torque demand of (92) (only its roll and pitch parts are used, by the
/// roll/pitch-first split).
///
/// - [`Priority::YawFirst`], as printed: `u_33^m = (k/b) min(T_d, T_max - T_d)` (34); then
///   `u_32^m = (l/2) min(T_d - (b/k) u_33d, T_max - T_d + (b/k) u_33d)` (35) and
///   `u_31^m = (l/2) min(T_d + (b/k) u_33d, T_max - T_d - (b/k) u_33d)` (36), with `u_33d` the
///   yaw torque saturated by (34) (the paper writes `u_33`). Yaw gets the first claim.
/// - [`Priority::RollPitchFirst`] (errata): `u_31^m = u_32^m = (l/2) min(T_d, T_max - T_d)`
///   and `u_33^m = (k/b) max(0, min(T_d - 2a/l, T_max - T_d - 2a/l))`,
///   `a = max(min(|v_31d|, u_31^m), min(|v_32d|, u_32^m))`.
///
/// In both, every radicand of (100) lies in `[0, (w^m)^2]` (up to round-off) for any
/// `u_3d` inside the levels.
#[inline]
pub fn torque_levels(
    t_d: f32,
    t_max: f32,
    b_over_k: f32,
    half_l: f32,
    priority: Priority,
    v3d: &Vector3<f32>,
) -> Vector3<f32> {
    let margin = t_d.fmin(t_max - t_d).fmax(0.0);
    match priority {
        Priority::YawFirst => {
            let u33m = margin / b_over_k;
            let yaw = b_over_k * sat(v3d[2], 0.0, u33m);
            let u32m = half_l * (t_d - yaw).fmin(t_max - t_d + yaw).fmax(0.0);
            let u31m = half_l * (t_d + yaw).fmin(t_max - t_d - yaw).fmax(0.0);
            Vector3::new(u31m, u32m, u33m)
        }
        Priority::RollPitchFirst => {
            let rp = half_l * margin;
            let a = v3d[0].abs().fmin(rp).fmax(v3d[1].abs().fmin(rp));
            let used = a / half_l;
            let u33m = (t_d - used).fmin(t_max - t_d - used).fmax(0.0) / b_over_k;
            Vector3::new(rp, rp, u33m)
        }
    }
}

/// The four radicands of (100), the desired rotor squares `w_id^2`, rad^2/s^2:
///
/// `w_1d^2 = -u_32d/(2lb) - u_33d/(4k) + T_d/(4b)`,
/// `w_2d^2 = -u_31d/(2lb) + u_33d/(4k) + T_d/(4b)`,
/// `w_3d^2 =  u_32d/(2lb) - u_33d/(4k) + T_d/(4b)`,
/// `w_4d^2 =  u_31d/(2lb) + u_33d/(4k) + T_d/(4b)`.
///
/// (100) carries the arm length `l` that (42) omits; (13) shows (100) is right.
#[inline]
pub fn rotor_squares(t_d: f32, u3d: &Vector3<f32>, b: f32, k: f32, l: f32) -> Vector4<f32> {
    let roll = u3d[0] / (2.0 * l * b);
    let pitch = u3d[1] / (2.0 * l * b);
    let yaw = u3d[2] / (4.0 * k);
    let base = t_d / (4.0 * b);
    Vector4::new(
        base - pitch - yaw,
        base - roll + yaw,
        base + pitch - yaw,
        base + roll + yaw,
    )
}

/// The result of the extraction (73)-(74).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attitude {
    /// Desired thrust `T_d`, N, in `[0, reserve * T_max]`.
    pub t_d: f32,
    /// Desired roll `phi_d`, rad.
    pub phi_d: f32,
    /// Desired pitch `theta_d`, rad.
    pub theta_d: f32,
    /// True when `m |u_1d|` exceeded the thrust cap.
    pub saturated: bool,
}

/// Thrust and attitude extraction, eqs. (73)-(74).
///
/// `u1d` is the saturated position control of (51) (m/s^2), `psi_d` the yaw reference, `m`
/// the mass, `t_cap = reserve * 4 b (w^m)^2`. `T_d = sat(m |u_1d|; t_cap/2, t_cap/2)` is (74)'s
/// first line with the reserve. Both roll and pitch are clamped to `[-max_tilt, max_tilt]`
/// (Assumption 1).
///
/// [`Extraction::Paper74`] evaluates (74) literally, with its `asin` arguments clamped to
/// [-1, 1] and the division by `cos psi_d cos phi_d` guarded; where `T_d` saturates it
/// inflates the angles (it divides by `T_d`, not by `m |u_1d|`).
/// [`Extraction::Nonsingular`] uses the direction of `u_1d` alone.
#[inline]
pub fn extract(
    u1d: &Vector3<f32>,
    psi_d: f32,
    m: f32,
    t_cap: f32,
    extraction: Extraction,
    max_tilt: f32,
) -> Attitude {
    let yaw = (psi_d, bctt_math::sincos(psi_d));
    extract_at(u1d, yaw, m, t_cap, extraction, max_tilt)
}

/// [`extract`] at the yaw `(psi_d, (sin psi_d, cos psi_d))`, whose sine and cosine the caller
/// has already computed.
#[inline]
pub(crate) fn extract_at(
    u1d: &Vector3<f32>,
    (psi_d, (spsi, cpsi)): (f32, (f32, f32)),
    m: f32,
    t_cap: f32,
    extraction: Extraction,
    max_tilt: f32,
) -> Attitude {
    let norm = bctt_math::norm3(u1d[0], u1d[1], u1d[2]);
    let t_raw = m * norm;
    let t_d = sat(t_raw, 0.5 * t_cap, 0.5 * t_cap);
    let (phi, theta) = if norm <= f32::MIN_POSITIVE * 1e6 {
        (0.0, 0.0)
    } else {
        match extraction {
            Extraction::Nonsingular => {
                let sphi = ((u1d[0] * spsi - u1d[1] * cpsi) / norm).clamp(-1.0, 1.0);
                let phi = bctt_math::asin(sphi);
                let theta = bctt_math::atan2(u1d[0] * cpsi + u1d[1] * spsi, u1d[2]);
                (phi, theta)
            }
            Extraction::Paper74 => {
                // Evaluated in f64: (74) divides by cos(psi_d) cos(phi_d) and takes an asin
                // whose slope grows without bound near +-1, so f32 would add round-off that
                // belongs to the formula's conditioning, not to the vehicle.
                // sin and cos of psi_d in f64 too: (74) relies on sin^2 + cos^2 = 1, which f32
                // values miss by up to 5e-8, and amplifies that near |cos phi_d| = 0.05.
                let (spsi, cpsi) = libm::sincos(f64::from(psi_d));
                let (u11, u12, u13) = (f64::from(u1d[0]), f64::from(u1d[1]), f64::from(u1d[2]));
                // T_d again in f64: with cos(phi_d) small, (74) amplifies the f32 round-off of
                // T_d some 2000 times (through cos(asin(.)) in the denominator).
                let norm64 = libm::sqrt(u11 * u11 + u12 * u12 + u13 * u13);
                let cap = f64::from(t_cap);
                let t = (f64::from(m) * norm64).clamp(0.0, cap);
                let inv_t = if t > 0.0 { f64::from(m) / t } else { 0.0 };
                let sphi = (inv_t * (spsi * u11 - cpsi * u12)).clamp(-1.0, 1.0);
                let phi = libm::asin(sphi);
                let den = cpsi * libm::cos(phi);
                let num = inv_t * u11 - spsi * sphi;
                let arg = if den.abs() > 1e-12 {
                    num / den
                } else {
                    num.signum()
                };
                (phi as f32, libm::asin(arg.clamp(-1.0, 1.0)) as f32)
            }
        }
    };
    Attitude {
        t_d,
        phi_d: phi.clamp(-max_tilt, max_tilt),
        theta_d: theta.clamp(-max_tilt, max_tilt),
        saturated: t_raw > t_cap,
    }
}

/// The rate of the attitude the reference alone asks for: (74) in its nonsingular form applied
/// to `u = chi_11d'' + g e_3` at the yaw whose sine and cosine are `psi_sc`, turning at the
/// reference's yaw rate (at none while yaw has `yielded`), differentiated in closed form with
/// `u' = chi_11d'''`. Returns `[phi_r', theta_r']` limited to `+-max`, rad/s; zero where `u`
/// is too short to point.
pub(crate) fn reference_tilt_rate(
    r: &Reference,
    g: f32,
    psi_sc: (f32, f32),
    yielded: bool,
    max: f32,
) -> [f32; 2] {
    let rate = tilt_rate(r, g, psi_sc, if yielded { 0.0 } else { r.yaw_rate });
    rate.map(|v| v.clamp(-max, max))
}

/// [`reference_tilt_rate`] unlimited, at the yaw of `(sin psi, cos psi)` turning at `psi_rate`.
fn tilt_rate(r: &Reference, g: f32, (spsi, cpsi): (f32, f32), psi_rate: f32) -> [f32; 2] {
    let u = Vector3::new(r.acceleration[0], r.acceleration[1], r.acceleration[2] + g);
    let du = Vector3::from(r.jerk);
    let n2 = u.norm_squared();
    if n2 <= 1e-6 * g * g {
        return [0.0; 2];
    }
    let n = bctt_math::sqrt(n2);
    // phi = asin(p / n), theta = atan2(q, u_3).
    let p = u[0] * spsi - u[1] * cpsi;
    let q = u[0] * cpsi + u[1] * spsi;
    let dp = du[0] * spsi - du[1] * cpsi + psi_rate * q;
    let dq = du[0] * cpsi + du[1] * spsi - psi_rate * p;
    let dn = u.dot(&du) / n;
    let sphi = (p / n).clamp(-1.0, 1.0);
    let cphi = bctt_math::sqrt((1.0 - sphi * sphi).fmax(1e-6));
    let den = (q * q + u[2] * u[2]).fmax(1e-6 * g * g);
    [(dp / n - p * dn / n2) / cphi, (dq * u[2] - q * du[2]) / den]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::NominalModel;
    use crate::testutil::close;

    #[test]
    fn yaw_first_levels_follow_34_36() {
        let m = NominalModel::consistent();
        let t_max = m.thrust_max();
        let t_d = 0.5 * t_max;
        let bk = m.b / m.k;
        let v3d = Vector3::new(0.0, 0.0, 1.0);
        let u = torque_levels(t_d, t_max, bk, 0.5 * m.l, Priority::YawFirst, &v3d);
        // (34): u33m = (k/b) min(T, Tmax - T) = (k/b) T_max / 2.
        assert!(close(u[2], t_max / (2.0 * bk), 1e-6));
        // (35)-(36) with the yaw demand saturated at u33m: one of the pair loses everything.
        assert!(u[0].abs() < 1e-6 && u[1].abs() < 1e-6, "{u:?}");
    }

    #[test]
    fn the_reference_tilt_rate_is_the_derivative_of_the_extraction() {
        // A reference acceleration turning in all three axes and a turning yaw: the closed form
        // against a central difference of (74) over +-0.5 ms, which is accurate to O(h^2) plus
        // the f32 round-off of the angles over 1e-3 s (~1e-7 / 1e-3 = 1e-4 rad/s): 2e-3 rad/s.
        let g = 9.81;
        let at = |t: f32| {
            let r = Reference {
                acceleration: [
                    3.0 * bctt_math::sin(2.0 * t),
                    -2.0 * bctt_math::cos(3.0 * t),
                    bctt_math::sin(t),
                ],
                jerk: [
                    6.0 * bctt_math::cos(2.0 * t),
                    6.0 * bctt_math::sin(3.0 * t),
                    bctt_math::cos(t),
                ],
                yaw: 0.7 * bctt_math::sin(t),
                yaw_rate: 0.7 * bctt_math::cos(t),
                ..Reference::default()
            };
            let u = Vector3::new(r.acceleration[0], r.acceleration[1], r.acceleration[2] + g);
            let a = extract(&u, r.yaw, 1.0, 1e3, Extraction::Nonsingular, 1.5);
            (r, [a.phi_d, a.theta_d])
        };
        let h = 5e-4;
        for k in 0..50 {
            let t = 0.13 * k as f32;
            let (r, _) = at(t);
            let sc = bctt_math::sincos(r.yaw);
            let rate = tilt_rate(&r, g, sc, r.yaw_rate);
            let (lo, hi) = (at(t - h).1, at(t + h).1);
            for i in 0..2 {
                let fd = (hi[i] - lo[i]) / (2.0 * h);
                assert!(
                    (rate[i] - fd).abs() < 2e-3,
                    "t {t} axis {i}: {} vs {fd}",
                    rate[i]
                );
            }
            // What is fed forward is limited, and turns with no yaw rate once yaw has yielded.
            let limited = reference_tilt_rate(&r, g, sc, false, 0.1);
            assert!(limited
                .iter()
                .zip(rate)
                .all(|(l, v)| *l == v.clamp(-0.1, 0.1)));
            let still = tilt_rate(&r, g, sc, 0.0);
            assert_eq!(reference_tilt_rate(&r, g, sc, true, 1e3), still);
        }
    }
}

//! `AttitudeControl.cpp` of `mc_att_control` (v1.13-v1.15): the reduced-attitude quaternion
//! law of Brescianini, Hehn and D'Andrea (2013). The tilt is corrected first, by the shortest
//! rotation between the body z axes; the yaw left over is scaled by `MC_YAW_WEIGHT`; the
//! error quaternion's vector part times two, times the gains, is the body-rate setpoint, plus
//! the yaw-rate feed-forward about the earth's z axis, each axis limited.
//!
//! Quaternions are `[w, x, y, z]`, body to earth, z up (the crate's frame); PX4's are FRD
//! under NED, which turns pitch and yaw by pi about x on both sides of the law and leaves it
//! unchanged.

use super::Norms;
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// The attitude stage's parameters in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct AttitudeGains {
    /// `[MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT]`, 1/s.
    pub(crate) p: Vector3<f32>,
    /// `MC_YAW_WEIGHT` in [0, 1].
    pub(crate) yaw_weight: f32,
    /// Rate limits, rad/s.
    pub(crate) rate_max: Vector3<f32>,
}

impl AttitudeGains {
    /// `AttitudeControl::setProportionalGain`: the yaw gain divided by the weight that will
    /// scale the yaw error down.
    pub(crate) fn new(
        roll_p: f32,
        pitch_p: f32,
        yaw_p: f32,
        yaw_weight: f32,
        max: [f32; 3],
    ) -> Self {
        let w = yaw_weight.clamp(0.0, 1.0);
        let yaw = if w > 1e-4 { yaw_p / w } else { yaw_p };
        Self {
            p: Vector3::new(roll_p, pitch_p, yaw),
            yaw_weight: w,
            rate_max: Vector3::from(max),
        }
    }
}

/// The body-to-earth quaternion of roll, pitch, yaw (rad): `R_z(psi) R_y(theta) R_x(phi)`.
pub(crate) fn from_euler(euler: &[f32; 3]) -> Quaternion<f32> {
    let (sr, cr) = bctt_math::sincos(0.5 * euler[0]);
    let (sp, cp) = bctt_math::sincos(0.5 * euler[1]);
    let (sy, cy) = bctt_math::sincos(0.5 * euler[2]);
    Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
}

/// The body z axis in earth axes: the third column of the rotation (`Quatf::dcm_z`).
pub(crate) fn dcm_z(q: &Quaternion<f32>) -> Vector3<f32> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    Vector3::new(
        2.0 * (w * y + x * z),
        2.0 * (y * z - w * x),
        w * w - x * x - y * y + z * z,
    )
}

/// PX4's `Quatf(src, dst)`: the shortest rotation taking `src` to `dst` (the half-way
/// construction; a half turn about the axis most perpendicular to `src` when they oppose).
pub(crate) fn between(src: &Vector3<f32>, dst: &Vector3<f32>) -> Quaternion<f32> {
    let mut cr = src.cross(dst);
    let dt = src.dot(dst);
    let w = if cr.norm_f() < 1e-5 && dt < 0.0 {
        let a = src.abs();
        let axis = if a.x < a.y {
            if a.x < a.z {
                Vector3::x()
            } else {
                Vector3::z()
            }
        } else if a.y < a.z {
            Vector3::y()
        } else {
            Vector3::z()
        };
        cr = src.cross(&axis);
        0.0
    } else {
        dt + bctt_math::sqrt(src.norm_squared() * dst.norm_squared())
    };
    Quaternion::new(w, cr.x, cr.y, cr.z).normalized_f()
}

/// `ControlMath::bodyzToAttitude`: the attitude whose body z axis is `body_z` (unit, earth
/// axes) and whose x axis points along `yaw` (rad) as nearly as that allows.
pub(crate) fn thrust_to_attitude(body_z: &Vector3<f32>, yaw: f32) -> Quaternion<f32> {
    let (s, c) = bctt_math::sincos(yaw);
    let y_c = Vector3::new(-s, c, 0.0);
    let mut body_x = y_c.cross(body_z);
    if body_z.z < 0.0 {
        body_x = -body_x;
    }
    if body_z.z.abs() < 1e-6 {
        body_x = Vector3::z();
    }
    let body_x = body_x.normalized_f();
    let body_y = body_z.cross(&body_x);
    let r = Matrix3::from_columns(&[body_x, body_y, *body_z]);
    *UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)).quaternion()
}

/// `q` with a non-negative scalar part (`canonical`): the same rotation.
fn canonical(q: Quaternion<f32>) -> Quaternion<f32> {
    if q.w < 0.0 {
        -q
    } else {
        q
    }
}

/// `AttitudeControl::update`: the body-rate setpoint, rad/s, that turns `q` toward `qd` with
/// the tilt first, plus `yaw_rate` (rad/s, about the earth's z) fed forward.
pub(crate) fn rate_setpoint(
    g: &AttitudeGains,
    q: &Quaternion<f32>,
    qd: &Quaternion<f32>,
    yaw_rate: f32,
) -> Vector3<f32> {
    let e_z = dcm_z(q);
    let e_z_d = dcm_z(qd);
    let mut qd_red = between(&e_z, &e_z_d);
    if qd_red.i.abs() > 1.0 - 1e-5 || qd_red.j.abs() > 1.0 - 1e-5 {
        // The thrust axes opposite: full attitude control.
        qd_red = *qd;
    } else {
        qd_red *= q;
    }
    // qd = qd_red * qd_dyaw: the yaw part left, scaled by the weight.
    let mut dyaw = canonical(qd_red.conjugate() * qd);
    dyaw.w = dyaw.w.clamp(-1.0, 1.0);
    dyaw.k = dyaw.k.clamp(-1.0, 1.0);
    let w = g.yaw_weight;
    let scaled = Quaternion::new(
        bctt_math::cos(w * bctt_math::acos(dyaw.w)),
        0.0,
        0.0,
        bctt_math::sin(w * bctt_math::asin(dyaw.k)),
    );
    let qd = qd_red * scaled;
    let qe = canonical(q.conjugate() * qd);
    let eq = Vector3::new(qe.i, qe.j, qe.k) * 2.0;
    let mut rate = eq.component_mul(&g.p);
    // The earth's z axis in body axes, times the yaw rate.
    let z_body = dcm_z(&q.conjugate());
    rate += z_body * yaw_rate;
    Vector3::from_fn(|i, _| rate[i].clamp(-g.rate_max[i], g.rate_max[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> AttitudeGains {
        AttitudeGains::new(6.5, 6.5, 2.8, 0.4, [3.84, 3.84, 3.49])
    }

    /// The quaternion of the Euler angles rotates the body z axis as the plant's rotation
    /// matrix does: its third column `[c psi s theta c phi + s psi s phi, ...]`.
    #[test]
    fn euler_quaternion_matches_the_plants_rotation() {
        let (phi, theta, psi) = (0.3f32, -0.2f32, 1.1f32);
        let z = dcm_z(&from_euler(&[phi, theta, psi]));
        let (sf, cf) = (phi.sin(), phi.cos());
        let (st, ct) = (theta.sin(), theta.cos());
        let (sp, cp) = (psi.sin(), psi.cos());
        let want = Vector3::new(cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct);
        assert!((z - want).norm() < 1e-6, "{z} {want}");
    }

    /// A level vehicle asked to roll 0.2 rad: the rate setpoint is `MC_ROLL_P` times the
    /// error angle, 2 sin(0.1) = 0.1997 rad, about x alone.
    #[test]
    fn a_roll_error_asks_for_roll_rate_by_the_gain() {
        let q = from_euler(&[0.0, 0.0, 0.0]);
        let qd = from_euler(&[0.2, 0.0, 0.0]);
        let w = rate_setpoint(&gains(), &q, &qd, 0.0);
        assert!((w.x - 6.5 * 2.0 * 0.1f32.sin()).abs() < 1e-5, "{w}");
        assert!(w.y.abs() < 1e-6 && w.z.abs() < 1e-6, "{w}");
    }

    /// The reduced attitude tilts first: a yaw error of 1 rad alone gives a yaw rate of only
    /// `MC_YAW_P / w * 2 sin(w / 2)` (the weight scales the angle, the gain undoes it at small
    /// angles), and with a tilt error besides, the roll rate is what the tilt alone asks.
    #[test]
    fn the_reduced_attitude_tilts_first() {
        let g = gains();
        let q = from_euler(&[0.0, 0.0, 0.0]);
        let yaw_only = rate_setpoint(&g, &q, &from_euler(&[0.0, 0.0, 1.0]), 0.0);
        let want = 2.8 / 0.4 * 2.0 * (0.4f32 * 0.5).sin();
        assert!((yaw_only.z - want).abs() < 1e-4, "{yaw_only} {want}");
        assert!(yaw_only.x.abs() < 1e-6 && yaw_only.y.abs() < 1e-6);
        let tilt_only = rate_setpoint(&g, &q, &from_euler(&[0.2, 0.0, 0.0]), 0.0);
        let both = rate_setpoint(&g, &q, &from_euler(&[0.2, 0.0, 1.0]), 0.0);
        // The tilt's share: the body z axes are the same in both setpoints, so the roll-pitch
        // part of the correction is the same; the scaled yaw rotates it by a little.
        assert!(
            (both.xy().norm() - tilt_only.xy().norm()).abs() < 0.02 * tilt_only.x,
            "{both} {tilt_only}"
        );
    }

    /// The yaw-rate feed-forward is about the earth's z axis: level, all of it on r; rolled by
    /// phi, r gets cos(phi) and q sin(phi), as `R^T e_3` says.
    #[test]
    fn yaw_rate_is_fed_forward_about_the_earth_z_axis() {
        let g = gains();
        let q = from_euler(&[0.3, 0.0, 0.0]);
        let w = rate_setpoint(&g, &q, &q, 1.0);
        assert!(
            (w - Vector3::new(0.0, 0.3f32.sin(), 0.3f32.cos())).norm() < 1e-5,
            "{w}"
        );
    }

    /// Each axis is limited to its `MC_*RATE_MAX`.
    #[test]
    fn rates_are_limited() {
        let q = from_euler(&[0.0, 0.0, 0.0]);
        let w = rate_setpoint(&gains(), &q, &from_euler(&[1.2, -1.2, 0.0]), 0.0);
        assert!(
            (w.x.abs() - 3.84).abs() < 1e-6 && (w.y.abs() - 3.84).abs() < 1e-6,
            "{w}"
        );
    }

    /// The attitude of a thrust vector: level and yawed, the quaternion of that yaw; leaning,
    /// its body z axis is the thrust's.
    #[test]
    fn thrust_to_attitude_keeps_the_axis_and_the_heading() {
        let q = thrust_to_attitude(&Vector3::z(), 0.7);
        let want = from_euler(&[0.0, 0.0, 0.7]);
        assert!((canonical(q) - canonical(want)).norm() < 1e-6, "{q:?}");
        let z = Vector3::new(0.3, -0.2, 0.9).normalize();
        let q = thrust_to_attitude(&z, -0.4);
        assert!((dcm_z(&q) - z).norm() < 1e-6);
    }
}

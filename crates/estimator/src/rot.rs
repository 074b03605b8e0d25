//! The rotations the estimator takes every tick, on `bctt_math`'s f32 functions.
//!
//! nalgebra's own (`from_euler_angles`, `euler_angles`, `scaled_axis`, `from_scaled_axis`,
//! `new_normalize`) reach their sines, arctangents and roots through `num-traits`: on the host
//! that is the C library wherever another crate turns on `num-traits/std`, and on the MCU
//! `libm`, whose `sincosf` and `asinf` compute in software f64 on a Cortex-M4F (2 200
//! instructions a `sincosf`). The two disagree in the last bits, so the board's estimate drifted
//! from the SIL's within a few hundred ticks. These are the same formulas on `bctt_math`.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

type V3 = Vector3<f32>;
type Q = UnitQuaternion<f32>;

/// The rotation of roll, pitch and yaw (ZYX, rad), body to earth: nalgebra's
/// `UnitQuaternion::from_euler_angles`, term for term.
pub(crate) fn from_euler(euler: &[f32; 3]) -> Q {
    let (sr, cr) = bctt_math::sincos(euler[0] * 0.5);
    let (sp, cp) = bctt_math::sincos(euler[1] * 0.5);
    let (sy, cy) = bctt_math::sincos(euler[2] * 0.5);
    Q::new_unchecked(Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ))
}

/// Roll, pitch and yaw (ZYX, rad) of `q`: the rotation matrix's entries as nalgebra's
/// `to_rotation_matrix` forms them, and its `euler_angles` without the division of both
/// arguments of each arctangent by the (positive) cosine of the pitch, which leaves the angle
/// as it is.
pub(crate) fn euler_angles(q: &Q) -> [f32; 3] {
    let (i, j, k, w) = (q.i, q.j, q.k, q.w);
    let (ww, ii, jj, kk) = (w * w, i * i, j * j, k * k);
    let ij = i * j * 2.0;
    let wk = w * k * 2.0;
    let wj = w * j * 2.0;
    let ik = i * k * 2.0;
    let jk = j * k * 2.0;
    let wi = w * i * 2.0;
    let r20 = ik - wj;
    if r20.abs() < 1.0 {
        let pitch = -bctt_math::asin(r20);
        let roll = bctt_math::atan2(wi + jk, ww - ii - jj + kk);
        let yaw = bctt_math::atan2(wk + ij, ww + ii - jj - kk);
        [roll, pitch, yaw]
    } else if r20 <= -1.0 {
        let roll = bctt_math::atan2(ij - wk, wj + ik);
        [roll, core::f32::consts::FRAC_PI_2, 0.0]
    } else {
        let roll = -bctt_math::atan2(ij - wk, -(wj + ik));
        [roll, -core::f32::consts::FRAC_PI_2, 0.0]
    }
}

/// The rotation vector of `q` (axis times angle, rad), as nalgebra's `scaled_axis`: the axis
/// taken on the side of a non-negative scalar, the angle `2 atan2(|v|, |w|)`, zero for no
/// rotation.
pub(crate) fn scaled_axis(q: &Q) -> V3 {
    let v = if q.w >= 0.0 {
        q.vector().clone_owned()
    } else {
        -q.vector()
    };
    let n = norm(&v);
    if n > 0.0 {
        v * (2.0 * bctt_math::atan2(n, q.w.abs()) / n)
    } else {
        V3::zeros()
    }
}

/// The rotation of the rotation vector `v` (rad), as nalgebra's `from_scaled_axis`: the
/// exponential of the pure quaternion `v / 2`.
pub(crate) fn from_scaled_axis(v: &V3) -> Q {
    let h = v * 0.5;
    let n2 = h.norm_squared();
    if n2 == 0.0 {
        return Q::identity();
    }
    let n = bctt_math::sqrt(n2);
    let (s, c) = bctt_math::sincos(n);
    Q::new_unchecked(Quaternion::from_parts(c, h * (s / n)))
}

/// `q` scaled to unit norm, as nalgebra's `UnitQuaternion::new_normalize`.
pub(crate) fn normalize(q: Quaternion<f32>) -> Q {
    let n = bctt_math::sqrt(q.norm_squared());
    Q::new_unchecked(q / n)
}

/// The Euclidean norm of `v`, as nalgebra's `norm`.
pub(crate) fn norm(v: &V3) -> f32 {
    bctt_math::sqrt(v.norm_squared())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against nalgebra's own, on a grid of attitudes and rotation vectors: the same rotations
    /// to within f32 round-off of functions of 1 ulp (1e-5 rad over the grid's products).
    #[test]
    fn the_same_rotations_as_nalgebra() {
        let close = |a: f32, b: f32| (a - b).abs() < 1e-5;
        for i in -6..=6 {
            for j in -6..=6 {
                for k in -6..=6 {
                    let e = [0.2 * i as f32, 0.24 * j as f32, 0.5 * k as f32];
                    let q = from_euler(&e);
                    let n = UnitQuaternion::from_euler_angles(e[0], e[1], e[2]);
                    assert!(q.angle_to(&n) < 1e-5, "{e:?}");
                    let (r, p, y) = n.euler_angles();
                    let ours = euler_angles(&n);
                    assert!(
                        close(ours[0], r) && close(ours[1], p) && close(ours[2], y),
                        "{e:?}"
                    );
                    let v = V3::new(0.1 * i as f32, -0.05 * j as f32, 0.07 * k as f32);
                    assert!((scaled_axis(&n) - n.scaled_axis()).norm() < 1e-5, "{e:?}");
                    let a = from_scaled_axis(&v);
                    assert!(
                        a.angle_to(&UnitQuaternion::from_scaled_axis(v)) < 1e-5,
                        "{v:?}"
                    );
                }
            }
        }
        assert_eq!(from_scaled_axis(&V3::zeros()), Q::identity());
        assert_eq!(scaled_axis(&Q::identity()), V3::zeros());
        let q = Quaternion::new(2.0, 0.0, 0.0, 0.0);
        assert_eq!(normalize(q), Q::identity());
    }

    #[test]
    fn pitch_at_the_poles() {
        for p in [core::f32::consts::FRAC_PI_2, -core::f32::consts::FRAC_PI_2] {
            let e = euler_angles(&from_euler(&[0.3, p, 0.0]));
            assert!(
                (e[1].abs() - core::f32::consts::FRAC_PI_2).abs() < 1e-3,
                "{e:?}"
            );
        }
    }
}

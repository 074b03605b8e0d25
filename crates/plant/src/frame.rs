//! The body-to-earth rotation of the Euler angles, shared by the model and the sensors.

use nalgebra::{Matrix3, Vector3};

/// The body-to-earth rotation of roll, pitch, yaw (rad): `R = R_z(psi) R_y(theta) R_x(phi)`.
pub fn rotation(euler: &Vector3<f64>) -> Matrix3<f64> {
    let (sphi, cphi) = libm::sincos(euler[0]);
    let (sth, cth) = libm::sincos(euler[1]);
    let (spsi, cpsi) = libm::sincos(euler[2]);
    Matrix3::new(
        cth * cpsi,
        sphi * sth * cpsi - cphi * spsi,
        cphi * sth * cpsi + sphi * spsi,
        cth * spsi,
        sphi * sth * spsi + cphi * cpsi,
        cphi * sth * spsi - sphi * cpsi,
        -sth,
        sphi * cth,
        cphi * cth,
    )
}

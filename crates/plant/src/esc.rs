//! The ESC input nonlinearity: dead zone (19) then saturation (18).

/// `sat(x; x0, dx)` of (1): `x` clipped to `[x0 - dx, x0 + dx]`.
#[inline]
pub fn sat(x: f64, center: f64, range: f64) -> f64 {
    let lo = center - range;
    let hi = center + range;
    if x > hi {
        hi
    } else if x < lo {
        lo
    } else {
        x
    }
}

/// The dead zone `dz(v; u0) = v - sat(v; 0, u0)` of (19), V.
#[inline]
pub fn dead_zone(v: f64, u0: f64) -> f64 {
    v - sat(v, 0.0, u0)
}

/// The armature voltage a motor receives for a nominal ESC input `v`, eq. (18):
/// `sat(dz(v; u0); (um - u0)/2, (um - u0)/2)`.
///
/// Zero for `v <= u0`, `v - u0` up to `v = um`, and `um - u0` above. Inputs are volts.
#[inline]
pub fn applied_voltage(v: f64, u0: f64, um: f64) -> f64 {
    let half = 0.5 * (um - u0);
    sat(dead_zone(v, u0), half, half)
}

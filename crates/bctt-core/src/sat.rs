//! The saturation toolkit: (1)-(3), the dead zone (19) and the ESC input nonlinearity (18).

/// `sat(x; x0, dx)` of (1): `x` clipped to `[x0 - dx, x0 + dx]`.
///
/// NaN propagates (a NaN never reaches it on the control path: inputs are checked first).
#[inline]
pub fn sat(x: f32, center: f32, range: f32) -> f32 {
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

/// `sat_a(x; x0, dx) = x0 + dx tanh((x - x0) / dx)` of (2), the smooth approximation of (1).
///
/// For a vanishing range (`dx <= 0`, e.g. a torque level of zero at `T_d = 0`) the limit
/// `x0` is returned instead of `0 * tanh(0/0)`.
#[inline]
pub fn sat_a(x: f32, center: f32, range: f32) -> f32 {
    if range > f32::MIN_POSITIVE {
        center + range * libm::tanhf((x - center) / range)
    } else {
        center
    }
}

/// `sat_e = sat - sat_a` of (3), the (bounded) approximation error.
#[inline]
pub fn sat_e(x: f32, center: f32, range: f32) -> f32 {
    sat(x, center, range) - sat_a(x, center, range)
}

/// The dead zone `dz(v; u0) = v - sat(v; 0, u0)` of (19), V.
#[inline]
pub fn dead_zone(v: f32, u0: f32) -> f32 {
    v - sat(v, 0.0, u0)
}

/// The ESC input nonlinearity (18): nominal voltage `v` in, armature voltage out,
/// `sat(dz(v; u0); (um - u0)/2, (um - u0)/2)`, in `[0, um - u0]`. Volts.
#[inline]
pub fn esc(v: f32, u0: f32, um: f32) -> f32 {
    let half = 0.5 * (um - u0);
    sat(dead_zone(v, u0), half, half)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sat_clips_to_the_band_of_1() {
        assert_eq!(sat(5.0, 1.0, 2.0), 3.0);
        assert_eq!(sat(-5.0, 1.0, 2.0), -1.0);
        assert_eq!(sat(0.5, 1.0, 2.0), 0.5);
    }

    #[test]
    fn sat_a_is_2_and_sat_e_is_3() {
        // sat_a(x; 0, 2) at x = 1: 2 tanh(0.5) = 0.924234.
        assert!((sat_a(1.0, 0.0, 2.0) - 0.924_234_3).abs() < 1e-6);
        assert!((sat_e(1.0, 0.0, 2.0) - (1.0 - 0.924_234_3)).abs() < 1e-6);
        // Far outside the band, sat_a tends to the band edge.
        assert!((sat_a(100.0, 1.0, 2.0) - 3.0).abs() < 1e-6);
        // Zero range: the centre.
        assert_eq!(sat_a(0.0, 0.0, 0.0), 0.0);
        assert_eq!(sat_a(7.0, 0.5, 0.0), 0.5);
    }

    #[test]
    fn esc_matches_18_19_at_the_corners() {
        assert_eq!(esc(0.2, 0.2, 14.0), 0.0);
        assert_eq!(esc(-3.0, 0.2, 14.0), 0.0);
        assert!((esc(5.2, 0.2, 14.0) - 5.0).abs() < 1e-6);
        assert_eq!(esc(14.0, 0.2, 14.0), 14.0 - 0.2);
        assert_eq!(esc(20.0, 0.2, 14.0), 14.0 - 0.2);
    }
}

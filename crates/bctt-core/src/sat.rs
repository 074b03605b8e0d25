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

/// `tanh(x)` in f32 by a rational minimax approximation (odd degree-13 numerator over an even
/// degree-6 denominator, the form of Eigen's `generic_fast_tanh_float`), with the input clamped
/// to +-7.905 where the approximation meets +-1 to within 3e-7.
///
/// Absolute error below 5e-7 (about 7 ulp near 1) against the exact tanh over the whole line
/// (checked by a test on a dense grid), `|tanh_f32(x)| <= 1`, odd, and about a fifth of the instructions of
/// `libm::tanhf`; the same arithmetic on a host and on an MCU. NaN propagates.
#[inline]
pub fn tanh_f32(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const A1: f32 = 4.893_524_6e-3;
    const A3: f32 = 6.372_619_3e-4;
    const A5: f32 = 1.485_722_4e-5;
    const A7: f32 = 5.122_297e-8;
    const A9: f32 = -8.604_672e-11;
    const A11: f32 = 2.000_188e-13;
    const A13: f32 = -2.760_768_5e-16;
    const B0: f32 = 4.893_525e-3;
    const B2: f32 = 2.268_434_7e-3;
    const B4: f32 = 1.185_347e-4;
    const B6: f32 = 1.198_258_4e-6;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let p = x * (A1 + x2 * (A3 + x2 * (A5 + x2 * (A7 + x2 * (A9 + x2 * (A11 + x2 * A13))))));
    let q = B0 + x2 * (B2 + x2 * (B4 + x2 * B6));
    p / q
}

/// `sat_a(x; x0, dx) = x0 + dx tanh((x - x0) / dx)` of (2), the smooth approximation of (1).
///
/// For a vanishing range (`dx <= 0`, e.g. a torque level of zero at `T_d = 0`) the limit
/// `x0` is returned instead of `0 * tanh(0/0)`.
#[inline]
pub fn sat_a(x: f32, center: f32, range: f32) -> f32 {
    if range > f32::MIN_POSITIVE {
        center + range * tanh_f32((x - center) / range)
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
    fn tanh_f32_is_within_5e_7_everywhere_and_bounded() {
        let mut worst = 0.0f64;
        let mut x = -20.0f64;
        while x <= 20.0 {
            let t = tanh_f32(x as f32);
            assert!(t.abs() <= 1.0, "tanh({x}) = {t}");
            assert_eq!(tanh_f32(-(x as f32)), -t);
            worst = worst.max((f64::from(t) - libm::tanh(f64::from(x as f32))).abs());
            x += 1e-4;
        }
        // 4e-7 is reached near |x| = 6, where tanh is within 2e-5 of 1: about 7 ulp of f32.
        assert!(worst < 5e-7, "{worst}");
        assert_eq!(tanh_f32(0.0), 0.0);
        assert_eq!(tanh_f32(f32::INFINITY), tanh_f32(100.0));
        assert!(tanh_f32(f32::NAN).is_nan());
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

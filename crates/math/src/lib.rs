//! f32 elementary functions for the flight code: sin, cos, sincos, tan, asin, acos, atan2, sqrt.
//!
//! The controller, the estimator and the peers call these rather than `libm`'s. On the
//! STM32F405's Cortex-M4F the FPU has single precision only, and `libm`'s `sinf`, `cosf`,
//! `sincosf`, `tanf` and `asinf` (above 0.5) reduce and evaluate in f64, which the M4F emulates
//! in software: about 2 200 instructions for one `sincosf`. Here everything is f32 arithmetic,
//! about 60 instructions a call, and the square root is the FPU's (`bctt-vsqrt`).
//!
//! The same code runs on the host and on the MCU, and it is plain IEEE 754 f32 arithmetic
//! (no fused multiply-add, no reassociation), so both compute the same bits; the board's replay
//! checks it over a whole flight.
//!
//! # Accuracy
//!
//! The worst error against the f64 result, in units in the last place of the f32 nearest the
//! exact value (ulp), as `cargo test -p bctt-math -- --nocapture` measures and prints them:
//!
//! | function | domain swept | how | bound | measured |
//! |---|---|---|---|---|
//! | [`sin`], [`cos`], [`sincos`] | \|x\| <= 4096 | every f32 in \[2^-12, 4096\] (the symmetry is exact, a test checks it), every 97th below | 1.1 ulp | 1.008, 1.017 |
//! | [`tan`] | \|x\| <= 4096 | every 61st f32 | 3 ulp | 2.67 |
//! | [`asin`] | \[-1, 1\] | every f32 in \[2^-14, 1\], every 97th below | 1 ulp | 0.70 |
//! | [`acos`] | \[-1, 1\] | every f32 in \[-1, -2^-14\] and \[2^-14, 1\], every 97th between | 1.5 ulp | 1.26 |
//! | [`atan2`] | the plane | every 7th ratio y/x in \[2^-24, 1\] in all eight octants, 20 000 angles at 8 radii from 1e-30 to 1e20, proptest | 2 ulp | 1.37 |
//! | [`sqrt`] | \[0, inf\] | every f32 in \[1, 4) (which decides every normal input) and every subnormal, bit for bit | correctly rounded | correctly rounded |
//!
//! A test fails when a bound is exceeded; the measured figures are what the tests print.
//! sincos is sin and cos bit for bit (a test sweeps it).
//!
//! # Outside the fast range, and non-finite input
//!
//! Beyond \|x\| = 4096 the trigonometric functions hand the argument to `libm` (f64 reduction:
//! slow but exact; no flight angle comes near). A NaN or an infinity gives what `libm` gives:
//! a NaN (and `sqrt(+inf) = +inf`), never a panic.
#![no_std]
// The coefficients and constants are written as their sources give them (Cephes, musl) and
// round to the f32 the compiler stores; the negated comparisons are how a NaN takes the
// fallback path (`!(x <= limit)` is true for a NaN, `x > limit` is not).
#![allow(clippy::excessive_precision, clippy::neg_cmp_op_on_partial_ord)]

/// The square root, correctly rounded; one `VSQRT.F32` on the Cortex-M4F (see `bctt-vsqrt`).
pub use bctt_vsqrt::sqrt;

/// Beyond this magnitude the trigonometric functions use `libm`'s f64 reduction.
///
/// The Cody-Waite reduction below is exact while the quadrant count k fits 12 bits: the
/// largest k for \|x\| <= 4096 is round(4096 x 2 / pi) = 2608 < 4096.
pub const FAST_RANGE: f32 = 4096.0;

/// pi / 2 in four parts, the first three of at most 12 significant bits, so that k x P1, k x P2
/// and k x P3 are exact for every k of 12 bits; P1 + P2 + P3 + P4 is pi / 2 within 2e-21.
const P1: f32 = 1.570_800_781_25;
const P2: f32 = -4.453_584_551_811_218e-6;
const P3: f32 = -8.706_138_032_721_356e-10;
const P4: f32 = 6.223_371_969_669_989e-14;
/// Below this magnitude sin x rounds to x and cos x to 1 (x^2 / 6 and x^2 / 2 are under half
/// an ulp), which also keeps the sign of a zero.
const TINY: f32 = 1.0 / 4096.0;
const FRAC_2_PI: f32 = core::f32::consts::FRAC_2_PI;
/// 1.5 x 2^23: adding and subtracting it rounds an f32 below 2^22 to the nearest integer
/// (ties to even) in two additions.
const ROUND: f32 = 12_582_912.0;

/// The rounded sum and its exact error (Knuth's TwoSum: a + b = s + e exactly, any order).
#[inline]
fn two_sum(a: f32, b: f32) -> (f32, f32) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// x = k pi / 2 + r + e with \|r\| <= pi / 4 (a hair more where x 2 / pi rounds across a half)
/// and e the tail of r below its last bit, for \|x\| <= [`FAST_RANGE`]. Returns r, e and k mod 4.
#[inline]
fn reduce(x: f32) -> (f32, f32, u32) {
    if x.abs() <= core::f32::consts::FRAC_PI_4 {
        // k = 0: no reduction (and -0.0 stays -0.0).
        return (x, 0.0, 0);
    }
    let k = (x * FRAC_2_PI + ROUND) - ROUND;
    // The products are exact, and so is the first difference (Sterbenz); the two that follow
    // keep their rounding errors, so that r + e carries pi / 2 to 63 bits.
    let (t2, e2) = two_sum(x - k * P1, -(k * P2));
    let (t3, e3) = two_sum(t2, -(k * P3));
    let tail = (e2 + e3) - k * P4;
    let r = t3 + tail;
    (r, tail - (r - t3), (k as i32 as u32) & 3)
}

/// sin(r + e) on \[-pi/4, pi/4\], e below r's last bit (Cephes `sinf`'s minimax polynomial,
/// and e to first order: sin(r + e) = sin r + e cos r, cos r = 1 within e's precision).
#[inline]
fn sin_kernel(r: f32, e: f32) -> f32 {
    let z = r * r;
    ((-1.951_529_589_1e-4 * z + 8.332_160_873_6e-3) * z - 1.666_665_461_1e-1) * z * r + e + r
}

/// cos(r + e) on \[-pi/4, pi/4\], e below r's last bit (Cephes `cosf`'s minimax polynomial,
/// and e to first order: cos(r + e) = cos r - e sin r).
#[inline]
fn cos_kernel(r: f32, e: f32) -> f32 {
    let z = r * r;
    let tail = ((2.443_315_711_809_948e-5 * z - 1.388_731_625_493_765e-3) * z
        + 4.166_664_568_298_827e-2)
        * z
        * z;
    ((tail - e * r) - 0.5 * z) + 1.0
}

/// sin x and cos x, in that order (as `libm::sincosf`).
#[inline]
#[must_use]
pub fn sincos(x: f32) -> (f32, f32) {
    if !(x.abs() <= FAST_RANGE) {
        return libm::sincosf(x);
    }
    if x.abs() < TINY {
        return (x, 1.0);
    }
    let (r, e, q) = reduce(x);
    let (s, c) = (sin_kernel(r, e), cos_kernel(r, e));
    match q {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// sin x.
#[inline]
#[must_use]
pub fn sin(x: f32) -> f32 {
    if !(x.abs() <= FAST_RANGE) {
        return libm::sinf(x);
    }
    if x.abs() < TINY {
        return x;
    }
    let (r, e, q) = reduce(x);
    match q {
        0 => sin_kernel(r, e),
        1 => cos_kernel(r, e),
        2 => -sin_kernel(r, e),
        _ => -cos_kernel(r, e),
    }
}

/// cos x.
#[inline]
#[must_use]
pub fn cos(x: f32) -> f32 {
    if !(x.abs() <= FAST_RANGE) {
        return libm::cosf(x);
    }
    let (r, e, q) = reduce(x);
    match q {
        0 => cos_kernel(r, e),
        1 => -sin_kernel(r, e),
        2 => -cos_kernel(r, e),
        _ => sin_kernel(r, e),
    }
}

/// tan x, as sin x / cos x (one reduction). Near a pole the quotient is as large as the f32
/// arguments there make it; at none does it divide by zero (no f32 is a pole).
#[inline]
#[must_use]
pub fn tan(x: f32) -> f32 {
    let (s, c) = sincos(x);
    s / c
}

/// pi / 2 = PIO2_HI + PIO2_LO, PIO2_HI the nearest f32.
const PIO2_HI: f32 = core::f32::consts::FRAC_PI_2;
const PIO2_LO: f32 = -4.371_138_828_673_793e-8;

/// The Cephes `asinf` polynomial: asin x = x + x^3 R(x^2) for \|x\| <= 0.5.
#[inline]
fn asin_r(z: f32) -> f32 {
    (((4.216_319_904_8e-2 * z + 2.418_131_104_9e-2) * z + 4.547_002_599_8e-2) * z
        + 7.495_300_268_6e-2)
        * z
        + 1.666_675_242_2e-1
}

/// asin x in radians on \[-1, 1\]; a NaN outside it.
///
/// Below 0.5 the polynomial; above, asin x = pi/2 - 2 asin(sqrt((1 - x) / 2)), with pi/2 in two
/// parts so that its rounding does not add to the result's.
#[inline]
#[must_use]
pub fn asin(x: f32) -> f32 {
    let a = x.abs();
    if !(a <= 1.0) {
        return libm::asinf(x);
    }
    let r = if a <= 0.5 {
        let z = a * a;
        a + a * z * asin_r(z)
    } else {
        let z = 0.5 * (1.0 - a);
        let s = sqrt(z);
        // s = hi + c with hi of 12 bits, so that pi/2 - 2 hi is exact and only the small
        // remainder rounds (the split of musl's `acosf`).
        let hi = f32::from_bits(s.to_bits() & 0xffff_f000);
        let c = if s > 0.0 {
            (z - hi * hi) / (s + hi)
        } else {
            0.0
        };
        let p = s * z * asin_r(z);
        (PIO2_HI - 2.0 * hi) - (2.0 * (c + p) - PIO2_LO)
    };
    r.copysign(x)
}

/// acos x in radians on \[-1, 1\]; a NaN outside it.
///
/// Near 0, pi/2 - asin x; beyond 0.5 in magnitude 2 asin(sqrt((1 -+ x) / 2)) (from pi for a
/// negative x), so that no result loses bits to cancellation.
#[inline]
#[must_use]
pub fn acos(x: f32) -> f32 {
    let a = x.abs();
    if !(a <= 1.0) {
        return libm::acosf(x);
    }
    if a <= 0.5 {
        let z = x * x;
        return PIO2_HI - ((x + x * z * asin_r(z)) - PIO2_LO);
    }
    let z = 0.5 * (1.0 - a);
    let s = sqrt(z);
    let half = s + s * z * asin_r(z);
    if x > 0.0 {
        2.0 * half
    } else {
        (2.0 * PIO2_HI - 2.0 * half) + 2.0 * PIO2_LO
    }
}

/// atan a for a in \[0, 1\] (musl's `atanf` without its reduction of a > 1, which [`atan2`]
/// does by swapping): below 7/16 the polynomial; up to 11/16 from atan(1/2); above from pi/4,
/// each in two parts so that the large constant rounds nothing away.
#[inline]
fn atan_unit(a: f32) -> f32 {
    const AT: [f32; 5] = [
        3.333_332_8e-1,
        -1.999_915_8e-1,
        1.425_363_6e-1,
        -1.064_801_7e-1,
        6.168_760_7e-2,
    ];
    let (t, base) = if a < 0.4375 {
        (a, None)
    } else if a < 0.6875 {
        (
            (2.0 * a - 1.0) / (2.0 + a),
            Some((4.636_476e-1, 5.012_158_2e-9)),
        )
    } else {
        (
            (a - 1.0) / (a + 1.0),
            Some((7.853_981_3e-1, 3.774_894_7e-8)),
        )
    };
    let z = t * t;
    let w = z * z;
    let s1 = z * (AT[0] + w * (AT[2] + w * AT[4]));
    let s2 = w * (AT[1] + w * AT[3]);
    match base {
        None => t - t * (s1 + s2),
        Some((hi, lo)) => hi - ((t * (s1 + s2) - lo) - t),
    }
}

/// atan2(y, x) in radians on \[-pi, pi\], the angle of the point (x, y).
///
/// For finite arguments, not both zero: atan of the ratio of the smaller magnitude to the
/// larger, in \[0, 1\], and the octant put back with pi/2 and pi in two parts (about 40
/// instructions on the M4F against libm's 95). Zeros, infinities and NaNs go to
/// `libm::atan2f`, whose special cases (signed zeros, the infinities' angles) are IEEE 754's.
#[inline]
#[must_use]
pub fn atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ay > ax { (ax, ay) } else { (ay, ax) };
    // `hi` is not zero and both are finite (a NaN fails the comparisons), and the ratio is a
    // normal number or zero: else libm.
    if !(hi > 0.0 && hi <= f32::MAX && lo >= hi * 1e-30) {
        return libm::atan2f(y, x);
    }
    let mut r = atan_unit(lo / hi);
    if ay > ax {
        r = (PIO2_HI - r) + PIO2_LO;
    }
    if x < 0.0 {
        r = (2.0 * PIO2_HI - r) + 2.0 * PIO2_LO;
    }
    r.copysign(y)
}

/// The smaller of `x` and `y`, and the other when one is a NaN: IEEE 754-2008 minNum, the
/// semantics of `f32::min` and of `libm::fminf` (whose body this is), but inline. On the
/// Cortex-M4F, whose FPv4 has no `VMINNM`, `f32::min` is a call to `fminf`, four to five times
/// the instructions of these comparisons.
#[inline(always)]
#[must_use]
pub fn min(x: f32, y: f32) -> f32 {
    if y.is_nan() || x < y {
        x
    } else {
        y
    }
}

/// The larger of `x` and `y`, and the other when one is a NaN (IEEE 754-2008 maxNum, as
/// `f32::max` and `libm::fmaxf`), inline; see [`min`].
#[inline(always)]
#[must_use]
pub fn max(x: f32, y: f32) -> f32 {
    if x.is_nan() || x < y {
        y
    } else {
        x
    }
}

/// [`min`] and [`max`] as methods, so that `a.min(b).max(c)` reads the same as with `f32`'s
/// own: `a.fmin(b).fmax(c)`.
pub trait MinMax {
    /// [`min`]`(self, other)`.
    #[must_use]
    fn fmin(self, other: f32) -> f32;
    /// [`max`]`(self, other)`.
    #[must_use]
    fn fmax(self, other: f32) -> f32;
}

impl MinMax for f32 {
    #[inline(always)]
    fn fmin(self, other: f32) -> f32 {
        min(self, other)
    }
    #[inline(always)]
    fn fmax(self, other: f32) -> f32 {
        max(self, other)
    }
}

/// The Euclidean norm of a 2-vector, sqrt(x^2 + y^2) (no guard against overflow: the flight
/// code's vectors are far below 1e19).
#[inline]
#[must_use]
pub fn norm2(x: f32, y: f32) -> f32 {
    sqrt(x * x + y * y)
}

/// The Euclidean norm of a 3-vector, sqrt(x^2 + y^2 + z^2), summed in that order.
#[inline]
#[must_use]
pub fn norm3(x: f32, y: f32, z: f32) -> f32 {
    sqrt(x * x + y * y + z * z)
}

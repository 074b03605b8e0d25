//! The f32 square root, correctly rounded, in one instruction where the FPU has it.
//!
//! On a hard-float ARM (`target_arch = "arm"`, `target_abi = "eabihf"`: the Cortex-M4F of the
//! STM32F405, whose FPv4-SP unit has `VSQRT.F32`) [`sqrt`] is that one instruction, about 14
//! cycles. Stable Rust reaches it only through inline assembly: `f32::sqrt` is not in `core`, and
//! `libm::sqrtf` is a software routine of 55 to 63 instructions on this target. Everywhere else
//! it is `libm::sqrtf`, which uses the host's instruction where there is one (SSE2 on x86-64).
//!
//! Both are the IEEE 754 square root in round-to-nearest-even, so they return the same bits for
//! every input that is not a NaN (a NaN's payload may differ: the FPU returns the default NaN).
//! The flight code never takes the root of a NaN, so the host's simulation and the MCU compute
//! the same bits; the tests check the software side against the f64 root, which rounds to the
//! same f32 (53 >= 2 x 24 + 2 bits, so double rounding cannot occur), and the board's replay
//! checks the two sides against each other.
#![no_std]

/// The square root of `x`, correctly rounded (IEEE 754, round to nearest even).
///
/// `sqrt(-0.0)` is `-0.0`, `sqrt(+inf)` is `+inf`, and a negative number or a NaN gives a NaN.
#[inline]
#[must_use]
pub fn sqrt(x: f32) -> f32 {
    imp::sqrt(x)
}

#[cfg(all(target_arch = "arm", target_abi = "eabihf"))]
mod imp {
    #[inline]
    pub fn sqrt(x: f32) -> f32 {
        let bits: u32;
        // SAFETY: the block saves s15 on the stack, uses it, and restores it, so no register the
        // compiler allocates changes (s15 is named explicitly because rustc's `sreg` operand class
        // needs the `vfp2` feature, which stable Rust cannot enable; every `eabihf` ARM target has
        // a VFP with `VSQRT.F32`, and the hard-float ABI guarantees the unit is on). It reads and
        // writes no memory but its own stack slot, which is why `nostack` is absent and `nomem`
        // present. It may set the FPSCR's cumulative exception flags (inexact, invalid), which is
        // why `preserves_flags` is absent; nothing in the program reads them. `pure`: the result
        // depends on `x` alone (the rounding mode is the reset default, round to nearest, and
        // nothing changes it).
        unsafe {
            core::arch::asm!(
                "vpush {{s15}}",
                "vmov s15, {x}",
                "vsqrt.f32 s15, s15",
                "vmov {r}, s15",
                "vpop {{s15}}",
                x = in(reg) x.to_bits(),
                r = lateout(reg) bits,
                options(pure, nomem),
            );
        }
        f32::from_bits(bits)
    }
}

#[cfg(not(all(target_arch = "arm", target_abi = "eabihf")))]
mod imp {
    #[inline]
    pub fn sqrt(x: f32) -> f32 {
        libm::sqrtf(x)
    }
}

#[cfg(test)]
mod tests {
    use super::sqrt;

    /// The reference: the f64 root rounded to f32 is the correctly rounded f32 root.
    fn exact(x: f32) -> f32 {
        libm::sqrt(f64::from(x)) as f32
    }

    /// Every f32 in [1, 4), bit for bit. Since sqrt(4x) = 2 sqrt(x) exactly for every normal x,
    /// these two binades decide every normal input; the scaled check below confirms it on a
    /// stride of every other binade, and the subnormals are swept whole.
    #[test]
    fn every_float_in_one_to_four_is_correctly_rounded() {
        let (lo, hi) = (1.0f32.to_bits(), 4.0f32.to_bits());
        let mut wrong = 0u32;
        for b in lo..hi {
            let x = f32::from_bits(b);
            if sqrt(x).to_bits() != exact(x).to_bits() {
                wrong += 1;
            }
        }
        assert_eq!(
            wrong,
            0,
            "{wrong} of {} inputs in [1, 4) not correctly rounded",
            hi - lo
        );
    }

    #[test]
    fn every_binade_and_the_subnormals() {
        for b in (0..0x7f80_0000u32).step_by(4093) {
            let x = f32::from_bits(b);
            assert_eq!(sqrt(x).to_bits(), exact(x).to_bits(), "x = {x:e}");
        }
        for b in 0..0x0080_0000u32 {
            let x = f32::from_bits(b);
            assert_eq!(sqrt(x).to_bits(), exact(x).to_bits(), "x = {x:e}");
        }
    }

    #[test]
    fn special_values_as_ieee_754() {
        assert_eq!(sqrt(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(sqrt(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(sqrt(f32::INFINITY), f32::INFINITY);
        assert!(sqrt(-1.0).is_nan());
        assert!(sqrt(f32::NEG_INFINITY).is_nan());
        assert!(sqrt(f32::NAN).is_nan());
        assert_eq!(sqrt(4.0), 2.0);
    }
}

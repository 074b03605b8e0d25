//! Instruction counts in QEMU: with `-icount shift=0` QEMU runs one instruction per nanosecond
//! of virtual time, and SysTick counts the emulated core clock. A loop of known length (two
//! Thumb-2 instructions an iteration, `subs` and `bne`) calibrates SysTick counts per
//! instruction; a stretch of code costs the SysTick difference across it, divided by that.

use cortex_m::peripheral::SYST;

/// Iterations of the calibration loop.
const CALIBRATION_ITERATIONS: u32 = 1_000_000;

/// SysTick counts elapsed from `start` to `end` (a 24-bit down-counter).
pub fn elapsed(start: u32, end: u32) -> u32 {
    start.wrapping_sub(end) & 0x00FF_FFFF
}

/// SysTick counts per 1000 instructions, from a loop of known length.
pub fn calibrate() -> u64 {
    let mut counts = 0u64;
    // Eight rounds, so that no round exceeds SysTick's 24 bits.
    for _ in 0..8 {
        let t0 = SYST::get_current();
        // SAFETY: a register-only countdown loop; it touches no memory.
        unsafe {
            core::arch::asm!(
                "1:",
                "subs {0}, {0}, #1",
                "bne 1b",
                inout(reg) CALIBRATION_ITERATIONS / 8 => _,
                options(nomem, nostack)
            );
        }
        counts += u64::from(elapsed(t0, SYST::get_current()));
    }
    counts * 1000 / (2 * u64::from(CALIBRATION_ITERATIONS))
}

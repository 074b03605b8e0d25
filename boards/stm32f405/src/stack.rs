//! The stack's high-water mark: the stack region (from the end of the statics, `__euninit`,
//! up to `_stack_start`, the top of SRAM) is painted with a pattern at boot, and the deepest
//! word no longer holding it tells how deep the stack has been.

const PAINT: u32 = 0xC0DE_5AFE;
/// Bytes below the stack pointer left unpainted at boot (the frame painting runs in).
const MARGIN: usize = 256;

extern "C" {
    static __euninit: u32;
    static _stack_start: u32;
}

/// The stack region: the linker defines both symbols (memory.x); only their addresses are taken.
fn bounds() -> (*mut u32, *mut u32) {
    (
        core::ptr::addr_of!(__euninit) as *mut u32,
        core::ptr::addr_of!(_stack_start) as *mut u32,
    )
}

/// Paint the unused stack. Call once, first thing.
pub fn paint() {
    let (bottom, _) = bounds();
    let sp = cortex_m::register::msp::read() as usize - MARGIN;
    let mut p = bottom;
    while (p as usize) < sp {
        // SAFETY: [bottom, sp - MARGIN) is the stack region below anything in use.
        unsafe { p.write_volatile(PAINT) };
        p = p.wrapping_add(1);
    }
}

/// The deepest the stack has been since [`paint`], bytes (printed by the QEMU image; on a
/// board, read it with a debugger).
#[cfg_attr(any(not(feature = "qemu"), feature = "pil"), allow(dead_code))]
pub fn high_water_bytes() -> usize {
    let (bottom, top) = bounds();
    let mut p = bottom;
    // SAFETY: reads inside the stack region only.
    while p < top && unsafe { p.read_volatile() } == PAINT {
        p = p.wrapping_add(1);
    }
    top as usize - p as usize
}

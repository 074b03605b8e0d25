//! The fail-safe: what the image does when it can no longer run its loop (a panic, a hard
//! fault). Every ESC output goes to its stop value first, then the core halts.
//!
//! On the board the four motors M1-M4 (PC6-PC9) are driven by bidirectional DShot, bit-banged
//! by TIM8 and DMA2 (`dshot.rs`). The stop ([`crate::dshot::stop_all`]) turns the stream and
//! the timer off and holds the four lines at their idle level, written through the registers
//! (RM0090), not through the port's owner: a panic can come from anywhere, including code that
//! holds it. No frame follows, and the ESCs stop the motors on their signal-loss timeout, as
//! they do when a Betaflight board stops. The PIL build drives no motor output: its commands go
//! over the wire, and the simulator it answers stops when the wire does.
//!
//! QEMU's STM32F405 models no TIM8. In the QEMU builds the ESC channels are the memory cells
//! [`ESC_DUTY`] the replay writes its duties to ([`MemEsc`]), the stop zeroes them, and the
//! handlers read them back and print them over semihosting, which CI checks on a forced panic
//! and a forced hard fault (`panic-test`, `hardfault-test`).

#[cfg(feature = "qemu")]
use core::sync::atomic::{AtomicU16, Ordering};

/// The ESC channels of the QEMU builds: the duty last written to each, out of `u16::MAX`.
#[cfg(feature = "qemu")]
pub static ESC_DUTY: [AtomicU16; 4] = [const { AtomicU16::new(0) }; 4];

/// An ESC channel of the QEMU replay build: writes its duty to `ESC_DUTY[self.0]`. (The PIL
/// build's duties go over the wire; in QEMU it keeps them in its loop.)
#[cfg(feature = "qemu")]
#[cfg_attr(feature = "pil", allow(dead_code))]
pub struct MemEsc(pub usize);

#[cfg(feature = "qemu")]
impl embedded_hal::pwm::ErrorType for MemEsc {
    type Error = core::convert::Infallible;
}

#[cfg(feature = "qemu")]
impl embedded_hal::pwm::SetDutyCycle for MemEsc {
    fn max_duty_cycle(&self) -> u16 {
        u16::MAX
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Self::Error> {
        if let Some(d) = ESC_DUTY.get(self.0) {
            d.store(duty, Ordering::SeqCst);
        }
        Ok(())
    }
}

/// The duties of the four ESC channels now (QEMU builds).
#[cfg(feature = "qemu")]
pub fn duties() -> [u16; 4] {
    core::array::from_fn(|i| ESC_DUTY[i].load(Ordering::SeqCst))
}

/// Every ESC output to its stop value: zero duty.
pub fn stop_escs() {
    #[cfg(not(any(feature = "pil", feature = "qemu")))]
    crate::dshot::stop_all();
    #[cfg(feature = "qemu")]
    for d in &ESC_DUTY {
        d.store(0, Ordering::SeqCst);
    }
}

/// Halt for good (the fail-safe has run).
pub fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

/// On the board: stop the motors, then halt.
#[cfg(not(feature = "qemu"))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    stop_escs();
    halt()
}

/// On the board: a hard fault (and every fault escalated to one) stops the motors, then halts.
#[cfg(not(feature = "qemu"))]
#[cortex_m_rt::exception]
unsafe fn HardFault(_frame: &cortex_m_rt::ExceptionFrame) -> ! {
    stop_escs();
    halt()
}

/// In QEMU: the duties when it failed, the stop, the duties read back, and the exit.
#[cfg(feature = "qemu")]
pub fn report_and_exit(what: &dyn core::fmt::Display) -> ! {
    use cortex_m_semihosting::{debug, hprintln};
    let [a, b, c, d] = duties();
    hprintln!("escs_at_failure {} {} {} {}", a, b, c, d);
    stop_escs();
    let [a, b, c, d] = duties();
    hprintln!("escs_after_stop {} {} {} {}", a, b, c, d);
    hprintln!("failure: {}", what);
    debug::exit(debug::EXIT_FAILURE);
    halt()
}

/// In QEMU: a hard fault stops the ESC channels and reports them, as a panic does.
#[cfg(feature = "qemu")]
#[cortex_m_rt::exception]
unsafe fn HardFault(_frame: &cortex_m_rt::ExceptionFrame) -> ! {
    report_and_exit(&"hard fault")
}

//! The BCTTC flight loop on an STM32F405 flight controller.
//!
//! The pins are those of the Matek F405-STD (Betaflight target `MATEKF405STD`): motor outputs
//! S1-S4 on PC6-PC9 (TIM8 CH1-CH4), the battery divider on PC5 (ADC1 IN15, 1:11), an 8 MHz
//! crystal. The loop runs at 1 kHz from SysTick, with the BCTTC and the `robust-id` gains
//! designed for the consistent model (`firmware::replay::replay_config`).
//!
//! What it does not do yet: there is no IMU, pose or ESC-telemetry driver. The state source is a
//! mailbox (`BCTT_STATE_MAILBOX`) that no driver fills yet: while it is empty the loop latches
//! `Fault::Sensor` (`NotReady`) on its first tick and holds zero throttle, the intended behaviour
//! of an image without sensors.
//!
//! With the `qemu` feature (the one switch) the same loop replays a recorded SIL flight on
//! QEMU's `netduinoplus2` instead: see `qemu.rs`. With the `pil` feature it flies a simulated
//! vehicle over the wire on USART1 instead, on a board or (with `qemu` too) in QEMU: see
//! `pil.rs`.
//!
//! When the loop can no longer run (a panic, a hard fault), `failsafe.rs` stops every ESC output
//! before the core halts.
#![no_std]
#![no_main]

#[cfg(not(any(feature = "qemu", feature = "pil")))]
mod board;
#[cfg(not(any(feature = "qemu", feature = "pil")))]
mod config;
mod failsafe;
#[cfg(feature = "pil")]
mod pil;
#[cfg(all(feature = "qemu", not(feature = "pil")))]
mod qemu;
mod stack;

// The vector table comes from the device crate; the QEMU build uses no peripheral of it.
use stm32f4xx_hal as _;

#[cfg(feature = "defmt")]
use defmt_rtt as _;

#[cortex_m_rt::entry]
fn main() -> ! {
    stack::paint();
    #[cfg(all(feature = "qemu", not(feature = "pil")))]
    qemu::run();
    #[cfg(feature = "pil")]
    pil::run();
    #[cfg(not(any(feature = "qemu", feature = "pil")))]
    board::run();
}

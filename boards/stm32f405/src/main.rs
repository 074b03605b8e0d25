//! The BCTTC flight loop on an STM32F405 flight controller.
//!
//! The pins are those of the Matek F405-STD (Betaflight target `MATEKF405STD`): the gyro on
//! SPI1 (PA5-PA7, chip select PC2, data ready PC3), motors M1-M4 on PC6-PC9 driven by
//! bidirectional DShot600 (bit-banged by TIM8 and DMA2), the battery divider on PC5 (ADC1 IN15,
//! 1:11), an 8 MHz crystal. The loop runs at 1 kHz on the gyro's data-ready edge, with the
//! BCTTC and the `robust-id` gains designed for the vehicle of `config.rs` (`board.rs`).
//!
//! The pilot's receiver (CRSF on USART2) arms and disarms it through `firmware::arming`; the
//! motion-capture pose comes and the telemetry goes over MAVLink on USART1 (`flight.rs`,
//! `links.rs`). With the `qemu-boot` feature the same image boots in QEMU, where nothing is on
//! SPI1: it reports the missing gyro over semihosting and holds zero throttle, then flies a
//! scripted receiver and pose on a gyro in memory (`report.rs`).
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
#[cfg(any(all(feature = "qemu", not(feature = "pil")), feature = "qemu-boot"))]
mod count;
#[cfg(not(any(feature = "qemu", feature = "pil")))]
mod dshot;
mod failsafe;
#[cfg(not(any(feature = "qemu", feature = "pil")))]
mod flight;
#[cfg(not(any(feature = "qemu", feature = "pil")))]
mod links;
#[cfg(not(any(feature = "qemu", feature = "pil")))]
mod parts;
#[cfg(feature = "pil")]
mod pil;
#[cfg(all(feature = "qemu", not(feature = "pil")))]
mod qemu;
#[cfg(not(any(feature = "qemu", feature = "pil")))]
mod report;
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

//! The processor-in-the-loop image for QEMU's `netduinoplus2` (an STM32F405): the flight loop
//! answers the simulator's frames (`firmware::wire`) on USART1, in lockstep, so that the real
//! ARM binary flies the simulated vehicle (`firmware-sim pil --qemu`).
//!
//! What it flies is fixed at build time: the BCTTC with the `tuned` gains of the consistent
//! model at 1 kHz (`firmware::replay::replay_config`), the paper's Section VI trajectory, and
//! the full state as its input (`--sensors ideal`). Its [`wire::fingerprint`] says so in the
//! answer to `Hello`, and the simulator refuses to fly any other configuration against it.
//!
//! As in the replay image, no clock tree is set up (QEMU models no RCC) and the ESC channels
//! keep their duty in memory. USART1 is driven through its registers: QEMU's USART moves one
//! byte per `DR` access and is never busy, so polling `SR` is the whole driver.

use bctt_core::{Bctt, PaperTrajectory};
use cortex_m_semihosting::{debug, hprintln};
use firmware::replay::{replay_config, KeptDuty, ReplayedBattery, ReplayedState, REPLAY_DT_S};
use firmware::wire::{self, Deframer, Node, ToFirmware, ToHost, MAX_FRAME};
use firmware::FlightLoop;

/// USART1 on the STM32F405 (QEMU's first serial port).
const USART1: usize = 0x4001_1000;
const SR: usize = USART1;
const DR: usize = USART1 + 0x04;
const CR1: usize = USART1 + 0x0C;
/// `SR.RXNE`: a received byte waits in `DR`.
const RXNE: u32 = 1 << 5;
/// `SR.TXE`: `DR` takes the next byte.
const TXE: u32 = 1 << 7;
/// `CR1`: USART enable, transmitter enable, receiver enable.
const UE_TE_RE: u32 = (1 << 13) | (1 << 3) | (1 << 2);

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

fn read(addr: usize) -> u32 {
    // SAFETY: a USART1 register, always mapped on the STM32F405; a volatile 32-bit read.
    unsafe { core::ptr::read_volatile(addr as *const u32) }
}

fn write(addr: usize, v: u32) {
    // SAFETY: as in `read`; the only writer of USART1 is this module.
    unsafe { core::ptr::write_volatile(addr as *mut u32, v) }
}

/// The next received byte.
fn recv_byte() -> u8 {
    while read(SR) & RXNE == 0 {}
    (read(DR) & 0xFF) as u8
}

fn send(bytes: &[u8]) {
    for &b in bytes {
        while read(SR) & TXE == 0 {}
        write(DR, u32::from(b));
    }
}

type Loop = FlightLoop<Bctt, KeptDuty, ReplayedState, ReplayedBattery, PaperTrajectory, 4>;

struct NoDelay;
impl embedded_hal::delay::DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

pub fn run() -> ! {
    write(CR1, UE_TE_RE);
    let config = replay_config();
    let fingerprint = config.as_ref().map_or(0, |c| {
        wire::fingerprint(c, &PaperTrajectory, &"ideal", None)
    });
    let mut deframer = Deframer::default();
    let mut flight: Option<(Loop, Node)> = None;
    let mut out = [0u8; MAX_FRAME];
    // Announce the image: bytes that arrived before USART1 was enabled were dropped, so a
    // simulator that starts with the board waits for this before its Hello.
    if let Ok(n) = wire::encode(&ToHost::Ready { fingerprint }, &mut out) {
        send(&out[..n]);
    }
    loop {
        let Some(msg) = deframer.push::<ToFirmware>(recv_byte()) else {
            continue;
        };
        let reply = match (msg, &mut flight, &config) {
            (Ok(ToFirmware::Hello(h)), _, Some(c)) => {
                let mut fw = FlightLoop::new(
                    Bctt::new(*c, &h.initial),
                    [KeptDuty::default(); 4],
                    ReplayedState::default(),
                    ReplayedBattery(0.0),
                    PaperTrajectory,
                    REPLAY_DT_S,
                );
                // Kept duties cannot fail a write, so arming cannot fail.
                let _ = fw.arm(&mut NoDelay, 0);
                flight = Some((fw, Node::new(REPLAY_DT_S, h.detail)));
                ToHost::Ready { fingerprint }
            }
            (Ok(ToFirmware::Tick(inputs)), Some((fw, node)), _) => node.tick(fw, &inputs),
            (Err(e), Some((_, node)), _) => node.reject(e),
            (Err(e), None, _) => ToHost::Rejected(e),
            // A tick before any Hello, or no valid configuration.
            (Ok(_), _, _) => ToHost::Rejected(wire::WireError::Decode),
        };
        if let Ok(n) = wire::encode(&reply, &mut out) {
            send(&out[..n]);
        }
    }
}

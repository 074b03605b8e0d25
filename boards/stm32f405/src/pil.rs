//! The processor-in-the-loop image: the flight loop answers the simulator's frames
//! (`firmware::wire`) on USART1, in lockstep, so that the real ARM binary flies the simulated
//! vehicle (`firmware-sim pil --serial` on a board, `firmware-sim pil --qemu` in QEMU's
//! `netduinoplus2`).
//!
//! What it flies is fixed at build time: the BCTTC with the `robust-id` gains of the consistent
//! model at 1 kHz (`firmware::replay::replay_config`), the paper's Section VI trajectory, and
//! the full state as its input (`--sensors ideal`). Its [`wire::fingerprint`] says so in the
//! answer to `Hello`, and the simulator refuses to fly any other configuration against it.
//!
//! The ESC outputs are not driven: the duties go back over the wire and are kept in memory.
//! A board under test needs no motors, and its propellers must be off.
//!
//! - On a board (feature `pil`): the clocks of the flashed image (168 MHz from the 8 MHz
//!   crystal) and USART1 at 921 600 baud, 8N1, on PA9 (TX) and PA10 (RX), the TX1 and RX1
//!   pads of the Matek F405-STD, through `stm32f4xx-hal`. A byte the UART received in error
//!   (framing, noise, overrun) is dropped, and the frame it belonged to fails its CRC.
//! - In QEMU (features `pil` and `qemu`): no clock tree (QEMU models no RCC), and USART1
//!   through its registers: QEMU's USART moves one byte per `DR` access and is never busy, so
//!   polling `SR` is the whole driver.

use bctt_core::{Bctt, PaperTrajectory};
use firmware::replay::{replay_config, KeptDuty, ReplayedBattery, ReplayedState, REPLAY_DT_S};
use firmware::wire::{self, Deframer, Node, ToFirmware, ToHost, MAX_FRAME};
use firmware::FlightLoop;

/// A byte link to the simulator.
pub trait Port {
    /// The next byte received (blocking).
    fn recv(&mut self) -> u8;
    /// Send `bytes` (blocking).
    fn send(&mut self, bytes: &[u8]);
}

#[cfg(feature = "qemu")]
mod port {
    use cortex_m_semihosting::{debug, hprintln};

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
        crate::failsafe::stop_escs();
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

    /// QEMU's USART1, through its registers.
    pub struct Usart1;

    impl Usart1 {
        pub fn new() -> Self {
            write(CR1, UE_TE_RE);
            Self
        }
    }

    impl super::Port for Usart1 {
        fn recv(&mut self) -> u8 {
            while read(SR) & RXNE == 0 {}
            (read(DR) & 0xFF) as u8
        }

        fn send(&mut self, bytes: &[u8]) {
            for &b in bytes {
                while read(SR) & TXE == 0 {}
                write(DR, u32::from(b));
            }
        }
    }

    pub fn open() -> Usart1 {
        Usart1::new()
    }
}

#[cfg(not(feature = "qemu"))]
mod port {
    use embedded_hal_nb::serial::{Read, Write};
    use stm32f4xx_hal::pac;
    use stm32f4xx_hal::prelude::*;
    use stm32f4xx_hal::rcc::Config as RccConfig;
    use stm32f4xx_hal::serial::{config::Config, Serial};

    /// Baud rate of the link.
    const BAUD: u32 = 921_600;

    /// USART1 at [`BAUD`] on PA9 and PA10.
    pub struct Usart1(Serial<pac::USART1, u8>);

    impl super::Port for Usart1 {
        fn recv(&mut self) -> u8 {
            loop {
                match self.0.read() {
                    Ok(b) => return b,
                    // Framing, noise or overrun: the byte is lost, and its frame's CRC fails.
                    Err(nb::Error::Other(_)) | Err(nb::Error::WouldBlock) => {}
                }
            }
        }

        fn send(&mut self, bytes: &[u8]) {
            for &b in bytes {
                let _ = nb::block!(self.0.write(b));
            }
        }
    }

    fn halt() -> ! {
        loop {
            cortex_m::asm::wfi();
        }
    }

    pub fn open() -> Usart1 {
        let Some(dp) = pac::Peripherals::take() else {
            halt()
        };
        let mut rcc = dp.RCC.freeze(RccConfig::hse(8.MHz()).sysclk(168.MHz()));
        let gpioa = dp.GPIOA.split(&mut rcc);
        let config = Config::default().baudrate(BAUD.bps());
        match dp.USART1.serial((gpioa.pa9, gpioa.pa10), config, &mut rcc) {
            Ok(s) => Usart1(s),
            Err(_) => halt(),
        }
    }
}

type Loop = FlightLoop<Bctt, KeptDuty, ReplayedState, ReplayedBattery, PaperTrajectory, 4>;

struct NoDelay;
impl embedded_hal::delay::DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

pub fn run() -> ! {
    let mut port = port::open();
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
        port.send(&out[..n]);
    }
    loop {
        let Some(msg) = deframer.push::<ToFirmware>(port.recv()) else {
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
            port.send(&out[..n]);
        }
    }
}

//! The serial links: the pilot's receiver on USART2 (CRSF at 420 000 baud, RX on PA3, the RX2
//! pad) and the motion-capture and telemetry link on USART1 (MAVLink 2 at 921 600 baud, TX PA9
//! and RX PA10, the TX1 and RX1 pads). Each received byte is taken by the USART's interrupt into
//! a ring (`heapless::spsc`), which the loop drains once a period; telemetry bytes go into a
//! ring that USART1's transmit interrupt empties, so that no period waits on a UART.
//!
//! At 420 000 baud a period brings at most 42 bytes of CRSF, at 921 600 baud 92 of MAVLink: the
//! rings hold [`RING`] bytes, several periods' worth. A byte that finds its ring full is dropped
//! (and the frame it belonged to fails its CRC).

use core::cell::RefCell;
use cortex_m::interrupt::{free, Mutex};
use heapless::spsc::{Consumer, Producer, Queue};
use stm32f4xx_hal::pac::{self, interrupt};

/// Bytes a ring holds.
pub const RING: usize = 512;

type Ring = Queue<u8, RING>;

/// The interrupt's ends of the rings: USART2's receive, USART1's receive and transmit.
static RX2: Mutex<RefCell<Option<Producer<'static, u8>>>> = Mutex::new(RefCell::new(None));
static RX1: Mutex<RefCell<Option<Producer<'static, u8>>>> = Mutex::new(RefCell::new(None));
static TX1: Mutex<RefCell<Option<Consumer<'static, u8>>>> = Mutex::new(RefCell::new(None));

/// The loop's ends of the rings.
pub struct Links {
    rx2: Consumer<'static, u8>,
    rx1: Consumer<'static, u8>,
    tx1: Producer<'static, u8>,
}

/// The byte links: the receiver's, the MAVLink's, and the telemetry out.
pub trait Io {
    /// The receiver's bytes since the last call, into `buf`; how many.
    fn receiver(&mut self, buf: &mut [u8]) -> usize;
    /// The MAVLink bytes since the last call, into `buf`; how many.
    fn mavlink(&mut self, buf: &mut [u8]) -> usize;
    /// Telemetry out.
    fn send(&mut self, bytes: &[u8]);
    /// In QEMU only: the ESC replies QEMU cannot give (it models no DMA).
    fn replies(&mut self, _telemetry: &mut drivers::dshot::EscTelemetry) {}
}

/// `CR1` bits: the receive and the transmit-empty interrupts (RM0090, 30.6.4).
const RXNEIE: u16 = 1 << 5;
const TXEIE: u16 = 1 << 7;

fn usart(which: u8) -> &'static pac::usart1::RegisterBlock {
    // SAFETY: shared references to USART1's and USART2's registers, always mapped. The HAL set
    // them up before [`Links::start`]; afterwards only this module touches them: the interrupts
    // read SR and DR, the loop sets CR1's interrupt enables in a critical section.
    unsafe {
        if which == 1 {
            &*pac::USART1::ptr()
        } else {
            &*pac::USART2::ptr()
        }
    }
}

impl Links {
    /// The rings made (once: `None` after), the receive interrupts of both USARTs on.
    pub fn start() -> Option<Self> {
        let rx2: &'static mut Ring = cortex_m::singleton!(: Ring = Queue::new())?;
        let rx1: &'static mut Ring = cortex_m::singleton!(: Ring = Queue::new())?;
        let tx1: &'static mut Ring = cortex_m::singleton!(: Ring = Queue::new())?;
        let (p2, c2) = rx2.split();
        let (p1, c1) = rx1.split();
        let (pt, ct) = tx1.split();
        free(|cs| {
            RX2.borrow(cs).replace(Some(p2));
            RX1.borrow(cs).replace(Some(p1));
            TX1.borrow(cs).replace(Some(ct));
            for u in [1, 2] {
                usart(u)
                    .cr1()
                    .modify(|r, w| unsafe { w.bits(r.bits() | RXNEIE) });
            }
        });
        // SAFETY: the handlers below only move bytes between the USARTs and the rings, whose
        // producers and consumer they own behind the critical-section mutexes.
        unsafe {
            cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USART1);
            cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USART2);
        }
        Some(Self {
            rx2: c2,
            rx1: c1,
            tx1: pt,
        })
    }
}

impl Io for Links {
    /// The receiver's bytes since the last call, into `buf`; how many.
    fn receiver(&mut self, buf: &mut [u8]) -> usize {
        drain(&mut self.rx2, buf)
    }

    /// The MAVLink bytes since the last call, into `buf`; how many.
    fn mavlink(&mut self, buf: &mut [u8]) -> usize {
        drain(&mut self.rx1, buf)
    }

    /// Queue `bytes` for USART1 (what does not fit is dropped), and start its transmission.
    fn send(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if self.tx1.enqueue(b).is_err() {
                break;
            }
        }
        free(|_| {
            usart(1)
                .cr1()
                .modify(|r, w| unsafe { w.bits(r.bits() | TXEIE) })
        });
    }
}

fn drain(c: &mut Consumer<'static, u8>, buf: &mut [u8]) -> usize {
    let mut n = 0;
    while n < buf.len() {
        match c.dequeue() {
            Some(b) => {
                buf[n] = b;
                n += 1;
            }
            None => break,
        }
    }
    n
}

/// Every byte waiting in `which`'s DR into its ring (reading SR then DR also clears an
/// overrun).
fn receive(which: u8, ring: &Mutex<RefCell<Option<Producer<'static, u8>>>>) {
    let u = usart(which);
    while u.sr().read().rxne().bit_is_set() {
        let b = u.dr().read().dr().bits() as u8;
        free(|cs| {
            if let Some(p) = ring.borrow(cs).borrow_mut().as_mut() {
                let _ = p.enqueue(b);
            }
        });
    }
}

#[interrupt]
fn USART2() {
    receive(2, &RX2);
}

#[interrupt]
fn USART1() {
    receive(1, &RX1);
    let u = usart(1);
    if u.sr().read().txe().bit_is_set() {
        let next = free(|cs| {
            TX1.borrow(cs)
                .borrow_mut()
                .as_mut()
                .and_then(|c| c.dequeue())
        });
        match next {
            Some(b) => {
                u.dr().write(|w| w.dr().set(u16::from(b)));
            }
            None => {
                u.cr1().modify(|r, w| unsafe { w.bits(r.bits() & !TXEIE) });
            }
        }
    }
}

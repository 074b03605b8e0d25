//! Bidirectional DShot600 on PC6-PC9, bit-banged by DMA as Betaflight does it on the F4
//! (`drivers/dshot_bitbang.c`): TIM8's update events pace DMA2 stream 1 (channel 7, TIM8_UP;
//! RM0090 table 43), which writes the frame's BSRR words to GPIOC and then samples GPIOC's IDR
//! for the four replies. The four motors share the port, so one stream carries all four. The
//! words and the reply decoding are `drivers::bitbang`, tested on the host.
//!
//! One exchange a period ([`Port::exchange`]):
//! 1. the replies captured in the period before are decoded into the [`EscTelemetry`];
//! 2. the four throttles (the flight loop's channels, [`Port::channels`]) become bidirectional
//!    frames (the telemetry bit clear: it asks for the ESC's serial telemetry, which the eRPM
//!    reply does not need), then the [`FRAME_WORDS`] words; the stream writes one per update at
//!    [`SLOT_HZ`] (27.1 us), the CPU waiting on it;
//! 3. the pins turn to inputs with their pull-ups, and the stream samples IDR at
//!    [`SAMPLE_HZ`] into [`CAPTURE_SAMPLES`] half-words (88 us: the ESC answers about 30 us
//!    after the frame, for 28 us), while the loop goes on.
//!
//! Nothing waits without a bound: a stream that does not finish in [`WAIT_POLLS`] polls is
//! counted ([`Port::stalls`]) and the exchange given up (QEMU models neither TIM8 nor DMA2,
//! and every exchange there stalls).

use crate::config::{MOTOR_PINS, SYSCLK_HZ};
use core::sync::atomic::{compiler_fence, AtomicU16, Ordering};
use drivers::bitbang::{self, FRAME_WORDS};
use drivers::dshot::{self, Channel, EscTelemetry, Throttle};
use stm32f4xx_hal::pac;

/// Timer slots a second for the frame: 3 per bit of DShot600. TIM8 runs at the system clock
/// (APB2 x 2 = 168 MHz), so the period is 93 counts: 1.806 MHz, bits of 1.661 us (0.4 % short
/// of 1.667, well within what ESCs take).
pub const SLOT_HZ: u32 = 3 * 600_000;
/// Samples a second for the reply: 3 per bit of its 750 kbit/s (74 counts, 2.27 MHz).
pub const SAMPLE_HZ: u32 = 3 * 750_000;
/// Reply samples kept: 200, 88 us at [`SAMPLE_HZ`].
pub const CAPTURE_SAMPLES: usize = 200;
/// Polls of a stream's completion before it is given up: about 60 us at 168 MHz, twice the
/// frame's 27 us.
pub const WAIT_POLLS: u32 = 2_000;

/// GPIOC's registers: input data and bit set/reset (RM0090, 8.4).
const IDR: u32 = 0x10;
const BSRR: u32 = 0x18;

/// The timer's reload for `hz` update events a second.
const fn reload(hz: u32) -> u16 {
    ((SYSCLK_HZ + hz / 2) / hz - 1) as u16
}

/// The port: TIM8, DMA2 stream 1, the frame and capture buffers, the four throttles.
pub struct Port {
    tim: pac::TIM8,
    dma: pac::DMA2,
    out: &'static mut [u32; FRAME_WORDS],
    capture: &'static mut [u16; CAPTURE_SAMPLES],
    throttles: &'static [AtomicU16; 4],
    capturing: bool,
    stalls: u32,
    frames: [u16; 4],
}

/// The four throttles the channels write and the port sends.
static THROTTLES: [AtomicU16; 4] = [const { AtomicU16::new(0) }; 4];

impl Port {
    /// The port on PC6-PC9 (the pins taken from the HAL, so that nothing else drives them),
    /// its clocks on, the lines idle high; `None` when called twice (the buffers are
    /// singletons).
    pub fn new(
        tim: pac::TIM8,
        dma: pac::DMA2,
        rcc: &mut stm32f4xx_hal::rcc::Rcc,
        _pins: (
            stm32f4xx_hal::gpio::PC6,
            stm32f4xx_hal::gpio::PC7,
            stm32f4xx_hal::gpio::PC8,
            stm32f4xx_hal::gpio::PC9,
        ),
    ) -> Option<Self> {
        use stm32f4xx_hal::rcc::Enable;
        pac::TIM8::enable(rcc);
        pac::DMA2::enable(rcc);
        let out = cortex_m::singleton!(: [u32; FRAME_WORDS] = [0; FRAME_WORDS])?;
        let capture = cortex_m::singleton!(: [u16; CAPTURE_SAMPLES] = [0; CAPTURE_SAMPLES])?;
        let gpioc = gpioc();
        // Idle high, then outputs at high speed with pull-ups (the reply's idle level when the
        // pins are inputs).
        gpioc.bsrr().write(|w| unsafe { w.bits(pin_mask()) });
        gpioc
            .ospeedr()
            .modify(|r, w| unsafe { w.bits(r.bits() | pairs(0b11)) });
        gpioc
            .pupdr()
            .modify(|r, w| unsafe { w.bits(r.bits() & !pairs(0b11) | pairs(0b01)) });
        set_outputs(true);
        tim.psc().write(|w| w.psc().set(0));
        tim.dier().write(|w| w.ude().enabled());
        Some(Self {
            tim,
            dma,
            out,
            capture,
            throttles: &THROTTLES,
            capturing: false,
            stalls: 0,
            frames: [0; 4],
        })
    }

    /// The flight loop's four ESC channels.
    pub fn channels(&self) -> [Channel<'static>; 4] {
        let t: &'static [AtomicU16; 4] = self.throttles;
        [0, 1, 2, 3].map(|i| Channel::new(&t[i]))
    }

    /// Exchanges given up on a stream that did not finish.
    pub fn stalls(&self) -> u32 {
        self.stalls
    }

    /// The frames of the last exchange, motor by motor.
    #[cfg(feature = "qemu-boot")]
    pub fn frames(&self) -> [u16; 4] {
        self.frames
    }

    /// One period's exchange: last period's replies decoded into `telemetry`, this period's
    /// frames sent, the capture of their replies started.
    pub fn exchange(&mut self, telemetry: &mut EscTelemetry) {
        self.collect(telemetry);
        self.send();
    }

    /// The four throttles' frames sent (the CPU waits the frame's 27 us), and the capture of
    /// their replies started.
    pub fn send(&mut self) {
        self.frames = core::array::from_fn(|i| {
            let t = Throttle::new(self.throttles[i].load(Ordering::Relaxed));
            dshot::frame(t.unwrap_or(Throttle::STOP), false, true)
        });
        bitbang::frame_words(&self.frames, &MOTOR_PINS, self.out);
        set_outputs(true);
        let bsrr = pac::GPIOC::ptr() as u32 + BSRR;
        self.start(bsrr, self.out.as_ptr() as u32, FRAME_WORDS as u16, true);
        self.start_timer(reload(SLOT_HZ));
        let sent = self.wait();
        self.stop_timer();
        if !sent {
            self.stalls = self.stalls.saturating_add(1);
            return;
        }
        set_outputs(false);
        let idr = pac::GPIOC::ptr() as u32 + IDR;
        self.start(
            idr,
            self.capture.as_ptr() as u32,
            CAPTURE_SAMPLES as u16,
            false,
        );
        self.start_timer(reload(SAMPLE_HZ));
        self.capturing = true;
    }

    /// The replies of the capture started in the last exchange, into `telemetry`: each
    /// motor's decoded reply, or a miss when the capture did not finish or the line held none.
    pub fn collect(&mut self, telemetry: &mut EscTelemetry) {
        if !core::mem::take(&mut self.capturing) {
            return;
        }
        let done = self.complete();
        self.stop_timer();
        self.disable();
        compiler_fence(Ordering::SeqCst);
        let raws = if done {
            bitbang::replies(&self.capture[..], &MOTOR_PINS)
        } else {
            [None; 4]
        };
        for (m, raw) in raws.into_iter().enumerate() {
            telemetry.receive(m, raw);
        }
    }

    /// Stream 1 from scratch: disabled, its flags cleared, `peripheral` and `memory` with
    /// `n` transfers, channel 7, words to BSRR (`to_port`) or half-words from IDR, then on.
    fn start(&mut self, peripheral: u32, memory: u32, n: u16, to_port: bool) {
        self.disable();
        self.clear_flags();
        let st = self.dma.st(1);
        st.par().write(|w| unsafe { w.pa().bits(peripheral) });
        st.m0ar().write(|w| unsafe { w.m0a().bits(memory) });
        st.ndtr().write(|w| w.ndt().set(n));
        // The buffer is written before the stream reads it.
        compiler_fence(Ordering::SeqCst);
        cortex_m::asm::dsb();
        st.cr().write(|w| {
            w.chsel().set(7).minc().incremented();
            if to_port {
                w.dir()
                    .memory_to_peripheral()
                    .msize()
                    .bits32()
                    .psize()
                    .bits32()
            } else {
                w.dir()
                    .peripheral_to_memory()
                    .msize()
                    .bits16()
                    .psize()
                    .bits16()
            };
            w.en().enabled()
        });
    }

    fn start_timer(&mut self, arr: u16) {
        self.tim.arr().write(|w| w.arr().set(arr));
        self.tim.cnt().reset();
        self.tim.cr1().write(|w| w.cen().enabled());
    }

    fn stop_timer(&mut self) {
        self.tim.cr1().write(|w| w.cen().disabled());
    }

    fn complete(&self) -> bool {
        self.dma.lisr().read().tcif1().is_complete()
    }

    /// Poll the stream's completion, at most [`WAIT_POLLS`] times.
    fn wait(&self) -> bool {
        (0..WAIT_POLLS).any(|_| self.complete())
    }

    fn clear_flags(&mut self) {
        self.dma.lifcr().write(|w| {
            w.ctcif1().set_bit();
            w.chtif1().set_bit();
            w.cteif1().set_bit();
            w.cdmeif1().set_bit();
            w.cfeif1().set_bit()
        });
    }

    /// The stream off, waiting (bounded) until it says so.
    fn disable(&mut self) {
        let st = self.dma.st(1);
        st.cr().modify(|_, w| w.en().disabled());
        let _ = (0..WAIT_POLLS).any(|_| st.cr().read().en().is_disabled());
    }
}

/// GPIOC's register block.
fn gpioc() -> &'static pac::gpioi::RegisterBlock {
    // SAFETY: a shared reference to GPIOC's registers, always mapped. Only this module touches
    // the MODER, OSPEEDR and PUPDR bits of PC6-PC9 (the pins are taken from the HAL); the
    // read-modify-writes of those registers run in the main loop only, with no interrupt that
    // writes GPIOC, so no other write can fall between the read and the write.
    unsafe { &*pac::GPIOC::ptr() }
}

/// The BSRR set bits of the four motor pins.
fn pin_mask() -> u32 {
    MOTOR_PINS.iter().fold(0, |m, &p| m | 1 << p)
}

/// `bits` in each motor pin's two-bit field (MODER, OSPEEDR, PUPDR).
fn pairs(bits: u32) -> u32 {
    MOTOR_PINS.iter().fold(0, |m, &p| m | bits << (2 * p))
}

/// PC6-PC9 as push-pull outputs (`true`) or inputs (`false`, their pull-ups on).
fn set_outputs(out: bool) {
    let mode = if out { pairs(0b01) } else { 0 };
    gpioc()
        .moder()
        .modify(|r, w| unsafe { w.bits(r.bits() & !pairs(0b11) | mode) });
}

/// The fail-safe's stop (`failsafe.rs`): the stream and the timer off, the lines outputs held
/// at their idle high. The ESCs see no frame and stop the motors on their signal-loss timeout.
pub fn stop_all() {
    // SAFETY: the fail-safe runs last, from a panic or a hard fault; these writes stop
    // peripherals whose owner (the `Port`) will not run again.
    let (dma, tim) = unsafe { (&*pac::DMA2::ptr(), &*pac::TIM8::ptr()) };
    dma.st(1).cr().modify(|_, w| w.en().disabled());
    tim.cr1().write(|w| w.cen().disabled());
    gpioc().bsrr().write(|w| unsafe { w.bits(pin_mask()) });
    set_outputs(true);
}

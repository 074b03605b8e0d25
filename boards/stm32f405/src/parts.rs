//! What the flashed image's boot and its flight share: the bench's exported figures, the paced
//! IMU and its data-ready line, the period's clock, the busy-wait delays, and the delay that
//! keeps the ESCs fed with stop frames.

use crate::config::{RATE_HZ, SYSCLK_HZ};
use crate::dshot::Port;
use drivers::dshot::EscTelemetry;
use drivers::imu::{ImuError, SpiImu};
use firmware::sensor::{self, ImuSample};
use stm32f4xx_hal::gpio::PC3;
use stm32f4xx_hal::prelude::*;

/// What a debugger reads on the bench (exported, written every period): the gyro (rad/s) and
/// accelerometer (m/s^2) in body axes, the four motor speeds from their replies (rad/s), the
/// replies refused so far, the exchanges given up, the periods ticked, and the loop's state
/// (0 disarmed, 1 armed, 2 a fault latched, 3 no gyro).
#[repr(C)]
pub struct Bench {
    pub gyro: [f32; 3],
    pub accel: [f32; 3],
    pub motor: [f32; 4],
    pub corrupt: u32,
    pub stalls: u32,
    pub ticks: u32,
    pub state: u32,
}

#[no_mangle]
static mut BCTT_BENCH: Bench = Bench {
    gyro: [0.0; 3],
    accel: [0.0; 3],
    motor: [0.0; 4],
    corrupt: 0,
    stalls: 0,
    ticks: 0,
    state: 0,
};

pub(crate) fn publish(b: Bench) {
    // SAFETY: a volatile write of plain data to a static only this function writes, from the
    // main loop; a debugger reads it, and a torn read there mixes two periods at worst.
    unsafe { core::ptr::addr_of_mut!(BCTT_BENCH).write_volatile(b) };
}

/// The IMU, read only in a period its data-ready edge on PC3 opened.
pub(crate) struct Paced<S> {
    pub(crate) imu: SpiImu<S>,
    pub(crate) ready: bool,
    pub(crate) last: ImuSample,
}

/// Why the paced IMU gave no sample.
#[derive(Clone, Copy, Debug)]
pub(crate) enum PacedError {
    /// No data-ready edge this period.
    NotReady,
    /// The driver's error.
    Imu(ImuError),
}

impl sensor::Error for PacedError {
    fn kind(&self) -> sensor::ErrorKind {
        match self {
            Self::NotReady => sensor::ErrorKind::NotReady,
            Self::Imu(e) => e.kind(),
        }
    }

    fn sensor(&self) -> sensor::Sensor {
        sensor::Sensor::Imu
    }
}

impl<S: embedded_hal::spi::SpiDevice> firmware::Imu for Paced<S> {
    type Error = PacedError;
    fn read(&mut self) -> Result<ImuSample, PacedError> {
        if !core::mem::take(&mut self.ready) {
            return Err(PacedError::NotReady);
        }
        let s = self.imu.read().map_err(PacedError::Imu)?;
        self.last = s;
        Ok(s)
    }
}

/// The gyro's data-ready line: whether an edge came since the last call, and its clearing.
pub trait DataReady {
    /// An edge since the last call (the flag cleared).
    fn take(&mut self) -> bool;
}

/// PC3 on EXTI3, rising edge; its pending flag is polled (the interrupt is not taken).
impl DataReady for PC3 {
    fn take(&mut self) -> bool {
        let edge = self.check_interrupt();
        self.clear_interrupt_pending_bit();
        edge
    }
}

/// Busy-wait delays at the system clock.
pub(crate) struct Cycles;

impl embedded_hal::delay::DelayNs for Cycles {
    fn delay_ns(&mut self, ns: u32) {
        cortex_m::asm::delay((u64::from(ns) * u64::from(SYSCLK_HZ / 1_000_000) / 1000) as u32);
    }
}

/// The period's clock: SysTick at [`RATE_HZ`].
pub(crate) struct Period(cortex_m::peripheral::SYST);

impl Period {
    pub(crate) fn new(mut syst: cortex_m::peripheral::SYST) -> Self {
        syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
        syst.set_reload(SYSCLK_HZ / RATE_HZ - 1);
        syst.clear_current();
        syst.enable_counter();
        Self(syst)
    }

    /// Wait for the next period.
    pub(crate) fn wait(&mut self) {
        while !self.0.has_wrapped() {}
    }

    /// From now on a watchdog on the data-ready edge: it wraps one and a half periods after
    /// the last [`Period::restart`].
    pub(crate) fn watch(&mut self) {
        self.0.set_reload(SYSCLK_HZ / RATE_HZ * 3 / 2 - 1);
        self.restart();
    }

    /// Count from zero again (the count flag cleared too).
    pub(crate) fn restart(&mut self) {
        self.0.clear_current();
    }

    /// Whether it wrapped since it was last asked.
    pub(crate) fn wrapped(&mut self) -> bool {
        self.0.has_wrapped()
    }
}

/// Delays that keep the ESCs fed: stop frames every period while waiting (arming holds zero
/// throttle for 2 s on it, which is what ESCs arm on).
pub(crate) struct StopFrames<'a> {
    pub(crate) port: &'a mut Port,
    pub(crate) period: &'a mut Period,
    pub(crate) telemetry: &'a mut EscTelemetry,
}

impl embedded_hal::delay::DelayNs for StopFrames<'_> {
    fn delay_ns(&mut self, ns: u32) {
        for _ in 0..ns.div_ceil(1_000_000_000 / RATE_HZ) {
            self.period.wait();
            self.port.exchange(self.telemetry);
        }
    }
}

//! The image that is flashed: clocks, the IMU on SPI1 with its data-ready line, bidirectional
//! DShot on the four motors, the battery divider, the 1 kHz loop. What it flies, and on which
//! pins and rates, is set in `config.rs`.
//!
//! Boot: the clocks; the DShot port, sending stop frames from the first period; the IMU
//! identified by WHO_AM_I and set up at [`drivers::imu::SETUP_CLOCK_HZ`], then re-clocked for
//! its bursts. No gyro (nothing answers, or an unknown chip) is reported by name
//! (`report.rs`), and the image holds zero throttle for good: stop frames every period, never
//! armed. With a gyro, the loop arms after 2 s of stop frames and ticks on the gyro's
//! data-ready edge.
//!
//! The pose comes over the motion-capture link, which this image does not have yet: the
//! estimator runs on the gyro and the telemetry alone, and after
//! `firmware::estimated::POSE_TIMEOUT_S` the loop latches the lost pose
//! (`Fault::Sensor { sensor: Pose, .. }`) and holds zero throttle. The gyro and the telemetry can
//! be checked on the bench meanwhile (`BCTT_BENCH`, the README's bench checks).

use crate::config::{
    controller_config, estimator_config, ARM_MS, IMU_RATE, IMU_ROTATION, POLE_PAIRS, RATE_HZ,
    SYSCLK_HZ, VBAT_DIVIDER,
};
use crate::dshot::Port;
use crate::failsafe::halt;
use crate::report;
use bctt_core::reference::Hover;
use core::convert::Infallible;
use drivers::dshot::EscTelemetry;
use drivers::imu::{ImuError, SpiImu, SETUP_CLOCK_HZ};
use embedded_hal::spi::MODE_3;
use firmware::sensor::{self, BatterySensor, ImuSample, PoseFix, PoseSource};
use firmware::{Estimated, FlightLoop};
use stm32f4xx_hal::adc::config::{AdcConfig, SampleTime};
use stm32f4xx_hal::adc::Adc;
use stm32f4xx_hal::gpio::{Analog, Edge, Output, PinState, Speed, PC2, PC3, PC5};
use stm32f4xx_hal::pac;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::{Config as RccConfig, Rcc};
use stm32f4xx_hal::spi::Spi;

/// Ticks of the estimator's delayed horizon: above the pose's 10 ticks of delay.
const HORIZON: usize = 12;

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

fn publish(b: Bench) {
    // SAFETY: a volatile write of plain data to a static only this function writes, from the
    // main loop; a debugger reads it, and a torn read there mixes two periods at worst.
    unsafe { core::ptr::addr_of_mut!(BCTT_BENCH).write_volatile(b) };
}

/// SPI1 as the IMU's device: the HAL's bus and the chip select on PC2, re-clocked between the
/// set-up and the bursts (which `embedded-hal-bus`'s exclusive device cannot give back).
pub struct ImuBus {
    spi: Spi<pac::SPI1>,
    cs: PC2<Output>,
}

impl ImuBus {
    /// The same bus at the highest clock of at most `hz` that SPI1's dividers give.
    fn reclock(self, hz: u32, rcc: &mut Rcc) -> Self {
        let (spi1, pins) = self.spi.release();
        let spi = Spi::new(spi1, pins, MODE_3, spi_clock(hz, rcc).Hz(), rcc);
        Self { spi, cs: self.cs }
    }
}

/// The highest SPI1 clock of at most `hz`: APB2 over the smallest power of two from 2 to 256
/// that brings it there. The HAL rounds a requested clock to the nearest divider, which can be
/// faster than asked (1 MHz gives 84 / 64 = 1.31 MHz, above the MPU6000's set-up limit), so the
/// request is the exact quotient.
fn spi_clock(hz: u32, rcc: &Rcc) -> u32 {
    let pclk = rcc.clocks.pclk2().raw();
    let d = (1..=8).map(|k| 1u32 << k).find(|d| pclk / d <= hz);
    pclk / d.unwrap_or(256)
}

impl embedded_hal::spi::ErrorType for ImuBus {
    type Error = stm32f4xx_hal::spi::Error;
}

impl embedded_hal::spi::SpiDevice for ImuBus {
    fn transaction(
        &mut self,
        ops: &mut [embedded_hal::spi::Operation<'_, u8>],
    ) -> Result<(), Self::Error> {
        use embedded_hal::spi::{Operation, SpiBus};
        self.cs.set_low();
        let r = ops.iter_mut().try_for_each(|op| match op {
            Operation::Read(b) => SpiBus::read(&mut self.spi, b),
            Operation::Write(b) => SpiBus::write(&mut self.spi, b),
            Operation::Transfer(r, w) => SpiBus::transfer(&mut self.spi, r, w),
            Operation::TransferInPlace(b) => SpiBus::transfer_in_place(&mut self.spi, b),
            Operation::DelayNs(ns) => {
                embedded_hal::delay::DelayNs::delay_ns(&mut Cycles, *ns);
                Ok(())
            }
        });
        let f = SpiBus::flush(&mut self.spi);
        self.cs.set_high();
        r.and(f)
    }
}

/// The IMU, read only in a period its data-ready edge on PC3 opened.
struct Paced<S> {
    imu: SpiImu<S>,
    ready: bool,
    last: ImuSample,
}

/// Why the paced IMU gave no sample.
#[derive(Clone, Copy, Debug)]
enum PacedError {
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

/// The data-ready line of QEMU's memory gyro: an edge every period.
#[cfg(feature = "qemu-boot")]
struct Always;

#[cfg(feature = "qemu-boot")]
impl DataReady for Always {
    fn take(&mut self) -> bool {
        true
    }
}

/// The pose link this image does not have yet: never a fix (the estimator counts its age).
struct NoPose;

impl PoseSource for NoPose {
    type Error = sensor::ErrorKind;
    fn read(&mut self) -> Result<Option<PoseFix>, sensor::ErrorKind> {
        Err(sensor::ErrorKind::NotReady)
    }
}

/// The battery voltage through the divider on PC5.
struct Vbat {
    adc: Adc<pac::ADC1>,
    pin: PC5<Analog>,
}

impl BatterySensor for Vbat {
    type Error = Infallible;
    fn voltage(&mut self) -> Result<f32, Infallible> {
        let raw = self.adc.convert(&self.pin, SampleTime::Cycles_480);
        Ok(f32::from(raw) / 4095.0 * 3.3 * VBAT_DIVIDER)
    }
}

/// Busy-wait delays at the system clock.
struct Cycles;

impl embedded_hal::delay::DelayNs for Cycles {
    fn delay_ns(&mut self, ns: u32) {
        cortex_m::asm::delay((u64::from(ns) * u64::from(SYSCLK_HZ / 1_000_000) / 1000) as u32);
    }
}

/// The period's clock: SysTick at [`RATE_HZ`].
struct Period(cortex_m::peripheral::SYST);

impl Period {
    fn new(mut syst: cortex_m::peripheral::SYST) -> Self {
        syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
        syst.set_reload(SYSCLK_HZ / RATE_HZ - 1);
        syst.clear_current();
        syst.enable_counter();
        Self(syst)
    }

    /// Wait for the next period.
    fn wait(&mut self) {
        while !self.0.has_wrapped() {}
    }

    /// From now on a watchdog on the data-ready edge: it wraps one and a half periods after
    /// the last [`Period::restart`].
    fn watch(&mut self) {
        self.0.set_reload(SYSCLK_HZ / RATE_HZ * 3 / 2 - 1);
        self.restart();
    }

    /// Count from zero again (the count flag cleared too).
    fn restart(&mut self) {
        self.0.clear_current();
    }

    /// Whether it wrapped since it was last asked.
    fn wrapped(&mut self) -> bool {
        self.0.has_wrapped()
    }
}

/// Delays that keep the ESCs fed: stop frames every period while waiting (arming holds zero
/// throttle for 2 s on it, which is what ESCs arm on).
struct StopFrames<'a> {
    port: &'a mut Port,
    period: &'a mut Period,
    telemetry: &'a mut EscTelemetry,
}

impl embedded_hal::delay::DelayNs for StopFrames<'_> {
    fn delay_ns(&mut self, ns: u32) {
        for _ in 0..ns.div_ceil(1_000_000_000 / RATE_HZ) {
            self.period.wait();
            self.port.exchange(self.telemetry);
        }
    }
}

fn clocks() -> RccConfig {
    if cfg!(feature = "qemu-boot") {
        RccConfig::hsi()
    } else {
        RccConfig::hse(8.MHz()).sysclk(SYSCLK_HZ.Hz())
    }
}

pub fn run() -> ! {
    let (Some(dp), Some(cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        halt()
    };
    #[cfg(feature = "qemu-boot")]
    let mut cp = cp;
    #[cfg(feature = "qemu-boot")]
    report::costs(&mut cp.SYST);
    let mut rcc = dp.RCC.freeze(clocks());
    let gpioa = dp.GPIOA.split(&mut rcc);
    let gpioc = dp.GPIOC.split(&mut rcc);
    let Some(mut port) = Port::new(
        dp.TIM8,
        dp.DMA2,
        &mut rcc,
        (gpioc.pc6, gpioc.pc7, gpioc.pc8, gpioc.pc9),
    ) else {
        halt()
    };
    let mut period = Period::new(cp.SYST);
    let mut telemetry = EscTelemetry::new(POLE_PAIRS);
    let pins = (
        Some(gpioa.pa5.into_alternate::<5>().speed(Speed::VeryHigh)),
        Some(gpioa.pa6.into_alternate::<5>().speed(Speed::VeryHigh)),
        Some(gpioa.pa7.into_alternate::<5>().speed(Speed::VeryHigh)),
    );
    let setup = spi_clock(SETUP_CLOCK_HZ, &rcc);
    let bus = ImuBus {
        spi: Spi::new(dp.SPI1, pins, MODE_3, setup.Hz(), &mut rcc),
        cs: gpioc.pc2.into_push_pull_output_in_state(PinState::High),
    };
    report::boot(setup);
    let imu = match SpiImu::new(bus, &mut Cycles, IMU_RATE, IMU_ROTATION) {
        Ok(imu) => imu,
        Err(e) => {
            report::no_gyro(e);
            hold_zero(&mut port, &mut period, &mut telemetry);
            #[cfg(feature = "qemu-boot")]
            after_hold(port, period, telemetry);
            #[cfg(not(feature = "qemu-boot"))]
            halt()
        }
    };
    let data = spi_clock(imu.chip().data_clock_hz(), &rcc);
    report::gyro(imu.chip(), data);
    let imu = imu.map_bus(|b| b.reclock(data, &mut rcc));
    let mut syscfg = dp.SYSCFG.constrain(&mut rcc);
    let mut exti = dp.EXTI;
    let mut drdy: PC3 = gpioc.pc3.into_pull_down_input();
    drdy.make_interrupt_source(&mut syscfg);
    drdy.trigger_on_edge(&mut exti, Edge::Rising);
    drdy.enable_interrupt(&mut exti);
    let vbat = Vbat {
        adc: Adc::new(dp.ADC1, true, AdcConfig::default(), &mut rcc),
        pin: gpioc.pc5.into_analog(),
    };
    fly(imu, drdy, vbat, port, period, telemetry)
}

/// After the boot without a gyro, QEMU flies the same loop on a gyro in memory
/// (`report::MemoryGyro`, at rest, an edge every period) for [`report::FLIGHT_PERIODS`]: it arms on 2 s
/// of stop frames, ticks, and latches the lost pose (there is no pose link); the report gives
/// the loop's state and the stack's high-water mark.
#[cfg(feature = "qemu-boot")]
fn after_hold(port: Port, period: Period, telemetry: EscTelemetry) -> ! {
    let imu = SpiImu::new(
        report::MemoryGyro::default(),
        &mut Cycles,
        IMU_RATE,
        IMU_ROTATION,
    );
    match imu {
        Ok(imu) => fly(imu, Always, report::FixedSupply, port, period, telemetry),
        Err(_) => halt(),
    }
}

/// No gyro: stop frames every period for good, never armed (in QEMU, for
/// `report::HOLD_PERIODS` periods).
fn hold_zero(port: &mut Port, period: &mut Period, telemetry: &mut EscTelemetry) {
    let mut ticks = 0u32;
    loop {
        period.wait();
        port.exchange(telemetry);
        ticks = ticks.wrapping_add(1);
        publish(Bench {
            gyro: [0.0; 3],
            accel: [0.0; 3],
            motor: [0.0; 4],
            corrupt: telemetry.corrupt(),
            stalls: port.stalls(),
            ticks,
            state: 3,
        });
        if report::holding(ticks, port) {
            return;
        }
    }
}

/// The flight loop on the sensors, one tick per data-ready edge; a period without one is a
/// sample not ready, which the loop's sensor policy holds for 5 ms and then latches.
fn fly<S: embedded_hal::spi::SpiDevice, R: DataReady, B: BatterySensor>(
    imu: SpiImu<S>,
    mut drdy: R,
    vbat: B,
    mut port: Port,
    mut period: Period,
    mut telemetry: EscTelemetry,
) -> ! {
    let Some(config) = controller_config() else {
        halt()
    };
    let start = estimator::Start {
        position: [0.0; 3],
        velocity: [0.0; 3],
        euler: [0.0; 3],
        motor: [0.0; 4],
    };
    let Ok(est) = estimator::Estimator::<HORIZON>::new(estimator_config(), &start) else {
        halt()
    };
    let m0 = bctt_core::Measurement::at_rest([0.0; 3], 0.0, 0.0);
    let controller = bctt_core::Bctt::new(config, &m0);
    let hold = Hover {
        position: [0.0, 0.0, 1.0],
        yaw: 0.0,
    };
    let paced = Paced {
        imu,
        ready: false,
        last: ImuSample::default(),
    };
    let sensors = Estimated::new(paced, NoPose, EscTelemetry::new(POLE_PAIRS), est);
    let escs = port.channels();
    let mut fl: FlightLoop<_, _, _, _, _, 64> =
        FlightLoop::new(controller, escs, sensors, vbat, hold, config.dt());
    let mut feed = StopFrames {
        port: &mut port,
        period: &mut period,
        telemetry: &mut telemetry,
    };
    if fl.arm(&mut feed, ARM_MS).is_err() {
        hold_zero(&mut port, &mut period, &mut telemetry);
        halt()
    }
    period.watch();
    loop {
        // The data-ready edge, or one and a half periods without one.
        let mut ready = drdy.take();
        while !ready && !period.wrapped() {
            ready = drdy.take();
        }
        period.restart();
        let s = fl.sensors_mut();
        s.imu_mut().ready = ready;
        port.collect(s.telemetry_mut());
        fl.tick();
        port.send();
        let s = fl.sensors_mut();
        let (imu, tel) = (s.imu_mut().last, *s.telemetry_mut());
        publish(Bench {
            gyro: imu.gyro,
            accel: imu.accel,
            motor: firmware::MotorTelemetry::read(&mut { tel }).unwrap_or_default(),
            corrupt: tel.corrupt(),
            stalls: port.stalls(),
            ticks: fl.ticks(),
            state: match (fl.fault(), fl.is_armed()) {
                (Some(_), _) => 2,
                (None, true) => 1,
                (None, false) => 0,
            },
        });
        report::flying(&fl);
    }
}

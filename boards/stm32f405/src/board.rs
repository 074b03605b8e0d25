//! The image that is flashed: clocks, the IMU on SPI1 with its data-ready line, bidirectional
//! DShot on the four motors, the battery divider, the 1 kHz loop. What it flies, and on which
//! pins and rates, is set in `config.rs`.
//!
//! Boot: the clocks; the DShot port, sending stop frames from the first period; the IMU
//! identified by WHO_AM_I and set up at [`drivers::imu::SETUP_CLOCK_HZ`], then re-clocked for
//! its bursts. No gyro (nothing answers, or an unknown chip) is reported by name
//! (`report.rs`), and the image holds zero throttle for good: stop frames every period, never
//! armed. With a gyro, the serial links start (`links.rs`: the receiver on USART2, MAVLink on
//! USART1) and the flight runs on the gyro's data-ready edge (`flight.rs`), armed and disarmed
//! by the pilot through the arming machine. The gyro and the telemetry can be checked on the
//! bench (`BCTT_BENCH`, the README's bench checks).

use crate::config::{IMU_RATE, IMU_ROTATION, MAVLINK_BAUD, POLE_PAIRS, SYSCLK_HZ, VBAT_DIVIDER};
use crate::dshot::Port;
use crate::failsafe::halt;
#[cfg(feature = "qemu-boot")]
use crate::parts::DataReady;
use crate::parts::{publish, Bench, Cycles, Period};
use crate::report;
use core::convert::Infallible;
use drivers::dshot::EscTelemetry;
use drivers::imu::{SpiImu, SETUP_CLOCK_HZ};
use embedded_hal::spi::MODE_3;
use firmware::sensor::BatterySensor;
use stm32f4xx_hal::adc::config::{AdcConfig, SampleTime};
use stm32f4xx_hal::adc::Adc;
use stm32f4xx_hal::gpio::{Analog, Edge, Output, PinState, Speed, PC2, PC3, PC5};
use stm32f4xx_hal::pac;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::{Config as RccConfig, Rcc};
use stm32f4xx_hal::spi::Spi;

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

/// The data-ready line of QEMU's memory gyro: an edge every period.
#[cfg(feature = "qemu-boot")]
struct Always;

#[cfg(feature = "qemu-boot")]
impl DataReady for Always {
    fn take(&mut self) -> bool {
        true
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
    // The links: MAVLink on USART1 (PA9 TX, PA10 RX), the receiver on USART2 (PA3 RX; PA2 TX
    // unused). Kept for good: the interrupts of `links.rs` read them.
    let mav: Result<stm32f4xx_hal::serial::Serial<pac::USART1>, _> = dp.USART1.serial(
        (gpioa.pa9, gpioa.pa10),
        stm32f4xx_hal::serial::Config::default().baudrate(MAVLINK_BAUD.bps()),
        &mut rcc,
    );
    let crsf: Result<stm32f4xx_hal::serial::Serial<pac::USART2>, _> = dp.USART2.serial(
        (gpioa.pa2, gpioa.pa3),
        stm32f4xx_hal::serial::Config::default().baudrate(drivers::crsf::BAUD.bps()),
        &mut rcc,
    );
    let (Ok(_mav), Ok(_crsf)) = (mav, crsf) else {
        halt()
    };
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
    let Some(links) = crate::links::Links::start() else {
        halt()
    };
    crate::flight::fly(imu, drdy, vbat, port, period, telemetry, links)
}

/// After the boot without a gyro, QEMU flies the same flight on a gyro in memory
/// (`report::MemoryGyro`, at rest, an edge every period) with scripted links
/// (`report::Script`) for [`report::FLIGHT_PERIODS`]: refused, armed, killed; the report gives
/// the loop's state, the period's instruction counts and the stack's high-water mark.
#[cfg(feature = "qemu-boot")]
fn after_hold(port: Port, period: Period, telemetry: EscTelemetry) -> ! {
    let imu = SpiImu::new(
        report::MemoryGyro::default(),
        &mut Cycles,
        IMU_RATE,
        IMU_ROTATION,
    );
    match imu {
        Ok(imu) => crate::flight::fly(
            imu,
            Always,
            report::FixedSupply,
            port,
            period,
            telemetry,
            report::Script::default(),
        ),
        Err(_) => halt(),
    }
}

/// No gyro: stop frames every period for good, never armed (in QEMU, for
/// `report::HOLD_PERIODS` periods).
pub(crate) fn hold_zero(port: &mut Port, period: &mut Period, telemetry: &mut EscTelemetry) {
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

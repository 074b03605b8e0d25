//! The image that is flashed: clocks, motor outputs, battery divider, the 1 kHz loop. What it
//! flies, and on which pins and rates, is set in `config.rs`.

use crate::config::{controller_config, ARM_MS, PWM_HZ, RATE_HZ, SYSCLK_HZ, VBAT_DIVIDER};
use crate::failsafe::halt;
use bctt_core::reference::Hover;
use core::convert::Infallible;
use firmware::sensor::{self, BatterySensor, StateSource};
use firmware::FlightLoop;
use stm32f4xx_hal::adc::config::{AdcConfig, SampleTime};
use stm32f4xx_hal::adc::Adc;
use stm32f4xx_hal::gpio::{Analog, PC5};
use stm32f4xx_hal::pac;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::Config as RccConfig;

/// The state-estimate mailbox: `ready` is 1 once `words` hold a measurement (position,
/// velocity, Euler angles, body rates, propeller and motor speeds, in the order of
/// [`bctt_core::Measurement`]). No sensor driver or estimator fills it yet; a debugger can, on
/// the bench. Exported and read volatile, so the loop behind it stays in the image.
#[repr(C)]
pub struct Mailbox {
    ready: u32,
    words: [f32; 20],
}

#[no_mangle]
static mut BCTT_STATE_MAILBOX: Mailbox = Mailbox {
    ready: 0,
    words: [0.0; 20],
};

/// The state source: the mailbox, or "not ready" while it is empty.
struct MailboxState;

impl StateSource for MailboxState {
    type Error = sensor::ErrorKind;
    fn read(&mut self) -> Result<bctt_core::Measurement, sensor::ErrorKind> {
        // SAFETY: a volatile read of a plain-data static that only a debugger or a future
        // driver writes; a torn read at worst mixes two estimates, which the controller's
        // finite and domain checks still guard.
        let m = unsafe { core::ptr::addr_of!(BCTT_STATE_MAILBOX).read_volatile() };
        if m.ready != 1 {
            return Err(sensor::ErrorKind::NotReady);
        }
        let w = &m.words;
        let mut out = bctt_core::Measurement::default();
        out.position.copy_from_slice(&w[0..3]);
        out.velocity.copy_from_slice(&w[3..6]);
        out.euler.copy_from_slice(&w[6..9]);
        out.rates.copy_from_slice(&w[9..12]);
        out.prop.copy_from_slice(&w[12..16]);
        out.motor.copy_from_slice(&w[16..20]);
        Ok(out)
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

/// Busy-wait delays at the system clock (arming only).
struct Cycles;

impl embedded_hal::delay::DelayNs for Cycles {
    fn delay_ns(&mut self, ns: u32) {
        cortex_m::asm::delay((u64::from(ns) * u64::from(SYSCLK_HZ / 1_000_000) / 1000) as u32);
    }
}

pub fn run() -> ! {
    let (Some(dp), Some(cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        halt()
    };
    let mut rcc = dp
        .RCC
        .freeze(RccConfig::hse(8.MHz()).sysclk(SYSCLK_HZ.Hz()));
    let gpioc = dp.GPIOC.split(&mut rcc);
    let (_, (c1, c2, c3, c4)) = dp.TIM8.pwm_hz(PWM_HZ.Hz(), &mut rcc);
    let mut escs = [
        c1.with(gpioc.pc6).erase(),
        c2.with(gpioc.pc7).erase(),
        c3.with(gpioc.pc8).erase(),
        c4.with(gpioc.pc9).erase(),
    ];
    for e in &mut escs {
        e.set_duty(0);
        e.enable();
    }
    let vbat = Vbat {
        adc: Adc::new(dp.ADC1, true, AdcConfig::default(), &mut rcc),
        pin: gpioc.pc5.into_analog(),
    };
    let Some(config) = controller_config() else {
        halt()
    };
    let h = config.model().hover();
    let start = bctt_core::Measurement::at_rest([0.0, 0.0, 0.0], h.w, h.we);
    let controller = bctt_core::Bctt::new(config, &start);
    let hold = Hover {
        position: [0.0, 0.0, 1.0],
        yaw: 0.0,
    };
    let dt = config.dt();
    let mut fl: FlightLoop<_, _, _, _, _, 64> =
        FlightLoop::new(controller, escs, MailboxState, vbat, hold, dt);
    if fl.arm(&mut Cycles, ARM_MS).is_err() {
        halt()
    }
    let mut syst = cp.SYST;
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload(SYSCLK_HZ / RATE_HZ - 1);
    syst.clear_current();
    syst.enable_counter();
    loop {
        while !syst.has_wrapped() {}
        fl.tick();
        if syst.has_wrapped() {
            // The tick took longer than a period: count the one missed, keep the clock.
            fl.miss();
        }
    }
}

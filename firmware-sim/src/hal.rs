//! embedded-hal implementations on top of the simulation: ESC channels, sensors, battery and
//! a clock that advances simulated time instead of sleeping.

use bctt_core::Measurement;
use core::convert::Infallible;
use embedded_hal::delay::DelayNs;
use embedded_hal::pwm::{ErrorType, SetDutyCycle};

/// Full duty of a simulated ESC channel (16-bit timer).
pub const ESC_MAX_DUTY: u16 = u16::MAX;

/// One simulated ESC input: it keeps the duty cycle the firmware wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimEsc {
    /// The last duty written, out of [`ESC_MAX_DUTY`].
    pub duty: u16,
}

impl SimEsc {
    /// The nominal ESC input voltage for a supply of `supply_v`: `duty / max * supply`, V.
    pub fn nominal_voltage(&self, supply_v: f64) -> f64 {
        f64::from(self.duty) / f64::from(ESC_MAX_DUTY) * supply_v
    }
}

impl ErrorType for SimEsc {
    type Error = Infallible;
}

impl SetDutyCycle for SimEsc {
    fn max_duty_cycle(&self) -> u16 {
        ESC_MAX_DUTY
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        self.duty = duty;
        Ok(())
    }
}

/// The state sensors: the harness stores the (possibly corrupted) plant state here before
/// each tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimSensors {
    /// What the next read returns.
    pub measurement: Measurement,
}

impl firmware::StateSource for SimSensors {
    type Error = Infallible;
    fn read(&mut self) -> Result<Measurement, Infallible> {
        Ok(self.measurement)
    }
}

/// The battery voltage sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimBattery {
    /// What the next read returns, V.
    pub volts: f32,
}

impl firmware::BatterySensor for SimBattery {
    type Error = Infallible;
    fn voltage(&mut self) -> Result<f32, Infallible> {
        Ok(self.volts)
    }
}

/// A simulated clock: `DelayNs` advances it, nothing sleeps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimClock {
    /// Simulated nanoseconds since the start.
    pub now_ns: u64,
}

impl DelayNs for SimClock {
    fn delay_ns(&mut self, ns: u32) {
        self.now_ns += u64::from(ns);
    }
}

//! embedded-hal implementations on top of the simulation: ESC channels, the state or the
//! IMU, pose and telemetry sensors, battery and a clock that advances simulated time instead of sleeping.

use bctt_core::Measurement;
use core::convert::Infallible;
use embedded_hal::delay::DelayNs;
use embedded_hal::pwm::{ErrorType, SetDutyCycle};
use firmware::estimator::{ImuSample, PoseFix};
use firmware::wire::{Inbox, Samples, SupplyInbox, WireError};
use firmware::{Estimated, SensingError, StateSource};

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

impl StateSource for SimSensors {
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

/// Ticks of delayed horizon the simulated firmware's estimator keeps: a pose latency of up to
/// 11 ticks (11 ms at 1 kHz).
pub const ESTIMATOR_HORIZON: usize = 12;

/// The simulated IMU: the harness stores this tick's sample here.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimImu {
    /// What the next read returns.
    pub sample: ImuSample,
}

impl firmware::Imu for SimImu {
    type Error = Infallible;
    fn read(&mut self) -> Result<ImuSample, Infallible> {
        Ok(self.sample)
    }
}

/// The simulated pose source: a fix the harness stores is read once.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimPose {
    /// The fix the next read returns, if any.
    pub fix: Option<PoseFix>,
}

impl firmware::PoseSource for SimPose {
    type Error = Infallible;
    fn read(&mut self) -> Result<Option<PoseFix>, Infallible> {
        Ok(self.fix.take())
    }
}

/// The simulated ESC telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimTelemetry {
    /// What the next read returns, rad/s.
    pub speeds: [f32; 4],
}

impl firmware::MotorTelemetry for SimTelemetry {
    type Error = Infallible;
    fn read(&mut self) -> Result<[f32; 4], Infallible> {
        Ok(self.speeds)
    }
}

/// The simulated firmware's sensors through its estimator.
pub type SimEstimated = Estimated<SimImu, SimPose, SimTelemetry, ESTIMATOR_HORIZON>;

/// What the simulated firmware reads its state from: the truth (`--sensors ideal`) or its
/// sensors through the estimator. One type, so both fly the same loop.
#[derive(Clone, Debug)]
pub enum SimSource {
    /// The true state, as the paper assumes.
    Truth(SimSensors),
    /// An IMU, a pose fix and telemetry through the estimator.
    Estimated(Box<SimEstimated>),
}

impl StateSource for SimSource {
    type Error = SensingError;
    fn read(&mut self) -> Result<Measurement, SensingError> {
        match self {
            Self::Truth(s) => Ok(s.measurement),
            Self::Estimated(e) => e.read(),
        }
    }

    fn thrust_factor(&self) -> Option<f32> {
        match self {
            Self::Truth(_) => None,
            Self::Estimated(e) => e.thrust_factor(),
        }
    }

    fn drag_factor(&self) -> Option<f32> {
        match self {
            Self::Truth(_) => None,
            Self::Estimated(e) => e.drag_factor(),
        }
    }
}

impl Inbox for SimSource {
    fn deposit(&mut self, samples: &Samples) -> Result<(), WireError> {
        match (self, samples) {
            (Self::Truth(s), Samples::State(m)) => s.measurement = *m,
            (
                Self::Estimated(e),
                Samples::Sensors {
                    imu,
                    pose,
                    telemetry,
                },
            ) => {
                e.imu_mut().sample = *imu;
                e.pose_mut().fix = *pose;
                e.telemetry_mut().speeds = *telemetry;
            }
            _ => return Err(WireError::Samples),
        }
        Ok(())
    }
}

impl SupplyInbox for SimBattery {
    fn deposit_supply(&mut self, volts: f32) {
        self.volts = volts;
    }
}

//! The loop's inputs besides the ESCs, with bounded errors in the embedded-hal style: the
//! sensors of a flight controller ([`Imu`], [`PoseSource`], [`MotorTelemetry`]), which
//! [`crate::Estimated`] turns into a state, or any other [`StateSource`]; and the
//! [`BatterySensor`]. A driver's error type may be anything; it maps onto a small
//! [`ErrorKind`] and names its [`Sensor`], both `Copy`, so the latched [`crate::Fault`] keeps
//! them without holding the driver's error.

use bctt_core::Measurement;
use core::convert::Infallible;
pub use estimator::{ImuSample, PoseFix};

/// What kind of failure a sensor read reported.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ErrorKind {
    /// The bus (I2C, SPI, UART) reported an error.
    Bus,
    /// No answer in time.
    Timeout,
    /// No new sample yet, or the sensor is not initialized.
    NotReady,
    /// The sample failed the driver's own checks (CRC, range, saturation).
    Invalid,
    /// Anything else.
    Other,
}

/// Which input failed.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Sensor {
    /// A full-state [`StateSource`] that is not one of the sensors below.
    State,
    /// The gyro and accelerometer.
    Imu,
    /// The pose fix (motion capture, vision).
    Pose,
    /// The ESCs' motor-speed telemetry.
    Telemetry,
}

/// A latched sensor failure: which input, and what kind of failure.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SensorFault {
    /// The input.
    pub sensor: Sensor,
    /// What went wrong.
    pub kind: ErrorKind,
}

/// A sensor driver's error: anything that says which [`ErrorKind`] it is.
pub trait Error: core::fmt::Debug {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
    /// The input that failed ([`Sensor::State`] unless the error says otherwise).
    fn sensor(&self) -> Sensor {
        Sensor::State
    }
}

impl Error for Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// A source of full-state measurements (the BCTTC is full-state feedback): the truth in a
/// simulation that assumes it, an external estimator, or [`crate::Estimated`] on a flight
/// controller's own sensors.
pub trait StateSource {
    /// Why a reading failed.
    type Error: Error;
    /// The latest state estimate.
    fn read(&mut self) -> Result<Measurement, Self::Error>;

    /// The thrust factor identified with the last estimate (specific force per unit of the
    /// nominal thrust), for sources that identify it.
    fn thrust_factor(&self) -> Option<f32> {
        None
    }

    /// The drag factor identified with the last estimate (the vehicle's drag factor `k` of
    /// (13) and (15) over the nominal one), for sources that identify it.
    fn drag_factor(&self) -> Option<f32> {
        None
    }
}

/// The supply voltage the ESCs chop.
pub trait BatterySensor {
    /// Why a reading failed.
    type Error: Error;
    /// Battery voltage, V.
    fn voltage(&mut self) -> Result<f32, Self::Error>;
}

/// A gyro and accelerometer, sampled once per tick.
pub trait Imu {
    /// Why a reading failed.
    type Error: Error;
    /// This tick's sample: body rates (rad/s) and specific force (m/s^2), body axes.
    fn read(&mut self) -> Result<ImuSample, Self::Error>;
}

/// A pose fix that arrives now and then, late ([`estimator::Config::pose_delay_ticks`]).
pub trait PoseSource {
    /// Why a reading failed.
    type Error: Error;
    /// The fix that arrived since the last call, or `None` when none did.
    fn read(&mut self) -> Result<Option<PoseFix>, Self::Error>;

    /// How long before the last [`PoseSource::read`] the fix it returned was taken, s, when
    /// the source knows it (a link whose clock is synchronized with the motion-capture
    /// system's); `None` takes it as the estimator's configured latency.
    fn age_s(&self) -> Option<f32> {
        None
    }
}

/// ESC telemetry: the four motor speeds, rad/s.
pub trait MotorTelemetry {
    /// Why a reading failed.
    type Error: Error;
    /// The latest motor speeds, rad/s.
    fn read(&mut self) -> Result<[f32; 4], Self::Error>;
}

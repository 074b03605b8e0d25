//! The loop's inputs besides the ESCs: the state source and the battery sensor, with bounded
//! errors in the embedded-hal style. A driver's error type may be anything; it maps onto a
//! small [`ErrorKind`] that is `Copy`, so the latched [`crate::Fault`] keeps it without
//! holding the driver's error.

use bctt_core::Measurement;
use core::convert::Infallible;

/// What kind of failure a sensor read reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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

/// A sensor driver's error: anything that says which [`ErrorKind`] it is.
pub trait Error: core::fmt::Debug {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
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

/// A source of full-state measurements (the BCTTC is full-state feedback).
pub trait StateSource {
    /// Why a reading failed.
    type Error: Error;
    /// The latest state estimate.
    fn read(&mut self) -> Result<Measurement, Self::Error>;
}

/// The supply voltage the ESCs chop.
pub trait BatterySensor {
    /// Why a reading failed.
    type Error: Error;
    /// Battery voltage, V.
    fn voltage(&mut self) -> Result<f32, Self::Error>;
}

//! Logging macros: `defmt` when the `defmt` feature is on, nothing otherwise.
#![allow(unused_macros, unused_imports)]

#[cfg(feature = "defmt")]
macro_rules! info {
    ($($t:tt)*) => { ::defmt::info!($($t)*) };
}
#[cfg(not(feature = "defmt"))]
macro_rules! info {
    ($($t:tt)*) => {{}};
}

#[cfg(feature = "defmt")]
macro_rules! error {
    ($($t:tt)*) => { ::defmt::error!($($t)*) };
}
#[cfg(not(feature = "defmt"))]
macro_rules! error {
    ($($t:tt)*) => {{}};
}

pub(crate) use error;
pub(crate) use info;

#![doc = include_str!("../README.md")]
#![cfg_attr(not(any(test, feature = "std")), no_std)]

mod bctt;
pub mod config;
pub mod constraints;
pub mod design;
mod model;
pub mod pd;
pub mod reference;
pub mod sat;
pub mod theorem;

pub use bctt::{Bctt, Command, Measurement, Reference, Saturation, Signal, StepError, YawMode};
pub use config::{
    Config, ConfigError, ConfigErrorKind, Extraction, Gains, Options, Priority, YawYield,
};
pub use design::{design, Design, DesignError, DesignReport, DesignSpec};
pub use model::{Hover, NominalModel, RPM_3000};
pub use nalgebra;
pub use pd::{Pd, PdCommand, PdGains};
pub use reference::{PaperTrajectory, Trajectory};

#![doc = include_str!("../README.md")]
#![cfg_attr(not(any(test, feature = "std")), no_std)]

// Shared by every controller: inputs, errors, saturation helpers, configuration.
pub mod config;
pub mod constraints;
mod io;
mod law;
mod limits;
mod model;
pub mod sat;

// The BCTTC: one module per sub-controller, in cascade order, then the yaw supervisor and the
// cascade that calls them.
mod bctt;
pub mod drag;
pub mod emf;
mod euler;
mod motor;
mod position;
mod propeller;
mod rates;
mod shaper;
mod yaw;

// Around the controller: the gain design, the Theorem 1 certificate, the PD baseline, the PX4
// peer, references.
pub mod design;
pub mod pd;
pub mod px4;
pub mod reference;
pub mod theorem;

pub use bctt::{Bctt, Command, Saturation, THRUST_FACTOR_STEP};
pub use config::{
    Config, ConfigError, ConfigErrorKind, Extraction, Gains, Options, Priority, YawYield,
    YAW_DESATURATION_ONSET_S, YAW_DESATURATION_RELEASE_S,
};
pub use design::{design, Design, DesignError, DesignReport, DesignSpec};
pub use io::{Measurement, Reference, Signal, StepError};
pub use model::{Hover, NominalModel, RPM_3000};
pub use nalgebra;
pub use pd::{Pd, PdCommand, PdGains};
pub use px4::{Px4, Px4Command, Px4Error, Px4Params};
pub use reference::{
    Lissajous, PaperTrajectory, Step, Trajectory, TrajectoryError, Waypoint, Waypoints,
};
pub use yaw::YawMode;

/// What the unit tests of every stage share.
#[cfg(test)]
mod testutil {
    /// The control period of the tests, s (1 kHz).
    pub const DT: f32 = 1e-3;

    /// `a` within `rel` of `b`, relative (absolute below 1e-6).
    pub fn close(a: f32, b: f32, rel: f32) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-6)
    }

    /// A second vehicle: the consistent one at twice the mass (it hovers about sqrt(2) times
    /// as fast), for what must follow the vehicle configured.
    pub fn heavy() -> crate::NominalModel {
        let light = crate::NominalModel::consistent();
        crate::NominalModel {
            m: 2.0 * light.m,
            ..light
        }
    }
}

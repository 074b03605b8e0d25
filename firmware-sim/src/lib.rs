//! The software-in-the-loop harness of the BCTTC flight firmware.
//!
//! [`hal`] implements the embedded-hal traits the firmware is generic over (ESC channels,
//! sensors, battery, a simulated clock) on top of the plant; [`sim`] steps the real firmware
//! loop at a fixed rate against the simulated motors; [`cli`] is the `firmware-sim` command
//! line (`docs/INTERFACES.md`): flights, comparisons with the PD baseline, logs, metrics and
//! plots.

pub mod atomic;
pub mod batch;
pub mod cli;
pub mod envelope;
pub mod faults;
pub mod fileerr;
pub mod gains_file;
pub mod hal;
pub mod margin;
pub mod matrix;
pub mod metrics;
pub mod observe;
pub mod params_file;
pub mod pil;
pub mod plots;
pub mod px4_gains;
pub mod px4_tune;
pub mod rc;
pub mod report;
pub mod review;
pub mod rng;
pub mod scenario;
pub mod scoreboard;
pub mod sensors;
pub mod setpoints;
pub mod sim;
pub mod spec;
pub mod tlog;
pub mod wind;

pub use fileerr::FileError;
pub use spec::SimError;

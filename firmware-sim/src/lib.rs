//! The software-in-the-loop harness of the BCTTC flight firmware.
//!
//! [`hal`] implements the embedded-hal traits the firmware is generic over (ESC channels,
//! sensors, battery, a simulated clock) on top of the plant; [`sim`] steps the real firmware
//! loop at a fixed rate against the simulated motors; [`cli`] is the `firmware-sim` command
//! line (`docs/INTERFACES.md`): flights, comparisons with the PD baseline, logs, metrics and
//! plots.

pub mod atomic;
pub mod cli;
pub mod fileerr;
pub mod files;
pub mod flight;
pub mod rng;
pub mod show;
pub mod studies;
pub mod wire;

// The modules by their own names too, as the binaries, the benches and the tests use them.
pub use files::{gains_file, params_file, px4_gains, scenario};
pub use flight::{faults, hal, metrics, observe, rc, sensors, setpoints, sim, spec, wind};
pub use show::{plots, report, review, tlog};
pub use studies::{batch, envelope, margin, matrix, px4_tune, scoreboard};
pub use wire::pil;

pub use fileerr::FileError;
pub use spec::SimError;

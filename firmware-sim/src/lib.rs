//! The software-in-the-loop harness of the BCTTC flight firmware: plant parameter sets and
//! files, and (as the command-line tool `firmware-sim`) the reports built on them.

pub mod fileerr;
pub mod params_file;

pub use fileerr::FileError;

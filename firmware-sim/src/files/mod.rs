//! The files users write, each refused with its file, line and field when bad: scenarios
//! ([`scenario`], their trajectory tables in [`trajectory`]), plant parameters ([`params_file`]), BCTTC gains ([`gains_file`]) and PX4
//! parameters ([`px4_gains`]).

pub mod gains_file;
pub mod params_file;
pub mod px4_gains;
pub mod scenario;
pub mod trajectory;

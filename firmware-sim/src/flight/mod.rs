//! The flight itself: what a flight is ([`spec`]); the lockstep loop that flies it ([`sim`])
//! against the firmware of [`backend`], whose controller and measurements [`build`] makes, on
//! the embedded-hal implementations ([`hal`]); the sensors ([`sensors`]), the faults and the air
//! ([`faults`], [`wind`]), the references users write ([`setpoints`]) and the pilot's script
//! ([`rc`]); and what is watched and measured of each tick ([`observe`], [`metrics`]).

pub mod backend;
pub mod build;
pub mod faults;
pub mod hal;
pub mod metrics;
pub mod observe;
pub mod rc;
pub mod sensors;
pub mod setpoints;
pub mod sim;
pub mod spec;
pub mod wind;

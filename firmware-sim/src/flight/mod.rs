//! The flight itself: what a flight is ([`spec`]), the lockstep loop that flies it ([`sim`])
//! on the embedded-hal implementations ([`hal`]), the sensors ([`sensors`]), the faults and
//! the air ([`faults`], [`wind`]), the references users write ([`setpoints`]) and the pilot's
//! script ([`rc`]), and what is watched and measured of each tick ([`observe`], [`metrics`]).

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

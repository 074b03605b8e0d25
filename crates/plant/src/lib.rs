#![doc = include_str!("../README.md")]
#![cfg_attr(not(any(test, feature = "std")), no_std)]

pub mod disturbance;
pub mod esc;
mod frame;
mod model;
mod params;
pub mod sensors;
mod state;

pub use disturbance::{Disturbance, DisturbanceValue, NoDisturbance, PaperDisturbances};
pub use model::{Plant, GROUND_RATE};
pub use nalgebra;
pub use params::{
    Derived, Feasibility, Infeasible, Params, BODY_DRAG, D4_SHAPE_MAX, HUMMINGBIRD_DRAG_PER_MASS,
    MAX_REASONS, ROTOR_DRAG, RPM_3000,
};
pub use state::State;

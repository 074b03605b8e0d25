//! Many flights to one answer: seeded batches ([`batch`]), the survival matrix ([`matrix`]),
//! the disturbance margin ([`margin`]), the figure-eight envelope ([`envelope`]), every
//! controller side by side ([`scoreboard`]), and PX4's gains tuned for this vehicle
//! ([`px4_tune`]).

pub mod batch;
pub mod envelope;
pub mod margin;
pub mod matrix;
pub mod px4_tune;
pub mod scoreboard;

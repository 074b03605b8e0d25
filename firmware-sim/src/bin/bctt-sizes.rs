//! Prints the footprint figures of `scripts/cost.sh`: the controller's size, the flight loop's
//! (with the BCTTC inline, four ESC channels, the IMU, pose and telemetry sensors through the
//! estimator, and the telemetry ring buffer) and the estimator's, in bytes.

use firmware_sim::hal::{SimBattery, SimEsc, SimEstimated, ESTIMATOR_HORIZON};
use firmware_sim::sim::TELEMETRY_FRAMES;
use firmware_sim::spec::Traj;

/// The loop as a flight controller would hold it: no box, everything inline.
type Loop =
    firmware::FlightLoop<bctt_core::Bctt, SimEsc, SimEstimated, SimBattery, Traj, TELEMETRY_FRAMES>;

fn main() {
    println!(
        "bctt_size_bytes {}",
        core::mem::size_of::<bctt_core::Bctt>()
    );
    println!("firmware_size_bytes {}", core::mem::size_of::<Loop>());
    println!("px4_size_bytes {}", core::mem::size_of::<bctt_core::Px4>());
    println!(
        "estimator_size_bytes {}",
        core::mem::size_of::<estimator::Estimator<ESTIMATOR_HORIZON>>()
    );
    eprintln!(
        "(telemetry: {} frames of {} bytes; the sensors and estimator {} bytes)",
        TELEMETRY_FRAMES,
        core::mem::size_of::<firmware::Frame>(),
        core::mem::size_of::<SimEstimated>()
    );
}

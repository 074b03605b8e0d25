//! Prints the footprint figures of `scripts/cost.sh`: the controller's size and the flight
//! loop's (with the BCTTC inline, four ESC channels and the telemetry ring buffer), in bytes.

use firmware_sim::hal::{SimBattery, SimEsc, SimSensors};
use firmware_sim::sim::TELEMETRY_FRAMES;
use firmware_sim::spec::Traj;

/// The loop as a flight controller would hold it: no box, everything inline.
type Loop =
    firmware::FlightLoop<bctt_core::Bctt, SimEsc, SimSensors, SimBattery, Traj, TELEMETRY_FRAMES>;

fn main() {
    println!(
        "bctt_size_bytes {}",
        core::mem::size_of::<bctt_core::Bctt>()
    );
    println!("firmware_size_bytes {}", core::mem::size_of::<Loop>());
    println!(
        "estimator_size_bytes {}",
        core::mem::size_of::<estimator::Estimator<12>>()
    );
    eprintln!(
        "(telemetry: {} frames of {} bytes; the simulated sensors hold a {}-byte measurement)",
        TELEMETRY_FRAMES,
        core::mem::size_of::<firmware::Frame>(),
        core::mem::size_of::<bctt_core::Measurement>()
    );
}

//! Drivers between the flight loop (`crates/firmware`) and a flight controller's hardware:
//! `no_std`, no allocation, no panic on any input.
//!
//! - [`imu`]: the gyro and accelerometer over an embedded-hal 1.0 `SpiDevice`, MPU6000,
//!   ICM20602, MPU6500, ICM20689 or ICM42688P by WHO_AM_I, as the firmware's
//!   [`firmware::Imu`] in SI units and body axes.
//! - [`dshot`]: DShot600 frames for the ESCs (through the `dshot-frame` crate, in the
//!   bidirectional mode's complemented checksum), the ESCs' eRPM replies decoded from their
//!   GCR and NRZI line code (written here: `dshot-frame`'s reply type checks the
//!   non-complemented checksum and decodes no GCR), eRPM to motor speed, and the armature
//!   voltage the controller commands as a DShot throttle value on the measured battery
//!   voltage, the ESC model (18)-(19) of the paper.
//! - [`dshot::EscTelemetry`]: the four decoded speeds as the firmware's
//!   [`firmware::MotorTelemetry`], with corrupt replies counted and refused and a motor that
//!   stops answering latched as a fault.
//! - [`bitbang`]: bidirectional DShot on one GPIO port, as Betaflight bit-bangs it on the F4:
//!   the frame's set/reset words and the four replies read from the sampled port.
//! - [`crsf`]: the pilot's receiver (CRSF, ExpressLRS): frames from the UART's bytes, the
//!   channels, the link statistics, the link's loss after 150 ms.
//! - [`mocap`]: the motion-capture pose over MAVLink (`ATT_POS_MOCAP`,
//!   `VISION_POSITION_ESTIMATE`), NED to the controller's frame, as the firmware's
//!   [`firmware::PoseSource`], stale after a timeout.
//! - [`telemetry`]: MAVLink telemetry out (HEARTBEAT, SYS_STATUS, ATTITUDE,
//!   LOCAL_POSITION_NED, STATUSTEXT) at rates a 57 600 baud link carries.
#![cfg_attr(not(test), no_std)]

pub mod bitbang;
pub mod crsf;
pub mod dshot;
pub mod imu;
pub mod mocap;
pub mod telemetry;

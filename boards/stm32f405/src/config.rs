//! The flashed image's configuration, in one place: the board's pins and rates, and the vehicle
//! the controller is designed for. These are the user's to set before flashing.
//!
//! The vehicle is the one figure that must change for a vehicle of your own: as shipped it is
//! the consistent model of the paper's vehicle (`NominalModel::consistent`), the one the
//! harness simulates. Measure yours (mass, inertia, thrust and drag factors, motor constants;
//! the fields of `bctt_core::NominalModel`, which `firmware-sim params --json` lists for the
//! simulated one), write them in [`vehicle`], and check the design in the harness first
//! (`firmware-sim params FILE`, `firmware-sim gains`). The identifications' floors and every
//! level of Proposition 1 follow the model configured here.

use bctt_core::{design, Config, DesignSpec, NominalModel};
use drivers::imu::{OutputRate, Rotation};

/// System clock, Hz: 168 MHz from the 8 MHz crystal of the Matek F405-STD. In QEMU
/// (`qemu-boot`), which models no RCC and so no PLL, the 16 MHz internal oscillator.
#[cfg(not(feature = "qemu-boot"))]
pub const SYSCLK_HZ: u32 = 168_000_000;
/// System clock, Hz: the 16 MHz internal oscillator (QEMU models no PLL).
#[cfg(feature = "qemu-boot")]
pub const SYSCLK_HZ: u32 = 16_000_000;
/// Control rate, Hz: the IMU's output rate, whose data-ready edge on PC3 starts each tick.
pub const RATE_HZ: u32 = 1000;
/// The IMU's output rate, [`RATE_HZ`].
pub const IMU_RATE: OutputRate = OutputRate::Khz1;
/// How the gyro is mounted: the F405-STD's ICM20602 is turned 180 deg about z (Betaflight's
/// `CW180_DEG`).
pub const IMU_ROTATION: Rotation = Rotation::Cw180;
/// The motors M1-M4: PC6, PC7, PC8, PC9, all on GPIOC (one DShot DMA stream for the four).
pub const MOTOR_PINS: [u8; 4] = [6, 7, 8, 9];
/// The MAVLink link's baud rate on USART1 (motion capture in, telemetry out): 921 600, 8N1.
pub const MAVLINK_BAUD: u32 = 921_600;
/// The motors' pole pairs, for eRPM to speed: 7 for the 14-pole (12N14) motors of most 5-inch
/// vehicles. Yours to set: count the motor's magnets and halve.
pub const POLE_PAIRS: u8 = 7;
/// The battery divider of the Matek F405-STD: 1:11 (Betaflight's `vbat_scale` 110), on PC5.
pub const VBAT_DIVIDER: f32 = 11.0;
/// Hold zero throttle this long before the first tick, ms (ESCs arm on it).
pub const ARM_MS: u32 = 2000;

/// The vehicle the controller is designed for. Yours to set (see the module's docs).
pub fn vehicle() -> NominalModel {
    NominalModel::consistent()
}

/// The design preset: `robust-id`, the harness's default, with the inner filters of a flight
/// on the estimate (`DesignSpec::for_estimate`).
pub fn design_spec() -> DesignSpec {
    DesignSpec::robust_id().for_estimate()
}

/// The estimator on this board's sensors: motion capture's defaults at [`RATE_HZ`] for
/// [`vehicle`], a pose 10 ms late, the noise figures the sensor replay flies
/// (`firmware::replay::replay_estimator_config`).
pub fn estimator_config() -> estimator::Config {
    let m = vehicle();
    let mut c = estimator::Config::mocap(
        1.0 / RATE_HZ as f32,
        m.g,
        firmware::estimated::rotor_model(&m),
    );
    c.pose_delay_ticks = 10;
    c.position_noise = 0.01;
    c.accel_noise = 0.15;
    c.attitude_noise = 0.005;
    c.gyro_noise = 0.01;
    c
}

/// The controller's configuration: [`design_spec`] designed for [`vehicle`] at [`RATE_HZ`],
/// the motor-speed ceiling lowered by the margin the telemetry's noise (1 rad/s) and step
/// (1.5 rad/s) need, as a flight on sensors in the harness; `None` when the design or the
/// configuration refuses the vehicle.
pub fn controller_config() -> Option<Config> {
    let mut model = vehicle();
    let d = design(&model, &design_spec()).ok()?;
    model.we_max -= estimator_config().motor_speed_margin(1.0, 1.5).ok()?;
    Config::try_new(model, d.gains, d.options, 1.0 / RATE_HZ as f32).ok()
}

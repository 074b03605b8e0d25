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

/// System clock, Hz: 168 MHz from the 8 MHz crystal of the Matek F405-STD.
pub const SYSCLK_HZ: u32 = 168_000_000;
/// Control rate, Hz.
pub const RATE_HZ: u32 = 1000;
/// ESC PWM frequency, Hz (TIM8 on PC6-PC9, S1-S4).
pub const PWM_HZ: u32 = 16_000;
/// The battery divider of the Matek F405-STD: 1:11 (Betaflight's `vbat_scale` 110), on PC5.
pub const VBAT_DIVIDER: f32 = 11.0;
/// Hold zero throttle this long before the first tick, ms (ESCs arm on it).
pub const ARM_MS: u32 = 2000;

/// The vehicle the controller is designed for. Yours to set (see the module's docs).
pub fn vehicle() -> NominalModel {
    NominalModel::consistent()
}

/// The design preset: `robust-id`, the harness's default.
pub fn design_spec() -> DesignSpec {
    DesignSpec::robust_id()
}

/// The controller's configuration: [`design_spec`] designed for [`vehicle`] at [`RATE_HZ`];
/// `None` when the design or the configuration refuses the vehicle.
pub fn controller_config() -> Option<Config> {
    let model = vehicle();
    let d = design(&model, &design_spec()).ok()?;
    Config::try_new(model, d.gains, d.options, 1.0 / RATE_HZ as f32).ok()
}

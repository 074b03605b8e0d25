//! A `no_std`, `no_main` host binary that runs one controller step, one PD step and one plant
//! step. It exists to fail the build if any dependency pulls in `std`.
#![no_std]
#![no_main]

use bctt_core::{Bctt, Config, Gains, Measurement, NominalModel, Options, PaperTrajectory, Pd, PdGains, Trajectory};
use core::hint::black_box;

#[link(name = "c")]
extern "C" {}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

#[no_mangle]
pub extern "C" fn main(_argc: i32, _argv: *const *const u8) -> i32 {
    let model = NominalModel::consistent();
    let Ok(config) = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3) else {
        return 3;
    };
    let hover = model.hover();
    let meas = black_box(Measurement::at_rest([1.0, 0.0, 0.0], hover.w, hover.we));
    let reference = PaperTrajectory.sample(black_box(0.5));
    let mut ctrl = Bctt::new(config, &meas);
    let mut pd = Pd::new(model, PdGains::flying());
    let Ok(cmd) = ctrl.step(&meas, &reference) else { return 4 };
    let Ok(pd_cmd) = pd.step(&meas, &reference) else { return 5 };

    let p = plant::Params::consistent();
    let sim = plant::Plant::new(p, plant::PaperDisturbances::FULL);
    let d = p.derived();
    let x = plant::State::at_rest(plant::nalgebra::Vector3::new(1.0, 0.0, 0.0), d.hover_w, d.hover_we);
    let u = [cmd.voltages[0] as f64; 4];
    let next = sim.step(0.0, &x, &u.into(), 1e-3, 2);
    let ok = cmd.voltages.iter().chain(pd_cmd.voltages.iter()).all(|v| *v >= 0.0 && *v <= 14.0)
        && next.is_finite();
    if black_box(ok) {
        0
    } else {
        1
    }
}

//! A `no_std`, `no_main` host binary that builds the flight loop the way a flight controller
//! would (the BCTTC inline, four ESC channels, the telemetry buffer), arms it, ticks it, and
//! also runs one PD step and one plant step. It exists to fail the build if any dependency
//! pulls in `std`, and its `.text` and `.bss` are the footprint figures of `scripts/cost.sh`.
#![no_std]
#![no_main]

use bctt_core::{Bctt, Config, Gains, Measurement, NominalModel, Options, PaperTrajectory, Pd, PdGains, Trajectory};
use core::convert::Infallible;
use core::hint::black_box;
use firmware::embedded_hal::delay::DelayNs;
use firmware::embedded_hal::pwm::{ErrorType, SetDutyCycle};
use firmware::{BatterySensor, FlightLoop, StateSource};

#[link(name = "c")]
extern "C" {}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// A PWM channel that keeps its duty (a timer compare register on a real board).
struct Pwm(u16);
impl ErrorType for Pwm {
    type Error = Infallible;
}
impl SetDutyCycle for Pwm {
    fn max_duty_cycle(&self) -> u16 {
        u16::MAX
    }
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        self.0 = black_box(duty);
        Ok(())
    }
}

struct Sensors(Measurement);
impl StateSource for Sensors {
    type Error = Infallible;
    fn read(&mut self) -> Result<Measurement, Infallible> {
        Ok(black_box(self.0))
    }
}

struct Battery;
impl BatterySensor for Battery {
    type Error = Infallible;
    fn voltage(&mut self) -> Result<f32, Infallible> {
        Ok(black_box(14.8))
    }
}

struct Delay;
impl DelayNs for Delay {
    fn delay_ns(&mut self, ns: u32) {
        black_box(ns);
    }
}


#[no_mangle]
pub extern "C" fn main(_argc: i32, _argv: *const *const u8) -> i32 {
    let model = NominalModel::consistent();
    let Ok(config) = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3) else {
        return 3;
    };
    let hover = model.hover();
    let meas = black_box(Measurement::at_rest([1.0, 0.0, 0.0], hover.w, hover.we));
    let ctrl = Bctt::new(config, &meas);
    let escs = [Pwm(0), Pwm(0), Pwm(0), Pwm(0)];
    let mut fl: FlightLoop<_, _, _, _, _, 64> = FlightLoop::new(ctrl, escs, Sensors(meas), Battery, PaperTrajectory, 1e-3);
    if fl.arm(&mut Delay, 500).is_err() {
        return 4;
    }
    for _ in 0..black_box(10) {
        let _ = fl.tick();
    }
    let ok_loop = fl.fault().is_none() && fl.escs().iter().all(|p| p.0 > 0);

    let mut pd = Pd::new(model, PdGains::flying());
    let Ok(pd_cmd) = pd.step(&meas, &PaperTrajectory.sample(black_box(0.5))) else { return 5 };

    let p = plant::Params::consistent();
    let sim = plant::Plant::new(p, plant::PaperDisturbances::FULL);
    let d = p.derived();
    let x = plant::State::at_rest(plant::nalgebra::Vector3::new(1.0, 0.0, 0.0), d.hover_w, d.hover_we);
    let u = [f64::from(pd_cmd.voltages[0]); 4];
    let next = sim.step(0.0, &x, &u.into(), 1e-3, 2);
    let rotor = estimator::RotorModel { n: model.n, r: model.r, eta: model.eta, k: model.k, c: model.c, ir: model.ir };
    let start = estimator::Start { position: [1.0, 0.0, 0.0], velocity: [0.0; 3], euler: [0.0; 3], motor: [hover.we; 4] };
    let Ok(mut est) = estimator::Estimator::<12>::new(estimator::Config::mocap(1e-3, model.g, rotor), &start) else {
        return 6;
    };
    let imu = estimator::ImuSample { gyro: [0.0; 3], accel: [0.0, 0.0, black_box(model.g)] };
    let pose = estimator::PoseFix { position: [1.0, 0.0, 0.0], euler: [0.0; 3] };
    let ok_est = est.step(&imu, Some(&pose), &[hover.we; 4]).is_ok_and(|e| e.position[0] > 0.99);
    let ok = ok_loop && ok_est && pd_cmd.voltages.iter().all(|v| *v >= 0.0 && *v <= 14.0) && next.is_finite();
    if black_box(ok) {
        0
    } else {
        1
    }
}

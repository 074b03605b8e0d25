//! The pieces of a flight: the controller a spec names, on the model it is built on, and the
//! firmware loop's source of measurements.

use crate::flight::hal::{
    SimBattery, SimEsc, SimImu, SimPose, SimSensors, SimSource, SimTelemetry,
};
use crate::flight::sensors::{Sensing, SensorProfile};
use crate::flight::spec::{ControllerSpec, FlightSpec, SimError, Traj};
use bctt_core::{Bctt, Config, Measurement, NominalModel, Pd, Px4, Reference};
use firmware::supervise::Guided;
use firmware::{ControlOutput, FlightController, FlightLoop};
use nalgebra::Vector4;
use plant::State;

/// Telemetry frames kept by the simulated firmware.
pub const TELEMETRY_FRAMES: usize = 64;

/// The plant state as the firmware's sensors report it (f32).
pub fn measure(x: &State) -> Measurement {
    let f3 = |v: &nalgebra::Vector3<f64>| [v[0] as f32, v[1] as f32, v[2] as f32];
    let f4 = |v: &Vector4<f64>| [v[0] as f32, v[1] as f32, v[2] as f32, v[3] as f32];
    Measurement {
        position: f3(&x.position),
        velocity: f3(&x.velocity),
        euler: f3(&x.euler),
        rates: f3(&x.rates),
        prop: f4(&x.prop),
        motor: f4(&x.motor),
    }
}

/// Either controller, for the loop.
#[derive(Clone, Debug)]
pub enum AnyController {
    /// BCTTC.
    Bctt(Box<Bctt>),
    /// PD baseline.
    Pd(Pd),
    /// PX4's cascade.
    Px4(Box<Px4>),
}

impl FlightController for AnyController {
    #[inline]
    fn set_supply(&mut self, volts: f32) -> Result<(), bctt_core::StepError> {
        match self {
            Self::Bctt(c) => c.set_supply(volts),
            Self::Pd(c) => c.set_supply(volts),
            Self::Px4(c) => FlightController::set_supply(&mut **c, volts),
        }
    }

    #[inline]
    fn set_thrust_factor(&mut self, factor: f32) -> Result<(), bctt_core::StepError> {
        match self {
            Self::Bctt(c) => FlightController::set_thrust_factor(&mut **c, factor),
            Self::Pd(c) => c.set_thrust_factor(factor),
            Self::Px4(c) => FlightController::set_thrust_factor(&mut **c, factor),
        }
    }

    #[inline]
    fn set_drag_factor(&mut self, factor: f32) -> Result<(), bctt_core::StepError> {
        match self {
            Self::Bctt(c) => FlightController::set_drag_factor(&mut **c, factor),
            Self::Pd(c) => c.set_drag_factor(factor),
            Self::Px4(c) => FlightController::set_drag_factor(&mut **c, factor),
        }
    }

    #[inline]
    fn observe(&mut self, meas: &Measurement, voltages: &[f32; 4]) {
        if let Self::Bctt(c) = self {
            FlightController::observe(&mut **c, meas, voltages);
        }
    }

    #[inline]
    fn identified_drag_factor(&self) -> Option<f32> {
        match self {
            Self::Bctt(c) => FlightController::identified_drag_factor(&**c),
            Self::Pd(_) | Self::Px4(_) => None,
        }
    }

    #[inline]
    fn identified_back_emf_factor(&self) -> Option<f32> {
        match self {
            Self::Bctt(c) => FlightController::identified_back_emf_factor(&**c),
            Self::Pd(_) | Self::Px4(_) => None,
        }
    }

    #[inline]
    fn control(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<ControlOutput, bctt_core::StepError> {
        match self {
            Self::Bctt(c) => c.control(meas, reference),
            Self::Pd(c) => c.control(meas, reference),
            Self::Px4(c) => c.control(meas, reference),
        }
    }
}

/// The simulated flight controller.
pub type SimFlightLoop =
    FlightLoop<AnyController, SimEsc, SimSource, SimBattery, Guided<Traj>, TELEMETRY_FRAMES>;

/// The model the controller of a spec is built on: the spec's nominal model, and on modelled
/// sensors a top motor speed `w_e^m` less what the estimate's motor speeds may lie from the
/// truth: [`estimator::Config::motor_speed_margin`] of the estimator [`build_source`] runs,
/// for the profile's telemetry. The speed guard of (28) holds the speed it is fed, so that on
/// an estimate it must hold it that much lower for the motors to stay below `w_e^m`;
/// Proposition 1's levels follow the lower top.
pub fn controller_model(spec: &FlightSpec) -> Result<NominalModel, SimError> {
    let mut m = spec.nominal;
    if let Sensing::Modelled { profile, .. } = &spec.sensors {
        let noise = (
            profile.telemetry_noise as f32,
            profile.telemetry_step as f32,
        );
        m.we_max -= estimator_config(spec, profile, 1.0 / spec.rate_hz)
            .motor_speed_margin(noise.0, noise.1)
            .map_err(|e| SimError::Spec(format!("sensors: {e}")))?;
    }
    Ok(m)
}

/// Build the controller of a spec, on [`controller_model`], its filters started at the
/// spec's initial state.
pub fn build_controller(spec: &FlightSpec, dt: f32) -> Result<AnyController, SimError> {
    controller_at(spec, dt, &measure(&spec.initial))
}

/// [`build_controller`], its filters started at `meas`.
pub fn controller_at(
    spec: &FlightSpec,
    dt: f32,
    meas: &Measurement,
) -> Result<AnyController, SimError> {
    let meas = *meas;
    let model = controller_model(spec)?;
    Ok(match &spec.controller {
        ControllerSpec::Bcttc { gains, options, .. } => {
            let cfg = Config::try_new(model, **gains, *options, dt).map_err(SimError::Config)?;
            AnyController::Bctt(Box::new(Bctt::new(cfg, &meas)))
        }
        ControllerSpec::Pd { gains, .. } => AnyController::Pd(Pd::new(model, *gains)),
        ControllerSpec::Px4 { params, .. } => AnyController::Px4(Box::new(
            Px4::new(model, **params, dt).map_err(|e| SimError::Spec(format!("px4: {e}")))?,
        )),
    })
}

/// The estimator `spec` flies on `profile` at ticks of `dt` s.
fn estimator_config(spec: &FlightSpec, profile: &SensorProfile, dt: f64) -> estimator::Config {
    let mut cfg = estimator::Config::mocap(
        dt as f32,
        spec.nominal.g,
        crate::flight::sensors::rotor_model(&spec.nominal),
    );
    cfg.pose_delay_ticks = profile.pose_ticks(dt).1;
    // The filter is told the profile's own figures: the pose latency and noise (position and
    // attitude), the accelerometer's white noise as its process noise and the gyro's as the
    // tilt's walk (floored so that a noiseless profile still gives a well-conditioned filter).
    cfg.position_noise = (profile.pose_position_noise as f32).max(1e-4);
    cfg.accel_noise = (profile.accel_noise as f32).max(0.01);
    cfg.attitude_noise = (profile.pose_attitude_noise as f32).max(1e-4);
    cfg.gyro_noise = profile.gyro_noise as f32;
    if spec.identify {
        cfg.thrust_per_square = spec.nominal.b / spec.nominal.m;
        cfg.drag_identification = spec.identify_drag;
    }
    cfg
}

/// The firmware's state source for `spec`: the truth, or the sensors through an estimator started
/// where the vehicle stands.
pub fn build_source(spec: &FlightSpec, dt: f64) -> Result<SimSource, SimError> {
    let profile = match &spec.sensors {
        Sensing::Ideal => {
            return Ok(SimSource::Truth(SimSensors {
                measurement: measure(&spec.initial),
            }))
        }
        Sensing::Modelled { profile, .. } => profile,
    };
    let cfg = estimator_config(spec, profile, dt);
    let m = measure(&spec.initial);
    let start = estimator::Start {
        position: m.position,
        velocity: m.velocity,
        euler: m.euler,
        motor: m.motor,
    };
    let est = estimator::Estimator::new(cfg, &start)
        .map_err(|e| SimError::Spec(format!("sensors: {e}")))?;
    Ok(SimSource::Estimated(Box::new(firmware::Estimated::new(
        SimImu::default(),
        SimPose::default(),
        SimTelemetry::default(),
        est,
    ))))
}

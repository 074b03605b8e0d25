//! The state from a flight controller's own sensors: an [`Imu`] every tick, a late
//! [`PoseSource`] now and then, [`MotorTelemetry`] every tick, through the
//! [`estimator::Estimator`]. It is a [`StateSource`] like any other, so the loop and the
//! controller do not change: the controller is fed the estimate instead of the truth.
//!
//! A read that fails, a sample the estimator refuses (non-finite, beyond full scale) and a pose
//! fix that has not come for [`POSE_TIMEOUT_S`] are [`SensingError`]s. The loop's sensor policy
//! ([`crate::FlightLoop::tick`]) holds the period on an IMU or telemetry sample not ready, or a
//! single bus error, within their limits, and latches [`crate::Fault::Sensor`] with zero
//! throttle on the rest. A pose driver that has no fix ready ([`ErrorKind::NotReady`]) has
//! simply delivered none: its staleness is counted here, against [`POSE_TIMEOUT_S`]. The gyro and the accelerometer
//! integrate only for so long before position and heading drift (about 0.5 m after 0.5 s with
//! an accelerometer bias of 0.1 m/s^2 and a tilt error of 5 mrad), which sets the timeout.

use crate::sensor::{Error, ErrorKind, Imu, MotorTelemetry, PoseSource, Sensor, StateSource};
use bctt_core::Measurement;
use estimator::{Estimate, EstimateError, Estimator, Input, PoseFix};

/// The longest the estimate may run without a pose fix, s.
pub const POSE_TIMEOUT_S: f32 = 0.5;

/// Why the estimated state could not be produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SensingError {
    /// A driver failed.
    Read {
        /// Which one.
        sensor: Sensor,
        /// How.
        kind: ErrorKind,
    },
    /// No pose fix for [`POSE_TIMEOUT_S`].
    PoseLost,
    /// The estimator refused a sample; its state is unchanged.
    Refused(EstimateError),
}

impl Error for SensingError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Read { kind, .. } => *kind,
            Self::PoseLost => ErrorKind::Timeout,
            Self::Refused(_) => ErrorKind::Invalid,
        }
    }

    fn sensor(&self) -> Sensor {
        match self {
            Self::Read { sensor, .. } => *sensor,
            Self::PoseLost => Sensor::Pose,
            Self::Refused(e) => match e.input() {
                Input::Gyro | Input::Accel => Sensor::Imu,
                Input::Pose => Sensor::Pose,
                _ => Sensor::Telemetry,
            },
        }
    }
}

fn failed<E: Error>(sensor: Sensor) -> impl Fn(E) -> SensingError {
    move |e| SensingError::Read {
        sensor,
        kind: e.kind(),
    }
}

/// The rotor constants of (14)-(16) an estimator needs, from the controller's nominal model.
pub fn rotor_model(m: &bctt_core::NominalModel) -> estimator::RotorModel {
    estimator::RotorModel {
        n: m.n,
        r: m.r,
        eta: m.eta,
        k: m.k,
        c: m.c,
        ir: m.ir,
    }
}

/// The estimate as the controller's measurement.
pub fn measurement(e: &Estimate) -> Measurement {
    Measurement {
        position: e.position,
        velocity: e.velocity,
        euler: e.euler,
        rates: e.rates,
        prop: e.prop,
        motor: e.motor,
    }
}

/// An IMU, a pose source and telemetry, estimated into a state (`D` ticks of delayed horizon).
#[derive(Clone, Debug)]
pub struct Estimated<I, P, M, const D: usize> {
    imu: I,
    pose: P,
    telemetry: M,
    estimator: Estimator<D>,
    /// Ticks since the last pose fix, and the most allowed.
    since_fix: u32,
    timeout_ticks: u32,
    /// Past the timeout, go on without the pose instead of failing.
    dead_reckoning: bool,
    /// Fixes younger than the estimator's horizon, held until it reaches them: each with the
    /// ticks it still waits.
    held: heapless::Deque<(PoseFix, u32), HELD_FIXES>,
    /// Fixes that came older than the horizon (fused at once, late), and fixes dropped for
    /// want of room to hold them.
    late: u32,
}

/// Fixes held at once: a 100 Hz pose delivers one every 10 ms, and the horizon is shorter.
pub const HELD_FIXES: usize = 4;

impl<I, P, M, const D: usize> Estimated<I, P, M, D> {
    /// The sensors and a started estimator.
    pub fn new(imu: I, pose: P, telemetry: M, estimator: Estimator<D>) -> Self {
        let dt = estimator.config().dt_s;
        Self {
            imu,
            pose,
            telemetry,
            estimator,
            since_fix: 0,
            // dt is positive and finite (the estimator checked it); the cast saturates.
            timeout_ticks: libm::roundf(POSE_TIMEOUT_S / dt) as u32,
            dead_reckoning: false,
            held: heapless::Deque::new(),
            late: 0,
        }
    }

    /// Fixes that came older than the estimator's horizon, or found no room to wait.
    pub fn late_fixes(&self) -> u32 {
        self.late
    }

    /// Past [`POSE_TIMEOUT_S`] without a fix, go on estimating on the IMU and the motors
    /// alone instead of failing with [`SensingError::PoseLost`]: for a loop under the arming
    /// machine ([`crate::supervise`]), whose pose-loss failsafe descends on that dead
    /// reckoning and reads the pose's freshness from [`Estimated::pose_fresh`].
    pub fn set_dead_reckoning(&mut self, on: bool) {
        self.dead_reckoning = on;
    }

    /// A pose fix came within [`POSE_TIMEOUT_S`].
    pub fn pose_fresh(&self) -> bool {
        self.since_fix <= self.timeout_ticks
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator<D> {
        &self.estimator
    }

    /// The estimator, to be started afresh (at arming, where the pose says the vehicle is),
    /// its pose age counted from then.
    pub fn restart(&mut self, estimator: Estimator<D>) {
        self.estimator = estimator;
        self.since_fix = 0;
        self.held.clear();
    }

    /// The IMU (a simulator feeds it between ticks).
    pub fn imu_mut(&mut self) -> &mut I {
        &mut self.imu
    }

    /// The pose source.
    pub fn pose_mut(&mut self) -> &mut P {
        &mut self.pose
    }

    /// The telemetry.
    pub fn telemetry_mut(&mut self) -> &mut M {
        &mut self.telemetry
    }
}

impl<I, P: PoseSource, M, const D: usize> Estimated<I, P, M, D> {
    /// The fix the estimator fuses this tick. The estimator's position filter runs
    /// [`estimator::Config::pose_delay_ticks`] behind (its delayed horizon, as PX4's EKF2
    /// does), and fuses a fix there as that old. A fix whose age the source knows
    /// ([`PoseSource::age_s`]) and that is younger waits the difference, so that it is fused
    /// at the instant it describes; one older is fused at once, late, and counted; one of
    /// unknown age is taken as the horizon's.
    fn due(&mut self, arrived: Option<PoseFix>) -> Option<PoseFix> {
        for (_, wait) in self.held.iter_mut() {
            *wait = wait.saturating_sub(1);
        }
        let c = self.estimator.config();
        let horizon = c.pose_delay_ticks as u32;
        let mut now = None;
        if let Some(f) = arrived {
            let age = self.pose.age_s().map(|a| libm::roundf(a / c.dt_s));
            match age {
                Some(a) if a.is_finite() && a >= 0.0 && (a as u32) < horizon => {
                    if self.held.push_back((f, horizon - a as u32)).is_err() {
                        self.late = self.late.saturating_add(1);
                    }
                }
                Some(a) if a.is_finite() && a as u32 > horizon => {
                    self.late = self.late.saturating_add(1);
                    now = Some(f);
                }
                _ => now = Some(f),
            }
        }
        // One fix a tick: the one whose wait is up, else the one that came now (which, when
        // both are due, is dropped and counted).
        match self.held.front() {
            Some((_, 0)) => {
                if now.is_some() {
                    self.late = self.late.saturating_add(1);
                }
                self.held.pop_front().map(|(f, _)| f)
            }
            _ => now,
        }
    }
}

impl<I: Imu, P: PoseSource, M: MotorTelemetry, const D: usize> StateSource
    for Estimated<I, P, M, D>
{
    type Error = SensingError;

    fn read(&mut self) -> Result<Measurement, SensingError> {
        let imu = self.imu.read().map_err(failed(Sensor::Imu))?;
        let fix = match self.pose.read() {
            Err(e) if e.kind() == ErrorKind::NotReady => None,
            other => other.map_err(failed(Sensor::Pose))?,
        };
        let tel = self.telemetry.read().map_err(failed(Sensor::Telemetry))?;
        let since = if fix.is_some() {
            0
        } else {
            self.since_fix.saturating_add(1)
        };
        if since > self.timeout_ticks && !self.dead_reckoning {
            return Err(SensingError::PoseLost);
        }
        let due = self.due(fix);
        // The estimate is read where the estimator keeps it: on the Cortex-M4F moving the
        // returned copy was a `memcpy` a tick.
        self.estimator
            .step(&imu, due.as_ref(), &tel)
            .map_err(SensingError::Refused)?;
        self.since_fix = since;
        Ok(measurement(self.estimator.last()))
    }

    fn thrust_factor(&self) -> Option<f32> {
        (self.estimator.config().thrust_per_square > 0.0)
            .then(|| self.estimator.last().thrust_factor)
    }

    fn drag_factor(&self) -> Option<f32> {
        let c = self.estimator.config();
        (c.thrust_per_square > 0.0 && c.drag_identification)
            .then(|| self.estimator.last().drag_factor)
    }
}

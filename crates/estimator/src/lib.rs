#![doc = include_str!("../README.md")]
#![cfg_attr(not(any(test, feature = "std")), no_std)]

mod attitude;
mod filter;
mod position;
mod rot;
mod rotor;
pub mod thrust;

use bctt_math::MinMax;
pub use rotor::RotorModel;

use attitude::Attitude;
use core::fmt;
use filter::LowPass;
use nalgebra::{UnitQuaternion, Vector3};
use position::Position;
use thrust::Thrust;

type V3 = Vector3<f32>;

/// The gyro's full scale, rad/s (2000 deg/s): a reading beyond it is refused.
pub const GYRO_FULL_SCALE: f32 = 34.9;
/// The accelerometer's full scale, m/s^2 (16 g).
pub const ACCEL_FULL_SCALE: f32 = 157.0;
/// The largest motor speed a telemetry reading may report, rad/s.
pub const TELEMETRY_FULL_SCALE: f32 = 10_000.0;
/// The largest position a pose fix may report, m.
pub const POSE_FULL_SCALE: f32 = 10_000.0;

/// One IMU sample, body axes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ImuSample {
    /// Body rates, rad/s.
    pub gyro: [f32; 3],
    /// Specific force, m/s^2 (`+g` on the body z axis at rest).
    pub accel: [f32; 3],
}

/// One pose fix (motion capture, vision), describing the vehicle
/// [`Config::pose_delay_ticks`] ticks before it arrives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseFix {
    /// Position, earth frame, z up, m.
    pub position: [f32; 3],
    /// Roll, pitch, yaw (ZYX), rad.
    pub euler: [f32; 3],
}

/// The estimate: the full state the controller feeds back.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Estimate {
    /// Position, m.
    pub position: [f32; 3],
    /// Velocity, earth frame, m/s.
    pub velocity: [f32; 3],
    /// Roll, pitch, yaw, rad.
    pub euler: [f32; 3],
    /// Body rates, low-passed and unbiased, rad/s.
    pub rates: [f32; 3],
    /// Propeller speeds, rad/s.
    pub prop: [f32; 4],
    /// Motor speeds, low-passed telemetry, rad/s.
    pub motor: [f32; 4],
    /// Specific force, low-passed, body axes, m/s^2 (for disturbance observers).
    pub specific_force: [f32; 3],
    /// The gyro bias learned, rad/s.
    pub gyro_bias: [f32; 3],
    /// The accelerometer bias learned, earth frame, m/s^2.
    pub accel_bias: [f32; 3],
    /// The thrust factor identified: the vehicle's specific force per unit of the nominal
    /// model's (1 when identification is off; see [`Config::thrust_per_square`]).
    pub thrust_factor: f32,
    /// The drag factor identified: the vehicle's drag factor `k` of (13) and (15) over the
    /// nominal one, on which the propeller estimate runs (1 when identification is off; see
    /// [`Config::drag_identification`]).
    pub drag_factor: f32,
}

/// Which input was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Input {
    /// [`ImuSample::gyro`].
    Gyro,
    /// [`ImuSample::accel`].
    Accel,
    /// A [`PoseFix`].
    Pose,
    /// The motor-speed telemetry.
    Telemetry,
}

/// Why a sample was refused. The estimate is left exactly as it was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum EstimateError {
    /// NaN or infinite.
    NonFinite(Input),
    /// Beyond the sensor's full scale.
    OutOfRange(Input),
}

impl EstimateError {
    /// The input that was refused.
    pub fn input(&self) -> Input {
        match self {
            Self::NonFinite(i) | Self::OutOfRange(i) => *i,
        }
    }
}

impl fmt::Display for EstimateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite(i) => write!(f, "non-finite {i:?} sample"),
            Self::OutOfRange(i) => write!(f, "{i:?} sample beyond full scale"),
        }
    }
}

impl core::error::Error for EstimateError {}

/// A refused configuration, naming the field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ConfigError {
    /// The field.
    pub field: &'static str,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "estimator configuration: `{}` is out of range",
            self.field
        )
    }
}

impl core::error::Error for ConfigError {}

/// The estimator's configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Config {
    /// The tick, s.
    pub dt_s: f32,
    /// Gravity, m/s^2.
    pub gravity: f32,
    /// Gyro low-pass cutoff, Hz (for the rates fed back; the attitude integrates the raw gyro).
    pub gyro_cutoff_hz: f32,
    /// Accelerometer low-pass cutoff, Hz (reported; the Kalman filter takes the raw samples).
    pub accel_cutoff_hz: f32,
    /// Telemetry low-pass cutoff, Hz.
    pub telemetry_cutoff_hz: f32,
    /// Mahony proportional gain on the attitude error, 1/s.
    pub kp: f32,
    /// Mahony integral gain (gyro bias), 1/s^2.
    pub ki: f32,
    /// White acceleration noise of the process model, m/s^2 per tick.
    pub accel_noise: f32,
    /// Random walk of the accelerometer bias, m/s^2 per square-root second.
    pub accel_bias_walk: f32,
    /// The accelerometer bias a flight may start with, m/s^2 (its initial uncertainty).
    pub accel_bias_initial: f32,
    /// Ticks over which each fix's step of the estimate is spread (at least 1: at once).
    pub spread_ticks: u16,
    /// Pose-fix position noise, m.
    pub position_noise: f32,
    /// Pose-fix attitude noise, rad: with the specific force, the noise of the tilt the
    /// position filter takes from each fix (`position.rs`).
    pub attitude_noise: f32,
    /// Gyro white noise per sample, rad/s: the random walk it gives the attitude's tilt error
    /// between fixes.
    pub gyro_noise: f32,
    /// Random walk of the attitude filter's tilt error beyond the gyro's noise (its bias not
    /// yet learnt), rad per square-root second.
    pub tilt_walk: f32,
    /// How many ticks old a pose fix is when it arrives.
    pub pose_delay_ticks: usize,
    /// The rotor constants of (14)-(16).
    pub rotor: RotorModel,
    /// The nominal thrust factor over the mass, `b / m` of (7), m/s^2 per (rad/s)^2: the
    /// thrust-factor identification (`thrust.rs`) runs when it is positive, and is off at 0.
    pub thrust_per_square: f32,
    /// Whether the thrust-factor identification identifies the drag factor `k` of (13) and
    /// (15) as well, from the propeller's transients (`thrust.rs`); the propeller estimate
    /// then runs on it. Ignored while [`Config::thrust_per_square`] is 0.
    pub drag_identification: bool,
}

/// Standard deviations of the low-passed telemetry's noise in
/// [`Config::motor_speed_margin`].
pub const MOTOR_SPEED_MARGIN_SIGMAS: f32 = 4.0;

impl Config {
    /// How far the motor speeds of the estimate may lie from the truth, rad/s:
    /// [`MOTOR_SPEED_MARGIN_SIGMAS`] standard deviations of telemetry noise after this
    /// configuration's telemetry low-pass, for readings with white noise of `noise` rad/s
    /// quantized to `step` rad/s (a uniform error of variance `step^2 / 12`, which the noise
    /// dithers when it is at least half a step).
    ///
    /// A speed guard of (28) fed the estimate holds the estimate, not the motor, below
    /// `w_e^m`: the motor passes it by what the estimate is off. A controller fed an estimate
    /// therefore takes `w_e^m` less this margin as its top motor speed, and every level of
    /// Proposition 1 follows from it. The mocap figures (1 rad/s, 1.5 rad/s steps) after the
    /// 150 Hz low-pass at 1 kHz give 2.44 rad/s, 0.78 % of 314.16 rad/s. An error when a
    /// figure is negative or not finite, or the cutoff is not below the Nyquist rate.
    pub fn motor_speed_margin(&self, noise: f32, step: f32) -> Result<f32, ConfigError> {
        let bad = |v: f32| !(v.is_finite() && v >= 0.0);
        if bad(noise) || bad(step) {
            return Err(ConfigError {
                field: if bad(noise) {
                    "telemetry noise"
                } else {
                    "telemetry step"
                },
            });
        }
        let lp =
            LowPass::new(1.0 / self.dt_s, self.telemetry_cutoff_hz, [0.0]).ok_or(ConfigError {
                field: "telemetry_cutoff_hz",
            })?;
        let sigma = bctt_math::sqrt(noise * noise + step * step / 12.0);
        Ok(MOTOR_SPEED_MARGIN_SIGMAS * sigma * lp.noise_gain())
    }

    /// Filters and gains for a motion-capture pose fix and a flight-controller IMU: gyro 80 Hz
    /// and accelerometer 30 Hz low-passes (Crazyflie's), telemetry 50 Hz, Mahony `kp` 3 1/s and
    /// `ki` 1 1/s^2 (the pair with the smallest worst attitude error over ten seeds of the
    /// harness's `mocap` sensor model, 1.3 mrad RMS, among 1/0.05 .. 5/2), process noise
    /// 0.5 m/s^2 (Crazyflie's), an accelerometer bias of up to 0.1 m/s^2 that walks by
    /// 0.01 m/s^2 per square-root second, position noise 0.01 m, a pose latency of 10 ms, and
    /// each fix's step spread over 10 ms (the fix interval).
    pub fn mocap(dt_s: f32, gravity: f32, rotor: RotorModel) -> Self {
        Self {
            dt_s,
            gravity,
            gyro_cutoff_hz: 40.0,
            accel_cutoff_hz: 30.0,
            telemetry_cutoff_hz: 150.0,
            kp: 3.0,
            ki: 1.0,
            accel_noise: 0.5,
            accel_bias_walk: 0.01,
            accel_bias_initial: 0.1,
            spread_ticks: libm::roundf(0.01 / dt_s).fmax(1.0) as u16,
            position_noise: 0.01,
            attitude_noise: 0.005,
            gyro_noise: 0.01,
            tilt_walk: 0.001,
            pose_delay_ticks: libm::roundf(0.01 / dt_s) as usize,
            rotor,
            thrust_per_square: 0.0,
            drag_identification: false,
        }
    }
}

/// Where the vehicle starts: position (m), velocity (m/s), attitude (rad) and motor speeds
/// (rad/s). These are taken as known to about a pose fix's noise, and the accelerometer bias
/// to [`Config::accel_bias_initial`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Start {
    /// Position, m.
    pub position: [f32; 3],
    /// Velocity, earth frame, m/s (zero on the ground).
    pub velocity: [f32; 3],
    /// Roll, pitch, yaw, rad.
    pub euler: [f32; 3],
    /// Motor speeds, rad/s.
    pub motor: [f32; 4],
}

/// The estimator, with `D` ticks of delayed horizon (the pose latency must be below `D`).
#[derive(Clone, Copy, Debug)]
pub struct Estimator<const D: usize> {
    cfg: Config,
    /// The position filter's constants, from `cfg`.
    model: position::Model,
    gyro_lp: LowPass<3>,
    accel_lp: LowPass<3>,
    motor_lp: LowPass<4>,
    att: Attitude<D>,
    pos: Position<D>,
    prop: [f32; 4],
    thrust: Option<Thrust>,
    since_fix: u32,
    last: Estimate,
}

fn check(v: &[f32], limit: f32, what: Input) -> Result<(), EstimateError> {
    // One comparison a value on the way every tick takes (a NaN fails it too); which error it
    // is only when one fails.
    if v.iter().all(|x| x.abs() <= limit) {
        return Ok(());
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(EstimateError::NonFinite(what));
    }
    if v.iter().any(|x| x.abs() > limit) {
        return Err(EstimateError::OutOfRange(what));
    }
    Ok(())
}

fn quaternion(euler: &[f32; 3]) -> UnitQuaternion<f32> {
    rot::from_euler(euler)
}

impl<const D: usize> Estimator<D> {
    /// An estimator started at `start`, at rest, on the configuration `cfg`, which is
    /// checked: every figure finite and positive (the integral gain and the delay may be zero),
    /// the cutoffs below the Nyquist rate, the delay below `D`.
    pub fn new(cfg: Config, start: &Start) -> Result<Self, ConfigError> {
        let r = &cfg.rotor;
        for (field, v) in [
            ("dt_s", cfg.dt_s),
            ("gravity", cfg.gravity),
            ("kp", cfg.kp),
            ("accel_noise", cfg.accel_noise),
            ("position_noise", cfg.position_noise),
            ("attitude_noise", cfg.attitude_noise),
            ("accel_bias_walk", cfg.accel_bias_walk),
            ("accel_bias_initial", cfg.accel_bias_initial),
            ("rotor.n", r.n),
            ("rotor.r", r.r),
            ("rotor.eta", r.eta),
            ("rotor.k", r.k),
            ("rotor.c", r.c),
            ("rotor.ir", r.ir),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError { field });
            }
        }
        for (field, v) in [
            ("ki", cfg.ki),
            ("gyro_noise", cfg.gyro_noise),
            ("tilt_walk", cfg.tilt_walk),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError { field });
            }
        }
        if !(cfg.thrust_per_square.is_finite() && cfg.thrust_per_square >= 0.0) {
            return Err(ConfigError {
                field: "thrust_per_square",
            });
        }
        if cfg.spread_ticks == 0 {
            return Err(ConfigError {
                field: "spread_ticks",
            });
        }
        if cfg.pose_delay_ticks >= D {
            return Err(ConfigError {
                field: "pose_delay_ticks",
            });
        }
        let rate = 1.0 / cfg.dt_s;
        let lp3 = |hz: f32, field, x| LowPass::new(rate, hz, x).ok_or(ConfigError { field });
        let g = [0.0, 0.0, cfg.gravity];
        let gyro_lp = lp3(cfg.gyro_cutoff_hz, "gyro_cutoff_hz", [0.0; 3])?;
        let accel_lp = lp3(cfg.accel_cutoff_hz, "accel_cutoff_hz", g)?;
        let motor_lp =
            LowPass::new(rate, cfg.telemetry_cutoff_hz, start.motor).ok_or(ConfigError {
                field: "telemetry_cutoff_hz",
            })?;
        let q = quaternion(&start.euler);
        let prop = start.motor.map(|we| cfg.rotor.steady(we));
        let thrust = match cfg.thrust_per_square > 0.0 {
            true => Some(Thrust::new(
                cfg.thrust_per_square,
                cfg.dt_s,
                cfg.gravity,
                LowPass::new(rate, cfg.accel_cutoff_hz, [0.0]).ok_or(ConfigError {
                    field: "accel_cutoff_hz",
                })?,
                &prop,
                &cfg.rotor,
                cfg.drag_identification,
            )),
            false => None,
        };
        let mut e = Self {
            cfg,
            model: Self::model(&cfg),
            gyro_lp,
            accel_lp,
            motor_lp,
            att: Attitude::new(q),
            pos: Position::new(
                start.position.into(),
                start.velocity.into(),
                cfg.position_noise,
                cfg.accel_bias_initial,
                cfg.gravity * cfg.attitude_noise,
            ),
            prop,
            thrust,
            since_fix: 0,
            last: Estimate::default(),
        };
        e.last = e.estimate(&V3::zeros(), start.motor, g);
        Ok(e)
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The last estimate.
    pub fn last(&self) -> &Estimate {
        &self.last
    }

    /// The position filter's constants of a configuration, computed once.
    fn model(c: &Config) -> position::Model {
        position::Model {
            dt: c.dt_s,
            delay: c.pose_delay_ticks,
            spread: c.spread_ticks,
            qa: c.accel_noise * c.accel_noise,
            qb: c.accel_bias_walk * c.accel_bias_walk * c.dt_s,
            // The tilt's walk per tick, as an input error at hover (|f| = g).
            qc: c.gravity
                * c.gravity
                * (c.gyro_noise * c.gyro_noise * c.dt_s * c.dt_s
                    + c.tilt_walk * c.tilt_walk * c.dt_s),
        }
    }

    #[inline(always)]
    fn estimate(&self, rates: &V3, motor: [f32; 4], specific_force: [f32; 3]) -> Estimate {
        let (p, v) = self.pos.output(&self.model);
        let q = self.att.output(self.cfg.spread_ticks);
        let [roll, pitch, yaw] = rot::euler_angles(&(q * self.tilt_fix(&q, &specific_force)));
        Estimate {
            position: p.into(),
            velocity: v.into(),
            euler: [roll, pitch, yaw],
            rates: (*rates).into(),
            prop: self.prop,
            motor,
            specific_force,
            gyro_bias: self.att.bias.into(),
            accel_bias: self.pos.bias().into(),
            thrust_factor: self.thrust.as_ref().map_or(1.0, Thrust::factor),
            drag_factor: self.thrust.as_ref().map_or(1.0, Thrust::drag_factor),
        }
    }

    /// The rotation (body axes) that takes the attitude filter's `q` to the estimate: its
    /// tilt error `delta` makes the input error `c = R (delta x f)` for the specific force `f`
    /// (body), so `delta`'s part across `f` is `f x (R^T c) / |f|^2`, turned back here. Below
    /// a quarter of gravity the tilt is not observable through the force, and nothing is
    /// turned.
    fn tilt_fix(&self, q: &UnitQuaternion<f32>, specific_force: &[f32; 3]) -> UnitQuaternion<f32> {
        let f = V3::from(*specific_force);
        let f2 = f.norm_squared();
        let floor = 0.0625 * self.cfg.gravity * self.cfg.gravity;
        if f2 < floor {
            return UnitQuaternion::identity();
        }
        let c = q.inverse_transform_vector(&self.pos.tilt(&self.model));
        // The rotation vector `v` as the normalized quaternion `(1, v/2)`, as the attitude
        // filter turns by one tick's rate: no sine or cosine on the tick. It turns by
        // `2 atan(|v|/2)` instead of `|v|`, 0.3 % short at 0.2 rad and below f32's resolution
        // at the milliradians the tilt state holds.
        let half = f.cross(&c) * (-0.5 / f2);
        rot::normalize(nalgebra::Quaternion::new(1.0, half[0], half[1], half[2]))
    }

    /// What the attitude filter's innovation `e` and turn (body axes, rad) at a fix, at the
    /// attitude `q` of the fix's time, tell the position filter of the tilt term.
    fn tilt_of(&self, q: &UnitQuaternion<f32>, e: &V3, turn: &V3, f: &V3) -> position::Tilt {
        let c = |d: &V3| {
            let v = q.transform_vector(&d.cross(f));
            nalgebra::Vector2::new(v[0], v[1])
        };
        position::Tilt {
            measured: c(&-e),
            sigma: rot::norm(f) * self.cfg.attitude_noise,
            shift: c(turn),
        }
    }

    /// One tick: an IMU sample, a pose fix when one arrived, and the motor-speed telemetry
    /// (rad/s). A refused input changes nothing.
    pub fn step(
        &mut self,
        imu: &ImuSample,
        pose: Option<&PoseFix>,
        telemetry: &[f32; 4],
    ) -> Result<Estimate, EstimateError> {
        check(&imu.gyro, GYRO_FULL_SCALE, Input::Gyro)?;
        check(&imu.accel, ACCEL_FULL_SCALE, Input::Accel)?;
        check(telemetry, TELEMETRY_FULL_SCALE, Input::Telemetry)?;
        if let Some(p) = pose {
            check(&p.position, POSE_FULL_SCALE, Input::Pose)?;
            check(&p.euler, 4.0 * core::f32::consts::PI, Input::Pose)?;
        }
        // Borrowed, not copied: on the Cortex-M4F a copy of the configuration was a `memcpy` of
        // a tenth of the tick.
        let c = &self.cfg;
        let gyro = V3::from(imu.gyro);
        let rates = V3::from(self.gyro_lp.run(imu.gyro)) - self.att.bias;
        let specific_force = self.accel_lp.run(imu.accel);
        let motor = self.motor_lp.run(*telemetry);
        self.att.propagate(&gyro, c.dt_s);
        // The specific force of this tick's instant, rotated with this tick's attitude.
        let a = self.att.q * V3::from(imu.accel) - V3::new(0.0, 0.0, c.gravity);
        let m = &self.model;
        self.pos.propagate(a, m);
        // Saturating: a source that never delivers a fix must not overflow the count (the
        // interval it gives then only grows, which the correction reads as a long gap).
        self.since_fix = self.since_fix.saturating_add(1);
        if let Some(p) = pose {
            let interval = self.since_fix as f32 * c.dt_s;
            let ago = c.pose_delay_ticks;
            let gains = (c.kp, c.ki);
            let spread = c.spread_ticks;
            let then = self.att.at(ago);
            let (e, turn) = self
                .att
                .correct(&quaternion(&p.euler), ago, gains, interval, spread);
            let tilt = self.tilt_of(&then, &e, &turn, &V3::from(specific_force));
            self.pos
                .correct(&p.position.into(), c.position_noise, &tilt, m);
            self.since_fix = 0;
        }
        match &mut self.thrust {
            Some(t) => {
                // The force of this tick against the propellers that made it.
                t.step(specific_force[2], &mut self.prop);
                t.propagate(&mut self.prop, motor, &c.rotor, c.dt_s);
            }
            None => c.rotor.step_all(&mut self.prop, motor, c.dt_s),
        }
        self.last = self.estimate(&rates, motor, specific_force);
        Ok(self.last)
    }
}

#[cfg(test)]
mod tests;

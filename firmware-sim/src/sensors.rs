//! Sensor models: what a flight controller's sensors report of the plant, seeded. Built on the
//! ideal readings of [`plant::sensors`] (specific force, rates, pose, motor speeds); the
//! `mocap` profile adds the figures of a motion-capture flight: an IMU at the control rate
//! (gyro white noise 0.01 rad/s per sample and a constant bias per flight up to 0.01 rad/s per
//! axis; accelerometer 0.15 m/s^2 and a bias up to 0.1 m/s^2: an ICM-42688-P-class part with
//! in-flight vibration raising its noise tenfold), a pose fix every 10 ms that describes the
//! vehicle 10 ms earlier (position 0.01 m, attitude 0.005 rad), and motor-speed telemetry every
//! tick quantized to 1.5 rad/s (bidirectional DShot, 100 eRPM, 14 poles) plus 1 rad/s of noise.

use crate::rng::Rng;
use bctt_core::NominalModel;
use estimator::{ImuSample, PoseFix, RotorModel};
use plant::State;

/// The rotor constants of (14)-(16) an estimator needs, from the controller's nominal model.
pub fn rotor_model(m: &NominalModel) -> RotorModel {
    RotorModel {
        n: m.n,
        r: m.r,
        eta: m.eta,
        k: m.k,
        c: m.c,
        ir: m.ir,
    }
}

/// The figures of a sensor set (standard deviations and bias bounds; zero turns one off).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorProfile {
    /// Gyro white noise per sample, rad/s.
    pub gyro_noise: f64,
    /// Largest constant gyro bias per axis, rad/s (drawn uniformly per flight).
    pub gyro_bias: f64,
    /// Accelerometer white noise per sample, m/s^2.
    pub accel_noise: f64,
    /// Largest constant accelerometer bias per axis, m/s^2.
    pub accel_bias: f64,
    /// A pose fix every this many ticks.
    pub pose_every_ticks: usize,
    /// How many ticks old a pose fix is.
    pub pose_delay_ticks: usize,
    /// Pose position noise, m.
    pub pose_position_noise: f64,
    /// Pose attitude noise, rad.
    pub pose_attitude_noise: f64,
    /// Telemetry quantization step, rad/s (0: none).
    pub telemetry_step: f64,
    /// Telemetry noise, rad/s.
    pub telemetry_noise: f64,
}

impl SensorProfile {
    /// The true state, every tick (the paper's assumption).
    pub const IDEAL: Self = Self {
        gyro_noise: 0.0,
        gyro_bias: 0.0,
        accel_noise: 0.0,
        accel_bias: 0.0,
        pose_every_ticks: 1,
        pose_delay_ticks: 0,
        pose_position_noise: 0.0,
        pose_attitude_noise: 0.0,
        telemetry_step: 0.0,
        telemetry_noise: 0.0,
    };

    /// A motion-capture flight at 1 kHz (the figures of the module's doc).
    pub const MOCAP: Self = Self {
        gyro_noise: 0.01,
        gyro_bias: 0.01,
        accel_noise: 0.15,
        accel_bias: 0.1,
        pose_every_ticks: 10,
        pose_delay_ticks: 10,
        pose_position_noise: 0.01,
        pose_attitude_noise: 0.005,
        telemetry_step: 1.5,
        telemetry_noise: 1.0,
    };
}

/// Longest pose latency the model keeps, ticks.
pub const MAX_POSE_DELAY: usize = 64;

/// A sensor set drawing its noise from its own seeded stream.
#[derive(Clone, Debug)]
pub struct SensorModel {
    profile: SensorProfile,
    rng: Rng,
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
    poses: [([f64; 3], [f64; 3]); MAX_POSE_DELAY],
    tick: usize,
}

impl SensorModel {
    /// The model of `profile`, its biases and noise drawn from `seed`.
    pub fn new(profile: SensorProfile, seed: u64) -> Self {
        let mut rng = Rng::for_flight(seed, 0x5e45);
        let bias = |b: f64, rng: &mut Rng| [0; 3].map(|_| rng.range(-b, b));
        let gyro_bias = bias(profile.gyro_bias, &mut rng);
        let accel_bias = bias(profile.accel_bias, &mut rng);
        Self {
            profile,
            rng,
            gyro_bias,
            accel_bias,
            poses: [([0.0; 3], [0.0; 3]); MAX_POSE_DELAY],
            tick: 0,
        }
    }

    fn noisy(&mut self, v: f64, sd: f64) -> f32 {
        (v + if sd > 0.0 { sd * self.rng.gauss() } else { 0.0 }) as f32
    }

    /// What the sensors report at state `x` with derivative `dx`, under gravity `g`: the IMU
    /// sample, the pose fix if one arrives this tick, and the telemetry.
    pub fn sample(
        &mut self,
        x: &State,
        dx: &State,
        g: f64,
    ) -> (ImuSample, Option<PoseFix>, [f32; 4]) {
        let p = self.profile;
        let r = plant::sensors::read(x, dx, g);
        let mut imu = ImuSample::default();
        for i in 0..3 {
            imu.gyro[i] = self.noisy(r.rates[i] + self.gyro_bias[i], p.gyro_noise);
            imu.accel[i] = self.noisy(r.specific_force[i] + self.accel_bias[i], p.accel_noise);
        }
        let d = p.pose_delay_ticks.min(MAX_POSE_DELAY - 1);
        self.poses[self.tick % MAX_POSE_DELAY] = (r.position.into(), r.euler.into());
        let pose = (self.tick % p.pose_every_ticks.max(1) == 0 && self.tick >= d).then(|| {
            let (pos, eul) = self.poses[(self.tick - d) % MAX_POSE_DELAY];
            let mut fix = PoseFix::default();
            for i in 0..3 {
                fix.position[i] = self.noisy(pos[i], p.pose_position_noise);
                fix.euler[i] = self.noisy(eul[i], p.pose_attitude_noise);
            }
            fix
        });
        let tel = core::array::from_fn(|i| {
            let w = r.motor[i];
            let q = if p.telemetry_step > 0.0 {
                (w / p.telemetry_step).round() * p.telemetry_step
            } else {
                w
            };
            self.noisy(q, p.telemetry_noise)
        });
        self.tick += 1;
        (imu, pose, tel)
    }
}

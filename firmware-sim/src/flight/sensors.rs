//! Sensor models: what a flight controller's sensors report of the plant, seeded. Built on the
//! ideal readings of [`plant::sensors`] (specific force, rates, pose, motor speeds); the
//! `mocap` profile adds the figures of a motion-capture flight: an IMU at the control rate
//! (gyro white noise 0.01 rad/s per sample and a constant bias per flight up to 0.01 rad/s per
//! axis; accelerometer 0.15 m/s^2 and a bias up to 0.1 m/s^2: an ICM-42688-P-class part with
//! in-flight vibration raising its noise tenfold), a pose fix every 10 ms that describes the
//! vehicle 10 ms earlier (position 0.01 m, attitude 0.005 rad), and motor-speed telemetry every
//! tick quantized to 1.5 rad/s (bidirectional DShot, 100 eRPM, 14 poles) plus 1 rad/s of noise.

use crate::fileerr::FileError;
use crate::rng::Rng;
use bctt_core::NominalModel;
use estimator::{ImuSample, PoseFix, RotorModel};
use plant::State;

/// The rotor constants of (14)-(16) an estimator needs, from the controller's nominal model.
pub fn rotor_model(m: &NominalModel) -> RotorModel {
    firmware::estimated::rotor_model(m)
}

/// A motor speed `w` (rad/s) as the board decodes it from the ESC's bidirectional DShot reply
/// for a motor of `pole_pairs`: the electrical period in whole microseconds, packed into the
/// reply's 12 bits, sent in its line code and decoded (`drivers::dshot`). Slower than the
/// reply can carry (a period above 511 << 7 us) is a stopped motor.
pub fn through_dshot(w: f32, pole_pairs: u8) -> f32 {
    use drivers::dshot;
    let electrical = w.abs() * f32::from(pole_pairs);
    // 2 pi 1e6 / (rad/s): microseconds per electrical revolution.
    let period = 2e6 * core::f32::consts::PI / electrical;
    let value = if period.is_finite() && period < 1e7 {
        dshot::period_value(libm::roundf(period) as u32)
    } else {
        dshot::STOPPED
    };
    let line = dshot::encode_reply(dshot::reply_word(value));
    dshot::decode_reply(line).map_or(0.0, |r| r.motor_speed(pole_pairs))
}

/// The figures of a sensor set (standard deviations and bias bounds; zero turns one off).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SensorProfile {
    /// Gyro white noise per sample, rad/s.
    pub gyro_noise: f64,
    /// Largest constant gyro bias per axis, rad/s (drawn uniformly per flight).
    pub gyro_bias: f64,
    /// Accelerometer white noise per sample, m/s^2.
    pub accel_noise: f64,
    /// Largest constant accelerometer bias per axis, m/s^2.
    pub accel_bias: f64,
    /// Time between pose fixes, s (rounded to whole ticks, at least one).
    pub pose_period_s: f64,
    /// How old a pose fix is when it arrives, s (rounded to whole ticks).
    pub pose_delay_s: f64,
    /// Pose position noise, m.
    pub pose_position_noise: f64,
    /// Pose attitude noise, rad.
    pub pose_attitude_noise: f64,
    /// Telemetry quantization step, rad/s (0: none).
    pub telemetry_step: f64,
    /// Telemetry noise, rad/s.
    pub telemetry_noise: f64,
    /// The motors' pole pairs when the telemetry goes through DShot replies (0: it does not).
    pub telemetry_dshot_pole_pairs: f64,
}

impl SensorProfile {
    /// No noise, no bias, a pose fix every tick without delay: the sensors read the truth
    /// (the flight then still goes through the estimator; `--sensors ideal` bypasses it).
    pub const EXACT: Self = Self {
        gyro_noise: 0.0,
        gyro_bias: 0.0,
        accel_noise: 0.0,
        accel_bias: 0.0,
        pose_period_s: 0.0,
        pose_delay_s: 0.0,
        pose_position_noise: 0.0,
        pose_attitude_noise: 0.0,
        telemetry_step: 0.0,
        telemetry_noise: 0.0,
        telemetry_dshot_pole_pairs: 0.0,
    };

    /// A motion-capture flight (the figures of the module's doc).
    pub const MOCAP: Self = Self {
        gyro_noise: 0.01,
        gyro_bias: 0.01,
        accel_noise: 0.15,
        accel_bias: 0.1,
        pose_period_s: 0.01,
        pose_delay_s: 0.01,
        pose_position_noise: 0.01,
        pose_attitude_noise: 0.005,
        telemetry_step: 1.5,
        telemetry_noise: 1.0,
        telemetry_dshot_pole_pairs: 0.0,
    };

    /// Every noise and bias figure times `k` (the quantization and the timing stay).
    pub fn scaled(&self, k: f64) -> Self {
        Self {
            gyro_noise: self.gyro_noise * k,
            gyro_bias: self.gyro_bias * k,
            accel_noise: self.accel_noise * k,
            accel_bias: self.accel_bias * k,
            pose_position_noise: self.pose_position_noise * k,
            pose_attitude_noise: self.pose_attitude_noise * k,
            telemetry_noise: self.telemetry_noise * k,
            ..*self
        }
    }

    /// Pose period and delay in ticks of `dt_s`.
    pub fn pose_ticks(&self, dt_s: f64) -> (usize, usize) {
        let ticks = |s: f64| (s / dt_s).round() as usize;
        (ticks(self.pose_period_s).max(1), ticks(self.pose_delay_s))
    }

    /// Every figure finite and non-negative, or the first that is not.
    pub fn check(&self) -> Result<(), &'static str> {
        for (name, v) in self.fields() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(name);
            }
        }
        let pp = self.telemetry_dshot_pole_pairs;
        if pp != pp.round() || pp > 255.0 {
            return Err("telemetry_dshot_pole_pairs");
        }
        if self.pose_period_s > 1.0 || self.pose_delay_s > 1.0 {
            return Err(if self.pose_period_s > 1.0 {
                "pose_period_s"
            } else {
                "pose_delay_s"
            });
        }
        Ok(())
    }

    /// The figures with their names, in the order of the file format.
    pub fn fields(&self) -> [(&'static str, f64); 11] {
        [
            ("gyro_noise", self.gyro_noise),
            ("gyro_bias", self.gyro_bias),
            ("accel_noise", self.accel_noise),
            ("accel_bias", self.accel_bias),
            ("pose_period_s", self.pose_period_s),
            ("pose_delay_s", self.pose_delay_s),
            ("pose_position_noise", self.pose_position_noise),
            ("pose_attitude_noise", self.pose_attitude_noise),
            ("telemetry_step", self.telemetry_step),
            ("telemetry_noise", self.telemetry_noise),
            (
                "telemetry_dshot_pole_pairs",
                self.telemetry_dshot_pole_pairs,
            ),
        ]
    }

    fn field_mut(&mut self, name: &str) -> Option<&mut f64> {
        Some(match name {
            "gyro_noise" => &mut self.gyro_noise,
            "gyro_bias" => &mut self.gyro_bias,
            "accel_noise" => &mut self.accel_noise,
            "accel_bias" => &mut self.accel_bias,
            "pose_period_s" => &mut self.pose_period_s,
            "pose_delay_s" => &mut self.pose_delay_s,
            "pose_position_noise" => &mut self.pose_position_noise,
            "pose_attitude_noise" => &mut self.pose_attitude_noise,
            "telemetry_step" => &mut self.telemetry_step,
            "telemetry_noise" => &mut self.telemetry_noise,
            "telemetry_dshot_pole_pairs" => &mut self.telemetry_dshot_pole_pairs,
            _ => return None,
        })
    }
}

/// What the firmware measures.
#[derive(Clone, Debug, PartialEq)]
pub enum Sensing {
    /// The true state, handed to the controller as it is (the paper's assumption).
    Ideal,
    /// Modelled sensors through the firmware's estimator.
    Modelled {
        /// `mocap` or the file's path.
        name: String,
        /// The figures, already scaled.
        profile: SensorProfile,
    },
}

impl Sensing {
    /// The name for reports: `ideal`, `mocap` or the file.
    pub fn name(&self) -> &str {
        match self {
            Self::Ideal => "ideal",
            Self::Modelled { name, .. } => name,
        }
    }
}

/// `--sensors ideal|mocap|FILE.toml` scaled by `--sensor-noise-scale k`. A file starts from
/// `mocap` and sets any of [`SensorProfile::fields`] (unknown keys are refused). `ideal` is
/// the truth and has no noise to scale.
pub fn resolve(spec: &str, k: f64) -> Result<Sensing, FileError> {
    let flag = |message: String| FileError {
        path: "<command line>".into(),
        line: None,
        field: Some("--sensor-noise-scale".into()),
        message,
    };
    if !(k.is_finite() && k >= 0.0) {
        return Err(flag(format!("{k} is not a finite, non-negative factor")));
    }
    let profile =
        match spec {
            "ideal" if k == 1.0 => return Ok(Sensing::Ideal),
            "ideal" => return Err(flag(
                "`ideal` sensors read the truth and have no noise to scale (use `mocap` or a file)"
                    .into(),
            )),
            "mocap" => SensorProfile::MOCAP,
            _ => {
                let (path, src) =
                    crate::fileerr::read_toml_spec("--sensors", spec, "`ideal`, `mocap`")?;
                parse(&path, &src)?
            }
        };
    Ok(Sensing::Modelled {
        name: spec.to_owned(),
        profile: profile.scaled(k),
    })
}

/// A sensor file's text (`path` names it in messages): `key = number` lines on top of `mocap`.
pub fn parse(path: &std::path::Path, src: &str) -> Result<SensorProfile, FileError> {
    let table: toml::Table = src
        .parse()
        .map_err(|e| FileError::from_toml(path, src, &e))?;
    let mut p = SensorProfile::MOCAP;
    let at = |key: &str| src.find(key);
    for (key, value) in &table {
        let bad = |m: String| FileError::at(path, src, at(key), Some(key), m);
        let slot = p.field_mut(key).ok_or_else(|| {
            let names: Vec<_> = SensorProfile::MOCAP.fields().map(|f| f.0).to_vec();
            bad(format!(
                "unknown field (expected one of {})",
                names.join(", ")
            ))
        })?;
        *slot = match value {
            toml::Value::Float(f) => *f,
            toml::Value::Integer(i) => *i as f64,
            other => {
                return Err(bad(format!(
                    "expected a number, found {}",
                    other.type_str()
                )))
            }
        };
    }
    p.check().map_err(|f| {
        FileError::at(
            path,
            src,
            at(f),
            Some(f),
            "must be finite, non-negative (and at most 1 s for a time)",
        )
    })?;
    Ok(p)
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
    pose_every: usize,
    pose_delay: usize,
    tick: usize,
}

impl SensorModel {
    /// The model of `profile` at ticks of `dt_s`, its biases and noise drawn from `seed`.
    pub fn new(profile: SensorProfile, dt_s: f64, seed: u64) -> Self {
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
            pose_every: profile.pose_ticks(dt_s).0,
            pose_delay: profile.pose_ticks(dt_s).1.min(MAX_POSE_DELAY - 1),
            tick: 0,
        }
    }

    fn noisy(&mut self, v: f64, sd: f64) -> f32 {
        (v + if sd > 0.0 { sd * self.rng.gauss() } else { 0.0 }) as f32
    }

    /// What the sensors report at state `x` whose specific force is `specific_force` (body
    /// axes, m/s^2, [`plant::Plant::specific_force`]): the IMU sample, the pose fix if one
    /// arrives this tick, and the telemetry.
    pub fn sample(
        &mut self,
        x: &State,
        specific_force: nalgebra::Vector3<f64>,
    ) -> (ImuSample, Option<PoseFix>, [f32; 4]) {
        let p = self.profile;
        let r = plant::sensors::read_with(x, specific_force);
        let mut imu = ImuSample::default();
        for i in 0..3 {
            imu.gyro[i] = self.noisy(r.rates[i] + self.gyro_bias[i], p.gyro_noise);
            imu.accel[i] = self.noisy(r.specific_force[i] + self.accel_bias[i], p.accel_noise);
        }
        let d = self.pose_delay;
        self.poses[self.tick % MAX_POSE_DELAY] = (r.position.into(), r.euler.into());
        let pose = (self.tick % self.pose_every == 0 && self.tick >= d).then(|| {
            let (pos, eul) = self.poses[(self.tick - d) % MAX_POSE_DELAY];
            let mut fix = PoseFix::default();
            for i in 0..3 {
                fix.position[i] = self.noisy(pos[i], p.pose_position_noise);
                // A pose system reports an attitude, not a count of turns: each angle in
                // [-pi, pi) (the plant's yaw keeps counting when the vehicle spins).
                let a = f64::from(self.noisy(eul[i], p.pose_attitude_noise));
                fix.euler[i] = crate::flight::metrics::wrap_pi(a) as f32;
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
            let w = self.noisy(q, p.telemetry_noise);
            // Checked whole, 0..=255.
            match p.telemetry_dshot_pole_pairs as u8 {
                0 => w,
                pole_pairs => through_dshot(w, pole_pairs),
            }
        });
        self.tick += 1;
        (imu, pose, tel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::nalgebra::Vector3;

    /// Through the DShot reply: the vector of `crates/drivers` (897.6 rad/s at 7 pole pairs is
    /// a period of 1000 us, carried exactly); over the speeds a motor flies, the reply's
    /// 9-bit mantissa keeps the error within one step, 1/256 of the period (0.39 %; the
    /// exponent's shift truncates, so the speed reads high); below what 12 bits carry, and at
    /// rest, a stopped motor; a motor turning backwards reports its speed's magnitude.
    #[test]
    fn telemetry_through_dshot_carries_the_speed_to_the_replys_resolution() {
        assert!((through_dshot(897.6, 7) - 897.6).abs() < 0.05);
        for k in 0..=600 {
            let w = 20.0 + k as f32;
            let got = through_dshot(w, 7);
            let rel = got / w - 1.0;
            assert!((-1e-3..=1.0 / 256.0 + 1e-3).contains(&rel), "{w}: {got}");
        }
        assert_eq!(through_dshot(0.0, 7), 0.0);
        assert_eq!(through_dshot(0.5, 7), 0.0);
        assert_eq!(through_dshot(-227.0, 7), through_dshot(227.0, 7));
    }

    #[test]
    fn a_pose_fix_reports_the_attitude_not_the_turns() {
        // A vehicle whose yaw has counted 20 rad (three turns and a bit): the fix says
        // 20 - 6 pi = 1.150 rad, within its 0.005 rad of noise (five sigma: 0.025).
        let mut m = SensorModel::new(SensorProfile::MOCAP, 1e-3, 1);
        let mut x = State::at_rest(Vector3::new(0.0, 0.0, 1.0), 200.0, 200.0);
        x.euler[2] = 20.0;
        let mut fixes = 0;
        for _ in 0..100 {
            if let (_, Some(fix), _) = m.sample(&x, Vector3::new(0.0, 0.0, 9.81)) {
                let want = 20.0 - 6.0 * core::f64::consts::PI;
                assert!((f64::from(fix.euler[2]) - want).abs() < 0.025, "{fix:?}");
                fixes += 1;
            }
        }
        assert_eq!(
            fixes, 9,
            "a fix every 10 ms once the first 10 ms have passed"
        );
    }
}

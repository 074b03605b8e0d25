//! Replaying a recorded flight through the flight loop, so that the same inputs can be run on
//! the host and on the MCU and their outputs compared bit for bit.
//!
//! A recording is a sequence of [`Record`]s, one per control tick: the measurement the
//! firmware read, the supply voltage, and the reference, as [`RECORD_BYTES`] bytes of
//! little-endian `f32` words. A sensor recording ([`SensorRecord`]) holds what a flight
//! controller reads instead (the IMU sample, the pose fix when one arrived, the ESC telemetry),
//! after one [`Record`] of where the flight started; its replay runs the estimator too
//! ([`ReplayedSensors`]). [`Replay`] feeds them to a [`FlightLoop`] built from
//! [`replay_config`], with ESC channels that keep the duty written, and folds every tick's
//! duties, voltages and fault into an FNV-1a hash ([`OutputHash`]). Everything here is no_std
//! and allocation-free; the host and the MCU image both use this module, so the only thing that
//! can differ between them is the arithmetic of the target.

use crate::sensor::{
    BatterySensor, Imu, ImuSample, MotorTelemetry, PoseFix, PoseSource, StateSource,
};
use crate::{Fault, FlightLoop, TickReport};
use bctt_core::{
    design, Bctt, Config, DesignSpec, Measurement, NominalModel, Reference, Trajectory,
};
use core::convert::Infallible;
use core::hash::Hasher;
use embedded_hal::pwm::{ErrorType, SetDutyCycle};

/// `f32` words per record: 20 of the measurement, the supply, 14 of the reference.
pub const RECORD_WORDS: usize = 35;
/// Bytes per record.
pub const RECORD_BYTES: usize = 4 * RECORD_WORDS;
/// The control period of a replay, s (1 kHz, the rate of the recorded SIL flight).
pub const REPLAY_DT_S: f32 = 1e-3;

/// `W` f32 words as `B = 4 W` little-endian bytes.
fn to_bytes<const W: usize, const B: usize>(words: &[f32; W]) -> [u8; B] {
    let mut out = [0u8; B];
    for (chunk, w) in out.chunks_exact_mut(4).zip(words) {
        chunk.copy_from_slice(&w.to_le_bytes());
    }
    out
}

/// The `W` f32 words of `B = 4 W` little-endian bytes.
fn from_bytes<const W: usize, const B: usize>(bytes: &[u8; B]) -> [f32; W] {
    let mut w = [0.0f32; W];
    for (slot, chunk) in w.iter_mut().zip(bytes.chunks_exact(4)) {
        *slot = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
    }
    w
}

/// The inputs of one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Record {
    /// What the state source returned.
    pub measurement: Measurement,
    /// What the battery sensor returned, V.
    pub supply_v: f32,
    /// The reference of the tick.
    pub reference: Reference,
}

/// The supply and the reference, the last [`TAIL_WORDS`] words of both kinds of record.
const TAIL_WORDS: usize = 15;

fn tail_words(supply_v: f32, r: &Reference) -> impl Iterator<Item = f32> + '_ {
    let fields = core::iter::once(supply_v);
    let fields = fields.chain(r.position).chain(r.velocity);
    fields
        .chain(r.acceleration)
        .chain(r.jerk)
        .chain([r.yaw, r.yaw_rate])
}

/// The supply and the reference of a record's last [`TAIL_WORDS`] words `w`.
fn tail_of(w: &[f32]) -> (f32, Reference) {
    let mut r = Reference::default();
    let take = |from: usize, to: &mut [f32]| to.copy_from_slice(&w[from..from + to.len()]);
    take(1, &mut r.position);
    take(4, &mut r.velocity);
    take(7, &mut r.acceleration);
    take(10, &mut r.jerk);
    (r.yaw, r.yaw_rate) = (w[13], w[14]);
    (w[0], r)
}

impl Record {
    fn words(&self) -> [f32; RECORD_WORDS] {
        let m = &self.measurement;
        let head = m.position.iter().chain(&m.velocity).chain(&m.euler);
        let head = head.chain(&m.rates).chain(&m.prop).chain(&m.motor).copied();
        let mut w = [0.0; RECORD_WORDS];
        let all = head.chain(tail_words(self.supply_v, &self.reference));
        for (slot, v) in w.iter_mut().zip(all) {
            *slot = v;
        }
        w
    }

    /// The record as little-endian bytes.
    pub fn encode(&self) -> [u8; RECORD_BYTES] {
        to_bytes(&self.words())
    }

    /// The record of `bytes`, as [`Record::encode`] wrote it.
    pub fn decode(bytes: &[u8; RECORD_BYTES]) -> Self {
        let w: [f32; RECORD_WORDS] = from_bytes(bytes);
        let take = |from: usize, to: &mut [f32]| to.copy_from_slice(&w[from..from + to.len()]);
        let mut r = Self::default();
        let m = &mut r.measurement;
        take(0, &mut m.position);
        take(3, &mut m.velocity);
        take(6, &mut m.euler);
        take(9, &mut m.rates);
        take(12, &mut m.prop);
        take(16, &mut m.motor);
        (r.supply_v, r.reference) = tail_of(&w[RECORD_WORDS - TAIL_WORDS..]);
        r
    }
}

/// `f32` words per sensor record: the IMU's 6, the pose's flag and 6, the telemetry's 4, the
/// supply, 14 of the reference.
pub const SENSOR_RECORD_WORDS: usize = 32;
/// Bytes per sensor record.
pub const SENSOR_RECORD_BYTES: usize = 4 * SENSOR_RECORD_WORDS;

/// The inputs of one tick of a sensor flight: what a flight controller reads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorRecord {
    /// The gyro and accelerometer sample.
    pub imu: ImuSample,
    /// The pose fix that arrived this tick, if any.
    pub pose: Option<PoseFix>,
    /// The ESC telemetry, motor speeds, rad/s.
    pub telemetry: [f32; 4],
    /// What the battery sensor returned, V.
    pub supply_v: f32,
    /// The reference of the tick.
    pub reference: Reference,
}

impl SensorRecord {
    fn words(&self) -> [f32; SENSOR_RECORD_WORDS] {
        let fix = self.pose.unwrap_or_default();
        let flag = [if self.pose.is_some() { 1.0 } else { 0.0 }];
        let head = self.imu.gyro.iter().chain(&self.imu.accel).chain(&flag);
        let head = head.chain(&fix.position).chain(&fix.euler);
        let head = head.chain(&self.telemetry).copied();
        let mut w = [0.0; SENSOR_RECORD_WORDS];
        let all = head.chain(tail_words(self.supply_v, &self.reference));
        for (slot, v) in w.iter_mut().zip(all) {
            *slot = v;
        }
        w
    }

    /// The record as little-endian bytes.
    pub fn encode(&self) -> [u8; SENSOR_RECORD_BYTES] {
        to_bytes(&self.words())
    }

    /// The record of `bytes`, as [`SensorRecord::encode`] wrote it.
    pub fn decode(bytes: &[u8; SENSOR_RECORD_BYTES]) -> Self {
        let w: [f32; SENSOR_RECORD_WORDS] = from_bytes(bytes);
        let take = |from: usize, to: &mut [f32]| to.copy_from_slice(&w[from..from + to.len()]);
        let mut r = Self::default();
        take(0, &mut r.imu.gyro);
        take(3, &mut r.imu.accel);
        if w[6] != 0.0 {
            let mut fix = PoseFix::default();
            take(7, &mut fix.position);
            take(10, &mut fix.euler);
            r.pose = Some(fix);
        }
        take(13, &mut r.telemetry);
        (r.supply_v, r.reference) = tail_of(&w[SENSOR_RECORD_WORDS - TAIL_WORDS..]);
        r
    }
}

/// One tick's inputs as a replay feeds them: where the state source's part goes, the supply
/// and the reference.
pub trait Tick: Sized {
    /// The state source this record feeds.
    type Source: StateSource;
    /// Bytes per record.
    const BYTES: usize;
    /// The record of `bytes`, or `None` when they are not [`Tick::BYTES`] long.
    fn decode_bytes(bytes: &[u8]) -> Option<Self>;
    /// Hand the record's samples to `source`, for its next read.
    fn load(&self, source: &mut Self::Source);
    /// The supply, V.
    fn supply_v(&self) -> f32;
    /// The reference.
    fn reference(&self) -> Reference;
}

impl Tick for Record {
    type Source = ReplayedState;
    const BYTES: usize = RECORD_BYTES;
    fn decode_bytes(bytes: &[u8]) -> Option<Self> {
        bytes.try_into().ok().map(Self::decode)
    }
    fn load(&self, source: &mut ReplayedState) {
        source.0 = self.measurement;
    }
    fn supply_v(&self) -> f32 {
        self.supply_v
    }
    fn reference(&self) -> Reference {
        self.reference
    }
}

impl Tick for SensorRecord {
    type Source = ReplayedSensors;
    const BYTES: usize = SENSOR_RECORD_BYTES;
    fn decode_bytes(bytes: &[u8]) -> Option<Self> {
        bytes.try_into().ok().map(Self::decode)
    }
    fn load(&self, source: &mut ReplayedSensors) {
        source.imu_mut().0 = self.imu;
        source.pose_mut().0 = self.pose;
        source.telemetry_mut().0 = self.telemetry;
    }
    fn supply_v(&self) -> f32 {
        self.supply_v
    }
    fn reference(&self) -> Reference {
        self.reference
    }
}

/// The recorded IMU sample of the current tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReplayedImu(pub ImuSample);

impl Imu for ReplayedImu {
    type Error = Infallible;
    fn read(&mut self) -> Result<ImuSample, Infallible> {
        Ok(self.0)
    }
}

/// The recorded pose fix of the current tick, if one arrived.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReplayedPose(pub Option<PoseFix>);

impl PoseSource for ReplayedPose {
    type Error = Infallible;
    fn read(&mut self) -> Result<Option<PoseFix>, Infallible> {
        Ok(self.0)
    }
}

/// The recorded ESC telemetry of the current tick, rad/s.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReplayedTelemetry(pub [f32; 4]);

impl MotorTelemetry for ReplayedTelemetry {
    type Error = Infallible;
    fn read(&mut self) -> Result<[f32; 4], Infallible> {
        Ok(self.0)
    }
}

/// Ticks of delayed horizon of a replay's estimator (the SIL's, `firmware-sim`'s
/// `ESTIMATOR_HORIZON`).
pub const REPLAY_HORIZON: usize = 12;

/// A sensor replay's state source: the recorded samples through the estimator.
pub type ReplayedSensors =
    crate::Estimated<ReplayedImu, ReplayedPose, ReplayedTelemetry, REPLAY_HORIZON>;

/// The estimator configuration of a sensor replay: the SIL's for `--sensors mocap` on the
/// consistent nominal model at 1 kHz (`firmware-sim`'s `estimator_config` with the `mocap`
/// profile's figures: a 10 ms pose latency, pose noise 0.01 m and 0.005 rad, accelerometer
/// noise 0.15 m/s^2, gyro noise 0.01 rad/s; no identification in the estimator).
/// `bctt-replay record-sensors` checks that the replay is the SIL's flight, tick for tick.
pub fn replay_estimator_config() -> estimator::Config {
    let m = NominalModel::consistent();
    let mut c = estimator::Config::mocap(REPLAY_DT_S, m.g, crate::estimated::rotor_model(&m));
    c.pose_delay_ticks = 10;
    c.position_noise = 0.01;
    c.accel_noise = 0.15;
    c.attitude_noise = 0.005;
    c.gyro_noise = 0.01;
    c
}

/// The controller configuration of a sensor replay: [`replay_config`]'s, as the SIL flies it
/// on an estimate (`firmware-sim`'s `controller_model`): gains designed with the spec's
/// [`DesignSpec::for_estimate`] inner filters, and the motor-speed ceiling lowered by the margin
/// the `mocap` telemetry's noise (1 rad/s) and step (1.5 rad/s) need
/// ([`estimator::Config::motor_speed_margin`]).
pub fn replay_sensor_config() -> Option<Config> {
    let mut model = NominalModel::consistent();
    // The gains are designed on the vehicle; the ceiling the controller enforces is lowered.
    let d = design(&model, &DesignSpec::robust_id().for_estimate()).ok()?;
    model.we_max -= replay_estimator_config()
        .motor_speed_margin(1.0, 1.5)
        .ok()?;
    Config::try_new(model, d.gains, d.options, REPLAY_DT_S).ok()
}

/// The BCTTC of a sensor replay, started at `start` (the recording's first record).
pub fn replay_sensor_controller(start: &Record) -> Option<Bctt> {
    replay_sensor_config().map(|c| Bctt::new(c, &start.measurement))
}

/// The state source of a sensor replay, its estimator started at `start` (the first record of
/// the recording, the true state where the flight began).
pub fn replay_sensors(start: &Measurement) -> Option<ReplayedSensors> {
    let s = estimator::Start {
        position: start.position,
        velocity: start.velocity,
        euler: start.euler,
        motor: start.motor,
    };
    let est = estimator::Estimator::new(replay_estimator_config(), &s).ok()?;
    Some(crate::Estimated::new(
        ReplayedImu::default(),
        ReplayedPose::default(),
        ReplayedTelemetry::default(),
        est,
    ))
}

/// The controller configuration of a replay: the consistent nominal model, the `robust-id` gains
/// (the harness's default) designed for it, 1 kHz: what the recorded SIL flight flies.
pub fn replay_config() -> Option<Config> {
    let model = NominalModel::consistent();
    let d = design(&model, &DesignSpec::robust_id()).ok()?;
    Config::try_new(model, d.gains, d.options, REPLAY_DT_S).ok()
}

/// PX4's cascade of a replay: the consistent nominal model, the set tuned for it
/// ([`bctt_core::Px4Params::tuned_consistent`]), 1 kHz. It replays the BCTTC flight's recorded
/// inputs open loop: what its tick costs on those states, not how it would fly them.
pub fn replay_px4() -> Option<bctt_core::Px4> {
    bctt_core::Px4::new(
        NominalModel::consistent(),
        bctt_core::Px4Params::tuned_consistent(),
        REPLAY_DT_S,
    )
    .ok()
}

/// The recorded measurement of the current tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReplayedState(pub Measurement);

impl StateSource for ReplayedState {
    type Error = Infallible;
    fn read(&mut self) -> Result<Measurement, Infallible> {
        Ok(self.0)
    }
}

/// The recorded supply of the current tick, V.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReplayedBattery(pub f32);

impl BatterySensor for ReplayedBattery {
    type Error = Infallible;
    fn voltage(&mut self) -> Result<f32, Infallible> {
        Ok(self.0)
    }
}

/// The recorded reference of the current tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReplayedReference(pub Reference);

impl Trajectory for ReplayedReference {
    fn sample(&self, _t_s: f32) -> Reference {
        self.0
    }
}

/// An ESC channel that keeps the duty written, out of `u16::MAX` (the SIL's resolution).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KeptDuty(pub u16);

impl ErrorType for KeptDuty {
    type Error = Infallible;
}

impl SetDutyCycle for KeptDuty {
    fn max_duty_cycle(&self) -> u16 {
        u16::MAX
    }
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        self.0 = duty;
        Ok(())
    }
}

/// FNV-1a over every tick's duties, voltage bits and fault (`fnv`, no_std).
#[derive(Default)]
pub struct OutputHash(fnv::FnvHasher);

impl OutputHash {
    /// Fold in one tick.
    pub fn add(&mut self, rep: &TickReport) {
        for d in rep.duties {
            self.0.write(&d.to_le_bytes());
        }
        let volts = rep.output.map_or([f32::NAN; 4], |o| o.voltages);
        for v in volts {
            self.0.write(&v.to_bits().to_le_bytes());
        }
        let fault: u8 = match rep.fault {
            None => 0,
            Some(Fault::Controller(_)) => 1,
            Some(Fault::Sensor(_)) => 2,
            Some(Fault::Battery(_)) => 3,
            Some(Fault::Esc(_)) => 4,
            Some(Fault::Link(_)) => 5,
            Some(Fault::Unbuilt(_)) => 6,
        };
        self.0.write(&[fault]);
    }

    /// The hash so far.
    pub fn value(&self) -> u64 {
        self.0.finish()
    }
}

/// The replay loop: the BCTTC, ESC channels `E` (kept duties unless said), the recorded
/// inputs through state source `S` (the recorded state unless said), `N` telemetry frames.
pub type ReplayLoop<C, const N: usize, E = KeptDuty, S = ReplayedState> =
    FlightLoop<C, E, S, ReplayedBattery, ReplayedReference, N>;

/// A flight loop replaying records, and the hash of what it did.
pub struct Replay<C, const N: usize, E = KeptDuty, S = ReplayedState> {
    /// The loop.
    pub flight: ReplayLoop<C, N, E, S>,
    /// The outputs so far.
    pub hash: OutputHash,
    /// Ticks replayed.
    pub ticks: u32,
}

impl<C: crate::FlightController, const N: usize> Replay<C, N> {
    /// An armed loop around `controller` (arming holds zero throttle through `delay`).
    pub fn new<D: embedded_hal::delay::DelayNs>(controller: C, delay: &mut D) -> Self {
        Self::with_escs(controller, [KeptDuty::default(); 4], delay)
    }
}

impl<C: crate::FlightController, const N: usize, E: SetDutyCycle> Replay<C, N, E> {
    /// [`Replay::new`] on the ESC channels `escs`, which must take every write (an MCU image
    /// keeps them where its fail-safe finds them). Their `max_duty_cycle` must be `u16::MAX`,
    /// as [`KeptDuty`]'s, for the duties to be the host's.
    pub fn with_escs<D: embedded_hal::delay::DelayNs>(
        controller: C,
        escs: [E; 4],
        delay: &mut D,
    ) -> Self {
        Replay::with_source(controller, escs, ReplayedState::default(), delay)
    }
}

impl<C: crate::FlightController, const N: usize, E: SetDutyCycle, S: StateSource>
    Replay<C, N, E, S>
{
    /// [`Replay::with_escs`] reading its state from `source` ([`ReplayedSensors`] for a sensor
    /// recording).
    pub fn with_source<D: embedded_hal::delay::DelayNs>(
        controller: C,
        escs: [E; 4],
        source: S,
        delay: &mut D,
    ) -> Self {
        let mut flight = FlightLoop::new(
            controller,
            escs,
            source,
            ReplayedBattery(0.0),
            ReplayedReference::default(),
            REPLAY_DT_S,
        );
        // A failing channel, or a controller this image cannot fly ([`Fault::Unbuilt`]),
        // leaves the loop disarmed, and every tick's zero duties and missing outputs then
        // differ from the host's in the hash.
        let _ = flight.arm(delay, 0);
        Self {
            flight,
            hash: OutputHash::default(),
            ticks: 0,
        }
    }

    /// Feed one record and run one tick: [`Replay::load`], the loop's tick, [`Replay::record`].
    pub fn step<R: Tick<Source = S>>(&mut self, r: &R) -> TickReport {
        self.load(r);
        let rep = self.flight.tick();
        self.record(&rep);
        rep
    }

    /// Hand one record to the loop's sensors, battery and trajectory, for its next tick.
    pub fn load<R: Tick<Source = S>>(&mut self, r: &R) {
        r.load(self.flight.sensors_mut());
        self.flight.battery_mut().0 = r.supply_v();
        self.flight.trajectory_mut().0 = r.reference();
    }

    /// Fold a tick the loop ran into the hash and the count.
    pub fn record(&mut self, rep: &TickReport) {
        self.hash.add(rep);
        self.ticks += 1;
    }
}

/// The BCTTC of a replay, started at the first record's measurement.
pub fn replay_controller(first: &Record) -> Option<Bctt> {
    replay_config().map(|c| Bctt::new(c, &first.measurement))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip() {
        let mut r = Record::default();
        r.measurement.position = [1.0, -2.0, 3.5];
        r.measurement.motor[3] = 227.4;
        r.supply_v = 14.8;
        r.reference.yaw = 0.25;
        r.reference.yaw_rate = -1e-7;
        r.reference.acceleration[2] = f32::MIN_POSITIVE;
        assert_eq!(Record::decode(&r.encode()), r);
    }

    #[test]
    fn sensor_records_round_trip() {
        let mut r = SensorRecord::default();
        r.imu.gyro = [0.1, -0.2, 3.0];
        r.imu.accel[2] = 9.81;
        r.telemetry = [400.0, 401.5, 399.25, -0.0];
        r.supply_v = 14.8;
        r.reference.jerk[1] = -1e-7;
        r.reference.yaw_rate = 0.5;
        assert_eq!(SensorRecord::decode(&r.encode()), r);
        r.pose = Some(PoseFix {
            position: [1.0, 2.0, -0.0],
            euler: [0.01, -0.02, 3.1],
        });
        assert_eq!(SensorRecord::decode(&r.encode()), r);
    }

    #[test]
    fn a_sensor_replay_starts_its_estimator_where_the_flight_began() {
        let h = NominalModel::consistent().hover();
        let start = Measurement::at_rest([1.0, 0.0, 0.0], h.w, h.we);
        let s = replay_sensors(&start).expect("the replay's estimator configuration is valid");
        assert_eq!(s.estimator().config().pose_delay_ticks, 10);
        assert!(s.estimator().config().pose_delay_ticks < REPLAY_HORIZON);
    }

    #[test]
    fn the_replay_config_is_valid_and_the_hash_sees_every_tick() {
        assert!(replay_config().is_some());
        let h = NominalModel::consistent().hover();
        let rec = Record {
            measurement: Measurement::at_rest([1.0, 0.0, 0.0], h.w, h.we),
            supply_v: 14.8,
            // Hover where it is: the voltages sit inside the ESC range, so any change shows.
            reference: Reference::hover([1.0, 0.0, 0.0], 0.0),
        };
        struct NoDelay;
        impl embedded_hal::delay::DelayNs for NoDelay {
            fn delay_ns(&mut self, _: u32) {}
        }
        // An image built without the identification features refuses to arm `robust-id`
        // (`Fault::Unbuilt`): there the replay flies its gains with the identifications off.
        let built = cfg!(all(feature = "back-emf", feature = "drag-identification"));
        let refused: Replay<Bctt, 4> = Replay::new(replay_controller(&rec).unwrap(), &mut NoDelay);
        assert_eq!(refused.flight.is_armed(), built);
        let controller = || {
            let c = replay_config().unwrap();
            let mut o = *c.options();
            if !built {
                (o.back_emf_identification, o.drag_identification) = (None, None);
            }
            let c = Config::try_new(*c.model(), *c.gains(), o, c.dt()).unwrap();
            Bctt::new(c, &rec.measurement)
        };
        let mut a: Replay<Bctt, 4> = Replay::new(controller(), &mut NoDelay);
        let mut b: Replay<Bctt, 4> = Replay::new(controller(), &mut NoDelay);
        assert!(a.flight.is_armed() && b.flight.is_armed());
        a.step(&rec);
        b.step(&rec);
        assert_eq!(a.hash.value(), b.hash.value());
        let mut other = rec;
        other.measurement.rates[0] = 0.01;
        a.step(&rec);
        b.step(&other);
        assert_ne!(a.hash.value(), b.hash.value());
    }
}

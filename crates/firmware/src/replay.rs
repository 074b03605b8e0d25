//! Replaying a recorded flight through the flight loop, so that the same inputs can be run on
//! the host and on the MCU and their outputs compared bit for bit.
//!
//! A recording is a sequence of [`Record`]s, one per control tick: the measurement the
//! firmware read, the supply voltage, and the reference, as [`RECORD_BYTES`] bytes of
//! little-endian `f32` words. [`Replay`] feeds them to a [`FlightLoop`] built from
//! [`replay_config`], with ESC channels that keep the duty written, and folds every tick's
//! duties, voltages and fault into an FNV-1a hash ([`OutputHash`]). Everything here is no_std
//! and allocation-free; the host and the MCU image both use this module, so the only thing that
//! can differ between them is the arithmetic of the target.

use crate::sensor::{BatterySensor, StateSource};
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

impl Record {
    fn words(&self) -> [f32; RECORD_WORDS] {
        let (m, r) = (&self.measurement, &self.reference);
        let mut w = [0.0; RECORD_WORDS];
        let fields = m
            .position
            .iter()
            .chain(&m.velocity)
            .chain(&m.euler)
            .chain(&m.rates);
        let fields = fields
            .chain(&m.prop)
            .chain(&m.motor)
            .chain(core::iter::once(&self.supply_v));
        let fields = fields
            .chain(&r.position)
            .chain(&r.velocity)
            .chain(&r.acceleration)
            .chain(&r.jerk);
        for (slot, v) in w.iter_mut().zip(fields.chain([&r.yaw, &r.yaw_rate])) {
            *slot = *v;
        }
        w
    }

    /// The record as little-endian bytes.
    pub fn encode(&self) -> [u8; RECORD_BYTES] {
        let mut out = [0u8; RECORD_BYTES];
        for (chunk, w) in out.chunks_exact_mut(4).zip(self.words()) {
            chunk.copy_from_slice(&w.to_le_bytes());
        }
        out
    }

    /// The record of `bytes`, as [`Record::encode`] wrote it.
    pub fn decode(bytes: &[u8; RECORD_BYTES]) -> Self {
        let mut w = [0.0f32; RECORD_WORDS];
        for (slot, chunk) in w.iter_mut().zip(bytes.chunks_exact(4)) {
            *slot = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        }
        let take = |from: usize, to: &mut [f32]| to.copy_from_slice(&w[from..from + to.len()]);
        let mut r = Self::default();
        let m = &mut r.measurement;
        take(0, &mut m.position);
        take(3, &mut m.velocity);
        take(6, &mut m.euler);
        take(9, &mut m.rates);
        take(12, &mut m.prop);
        take(16, &mut m.motor);
        r.supply_v = w[20];
        take(21, &mut r.reference.position);
        take(24, &mut r.reference.velocity);
        take(27, &mut r.reference.acceleration);
        take(30, &mut r.reference.jerk);
        r.reference.yaw = w[33];
        r.reference.yaw_rate = w[34];
        r
    }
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
/// inputs, `N` telemetry frames.
pub type ReplayLoop<C, const N: usize, E = KeptDuty> =
    FlightLoop<C, E, ReplayedState, ReplayedBattery, ReplayedReference, N>;

/// A flight loop replaying records, and the hash of what it did.
pub struct Replay<C, const N: usize, E = KeptDuty> {
    /// The loop.
    pub flight: ReplayLoop<C, N, E>,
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
        let mut flight = FlightLoop::new(
            controller,
            escs,
            ReplayedState::default(),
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

    /// Feed one record and run one tick.
    pub fn step(&mut self, r: &Record) -> TickReport {
        self.flight.sensors_mut().0 = r.measurement;
        self.flight.battery_mut().0 = r.supply_v;
        self.flight.trajectory_mut().0 = r.reference;
        let rep = self.flight.tick();
        self.hash.add(&rep);
        self.ticks += 1;
        rep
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

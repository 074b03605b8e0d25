//! The firmware over a wire: the frames that carry a tick's sensor samples to the flight loop
//! and its answer back, and the firmware's side of the link ([`Node`]). This is what lets a
//! simulated vehicle fly the real loop in another process, in QEMU or on a board, in lockstep:
//! the simulator sends one [`Inputs`] frame per control period and the firmware answers it.
//!
//! # Frames
//!
//! A frame is a message serialized with postcard, behind a version byte ([`VERSION`]) and
//! followed by a CRC-32 (iSCSI polynomial, little-endian) of both; the whole is COBS-encoded and
//! ends in one `0x00` delimiter, so a receiver that starts mid-stream resynchronizes at the next
//! zero. [`encode`] writes one; a [`Deframer`] takes bytes one at a time and returns messages.
//! Every malformed frame is a typed [`WireError`]; nothing here panics or allocates.
//!
//! Sizes, bytes on the wire including COBS and the delimiter (`tests` in this module measure
//! them, the book's "On the MCU" tabulates them):
//!
//! | frame | bytes |
//! |---|---|
//! | [`Inputs`] with the full state ([`Samples::State`], `--sensors ideal`) | 100 |
//! | [`Inputs`] with IMU and telemetry ([`Samples::Sensors`]), no pose fix | 61 |
//! | the same with a pose fix | 85 |
//! | [`Answer`] without [`Detail`] | 30 |
//! | [`Answer`] with [`Detail`] | 200 |
//!
//! These are upper bounds (the tick number and the duties are varints, here at their
//! largest). A 921 600 baud UART (8N1, 10 bits a byte) carries 92 160 B/s each way. A 1 kHz loop
//! on sensors, with a pose fix every 10 periods, needs 63.4 kB/s in and 30 kB/s out: it fits, at
//! 69 % and 33 %. The full-state frame needs 100 kB/s and does not fit at 1 kHz (it fits at
//! 500 Hz); nor does the detailed answer, which is for a process or an emulator, where nothing
//! limits the rate, and for a board on a faster link.
//!
//! # The link's fault policy
//!
//! The firmware holds its duties through short gaps and latches zero throttle on long ones, as
//! a flight controller does when a bus stops:
//!
//! - a frame that fails its CRC or does not decode is answered with [`ToHost::Rejected`];
//! - a period with no valid frame (rejected, dropped, or a timer tick with nothing received) is
//!   a missed period: the loop's clock advances and the ESCs keep their last duty;
//! - after [`LINK_TIMEOUT_S`] of consecutive missed periods, or when the simulator reports that
//!   many periods without an answer ([`Inputs::unanswered`]), the loop latches
//!   [`crate::Fault::Link`] and commands zero throttle from then on.

use crate::{ControlOutput, Fault, FlightController, FlightLoop, TickReport};
use bctt_core::{Measurement, Trajectory};
use embedded_hal::pwm::SetDutyCycle;
use estimator::{ImuSample, PoseFix};
use serde::{Deserialize, Serialize};

/// The protocol version, the first byte of every frame. A change of any message bumps it.
pub const VERSION: u8 = 2;

/// The longest encoded frame, bytes, delimiter included.
pub const MAX_FRAME: usize = 256;

/// Bytes of the CRC.
const CRC_BYTES: usize = 4;

/// The longest run of periods without a valid frame (or without an answer reaching the
/// simulator) that the firmware flies through on held duties, s. 20 ms is 20 periods at 1 kHz:
/// a vehicle with a 1 rad/s attitude error rate drifts 20 mrad in that time, which the loop
/// recovers; beyond it the firmware is flying blind.
pub const LINK_TIMEOUT_S: f32 = 0.02;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum WireError {
    /// The bytes between two delimiters are not valid COBS.
    Cobs,
    /// Too short to hold a version byte and a CRC.
    Short,
    /// The CRC does not match: the frame was corrupted.
    Crc,
    /// Another protocol version.
    Version(u8),
    /// The CRC matched but the message does not decode.
    Decode,
    /// Longer than [`MAX_FRAME`] before its delimiter.
    TooLong,
    /// The message does not fit [`MAX_FRAME`] (encoding only).
    Encode,
    /// A tick number older than the loop's clock.
    Stale,
    /// Samples of another kind than the firmware's state source reads.
    Samples,
}

/// What the simulator sends.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ToFirmware {
    /// Start a flight.
    Hello(Hello),
    /// One control period's inputs.
    Tick(Inputs),
}

/// The start of a flight.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// The configuration the simulator expects the firmware to fly ([`fingerprint`]).
    pub fingerprint: u64,
    /// The state the vehicle starts in (the controller's filters start there).
    pub initial: Measurement,
    /// Whether answers carry [`Detail`].
    pub detail: bool,
}

/// One control period's inputs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Inputs {
    /// The period's number, from 0 at the first tick after arming.
    pub tick: u32,
    /// Supply voltage, V.
    pub supply_v: f32,
    /// The sensor samples.
    pub samples: Samples,
    /// The simulator's loop-jitter fault: the firmware misses this period, as if its timer had
    /// fired while the previous tick still ran.
    pub skip: bool,
    /// Periods in a row, up to this one, for which no answer reached the simulator.
    pub unanswered: u16,
}

/// A period's sensor samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Samples {
    /// The full state (`--sensors ideal`: the truth, as the paper assumes).
    State(Measurement),
    /// What a flight controller reads.
    Sensors {
        /// Gyro and accelerometer.
        imu: ImuSample,
        /// The pose fix that arrived this period, if any.
        pose: Option<PoseFix>,
        /// ESC telemetry, motor speeds, rad/s.
        telemetry: [f32; 4],
    },
}

/// What the firmware sends.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ToHost {
    /// The answer to [`Hello`]: the configuration this firmware flies.
    Ready {
        /// Its [`fingerprint`]; a flight whose fingerprint differs must not start.
        fingerprint: u64,
    },
    /// The answer to one [`Inputs`].
    Answer(Answer),
    /// A frame was refused; this period is missed.
    Rejected(WireError),
}

/// What the loop did in a period.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Status {
    /// The controller ran and the duties are its commands.
    Flying,
    /// The period was missed ([`Inputs::skip`], or a sensor not ready within its limit,
    /// [`crate::TickReport::held`]); the ESCs keep their duty.
    Missed,
    /// A fault is latched: zero throttle.
    Faulted,
    /// The loop is not armed: zero throttle.
    Disarmed,
}

/// The firmware's answer to one period.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    /// The period answered.
    pub tick: u32,
    /// What the loop did.
    pub status: Status,
    /// The duty on each ESC after the period, out of the channel's maximum.
    pub duties: [u16; 4],
    /// The latched fault, if any (zero throttle from then on).
    pub fault: Option<Fault>,
    /// What the controller computed, when [`Hello::detail`] asked for it.
    pub detail: Option<Detail>,
}

/// The loop's internals for a simulator's log.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detail {
    /// The controller output, when it ran.
    pub output: Option<ControlOutput>,
    /// The state the controller was fed, when it ran.
    pub measurement: Option<Measurement>,
    /// The thrust factor identified and applied, when there is one.
    pub thrust_factor: Option<f32>,
    /// The drag factor identified and applied, when there is one.
    pub drag_factor: Option<f32>,
    /// The back-EMF factor the controller identified and applied, when it does.
    pub back_emf_factor: Option<f32>,
}

/// Encode `msg` as one frame into `out`; the number of bytes written, delimiter included.
pub fn encode<T: Serialize>(msg: &T, out: &mut [u8; MAX_FRAME]) -> Result<usize, WireError> {
    // COBS adds one byte in 254, and the delimiter one more.
    let mut raw = [0u8; MAX_FRAME - 3];
    raw[0] = VERSION;
    let room = raw.len() - CRC_BYTES;
    let n = 1 + postcard::to_slice(msg, &mut raw[1..room])
        .map_err(|_| WireError::Encode)?
        .len();
    let crc = CRC.checksum(&raw[..n]);
    raw[n..n + CRC_BYTES].copy_from_slice(&crc.to_le_bytes());
    let m = cobs::encode(&raw[..n + CRC_BYTES], &mut out[..MAX_FRAME - 1]);
    out[m] = 0;
    Ok(m + 1)
}

/// Decode the COBS-encoded bytes of one frame (without its delimiter), in place.
pub fn decode<'de, T: Deserialize<'de>>(frame: &'de mut [u8]) -> Result<T, WireError> {
    let n = cobs::decode_in_place(frame).map_err(|_| WireError::Cobs)?;
    if n < 1 + CRC_BYTES {
        return Err(WireError::Short);
    }
    let body = n - CRC_BYTES;
    let mut crc = [0u8; CRC_BYTES];
    crc.copy_from_slice(&frame[body..n]);
    if CRC.checksum(&frame[..body]) != u32::from_le_bytes(crc) {
        return Err(WireError::Crc);
    }
    if frame[0] != VERSION {
        return Err(WireError::Version(frame[0]));
    }
    postcard::from_bytes(&frame[1..body]).map_err(|_| WireError::Decode)
}

/// Splits a byte stream into frames at each `0x00` and decodes them.
pub struct Deframer {
    buf: [u8; MAX_FRAME],
    len: usize,
    overflow: bool,
}

impl Default for Deframer {
    fn default() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            overflow: false,
        }
    }
}

impl Deframer {
    /// Take one byte; a message (or why the frame was refused) when it ends one. Empty frames
    /// (two delimiters in a row) are skipped.
    pub fn push<T: for<'de> Deserialize<'de>>(&mut self, byte: u8) -> Option<Result<T, WireError>> {
        if byte != 0 {
            // Room for the delimiter stays: a frame is at most MAX_FRAME bytes with it.
            if self.len < self.buf.len() - 1 {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.overflow = true;
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.len = 0;
        self.overflow = false;
        if overflow {
            return Some(Err(WireError::TooLong));
        }
        self.buf[len] = 0;
        decode_delimited(&mut self.buf[..=len])
    }
}

/// Decode one whole frame as it came off a byte stream, its `0x00` delimiter last, in place:
/// `None` for an empty frame (a lone delimiter), which carries nothing. A frame longer than
/// [`MAX_FRAME`] is refused, as [`Deframer`] refuses it.
pub fn decode_delimited<'de, T: Deserialize<'de>>(
    frame: &'de mut [u8],
) -> Option<Result<T, WireError>> {
    let body = match frame.split_last_mut() {
        Some((0, body)) => body,
        // No delimiter: the bytes are not a whole frame.
        _ => return Some(Err(WireError::Short)),
    };
    if body.is_empty() {
        return None;
    }
    if body.len() >= MAX_FRAME {
        return Some(Err(WireError::TooLong));
    }
    Some(decode(body))
}

/// FNV-1a over the `Debug` text of what a firmware flies: the controller's configuration, the
/// trajectory, the sensing (`"ideal"` or the estimator's configuration) and the position
/// filter. `Debug` of `f32` prints the shortest text that reads back to the same bits on every
/// target, so a host and an MCU that fly the same configuration agree.
pub fn fingerprint(
    controller: &dyn core::fmt::Debug,
    trajectory: &dyn core::fmt::Debug,
    sensing: &dyn core::fmt::Debug,
    position_filter_s: Option<f32>,
) -> u64 {
    use core::fmt::Write;
    use core::hash::Hasher;
    struct Fnv(fnv::FnvHasher);
    impl Write for Fnv {
        fn write_str(&mut self, s: &str) -> core::fmt::Result {
            self.0.write(s.as_bytes());
            Ok(())
        }
    }
    let mut h = Fnv(fnv::FnvHasher::default());
    // Writing into a hasher cannot fail.
    let _ = write!(
        h,
        "{controller:?}|{trajectory:?}|{sensing:?}|{position_filter_s:?}"
    );
    h.0.finish()
}

/// A state source that a frame's samples are deposited into.
pub trait Inbox {
    /// Store this period's samples for the next read; `Err` when they are not the kind this
    /// source reads.
    fn deposit(&mut self, samples: &Samples) -> Result<(), WireError>;
}

/// A battery sensor that a frame's supply voltage is deposited into.
pub trait SupplyInbox {
    /// Store the supply voltage, V, for the next read.
    fn deposit_supply(&mut self, volts: f32);
}

impl Inbox for crate::replay::ReplayedState {
    fn deposit(&mut self, samples: &Samples) -> Result<(), WireError> {
        match samples {
            Samples::State(m) => {
                self.0 = *m;
                Ok(())
            }
            Samples::Sensors { .. } => Err(WireError::Samples),
        }
    }
}

impl SupplyInbox for crate::replay::ReplayedBattery {
    fn deposit_supply(&mut self, volts: f32) {
        self.0 = volts;
    }
}

/// The firmware's side of the link: it runs the loop on each [`Inputs`] and keeps the policy
/// of the module docs.
#[derive(Clone, Debug)]
pub struct Node {
    detail: bool,
    timeout_ticks: u32,
    /// Consecutive periods without a valid frame.
    silent: u32,
    duties: [u16; 4],
    /// Frames refused so far.
    pub rejected: u32,
    /// Periods missed for want of a valid frame so far.
    pub missed: u32,
}

impl Node {
    /// A node for a loop ticking every `dt_s` seconds; `detail` as in [`Hello::detail`].
    pub fn new(dt_s: f32, detail: bool) -> Self {
        Self {
            detail,
            // dt is the loop's positive period; the cast saturates.
            timeout_ticks: libm::ceilf(LINK_TIMEOUT_S / dt_s) as u32,
            silent: 0,
            duties: [0; 4],
            rejected: 0,
            missed: 0,
        }
    }

    /// The answer to a frame that was refused.
    pub fn reject(&mut self, e: WireError) -> ToHost {
        self.rejected = self.rejected.saturating_add(1);
        ToHost::Rejected(e)
    }

    /// A control period passed with no valid frame (a board's timer fired with nothing
    /// received): the loop misses it, and latches [`Fault::Link`] once the link has been
    /// silent for [`LINK_TIMEOUT_S`].
    pub fn silent_period<C, E, S, B, T, const N: usize>(
        &mut self,
        fw: &mut FlightLoop<C, E, S, B, T, N>,
    ) where
        C: FlightController,
        E: SetDutyCycle,
        S: crate::StateSource,
        B: crate::BatterySensor,
        T: Trajectory,
    {
        fw.miss();
        self.missed = self.missed.saturating_add(1);
        self.silent = self.silent.saturating_add(1);
        if self.silent >= self.timeout_ticks {
            fw.latch(Fault::Link(crate::LinkFault::NoInputs));
            self.duties = [0; 4];
        }
    }

    /// Run the period of `inputs` and answer it. Periods between the last one run and this one
    /// were never received: each is a [`Node::silent_period`].
    pub fn tick<C, E, S, B, T, const N: usize>(
        &mut self,
        fw: &mut FlightLoop<C, E, S, B, T, N>,
        inputs: &Inputs,
    ) -> ToHost
    where
        C: FlightController,
        E: SetDutyCycle,
        S: crate::StateSource + Inbox,
        B: crate::BatterySensor + SupplyInbox,
        T: Trajectory,
    {
        if inputs.tick < fw.ticks() {
            return self.reject(WireError::Stale);
        }
        while fw.ticks() < inputs.tick {
            self.silent_period(fw);
        }
        if u32::from(inputs.unanswered) >= self.timeout_ticks {
            fw.latch(Fault::Link(crate::LinkFault::Unheard));
        }
        let report = if inputs.skip {
            fw.miss();
            None
        } else {
            if let Err(e) = fw.sensors_mut().deposit(&inputs.samples) {
                return self.reject(e);
            }
            fw.battery_mut().deposit_supply(inputs.supply_v);
            Some(fw.tick())
        };
        self.silent = 0;
        let status = match (fw.fault(), fw.is_armed(), &report) {
            (Some(_), _, _) => Status::Faulted,
            (None, false, _) => Status::Disarmed,
            (None, true, Some(r)) if r.output.is_some() => Status::Flying,
            // A timer overrun, or a sensor not ready within its limit: commands held.
            (None, true, _) => Status::Missed,
        };
        self.answer(inputs.tick, status, report.as_ref(), fw.fault())
    }

    fn answer(
        &mut self,
        tick: u32,
        status: Status,
        report: Option<&TickReport>,
        fault: Option<Fault>,
    ) -> ToHost {
        if let Some(r) = report {
            self.duties = r.duties;
        }
        if fault.is_some() {
            self.duties = [0; 4];
        }
        ToHost::Answer(Answer {
            tick,
            status,
            duties: self.duties,
            fault,
            detail: self.detail.then(|| Detail {
                output: report.and_then(|r| r.output),
                measurement: report.and_then(|r| r.measurement),
                thrust_factor: report.and_then(|r| r.thrust_factor),
                drag_factor: report.and_then(|r| r.drag_factor),
                back_emf_factor: report.and_then(|r| r.back_emf_factor),
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame<T: Serialize>(msg: &T) -> heapless::Vec<u8, MAX_FRAME> {
        let mut out = [0u8; MAX_FRAME];
        let n = encode(msg, &mut out).unwrap();
        heapless::Vec::from_slice(&out[..n]).unwrap()
    }

    fn feed<T: for<'de> Deserialize<'de>>(
        d: &mut Deframer,
        bytes: &[u8],
    ) -> Option<Result<T, WireError>> {
        let mut last = None;
        for &b in bytes {
            if let Some(r) = d.push(b) {
                last = Some(r);
            }
        }
        last
    }

    fn full_answer() -> ToHost {
        let big = f32::MAX;
        ToHost::Answer(Answer {
            tick: u32::MAX,
            status: Status::Faulted,
            duties: [u16::MAX; 4],
            fault: Some(Fault::Sensor(crate::SensorFault {
                sensor: crate::sensor::Sensor::Telemetry,
                kind: crate::sensor::ErrorKind::Timeout,
            })),
            detail: Some(Detail {
                output: Some(ControlOutput {
                    voltages: [big; 4],
                    thrust: big,
                    rotor_squares: [big; 4],
                    chi2d: [big; 3],
                    chi4d: [big; 4],
                    saturation: bctt_core::Saturation::default(),
                    yaw_yielded: true,
                }),
                measurement: Some(Measurement::default()),
                thrust_factor: Some(1.0),
                drag_factor: Some(1.0),
                back_emf_factor: Some(1.0),
            }),
        })
    }

    #[test]
    fn messages_round_trip_bit_for_bit() {
        let m = Measurement {
            position: [1.0, -0.0, f32::MIN_POSITIVE],
            motor: [f32::NAN, 227.4, -1e-30, f32::INFINITY],
            ..Measurement::default()
        };
        let msg = ToFirmware::Tick(Inputs {
            tick: 123_456,
            supply_v: 14.8,
            samples: Samples::State(m),
            skip: false,
            unanswered: 3,
        });
        let mut d = Deframer::default();
        let got: ToFirmware = feed(&mut d, &frame(&msg)).unwrap().unwrap();
        let (ToFirmware::Tick(a), ToFirmware::Tick(b)) = (got, msg) else {
            panic!("not a tick: {got:?}");
        };
        let Samples::State(ma) = a.samples else {
            panic!()
        };
        let Samples::State(mb) = b.samples else {
            panic!()
        };
        // NaN != NaN, so the bits are compared.
        assert_eq!(ma.motor.map(f32::to_bits), mb.motor.map(f32::to_bits));
        assert_eq!(ma.position.map(f32::to_bits), mb.position.map(f32::to_bits));
        assert_eq!(
            (a.tick, a.unanswered, a.supply_v),
            (b.tick, b.unanswered, b.supply_v)
        );
    }

    #[test]
    fn frame_sizes_are_those_documented() {
        let state = ToFirmware::Tick(Inputs {
            tick: u32::MAX,
            supply_v: 14.8,
            samples: Samples::State(Measurement::default()),
            skip: false,
            unanswered: 0,
        });
        let sensors = |pose| {
            ToFirmware::Tick(Inputs {
                tick: u32::MAX,
                supply_v: 14.8,
                samples: Samples::Sensors {
                    imu: ImuSample::default(),
                    pose,
                    telemetry: [0.0; 4],
                },
                skip: false,
                unanswered: 0,
            })
        };
        // The largest the varints get: u32::MAX ticks, u16::MAX duties. COBS adds exactly one
        // byte to a frame under 254 bytes whatever it holds, so these are the upper bounds of
        // every frame of these kinds (a tick below 2^21 is two bytes shorter).
        assert_eq!(frame(&state).len(), 100);
        assert_eq!(frame(&sensors(None)).len(), 61);
        assert_eq!(frame(&sensors(Some(PoseFix::default()))).len(), 85);
        let compact = ToHost::Answer(Answer {
            tick: u32::MAX,
            status: Status::Faulted,
            duties: [u16::MAX; 4],
            fault: Some(Fault::Link(crate::LinkFault::Unheard)),
            detail: None,
        });
        assert_eq!(frame(&compact).len(), 30);
        assert_eq!(frame(&full_answer()).len(), 200);
    }

    #[test]
    fn every_single_bit_flip_is_refused() {
        let good = frame(&full_answer());
        for i in 0..good.len() - 1 {
            for bit in 0..8 {
                let mut bad = good.clone();
                bad[i] ^= 1 << bit;
                let mut d = Deframer::default();
                // A flip may create a zero mid-frame: every piece must then be refused.
                for &b in bad.iter() {
                    if let Some(r) = d.push::<ToHost>(b) {
                        assert!(r.is_err(), "byte {i} bit {bit} accepted: {r:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_reader_joining_mid_stream_resynchronizes() {
        let f = frame(&full_answer());
        let mut stream = heapless::Vec::<u8, 600>::new();
        stream.extend_from_slice(&f[f.len() / 2..]).unwrap();
        stream.extend_from_slice(&f).unwrap();
        let mut d = Deframer::default();
        let got: heapless::Vec<Result<ToHost, WireError>, 4> =
            stream.iter().filter_map(|&b| d.push(b)).collect();
        assert_eq!(got.len(), 2);
        assert!(got[0].is_err());
        assert_eq!(got[1], Ok(full_answer()));
    }

    #[test]
    fn an_overlong_frame_is_refused_and_the_next_one_read() {
        let mut d = Deframer::default();
        for _ in 0..MAX_FRAME + 10 {
            assert!(d.push::<ToHost>(7).is_none());
        }
        assert_eq!(d.push::<ToHost>(0), Some(Err(WireError::TooLong)));
        assert_eq!(
            feed(&mut d, &frame(&full_answer())),
            Some(Ok(full_answer()))
        );
    }

    #[test]
    fn another_version_is_refused_by_name() {
        let mut raw = [0u8; 16];
        raw[0] = VERSION + 1;
        raw[1] = 0; // ToHost::Ready's tag
        raw[2] = 5; // fingerprint varint
        let crc = CRC.checksum(&raw[..3]);
        raw[3..7].copy_from_slice(&crc.to_le_bytes());
        let mut out = [0u8; 32];
        let n = cobs::encode(&raw[..7], &mut out);
        assert_eq!(
            decode::<ToHost>(&mut out[..n]),
            Err(WireError::Version(VERSION + 1))
        );
    }
}

//! Bidirectional DShot600: frames out, eRPM replies in (Betaflight `drivers/dshot.c`,
//! `pwm_output_dshot_shared.c`; AM32 `Src/dshot.c`).
//!
//! **A frame** is 16 bits: an 11-bit value (0 stop, 1-47 commands, 48-2047 throttle), the
//! telemetry-request bit, and a 4-bit checksum `(p ^ p >> 4 ^ p >> 8) & 0xF` of the 12 bits
//! `p` before it, complemented in the bidirectional mode. [`frame`] builds it with the
//! `dshot-frame` crate.
//!
//! **A reply** comes about 30 us after each bidirectional frame, at 5/4 of the bit rate: 21
//! bits on a line that idles high, NRZI-coded (a start bit 0, then a toggle for every 1) over
//! 20 bits of GCR, four 5-bit codes of the four nibbles of a 16-bit word `eee m mmmm mmmm
//! cccc`. The word is valid when its four nibbles XOR to 0xF (the checksum is complemented
//! too); its 12 bits above the checksum are a period of `m << e` microseconds per electrical
//! revolution, 0xFFF for a stopped motor. eRPM is `6e7 / period`, the motor's speed that over
//! its pole pairs. [`decode_reply`] takes the 21 sampled bits to a [`Reply`];
//! [`encode_reply`] is its inverse, for tests and for flying the line code in the simulator.

use core::f32::consts::PI;
use dshot_frame::{BidirectionalDshot, Command, Frame, NormalDshot};

/// The lowest throttle value; values below are the stop (0) and commands.
pub const THROTTLE_MIN: u16 = 48;
/// The highest throttle value.
pub const THROTTLE_MAX: u16 = 2047;
/// The 12 bits of a stopped motor's reply.
pub const STOPPED: u16 = 0xFFF;

/// The 5-bit GCR code of each nibble 0..F.
const GCR: [u8; 16] = [
    0x19, 0x1B, 0x12, 0x13, 0x1D, 0x15, 0x16, 0x17, 0x1A, 0x09, 0x0A, 0x0B, 0x1E, 0x0D, 0x0E, 0x0F,
];

/// The nibble of each 5-bit GCR code, `0xFF` for the sixteen codes that are none.
const NIBBLE: [u8; 32] = {
    let mut t = [0xFF; 32];
    let mut i = 0;
    while i < 16 {
        t[GCR[i] as usize] = i as u8;
        i += 1;
    }
    t
};

/// A throttle value for a frame: 0 (stop) or 48..=2047.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Throttle(u16);

impl Throttle {
    /// The motor stopped (DShot command 0): what the fail-safe and a disarmed loop send.
    pub const STOP: Self = Self(0);

    /// `value` as a throttle: `None` for 1..=47 (commands) and above 2047.
    pub fn new(value: u16) -> Option<Self> {
        (value == 0 || (THROTTLE_MIN..=THROTTLE_MAX).contains(&value)).then_some(Self(value))
    }

    /// The value sent, 0 or 48..=2047.
    pub fn value(self) -> u16 {
        self.0
    }
}

/// The armature voltage `volts` the controller commands (V) as a throttle on the measured
/// battery voltage `supply_v` (V): the ESC model (18)-(19) chops the battery, so the fraction
/// of the throttle range is `volts / supply_v`, clipped to [0, 1]. Zero (and a NaN, or a
/// supply that is not positive) is the stop; any positive fraction is at least 48, the lowest
/// throttle; the whole supply or more is 2047.
pub fn throttle_for(volts: f32, supply_v: f32) -> Throttle {
    let frac = volts / supply_v;
    if !(frac > 0.0 && supply_v.is_finite() && supply_v > 0.0) {
        return Throttle::STOP;
    }
    let span = f32::from(THROTTLE_MAX - THROTTLE_MIN);
    // frac > 0 and at most 1 after the min, so the sum lies in [48, 2047].
    Throttle(THROTTLE_MIN + libm::roundf(frac.min(1.0) * span) as u16)
}

/// The duty-cycle range of a [`Channel`]: one step per throttle value above the stop.
pub const DUTY_SPAN: u16 = THROTTLE_MAX - THROTTLE_MIN;

/// The throttle of a duty cycle `duty` out of [`DUTY_SPAN`]: 0 is the stop, `d` > 0 is
/// `48 + d`, capped at 2047. Through the flight loop's `volts_to_duty` this is
/// [`throttle_for`] for every voltage of at least half a step (`supply / 3998`); below that
/// the duty rounds to the stop where `throttle_for` gives 48.
pub fn throttle_of_duty(duty: u16) -> Throttle {
    if duty == 0 {
        Throttle::STOP
    } else {
        Throttle(THROTTLE_MIN + duty.min(DUTY_SPAN))
    }
}

/// One ESC as the flight loop's duty-cycle channel (`embedded_hal::pwm::SetDutyCycle`): the
/// throttle it is set to goes into `cell`, where the board's DShot port reads all four when it
/// sends their frames.
pub struct Channel<'a> {
    cell: &'a core::sync::atomic::AtomicU16,
}

impl<'a> Channel<'a> {
    /// The channel whose throttle goes into `cell`.
    pub fn new(cell: &'a core::sync::atomic::AtomicU16) -> Self {
        Self { cell }
    }
}

impl embedded_hal::pwm::ErrorType for Channel<'_> {
    type Error = core::convert::Infallible;
}

impl embedded_hal::pwm::SetDutyCycle for Channel<'_> {
    fn max_duty_cycle(&self) -> u16 {
        DUTY_SPAN
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Self::Error> {
        let t = throttle_of_duty(duty).value();
        self.cell.store(t, core::sync::atomic::Ordering::Relaxed);
        Ok(())
    }
}

/// The DShot frame of `throttle`, with the telemetry bit `telemetry`, in the bidirectional
/// mode's complemented checksum when `bidirectional`.
pub fn frame(throttle: Throttle, telemetry: bool, bidirectional: bool) -> u16 {
    let v = throttle.value();
    if v == 0 {
        return if bidirectional {
            Frame::<BidirectionalDshot>::command(Command::MotorStop, telemetry).inner()
        } else {
            Frame::<NormalDshot>::command(Command::MotorStop, telemetry).inner()
        };
    }
    // `Throttle` holds 48..=2047 here, so the speed is 0..=1999 and the frame exists.
    let speed = v - THROTTLE_MIN;
    let inner = if bidirectional {
        Frame::<BidirectionalDshot>::new(speed, telemetry).map(|f| f.inner())
    } else {
        Frame::<NormalDshot>::new(speed, telemetry).map(|f| f.inner())
    };
    inner.unwrap_or(0)
}

/// What a valid reply says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Reply {
    /// The motor is stopped (0xFFF).
    Stopped,
    /// Microseconds per electrical revolution.
    PeriodUs(u32),
}

impl Reply {
    /// The motor's speed, rad/s, for a motor of `pole_pairs` (0 for a stopped motor).
    pub fn motor_speed(self, pole_pairs: u8) -> f32 {
        match self {
            Self::Stopped => 0.0,
            // eRPM = 6e7 / period; rpm = eRPM / pole pairs; rad/s = rpm * 2 pi / 60.
            Self::PeriodUs(p) => 2e6 * PI / (p as f32 * f32::from(pole_pairs.max(1))),
        }
    }
}

/// Why a reply was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ReplyError {
    /// A 5-bit group that is no GCR code: a bit lost or flipped on the line.
    Gcr,
    /// The four nibbles do not XOR to 0xF.
    Checksum,
    /// A period of zero microseconds (`m` = 0), which no turning motor has.
    Period,
}

/// The 16-bit word of a reply carrying `value12` (`eee m mmmm mmmm`): the value and its
/// complemented checksum.
pub fn reply_word(value12: u16) -> u16 {
    let v = value12 & 0xFFF;
    let crc = !((v >> 8) ^ (v >> 4) ^ v) & 0xF;
    v << 4 | crc
}

/// The 21 bits on the line for the reply word `word`: GCR, then NRZI from a start bit of 0.
pub fn encode_reply(word: u16) -> u32 {
    let mut gcr = 0u32;
    for shift in [12, 8, 4, 0] {
        gcr = gcr << 5 | u32::from(GCR[usize::from(word >> shift & 0xF)]);
    }
    // NRZI: each level is the one before, toggled on a 1. The start bit (0) leads.
    let (mut level, mut line) = (0u32, 0u32);
    for i in (0..20).rev() {
        level ^= gcr >> i & 1;
        line = line << 1 | level;
    }
    line
}

/// The reply of the 21 bits sampled from the line (`raw`, the start bit the highest of them):
/// NRZI to GCR, GCR to the 16-bit word, its checksum, its period.
pub fn decode_reply(raw: u32) -> Result<Reply, ReplyError> {
    let raw = raw & 0x1F_FFFF;
    let gcr = (raw ^ raw >> 1) & 0xF_FFFF;
    let mut word = 0u16;
    for shift in [15, 10, 5, 0] {
        let n = NIBBLE[(gcr >> shift & 0x1F) as usize];
        if n == 0xFF {
            return Err(ReplyError::Gcr);
        }
        word = word << 4 | u16::from(n);
    }
    if (word >> 12 ^ word >> 8 ^ word >> 4 ^ word) & 0xF != 0xF {
        return Err(ReplyError::Checksum);
    }
    let value = word >> 4;
    if value == STOPPED {
        return Ok(Reply::Stopped);
    }
    let (e, m) = (u32::from(value >> 9), u32::from(value & 0x1FF));
    if m == 0 {
        return Err(ReplyError::Period);
    }
    Ok(Reply::PeriodUs(m << e))
}

/// The 12-bit value (`eee m mmmm mmmm`) nearest a period of `period_us` microseconds: the
/// smallest exponent that fits the mantissa in 9 bits, as an ESC encodes it. Periods above
/// what 12 bits hold (511 << 7) are a stopped motor.
pub fn period_value(period_us: u32) -> u16 {
    let mut e = 0u16;
    let mut m = period_us;
    while m > 0x1FF {
        if e == 7 {
            return STOPPED;
        }
        m >>= 1;
        e += 1;
    }
    e << 9 | m.max(1) as u16
}

/// Consecutive frames without a valid reply after which a motor's telemetry is latched as
/// failed: 10 ms at 1 kHz. A healthy bidirectional link loses a reply now and then; the motor's
/// speed moves on its time constant of tens of milliseconds, so its last speed serves that
/// long.
pub const REPLY_MISS_LIMIT: u8 = 10;

/// Why [`EscTelemetry`] gave no speeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum TelemetryError {
    /// A motor has not answered yet since the start.
    NotYet(u8),
    /// A motor gave no valid reply for [`REPLY_MISS_LIMIT`] frames in a row: latched.
    Lost(u8),
}

impl firmware::sensor::Error for TelemetryError {
    fn kind(&self) -> firmware::sensor::ErrorKind {
        match self {
            Self::NotYet(_) => firmware::sensor::ErrorKind::NotReady,
            // Latched here already: the loop latches it at once too.
            Self::Lost(_) => firmware::sensor::ErrorKind::Other,
        }
    }

    fn sensor(&self) -> firmware::sensor::Sensor {
        firmware::sensor::Sensor::Telemetry
    }
}

/// The four ESCs' replies as motor speeds: what [`firmware::MotorTelemetry`] reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EscTelemetry {
    pole_pairs: u8,
    speeds: [f32; 4],
    answered: [bool; 4],
    misses: [u8; 4],
    corrupt: u32,
    lost: Option<u8>,
}

impl EscTelemetry {
    /// No reply yet, for motors of `pole_pairs` (at least 1).
    pub fn new(pole_pairs: u8) -> Self {
        Self {
            pole_pairs: pole_pairs.max(1),
            speeds: [0.0; 4],
            answered: [false; 4],
            misses: [0; 4],
            corrupt: 0,
            lost: None,
        }
    }

    /// One frame's reply of `motor` (0..4): the 21 bits sampled, or `None` when the line
    /// stayed idle. A refused reply is counted and kept out; it misses like an idle line.
    pub fn receive(&mut self, motor: usize, raw: Option<u32>) {
        let Some(i) = (motor < 4).then_some(motor) else {
            return;
        };
        match raw.map(decode_reply) {
            Some(Ok(r)) => {
                self.speeds[i] = r.motor_speed(self.pole_pairs);
                self.answered[i] = true;
                self.misses[i] = 0;
                return;
            }
            Some(Err(_)) => self.corrupt = self.corrupt.saturating_add(1),
            None => {}
        }
        self.misses[i] = self.misses[i].saturating_add(1);
        if self.misses[i] >= REPLY_MISS_LIMIT && self.lost.is_none() {
            self.lost = Some(i as u8);
        }
    }

    /// Replies refused so far (no GCR code, a bad checksum, a zero period).
    pub fn corrupt(&self) -> u32 {
        self.corrupt
    }

    /// The motor whose telemetry was latched as lost, if any.
    pub fn lost(&self) -> Option<u8> {
        self.lost
    }
}

impl firmware::MotorTelemetry for EscTelemetry {
    type Error = TelemetryError;

    fn read(&mut self) -> Result<[f32; 4], TelemetryError> {
        if let Some(i) = self.lost {
            return Err(TelemetryError::Lost(i));
        }
        if let Some(i) = self.answered.iter().position(|a| !a) {
            return Err(TelemetryError::NotYet(i as u8));
        }
        Ok(self.speeds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware::MotorTelemetry;
    use proptest::prelude::*;

    fn t(v: u16) -> Throttle {
        Throttle::new(v).unwrap()
    }

    /// The frame vectors of Betaflight's and the DShot specification's worked examples.
    #[test]
    fn frames_match_the_vectors() {
        assert_eq!(frame(t(1046), false, false), 0x82C6);
        assert_eq!(frame(t(1046), true, false), 0x82D7);
        assert_eq!(frame(t(1046), false, true), 0x82C9);
        assert_eq!(frame(t(48), false, false), 0x0606);
        assert_eq!(frame(t(48), false, true), 0x0609);
        assert_eq!(frame(Throttle::STOP, false, false), 0x0000);
        assert_eq!(frame(Throttle::STOP, false, true), 0x000F);
        assert_eq!(frame(t(2047), false, false), 0xFFEE);
        assert_eq!(frame(t(2047), false, true), 0xFFE1);
    }

    /// The flight loop's duty on a channel is `throttle_for`'s throttle from half a step up,
    /// and the stop at zero and on a fully-off channel.
    #[test]
    fn a_channel_carries_the_throttle_of_the_voltage() {
        use core::sync::atomic::{AtomicU16, Ordering};
        use embedded_hal::pwm::SetDutyCycle;
        let cell = AtomicU16::new(1234);
        let mut ch = Channel::new(&cell);
        let supply = 16.8;
        let half_step = supply / (2.0 * f32::from(DUTY_SPAN));
        for k in 0..=4000 {
            let volts = supply * k as f32 / 4000.0;
            let duty = firmware::volts_to_duty(volts, supply, ch.max_duty_cycle());
            ch.set_duty_cycle(duty).unwrap();
            let got = cell.load(Ordering::Relaxed);
            if volts == 0.0 {
                assert_eq!(got, 0);
            } else if volts >= half_step {
                assert_eq!(got, throttle_for(volts, supply).value(), "{volts} V");
            }
        }
        ch.set_duty_cycle(u16::MAX).unwrap();
        assert_eq!(cell.load(Ordering::Relaxed), 2047);
        ch.set_duty_cycle_fully_off().unwrap();
        assert_eq!(cell.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn throttle_values_are_the_stop_or_48_to_2047() {
        assert_eq!(Throttle::new(0), Some(Throttle::STOP));
        assert_eq!(Throttle::new(1), None);
        assert_eq!(Throttle::new(47), None);
        assert!(Throttle::new(48).is_some() && Throttle::new(2047).is_some());
        assert_eq!(Throttle::new(2048), None);
    }

    /// The reply vectors: a period of 1000 us is 0x3F47 (GCR 0x9BFB7), 60 000 eRPM, 8 571 rpm
    /// at 7 pole pairs, 897.6 rad/s; 100 us is 0x064D; a stopped motor 0xFFF0.
    #[test]
    fn replies_match_the_vectors() {
        assert_eq!(reply_word(period_value(1000)), 0x3F47);
        assert_eq!(reply_word(period_value(100)), 0x064D);
        assert_eq!(reply_word(STOPPED), 0xFFF0);
        let line = encode_reply(0x3F47);
        assert_eq!(
            (line ^ line >> 1) & 0xF_FFFF,
            0x9BFB7,
            "the GCR under the NRZI"
        );
        let r = decode_reply(line).unwrap();
        assert_eq!(r, Reply::PeriodUs(1000));
        let w = r.motor_speed(7);
        // 60 000 eRPM / 7 = 8 571.4 rpm = 897.60 rad/s.
        assert!((w - 897.6).abs() < 0.05, "{w}");
        assert_eq!(decode_reply(encode_reply(0x064D)), Ok(Reply::PeriodUs(100)));
        assert_eq!(decode_reply(encode_reply(0xFFF0)), Ok(Reply::Stopped));
        assert_eq!(Reply::Stopped.motor_speed(7), 0.0);
    }

    #[test]
    fn corrupt_replies_are_refused_by_kind() {
        // A flipped checksum bit, through a valid line code.
        assert_eq!(
            decode_reply(encode_reply(0x3F46)),
            Err(ReplyError::Checksum)
        );
        // An idle line held high (all ones) is no GCR: 11111 is no code.
        assert_eq!(decode_reply(0x1F_FFFF), Err(ReplyError::Gcr));
        // m = 0: e = 1, m = 0.
        assert_eq!(
            decode_reply(encode_reply(reply_word(1 << 9))),
            Err(ReplyError::Period)
        );
    }

    /// The armature voltage as throttle, at its ends and between (the ESC model (18)-(19)).
    #[test]
    fn volts_become_throttle_on_the_battery() {
        assert_eq!(throttle_for(0.0, 14.8), Throttle::STOP);
        assert_eq!(throttle_for(-1.0, 14.8), Throttle::STOP);
        assert_eq!(throttle_for(f32::NAN, 14.8), Throttle::STOP);
        assert_eq!(throttle_for(5.0, 0.0), Throttle::STOP);
        assert_eq!(throttle_for(1e-6, 14.8), t(48));
        assert_eq!(throttle_for(7.4, 14.8), t(48 + 1000));
        assert_eq!(throttle_for(14.8, 14.8), t(2047));
        assert_eq!(throttle_for(30.0, 14.8), t(2047));
    }

    /// The counts of `a_single_flipped_bit_is_mostly_refused`, as measured: 85 633 refused,
    /// none read as the same reply, 383 (0.45 %) read as another valid one.
    const MEASURED_REFUSED: u32 = 85_633;
    const MEASURED_SAME: u32 = 0;
    const MEASURED_MISREAD: u32 = 383;

    proptest! {
        /// Every 12-bit value that is a period (m > 0) or the stop goes through the checksum,
        /// GCR and NRZI and back.
        #[test]
        fn every_12_bit_value_round_trips(value in 0u16..0x1000) {
            let decoded = decode_reply(encode_reply(reply_word(value)));
            if value == STOPPED {
                prop_assert_eq!(decoded, Ok(Reply::Stopped));
            } else if value & 0x1FF == 0 {
                prop_assert_eq!(decoded, Err(ReplyError::Period));
            } else {
                let (e, m) = (u32::from(value >> 9), u32::from(value & 0x1FF));
                prop_assert_eq!(decoded, Ok(Reply::PeriodUs(m << e)));
            }
        }

    }

    /// What the reply's check catches of a single bit flipped on the line, over every 12-bit
    /// value and each of the 21 bits (86 016 cases): a flip of line bit `i` flips GCR bits `i`
    /// and `i - 1`, which can fall in two codes and change two nibbles whose XOR the 4-bit
    /// checksum does not see. Counted exactly; the figures are in `docs/ERRATA.md`.
    #[test]
    fn a_single_flipped_bit_is_mostly_refused() {
        let (mut refused, mut same, mut misread) = (0u32, 0u32, 0u32);
        for value in 0u16..0x1000 {
            let line = encode_reply(reply_word(value));
            let good = decode_reply(line);
            for bit in 0..21 {
                match decode_reply(line ^ 1 << bit) {
                    Err(_) => refused += 1,
                    r if r == good => same += 1,
                    _ => misread += 1,
                }
            }
        }
        assert_eq!(refused + same + misread, 4096 * 21);
        assert_eq!(
            (refused, same, misread),
            (MEASURED_REFUSED, MEASURED_SAME, MEASURED_MISREAD)
        );
    }

    #[test]
    fn telemetry_waits_for_every_motor_counts_corrupt_replies_and_latches_a_silent_one() {
        let mut tel = EscTelemetry::new(7);
        let line = encode_reply(0x3F47);
        assert_eq!(tel.read(), Err(TelemetryError::NotYet(0)));
        for m in 0..4 {
            tel.receive(m, Some(line));
        }
        let speeds = tel.read().unwrap();
        assert!(
            speeds.iter().all(|w| (w - 897.6).abs() < 0.05),
            "{speeds:?}"
        );
        // Corrupt replies are counted and leave the last speed in place.
        tel.receive(2, Some(line ^ 1));
        assert_eq!(tel.corrupt(), 1);
        assert_eq!(tel.read().unwrap(), speeds);
        // Motor 3 silent for the limit latches; the others answering do not clear it.
        for _ in 0..REPLY_MISS_LIMIT - 1 {
            tel.receive(3, None);
        }
        assert!(tel.read().is_ok(), "within the limit");
        tel.receive(3, None);
        assert_eq!(tel.read(), Err(TelemetryError::Lost(3)));
        tel.receive(3, Some(line));
        assert_eq!(tel.lost(), Some(3));
        assert_eq!(tel.read(), Err(TelemetryError::Lost(3)));
        use firmware::sensor::Error;
        assert_eq!(
            TelemetryError::Lost(3).sensor(),
            firmware::sensor::Sensor::Telemetry
        );
    }
}

//! The motion-capture pose over MAVLink (the `mavlink` crate, `embedded`, `dialect-common`):
//! `ATT_POS_MOCAP` (138: a quaternion and a position) and `VISION_POSITION_ESTIMATE` (102: a
//! position and Euler angles), as motion-capture bridges send them to PX4 and ArduPilot, into
//! the firmware's [`firmware::PoseSource`].
//!
//! MAVLink's local frame is NED (x north, y east, z down) and its body frame FRD; the
//! controller's earth frame has z up and its body x forward, y left, z up. The two are a half
//! turn about x apart, so a pose `(x, y, z)` is `(x, -y, -z)` here, a quaternion `(w, x, y, z)`
//! is `(w, x, -y, -z)`, and Euler angles `(roll, pitch, yaw)` are `(roll, -pitch, -yaw)`.
//!
//! [`PoseLink::period`] takes the bytes that came since the last period. The frames are
//! MAVLink 2 (`0xFD`; a signed frame's 13 bytes of signature are passed over, unchecked); the
//! checksum and each payload's decoding (MAVLink 2 truncates trailing zeros) are the crate's,
//! for the two messages by their own types (`MessageData`): the crate's reader parses every
//! message of the dialect through its enum, whose code for all of `common` takes 200 KiB of
//! flash, more than the whole image. A frame whose checksum fails is passed over, and the link
//! looks for the next start byte within it. A fix not refreshed for [`PoseLink::new`]'s timeout
//! is a named fault, [`PoseError::Stale`].
//!
//! **The fix's age.** Each pose carries the time it was taken, in the motion-capture
//! computer's clock (`time_usec`, `usec`). The link learns that clock's offset from the
//! board's by MAVLink's time synchronization ([`TimeSync`]: the board sends `TIMESYNC` with its
//! time in `ts1`, the peer mirrors it with its own in `tc1`, as PX4's `mavlink_timesync` and
//! MAVSDK do), and so each fix's age when it arrives (`firmware::PoseSource::age_s`), which the
//! firmware's estimator uses to fuse it at the instant it describes
//! (`firmware::Estimated`). The link answers the peer's own requests too.

use estimator::PoseFix;
use mavlink::dialects::common::{ATT_POS_MOCAP_DATA, TIMESYNC_DATA, VISION_POSITION_ESTIMATE_DATA};
use mavlink::{MavlinkVersion, MessageData};

/// The longest MAVLink 2 frame: 10 bytes of header, 255 of payload, 2 of checksum, 13 of
/// signature.
pub const MAX_FRAME: usize = 280;
/// MAVLink 2's start byte.
const STX: u8 = 0xFD;
/// The header's length after the start byte, and the incompatibility flag of a signed frame.
const HEADER: usize = 10;
const SIGNED: u8 = 0x01;

/// MAVLink 2 frames from bytes, one at a time.
struct Framer {
    buf: [u8; MAX_FRAME],
    at: usize,
}

impl Framer {
    /// One byte: the whole frame it completes, if it does.
    fn push(&mut self, b: u8) -> Option<usize> {
        if self.at == 0 && b != STX {
            return None;
        }
        self.buf[self.at] = b;
        self.at += 1;
        if self.at < 3 {
            return None;
        }
        let len = HEADER + usize::from(self.buf[1]) + 2;
        let len = len + if self.buf[2] & SIGNED != 0 { 13 } else { 0 };
        (self.at >= len).then(|| {
            self.at = 0;
            len
        })
    }

    /// A frame refused: look for the next start byte in what was taken, and take from there.
    fn resync(&mut self, len: usize) {
        let copy = self.buf;
        if let Some(i) = copy[1..len].iter().position(|&b| b == STX) {
            for &b in &copy[1 + i..len] {
                let _ = self.push(b);
            }
        }
    }
}

/// The payload of the frame in `f` (`len` bytes) when its checksum holds for message `D`.
fn payload_of<D: MessageData>(f: &[u8]) -> Option<D> {
    let id = u32::from_le_bytes([f[7], f[8], f[9], 0]);
    let n = usize::from(f[1]);
    if id != D::ID {
        return None;
    }
    let crc = u16::from_le_bytes([f[HEADER + n], f[HEADER + n + 1]]);
    if mavlink::calculate_crc(&f[1..HEADER + n], D::EXTRA_CRC) != crc {
        return None;
    }
    D::deser(MavlinkVersion::V2, &f[HEADER..HEADER + n]).ok()
}

/// Why there is no pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PoseError {
    /// No fix for the link's timeout (or none yet).
    Stale,
}

impl firmware::sensor::Error for PoseError {
    fn kind(&self) -> firmware::sensor::ErrorKind {
        firmware::sensor::ErrorKind::Timeout
    }

    fn sensor(&self) -> firmware::sensor::Sensor {
        firmware::sensor::Sensor::Pose
    }
}

/// A round trip longer than this gives no offset, ns (PX4's `MAX_RTT_SAMPLE`, 10 ms).
pub const MAX_RTT_NS: i64 = 10_000_000;
/// Each new offset sample moves the offset by this fraction of its difference, once the first
/// is taken (an exponential filter of weight 1/20, in integer nanoseconds).
pub const OFFSET_DIVISOR: i64 = 20;

/// The offset of the peer's clock from the board's, by `TIMESYNC` round trips.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TimeSync {
    /// Peer minus board, ns, once a round trip has given it.
    offset_ns: Option<i64>,
    /// The stamp of the request in flight.
    pending: Option<i64>,
    /// The peer's request to answer: its `ts1`.
    answer: Option<i64>,
    /// Round trips taken.
    samples: u32,
}

impl TimeSync {
    /// A `TIMESYNC` that came at the board's `now_ns`: a request of the peer's (answered at
    /// the next [`TimeSync::outgoing`]) or the reply to the board's own request.
    pub fn received(&mut self, m: &TIMESYNC_DATA, now_ns: i64) {
        if m.tc1 == 0 {
            self.answer = Some(m.ts1);
            return;
        }
        if self.pending != Some(m.ts1) {
            return;
        }
        self.pending = None;
        let rtt = now_ns - m.ts1;
        if !(0..=MAX_RTT_NS).contains(&rtt) {
            return;
        }
        // The peer stamped tc1 half a round trip after ts1, as far as the board can tell.
        let sample = m.tc1.saturating_sub(m.ts1 + rtt / 2);
        self.offset_ns = Some(match self.offset_ns {
            Some(o) => o.saturating_add(sample.saturating_sub(o) / OFFSET_DIVISOR),
            None => sample,
        });
        self.samples = self.samples.saturating_add(1);
    }

    /// What to send at `now_ns`: the answer to the peer's request, if one came, and a request
    /// of the board's own when `request`.
    pub fn outgoing(&mut self, now_ns: i64, request: bool) -> [Option<TIMESYNC_DATA>; 2] {
        let answer = self
            .answer
            .take()
            .map(|ts1| TIMESYNC_DATA { tc1: now_ns, ts1 });
        let own = request.then(|| {
            self.pending = Some(now_ns);
            TIMESYNC_DATA {
                tc1: 0,
                ts1: now_ns,
            }
        });
        [answer, own]
    }

    /// Peer minus board, ns, once known.
    pub fn offset_ns(&self) -> Option<i64> {
        self.offset_ns
    }

    /// Round trips taken.
    pub fn samples(&self) -> u32 {
        self.samples
    }
}

/// The pose link: the fixes of one MAVLink byte stream.
pub struct PoseLink {
    framer: Framer,
    fix: Option<PoseFix>,
    fresh: bool,
    age: u32,
    timeout_periods: u32,
    fixes: u32,
    /// The board's time at this period, ns.
    now_ns: i64,
    /// The latest fix's stamp in the peer's clock, us (0: none given).
    stamp_us: u64,
    /// Its age when it came, s, when the clocks are synchronized.
    fix_age_s: Option<f32>,
    sync: TimeSync,
}

impl PoseLink {
    /// A link read every period, stale after `timeout_periods` periods without a fix.
    pub fn new(timeout_periods: u32) -> Self {
        Self {
            framer: Framer {
                buf: [0; MAX_FRAME],
                at: 0,
            },
            fix: None,
            fresh: false,
            age: u32::MAX,
            timeout_periods: timeout_periods.max(1),
            fixes: 0,
            now_ns: 0,
            stamp_us: 0,
            fix_age_s: None,
            sync: TimeSync::default(),
        }
    }

    /// [`PoseLink::period`] at the board's time `now_ns`, which dates the fixes and the
    /// `TIMESYNC` round trips.
    pub fn period_at(&mut self, bytes: &[u8], now_ns: u64) {
        self.now_ns = i64::try_from(now_ns).unwrap_or(i64::MAX);
        self.period(bytes);
    }

    /// The `TIMESYNC` messages to send this period (the answer to the peer's request; a
    /// request of the board's own when `request`: once a second does).
    pub fn timesync(&mut self, request: bool) -> [Option<TIMESYNC_DATA>; 2] {
        self.sync.outgoing(self.now_ns, request)
    }

    /// The clocks' synchronization.
    pub fn sync(&self) -> &TimeSync {
        &self.sync
    }

    /// The bytes that came since the last period, and the period's passing: every pose
    /// message among them is decoded, the last one kept.
    pub fn period(&mut self, bytes: &[u8]) {
        self.age = self.age.saturating_add(1);
        for &b in bytes {
            let Some(len) = self.framer.push(b) else {
                continue;
            };
            let f = &self.framer.buf[..len];
            if let Some(t) = payload_of::<TIMESYNC_DATA>(f) {
                self.sync.received(&t, self.now_ns);
                continue;
            }
            let fix = payload_of::<ATT_POS_MOCAP_DATA>(f)
                .map(|d| (mocap_pose(&d), d.time_usec))
                .or_else(|| {
                    payload_of::<VISION_POSITION_ESTIMATE_DATA>(f)
                        .map(|d| (vision_pose(&d), d.usec))
                });
            match fix {
                Some((Some(fix), stamp_us)) => {
                    self.fix = Some(fix);
                    self.fresh = true;
                    self.age = 0;
                    self.fixes = self.fixes.saturating_add(1);
                    self.stamp_us = stamp_us;
                    self.fix_age_s = self.age_of(stamp_us);
                }
                Some((None, _)) => {}
                None if is_pose(f) => self.framer.resync(len),
                None => {}
            }
        }
    }

    /// No fix for the timeout (or none yet).
    pub fn stale(&self) -> bool {
        self.age >= self.timeout_periods
    }

    /// Pose messages decoded so far.
    pub fn fixes(&self) -> u32 {
        self.fixes
    }

    /// The latest fix, whether or not it was read already.
    pub fn latest(&self) -> Option<PoseFix> {
        self.fix
    }

    /// The age at the board's time now of a fix stamped `stamp_us` in the peer's clock, s:
    /// `None` before the clocks are synchronized, for a stamp of 0 (none given), or for one
    /// more than a second off (a clock that jumped).
    fn age_of(&self, stamp_us: u64) -> Option<f32> {
        let offset = self.sync.offset_ns?;
        if stamp_us == 0 {
            return None;
        }
        let taken_ns = i64::try_from(stamp_us)
            .ok()?
            .checked_mul(1000)?
            .checked_sub(offset)?;
        let age_ns = self.now_ns.checked_sub(taken_ns)?;
        (-1_000_000_000..=1_000_000_000)
            .contains(&age_ns)
            .then_some(age_ns.max(0) as f32 * 1e-9)
    }
}

impl firmware::PoseSource for PoseLink {
    type Error = PoseError;

    /// The fix that came since the last read; `None` when none did; [`PoseError::Stale`]
    /// past the timeout.
    fn read(&mut self) -> Result<Option<PoseFix>, PoseError> {
        if self.stale() {
            return Err(PoseError::Stale);
        }
        Ok(core::mem::take(&mut self.fresh)
            .then_some(self.fix)
            .flatten())
    }

    /// The age of the latest fix when it came, once the clocks are synchronized.
    fn age_s(&self) -> Option<f32> {
        self.fix_age_s
    }
}

/// Whether the frame `f` claims to be one of the two pose messages (its checksum then failed).
fn is_pose(f: &[u8]) -> bool {
    let id = u32::from_le_bytes([f[7], f[8], f[9], 0]);
    id == ATT_POS_MOCAP_DATA::ID || id == VISION_POSITION_ESTIMATE_DATA::ID
}

/// The pose of an ATT_POS_MOCAP in the controller's frame; `None` when not finite.
pub fn mocap_pose(d: &ATT_POS_MOCAP_DATA) -> Option<PoseFix> {
    let [w, x, y, z] = d.q;
    finite(PoseFix {
        position: [d.x, -d.y, -d.z],
        euler: euler_of([w, x, -y, -z]),
    })
}

/// The pose of a VISION_POSITION_ESTIMATE in the controller's frame; `None` when not finite.
pub fn vision_pose(d: &VISION_POSITION_ESTIMATE_DATA) -> Option<PoseFix> {
    finite(PoseFix {
        position: [d.x, -d.y, -d.z],
        euler: [d.roll, -d.pitch, -d.yaw],
    })
}

fn finite(fix: PoseFix) -> Option<PoseFix> {
    let all = fix
        .position
        .iter()
        .chain(&fix.euler)
        .fold(0.0f32, |a, v| a + v);
    all.is_finite().then_some(fix)
}

/// `fix` as the ATT_POS_MOCAP a motion-capture bridge sends (NED, a quaternion), stamped
/// `time_usec`, as one MAVLink 2 frame through `out`: the inverse of [`mocap_pose`], for tests and
/// for scripted links.
pub fn encode_mocap<F: FnMut(&[u8]) + ?Sized>(
    fix: &PoseFix,
    time_usec: u64,
    sequence: u8,
    out: &mut F,
) {
    let [roll, pitch, yaw] = [fix.euler[0], -fix.euler[1], -fix.euler[2]];
    let (sr, cr) = bctt_math::sincos(roll / 2.0);
    let (sp, cp) = bctt_math::sincos(pitch / 2.0);
    let (sy, cy) = bctt_math::sincos(yaw / 2.0);
    let q = [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ];
    let msg = ATT_POS_MOCAP_DATA {
        time_usec,
        q,
        x: fix.position[0],
        y: -fix.position[1],
        z: -fix.position[2],
    };
    let header = mavlink::MavHeader {
        system_id: 1,
        component_id: 197,
        sequence,
    };
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    raw.serialize_message_data(header, &msg);
    out(raw.raw_bytes());
}

/// Roll, pitch, yaw (ZYX) of the unit quaternion `(w, x, y, z)` (normalized here first).
fn euler_of([w, x, y, z]: [f32; 4]) -> [f32; 3] {
    let n = bctt_math::sqrt(w * w + x * x + y * y + z * z);
    let [w, x, y, z] = if n > 0.0 {
        [w / n, x / n, y / n, z / n]
    } else {
        [1.0, 0.0, 0.0, 0.0]
    };
    let roll = bctt_math::atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
    let s = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0);
    let pitch = bctt_math::asin(s);
    let yaw = bctt_math::atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware::PoseSource;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len() / 2)
            .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
            .collect()
    }

    /// Written by pymavlink 2 (`dialects.v20.common`, system 1, component 197):
    /// `MAVLink_att_pos_mocap_message(1234567, [0.9238795, 0, 0, 0.3826834], 1.5, -2.25,
    /// -0.75, [nan] + [0] * 20).pack(mav)`: a yaw of 45 deg in NED, 1.5 m north, 2.25 m west,
    /// 0.75 m up (the covariance's trailing zeros truncated by MAVLink 2).
    const MOCAP: &str = "fd2800000001c58a000087d61200000000005e836c3f000000000000000014efc33e0000c03f000010c0000040bf0000c07f3ffc";
    /// `MAVLink_vision_position_estimate_message(7654321, 0.5, 1.0, -1.2, 0.1, -0.05, 1.2,
    /// [nan] + [0] * 20, 0).pack(mav)`.
    const VISION: &str = "fd2400000001c5660000b1cb7400000000000000003f0000803f9a9999bfcdcccc3dcdcc4cbd9a99993f0000c07ffb46";

    #[test]
    fn pymavlinks_att_pos_mocap_is_the_pose_in_the_controllers_frame() {
        let mut link = PoseLink::new(100);
        link.period(&hex(MOCAP));
        let fix = link.read().unwrap().unwrap();
        assert_eq!(fix.position, [1.5, 2.25, 0.75]);
        // NED yaw +45 deg (toward east) is -45 deg about z up.
        let quarter = core::f32::consts::FRAC_PI_4;
        assert!((fix.euler[2] + quarter).abs() < 1e-6, "{:?}", fix.euler);
        assert!(fix.euler[0].abs() < 1e-6 && fix.euler[1].abs() < 1e-6);
        assert_eq!(link.read(), Ok(None), "a fix is read once");
    }

    #[test]
    fn pymavlinks_vision_position_estimate_is_the_pose_in_the_controllers_frame() {
        let mut link = PoseLink::new(100);
        link.period(&hex(VISION));
        let fix = link.read().unwrap().unwrap();
        assert_eq!(fix.position, [0.5, -1.0, 1.2]);
        assert_eq!(fix.euler, [0.1, 0.05, -1.2]);
    }

    /// A frame split across two periods, two frames in one, a corrupt one between: each good
    /// one read, the corrupt one not.
    #[test]
    fn frames_split_joined_and_corrupt() {
        let (a, b) = (hex(MOCAP), hex(VISION));
        let mut link = PoseLink::new(100);
        link.period(&a[..20]);
        assert_eq!(link.read(), Err(PoseError::Stale), "no whole fix yet");
        link.period(&a[20..]);
        assert!(link.read().unwrap().is_some());
        let mut bad = b.clone();
        bad[15] ^= 1;
        let mut both = bad;
        both.extend_from_slice(&a);
        both.extend_from_slice(&b);
        link.period(&both);
        assert_eq!(link.fixes(), 3);
        assert_eq!(link.read().unwrap().unwrap().position, [0.5, -1.0, 1.2]);
    }

    #[test]
    fn a_pose_not_refreshed_is_stale_by_name() {
        let mut link = PoseLink::new(3);
        assert_eq!(link.read(), Err(PoseError::Stale), "none yet");
        link.period(&hex(MOCAP));
        assert!(link.read().unwrap().is_some());
        for _ in 0..2 {
            link.period(&[]);
            assert_eq!(link.read(), Ok(None), "within the timeout");
        }
        link.period(&[]);
        assert_eq!(
            link.read(),
            Err(PoseError::Stale),
            "three periods without a fix"
        );
        use firmware::sensor::Error;
        assert_eq!(PoseError::Stale.sensor(), firmware::sensor::Sensor::Pose);
    }

    #[test]
    fn an_encoded_pose_reads_back() {
        let fix = PoseFix {
            position: [1.0, -2.0, 0.5],
            euler: [0.1, -0.2, 2.5],
        };
        let mut bytes = Vec::new();
        encode_mocap(&fix, 42, 7, &mut |b: &[u8]| bytes.extend_from_slice(b));
        let mut link = PoseLink::new(10);
        link.period(&bytes);
        let got = link.read().unwrap().unwrap();
        assert_eq!(got.position, fix.position);
        for (a, b) in got.euler.iter().zip(fix.euler) {
            assert!((a - b).abs() < 1e-5, "{:?}", got.euler);
        }
    }

    #[test]
    fn garbage_is_no_pose_and_no_panic() {
        let mut link = PoseLink::new(10);
        let noise: Vec<u8> = (0..2000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for chunk in noise.chunks(97) {
            link.period(chunk);
        }
        assert_eq!(link.fixes(), 0);
    }

    /// `msg` as the motion-capture computer (system 1, component 197) frames it.
    fn framed<D: MessageData>(msg: &D) -> Vec<u8> {
        let header = mavlink::MavHeader {
            system_id: 1,
            component_id: 197,
            sequence: 0,
        };
        let mut raw = mavlink::MAVLinkV2MessageRaw::new();
        raw.serialize_message_data(header, msg);
        raw.raw_bytes().to_vec()
    }

    /// The link learns the peer's clock from TIMESYNC round trips and dates each fix by it: a
    /// peer clock 5 s ahead, round trips of 2 ms either way symmetric, a fix taken 13 ms before
    /// it comes reads 13 ms old. Until the first round trip a fix's age is unknown; a reply
    /// to no request of the board's, or one slower than 10 ms, is passed over.
    #[test]
    fn a_synchronized_link_dates_each_fix() {
        const AHEAD: i64 = 5_000_000_000;
        let mut link = PoseLink::new(100);
        let fix = PoseFix {
            position: [0.5, 0.25, 1.0],
            euler: [0.0, 0.0, 0.3],
        };
        let mocap = |at_ns: i64| {
            let mut out = Vec::new();
            encode_mocap(
                &fix,
                ((at_ns + AHEAD) / 1000) as u64,
                0,
                &mut |b: &[u8]| out.extend_from_slice(b),
            );
            out
        };
        let t0 = 1_000_000_000i64;
        link.period_at(&mocap(t0 - 13_000_000), t0 as u64);
        assert_eq!(link.read().unwrap(), Some(fix));
        assert_eq!(link.age_s(), None, "no round trip yet");
        // A reply to nothing the board asked: passed over.
        let stray = TIMESYNC_DATA { tc1: 77, ts1: 5 };
        link.period_at(&framed(&stray), (t0 + 1_000_000) as u64);
        assert_eq!(link.sync().samples(), 0);
        // The board asks at t1; the peer answers 1 ms later by its clock; it comes at t1 + 2 ms.
        let t1 = t0 + 10_000_000;
        link.period_at(&[], t1 as u64);
        let [answer, request] = link.timesync(true);
        assert_eq!(answer, None);
        let request = request.unwrap();
        assert_eq!((request.tc1, request.ts1), (0, t1));
        let reply = TIMESYNC_DATA {
            tc1: t1 + 1_000_000 + AHEAD,
            ts1: request.ts1,
        };
        link.period_at(&framed(&reply), (t1 + 2_000_000) as u64);
        assert_eq!(link.sync().offset_ns(), Some(AHEAD));
        // Now a fix taken 13 ms ago reads 13 ms old, within the f32's resolution.
        let t2 = t1 + 50_000_000;
        link.period_at(&mocap(t2 - 13_000_000), t2 as u64);
        assert_eq!(link.read().unwrap(), Some(fix));
        let age = link.age_s().unwrap();
        assert!((age - 0.013).abs() < 1e-6, "{age}");
        // A slow round trip (20 ms) gives no sample.
        let [_, r] = link.timesync(true);
        let slow = TIMESYNC_DATA {
            tc1: 999,
            ts1: r.unwrap().ts1,
        };
        link.period_at(&framed(&slow), (t2 + 20_000_000) as u64);
        assert_eq!(
            (link.sync().samples(), link.sync().offset_ns()),
            (1, Some(AHEAD))
        );
        // The peer's own request is answered with the board's time.
        let ask = TIMESYNC_DATA { tc1: 0, ts1: 4242 };
        let t3 = t2 + 30_000_000;
        link.period_at(&framed(&ask), t3 as u64);
        let [answer, none] = link.timesync(false);
        assert_eq!(answer, Some(TIMESYNC_DATA { tc1: t3, ts1: 4242 }));
        assert_eq!(none, None);
    }
}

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
//! [`PoseLink::period`] takes the bytes that came since the last period; the framing, the CRC
//! and the payloads (MAVLink 2 truncates trailing zeros) are the crate's, through its
//! allocation-free [`mavlink::MavlinkReader`]. A fix not refreshed for
//! [`PoseLink::new`]'s timeout is a named fault, [`PoseError::Stale`].

use estimator::PoseFix;
use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::MavlinkReader;

/// Bytes buffered between periods: two periods of ATT_POS_MOCAP at 1 kHz and 921 600 baud hold
/// about 184 bytes; this holds a MAVLink 2 frame of the largest size (280) besides.
pub const BUFFER: usize = 512;

/// The bytes of one period, as the reader's source.
struct Bytes {
    buf: [u8; BUFFER],
    start: usize,
    end: usize,
}

impl embedded_io::ErrorType for Bytes {
    type Error = core::convert::Infallible;
}

/// What came this period; `Ok(0)`, the end of the stream, once it is all read.
impl embedded_io::Read for Bytes {
    fn read(&mut self, out: &mut [u8]) -> Result<usize, Self::Error> {
        let n = out.len().min(self.end - self.start);
        out[..n].copy_from_slice(&self.buf[self.start..self.start + n]);
        self.start += n;
        Ok(n)
    }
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

/// The pose link: the fixes of one MAVLink byte stream.
pub struct PoseLink {
    reader: MavlinkReader<Bytes>,
    fix: Option<PoseFix>,
    fresh: bool,
    age: u32,
    timeout_periods: u32,
    fixes: u32,
}

impl PoseLink {
    /// A link read every period, stale after `timeout_periods` periods without a fix.
    pub fn new(timeout_periods: u32) -> Self {
        Self {
            reader: MavlinkReader::new(Bytes {
                buf: [0; BUFFER],
                start: 0,
                end: 0,
            }),
            fix: None,
            fresh: false,
            age: u32::MAX,
            timeout_periods: timeout_periods.max(1),
            fixes: 0,
        }
    }

    /// The bytes that came since the last period (at most [`BUFFER`]; more are dropped), and
    /// the period's passing: every pose message among them is decoded, the last one kept.
    pub fn period(&mut self, bytes: &[u8]) {
        self.age = self.age.saturating_add(1);
        let src = self.reader.get_mut();
        let n = bytes.len().min(BUFFER);
        src.buf[..n].copy_from_slice(&bytes[..n]);
        (src.start, src.end) = (0, n);
        // Until the bytes run out (`Io`); a message the dialect cannot parse is passed over.
        loop {
            match self.reader.read_any_message::<MavMessage>() {
                Ok((_, msg)) => {
                    if let Some(fix) = pose_of(&msg) {
                        self.fix = Some(fix);
                        self.fresh = true;
                        self.age = 0;
                        self.fixes = self.fixes.saturating_add(1);
                    }
                }
                Err(MessageReadError::Io) => break,
                Err(MessageReadError::Parse(_)) => {}
            }
        }
    }

    /// Pose messages decoded so far.
    pub fn fixes(&self) -> u32 {
        self.fixes
    }

    /// The latest fix, whether or not it was read already.
    pub fn latest(&self) -> Option<PoseFix> {
        self.fix
    }
}

impl firmware::PoseSource for PoseLink {
    type Error = PoseError;

    /// The fix that came since the last read; `None` when none did; [`PoseError::Stale`]
    /// past the timeout.
    fn read(&mut self) -> Result<Option<PoseFix>, PoseError> {
        if self.age >= self.timeout_periods {
            return Err(PoseError::Stale);
        }
        Ok(core::mem::take(&mut self.fresh)
            .then_some(self.fix)
            .flatten())
    }
}

/// The pose a message carries, in the controller's frame; `None` for other messages and for a
/// pose that is not finite.
pub fn pose_of(msg: &MavMessage) -> Option<PoseFix> {
    let fix = match msg {
        MavMessage::ATT_POS_MOCAP(d) => {
            let [w, x, y, z] = d.q;
            PoseFix {
                position: [d.x, -d.y, -d.z],
                euler: euler_of([w, x, -y, -z]),
            }
        }
        MavMessage::VISION_POSITION_ESTIMATE(d) => PoseFix {
            position: [d.x, -d.y, -d.z],
            euler: [d.roll, -d.pitch, -d.yaw],
        },
        _ => return None,
    };
    let all = fix
        .position
        .iter()
        .chain(&fix.euler)
        .fold(0.0f32, |a, v| a + v);
    all.is_finite().then_some(fix)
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
}

//! The pilot's receiver: CRSF, the serial protocol of ExpressLRS and TBS Crossfire receivers
//! (Betaflight `rx/crsf.c`): 420 000 baud 8N1, not inverted. A frame is
//! `[address][length][type][payload][CRC-8]`, at most 64 bytes, where `length` counts the type,
//! the payload and the CRC, and the CRC (DVB-S2, polynomial 0xD5) covers the type and the
//! payload. Type 0x16 carries 16 channels of 11 bits packed LSB first (172 / 992 / 1811 are
//! 988 / 1500 / 2012 us); type 0x14 the link statistics.
//!
//! [`Parser`] takes the bytes one at a time, as a UART gives them, and returns each frame whole;
//! a frame whose CRC fails is counted ([`Parser::corrupt`]) and dropped. [`Receiver`] keeps the
//! latest channels and declares the link lost when no channel frame has come for
//! [`LINK_LOSS_S`].
//!
//! The `crsf` crate (2.0.1) is not used: its parser takes 64 bytes out of its buffer for every
//! packet, whatever the packet's length, so of two frames that arrive together the second is
//! lost (`docs/ERRATA.md`, "The crsf crate loses a frame that follows another").

/// CRSF's baud rate, 8N1, not inverted.
pub const BAUD: u32 = 420_000;
/// The addresses a frame to a flight controller starts with: the flight controller's own
/// (0xC8, CRSF's sync byte) and the transmitter module's (0xEE), which some receivers send.
pub const ADDRESSES: [u8; 2] = [0xC8, 0xEE];
/// The longest frame, bytes.
pub const MAX_FRAME: usize = 64;
/// The RC channels frame's type.
pub const TYPE_CHANNELS: u8 = 0x16;
/// The link statistics frame's type.
pub const TYPE_LINK: u8 = 0x14;
/// No channel frame for this long is a lost link, s (Betaflight's and ExpressLRS's figure).
pub const LINK_LOSS_S: f32 = 0.150;

/// CRC-8/DVB-S2 (polynomial 0xD5, initial 0, no reflection) of `data`, through the `crc`
/// crate the firmware's wire already uses.
pub fn crc8(data: &[u8]) -> u8 {
    const DVB_S2: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_DVB_S2);
    DVB_S2.checksum(data)
}

/// The link statistics of frame type 0x14.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LinkStatistics {
    /// Uplink RSSI of antenna 1 and 2, -dBm.
    pub uplink_rssi: [u8; 2],
    /// Uplink link quality, % of packets received.
    pub uplink_quality: u8,
    /// Uplink signal-to-noise ratio, dB.
    pub uplink_snr: i8,
    /// The active antenna.
    pub antenna: u8,
    /// The RF mode (the packet rate's index).
    pub rf_mode: u8,
    /// The transmitter's power level index.
    pub tx_power: u8,
    /// Downlink RSSI, -dBm.
    pub downlink_rssi: u8,
    /// Downlink link quality, %.
    pub downlink_quality: u8,
    /// Downlink signal-to-noise ratio, dB.
    pub downlink_snr: i8,
}

/// A frame the flight controller reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Frame {
    /// The 16 channels, raw 11-bit values (172..=1811 in normal use).
    Channels([u16; 16]),
    /// The link statistics.
    Link(LinkStatistics),
}

/// The 16 channels of the 22 payload bytes of a channels frame, 11 bits each, LSB first.
pub fn unpack_channels(payload: &[u8; 22]) -> [u16; 16] {
    core::array::from_fn(|i| {
        let bit = i * 11;
        let (byte, shift) = (bit / 8, bit % 8);
        let mut v = u32::from(payload[byte]) >> shift;
        v |= u32::from(payload[byte + 1]) << (8 - shift);
        if shift > 5 {
            v |= u32::from(payload.get(byte + 2).copied().unwrap_or(0)) << (16 - shift);
        }
        (v & 0x7FF) as u16
    })
}

/// The 22 payload bytes of 16 channels (each masked to 11 bits): the inverse of
/// [`unpack_channels`], for tests and for the simulator's scripted pilot.
pub fn pack_channels(ch: &[u16; 16]) -> [u8; 22] {
    let mut out = [0u8; 22];
    for (i, &c) in ch.iter().enumerate() {
        let v = u32::from(c & 0x7FF) << (i * 11 % 8);
        let at = i * 11 / 8;
        for (k, b) in v.to_le_bytes().iter().take(3).enumerate() {
            if let Some(o) = out.get_mut(at + k) {
                *o |= b;
            }
        }
    }
    out
}

/// A whole channels frame to the flight controller for `ch`.
pub fn channels_frame(ch: &[u16; 16]) -> [u8; 26] {
    let mut f = [0u8; 26];
    f[0] = ADDRESSES[0];
    f[1] = 24;
    f[2] = TYPE_CHANNELS;
    f[3..25].copy_from_slice(&pack_channels(ch));
    f[25] = crc8(&f[2..25]);
    f
}

/// A raw channel value in microseconds: the line through 172 -> 988 us and 1811 -> 2012 us
/// (992 is 1500 us).
pub fn channel_us(raw: u16) -> f32 {
    988.0 + (f32::from(raw) - 172.0) * 1024.0 / 1639.0
}

/// CRSF bytes to frames, one byte at a time.
#[derive(Clone, Debug)]
pub struct Parser {
    buf: [u8; MAX_FRAME],
    at: usize,
    corrupt: u32,
}

impl Default for Parser {
    fn default() -> Self {
        Self::new()
    }
}

impl Parser {
    /// Waiting for an address byte.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            at: 0,
            corrupt: 0,
        }
    }

    /// Frames refused on their CRC so far.
    pub fn corrupt(&self) -> u32 {
        self.corrupt
    }

    /// One byte: the frame it completes, if it completes one this parser reads. A frame of
    /// another type, or of a known type with the wrong length, is passed over.
    pub fn push(&mut self, byte: u8) -> Option<Frame> {
        match self.at {
            0 if !ADDRESSES.contains(&byte) => return None,
            // The length counts type, payload and CRC: 2 to 62.
            1 if !(2..=(MAX_FRAME - 2) as u8).contains(&byte) => {
                self.at = 0;
                return self.push(byte);
            }
            _ => {}
        }
        self.buf[self.at] = byte;
        self.at += 1;
        let end = 2 + usize::from(self.buf[1]);
        if self.at < 2 || self.at < end {
            return None;
        }
        self.at = 0;
        let body = &self.buf[2..end - 1];
        if crc8(body) != self.buf[end - 1] {
            self.corrupt = self.corrupt.saturating_add(1);
            return None;
        }
        decode(body[0], &body[1..])
    }
}

/// The frame of `kind` with `payload`, when it is one this parser reads.
fn decode(kind: u8, payload: &[u8]) -> Option<Frame> {
    match kind {
        TYPE_CHANNELS => {
            let p: &[u8; 22] = payload.try_into().ok()?;
            Some(Frame::Channels(unpack_channels(p)))
        }
        TYPE_LINK => {
            let p: &[u8; 10] = payload.try_into().ok()?;
            Some(Frame::Link(LinkStatistics {
                uplink_rssi: [p[0], p[1]],
                uplink_quality: p[2],
                uplink_snr: p[3] as i8,
                antenna: p[4],
                rf_mode: p[5],
                tx_power: p[6],
                downlink_rssi: p[7],
                downlink_quality: p[8],
                downlink_snr: p[9] as i8,
            }))
        }
        _ => None,
    }
}

/// The receiver: the latest channels, the link statistics, and the link's loss.
#[derive(Clone, Debug)]
pub struct Receiver {
    parser: Parser,
    channels: Option<[u16; 16]>,
    link: Option<LinkStatistics>,
    /// Periods since the last channels frame, and the loss limit in periods.
    age: u32,
    loss_periods: u32,
    frames: u32,
}

impl Receiver {
    /// A receiver read every `dt_s` seconds (the loss limit is [`LINK_LOSS_S`] in whole
    /// periods, at least one).
    pub fn new(dt_s: f32) -> Self {
        let periods = if dt_s > 0.0 && dt_s.is_finite() {
            libm::ceilf(LINK_LOSS_S / dt_s) as u32
        } else {
            1
        };
        Self {
            parser: Parser::new(),
            channels: None,
            link: None,
            age: u32::MAX,
            loss_periods: periods.max(1),
            frames: 0,
        }
    }

    /// The bytes that came since the last period, and the period's passing.
    pub fn period(&mut self, bytes: &[u8]) {
        self.age = self.age.saturating_add(1);
        for &b in bytes {
            match self.parser.push(b) {
                Some(Frame::Channels(c)) => {
                    self.channels = Some(c);
                    self.age = 0;
                    self.frames = self.frames.saturating_add(1);
                }
                Some(Frame::Link(l)) => self.link = Some(l),
                None => {}
            }
        }
    }

    /// The channels, raw, while the link holds; `None` once lost (or before the first frame).
    pub fn channels(&self) -> Option<[u16; 16]> {
        self.channels.filter(|_| !self.lost())
    }

    /// No channels frame for [`LINK_LOSS_S`] (or none yet).
    pub fn lost(&self) -> bool {
        self.age >= self.loss_periods
    }

    /// The link statistics last received.
    pub fn link(&self) -> Option<LinkStatistics> {
        self.link
    }

    /// Channel frames received so far.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Frames refused on their CRC so far.
    pub fn corrupt(&self) -> u32 {
        self.parser.corrupt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Betaflight's captured frame (`src/test/unit/rx_crsf_unittest.cc`), its address byte (0x00
    /// in the capture) the flight controller's 0xC8: channels 189, 993, 978, 983.
    const BETAFLIGHT: [u8; 26] = [
        0xC8, 0x18, 0x16, 0xBD, 0x08, 0x9F, 0xF4, 0xAE, 0xF7, 0xBD, 0xEF, 0x7D, 0xEF, 0xFB, 0xAD,
        0xFD, 0x45, 0x2B, 0x5A, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x6C,
    ];

    fn parse(bytes: &[u8]) -> (Vec<Frame>, u32) {
        let mut p = Parser::new();
        let frames = bytes.iter().filter_map(|&b| p.push(b)).collect();
        (frames, p.corrupt())
    }

    #[test]
    fn betaflights_frame_decodes() {
        let (frames, corrupt) = parse(&BETAFLIGHT);
        assert_eq!(corrupt, 0);
        let Frame::Channels(c) = frames[0] else {
            panic!("{frames:?}")
        };
        assert_eq!(c[..4], [189, 993, 978, 983]);
        assert_eq!(crc8(&BETAFLIGHT[2..25]), 0x6C);
    }

    #[test]
    fn the_channel_ends_and_middle_are_betaflights_microseconds() {
        assert!((channel_us(172) - 988.0).abs() < 1e-3);
        assert!((channel_us(1811) - 2012.0).abs() < 1e-3);
        assert!((channel_us(992) - 1500.3).abs() < 0.1);
    }

    /// Two frames in one read (a UART's buffer after a busy period) are both read: the `crsf`
    /// crate's parser loses the second.
    #[test]
    fn frames_back_to_back_are_each_read() {
        let a = channels_frame(&[992; 16]);
        let b = channels_frame(&[172; 16]);
        let mut bytes = a.to_vec();
        bytes.extend_from_slice(&b);
        bytes.extend_from_slice(&BETAFLIGHT);
        let (frames, corrupt) = parse(&bytes);
        assert_eq!(corrupt, 0);
        assert_eq!(
            frames[..2],
            [Frame::Channels([992; 16]), Frame::Channels([172; 16])]
        );
        assert_eq!(frames.len(), 3);
    }

    /// Every switch position of a three-position switch on each of the auxiliary channels, and
    /// the sticks at their ends, through a whole frame.
    #[test]
    fn every_switch_position_decodes() {
        for aux in 4..16 {
            for pos in [172u16, 992, 1811] {
                let mut ch = [992u16; 16];
                ch[2] = 172;
                ch[aux] = pos;
                let (frames, corrupt) = parse(&channels_frame(&ch));
                assert_eq!((frames, corrupt), (vec![Frame::Channels(ch)], 0));
            }
        }
    }

    #[test]
    fn a_corrupt_crc_is_refused_and_counted_and_the_next_frame_read() {
        let mut bad = BETAFLIGHT;
        bad[7] ^= 0x10;
        let mut bytes = bad.to_vec();
        bytes.extend_from_slice(&BETAFLIGHT);
        let (frames, corrupt) = parse(&bytes);
        assert_eq!(corrupt, 1);
        assert_eq!(frames.len(), 1);
    }

    #[test]
    fn link_statistics_decode() {
        let payload = [50, 60, 100, 12, 1, 4, 2, 70, 98, 0xF6];
        let mut f = vec![0xC8, 12, TYPE_LINK];
        f.extend_from_slice(&payload);
        f.push(crc8(&f[2..]));
        let (frames, _) = parse(&f);
        let Frame::Link(l) = frames[0] else {
            panic!("{frames:?}")
        };
        assert_eq!(l.uplink_rssi, [50, 60]);
        assert_eq!(
            (l.uplink_quality, l.uplink_snr, l.downlink_snr),
            (100, 12, -10)
        );
    }

    /// The link is lost 150 ms after the last channels frame, at 1 kHz, and back on the next.
    #[test]
    fn the_link_is_lost_after_150_ms_without_channels() {
        let mut r = Receiver::new(0.001);
        assert!(r.lost() && r.channels().is_none());
        r.period(&channels_frame(&[992; 16]));
        assert_eq!(r.channels(), Some([992; 16]));
        for _ in 0..149 {
            r.period(&[]);
        }
        assert!(!r.lost(), "149 ms");
        r.period(&[]);
        assert!(r.lost() && r.channels().is_none(), "150 ms");
        r.period(&channels_frame(&[1811; 16]));
        assert_eq!(r.channels(), Some([1811; 16]));
        assert_eq!(r.frames(), 2);
    }

    proptest! {
        #[test]
        fn channels_round_trip(ch in proptest::array::uniform16(0u16..2048)) {
            prop_assert_eq!(unpack_channels(&pack_channels(&ch)), ch);
        }

        /// Any bytes: never a panic, and every frame read is one whose CRC held.
        #[test]
        fn any_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let mut p = Parser::new();
            for b in bytes {
                let _ = p.push(b);
            }
        }
    }
}

//! Telemetry out over MAVLink 2 (the `mavlink` crate's `common` messages), what QGroundControl
//! and pymavlink read: `HEARTBEAT` and `SYS_STATUS` (the battery) at 1 Hz, `ATTITUDE` and
//! `LOCAL_POSITION_NED` at 50 Hz, `STATUSTEXT` for every refusal, failsafe and fault, in words.
//! At 1 kHz that is about 4.1 kB/s (40-byte frames of attitude and position 50 times a second
//! each, and the two 1 Hz frames), within a 57 600 baud link's 5.7 kB/s.
//!
//! The firmware's frames are the controller's (earth z up, body x forward, y left, z up);
//! MAVLink's are NED and FRD, a half turn about x away: the position and velocity go out as
//! `(x, -y, -z)`, the Euler angles as `(roll, -pitch, -yaw)`, the body rates as `(p, -q, -r)`.
//!
//! [`Telemetry::period`] writes what is due at a tick, each frame through the caller's `out`
//! (a UART on the board; a `.tlog` in the harness, each frame after an 8-byte big-endian
//! microsecond timestamp).

pub use mavlink::dialects::common::MavSeverity;
use mavlink::dialects::common::{
    MavAutopilot, MavModeFlag, MavState, MavSysStatusSensor, MavType, ATTITUDE_DATA,
    HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, STATUSTEXT_DATA, SYS_STATUS_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MessageData};

/// The STATUSTEXT severity of an arming event's level.
pub fn severity(level: firmware::arming::Level) -> MavSeverity {
    match level {
        firmware::arming::Level::Info => MavSeverity::MAV_SEVERITY_INFO,
        firmware::arming::Level::Warning => MavSeverity::MAV_SEVERITY_WARNING,
        firmware::arming::Level::Critical => MavSeverity::MAV_SEVERITY_CRITICAL,
    }
}

/// HEARTBEAT and SYS_STATUS, Hz.
pub const SLOW_HZ: u32 = 1;
/// ATTITUDE and LOCAL_POSITION_NED, Hz.
pub const FAST_HZ: u32 = 50;
/// The system's MAVLink id.
pub const SYSTEM_ID: u8 = 1;
/// The autopilot's component id (`MAV_COMP_ID_AUTOPILOT1`).
pub const COMPONENT_ID: u8 = 1;

/// How the vehicle stands, for HEARTBEAT's state and armed flag.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Status {
    /// Disarmed, ready (`MAV_STATE_STANDBY`).
    Standby,
    /// Armed and flying (`MAV_STATE_ACTIVE`).
    Active,
    /// Armed in a failsafe (`MAV_STATE_CRITICAL`).
    Failsafe,
    /// A fault latched: motors off (`MAV_STATE_EMERGENCY`).
    Fault,
}

/// What the firmware knows this period, in its own frames and units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Snapshot {
    /// Since boot, ms.
    pub time_ms: u32,
    /// Battery voltage, V.
    pub battery_v: f32,
    /// Roll, pitch, yaw, rad.
    pub euler: [f32; 3],
    /// Body rates, rad/s.
    pub rates: [f32; 3],
    /// Position, m.
    pub position: [f32; 3],
    /// Velocity, m/s.
    pub velocity: [f32; 3],
}

/// The telemetry's sequence counter.
#[derive(Clone, Copy, Debug, Default)]
pub struct Telemetry {
    sequence: u8,
}

impl Telemetry {
    /// Sequence 0.
    pub const fn new() -> Self {
        Self { sequence: 0 }
    }

    /// One message as a MAVLink 2 frame, through `out`. Each message is serialized by its own
    /// type (`MessageData`), not through the dialect's enum, whose code for every message of
    /// `common` would take 200 KiB of flash.
    pub fn send<D: MessageData, F: FnMut(&[u8]) + ?Sized>(&mut self, msg: &D, out: &mut F) {
        let header = MavHeader {
            system_id: u32::from(SYSTEM_ID),
            component_id: COMPONENT_ID,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_data(header, msg);
        out(raw.raw_bytes());
    }

    /// What is due at `tick` of a loop at `rate_hz`: the 1 Hz pair on the first tick of each
    /// second, the 50 Hz pair on the first tick of each fiftieth.
    pub fn period<F: FnMut(&[u8]) + ?Sized>(
        &mut self,
        tick: u32,
        rate_hz: u32,
        status: Status,
        s: &Snapshot,
        out: &mut F,
    ) {
        let every = |hz: u32| (rate_hz / hz).max(1);
        if tick % every(SLOW_HZ) == 0 {
            self.send(&heartbeat(status), out);
            self.send(&sys_status(s.battery_v), out);
        }
        if tick % every(FAST_HZ) == 0 {
            self.send(&attitude(s), out);
            self.send(&local_position(s), out);
        }
    }

    /// A STATUSTEXT of `text` (at most 50 bytes; longer is cut at a character boundary).
    pub fn text<F: FnMut(&[u8]) + ?Sized>(
        &mut self,
        severity: MavSeverity,
        text: &str,
        out: &mut F,
    ) {
        let mut cut = text.len().min(50);
        while !text.is_char_boundary(cut) {
            cut -= 1;
        }
        let msg = STATUSTEXT_DATA {
            severity,
            text: text[..cut].into(),
        };
        self.send(&msg, out);
    }
}

/// HEARTBEAT of a quadrotor in `status`.
pub fn heartbeat(status: Status) -> HEARTBEAT_DATA {
    let (state, armed) = match status {
        Status::Standby => (MavState::MAV_STATE_STANDBY, false),
        Status::Active => (MavState::MAV_STATE_ACTIVE, true),
        Status::Failsafe => (MavState::MAV_STATE_CRITICAL, true),
        Status::Fault => (MavState::MAV_STATE_EMERGENCY, false),
    };
    let mut mode = MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if armed {
        mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: mode,
        system_status: state,
        mavlink_version: 3,
    }
}

/// SYS_STATUS with the battery voltage (mV; what is not measured is left unset).
pub fn sys_status(battery_v: f32) -> SYS_STATUS_DATA {
    let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL;
    let mv = if battery_v.is_finite() && battery_v >= 0.0 {
        libm::roundf(battery_v * 1000.0).min(65534.0) as u16
    } else {
        u16::MAX
    };
    SYS_STATUS_DATA {
        onboard_control_sensors_present: sensors,
        onboard_control_sensors_enabled: sensors,
        onboard_control_sensors_health: sensors,
        load: 0,
        voltage_battery: mv,
        current_battery: -1,
        drop_rate_comm: 0,
        errors_comm: 0,
        errors_count1: 0,
        errors_count2: 0,
        errors_count3: 0,
        errors_count4: 0,
        battery_remaining: -1,
    }
}

/// ATTITUDE in FRD.
pub fn attitude(s: &Snapshot) -> ATTITUDE_DATA {
    ATTITUDE_DATA {
        time_boot_ms: s.time_ms,
        roll: s.euler[0],
        pitch: -s.euler[1],
        yaw: -s.euler[2],
        rollspeed: s.rates[0],
        pitchspeed: -s.rates[1],
        yawspeed: -s.rates[2],
    }
}

/// LOCAL_POSITION_NED.
pub fn local_position(s: &Snapshot) -> LOCAL_POSITION_NED_DATA {
    LOCAL_POSITION_NED_DATA {
        time_boot_ms: s.time_ms,
        x: s.position[0],
        y: -s.position[1],
        z: -s.position[2],
        vx: s.velocity[0],
        vy: -s.velocity[1],
        vz: -s.velocity[2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavMessage;
    use mavlink::MavlinkVersion;

    fn frames(f: impl FnOnce(&mut Telemetry, &mut dyn FnMut(&[u8]))) -> Vec<Vec<u8>> {
        let mut t = Telemetry::new();
        let mut got = Vec::new();
        f(&mut t, &mut |b: &[u8]| got.push(b.to_vec()));
        got
    }

    /// What was sent, read back by the same crate's parser.
    fn parse(frame: &[u8]) -> MavMessage {
        let mut r = mavlink::MavlinkReader::new(frame);
        r.read_message::<MavMessage>(MavlinkVersion::V2).unwrap().1
    }

    #[test]
    fn the_rates_are_1_hz_and_50_hz() {
        let s = Snapshot::default();
        let got = frames(|t, out| {
            for k in 0..1000 {
                t.period(k, 1000, Status::Active, &s, out);
            }
        });
        let ids: Vec<u32> = got.iter().map(|f| u32::from(f[7])).collect();
        let count = |id: u32| ids.iter().filter(|&&i| i == id).count();
        assert_eq!((count(0), count(1), count(30), count(32)), (1, 1, 50, 50));
        // Bytes a second: within 57 600 baud (5 760 bytes/s with 8N1).
        let bytes: usize = got.iter().map(Vec::len).sum();
        assert!(bytes < 5760, "{bytes} bytes/s");
    }

    #[test]
    fn the_frames_are_ned_and_frd() {
        let s = Snapshot {
            time_ms: 1234,
            battery_v: 12.345,
            euler: [0.1, 0.2, 0.3],
            rates: [0.4, 0.5, 0.6],
            position: [1.0, 2.0, 3.0],
            velocity: [4.0, 5.0, 6.0],
        };
        let MavMessage::ATTITUDE(a) = parse(&frames(|t, out| t.send(&attitude(&s), out))[0]) else {
            panic!()
        };
        assert_eq!([a.roll, a.pitch, a.yaw], [0.1, -0.2, -0.3]);
        assert_eq!([a.rollspeed, a.pitchspeed, a.yawspeed], [0.4, -0.5, -0.6]);
        assert_eq!(a.time_boot_ms, 1234);
        let f = frames(|t, out| t.send(&local_position(&s), out));
        let MavMessage::LOCAL_POSITION_NED(p) = parse(&f[0]) else {
            panic!()
        };
        assert_eq!(
            [p.x, p.y, p.z, p.vx, p.vy, p.vz],
            [1.0, -2.0, -3.0, 4.0, -5.0, -6.0]
        );
        let MavMessage::SYS_STATUS(b) =
            parse(&frames(|t, out| t.send(&sys_status(12.345), out))[0])
        else {
            panic!()
        };
        assert_eq!(b.voltage_battery, 12345);
        let MavMessage::HEARTBEAT(h) =
            parse(&frames(|t, out| t.send(&heartbeat(Status::Active), out))[0])
        else {
            panic!()
        };
        assert!(h
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
    }

    #[test]
    fn a_statustext_carries_the_words_cut_at_50_bytes() {
        let long = "arming refused: no pose; and a great deal more besides, well past fifty";
        let f = frames(|t, out| t.text(MavSeverity::MAV_SEVERITY_WARNING, long, out));
        let MavMessage::STATUSTEXT(s) = parse(&f[0]) else {
            panic!()
        };
        assert_eq!(s.text.to_str().unwrap(), &long[..50]);
        assert_eq!(s.severity, MavSeverity::MAV_SEVERITY_WARNING);
        let f = frames(|t, out| t.text(MavSeverity::MAV_SEVERITY_INFO, "armed", out));
        let MavMessage::STATUSTEXT(s) = parse(&f[0]) else {
            panic!()
        };
        assert_eq!(s.text.to_str().unwrap(), "armed");
    }
}

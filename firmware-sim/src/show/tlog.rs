//! `run --tlog FILE.tlog`: the telemetry the board sends, written as QGroundControl writes its
//! telemetry logs: each MAVLink 2 frame after an 8-byte big-endian timestamp in microseconds.
//! The frames are `drivers::telemetry`'s (the board's own code): HEARTBEAT and SYS_STATUS at
//! 1 Hz, ATTITUDE and LOCAL_POSITION_NED at 50 Hz from the state the firmware was fed (its
//! estimate; the truth on `ideal` sensors), STATUSTEXT in the board's words for every event of
//! the arming machine (armed, refused and why, killed, the failsafes and their end) and every
//! pre-arm check that newly fails while disarmed, and when a fault latches. The timestamp is
//! the flight's time. Over a wire, where the harness does not see the machine, the state is
//! the answers' and the flight's start is said `armed`.

use crate::flight::observe::{Observer, Row};
use drivers::telemetry::{MavSeverity, Snapshot, Status, Telemetry};
use firmware::arming::State;
use std::io::Write;

/// The tlog writer over `W`.
pub struct Tlog<W: Write> {
    out: W,
    telemetry: Telemetry,
    rate_hz: f64,
    fault: bool,
    last: Snapshot,
}

impl<W: Write> Tlog<W> {
    /// A log of a flight ticking at `rate_hz`.
    pub fn new(out: W, rate_hz: f64) -> Self {
        Self {
            out,
            telemetry: Telemetry::new(),
            rate_hz,
            fault: false,
            last: Snapshot::default(),
        }
    }

    /// Flush and return the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// The frames of one tick, stamped `us`, appended to `buf`.
fn stamped(buf: &mut Vec<u8>, us: u64) -> impl FnMut(&[u8]) + '_ {
    move |frame: &[u8]| {
        buf.extend_from_slice(&us.to_be_bytes());
        buf.extend_from_slice(frame);
    }
}

impl<W: Write> Observer for Tlog<W> {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        let us = (r.t * 1e6).round() as u64;
        let tick = (r.t * self.rate_hz).round() as u32;
        let mut buf = Vec::with_capacity(256);
        let mut out = stamped(&mut buf, us);
        if let Some(a) = &r.arming {
            if let Some(e) = a.event {
                let severity = drivers::telemetry::severity(e.level());
                self.telemetry.text(severity, &e.to_string(), &mut out);
            }
            if let Some(refusal) = a.refusal {
                let words = refusal.to_string();
                self.telemetry
                    .text(MavSeverity::MAV_SEVERITY_WARNING, &words, &mut out);
            }
        }
        if let (Some(f), false) = (&r.fault, self.fault) {
            self.fault = true;
            let words = format!("fault: {f:?}");
            self.telemetry
                .text(MavSeverity::MAV_SEVERITY_CRITICAL, &words, &mut out);
        }
        if let Some(m) = &r.estimate {
            self.last = Snapshot {
                time_ms: (r.t * 1e3).round() as u32,
                battery_v: r.supply_v as f32,
                euler: m.euler,
                rates: m.rates,
                position: m.position,
                velocity: m.velocity,
            };
        }
        let status = match (&r.arming, self.fault) {
            (_, true) => Status::Fault,
            (Some(a), false) => match a.state {
                State::Disarmed | State::Cut => Status::Standby,
                State::Armed => Status::Active,
                _ => Status::Failsafe,
            },
            (None, false) => Status::Active,
        };
        self.telemetry.period(
            tick,
            self.rate_hz.round() as u32,
            status,
            &self.last,
            &mut out,
        );
        drop(out);
        self.out.write_all(&buf)
    }
}

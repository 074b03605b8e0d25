//! What a flight hands out each tick: the [`Row`], the [`Observer`] trait that receives it,
//! and the CSV log of `docs/INTERFACES.md`.

use bctt_core::Reference;
use firmware::ControlOutput;
use plant::State;
use std::io::Write;

/// One logged tick: the plant state at `t`, the applied voltages over `[t, t + dt)`, the
/// reference and what the firmware commanded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// Tick start, s.
    pub t: f64,
    /// Plant state at `t`.
    pub x: State,
    /// Applied armature voltages, V.
    pub u: [f64; 4],
    /// Nominal ESC inputs (duty x supply), V.
    pub v: [f64; 4],
    /// The reference.
    pub reference: Reference,
    /// The controller output, when it ran.
    pub output: Option<ControlOutput>,
    /// The state the controller was fed (the firmware's estimate), when it ran.
    pub estimate: Option<bctt_core::Measurement>,
    /// The thrust factor `b` of (7) the firmware identified and flew with, N s^2
    /// (`--identify`), when it ran.
    pub est_b: Option<f64>,
    /// The drag factor `k` of (13) and (15) the firmware identified and flew with, N m s^2
    /// (`--identify-drag`, or the BCTTC's `drag_identification`), when it ran.
    pub est_k: Option<f64>,
    /// The back-EMF constant `C_e` of (17) the BCTTC identified and flew with, V s/rad
    /// (`back_emf_identification`), when it ran.
    pub est_ce: Option<f64>,
    /// The air's velocity at the vehicle over the tick, earth frame, m/s (zero without a
    /// wind, [`crate::flight::wind`]).
    pub wind: [f64; 3],
    /// The battery's voltage at `t`, V.
    pub supply_v: f64,
    /// The fault the firmware latched, once it has.
    pub fault: Option<firmware::Fault>,
    /// The arming machine's period (over a wire, as the answer's status says it).
    pub arming: Option<Supervision>,
}

/// The arming machine in a period, for the log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Supervision {
    /// Its state after the period.
    pub state: firmware::arming::State,
    /// What happened.
    pub event: Option<firmware::arming::Event>,
    /// A pre-arm check newly failing while disarmed.
    pub refusal: Option<firmware::arming::Refusal>,
}

/// What receives each row (the CSV log, the plot traces).
pub trait Observer {
    /// Called once per tick.
    fn row(&mut self, row: &Row) -> std::io::Result<()>;
}

impl Observer for () {
    fn row(&mut self, _row: &Row) -> std::io::Result<()> {
        Ok(())
    }
}

impl<A: Observer, B: Observer> Observer for (A, B) {
    fn row(&mut self, row: &Row) -> std::io::Result<()> {
        self.0.row(row)?;
        self.1.row(row)
    }
}

impl<O: Observer> Observer for Option<O> {
    fn row(&mut self, row: &Row) -> std::io::Result<()> {
        match self {
            Some(o) => o.row(row),
            None => Ok(()),
        }
    }
}

impl<O: Observer + ?Sized> Observer for &mut O {
    fn row(&mut self, row: &Row) -> std::io::Result<()> {
        (**self).row(row)
    }
}

/// The CSV log of `docs/INTERFACES.md`: one row per tick. Columns after `psid` are extensions:
/// `v1..v4` (nominal ESC input, V), `td` (desired thrust, N), `phid, thetad` (rad),
/// `w1d..w4d` (desired propeller speeds, rad/s), `negsq` (negative rotor squares demanded),
/// `yawyield` (1 while yaw has yielded), `sat` (saturation flags: 1 position, 2 thrust, 4/8/16
/// roll/pitch/yaw torque, 32 propeller, 64 voltage); then the state the controller was fed,
/// `est_x .. est_we4` in the order and units of the state columns (equal to the truth with
/// `ideal` sensors; empty on a tick the firmware did not run); `est_b, est_k, est_ce` (the
/// identified factors, empty when not identified); `wind_x, wind_y, wind_z` (the air's
/// velocity at the vehicle over the tick, earth frame, m/s; zeros without a wind); `arming`
/// (the arming machine's state after the period: `disarmed`, `armed`, `receiver-hold`,
/// `receiver-land`, `pose-descent` or `cut`; over a wire, `disarmed` or `armed` as the
/// firmware's answer says).
pub struct CsvLog<W: Write> {
    out: csv::Writer<W>,
    record: csv::ByteRecord,
    field: String,
}

/// The CSV header.
pub const CSV_HEADER: &str = "t,x,y,z,vx,vy,vz,phi,theta,psi,p,q,r,w1,w2,w3,w4,we1,we2,we3,we4,u1,u2,u3,u4,xd,yd,zd,psid,v1,v2,v3,v4,td,phid,thetad,w1d,w2d,w3d,w4d,negsq,yawyield,sat,est_x,est_y,est_z,est_vx,est_vy,est_vz,est_phi,est_theta,est_psi,est_p,est_q,est_r,est_w1,est_w2,est_w3,est_w4,est_we1,est_we2,est_we3,est_we4,est_b,est_k,est_ce,wind_x,wind_y,wind_z,arming";

impl<W: Write> CsvLog<W> {
    /// Write the header and return the log.
    pub fn new(out: W) -> std::io::Result<Self> {
        let mut out = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(out);
        out.write_record(CSV_HEADER.split(','))?;
        Ok(Self {
            out,
            record: csv::ByteRecord::with_capacity(512, 64),
            field: String::with_capacity(32),
        })
    }

    /// Flush and return the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        self.out
            .into_inner()
            .map_err(|e| std::io::Error::other(e.to_string()))
    }

    /// Append one field, formatted by `Display` (for f64, the shortest text that round-trips).
    fn push(&mut self, v: impl std::fmt::Display) {
        use std::fmt::Write as _;
        self.field.clear();
        let _ = write!(self.field, "{v}");
        self.record.push_field(self.field.as_bytes());
    }
}

impl<W: Write> Observer for CsvLog<W> {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        self.record.clear();
        self.push(r.t);
        for v in r.x.to_array().into_iter().chain(r.u) {
            self.push(v);
        }
        let rf = &r.reference;
        for v in [rf.position[0], rf.position[1], rf.position[2], rf.yaw] {
            self.push(f64::from(v));
        }
        for v in r.v {
            self.push(v);
        }
        match &r.output {
            Some(o) => {
                for v in [o.thrust, o.chi2d[0], o.chi2d[1]]
                    .into_iter()
                    .chain(o.chi4d)
                {
                    self.push(f64::from(v));
                }
                let sf = &o.saturation;
                let bits = u8::from(sf.position)
                    | u8::from(sf.thrust) << 1
                    | u8::from(sf.torque[0]) << 2
                    | u8::from(sf.torque[1]) << 3
                    | u8::from(sf.torque[2]) << 4
                    | u8::from(sf.propeller) << 5
                    | u8::from(sf.voltage) << 6;
                self.push(o.rotor_squares.iter().filter(|q| **q < 0.0).count());
                self.push(u8::from(o.yaw_yielded));
                self.push(bits);
            }
            None => {
                for _ in 0..10 {
                    self.record.push_field(b"");
                }
            }
        }
        match &r.estimate {
            Some(m) => {
                let groups: [&[f32]; 6] = [
                    &m.position,
                    &m.velocity,
                    &m.euler,
                    &m.rates,
                    &m.prop,
                    &m.motor,
                ];
                for v in groups.into_iter().flatten() {
                    self.push(f64::from(*v));
                }
            }
            None => {
                for _ in 0..20 {
                    self.record.push_field(b"");
                }
            }
        }
        for v in [r.est_b, r.est_k, r.est_ce] {
            match v {
                Some(v) => self.push(v),
                None => self.record.push_field(b""),
            }
        }
        for v in r.wind {
            self.push(v);
        }
        match &r.arming {
            Some(a) => self.record.push_field(a.state.name().as_bytes()),
            None => self.record.push_field(b""),
        }
        Ok(self.out.write_byte_record(&self.record)?)
    }
}

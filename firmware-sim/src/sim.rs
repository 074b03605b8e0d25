//! The lockstep software-in-the-loop: the real firmware loop ticks every `1/rate` seconds
//! against simulated ESCs, sensors and battery, and the plant integrates between ticks.

use crate::faults::{SensorFaults, WithGusts};
use crate::hal::{SimBattery, SimClock, SimEsc, SimSensors};
use crate::metrics::Metrics;
use bctt_core::{
    Bctt, Config, Gains, Measurement, NominalModel, Options, Pd, PdGains, Reference, Trajectory,
};
use firmware::{ControlOutput, FlightController, FlightLoop, TickReport};
use nalgebra::Vector4;
use plant::{esc, PaperDisturbances, Params, Plant, State};
use std::io::Write;

/// Telemetry frames kept by the simulated firmware.
pub const TELEMETRY_FRAMES: usize = 64;

/// Position error beyond which a flight counts as diverged, m.
pub const DIVERGED_POSITION_ERROR_M: f64 = 10.0;
/// Roll or pitch beyond which a flight counts as lost, rad (the Euler model (9) is singular at
/// pi/2).
pub const DIVERGED_TILT_RAD: f64 = 1.5;
/// How far a speed may exceed its rated limit before it counts as a violation: the rated
/// 3000 rpm is a rating, and a tracking loop that settles at the limit overshoots it by
/// round-off and by the motor's first-order lag; 0.5 % (1.6 rad/s) separates that from a real
/// excursion.
pub const SPEED_TOLERANCE: f64 = 5e-3;

/// Which reference to fly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Traj {
    /// Section VI.
    Paper,
    /// Hold a point.
    Hover(bctt_core::reference::Hover),
}

impl Trajectory for Traj {
    fn sample(&self, t_s: f32) -> Reference {
        match self {
            Traj::Paper => bctt_core::PaperTrajectory.sample(t_s),
            Traj::Hover(h) => h.sample(t_s),
        }
    }
}

/// Which controller flies, with its gains.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerSpec {
    /// The BCTTC.
    Bcttc {
        /// Preset or file name, for reports.
        name: String,
        /// Gains.
        gains: Box<Gains>,
        /// Options.
        options: Options,
    },
    /// The PD baseline behind the open-loop ESC mapping.
    Pd {
        /// Preset name.
        name: String,
        /// Gains.
        gains: PdGains,
    },
}

impl ControllerSpec {
    /// `bcttc` or `pd`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Bcttc { .. } => "bcttc",
            Self::Pd { .. } => "pd",
        }
    }

    /// The gains' name.
    pub fn gains_name(&self) -> &str {
        match self {
            Self::Bcttc { name, .. } | Self::Pd { name, .. } => name,
        }
    }
}

/// Everything that defines one flight.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightSpec {
    /// Scenario name, for reports.
    pub scenario: String,
    /// Parameter-set name, for reports.
    pub params_name: String,
    /// The plant.
    pub params: Params,
    /// The controller's nominal model.
    pub nominal: NominalModel,
    /// The controller.
    pub controller: ControllerSpec,
    /// The reference.
    pub trajectory: Traj,
    /// The plant's initial state.
    pub initial: State,
    /// Scales of d1..d5.
    pub disturbances: [f64; 5],
    /// Phases of d1..d5, rad (0 = Section VI).
    pub disturbance_phase: [f64; 5],
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Flight time, s.
    pub duration_s: f64,
    /// RK4 substeps per control tick.
    pub substeps: u32,
    /// Battery voltage, V.
    pub battery_v: f64,
    /// Arming hold, ms (the plant is held on the ground meanwhile).
    pub arm_ms: u32,
    /// Injected faults.
    pub faults: crate::faults::FaultSpec,
    /// Their names, as given.
    pub fault_names: Vec<&'static str>,
    /// The mismatch fraction `nominal` was drawn with (0: the plant's own parameters).
    pub mismatch: f64,
    /// Time constant of the firmware's position and velocity low-pass, s (none: raw readings).
    pub position_filter_s: Option<f32>,
}

/// The controller's belief about a parameter set, in f32. `G_5` is always taken with the
/// inertia: a controller is built on the corrected model.
pub fn nominal_from(p: &Params) -> NominalModel {
    let f = |x: f64| x as f32;
    NominalModel {
        g: f(p.g),
        m: f(p.m),
        b: f(p.b),
        k: f(p.k),
        l: f(p.l),
        c: f(p.c),
        n: f(p.n),
        r: f(p.r),
        eta: f(p.eta),
        cm: f(p.cm),
        ce: f(p.ce),
        jm: f(p.jm),
        jr: f(p.jr),
        ra: f(p.ra),
        ir: f(p.ir),
        drag: [f(p.dx), f(p.dy), f(p.dz)],
        inertia: [f(p.jx), f(p.jy), f(p.jz)],
        w_max: f(p.w_max),
        we_max: f(p.we_max),
        u_dead: f(p.u5_dead),
        u_max: f(p.u5_max),
    }
}

/// The plant state as the firmware's sensors report it (f32).
pub fn measure(x: &State) -> Measurement {
    let f3 = |v: &nalgebra::Vector3<f64>| [v[0] as f32, v[1] as f32, v[2] as f32];
    let f4 = |v: &Vector4<f64>| [v[0] as f32, v[1] as f32, v[2] as f32, v[3] as f32];
    Measurement {
        position: f3(&x.position),
        velocity: f3(&x.velocity),
        euler: f3(&x.euler),
        rates: f3(&x.rates),
        prop: f4(&x.prop),
        motor: f4(&x.motor),
    }
}

/// Either controller, for the loop.
#[derive(Clone, Debug)]
pub enum AnyController {
    /// BCTTC.
    Bctt(Box<Bctt>),
    /// PD baseline.
    Pd(Pd),
}

impl FlightController for AnyController {
    #[inline]
    fn set_supply(&mut self, volts: f32) -> Result<(), bctt_core::StepError> {
        match self {
            Self::Bctt(c) => c.set_supply(volts),
            Self::Pd(c) => c.set_supply(volts),
        }
    }

    #[inline]
    fn control(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<ControlOutput, bctt_core::StepError> {
        match self {
            Self::Bctt(c) => c.control(meas, reference),
            Self::Pd(c) => c.control(meas, reference),
        }
    }
}

/// The simulated flight controller.
pub type SimFlightLoop =
    FlightLoop<AnyController, SimEsc, SimSensors, SimBattery, Traj, TELEMETRY_FRAMES>;

/// Why a flight did not complete.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Flew the whole duration.
    Completed,
    /// Lost: when and why.
    Diverged {
        /// Simulated time, s.
        t_s: f64,
        /// What happened.
        reason: String,
    },
}

/// A refused flight specification.
#[derive(Debug)]
pub enum SimError {
    /// The controller configuration was refused.
    Config(bctt_core::ConfigError),
    /// A rate, duration or substep count out of range.
    Spec(String),
    /// The log could not be written.
    Io(std::io::Error),
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Config(e) => write!(f, "controller configuration: {e}"),
            Self::Spec(s) => write!(f, "{s}"),
            Self::Io(e) => write!(f, "log: {e}"),
        }
    }
}

impl std::error::Error for SimError {}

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

impl<O: Observer + ?Sized> Observer for &mut O {
    fn row(&mut self, row: &Row) -> std::io::Result<()> {
        (**self).row(row)
    }
}

/// The CSV log of INTERFACES.md: one row per tick. Columns after `psid` are extensions:
/// `v1..v4` (nominal ESC input, V), `td` (desired thrust, N), `phid, thetad` (rad),
/// `w1d..w4d` (desired propeller speeds, rad/s), `negsq` (negative rotor squares demanded),
/// `yawyield` (1 while yaw has yielded), `sat` (saturation flags: 1 position, 2 thrust, 4/8/16
/// roll/pitch/yaw torque, 32 propeller, 64 voltage).
pub struct CsvLog<W: Write> {
    out: W,
    line: String,
}

/// The CSV header.
pub const CSV_HEADER: &str = "t,x,y,z,vx,vy,vz,phi,theta,psi,p,q,r,w1,w2,w3,w4,we1,we2,we3,we4,u1,u2,u3,u4,xd,yd,zd,psid,v1,v2,v3,v4,td,phid,thetad,w1d,w2d,w3d,w4d,negsq,yawyield,sat";

impl<W: Write> CsvLog<W> {
    /// Write the header and return the log.
    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "{CSV_HEADER}")?;
        Ok(Self {
            out,
            line: String::with_capacity(512),
        })
    }

    /// Flush and return the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

impl<W: Write> Observer for CsvLog<W> {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let l = &mut self.line;
        l.clear();
        let _ = write!(l, "{}", r.t);
        for v in r.x.to_array() {
            let _ = write!(l, ",{v}");
        }
        for v in r.u {
            let _ = write!(l, ",{v}");
        }
        let rf = &r.reference;
        for v in [rf.position[0], rf.position[1], rf.position[2], rf.yaw] {
            let _ = write!(l, ",{}", f64::from(v));
        }
        for v in r.v {
            let _ = write!(l, ",{v}");
        }
        match &r.output {
            Some(o) => {
                let neg = o.rotor_squares.iter().filter(|q| **q < 0.0).count();
                let _ = write!(
                    l,
                    ",{},{},{}",
                    f64::from(o.thrust),
                    f64::from(o.chi2d[0]),
                    f64::from(o.chi2d[1])
                );
                for w in o.chi4d {
                    let _ = write!(l, ",{}", f64::from(w));
                }
                let sf = &o.saturation;
                let bits = u8::from(sf.position)
                    | u8::from(sf.thrust) << 1
                    | u8::from(sf.torque[0]) << 2
                    | u8::from(sf.torque[1]) << 3
                    | u8::from(sf.torque[2]) << 4
                    | u8::from(sf.propeller) << 5
                    | u8::from(sf.voltage) << 6;
                let _ = write!(l, ",{neg},{},{bits}", u8::from(o.yaw_yielded));
            }
            None => l.push_str(",,,,,,,,,,"),
        }
        l.push('\n');
        self.out.write_all(l.as_bytes())
    }
}

/// Build the controller of a spec.
pub fn build_controller(spec: &FlightSpec, dt: f32) -> Result<AnyController, SimError> {
    let meas = measure(&spec.initial);
    Ok(match &spec.controller {
        ControllerSpec::Bcttc { gains, options, .. } => {
            let cfg =
                Config::try_new(spec.nominal, **gains, *options, dt).map_err(SimError::Config)?;
            AnyController::Bctt(Box::new(Bctt::new(cfg, &meas)))
        }
        ControllerSpec::Pd { gains, .. } => AnyController::Pd(Pd::new(spec.nominal, *gains)),
    })
}

/// The result of a flight.
#[derive(Clone, Debug)]
pub struct FlightResult {
    /// Completed or diverged.
    pub outcome: Outcome,
    /// Tracking metrics and constraint counters.
    pub metrics: Metrics,
    /// Ticks flown.
    pub ticks: u64,
    /// Final plant state.
    pub final_state: State,
}

/// Fly `spec`, handing every tick to `obs`, calling `progress(done, total)` every 1 % of the
/// ticks.
pub fn fly(
    spec: &FlightSpec,
    obs: &mut dyn Observer,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<FlightResult, SimError> {
    if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0 && spec.rate_hz <= 1e6) {
        return Err(SimError::Spec(format!(
            "rate {} Hz out of (0, 1e6]",
            spec.rate_hz
        )));
    }
    if !(spec.duration_s.is_finite() && spec.duration_s >= 0.0 && spec.duration_s <= 1e6) {
        return Err(SimError::Spec(format!(
            "duration {} s out of [0, 1e6]",
            spec.duration_s
        )));
    }
    if spec.substeps == 0 || spec.substeps > 10_000 {
        return Err(SimError::Spec(format!(
            "substeps {} out of [1, 10000]",
            spec.substeps
        )));
    }
    let dt = 1.0 / spec.rate_hz;
    let n = (spec.duration_s * spec.rate_hz).round() as u64;
    let f = &spec.faults;
    let paper = PaperDisturbances {
        scale: spec.disturbances,
        phase: spec.disturbance_phase,
    };
    let mut plant = Plant::new(
        spec.params,
        WithGusts::new(paper, f.gust, spec.duration_s, f.seed),
    );
    if let Some((i, factor)) = f.motor {
        plant.set_motor_factor(i, factor);
    }
    let mut sensors = SensorFaults::new(f.seed);
    let controller = build_controller(spec, dt as f32)?;
    let battery = SimBattery {
        volts: spec.battery_v as f32,
    };
    let mut fw: SimFlightLoop = FlightLoop::new(
        controller,
        [SimEsc::default(); 4],
        SimSensors {
            measurement: measure(&spec.initial),
        },
        battery,
        spec.trajectory,
        dt as f32,
    );
    if let Some(tau) = spec.position_filter_s {
        fw = fw.with_position_filter(tau);
    }
    let mut clock = SimClock::default();
    fw.arm(&mut clock, spec.arm_ms)
        .map_err(|f| SimError::Spec(format!("arming failed: {f:?}")))?;

    let p = &spec.params;
    let mut metrics = Metrics::new(dt, p.w_max * p.w_max);
    let mut x = spec.initial;
    let mut outcome = Outcome::Completed;
    let step_report = (n / 100).max(1);
    let mut ticks = 0;
    for k in 0..n {
        let t = k as f64 * dt;
        let supply = f.battery_at(spec.battery_v, t, spec.duration_s);
        fw.sensors_mut().measurement = sensors.apply(f, t, measure(&x));
        fw.battery_mut().volts = supply as f32;
        let rep = if sensors.skip(f) {
            // A missed period: the firmware does not run, the ESCs keep their duty.
            fw.miss();
            TickReport {
                t_s: t as f32,
                reference: spec.trajectory.sample(t as f32),
                output: None,
                duties: core::array::from_fn(|i| fw.escs()[i].duty),
                fault: fw.fault(),
            }
        } else {
            fw.tick()
        };
        let v: [f64; 4] = core::array::from_fn(|i| fw.escs()[i].nominal_voltage(supply));
        let u: [f64; 4] = core::array::from_fn(|i| esc::applied_voltage(v[i], p.u5_dead, p.u5_max));
        let row = Row {
            t,
            x,
            u,
            v,
            reference: rep.reference,
            output: rep.output,
        };
        obs.row(&row).map_err(SimError::Io)?;
        // Commands are judged against the supply the firmware measured (its f32 reading).
        metrics.record(&row, p, f64::from(supply as f32), SPEED_TOLERANCE);
        ticks = k + 1;
        if let Some(f) = rep.fault {
            outcome = Outcome::Diverged {
                t_s: t,
                reason: format!("firmware fault latched: {f:?}"),
            };
            break;
        }
        x = plant.step(t, &x, &Vector4::from(u), dt, spec.substeps);
        if let Some(reason) = lost(&x, &rep.reference) {
            outcome = Outcome::Diverged {
                t_s: t + dt,
                reason,
            };
            break;
        }
        if k % step_report == 0 {
            progress(k, n);
        }
    }
    progress(n, n);
    metrics.finish();
    Ok(FlightResult {
        outcome,
        metrics,
        ticks,
        final_state: x,
    })
}

fn lost(x: &State, r: &Reference) -> Option<String> {
    if !x.is_finite() {
        return Some("plant state not finite".into());
    }
    let e = [
        x.position[0] - f64::from(r.position[0]),
        x.position[1] - f64::from(r.position[1]),
        x.position[2] - f64::from(r.position[2]),
    ];
    let err = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    if err > DIVERGED_POSITION_ERROR_M {
        return Some(format!(
            "position error {err:.1} m above {DIVERGED_POSITION_ERROR_M} m"
        ));
    }
    let tilt = x.euler[0].abs().max(x.euler[1].abs());
    if tilt > DIVERGED_TILT_RAD {
        return Some(format!("tilt {tilt:.2} rad above {DIVERGED_TILT_RAD} rad"));
    }
    None
}

impl Metrics {
    /// Axis errors of a row: actual minus reference for x, y, z, psi; the yaw error wrapped
    /// into [-pi, pi] (a heading a full turn away is the same heading).
    pub fn errors(row: &Row) -> [f64; 4] {
        let r = &row.reference;
        let e = |a: f64, b: f32| a - f64::from(b);
        let pi = core::f64::consts::PI;
        let yaw = e(row.x.euler[2], r.yaw);
        let yaw = yaw - 2.0 * pi * ((yaw + pi) / (2.0 * pi)).floor();
        [
            e(row.x.position[0], r.position[0]),
            e(row.x.position[1], r.position[1]),
            e(row.x.position[2], r.position[2]),
            yaw,
        ]
    }
}

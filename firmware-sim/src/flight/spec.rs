//! What defines one flight: the reference, the controller and its gains, the plant and the
//! controller's belief about it, disturbances, faults, rate and duration; and the one
//! validation of rate, duration and substeps that the command line, scenario files and
//! [`crate::flight::sim::fly`] all use.

use crate::flight::faults::FaultSpec;
use bctt_core::{Gains, NominalModel, Options, PdGains, Px4Params, Reference, Trajectory};
use plant::{Params, State};

/// Control rates a flight accepts, Hz.
pub const RATE_HZ: (f64, f64) = (10.0, 1e6);
/// The longest flight, s (a flight must be longer than zero).
pub const MAX_DURATION_S: f64 = 1e6;
/// RK4 substeps per control tick a flight accepts.
pub const SUBSTEPS: (i64, i64) = (1, 10_000);

/// A control rate in [`RATE_HZ`], or why not.
pub fn check_rate(hz: f64) -> Result<f64, String> {
    if hz.is_finite() && (RATE_HZ.0..=RATE_HZ.1).contains(&hz) {
        Ok(hz)
    } else {
        Err(format!("{hz} is not in [10, 1e6] Hz"))
    }
}

/// A duration in (0, [`MAX_DURATION_S`]], or why not.
pub fn check_duration(s: f64) -> Result<f64, String> {
    if s.is_finite() && s > 0.0 && s <= MAX_DURATION_S {
        Ok(s)
    } else {
        Err(format!("{s} is not in (0, 1e6] s"))
    }
}

/// A substep count in [`SUBSTEPS`], or why not.
pub fn check_substeps(n: i64) -> Result<u32, String> {
    if (SUBSTEPS.0..=SUBSTEPS.1).contains(&n) {
        Ok(n as u32)
    } else {
        Err(format!("{n} is not in [1, 10000]"))
    }
}

/// Most waypoints a scenario file may give.
pub const MAX_WAYPOINTS: usize = 32;

/// Which reference to fly.
#[derive(Clone, Debug, PartialEq)]
pub enum Traj {
    /// Section VI.
    Paper,
    /// Hold a point.
    Hover(bctt_core::reference::Hover),
    /// A position step.
    Step(bctt_core::Step),
    /// A Lissajous figure: a figure-eight, a circle, or any other.
    Lissajous(bctt_core::Lissajous),
    /// Piecewise polynomials through waypoints.
    Waypoints(Box<bctt_core::Waypoints<MAX_WAYPOINTS>>),
    /// Time-stamped setpoints from a file, interpolated.
    Setpoints(std::sync::Arc<crate::flight::setpoints::Setpoints>),
}

impl Trajectory for Traj {
    fn sample(&self, t_s: f32) -> Reference {
        match self {
            Traj::Paper => bctt_core::PaperTrajectory.sample(t_s),
            Traj::Hover(h) => h.sample(t_s),
            Traj::Step(s) => s.sample(t_s),
            Traj::Lissajous(l) => l.sample(t_s),
            Traj::Waypoints(w) => w.sample(t_s),
            Traj::Setpoints(s) => s.sample(t_s),
        }
    }
}

impl Traj {
    /// What it is, for reports.
    pub fn describe(&self) -> String {
        match self {
            Traj::Paper => "Section VI curve".to_owned(),
            Traj::Hover(h) => format!("hold {:?} m at yaw {} rad", h.position, h.yaw),
            Traj::Step(s) => format!("step from {:?} to {:?} m at {} s", s.from, s.to, s.at_s),
            Traj::Lissajous(l) => format!(
                "Lissajous about {:?} m, amplitudes {:?} m, frequencies {:?} rad/s, phases {:?} rad",
                l.center, l.amplitude, l.omega, l.phase
            ),
            Traj::Waypoints(w) => format!("{} waypoints, minimum snap between them", w.points().len()),
            Traj::Setpoints(s) => format!("{} setpoints from {}", s.len(), s.source()),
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
    /// PX4's multicopter cascade, the peer.
    Px4 {
        /// Preset or file name.
        name: String,
        /// PX4's parameters.
        params: Box<Px4Params>,
    },
}

impl ControllerSpec {
    /// `bcttc`, `pd` or `px4`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Bcttc { .. } => "bcttc",
            Self::Pd { .. } => "pd",
            Self::Px4 { .. } => "px4",
        }
    }

    /// The gains' name.
    pub fn gains_name(&self) -> &str {
        match self {
            Self::Bcttc { name, .. } | Self::Pd { name, .. } | Self::Px4 { name, .. } => name,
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
    pub faults: FaultSpec,
    /// Their names, as given.
    pub fault_names: Vec<&'static str>,
    /// The mismatch fraction `nominal` was drawn with (0: the plant's own parameters).
    pub mismatch: f64,
    /// Time constant of the firmware's position and velocity low-pass, s (none: raw readings).
    pub position_filter_s: Option<f32>,
    /// What the firmware measures.
    pub sensors: crate::flight::sensors::Sensing,
    /// Whether the firmware identifies the vehicle's thrust factor in flight and flies with it
    /// (modelled sensors only: it needs the accelerometer).
    pub identify: bool,
    /// Whether the identification takes in the drag factor `k` as well (`estimator::thrust`).
    pub identify_drag: bool,
    /// The air the vehicle flies in (`--wind`, `[wind]`): `None` flies the paper's (5); a
    /// `wind` fault draws one when this is `None`.
    pub wind: Option<crate::flight::wind::WindSpec>,
    /// The pilot's script (`--rc`): the flight starts disarmed on the ground and the arming
    /// machine flies the script; `None` starts armed at t = 0.
    pub rc: Option<std::sync::Arc<crate::flight::rc::RcScript>>,
}

impl FlightSpec {
    /// Rate, duration and substeps within their bounds ([`check_rate`], [`check_duration`],
    /// [`check_substeps`]).
    pub fn validate(&self) -> Result<(), SimError> {
        let named = |what: &str, r: Result<(), String>| {
            r.map_err(|m| SimError::Spec(format!("{what} {m}")))
        };
        named("rate", check_rate(self.rate_hz).map(drop))?;
        if let crate::flight::sensors::Sensing::Modelled { profile, .. } = &self.sensors {
            let (_, delay) = profile.pose_ticks(1.0 / self.rate_hz);
            let most = crate::flight::hal::ESTIMATOR_HORIZON - 1;
            if delay > most {
                return Err(SimError::Spec(format!(
                    "sensors: a pose delay of {} s is {delay} ticks at {} Hz; the firmware's \
                     estimator keeps {most}",
                    profile.pose_delay_s, self.rate_hz
                )));
            }
        }
        named("duration", check_duration(self.duration_s).map(drop))?;
        named(
            "substeps",
            check_substeps(i64::from(self.substeps)).map(drop),
        )
    }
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

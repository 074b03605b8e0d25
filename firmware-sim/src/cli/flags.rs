//! The flags of a flight and the spec they build.

use crate::fileerr::FileError;
use crate::files::gains_file::{self, DEFAULT_GAINS};
use crate::files::params_file;
use crate::files::scenario::{apply_dist_scale, Scenario};
use crate::flight::spec::{
    check_duration, check_rate, check_substeps, nominal_from, ControllerSpec, FlightSpec, SimError,
    Traj,
};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// Software-in-the-loop harness for the BCTTC quadrotor firmware.
#[derive(Parser, Debug)]
#[command(name = "firmware-sim", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// One closed-loop flight; prints a metrics table (or JSON).
    Run(RunArgs),
    /// Two controllers on the same flight (the BCTTC and the PD baseline unless told): a
    /// Table II analog.
    Compare(CompareArgs),
    /// Processor-in-the-loop: `run`, with the firmware in a child process, on a board on a
    /// serial port, or in QEMU, in lockstep over the wire.
    Pil(PilArgs),
    /// The gains and options, and the conditions of Theorem 1 with the largest alpha.
    Gains {
        /// `paper`, `baseline`, `yaw-last`, `tuned`, `robust`, `robust-id`, or a TOML file.
        #[arg(long, default_value = gains_file::DEFAULT_GAINS)]
        gains: String,
        /// Plant parameters whose nominal model validates the gains.
        #[arg(long, default_value = "consistent")]
        params: String,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// The largest common scales of d2 and d3 (d1, d4, d5 full) at which the 100 s paper
    /// flight survives and tracks.
    Margin {
        /// `paper`, `baseline`, `yaw-last`, `tuned`, `robust`, `robust-id`, or a TOML file.
        #[arg(long, default_value = gains_file::DEFAULT_GAINS)]
        gains: String,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Monte Carlo: many randomized flights on every core; a summary table (or JSON).
    Batch(BatchArgs),
    /// The survival matrix: every non-empty subset of d1..d5 at full size, randomized flights
    /// each; per subset and overall the completed and tracked fractions.
    Matrix(MatrixArgs),
    /// The tracking envelope: a figure-eight 1 m across at rising peak speeds; RMS and max
    /// position error against speed, and where thrust or tilt saturates.
    Envelope {
        /// `paper`, `baseline`, `yaw-last`, `tuned`, `robust`, `robust-id`, or a TOML file.
        #[arg(long, default_value = gains_file::DEFAULT_GAINS)]
        gains: String,
        /// Which controller flies.
        #[arg(long, value_enum, default_value = "bcttc")]
        controller: ControllerKind,
        /// PX4 parameters, as for `run`.
        #[arg(long)]
        px4_gains: Option<String>,
        /// Write the envelope figure (SVG) into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Every study for every controller named, on the same seeds: one table, rows studies,
    /// columns controllers, each row with the command that reproduces it.
    Scoreboard {
        /// The controllers, comma-separated.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "bcttc,px4,pd"
        )]
        controllers: Vec<ControllerKind>,
        /// Flights per batch study (the matrix flies a fifth of it per subset).
        #[arg(long, default_value_t = 100)]
        runs: u64,
        /// Seed of every randomized study.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Write the table as Markdown to this file.
        #[arg(long)]
        markdown: Option<PathBuf>,
    },
    /// Tune the PX4 peer for this vehicle as a PX4 user does (docs/PX4_TUNING.md): the
    /// thrust model from a static thrust test, then the rate and attitude gains from attitude
    /// steps; prints the chosen set and the evidence.
    Px4Tune {
        /// Write the chosen set as a QGroundControl parameter file.
        #[arg(long)]
        params_file: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// The plant parameters, the limits derived from them, and a feasibility verdict (exit
    /// status 1 when infeasible).
    Params {
        /// `consistent` (Table I with the errata corrected), `paper-literal` (as printed), or
        /// a TOML file.
        #[arg(long, default_value = "consistent")]
        params: String,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
}

/// Which controller flies.
#[derive(
    ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize,
)]
pub enum ControllerKind {
    /// The backpropagating-constraints controller.
    #[default]
    Bcttc,
    /// The PD baseline of Section VI behind an open-loop ESC.
    Pd,
    /// PX4's multicopter cascade (the peer), with `--px4-gains`.
    Px4,
}

impl ControllerKind {
    /// The name on the command line: `bcttc`, `pd` or `px4`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Bcttc => "bcttc",
            Self::Pd => "pd",
            Self::Px4 => "px4",
        }
    }
}

/// Options shared by `run` and `compare`.
#[derive(Args, Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct FlightArgs {
    /// `paper` (Section VI), `paper-cold-start`, `hover`, `step` (examples/step.toml),
    /// `figure-eight` (examples/figure-eight.toml), or a scenario TOML file.
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// Plant parameters: `consistent`, `paper-literal`, or a TOML file [default: the
    /// scenario's, else consistent].
    #[arg(long)]
    pub params: Option<String>,
    /// BCTTC gains: `paper`, `baseline`, `yaw-last`, `tuned`, `robust`, `robust-id`, or a TOML file [default: the scenario's,
    /// else robust-id].
    #[arg(long)]
    pub gains: Option<String>,
    /// PD gains: `flying` (flies behind the open-loop ESC) or `paper` (Section VI).
    #[arg(long, default_value = "flying")]
    pub pd_gains: String,
    /// Which controller flies (`compare`: the first of the two).
    #[arg(long, value_enum, default_value = "bcttc")]
    #[serde(default)]
    pub controller: ControllerKind,
    /// PX4 parameters: `tuned` (for this vehicle, docs/PX4_TUNING.md), `default` (PX4's, which
    /// do not hold this vehicle), a QGroundControl `.params` file or a TOML table of PX4's
    /// names, each file on top of PX4's defaults [default: tuned].
    #[arg(long)]
    #[serde(default)]
    pub px4_gains: Option<String>,
    /// Scale single disturbances, e.g. `d2=0.3,d3=0.3` (1 = Section VI).
    #[arg(long)]
    pub dist_scale: Option<String>,
    /// Control rate of the firmware loop, Hz [default: the scenario's, 1000].
    #[arg(long)]
    pub rate: Option<f64>,
    /// Simulated seconds [default: the scenario's, 100].
    #[arg(long)]
    pub duration: Option<f64>,
    /// RK4 substeps of the plant per control tick [default: the scenario's, else substeps of
    /// at most 0.5 ms: 2 at 1 kHz].
    #[arg(long)]
    pub substeps: Option<u32>,
    /// Turn d1..d5 off.
    #[arg(long)]
    pub no_disturbances: bool,
    /// Inject faults: a comma-separated list of motor, stale, jitter, battery, gust (`all`:
    /// these five), wind, com, prop, payload (`physical`: these four), pose (the motion-capture
    /// pose lost from 30 s, modelled sensors only).
    #[arg(long)]
    pub faults: Option<String>,
    /// Let the controller's nominal model differ from the plant: mass, inertia, thrust and drag
    /// factors and motor constants each off by up to this fraction [default: the scenario's, 0].
    #[arg(long)]
    pub mismatch: Option<f64>,
    /// What the firmware measures: `ideal` (the true state, the paper's assumption), `mocap` (an
    /// IMU every tick, a 100 Hz pose fix 10 ms late, motor-speed telemetry, through the
    /// firmware's estimator), or a TOML file of sensor figures on top of `mocap` [default:
    /// ideal].
    #[arg(long)]
    pub sensors: Option<String>,
    /// Multiply every noise and bias figure of the sensor profile by this factor [default: 1].
    #[arg(long)]
    pub sensor_noise_scale: Option<f64>,
    /// Low-pass the measured position and velocity in the firmware with this time constant, s.
    #[arg(long)]
    pub position_filter: Option<f32>,
    /// Identify the vehicle's thrust factor in flight (the estimator's accelerometer against the
    /// nominal thrust) and let the controller's allocation and Proposition 1's levels follow it
    /// (modelled sensors only).
    #[arg(long)]
    #[serde(default)]
    pub identify: bool,
    /// With `--identify`, identify the drag factor `k` as well, from the propeller's
    /// transients, and let the propeller estimate, the yaw allocation and the propeller stage
    /// follow it (it implies `--identify`).
    #[arg(long)]
    #[serde(default)]
    pub identify_drag: bool,
    /// Seed of the faults and the mismatch draws (`run`, `compare`; `batch` seeds each flight)
    /// [default: the scenario's, 1].
    #[arg(long = "fault-seed")]
    pub fault_seed: Option<u64>,
    /// Fly in wind: `mean=U,dir=DEG,turbulence=none|light|moderate|severe,gust=V@T+D,step=V@T,seed=S`,
    /// any of them (m/s, degrees toward which it blows from x toward y, MIL-F-8785C Dryden
    /// turbulence, a 1 - cosine gust of peak V m/s from T s lasting D s, the mean wind to V
    /// m/s from T s) [default: the scenario's `[wind]`, else the paper's still plant].
    #[arg(long)]
    #[serde(default)]
    pub wind: Option<String>,
    /// Fly time-stamped setpoints from a CSV file (`t,x,y,z,yaw`, optionally `vx,vy,vz`)
    /// instead of the scenario's reference.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Write the figures (SVG) into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Print the metrics as one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// (`run`, `compare`) Write the flight review page, one self-contained HTML file: every
    /// setting, the metrics, the constraints and the outcome, and every figure inline.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Options of `run`.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Shared flight options.
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Write the CSV log (one row per control tick) to this file.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Write the telemetry the board sends (MAVLink 2, QGroundControl's `.tlog`) to this file.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// Script the pilot's receiver (`t,roll,pitch,throttle,yaw,arm,kill,mode[,link]`): the
    /// flight starts disarmed on the ground and flies through the board's arming and failsafe
    /// machine
    #[arg(long)]
    pub rc: Option<PathBuf>,
}

/// Options of `compare`.
#[derive(Args, Debug, Clone)]
pub struct CompareArgs {
    /// Shared flight options; `--controller` is the first side.
    #[command(flatten)]
    pub flight: FlightArgs,
    /// The second side.
    #[arg(long, value_enum, default_value = "pd")]
    pub against: ControllerKind,
}

/// Options of `pil`.
#[derive(Args, Debug, Clone)]
#[command(group(clap::ArgGroup::new("link").required(true).args(["child", "serial", "qemu"])))]
pub struct PilArgs {
    /// The flight, as for `run`.
    #[command(flatten)]
    pub run: RunArgs,
    /// Run the firmware as a child process (`bctt-firmware`), over its stdin and stdout.
    #[arg(long)]
    pub child: bool,
    /// A board on this serial port (a USB-serial adapter, or one end of a pseudo-terminal).
    #[arg(long)]
    pub serial: Option<PathBuf>,
    /// Baud rate of `--serial`.
    #[arg(long, default_value_t = 921_600)]
    pub baud: u32,
    /// Answers without the controller's internals (30 bytes instead of 190), so that a 1 kHz
    /// loop on sensors fits a 921 600 baud UART; the log's controller and estimate columns are
    /// then empty, and the figures that need them are not drawn.
    #[arg(long)]
    pub compact: bool,
    /// The STM32F405 image in QEMU's netduinoplus2, over its emulated USART1.
    #[arg(long)]
    pub qemu: bool,
    /// (`--qemu`) The image [default: boards/stm32f405's `pil` build].
    #[arg(long)]
    pub image: Option<PathBuf>,
    /// Inject faults on the wire: `corrupt=P,drop=P,late=P,silence=T` (seeded by
    /// `--fault-seed`).
    #[arg(long)]
    pub wire_faults: Option<String>,
}

/// Options of `batch`.
#[derive(Args, Debug, Clone)]
pub struct BatchArgs {
    /// Shared flight options (the base flight every run varies).
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Number of flights.
    #[arg(long)]
    pub runs: u64,
    /// Seed of the batch: flight `i` draws from `(seed, i)` alone.
    #[arg(long)]
    pub seed: u64,
}

/// Options of `matrix`.
#[derive(Args, Debug, Clone)]
pub struct MatrixArgs {
    /// Shared flight options (the disturbances are the matrix's own).
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Flights per subset.
    #[arg(long, default_value_t = 20)]
    pub runs: u64,
    /// Seed: flight `i` of every subset draws from `(seed, i)`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// A command-line failure with its exit status.
#[derive(Debug)]
pub enum CliError {
    /// A bad argument or file: exit 2.
    Input(FileError),
    /// The simulation could not run: exit 2.
    Sim(SimError),
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Input(e) => write!(f, "{e}"),
            Self::Sim(e) => write!(f, "{e}"),
        }
    }
}

pub(crate) fn flag_error(flag: &str, message: String) -> CliError {
    CliError::Input(FileError {
        path: "<command line>".into(),
        line: None,
        field: Some(flag.into()),
        message,
    })
}

/// Build the flight a set of options describes.
pub fn flight_spec(a: &FlightArgs, controller: ControllerKind) -> Result<FlightSpec, CliError> {
    let mut sc = Scenario::resolve(&a.scenario).map_err(CliError::Input)?;
    let params_spec = a
        .params
        .clone()
        .or(sc.params.clone())
        .unwrap_or_else(|| "consistent".into());
    let np = params_file::resolve(&params_spec).map_err(CliError::Input)?;
    let nominal = nominal_from(&np.params);
    let sensors = crate::flight::sensors::resolve(
        a.sensors.as_deref().unwrap_or("ideal"),
        a.sensor_noise_scale.unwrap_or(1.0),
    )
    .map_err(CliError::Input)?;
    let estimated = sensors != crate::flight::sensors::Sensing::Ideal;
    let controller = match controller {
        ControllerKind::Bcttc => {
            let g = a
                .gains
                .clone()
                .or(sc.gains.clone())
                .unwrap_or_else(|| DEFAULT_GAINS.into());
            let ng = gains_file::resolve_for(&g, &nominal, estimated).map_err(CliError::Input)?;
            ControllerSpec::Bcttc {
                name: ng.name,
                gains: Box::new(ng.gains),
                options: ng.options,
            }
        }
        ControllerKind::Pd => {
            let g = gains_file::pd_preset(&a.pd_gains).map_err(CliError::Input)?;
            ControllerSpec::Pd {
                name: a.pd_gains.clone(),
                gains: g,
            }
        }
        ControllerKind::Px4 => {
            let p = crate::files::px4_gains::resolve(a.px4_gains.as_deref(), &nominal)
                .map_err(CliError::Input)?;
            ControllerSpec::Px4 {
                name: p.name,
                params: Box::new(p.params),
            }
        }
    };
    if let Some(r) = a.rate {
        sc.rate_hz = check_rate(r).map_err(|m| flag_error("--rate", m))?;
    }
    if let Some(d) = a.duration {
        sc.duration_s = check_duration(d).map_err(|m| flag_error("--duration", m))?;
    }
    if let Some(n) = a.substeps {
        let n = check_substeps(i64::from(n)).map_err(|m| flag_error("--substeps", m))?;
        sc.substeps = Some(n);
    }
    if a.no_disturbances {
        sc.disturbances = [0.0; 5];
    }
    if let Some(p) = &a.trajectory {
        let track = crate::flight::setpoints::Setpoints::read(p).map_err(CliError::Input)?;
        sc.trajectory = Traj::Setpoints(std::sync::Arc::new(track));
    }
    if let Some(s) = &a.dist_scale {
        apply_dist_scale(s, &mut sc.disturbances).map_err(CliError::Input)?;
    }
    let fault_names = match &a.faults {
        Some(list) => {
            crate::flight::faults::parse_list(list).map_err(|m| flag_error("--faults", m))?
        }
        None => sc.faults.clone(),
    };
    let seed = a.fault_seed.unwrap_or(sc.fault_seed);
    let faults = crate::flight::faults::FaultSpec::named(&fault_names, seed)
        .map_err(|m| flag_error("--faults", m))?;
    let mismatch = a.mismatch.unwrap_or(sc.mismatch);
    if !(mismatch.is_finite() && (0.0..0.9).contains(&mismatch)) {
        return Err(flag_error(
            "--mismatch",
            format!("{mismatch} is not in [0, 0.9)"),
        ));
    }
    let nominal = crate::flight::faults::mismatch(&nominal, mismatch, seed);
    let wind = match &a.wind {
        Some(w) => {
            Some(crate::flight::wind::WindSpec::parse(w).map_err(|m| flag_error("--wind", m))?)
        }
        None => sc.wind,
    };
    let identify = a.identify || a.identify_drag;
    if identify && !estimated {
        return Err(flag_error(
            if a.identify {
                "--identify"
            } else {
                "--identify-drag"
            },
            "the thrust factor is identified from the accelerometer: fly on modelled sensors \
             (`--sensors mocap` or a profile file)"
                .into(),
        ));
    }
    if faults.pose_lost.is_some() && !estimated {
        return Err(flag_error(
            "--faults",
            "the `pose` fault loses the motion-capture pose: fly on modelled sensors \
             (`--sensors mocap` or a profile file)"
                .into(),
        ));
    }
    if estimated && sc.disturbances[1] != 0.0 {
        eprintln!(
            "warning: d2 changes the Euler angles with no body rotation: no gyro sees it, the \
             pose fix does, and the estimate is torn between them (docs/ERRATA.md); \
             `--dist-scale d2=0` flies the physical disturbances only"
        );
    }
    Ok(FlightSpec {
        scenario: sc.name.clone(),
        params_name: np.name,
        initial: sc.initial_state(&np.params),
        params: np.params,
        nominal,
        controller,
        trajectory: sc.trajectory.clone(),
        disturbances: sc.disturbances,
        disturbance_phase: [0.0; 5],
        rate_hz: sc.rate_hz,
        duration_s: sc.duration_s,
        substeps: sc
            .substeps
            .unwrap_or_else(|| crate::files::scenario::default_substeps(sc.rate_hz)),
        battery_v: sc.battery_v,
        arm_ms: 100,
        faults,
        fault_names,
        mismatch,
        position_filter_s: a.position_filter,
        identify,
        identify_drag: a.identify_drag,
        sensors,
        wind,
        rc: None,
    })
}

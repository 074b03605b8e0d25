//! The command line of `firmware-sim` (`docs/INTERFACES.md`).

use crate::fileerr::FileError;
use crate::files::gains_file::{self, DEFAULT_GAINS};
use crate::files::params_file;
use crate::files::scenario::{apply_dist_scale, Scenario};
use crate::flight::metrics::IaeHistory;
use crate::flight::observe::{CsvLog, Observer};
use crate::flight::sim::{self, FlightResult};
use crate::flight::spec::{
    check_duration, check_rate, check_substeps, nominal_from, ControllerSpec, FlightSpec, SimError,
    Traj,
};
use crate::show::plots::{self, Trace};
use crate::show::{report, review};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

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

fn flag_error(flag: &str, message: String) -> CliError {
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

/// The firmware child's command line: the flight options, as JSON.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ChildArgs {
    /// The flight.
    pub flight: FlightArgs,
    /// Which controller.
    pub controller: ControllerKind,
}

/// The child's loop for `args`, checked against the `Hello` it was sent.
pub fn child_firmware(
    args: &ChildArgs,
    hello: &firmware::wire::Hello,
) -> Result<sim::InProcess, SimError> {
    let spec =
        flight_spec(&args.flight, args.controller).map_err(|e| SimError::Spec(e.to_string()))?;
    if sim::measure(&spec.initial) != hello.initial {
        return Err(SimError::Spec(
            "wire: the flight starts elsewhere than this firmware's".into(),
        ));
    }
    sim::InProcess::new(&spec)
}

/// A progress bar that appears only once a flight has taken more than a second of wall time.
pub struct Progress {
    bar: indicatif::ProgressBar,
    start: Instant,
    shown: bool,
}

impl Progress {
    /// A hidden bar labelled `label`.
    pub fn new(label: &str) -> Self {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(0),
            indicatif::ProgressDrawTarget::hidden(),
        );
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(label.to_owned());
        Self {
            bar,
            start: Instant::now(),
            shown: false,
        }
    }

    /// Report `done` of `total`.
    pub fn update(&mut self, done: u64, total: u64) {
        if !self.shown && self.start.elapsed().as_secs_f64() > 1.0 {
            self.bar
                .set_draw_target(indicatif::ProgressDrawTarget::stderr());
            self.shown = true;
        }
        self.bar.set_length(total);
        self.bar.set_position(done);
    }

    /// Remove the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Fly one spec with progress, an optional log and an optional trace for plots.
pub fn fly_reporting(
    spec: &FlightSpec,
    log: Option<&Path>,
    trace: Option<&mut dyn Observer>,
    label: &str,
    backend: Option<&mut dyn sim::Backend>,
) -> Result<(FlightResult, f64), CliError> {
    let mut progress = Progress::new(label);
    let t0 = Instant::now();
    let mut on_progress = |d, t| progress.update(d, t);
    let mut own;
    let backend: &mut dyn sim::Backend = match backend {
        Some(b) => b,
        None => {
            own = sim::InProcess::new(spec).map_err(CliError::Sim)?;
            &mut own
        }
    };
    let mut no_trace = ();
    let trace: &mut dyn Observer = match trace {
        Some(t) => t,
        None => &mut no_trace,
    };
    let result = match log {
        Some(path) => {
            let file = crate::atomic::AtomicFile::create(path).map_err(|e| {
                flag_error("--log", format!("cannot write {}: {e}", path.display()))
            })?;
            let mut csv = CsvLog::new(std::io::BufWriter::with_capacity(1 << 20, file))
                .map_err(|e| CliError::Sim(SimError::Io(e)))?;
            let r = sim::fly_with(spec, backend, &mut (&mut csv, trace), &mut on_progress)
                .map_err(CliError::Sim)?;
            let w = csv.finish().map_err(|e| CliError::Sim(SimError::Io(e)))?;
            let file = w
                .into_inner()
                .map_err(|e| CliError::Sim(SimError::Io(e.into_error())))?;
            file.commit().map_err(|e| CliError::Sim(SimError::Io(e)))?;
            r
        }
        None => sim::fly_with(spec, backend, trace, &mut on_progress).map_err(CliError::Sim)?,
    };
    progress.finish();
    Ok((result, t0.elapsed().as_secs_f64()))
}

fn write_plots(
    dir: &Path,
    f: impl FnOnce() -> Result<Vec<PathBuf>, Box<dyn std::error::Error>>,
) -> Result<(), CliError> {
    let files = f().map_err(|e| {
        flag_error(
            "--plots",
            format!("cannot write figures into {}: {e}", dir.display()),
        )
    })?;
    for f in files {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}

fn check_plot_dir(dir: &Option<PathBuf>) -> Result<(), CliError> {
    if let Some(d) = dir {
        std::fs::create_dir_all(d)
            .map_err(|e| flag_error("--plots", format!("cannot create {}: {e}", d.display())))?;
    }
    Ok(())
}

/// The review page's file, opened before the flight so that a bad path fails at once.
fn open_report(path: &Option<PathBuf>) -> Result<Option<crate::atomic::AtomicFile>, CliError> {
    path.as_ref()
        .map(|p| {
            crate::atomic::AtomicFile::create(p)
                .map_err(|e| flag_error("--report", format!("cannot write {}: {e}", p.display())))
        })
        .transpose()
}

fn figures_or_error(
    f: Result<Vec<plots::Figure>, Box<dyn std::error::Error>>,
) -> Result<Vec<plots::Figure>, CliError> {
    f.map_err(|e| flag_error("--plots", format!("cannot draw the figures: {e}")))
}

fn save_page(file: crate::atomic::AtomicFile, page: &str, path: &Path) -> Result<(), CliError> {
    review::write_page(file, page)
        .map_err(|e| flag_error("--report", format!("cannot write {}: {e}", path.display())))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// The `.tlog` writer of `--tlog`, when asked for.
type TlogFile = crate::show::tlog::Tlog<std::io::BufWriter<crate::atomic::AtomicFile>>;

fn open_tlog(path: &Option<PathBuf>, rate_hz: f64) -> Result<Option<TlogFile>, CliError> {
    let Some(path) = path else {
        return Ok(None);
    };
    let file = crate::atomic::AtomicFile::create(path)
        .map_err(|e| flag_error("--tlog", format!("cannot write {}: {e}", path.display())))?;
    Ok(Some(crate::show::tlog::Tlog::new(
        std::io::BufWriter::new(file),
        rate_hz,
    )))
}

fn close_tlog(t: TlogFile, path: &Path) -> Result<(), CliError> {
    let fail =
        |e: std::io::Error| flag_error("--tlog", format!("cannot write {}: {e}", path.display()));
    let w = t.finish().map_err(fail)?;
    let file = w.into_inner().map_err(|e| fail(e.into_error()))?;
    file.commit().map_err(fail)
}

fn run(a: &RunArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    let mut spec = flight_spec(&a.flight, a.flight.controller)?;
    if let Some(path) = &a.rc {
        let script = crate::flight::rc::RcScript::read(path).map_err(CliError::Input)?;
        spec.rc = Some(std::sync::Arc::new(script));
    }
    run_spec(a, &spec, None, out)
}

/// `run` of `spec`, in process or against the firmware at the far end of `remote`.
fn run_spec(
    a: &RunArgs,
    spec: &FlightSpec,
    mut remote: Option<&mut crate::wire::pil::Remote>,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    check_plot_dir(&a.flight.plots)?;
    let report_file = open_report(&a.flight.report)?;
    let ticks = (spec.duration_s * spec.rate_hz).round() as u64;
    let drawn = a.flight.plots.is_some() || report_file.is_some();
    let mut trace = drawn.then(|| Trace::new(ticks, 5000));
    let kind = spec.controller.kind();
    let mut step = match &spec.trajectory {
        Traj::Step(s) => Some(crate::flight::metrics::StepWatch::new(*s)),
        _ => None,
    };
    let mut tlog = open_tlog(&a.tlog, spec.rate_hz)?;
    let (r, wall) = {
        let mut obs = ((trace.as_mut(), step.as_mut()), tlog.as_mut());
        let backend = remote.as_deref_mut().map(|r| r as &mut dyn sim::Backend);
        fly_reporting(spec, a.log.as_deref(), Some(&mut obs), kind, backend)?
    };
    if let (Some(t), Some(path)) = (tlog, &a.tlog) {
        close_tlog(t, path)?;
    }
    let wire = remote.as_ref().map(|r| r.stats);
    let response = step
        .as_ref()
        .map(crate::flight::metrics::StepWatch::response);
    if a.flight.json {
        let mut v = report::to_json(spec, &r, wall);
        if let (Some(resp), Some(o)) = (response, v.as_object_mut()) {
            o.insert(
                "step".into(),
                serde_json::to_value(resp).unwrap_or_default(),
            );
        }
        if let (Some(w), Some(o)) = (wire, v.as_object_mut()) {
            o.insert("wire".into(), serde_json::to_value(w).unwrap_or_default());
        }
        if let (true, Some(o)) = (spec.rc.is_some(), v.as_object_mut()) {
            o.insert("arming".into(), report::arming_json(&r));
        }
        let _ = writeln!(out, "{v}");
    } else {
        let _ = write!(out, "{}", report::to_table(spec, &r, wall));
        if spec.rc.is_some() {
            let _ = write!(out, "{}", report::arming_lines(&r));
        }
        if let Some(w) = wire {
            let _ = writeln!(out, "{}", crate::wire::pil::describe(&w));
        }
        if let Some(s) = response {
            let f = |v: Option<f64>| v.map_or_else(|| "—".to_owned(), |v| format!("{v:.2} s"));
            let _ = writeln!(
                out,
                "step of {:.2} m in {}: rise (10-90 %) {}, overshoot {:.1} %, settled to {} m after {}",
                s.size_m,
                ["x", "y", "z"][s.axis],
                f(s.rise_s),
                100.0 * s.overshoot,
                crate::flight::metrics::STEP_SETTLE_BAND_M,
                f(s.settling_s)
            );
        }
    }
    if let Some(t) = &trace {
        let mut figures = figures_or_error(plots::flight_svgs(kind, &t.rows, &spec.params))?;
        let arming =
            plots::arming_svg(kind, &r.arming, spec.duration_s).map(|f| f.into_iter().collect());
        figures.splice(1..1, figures_or_error(arming)?);
        if let Some(dir) = &a.flight.plots {
            write_plots(dir, || Ok(plots::write_figures(dir, &figures)?))?;
        }
        if let (Some(file), Some(path)) = (report_file, &a.flight.report) {
            let flown = review::Flown {
                spec,
                result: &r,
                figures: &figures,
            };
            save_page(file, &review::flight_page(&flown), path)?;
        }
    }
    Ok(report::passed(spec, &r))
}

/// `pil`: `run` against the firmware elsewhere.
fn pil(a: &PilArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    if a.run.rc.is_some() {
        return Err(flag_error(
            "--rc",
            "the pilot's script flies in process (`run --rc`): the wire carries no receiver \
             channels"
                .into(),
        ));
    }
    let spec = flight_spec(&a.run.flight, a.run.flight.controller)?;
    let faults = match &a.wire_faults {
        Some(s) => {
            crate::wire::pil::WireFaults::parse(s).map_err(|m| flag_error("--wire-faults", m))?
        }
        None => crate::wire::pil::WireFaults::default(),
    };
    let mut remote = if a.child {
        let args = ChildArgs {
            flight: a.run.flight.clone(),
            controller: a.run.flight.controller,
        };
        crate::wire::pil::Remote::child(&args, &spec, faults, !a.compact)
    } else if let Some(path) = &a.serial {
        crate::wire::pil::Remote::serial(path, a.baud, &spec, faults, !a.compact)
    } else {
        crate::wire::pil::Remote::qemu(a.image.as_deref(), &spec, faults, !a.compact)
    }
    .map_err(CliError::Sim)?;
    run_spec(&a.run, &spec, Some(&mut remote), out)
}

fn compare(a: &FlightArgs, against: ControllerKind, out: &mut dyn Write) -> Result<bool, CliError> {
    if against == a.controller {
        return Err(flag_error(
            "--against",
            format!("the same controller as `--controller {}`", against.name()),
        ));
    }
    let sb = flight_spec(a, a.controller)?;
    let sp = flight_spec(a, against)?;
    let (kb, kp) = (a.controller.name(), against.name());
    check_plot_dir(&a.plots)?;
    let report_file = open_report(&a.report)?;
    let ticks = (sb.duration_s * sb.rate_hz).round() as u64;
    let dt = 1.0 / sb.rate_hz;
    let drawn = a.plots.is_some() || report_file.is_some();
    let mut tb = drawn.then(|| Trace::new(ticks, 5000));
    let mut tp = drawn.then(|| Trace::new(ticks, 5000));
    let (mut hb, mut hp) = (IaeHistory::new(dt), IaeHistory::new(dt));
    let (rb, wb) = fly_observed(&sb, &mut hb, tb.as_mut(), kb)?;
    let (rp, wp) = fly_observed(&sp, &mut hp, tp.as_mut(), kp)?;
    let side_b = report::Side {
        spec: &sb,
        result: &rb,
        history: &hb,
    };
    let side_p = report::Side {
        spec: &sp,
        result: &rp,
        history: &hp,
    };
    let table = report::compare_table(side_b, side_p);
    if a.json {
        let _ = writeln!(out, "{}", report::compare_json(side_b, side_p, wb, wp));
    } else {
        let _ = write!(out, "{table}");
    }
    if let (Some(tb), Some(tp)) = (&tb, &tp) {
        let fb = figures_or_error(plots::flight_svgs(kb, &tb.rows, &sb.params))?;
        let fp = figures_or_error(plots::flight_svgs(kp, &tp.rows, &sp.params))?;
        let names = [kb.to_uppercase(), kp.to_uppercase()];
        let fc = figures_or_error(plots::compare_svgs(
            &tb.rows,
            &tp.rows,
            [&names[0], &names[1]],
        ))?;
        if let Some(dir) = &a.plots {
            write_plots(dir, || {
                let all: Vec<_> = fb.iter().chain(&fp).chain(&fc).cloned().collect();
                Ok(plots::write_figures(dir, &all)?)
            })?;
        }
        if let (Some(file), Some(path)) = (report_file, &a.report) {
            let b = review::Flown {
                spec: &sb,
                result: &rb,
                figures: &fb,
            };
            let p = review::Flown {
                spec: &sp,
                result: &rp,
                figures: &fp,
            };
            save_page(file, &review::compare_page(&b, &p, &table, &fc), path)?;
        }
    }
    // The comparison passes when the first side's flight does; the second is shown, not judged.
    Ok(report::passed(&sb, &rb))
}

/// Fly with progress, handing every row to `obs` and, when plotting, to the trace.
fn fly_observed(
    spec: &FlightSpec,
    obs: &mut dyn Observer,
    trace: Option<&mut Trace>,
    label: &str,
) -> Result<(FlightResult, f64), CliError> {
    let mut progress = Progress::new(label);
    let t0 = Instant::now();
    let mut no_trace = ();
    let trace: &mut dyn Observer = match trace {
        Some(t) => t,
        None => &mut no_trace,
    };
    let r = sim::fly(spec, &mut (obs, trace), &mut |d, t| progress.update(d, t))
        .map_err(CliError::Sim)?;
    progress.finish();
    Ok((r, t0.elapsed().as_secs_f64()))
}

fn margin(gains: &str, json: bool, out: &mut dyn Write) -> Result<bool, CliError> {
    let args = FlightArgs {
        scenario: "paper".into(),
        gains: Some(gains.into()),
        pd_gains: "flying".into(),
        ..FlightArgs::default()
    };
    let spec = flight_spec(&args, ControllerKind::Bcttc)?;
    let v = crate::studies::margin::report(&spec).map_err(CliError::Sim)?;
    if json {
        let _ = writeln!(out, "{v}");
    } else {
        let _ = writeln!(
            out,
            "margins of `{gains}` on the 100 s paper flight (d1, d4, d5 full; d2 = d3 = s):"
        );
        for (name, what) in [
            (
                "survive",
                "completes, no violation, position error < 1 m after 20 s",
            ),
            (
                "track",
                "position error < 0.5 m and yaw error < 0.5 rad after 20 s",
            ),
            (
                "track_position",
                "position error < 0.5 m after 20 s, yaw aside, as the matrix counts",
            ),
        ] {
            let _ = writeln!(
                out,
                "  {name:<14} s = {:.4}  ({what})",
                v[name].as_f64().unwrap_or(0.0)
            );
            let iae = &v[format!("{name}_iae")];
            if iae.is_object() {
                let _ = writeln!(
                    out,
                    "                 IAE at that s: x {:.3}, y {:.3}, z {:.3} m s, psi {:.3} rad s",
                    iae["x"].as_f64().unwrap_or(0.0),
                    iae["y"].as_f64().unwrap_or(0.0),
                    iae["z"].as_f64().unwrap_or(0.0),
                    iae["psi"].as_f64().unwrap_or(0.0)
                );
            }
            let _ = writeln!(
                out,
                "                 scales flown [s, passed]: {}",
                v[format!("{name}_flown")]
            );
        }
    }
    Ok(true)
}

fn matrix(a: &MatrixArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    let f = &a.flight;
    for (set, flag) in [
        (f.no_disturbances, "--no-disturbances"),
        (f.dist_scale.is_some(), "--dist-scale"),
        (f.report.is_some(), "--report"),
        (f.plots.is_some(), "--plots"),
    ] {
        if set {
            return Err(flag_error(
                flag,
                "not for `matrix`, which sets the disturbances and draws no figure".into(),
            ));
        }
    }
    if a.runs == 0 {
        return Err(flag_error(
            "--runs",
            "at least one flight per subset".into(),
        ));
    }
    let mut spec = flight_spec(f, f.controller)?;
    spec.nominal = nominal_from(&spec.params);
    let total = a.runs * u64::from(crate::studies::matrix::SUBSETS);
    let bar = crate::studies::batch::flights_bar("matrix", total);
    let m = crate::studies::matrix::matrix(&spec, a.runs, a.seed, spec.mismatch, &|d| {
        bar.set_position(d)
    });
    bar.finish_and_clear();
    if f.json {
        let _ = writeln!(out, "{}", serde_json::to_value(&m).unwrap_or_default());
    } else {
        let _ = write!(out, "{}", crate::studies::matrix::table(&m));
    }
    Ok(m.panics_or_refused == 0 && m.completed_fraction == 1.0)
}

/// What `envelope` flies: the controller and its gains.
pub struct EnvelopeArgs<'a> {
    /// BCTTC gains.
    pub gains: &'a str,
    /// Which controller.
    pub controller: ControllerKind,
    /// PX4 parameters.
    pub px4_gains: Option<&'a str>,
}

fn envelope(
    e: &EnvelopeArgs<'_>,
    plots: &Option<PathBuf>,
    json: bool,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    let args = FlightArgs {
        scenario: "hover".into(),
        gains: Some(e.gains.into()),
        pd_gains: "flying".into(),
        px4_gains: e.px4_gains.map(str::to_owned),
        ..FlightArgs::default()
    };
    check_plot_dir(plots)?;
    let base = flight_spec(&args, e.controller)?;
    let e = crate::studies::envelope::envelope(&base).map_err(CliError::Sim)?;
    if json {
        let _ = writeln!(out, "{}", serde_json::to_value(&e).unwrap_or_default());
    } else {
        let _ = write!(out, "{}", crate::studies::envelope::table(&e));
    }
    if let Some(dir) = plots {
        let figs = figures_or_error(plots::envelope_svg(&e).map(|f| vec![f]))?;
        write_plots(dir, || Ok(plots::write_figures(dir, &figs)?))?;
    }
    Ok(e.points.iter().all(|p| p.completed))
}

fn gains_report(
    gains: &str,
    params: &str,
    json: bool,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    let np = params_file::resolve(params).map_err(CliError::Input)?;
    let ng = gains_file::resolve(gains, &nominal_from(&np.params)).map_err(CliError::Input)?;
    let cert = bctt_core::theorem::certificate(&ng.gains);
    let g = &ng.gains;
    let o = &ng.options;
    if json {
        let conditions: Vec<_> = cert
            .conditions
            .iter()
            .map(|c| {
                serde_json::json!({"condition": c.text,
                    "alpha_max": if c.alpha_max.is_finite() { serde_json::json!(c.alpha_max) } else { serde_json::Value::Null },
                    "holds": c.alpha_max > 0.0})
            })
            .collect();
        let v = serde_json::json!({
            "gains_name": ng.name,
            "gains": {"p11": g.p11, "p12": g.p12, "p2": g.p2, "p3": g.p3, "p4": g.p4, "p5": g.p5,
                "k11": g.k11, "k12": g.k12, "k2": g.k2, "k4": g.k4, "k5": g.k5, "beta": g.beta,
                "gamma_l": g.gamma_l, "gamma_rho": g.gamma_rho, "kappa_l": g.kappa_l,
                "kappa_rho": g.kappa_rho, "tanh_width": g.tanh_width, "filter_tc": g.filter_tc},
            "options": format!("{o:?}"),
            "alpha": cert.alpha,
            "certificate_holds": cert.holds(),
            "limiting": cert.limiting().text,
            "conditions": conditions,
            "design": ng.design.map(|d| serde_json::json!({
                "motor_slew_rad_s2": d.motor_slew,
                "motor_range_rad_s": d.motor_range,
                "roll_pitch_authority_rad_s2": d.roll_pitch_authority,
                "yaw_authority_rad_s2": d.yaw_authority,
                "bandwidths_1_s": {"position": d.bandwidths[0], "attitude_filter": d.bandwidths[1],
                    "angle": d.bandwidths[2], "rate": d.bandwidths[3],
                    "propeller": d.bandwidths[4], "motor": d.bandwidths[5]},
            })),
        });
        let _ = writeln!(out, "{v}");
    } else {
        let _ = writeln!(out, "gains `{}`", ng.name);
        let _ = writeln!(
            out,
            "  P11 {:?}  P12 {:?}  K11 {:?}  K12 {:?}  epsilon1 {}",
            g.p11, g.p12, g.k11, g.k12, g.filter_tc[0]
        );
        let _ = writeln!(
            out,
            "  P2 {:?}  K2 {:?}  epsilon2 {}",
            g.p2, g.k2, g.filter_tc[1]
        );
        let _ = writeln!(out, "  P3 {:?}  epsilon3 {}", g.p3, g.filter_tc[2]);
        let _ = writeln!(
            out,
            "  P4 {:?}  K4 {:?}  epsilon4 {}",
            g.p4, g.k4, g.filter_tc[3]
        );
        let _ = writeln!(
            out,
            "  P5 {:?}  K5 {:?}  epsilon5 {}",
            g.p5, g.k5, g.filter_tc[4]
        );
        let _ = writeln!(
            out,
            "  beta {:?}  gamma_L {:?}  gamma_rho {:?}",
            g.beta, g.gamma_l, g.gamma_rho
        );
        let _ = writeln!(
            out,
            "  kappa_L {:?}  kappa_rho {:?}  epsilon (tanh) {}",
            g.kappa_l, g.kappa_rho, g.tanh_width
        );
        let _ = writeln!(out, "options {o:?}");
        if let Some(d) = &ng.design {
            let b = d.bandwidths;
            let _ = writeln!(
                out,
                "designed from: motor slew {:.0} rad/s^2 over {:.2} rad/s, torque authority roll/pitch {:.2} rad/s^2 (at the cap), yaw {:.2} rad/s^2 (at hover)",
                d.motor_slew, d.motor_range, d.roll_pitch_authority, d.yaw_authority
            );
            let _ = writeln!(
                out,
                "  bandwidths 1/s: position {:.3}, attitude filter {:.3}, angle {:.3}, rate {:.3}, propeller {:.3}, motor {:.3}",
                b[0], b[1], b[2], b[3], b[4], b[5]
            );
        }
        let _ = writeln!(
            out,
            "Theorem 1, the conditions below (129), each solved for alpha:"
        );
        for c in &cert.conditions {
            let bound = if c.alpha_max.is_finite() {
                format!("{:>10.4}", c.alpha_max)
            } else {
                "       any".into()
            };
            let _ = writeln!(
                out,
                "  {:<40} alpha <= {bound}  {}",
                c.text,
                if c.alpha_max > 0.0 { "ok" } else { "FAILS" }
            );
        }
        if cert.holds() {
            let _ = writeln!(
                out,
                "largest alpha {:.4} (limited by {})",
                cert.alpha,
                cert.limiting().text
            );
        } else {
            let _ = writeln!(out, "no alpha > 0: the certificate fails");
        }
        let _ = writeln!(out, "(a certificate is necessary, not sufficient: the paper's gains hold one and are unstable at hover)");
    }
    Ok(cert.holds())
}

fn batch(a: &BatchArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    if a.flight.report.is_some() || a.flight.plots.is_some() {
        let flag = if a.flight.report.is_some() {
            "--report"
        } else {
            "--plots"
        };
        return Err(flag_error(
            flag,
            "applies to `run` and `compare`, not to `batch`".into(),
        ));
    }
    if a.runs == 0 {
        return Err(flag_error("--runs", "at least one flight".into()));
    }
    // The base flight carries the faults; the mismatch is drawn per flight, not once, from the
    // plant's own parameters.
    let mut spec = flight_spec(&a.flight, a.flight.controller)?;
    spec.nominal = nominal_from(&spec.params);
    let names: Vec<String> = spec.fault_names.iter().map(|s| s.to_string()).collect();
    let mismatch = spec.mismatch;
    let v = crate::studies::batch::run_with_progress(&spec, a.runs, a.seed, &names, mismatch);
    if a.flight.json {
        let _ = writeln!(out, "{}", v.to_json());
    } else {
        let _ = write!(out, "{}", crate::studies::batch::table(&v));
    }
    Ok(v.clean())
}

fn scoreboard(
    controllers: &[ControllerKind],
    runs: u64,
    seed: u64,
    json: bool,
    markdown: Option<&Path>,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    let mut unique = controllers.to_vec();
    unique.dedup();
    if unique.is_empty() || unique.len() != controllers.len() {
        return Err(flag_error(
            "--controllers",
            "name each controller once".into(),
        ));
    }
    if runs == 0 {
        return Err(flag_error("--runs", "at least one flight".into()));
    }
    let file = markdown
        .map(|p| {
            crate::atomic::AtomicFile::create(p)
                .map_err(|e| flag_error("--markdown", format!("cannot write {}: {e}", p.display())))
        })
        .transpose()?;
    let names: Vec<&str> = controllers.iter().map(|c| c.name()).collect();
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "scoreboard [{bar:30}] {pos}/{len} studies x controllers {elapsed_precise} (eta {eta}): {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let b = crate::studies::scoreboard::board(
        &names,
        runs,
        seed,
        &scoreboard_flight,
        &mut |d, t, what| {
            bar.set_length(t);
            bar.set_position(d);
            bar.set_message(what.to_owned());
        },
    )
    .map_err(|e| CliError::Sim(SimError::Spec(e)))?;
    bar.finish_and_clear();
    if let (Some(mut f), Some(p)) = (file, markdown) {
        let text = crate::studies::scoreboard::markdown(&b, &names);
        f.write_all(text.as_bytes())
            .and_then(|()| f.commit())
            .map_err(|e| flag_error("--markdown", format!("cannot write {}: {e}", p.display())))?;
        eprintln!("wrote {}", p.display());
    }
    if json {
        let _ = writeln!(out, "{}", serde_json::to_value(&b).unwrap_or_default());
    } else {
        let _ = write!(out, "{}", crate::studies::scoreboard::table(&b, &names));
    }
    Ok(true)
}

/// What the command line `line` (without `firmware-sim`) flies, for the scoreboard: it parses
/// the line as the CLI does and builds its flights as the command would.
pub fn scoreboard_flight(line: &str) -> Result<crate::studies::scoreboard::Flight, String> {
    use crate::studies::scoreboard::Flight;
    let cli = Cli::try_parse_from(std::iter::once("firmware-sim").chain(line.split_whitespace()))
        .map_err(|e| e.to_string())?;
    let spec = |f: &FlightArgs| -> Result<FlightSpec, String> {
        flight_spec(f, f.controller).map_err(|e| e.to_string())
    };
    let plant_nominal = |mut s: FlightSpec| {
        s.nominal = nominal_from(&s.params);
        s
    };
    Ok(match cli.command {
        Command::Run(a) => Flight::Run(spec(&a.flight)?),
        Command::Batch(a) => Flight::Batch {
            spec: plant_nominal(spec(&a.flight)?),
            runs: a.runs,
            seed: a.seed,
        },
        Command::Matrix(a) => Flight::Matrix {
            spec: plant_nominal(spec(&a.flight)?),
            runs: a.runs,
            seed: a.seed,
        },
        Command::Envelope {
            gains,
            controller,
            px4_gains,
            ..
        } => {
            let args = FlightArgs {
                scenario: "hover".into(),
                gains: Some(gains),
                pd_gains: "flying".into(),
                px4_gains,
                ..FlightArgs::default()
            };
            Flight::Envelope(flight_spec(&args, controller).map_err(|e| e.to_string())?)
        }
        _ => return Err(format!("`{line}` is not a command the scoreboard flies")),
    })
}

fn px4_tune(file: Option<&Path>, json: bool, out: &mut dyn Write) -> Result<bool, CliError> {
    use crate::studies::px4_tune as t;
    let model = bctt_core::NominalModel::consistent();
    let Some((params, [roll, yaw, position])) = t::tune(&model) else {
        let _ = writeln!(out, "no candidate of the grid passed on some axis");
        return Ok(false);
    };
    let changed: Vec<(&str, f32)> = bctt_core::Px4Params::names()
        .filter_map(|n| {
            let v = params.get(n)?;
            (Some(v) != bctt_core::Px4Params::px4_default().get(n)).then_some((n, v))
        })
        .collect();
    if let Some(path) = file {
        let mut text = String::from(
            "# PX4 peer tuned for the consistent vehicle by `firmware-sim px4-tune`\n\
             # Vehicle-Id\tComponent-Id\tName\tValue\tType\n",
        );
        for (n, v) in &changed {
            text.push_str(&format!("1\t1\t{n}\t{v}\t9\n"));
        }
        std::fs::write(path, text).map_err(|e| {
            flag_error(
                "--params-file",
                format!("cannot write {}: {e}", path.display()),
            )
        })?;
        eprintln!("wrote {}", path.display());
    }
    if json {
        let v = serde_json::json!({
            "changed": changed.iter().map(|(n, v)| (n.to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
            "roll": roll, "yaw": yaw, "position": position,
            "max_overshoot": t::MAX_OVERSHOOT, "gain_margin": t::GAIN_MARGIN,
        });
        let _ = writeln!(out, "{v}");
    } else {
        let _ = writeln!(
            out,
            "attitude steps of {} rad and a {} m step in y from hover; accepted: overshoot <= {:.0} %, settled within {:.0} % with the gains and with the inner loop's x{}",
            t::STEP_RAD,
            t::POSITION_STEP.0,
            100.0 * t::MAX_OVERSHOOT,
            100.0 * t::SETTLE_BAND,
            t::GAIN_MARGIN
        );
        for (stage, r, inner, outer) in [
            ("roll/pitch", roll, "rate P x K", "attitude P"),
            ("yaw", yaw, "rate P x K", "attitude P"),
            ("velocity", position, "velocity P", "position P"),
        ] {
            let c = r.candidate;
            let _ = writeln!(
                out,
                "  {stage:<10} {inner} {:.2}, D/P {:.3} s, {outer} {:.2}: overshoot {:.1} %, settled after {:.3} s (x{}: {:.3} s)",
                c.inner_p,
                c.d_over_p,
                c.outer_p,
                100.0 * r.nominal.overshoot,
                r.nominal.settling_s.unwrap_or(f64::NAN),
                t::GAIN_MARGIN,
                r.raised.settling_s.unwrap_or(f64::NAN)
            );
        }
        let _ = writeln!(out, "parameters that differ from PX4's defaults:");
        for (n, v) in &changed {
            let _ = writeln!(out, "  {n:<18} {v}");
        }
    }
    Ok(true)
}

/// Run a parsed command line, printing to `out`; returns the exit status: 0 on a completed
/// flight (or a feasible parameter set), 1 when the flight diverged or a constraint was
/// violated (or the set is infeasible), 2 on bad arguments or a bad file.
pub fn execute(cli: &Cli, out: &mut dyn Write) -> u8 {
    let result = match &cli.command {
        Command::Run(a) => run(a, out),
        Command::Compare(a) => compare(&a.flight, a.against, out),
        Command::Pil(a) => pil(a, out),
        Command::Batch(a) => batch(a, out),
        Command::Margin { gains, json } => margin(gains, *json, out),
        Command::Envelope {
            gains,
            controller,
            px4_gains,
            plots,
            json,
        } => {
            let e = EnvelopeArgs {
                gains,
                controller: *controller,
                px4_gains: px4_gains.as_deref(),
            };
            envelope(&e, plots, *json, out)
        }
        Command::Matrix(a) => matrix(a, out),
        Command::Px4Tune { params_file, json } => px4_tune(params_file.as_deref(), *json, out),
        Command::Scoreboard {
            controllers,
            runs,
            seed,
            json,
            markdown,
        } => scoreboard(controllers, *runs, *seed, *json, markdown.as_deref(), out),
        Command::Gains {
            gains,
            params,
            json,
        } => gains_report(gains, params, *json, out),
        Command::Params { params, json } => match params_file::resolve(params) {
            Ok(np) => {
                if *json {
                    let _ = writeln!(out, "{}", params_file::to_json(&np));
                } else {
                    let _ = write!(out, "{}", params_file::to_table(&np));
                }
                Ok(np.params.feasibility([1.0; 5]).is_feasible())
            }
            Err(e) => Err(CliError::Input(e)),
        },
    };
    match result {
        Ok(true) => 0,
        Ok(false) => 1,
        Err(e) => {
            eprintln!("error: {e}");
            2
        }
    }
}

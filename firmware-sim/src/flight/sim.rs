//! The lockstep software-in-the-loop: the real firmware loop ticks every `1/rate` seconds
//! against simulated ESCs, sensors and battery, and the plant integrates between ticks.

use crate::flight::faults::{SensorFaults, WithGusts};
use crate::flight::hal::{
    SimBattery, SimClock, SimEsc, SimImu, SimPose, SimSensors, SimSource, SimTelemetry,
};
use crate::flight::metrics::Metrics;
pub use crate::flight::observe::Supervision;
use crate::flight::observe::{Observer, Row};
use crate::flight::sensors::{Sensing, SensorModel, SensorProfile};
use crate::flight::spec::{ControllerSpec, FlightSpec, SimError, Traj};
use bctt_core::{Bctt, Config, Measurement, NominalModel, Pd, Px4, Reference, Trajectory};
use firmware::arming::{self, ChannelMap, Limits, Mode, Pilot};
use firmware::supervise::{self, Guided, Readings, Supervisor};
use firmware::wire::{Answer, Inputs, Node, Samples, Status, ToHost};
use firmware::{ControlOutput, FlightController, FlightLoop};
use nalgebra::Vector4;
use plant::{esc, PaperDisturbances, Plant, State};

/// Telemetry frames kept by the simulated firmware.
pub const TELEMETRY_FRAMES: usize = 64;

/// The ground's height under a piloted flight (`--rc`), m.
pub const GROUND_M: f64 = 0.0;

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
    /// PX4's cascade.
    Px4(Box<Px4>),
}

impl FlightController for AnyController {
    #[inline]
    fn set_supply(&mut self, volts: f32) -> Result<(), bctt_core::StepError> {
        match self {
            Self::Bctt(c) => c.set_supply(volts),
            Self::Pd(c) => c.set_supply(volts),
            Self::Px4(c) => FlightController::set_supply(&mut **c, volts),
        }
    }

    #[inline]
    fn set_thrust_factor(&mut self, factor: f32) -> Result<(), bctt_core::StepError> {
        match self {
            Self::Bctt(c) => FlightController::set_thrust_factor(&mut **c, factor),
            Self::Pd(c) => c.set_thrust_factor(factor),
            Self::Px4(c) => FlightController::set_thrust_factor(&mut **c, factor),
        }
    }

    #[inline]
    fn set_drag_factor(&mut self, factor: f32) -> Result<(), bctt_core::StepError> {
        match self {
            Self::Bctt(c) => FlightController::set_drag_factor(&mut **c, factor),
            Self::Pd(c) => c.set_drag_factor(factor),
            Self::Px4(c) => FlightController::set_drag_factor(&mut **c, factor),
        }
    }

    #[inline]
    fn observe(&mut self, meas: &Measurement, voltages: &[f32; 4]) {
        if let Self::Bctt(c) = self {
            FlightController::observe(&mut **c, meas, voltages);
        }
    }

    #[inline]
    fn identified_drag_factor(&self) -> Option<f32> {
        match self {
            Self::Bctt(c) => FlightController::identified_drag_factor(&**c),
            Self::Pd(_) | Self::Px4(_) => None,
        }
    }

    #[inline]
    fn identified_back_emf_factor(&self) -> Option<f32> {
        match self {
            Self::Bctt(c) => FlightController::identified_back_emf_factor(&**c),
            Self::Pd(_) | Self::Px4(_) => None,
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
            Self::Px4(c) => c.control(meas, reference),
        }
    }
}

/// The simulated flight controller.
pub type SimFlightLoop =
    FlightLoop<AnyController, SimEsc, SimSource, SimBattery, Guided<Traj>, TELEMETRY_FRAMES>;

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
        /// Which of the ways to lose a flight it was.
        loss: Loss,
    },
}

/// The ways a flight is lost, as a batch counts them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loss {
    /// Roll or pitch past [`DIVERGED_TILT_RAD`].
    Tilt,
    /// Position error past [`DIVERGED_POSITION_ERROR_M`].
    Position,
    /// The plant's state stopped being finite.
    NonFinite,
    /// The firmware latched a fault (and commanded zero throttle).
    FirmwareFault,
    /// The firmware stopped answering for the link timeout; the ESCs cut the throttle.
    Link,
}

/// The model the controller of a spec is built on: the spec's nominal model, and on modelled
/// sensors a top motor speed `w_e^m` less what the estimate's motor speeds may lie from the
/// truth: [`estimator::Config::motor_speed_margin`] of the estimator [`build_source`] runs,
/// for the profile's telemetry. The speed guard of (28) holds the speed it is fed, so that on
/// an estimate it must hold it that much lower for the motors to stay below `w_e^m`;
/// Proposition 1's levels follow the lower top.
pub fn controller_model(spec: &FlightSpec) -> Result<NominalModel, SimError> {
    let mut m = spec.nominal;
    if let Sensing::Modelled { profile, .. } = &spec.sensors {
        let noise = (
            profile.telemetry_noise as f32,
            profile.telemetry_step as f32,
        );
        m.we_max -= estimator_config(spec, profile, 1.0 / spec.rate_hz)
            .motor_speed_margin(noise.0, noise.1)
            .map_err(|e| SimError::Spec(format!("sensors: {e}")))?;
    }
    Ok(m)
}

/// Build the controller of a spec, on [`controller_model`], its filters started at the
/// spec's initial state.
pub fn build_controller(spec: &FlightSpec, dt: f32) -> Result<AnyController, SimError> {
    controller_at(spec, dt, &measure(&spec.initial))
}

/// [`build_controller`], its filters started at `meas`.
pub fn controller_at(
    spec: &FlightSpec,
    dt: f32,
    meas: &Measurement,
) -> Result<AnyController, SimError> {
    let meas = *meas;
    let model = controller_model(spec)?;
    Ok(match &spec.controller {
        ControllerSpec::Bcttc { gains, options, .. } => {
            let cfg = Config::try_new(model, **gains, *options, dt).map_err(SimError::Config)?;
            AnyController::Bctt(Box::new(Bctt::new(cfg, &meas)))
        }
        ControllerSpec::Pd { gains, .. } => AnyController::Pd(Pd::new(model, *gains)),
        ControllerSpec::Px4 { params, .. } => AnyController::Px4(Box::new(
            Px4::new(model, **params, dt).map_err(|e| SimError::Spec(format!("px4: {e}")))?,
        )),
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
    /// What the firmware identified (`--identify`).
    pub identified: Option<Identified>,
    /// The arming machine's periods that changed its state or said something (in process),
    /// with their time, s.
    pub arming: Vec<(f64, Supervision)>,
}

/// The thrust and drag factors the firmware identified, against what it should have found.
///
/// The accelerometer sees the thrust per unit of the model's thrust, and the model's thrust is
/// `b_nom sum(w_est^2) / m_nom` on the estimator's propeller speeds. The factor that makes it
/// the vehicle's is `b_eff = b (m_nom / m) sum(w^2) / sum(w_est^2)`: the plant's `b`, scaled by
/// the mass error and by the error of the propeller estimate (which carries the drag factor's
/// when that is not identified). With an exact mass and propeller estimate, `b_eff` is the
/// plant's `b`. The drag factor `k` is judged against the plant's; it comes from the
/// estimator (`--identify-drag`) or from the BCTTC's own identification on the measured rotor
/// speeds (`options.drag_identification`). The back-EMF constant `C_e`, which the BCTTC
/// identifies from its commanded voltages and the measured motor speeds
/// (`options.back_emf_identification`), is judged against the plant's. The `b` fields are
/// `None` (null in the JSON) when `b` is not identified.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Identified {
    /// The identified `b` at the end, N s^2 (as `b_final`).
    pub b: Option<f64>,
    /// The nominal `b`, N s^2.
    pub b_nominal: f64,
    /// The plant's `b`, N s^2.
    pub b_plant: f64,
    /// The effective `b`, mean over the flight after [`IDENTIFY_SETTLE_S`], N s^2.
    pub b_effective: Option<f64>,
    /// The identified `b` at the end, N s^2.
    pub b_final: Option<f64>,
    /// The largest relative error of the identified `b` against `b_effective` after
    /// [`IDENTIFY_SETTLE_S`].
    pub max_error_after_settle: Option<f64>,
    /// The identified drag factor `k` at the end, N m s^2 (none when it was not identified).
    pub k: Option<f64>,
    /// The nominal `k`, N m s^2.
    pub k_nominal: f64,
    /// The plant's `k`, N m s^2.
    pub k_plant: f64,
    /// The largest relative error of the identified `k` against the plant's after
    /// [`IDENTIFY_SETTLE_S`].
    pub k_max_error_after_settle: Option<f64>,
    /// The identified back-EMF constant `C_e` at the end, V s/rad (none when it was not
    /// identified).
    pub ce: Option<f64>,
    /// The nominal `C_e`, V s/rad.
    pub ce_nominal: f64,
    /// The plant's `C_e`, V s/rad.
    pub ce_plant: f64,
    /// The largest relative error of the identified `C_e` against the plant's after
    /// [`IDENTIFY_SETTLE_S`].
    pub ce_max_error_after_settle: Option<f64>,
    /// The running mean of `b_eff` after the settling time, over `samples` ticks.
    #[serde(skip)]
    b_eff_mean: f64,
    #[serde(skip)]
    samples: u64,
    /// The least and the largest identified `b`, and `k`, after the settling time.
    #[serde(skip)]
    range: Option<(f64, f64)>,
    #[serde(skip)]
    k_range: Option<(f64, f64)>,
    #[serde(skip)]
    ce_range: Option<(f64, f64)>,
}

/// From this time on the identified `b` is judged, s.
pub const IDENTIFY_SETTLE_S: f64 = 5.0;

impl Identified {
    fn record(
        &mut self,
        spec: &FlightSpec,
        t: f64,
        x: &State,
        est: Option<&Measurement>,
        (b, k, ce): (Option<f64>, Option<f64>, Option<f64>),
    ) {
        let Some(est) = est else {
            return;
        };
        self.b = b.or(self.b);
        self.b_final = self.b;
        self.k = k.or(self.k);
        self.ce = ce.or(self.ce);
        if t < IDENTIFY_SETTLE_S {
            return;
        }
        let widen = |range: &mut Option<(f64, f64)>, v: f64| {
            let (lo, hi) = range.unwrap_or((v, v));
            *range = Some((lo.min(v), hi.max(v)));
        };
        if let Some(k) = k {
            widen(&mut self.k_range, k);
        }
        if let Some(ce) = ce {
            widen(&mut self.ce_range, ce);
        }
        let Some(b) = b else {
            return;
        };
        let true_sq: f64 = x.prop.iter().map(|w| w * w).sum();
        let est_sq: f64 = est.prop.iter().map(|w| f64::from(*w).powi(2)).sum();
        if est_sq > 0.0 {
            let mass = f64::from(spec.nominal.m) / spec.params.m;
            let b_eff = spec.params.b * mass * true_sq / est_sq;
            self.b_eff_mean += (b_eff - self.b_eff_mean) / (self.samples + 1) as f64;
            self.samples += 1;
            widen(&mut self.range, b);
        }
    }

    fn finish(mut self) -> Self {
        let worst = |(lo, hi): (f64, f64), e: f64| (lo / e - 1.0).abs().max((hi / e - 1.0).abs());
        if self.b.is_some() {
            let e = self.b_eff_mean;
            self.b_effective = (self.samples > 0).then_some(e);
            self.max_error_after_settle = self.range.map(|r| worst(r, e));
        }
        self.k_max_error_after_settle = self.k_range.map(|r| worst(r, self.k_plant));
        self.ce_max_error_after_settle = self.ce_range.map(|r| worst(r, self.ce_plant));
        self
    }
}

/// The estimator `spec` flies on `profile` at ticks of `dt` s.
fn estimator_config(spec: &FlightSpec, profile: &SensorProfile, dt: f64) -> estimator::Config {
    let mut cfg = estimator::Config::mocap(
        dt as f32,
        spec.nominal.g,
        crate::flight::sensors::rotor_model(&spec.nominal),
    );
    cfg.pose_delay_ticks = profile.pose_ticks(dt).1;
    // The filter is told the profile's own figures: the pose latency and noise (position and
    // attitude), the accelerometer's white noise as its process noise and the gyro's as the
    // tilt's walk (floored so that a noiseless profile still gives a well-conditioned filter).
    cfg.position_noise = (profile.pose_position_noise as f32).max(1e-4);
    cfg.accel_noise = (profile.accel_noise as f32).max(0.01);
    cfg.attitude_noise = (profile.pose_attitude_noise as f32).max(1e-4);
    cfg.gyro_noise = profile.gyro_noise as f32;
    if spec.identify {
        cfg.thrust_per_square = spec.nominal.b / spec.nominal.m;
        cfg.drag_identification = spec.identify_drag;
    }
    cfg
}

/// The firmware's state source for `spec`: the truth, or the sensors through an estimator started
/// where the vehicle stands.
pub fn build_source(spec: &FlightSpec, dt: f64) -> Result<SimSource, SimError> {
    let profile = match &spec.sensors {
        Sensing::Ideal => {
            return Ok(SimSource::Truth(SimSensors {
                measurement: measure(&spec.initial),
            }))
        }
        Sensing::Modelled { profile, .. } => profile,
    };
    let cfg = estimator_config(spec, profile, dt);
    let m = measure(&spec.initial);
    let start = estimator::Start {
        position: m.position,
        velocity: m.velocity,
        euler: m.euler,
        motor: m.motor,
    };
    let est = estimator::Estimator::new(cfg, &start)
        .map_err(|e| SimError::Spec(format!("sensors: {e}")))?;
    Ok(SimSource::Estimated(Box::new(firmware::Estimated::new(
        SimImu::default(),
        SimPose::default(),
        SimTelemetry::default(),
        est,
    ))))
}

/// The harness's side of the sensors: the model that draws the samples and the stale-sample
/// faults on top.
struct Feed {
    model: Option<SensorModel>,
    truth: SensorFaults<Measurement>,
    samples: SensorFaults<(estimator::ImuSample, [f32; 4])>,
}

impl Feed {
    fn new(spec: &FlightSpec, dt: f64) -> Self {
        let seed = spec.faults.seed;
        Self {
            model: match &spec.sensors {
                Sensing::Ideal => None,
                Sensing::Modelled { profile, .. } => Some(SensorModel::new(*profile, dt, seed)),
            },
            truth: SensorFaults::new(seed),
            samples: SensorFaults::new(seed),
        }
    }

    /// This tick's readings of state `x`, as the firmware's sensors deliver them.
    fn samples<P: plant::Disturbance>(
        &mut self,
        spec: &FlightSpec,
        t: f64,
        x: &State,
        plant: &Plant<P>,
    ) -> Samples {
        let f = &spec.faults;
        match &mut self.model {
            None => Samples::State(self.truth.apply(f, t, measure(x)).0),
            Some(m) => {
                let (imu, pose, tel) = m.sample(x, plant.specific_force(t, x));
                let ((imu, telemetry), stale) = self.samples.apply(f, t, (imu, tel));
                let lost = f
                    .pose_lost
                    .is_some_and(|(from, to)| (from..to).contains(&t));
                Samples::Sensors {
                    imu,
                    // A stale bus delivers no new fix; a lost link none at all.
                    pose: if stale || lost { None } else { pose },
                    telemetry,
                }
            }
        }
    }

    /// Whether this tick is skipped (loop jitter).
    fn skip(&mut self, f: &crate::flight::faults::FaultSpec) -> bool {
        match self.model {
            None => self.truth.skip(f),
            Some(_) => self.samples.skip(f),
        }
    }
}

/// The firmware a flight runs against: this process's own loop ([`InProcess`]) or one over a
/// wire (`crate::wire::pil`). Each period it gets the inputs and answers, or has no answer in time.
pub trait Backend {
    /// Hand over one period's inputs; the firmware's answer, or `None` when none arrived in
    /// time (the ESCs then keep their duty).
    fn exchange(&mut self, inputs: &Inputs) -> Result<Option<Answer>, SimError>;

    /// The reference the firmware flies at `t_s`, when the backend knows it (in process: the
    /// route or the arming machine's hold point); `None`: the spec's trajectory.
    fn reference(&self, _t_s: f32) -> Option<bctt_core::Reference> {
        None
    }

    /// The arming machine's last period, when the backend runs one the harness can see.
    fn supervision(&self) -> Option<Supervision> {
        None
    }
}

/// The firmware loop in this process, behind the same [`Node`] a board runs, under the arming
/// machine ([`firmware::supervise`]) as on the board.
///
/// A flight with a pilot's script ([`FlightSpec::rc`]) starts disarmed; the machine steps every
/// period on the script's channels and on what the firmware measures, and arms, holds, lands,
/// descends and cuts as the board does. At arming the estimator restarts at the latest pose
/// fix and the controller at the estimate, as on the board. A flight without a script is armed
/// before its first tick: the machine steps twice (the arm switch off, then on) on readings of
/// the vehicle standing in its initial state over the ESCs' start-up, so that the flight starts
/// armed at t = 0 as it always has, and is supervised from then on (the arm switch held on,
/// the mode on the trajectory, the receiver linked).
pub struct InProcess {
    fw: SimFlightLoop,
    node: Node,
    fingerprint: u64,
    supervisor: Supervisor,
    spec: FlightSpec,
    /// Ticks since the last pose fix arrived.
    pose_age: u32,
    pose_timeout: u32,
    last_fix: Option<estimator::PoseFix>,
    last: Option<Supervision>,
    /// The pre-flight arming's event, said with the first period.
    preflight: Option<arming::Event>,
}

/// The pilot of a flight without a script: the arm switch on, the throttle low, the trajectory.
const LAUNCHED: Pilot = Pilot {
    throttle: 0.0,
    arm: true,
    kill: false,
    mode: Mode::Trajectory,
};

/// The machine's figures for a flight: the board's ([`Limits::new`]) at the flight's period,
/// with the battery's minimum at 3.5 V a cell (Betaflight's warning level), the cells counted
/// from the battery's voltage at 3.7 V a cell.
pub fn limits(spec: &FlightSpec) -> Limits {
    let mut l = Limits::new((1.0 / spec.rate_hz) as f32);
    let cells = (spec.battery_v / 3.7).round().max(1.0);
    l.battery_min_v = (3.5 * cells) as f32;
    l
}

impl InProcess {
    /// The firmware of `spec`: armed before its first tick, or disarmed under a pilot's script.
    pub fn new(spec: &FlightSpec) -> Result<Self, SimError> {
        spec.validate()?;
        let dt = 1.0 / spec.rate_hz;
        let controller = build_controller(spec, dt as f32)?;
        let battery = SimBattery {
            volts: spec.battery_v as f32,
        };
        let mut source = build_source(spec, dt)?;
        if let SimSource::Estimated(e) = &mut source {
            e.set_dead_reckoning(true);
        }
        let fingerprint = fingerprint(spec, &controller, &source, dt as f32);
        let mut fw: SimFlightLoop = FlightLoop::new(
            controller,
            [SimEsc::default(); 4],
            source,
            battery,
            Guided::new(spec.trajectory.clone()),
            dt as f32,
        );
        if let Some(tau) = spec.position_filter_s {
            fw = fw.with_position_filter(tau);
        }
        let hover = spec.nominal.m * spec.nominal.g;
        let mut supervisor = Supervisor::new(limits(spec), hover);
        if spec.rc.is_none() {
            supervisor = supervisor.calibrated_before();
            let m = measure(&spec.initial);
            let standing = Readings {
                gyro: Some([0.0; 3]),
                tilt_rad: supervise::tilt_from_euler(m.euler[0], m.euler[1]),
                silent_motor: None,
                pose: true,
                battery_v: spec.battery_v as f32,
            };
            let health = supervisor.health(&standing);
            let off = Pilot {
                arm: false,
                ..LAUNCHED
            };
            supervisor.period(&mut fw, Some(off), &health, &m);
            let p = supervisor.period(&mut fw, Some(LAUNCHED), &health, &m);
            if !p.arm {
                let why = supervisor.machine().check(Some(&LAUNCHED), &health);
                return Err(SimError::Spec(format!(
                    "the flight cannot start armed: {}",
                    why.map_or("refused".into(), |r| r.to_string())
                )));
            }
            fw.arm(&mut SimClock::default(), spec.arm_ms)
                .map_err(|f| SimError::Spec(format!("arming failed: {f:?}")))?;
        }
        Ok(Self {
            fw,
            node: Node::new(dt as f32, true),
            fingerprint,
            supervisor,
            spec: spec.clone(),
            pose_age: 0,
            pose_timeout: (f64::from(firmware::estimated::POSE_TIMEOUT_S) / dt).round() as u32,
            last_fix: None,
            last: None,
            preflight: spec.rc.is_none().then_some(arming::Event::Armed),
        })
    }

    /// Whether its answers carry the loop's internals ([`firmware::wire::Hello::detail`]).
    pub fn with_detail(mut self, detail: bool) -> Self {
        self.node = Node::new(self.fw.dt_s(), detail);
        self
    }

    /// What this firmware flies ([`firmware::wire::fingerprint`]).
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// Answer a frame the wire refused.
    pub fn reject(&mut self, e: firmware::wire::WireError) -> ToHost {
        self.node.reject(e)
    }

    /// Run one period, as a board answers a frame: the arming machine, then the loop.
    pub fn answer(&mut self, inputs: &Inputs) -> ToHost {
        if !inputs.skip {
            self.supervise(inputs);
        }
        let answer = self.node.tick(&mut self.fw, inputs);
        if !inputs.skip {
            let flown = self
                .fw
                .telemetry()
                .recent()
                .filter(|f| f.tick == inputs.tick);
            let vz = self.state().velocity[2];
            self.supervisor.flew(vz, flown.map(|f| f.thrust));
        }
        answer
    }

    /// The state the firmware last measured: its estimate, or the truth it was handed.
    fn state(&self) -> Measurement {
        match self.fw.sensors() {
            SimSource::Truth(s) => s.measurement,
            SimSource::Estimated(e) => firmware::estimated::measurement(e.estimator().last()),
        }
    }

    /// The machine's period on `inputs`, before the loop's tick.
    fn supervise(&mut self, inputs: &Inputs) {
        let t = f64::from(inputs.tick) / self.spec.rate_hz;
        let pilot = match &self.spec.rc {
            None => Some(LAUNCHED),
            Some(s) => s.at(t).map(|us| arming::pilot(&us, &ChannelMap::default())),
        };
        let readings = match &inputs.samples {
            Samples::State(m) => Readings {
                gyro: Some(m.rates),
                tilt_rad: supervise::tilt_from_euler(m.euler[0], m.euler[1]),
                silent_motor: None,
                pose: true,
                battery_v: inputs.supply_v,
            },
            Samples::Sensors { imu, pose, .. } => {
                self.pose_age = match pose {
                    Some(f) => {
                        self.last_fix = Some(*f);
                        0
                    }
                    None => self.pose_age.saturating_add(1),
                };
                Readings {
                    gyro: Some(imu.gyro),
                    tilt_rad: supervise::tilt_from_accel(imu.accel),
                    silent_motor: None,
                    // Without a script the estimator was started at the initial state: that
                    // counts as a fix, as the estimator counts it.
                    pose: (self.spec.rc.is_none() || self.last_fix.is_some())
                        && self.pose_age <= self.pose_timeout,
                    battery_v: inputs.supply_v,
                }
            }
        };
        let health = self.supervisor.health(&readings);
        // Disarmed, the loop has not run: where the vehicle is, is what the sensors say now.
        let at = match (&inputs.samples, self.fw.is_armed()) {
            (_, true) => self.state(),
            (Samples::State(m), false) => *m,
            (Samples::Sensors { .. }, false) => self.last_fix.map_or_else(
                || self.state(),
                |f| Measurement {
                    position: f.position,
                    euler: f.euler,
                    ..Measurement::default()
                },
            ),
        };
        let p = self.supervisor.period(&mut self.fw, pilot, &health, &at);
        self.last = Some(Supervision {
            state: p.step.state,
            event: p.step.event.or(self.preflight.take()),
            refusal: p.refusal,
        });
        if p.arm && self.spec.rc.is_some() {
            self.arm_at(&inputs.samples, &at);
        }
    }

    /// Arm in flight: the estimator restarted at the latest pose fix, the controller at the
    /// estimate, as the board does; the ESCs have had their stop frames while disarmed.
    fn arm_at(&mut self, samples: &Samples, at: &Measurement) {
        let mut m = *at;
        if let (SimSource::Estimated(e), Samples::Sensors { telemetry, .. }) =
            (self.fw.sensors_mut(), samples)
        {
            let start = estimator::Start {
                position: at.position,
                velocity: [0.0; 3],
                euler: at.euler,
                motor: *telemetry,
            };
            if let Ok(est) = estimator::Estimator::new(*e.estimator().config(), &start) {
                e.restart(est);
            }
            m = firmware::estimated::measurement(e.estimator().last());
        }
        let dt = self.fw.dt_s();
        // The spec built a controller at the start; only its filters' start differs.
        if let Ok(c) = controller_at(&self.spec, dt, &m) {
            *self.fw.controller_mut() = c;
        }
        let _ = self.fw.arm(&mut SimClock::default(), 0);
    }

    /// The reference the firmware flies at `t_s` (its route, or the machine's hold point).
    pub fn reference_at(&self, t_s: f32) -> bctt_core::Reference {
        bctt_core::Trajectory::sample(self.fw.trajectory(), t_s)
    }
}

impl Backend for InProcess {
    fn exchange(&mut self, inputs: &Inputs) -> Result<Option<Answer>, SimError> {
        match self.answer(inputs) {
            ToHost::Answer(a) => Ok(Some(a)),
            other => Err(SimError::Spec(format!(
                "the firmware refused tick {}: {other:?}",
                inputs.tick
            ))),
        }
    }

    fn reference(&self, t_s: f32) -> Option<bctt_core::Reference> {
        Some(self.reference_at(t_s))
    }

    fn supervision(&self) -> Option<Supervision> {
        self.last
    }
}

/// The [`firmware::wire::fingerprint`] of the firmware `spec` builds.
fn fingerprint(spec: &FlightSpec, controller: &AnyController, source: &SimSource, dt: f32) -> u64 {
    use std::fmt::Debug;
    let ctl: Box<dyn Debug> = match controller {
        AnyController::Bctt(c) => Box::new(*c.config()),
        AnyController::Pd(_) => match &spec.controller {
            ControllerSpec::Pd { gains, .. } => Box::new((spec.nominal, *gains, dt)),
            _ => Box::new(()),
        },
        AnyController::Px4(c) => Box::new((spec.nominal, *c.params(), dt)),
    };
    let sensing: Box<dyn Debug> = match source {
        SimSource::Truth(_) => Box::new("ideal"),
        SimSource::Estimated(e) => Box::new(*e.estimator().config()),
    };
    let traj: Box<dyn Debug + '_> = match &spec.trajectory {
        Traj::Paper => Box::new(bctt_core::PaperTrajectory),
        t => Box::new(t),
    };
    firmware::wire::fingerprint(&ctl, &traj, &sensing, spec.position_filter_s)
}

/// Fly `spec`, handing every tick to `obs`, calling `progress(done, total)` every 1 % of the
/// ticks.
pub fn fly(
    spec: &FlightSpec,
    obs: &mut dyn Observer,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<FlightResult, SimError> {
    let mut fw = InProcess::new(spec)?;
    fly_with(spec, &mut fw, obs, progress)
}

/// [`fly`] against the firmware `backend`.
pub fn fly_with(
    spec: &FlightSpec,
    backend: &mut dyn Backend,
    obs: &mut dyn Observer,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<FlightResult, SimError> {
    spec.validate()?;
    let dt = 1.0 / spec.rate_hz;
    let n = (spec.duration_s * spec.rate_hz).round() as u64;
    let f = &spec.faults;
    let paper = PaperDisturbances {
        scale: spec.disturbances,
        phase: spec.disturbance_phase,
    };
    let physical = f.physical(spec.duration_s);
    let mut plant = Plant::new(
        physical.load(&spec.params),
        WithGusts::new(paper, f.gust, spec.duration_s, f.seed),
    );
    if let Some((i, factor)) = f.motor {
        plant.set_motor_factor(i, factor);
    }
    physical.apply(&mut plant);
    if spec.rc.is_some() {
        // A piloted flight starts and ends on the ground.
        plant.set_ground(Some(GROUND_M));
    }
    let mut wind = spec
        .wind
        .or(physical.wind)
        .map(|w| crate::flight::wind::WindField::new(w, f.seed));
    let mut feed = Feed::new(spec, dt);
    let timeout_ticks = (firmware::wire::LINK_TIMEOUT_S / dt as f32).ceil() as u16;

    let p = &spec.params;
    let mut metrics = Metrics::new(dt, p.w_max * p.w_max);
    let mut x = spec.initial;
    let mut outcome = Outcome::Completed;
    let step_report = (n / 100).max(1);
    let mut ticks = 0;
    let mut escs = [SimEsc::default(); 4];
    let mut unanswered: u16 = 0;
    let mut fault = None;
    // Kept from the first period the firmware reports an identified factor: `--identify`, or
    // the BCTTC's own identifications.
    let mut identified: Option<Identified> = None;
    let mut arming: Vec<(f64, Supervision)> = Vec::new();
    for k in 0..n {
        let t = k as f64 * dt;
        let supply = f.battery_at(spec.battery_v, t, spec.duration_s);
        let air = wind.as_mut().map(|w| w.at(t, dt, &x.position, &x.velocity));
        if air.is_some() {
            plant.set_wind(air);
        }
        let samples = feed.samples(spec, t, &x, &plant);
        let inputs = Inputs {
            tick: k as u32,
            supply_v: supply as f32,
            samples,
            skip: feed.skip(f),
            unanswered,
        };
        let answer = backend.exchange(&inputs)?;
        let (output, estimate, factor) = match &answer {
            Some(a) => {
                unanswered = 0;
                fault = a.fault;
                for (e, d) in escs.iter_mut().zip(a.duties) {
                    e.duty = d;
                }
                a.detail.map_or((None, None, (None, None, None)), |d| {
                    let factors = (d.thrust_factor, d.drag_factor, d.back_emf_factor);
                    (d.output, d.measurement, factors)
                })
            }
            None => {
                unanswered = unanswered.saturating_add(1);
                (None, None, (None, None, None))
            }
        };
        // The firmware samples its reference at `ticks * dt` in f32; a period it did not run
        // is logged at the harness's own time.
        let at = if answer.is_some() && !inputs.skip {
            k as u32 as f32 * dt as f32
        } else {
            t as f32
        };
        let reference = backend
            .reference(at)
            .unwrap_or_else(|| spec.trajectory.sample(at));
        let disarmed = answer
            .as_ref()
            .is_some_and(|a| a.status == Status::Disarmed);
        let v: [f64; 4] = core::array::from_fn(|i| escs[i].nominal_voltage(supply));
        let u: [f64; 4] = core::array::from_fn(|i| esc::applied_voltage(v[i], p.u5_dead, p.u5_max));
        let row = Row {
            t,
            x,
            u,
            v,
            reference,
            output,
            estimate,
            est_b: factor.0.map(|f| f64::from(f) * f64::from(spec.nominal.b)),
            est_k: factor.1.map(|f| f64::from(f) * f64::from(spec.nominal.k)),
            est_ce: factor.2.map(|f| f64::from(f) * f64::from(spec.nominal.ce)),
            wind: air.map_or([0.0; 3], |w| [w[0], w[1], w[2]]),
            supply_v: supply,
            fault,
            arming: backend.supervision().or_else(|| {
                // Over a wire the machine is the board's: its state as the answer says it,
                // the start said armed as a flight without a script is.
                let status = answer.as_ref().map(|a| a.status);
                let state = match status {
                    Some(Status::Disarmed) => arming::State::Disarmed,
                    _ => arming::State::Armed,
                };
                Some(Supervision {
                    state,
                    event: (k == 0 && state == arming::State::Armed)
                        .then_some(arming::Event::Armed),
                    refusal: None,
                })
            }),
        };
        obs.row(&row).map_err(SimError::Io)?;
        if let Some(a) = row.arming {
            let moved = arming.last().is_none_or(|(_, b)| b.state != a.state);
            if moved || a.event.is_some() || a.refusal.is_some() {
                arming.push((t, a));
            }
        }
        let factors = (row.est_b, row.est_k, row.est_ce);
        if identified.is_some() || factors != (None, None, None) {
            let id = identified.get_or_insert_with(|| Identified {
                b_nominal: f64::from(spec.nominal.b),
                b_plant: spec.params.b,
                k_nominal: f64::from(spec.nominal.k),
                k_plant: spec.params.k,
                ce_nominal: f64::from(spec.nominal.ce),
                ce_plant: spec.params.ce,
                ..Identified::default()
            });
            id.record(spec, t, &x, estimate.as_ref(), factors);
        }
        // Commands are judged against the supply the firmware measured (its f32 reading).
        // Disarmed (a piloted flight on the ground), nothing is commanded and nothing tracked.
        if !disarmed {
            metrics.record(&row, p, f64::from(supply as f32), SPEED_TOLERANCE);
        }
        ticks = k + 1;
        if let Some(f) = fault {
            outcome = Outcome::Diverged {
                t_s: t,
                reason: format!("firmware fault latched: {f:?}"),
                loss: Loss::FirmwareFault,
            };
            break;
        }
        if inputs.unanswered >= timeout_ticks {
            // The ESCs' own failsafe: no command for the link timeout, zero throttle. The
            // firmware was told in this period's frame, and latches its own link fault.
            outcome = Outcome::Diverged {
                t_s: t,
                reason: format!(
                    "no answer from the firmware for {} periods: link lost, zero throttle",
                    inputs.unanswered
                ),
                loss: Loss::Link,
            };
            break;
        }
        x = plant.step(t, &x, &Vector4::from(u), dt, spec.substeps);
        if let Some((loss, reason)) = lost(&x, &reference).filter(|(l, _)| {
            // Disarmed, the vehicle is not flying the reference.
            !disarmed || *l == Loss::NonFinite
        }) {
            outcome = Outcome::Diverged {
                t_s: t + dt,
                reason,
                loss,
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
        identified: identified.map(Identified::finish),
        arming,
    })
}

fn lost(x: &State, r: &Reference) -> Option<(Loss, String)> {
    if !x.is_finite() {
        return Some((Loss::NonFinite, "plant state not finite".into()));
    }
    let e = [
        x.position[0] - f64::from(r.position[0]),
        x.position[1] - f64::from(r.position[1]),
        x.position[2] - f64::from(r.position[2]),
    ];
    let err = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    if err > DIVERGED_POSITION_ERROR_M {
        return Some((
            Loss::Position,
            format!("position error {err:.1} m above {DIVERGED_POSITION_ERROR_M} m"),
        ));
    }
    let tilt = x.euler[0].abs().max(x.euler[1].abs());
    if tilt > DIVERGED_TILT_RAD {
        return Some((
            Loss::Tilt,
            format!("tilt {tilt:.2} rad above {DIVERGED_TILT_RAD} rad"),
        ));
    }
    None
}

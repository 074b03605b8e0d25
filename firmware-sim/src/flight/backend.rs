//! The firmware a flight runs against: this process's own loop under the arming machine
//! ([`InProcess`]), or one over a wire.

use crate::flight::build::{
    build_controller, build_source, controller_at, measure, AnyController, SimFlightLoop,
};
use crate::flight::hal::{SimBattery, SimClock, SimEsc, SimSource};
use crate::flight::observe::Supervision;
use crate::flight::spec::{ControllerSpec, FlightSpec, SimError, Traj};
use bctt_core::Measurement;
use firmware::arming::{self, ChannelMap, Limits, Mode, Pilot};
use firmware::supervise::{self, Guided, Readings, Supervisor};
use firmware::wire::{Answer, Inputs, Node, Samples, ToHost};
use firmware::FlightLoop;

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

//! The lockstep software-in-the-loop: the real firmware loop ticks every `1/rate` seconds
//! against simulated ESCs, sensors and battery, and the plant integrates between ticks.

pub use crate::flight::backend::{limits, Backend, InProcess};
pub use crate::flight::build::{
    build_controller, build_source, controller_at, controller_model, measure, AnyController,
    SimFlightLoop, TELEMETRY_FRAMES,
};
use crate::flight::faults::{SensorFaults, WithGusts};
use crate::flight::hal::SimEsc;
use crate::flight::metrics::Metrics;
pub use crate::flight::observe::Supervision;
use crate::flight::observe::{Observer, Row};
use crate::flight::sensors::{Sensing, SensorModel};
use crate::flight::spec::{FlightSpec, SimError};
use bctt_core::{Measurement, Reference, Trajectory};
use firmware::arming::{self};
use firmware::wire::{Inputs, Samples, Status};
use nalgebra::Vector4;
use plant::{esc, PaperDisturbances, Plant, State};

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

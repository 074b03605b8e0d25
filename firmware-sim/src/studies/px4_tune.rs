//! How the peer's `tuned` set is found (`firmware-sim px4-tune`): the procedure a PX4 user
//! follows on a new airframe, done on attitude steps of the simulated vehicle so that anyone
//! can repeat it.
//!
//! 1. **Thrust model**: a static thrust test at outputs 0.1..1.0, `THR_MDL_FAC` fitted
//!    ([`bctt_core::px4::fit_thrust_model`]).
//! 2. **Rate and attitude loops, per axis**: from hover, a 0.2 rad attitude step (roll; yaw for
//!    the yaw axis) flown through PX4's attitude-setpoint path ([`bctt_core::Px4::step_attitude`])
//!    on the plant, no disturbance, true state. Over a grid of the rate loop's P (normalized
//!    torque per rad/s), its D as a share of P, and the attitude P, keep the sets whose step
//!    overshoots at most [`MAX_OVERSHOOT`] and which still settle with every rate gain half as
//!    large again ([`GAIN_MARGIN`], the margin a user keeps for a heavier battery or worn
//!    props); among those take the fastest to settle. The rate I keeps PX4's default ratio to P.
//! 3. **Velocity and position loops**: a 1 m step in y from hover through the whole cascade,
//!    the same acceptance over a grid of `MPC_XY_VEL_P_ACC`, its D as a share of P and
//!    `MPC_XY_P`, the velocity I at PX4's default ratio to P, the raised set having every
//!    velocity gain half as large again.
//! 4. Everything else stays PX4's default.
//!
//! The BCTTC's gains come the same way, from its own design procedure on the nominal vehicle
//! (`gains`), and neither controller is tuned on any study of the scoreboard.

use bctt_core::{Measurement, NominalModel, Px4, Px4Command, Px4Params, StepError};
use plant::{NoDisturbance, Params, Plant, State};

/// Largest overshoot of the attitude step a tuned set may have, as a share of the step.
pub const MAX_OVERSHOOT: f64 = 0.05;

/// The inner loop's gains are multiplied by this and the step must still settle.
pub const GAIN_MARGIN: f32 = 1.5;

/// The attitude step, rad.
pub const STEP_RAD: f32 = 0.2;

/// How long each step is flown, s: roll, yaw (the yaw axis has a tenth of the authority).
pub const STEP_S: [f64; 2] = [3.0, 6.0];

/// "Settled": within this share of the step, and staying there.
pub const SETTLE_BAND: f64 = 0.02;

/// What a step tunes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The roll rate and attitude loops (pitch is their mirror on this symmetric vehicle).
    Roll,
    /// The yaw rate and attitude loops.
    Yaw,
    /// The horizontal velocity and position loops.
    Position,
}

impl Stage {
    /// The step's size (rad, or m) and how long it is flown (s).
    pub fn step(self) -> (f64, f64) {
        match self {
            Self::Roll => (f64::from(STEP_RAD), STEP_S[0]),
            Self::Yaw => (f64::from(STEP_RAD), STEP_S[1]),
            Self::Position => (f64::from(POSITION_STEP.0), POSITION_STEP.1),
        }
    }
}

/// What one attitude step did.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StepResponse {
    /// Largest excursion past the step, share of the step.
    pub overshoot: f64,
    /// Time after which the angle stays within [`SETTLE_BAND`] of the step, s; `None` if it
    /// does not for the last 0.5 s of the [`STEP_S`] flown (or the vehicle was lost).
    pub settling_s: Option<f64>,
    /// First time the angle reaches 63 % of the step, s.
    pub t63_s: Option<f64>,
}

/// The angle of `stage` each ms of a [`STEP_RAD`] attitude step from hover with `params` (for
/// [`Stage::Position`], the y position of [`position_step`]).
pub fn attitude_step(params: &Px4Params, stage: Stage) -> Vec<f64> {
    let (sp, index) = match stage {
        Stage::Position => return position_step(params),
        Stage::Yaw => ([0.0, 0.0, STEP_RAD], 2),
        Stage::Roll => ([STEP_RAD, 0.0, 0.0], 0),
    };
    from_hover(
        params,
        stage.step().1,
        |c, hover, m| c.step_attitude(m, sp, hover, 0.0),
        |x| x.euler[index],
    )
}

/// The position step of [`Stage::Position`], m, and how long it is flown, s.
pub const POSITION_STEP: (f32, f64) = (1.0, 10.0);

/// The y position each ms of a [`POSITION_STEP`] in y from hover with `params`, through the
/// whole cascade.
pub fn position_step(params: &Px4Params) -> Vec<f64> {
    let reference = bctt_core::Reference::hover([0.0, POSITION_STEP.0, 1.0], 0.0);
    from_hover(
        params,
        POSITION_STEP.1,
        |c, _, m| c.step(m, &reference),
        |x| x.position[1],
    )
}

/// Fly the consistent vehicle from hover at 1 m for `secs`, no disturbance, true state, each
/// tick's command from `step` (given the cascade, its hover thrust and the measurement);
/// `read` of the state each ms, until the end or the vehicle is lost.
fn from_hover(
    params: &Px4Params,
    secs: f64,
    mut step: impl FnMut(&mut Px4, f32, &Measurement) -> Result<Px4Command, StepError>,
    read: impl Fn(&State) -> f64,
) -> Vec<f64> {
    let p = Params::consistent();
    let model = NominalModel::consistent();
    let plant = Plant::new(p, NoDisturbance);
    let h = model.hover();
    let start = nalgebra::Vector3::new(0.0, 0.0, 1.0);
    let mut x = State::at_rest(start, f64::from(h.w), f64::from(h.we));
    let Ok(mut c) = Px4::new(model, *params, 1e-3) else {
        return Vec::new();
    };
    let hover = c.hover();
    let ticks = (secs * 1000.0) as u64;
    let mut out = Vec::with_capacity(ticks as usize);
    for k in 0..ticks {
        let Ok(cmd) = step(&mut c, hover, &crate::flight::sim::measure(&x)) else {
            break;
        };
        let u = nalgebra::Vector4::from_fn(|i, _| {
            plant::esc::applied_voltage(f64::from(cmd.voltages[i]), p.u5_dead, p.u5_max)
        });
        x = plant.step(k as f64 * 1e-3, &x, &u, 1e-3, 2);
        if !x.is_finite() {
            break;
        }
        out.push(read(&x));
    }
    out
}

/// Overshoot, settling and the 63 % time of a step's history (1 ms a sample) on `stage`.
pub fn response(angles: &[f64], stage: Stage) -> StepResponse {
    let (step, secs) = stage.step();
    let complete = angles.len() as f64 >= secs * 1000.0;
    let peak = angles.iter().cloned().fold(0.0f64, f64::max);
    let last_out = angles
        .iter()
        .rposition(|a| (a - step).abs() > SETTLE_BAND * step);
    let settling_s = match (complete, last_out) {
        (false, _) => None,
        (true, None) => Some(0.0),
        (true, Some(i)) if i + 1 < angles.len() - 500 => Some((i + 1) as f64 * 1e-3),
        _ => None,
    };
    StepResponse {
        overshoot: if complete {
            (peak - step).max(0.0) / step
        } else {
            f64::INFINITY
        },
        settling_s,
        t63_s: angles
            .iter()
            .position(|a| *a >= (1.0 - (-1.0f64).exp()) * step)
            .map(|i| (i + 1) as f64 * 1e-3),
    }
}

/// PX4's default ratio of the inner loop's I to its P: roll and pitch rate (0.2 / 0.15), yaw
/// rate (0.1 / 0.2), horizontal velocity (0.4 / 1.8).
const I_OVER_P: [f32; 3] = [0.2 / 0.15, 0.1 / 0.2, 0.4 / 1.8];

/// One candidate: the inner loop's P, its D over P (s), and the outer loop's P (1/s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// Rate P times K (normalized torque per rad/s), or `MPC_XY_VEL_P_ACC` (1/s).
    pub inner_p: f32,
    /// The inner loop's D over its P, s.
    pub d_over_p: f32,
    /// `MC_ROLL_P`, `MC_YAW_P` or `MPC_XY_P`, 1/s.
    pub outer_p: f32,
}

/// `params` with the candidate on `stage`, expressed as PX4 users set it: P, I and D within
/// PX4's ranges and the rest of the gain in `MC_*RATE_K`.
pub fn apply(params: &Px4Params, stage: Stage, c: &Candidate, scale: f32) -> Px4Params {
    let mut p = *params;
    let inner_p = c.inner_p * scale;
    let d = inner_p * c.d_over_p;
    let i = inner_p
        * I_OVER_P[match stage {
            Stage::Roll => 0,
            Stage::Yaw => 1,
            Stage::Position => 2,
        }];
    // K carries what P (at most 0.5) and D (at most 0.01) cannot.
    let k = (inner_p / 0.5).max(d / 0.01).max(1.0);
    let k = (k * 100.0).ceil() / 100.0;
    match stage {
        Stage::Roll => {
            p.mc_rollrate_k = k;
            p.mc_rollrate_p = inner_p / k;
            p.mc_rollrate_i = i / k;
            p.mc_rollrate_d = d / k;
            p.mc_pitchrate_k = k;
            p.mc_pitchrate_p = inner_p / k;
            p.mc_pitchrate_i = i / k;
            p.mc_pitchrate_d = d / k;
            p.mc_roll_p = c.outer_p;
            p.mc_pitch_p = c.outer_p;
        }
        Stage::Yaw => {
            p.mc_yawrate_k = k;
            p.mc_yawrate_p = inner_p / k;
            p.mc_yawrate_i = i / k;
            p.mc_yawrate_d = d / k;
            p.mc_yaw_p = c.outer_p;
        }
        Stage::Position => {
            p.mpc_xy_vel_p_acc = inner_p;
            p.mpc_xy_vel_i_acc = i;
            p.mpc_xy_vel_d_acc = d;
            p.mpc_xy_p = c.outer_p;
        }
    }
    p
}

/// The grid searched on each stage.
pub fn grid(stage: Stage) -> Vec<Candidate> {
    let inner: &[f32] = match stage {
        Stage::Roll => &[0.2, 0.3, 0.4, 0.6, 0.8, 1.0, 1.2, 1.5],
        Stage::Yaw => &[0.5, 1.0, 1.5, 2.0, 2.5, 3.0],
        Stage::Position => &[1.2, 1.5, 1.8, 2.2, 2.6, 3.0, 3.5, 4.0, 5.0],
    };
    let outer: &[f32] = match stage {
        Stage::Roll => &[2.0, 3.0, 4.0, 5.0, 6.5, 8.0, 10.0, 12.0],
        Stage::Yaw => &[0.5, 0.75, 1.0, 1.5, 2.0, 2.8],
        Stage::Position => &[0.5, 0.75, 0.95, 1.2, 1.5, 2.0],
    };
    let d_over_p: &[f32] = match stage {
        Stage::Roll => &[0.05, 0.075, 0.1, 0.125, 0.15],
        Stage::Yaw => &[0.0, 0.01, 0.02, 0.05, 0.1],
        Stage::Position => &[0.05, 0.1, 0.2, 0.3],
    };
    let mut out = Vec::new();
    for &inner_p in inner {
        for &d_over_p in d_over_p {
            for &outer_p in outer {
                let c = Candidate {
                    inner_p,
                    d_over_p,
                    outer_p,
                };
                if representable(stage, &c) {
                    out.push(c);
                }
            }
        }
    }
    out
}

/// Whether PX4 can hold the candidate: every parameter [`apply`] sets within its range.
fn representable(stage: Stage, c: &Candidate) -> bool {
    let p = apply(&Px4Params::px4_default(), stage, c, 1.0);
    let names: &[&str] = match stage {
        Stage::Roll => &[
            "MC_ROLLRATE_P",
            "MC_ROLLRATE_I",
            "MC_ROLLRATE_D",
            "MC_ROLLRATE_K",
            "MC_ROLL_P",
        ],
        Stage::Yaw => &[
            "MC_YAWRATE_P",
            "MC_YAWRATE_I",
            "MC_YAWRATE_D",
            "MC_YAWRATE_K",
            "MC_YAW_P",
        ],
        Stage::Position => &[
            "MPC_XY_VEL_P_ACC",
            "MPC_XY_VEL_I_ACC",
            "MPC_XY_VEL_D_ACC",
            "MPC_XY_P",
        ],
    };
    names.iter().all(|n| {
        let mut q = Px4Params::px4_default();
        p.get(n).is_some_and(|v| q.set(n, v).is_ok())
    })
}

/// One row of the search: a candidate, its step, and its step with the gains raised.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Tried {
    /// The candidate.
    pub candidate: Candidate,
    /// Its step.
    pub nominal: StepResponse,
    /// Its step with every rate gain times [`GAIN_MARGIN`].
    pub raised: StepResponse,
}

impl Tried {
    /// Within the overshoot bound, settled, and settled with the raised gains too.
    pub fn acceptable(&self) -> bool {
        self.nominal.overshoot <= MAX_OVERSHOOT
            && self.nominal.settling_s.is_some()
            && self.raised.settling_s.is_some()
    }
}

/// Fly the grid of `stage` on top of `base` (every core), in grid order.
pub fn search(base: &Px4Params, stage: Stage) -> Vec<Tried> {
    use rayon::prelude::*;
    grid(stage)
        .par_iter()
        .map(|c| Tried {
            candidate: *c,
            nominal: response(&attitude_step(&apply(base, stage, c, 1.0), stage), stage),
            raised: response(
                &attitude_step(&apply(base, stage, c, GAIN_MARGIN), stage),
                stage,
            ),
        })
        .collect()
}

/// The fastest acceptable candidate (ties to the lower gains, first in grid order).
pub fn best(tried: &[Tried]) -> Option<Tried> {
    tried
        .iter()
        .filter(|t| t.acceptable())
        .min_by(|a, b| {
            let key = |t: &Tried| t.nominal.settling_s.unwrap_or(f64::INFINITY);
            key(a).total_cmp(&key(b))
        })
        .copied()
}

/// The whole procedure: the thrust model, then roll (and pitch), yaw and the velocity loop,
/// each on what the stages before it chose. `None` if a stage has no acceptable candidate.
pub fn tune(model: &NominalModel) -> Option<(Px4Params, [Tried; 3])> {
    let mut p = Px4Params::px4_default();
    p.thr_mdl_fac = bctt_core::px4::fit_thrust_model(model);
    let mut chosen = Vec::new();
    for stage in [Stage::Roll, Stage::Yaw, Stage::Position] {
        let t = best(&search(&p, stage))?;
        p = apply(&p, stage, &t.candidate, 1.0);
        chosen.push(t);
    }
    Some((p, [chosen[0], chosen[1], chosen[2]]))
}

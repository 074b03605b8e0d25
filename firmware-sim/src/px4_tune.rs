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
//! 3. Everything else, the position and velocity loops included, stays PX4's default.
//!
//! The BCTTC's gains come the same way, from its own design procedure on the nominal vehicle
//! (`gains`), and neither controller is tuned on any study of the scoreboard.

use bctt_core::{Measurement, NominalModel, Px4, Px4Params};
use plant::{NoDisturbance, Params, Plant, State};

/// Largest overshoot of the attitude step a tuned set may have, as a share of the step.
pub const MAX_OVERSHOOT: f64 = 0.05;

/// The rate gains are multiplied by this and the step must still settle.
pub const GAIN_MARGIN: f32 = 1.5;

/// The attitude step, rad.
pub const STEP_RAD: f32 = 0.2;

/// How long each step is flown, s: roll, yaw (the yaw axis has a tenth of the authority).
pub const STEP_S: [f64; 2] = [3.0, 6.0];

/// "Settled": within this share of the step, and staying there.
pub const SETTLE_BAND: f64 = 0.02;

/// The axis a step is flown on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Roll (pitch is its mirror on this symmetric vehicle).
    Roll,
    /// Yaw.
    Yaw,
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

/// The angle about `axis` each ms of a [`STEP_RAD`] attitude step from hover with `params`.
pub fn attitude_step(params: &Px4Params, axis: Axis) -> Vec<f64> {
    let p = Params::consistent();
    let model = NominalModel::consistent();
    let plant = Plant::new(p, NoDisturbance);
    let h = model.hover();
    let mut x = State::at_rest(
        nalgebra::Vector3::new(0.0, 0.0, 1.0),
        f64::from(h.w),
        f64::from(h.we),
    );
    let Ok(mut c) = Px4::new(model, *params, 1e-3) else {
        return Vec::new();
    };
    let hover = c.hover();
    let (sp, index) = match axis {
        Axis::Roll => ([STEP_RAD, 0.0, 0.0], 0),
        Axis::Yaw => ([0.0, 0.0, STEP_RAD], 2),
    };
    let ticks = (STEP_S[usize::from(axis == Axis::Yaw)] * 1000.0) as u64;
    let mut out = Vec::with_capacity(ticks as usize);
    for k in 0..ticks {
        let meas: Measurement = crate::sim::measure(&x);
        let Ok(cmd) = c.step_attitude(&meas, sp, hover, 0.0) else {
            break;
        };
        let u = nalgebra::Vector4::from_fn(|i, _| {
            plant::esc::applied_voltage(f64::from(cmd.voltages[i]), p.u5_dead, p.u5_max)
        });
        x = plant.step(k as f64 * 1e-3, &x, &u, 1e-3, 2);
        if !x.is_finite() {
            break;
        }
        out.push(x.euler[index]);
    }
    out
}

/// Overshoot, settling and the 63 % time of an angle history (1 ms a sample) on `axis`.
pub fn response(angles: &[f64], axis: Axis) -> StepResponse {
    let step = f64::from(STEP_RAD);
    let complete = angles.len() as f64 >= STEP_S[usize::from(axis == Axis::Yaw)] * 1000.0;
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

/// PX4's default ratio of the rate loop's I to its P, roll and pitch (0.2 / 0.15) and yaw
/// (0.1 / 0.2).
const I_OVER_P: [f32; 2] = [0.2 / 0.15, 0.1 / 0.2];

/// One candidate: the rate loop's P (after K), D over P (s), and the attitude P (1/s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// Rate P times K, normalized torque per rad/s.
    pub rate_p: f32,
    /// Rate D over rate P, s.
    pub d_over_p: f32,
    /// `MC_ROLL_P` (or `MC_YAW_P`), 1/s.
    pub attitude_p: f32,
}

/// `params` with the candidate on `axis`, expressed as PX4 users set it: P, I and D within
/// PX4's ranges and the rest of the gain in `MC_*RATE_K`.
pub fn apply(params: &Px4Params, axis: Axis, c: &Candidate, scale: f32) -> Px4Params {
    let mut p = *params;
    let rate_p = c.rate_p * scale;
    let d = rate_p * c.d_over_p;
    let i = rate_p * I_OVER_P[usize::from(axis == Axis::Yaw)];
    // K carries what P (at most 0.5) and D (at most 0.01) cannot.
    let k = (rate_p / 0.5).max(d / 0.01).max(1.0);
    let k = (k * 100.0).ceil() / 100.0;
    match axis {
        Axis::Roll => {
            p.mc_rollrate_k = k;
            p.mc_rollrate_p = rate_p / k;
            p.mc_rollrate_i = i / k;
            p.mc_rollrate_d = d / k;
            p.mc_pitchrate_k = k;
            p.mc_pitchrate_p = rate_p / k;
            p.mc_pitchrate_i = i / k;
            p.mc_pitchrate_d = d / k;
            p.mc_roll_p = c.attitude_p;
            p.mc_pitch_p = c.attitude_p;
        }
        Axis::Yaw => {
            p.mc_yawrate_k = k;
            p.mc_yawrate_p = rate_p / k;
            p.mc_yawrate_i = i / k;
            p.mc_yawrate_d = d / k;
            p.mc_yaw_p = c.attitude_p;
        }
    }
    p
}

/// The grid searched on each axis.
pub fn grid(axis: Axis) -> Vec<Candidate> {
    let rate_p: &[f32] = match axis {
        Axis::Roll => &[0.2, 0.3, 0.4, 0.6, 0.8, 1.0, 1.2, 1.5],
        Axis::Yaw => &[0.5, 1.0, 1.5, 2.0, 2.5, 3.0],
    };
    let att: &[f32] = match axis {
        Axis::Roll => &[2.0, 3.0, 4.0, 5.0, 6.5, 8.0, 10.0, 12.0],
        Axis::Yaw => &[0.5, 0.75, 1.0, 1.5, 2.0, 2.8],
    };
    let d_over_p: &[f32] = match axis {
        Axis::Roll => &[0.05, 0.075, 0.1, 0.125, 0.15],
        Axis::Yaw => &[0.0, 0.01, 0.02, 0.05, 0.1],
    };
    let mut out = Vec::new();
    for &rate_p in rate_p {
        for &d_over_p in d_over_p {
            for &attitude_p in att {
                let c = Candidate {
                    rate_p,
                    d_over_p,
                    attitude_p,
                };
                if representable(axis, &c) {
                    out.push(c);
                }
            }
        }
    }
    out
}

/// Whether PX4 can hold the candidate: every parameter [`apply`] sets within its range.
fn representable(axis: Axis, c: &Candidate) -> bool {
    let p = apply(&Px4Params::px4_default(), axis, c, 1.0);
    let names: &[&str] = match axis {
        Axis::Roll => &[
            "MC_ROLLRATE_P",
            "MC_ROLLRATE_I",
            "MC_ROLLRATE_D",
            "MC_ROLLRATE_K",
            "MC_ROLL_P",
        ],
        Axis::Yaw => &[
            "MC_YAWRATE_P",
            "MC_YAWRATE_I",
            "MC_YAWRATE_D",
            "MC_YAWRATE_K",
            "MC_YAW_P",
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

/// Fly the grid of `axis` on top of `base` (every core), in grid order.
pub fn search(base: &Px4Params, axis: Axis) -> Vec<Tried> {
    use rayon::prelude::*;
    grid(axis)
        .par_iter()
        .map(|c| Tried {
            candidate: *c,
            nominal: response(&attitude_step(&apply(base, axis, c, 1.0), axis), axis),
            raised: response(
                &attitude_step(&apply(base, axis, c, GAIN_MARGIN), axis),
                axis,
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

/// The whole procedure: the thrust model, then roll (and pitch), then yaw with roll set.
/// `None` if an axis has no acceptable candidate.
pub fn tune(model: &NominalModel) -> Option<(Px4Params, [Tried; 2])> {
    let mut p = Px4Params::px4_default();
    p.thr_mdl_fac = bctt_core::px4::fit_thrust_model(model);
    let roll = best(&search(&p, Axis::Roll))?;
    p = apply(&p, Axis::Roll, &roll.candidate, 1.0);
    let yaw = best(&search(&p, Axis::Yaw))?;
    p = apply(&p, Axis::Yaw, &yaw.candidate, 1.0);
    Some((p, [roll, yaw]))
}

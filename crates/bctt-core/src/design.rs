//! Gain design by time-scale separation, from the nominal model and its limits.
//!
//! The five stages of Section IV are designed from the inside out. Two bandwidths are set by the
//! physics of the vehicle, every other one by a ratio to its neighbour:
//!
//! 1. **Motors, (108)-(113).** The loop may ask for at most `motor_headroom` of the voltage
//!    headroom above hover for a speed error as large as the range above hover:
//!    `P_5 = h G_5 (u_top - u_5^0 - V_hover) / (w_e^m - w_e,hover)` (1/s), with `G_5` of (17).
//!    A faster loop turns every full-range step into a full-voltage bang.
//! 2. **Propellers, (101)-(106).** The propeller is driven through the motor, so its loop is
//!    `propeller_ratio` times slower: `P_4 = P_5 / sigma_4`. Its command still reaches the
//!    motors at the speed of the inner filters (the feed-forward `xbar_4'`); `P_4` only decides
//!    how fast propeller errors (d4) are corrected.
//!
//!    Both inner loops integrate (`K_4 = c_4 P_4`, `K_5 = c_5 P_5`, `inner_integral`): their
//!    feed-forward terms `f_4`, `f_5` carry the drag factor `k` and the back-EMF constant
//!    `C_e`, and a model 20 % off in `C_e` leaves a feed-forward error of about 1.9 V at hover,
//!    which proportional action alone holds as a motor-speed error of
//!    `G_5 1.9 V / P_5`, some 66 rad/s. The printed `K_4 = K_5 = 0.01` take minutes to remove
//!    it.
//! 3. **Body rates, (88)-(93).** Bounded by torque authority, not by the stages below: the loop
//!    must not ask for more angular acceleration than the torque level of Proposition 1 gives
//!    for a rate error of `rate_error`: `P_3 = A / E_3`. Roll and pitch claim the margin first,
//!    so their authority is taken at the thrust cap,
//!    `A_rp = (l/2)(T_max - T_cap) / J_x` (34)-(36); yaw comes last and gets, at best, the
//!    hover margin, `A_y = (k/b) min(T_h, T_max - T_h) / J_z`. A rate loop holds a rate only
//!    if it is stiffer than the disturbance's anti-damping there, as the angle loop below:
//!    d3's yaw part, `2.5 sin(2 r)`, has slope 5 1/s at `r = 0`, and a yielded yaw keeps no
//!    robust or adaptive term, so `P_3` alone must hold the body yaw rate at zero
//!    ([`ROBUST_YAW_RATE_ERROR`]).
//! 4. **Euler angles, (75)-(80).** `angle_ratio` slower than the rates: `P_2 = P_3 / sigma_2`,
//!    with integral action `K_2 = angle_integral * P_2(roll)` against steady Euler-rate
//!    disturbances (d2 at a held tilt is one). An angle loop holds an angle only if it is
//!    stiffer than the disturbance's anti-damping there: d2 of Section VI, `s 2.5 sin(2 psi)`
//!    at scale `s`, has slope `5 s` 1/s at `psi = 0`, while (79) with the integral surface (78)
//!    gives a proportional stiffness `P_2 + K_2`. Tracking yaw through zero at half size needs
//!    a clear margin over 2.5 1/s (see the errata for the measured threshold); at full size
//!    (slope 5) yaw cannot be held near zero with the yaw authority of this vehicle, and the
//!    yaw supervisor lets it go.
//! 5. **Attitude command filter, (75).** `phi_d`, `theta_d` come out of (74) without
//!    derivatives; their filter must be slower than the angle loop that follows its derivative:
//!    `1/epsilon_2 = P_2 / attitude_filter_ratio` (a step in `phi_d` otherwise becomes a rate
//!    demand of `step / epsilon_2`).
//! 6. **Position, (58)-(70).** `position_ratio` slower than the attitude command filter:
//!    `P_11 = (1/epsilon_2) / position_ratio`, `P_12 = velocity_ratio * P_11`, the
//!    velocity-command filter `1/epsilon_1 = velocity_filter_ratio * P_11` and the integral gains
//!    `K_11, K_12` as fractions of `P_11`.
//!
//! Yaw last ([`YawYield`]): yaw yields while the thrust is at its cap (a climb at the cap
//! leaves yaw no torque under roll/pitch-first, and d3's yaw part, `2.5 sin(2 r)`, doubles
//! any yaw rate every 0.14 s), when its torque has saturated with the error beyond capture for
//! `after_s`, when the error passes `lost_rad`, and at once when the body yaw-rate demand
//! passes `rate_lost` (with d3, any `|r|` past pi is unstable whatever the torque). It comes
//! back at a capture: at once after a thrust yield, after `retry_s` (doubled on each failed
//! retry) otherwise.
//!
//! The inner command filters (rates, propellers, motors) use `inner_filter_s`, which must span
//! several control periods at the slowest rate flown (5 periods at 500 Hz for 10 ms). The
//! printed adaptation gains 1 and 2 wind up under saturation, and the remaining gains keep
//! their Section VI values. The options are the ones a constrained
//! cascade needs: roll/pitch first behind the thrust reserve, thrust shared vertical-first,
//! attitude extracted with the measured yaw, conditional integration, the motor-speed guard of
//! (28), and yaw last ([`YawYield`]).
//!
//! The adaptive laws learn slowly (`kappa = 0.05`; the position stage's own rate is
//! `position_adaptation`).
//!
//! The ratios of [`DesignSpec::tuned`] were chosen by flying the paper's scenario (see the
//! project's errata); a vehicle with other parameters gets other gains from the same ratios.
//! They are no guarantee: with every Section VI disturbance at full size the outcome of the
//! paper flight is chaotic in them (the thrust reserve 1e-4 higher loses it), so fly
//! `firmware-sim margin` on any design before trusting it.

use crate::config::{Gains, Options, Priority, YawYield};
use crate::model::NominalModel;
use bctt_math::MinMax;

/// The choices of the design procedure, each a ratio or a physical scale (units given).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DesignSpec {
    /// `T_d <= thrust_reserve * T_max`, in (0, 1].
    pub thrust_reserve: f32,
    /// Vertical-first thrust share, multiple of g ([`Options::vertical_priority`]).
    pub vertical_priority: f32,
    /// Fraction of the voltage headroom above hover a full-range motor-speed error may ask for.
    pub motor_headroom: f32,
    /// Motor bandwidth over propeller bandwidth, `P_5 / P_4`.
    pub propeller_ratio: f32,
    /// Body-rate error the rate loop absorbs without saturating, rad/s: roll/pitch, yaw.
    pub rate_error: [f32; 2],
    /// Rate bandwidth over angle bandwidth, `P_3 / P_2`: roll/pitch, yaw.
    pub angle_ratio: [f32; 2],
    /// `K_2 / P_2` (roll), for every axis.
    pub angle_integral: f32,
    /// Angle bandwidth over the attitude-command-filter bandwidth, `P_2 epsilon_2`.
    pub attitude_filter_ratio: f32,
    /// Attitude-command-filter bandwidth over position bandwidth, `1 / (epsilon_2 P_11)`.
    pub position_ratio: f32,
    /// `P_12 / P_11`.
    pub velocity_ratio: f32,
    /// Velocity-command-filter bandwidth over position bandwidth, `1 / (epsilon_1 P_11)`.
    pub velocity_filter_ratio: f32,
    /// `P_11` and `P_12` on z over those on x and y. The vertical channel reaches the thrust
    /// without the attitude chain (74)-(80), whose bandwidth sets `position_ratio`; its
    /// integral gains `K_11`, `K_12` are those of x and y.
    pub vertical_ratio: f32,
    /// `K_11 / P_11` and `K_12 / P_11`.
    pub position_integral: [f32; 2],
    /// `kappa_L1 = kappa_rho1`: the adaptation gain of the position stage's compensators (70),
    /// which learn the unknown acceleration d1 (every other stage adapts at 0.05).
    pub position_adaptation: f32,
    /// `K_4 / P_4` and `K_5 / P_5`: the integral corners of the propeller and motor loops as
    /// fractions of their bandwidths.
    pub inner_integral: [f32; 2],
    /// Time constant of the rate, propeller and motor command filters, s, when the controller
    /// is fed the true state.
    pub inner_filter_s: f32,
    /// The same when it is fed an estimate from real sensors ([`DesignSpec::for_estimate`]), s.
    pub estimated_inner_filter_s: f32,
    /// The yaw supervisor.
    pub yaw_yield: YawYield,
    /// [`Options::reference_feedforward`], rad/s.
    pub reference_feedforward: Option<f32>,
    /// [`Options::prop_observer`], 1/s.
    pub prop_observer: Option<f32>,
    /// [`Options::force_observer`], 1/s.
    pub force_observer: Option<f32>,
    /// [`Options::attitude_observer`], 1/s.
    pub attitude_observer: Option<f32>,
    /// [`Options::max_yaw_rate`]: the feedback part of the yaw-rate command, rad/s.
    pub max_yaw_rate: Option<f32>,
    /// [`Options::reference_shaping`]: the poles of the setpoint shaper, 1/s.
    pub reference_shaping: Option<f32>,
    /// [`Options::dead_zone_inverse`].
    pub dead_zone_inverse: bool,
    /// [`Options::back_emf_identification`]: its time constant, s.
    pub back_emf_identification: Option<f32>,
    /// [`Options::drag_identification`]: its time constant, s.
    pub drag_identification: Option<f32>,
    /// [`Options::yaw_desaturation`]: the share of the yaw torque level given up while a motor
    /// voltage is at its top, in (0, 1).
    pub yaw_desaturation: Option<f32>,
}

/// The poles of `robust`'s setpoint shaper ([`Options::reference_shaping`]), 1/s: a 1 m step
/// is then met in 2.26 s (10-90 %), without overshoot, and settles to 2 cm 4.2 s after it.
/// The loop's own tracking error is what bounds it from above: at 2.7 1/s and more the
/// vehicle runs past the shaped reference by more than 2 cm (the errata, "A step through a
/// reference model").
pub const ROBUST_SHAPING: f32 = 2.2;

/// `robust`'s [`YawYield::drift_lost`], rad/s. On the survival matrix (seed 1 / seed 2,
/// completed and tracked; with `tuned`'s yaw `rate_error`, before [`ROBUST_YAW_RATE_ERROR`]):
/// 0.05 rad/s 99.7 / 96.0 % and 99.7 / 97.1 %, 0.1 rad/s 99.5 / 94.8 %
/// and 99.0 / 96.0 %, against 96.6 / 83.7 % and 96.5 / 85.6 % without. Without `d_2` the
/// estimate stays below it: the flights without `d_2` keep their yaw.
pub const ROBUST_DRIFT_LOST: f32 = 0.05;

/// The bandwidth of `robust`'s attitude observer ([`Options::attitude_observer`]), 1/s. Slow
/// against the angle loop (6.4 1/s): it takes over the share of `d_2` that the integral of
/// (78) would learn, and leaves the fast part to the loop. With the yaw supervisor of `tuned`,
/// the survival matrix (`matrix --runs 20`, seed 1 / seed 2, completed) gave 98.1 / 96.5 % at
/// 0.5 1/s, 97.3 / 96.3 % at 0.7, 96.6 / 96.5 % at 1, 96.1 % at 2 and 92.7 % at 3 (seed 1),
/// against 95.8 / 95.3 % without; 1 1/s tracked the most (83.7 / 85.6 %).
pub const ROBUST_ATTITUDE_OBSERVER: f32 = 1.0;

/// `robust`'s yaw `rate_error`, rad/s: `P_3` on yaw is `A_y / E_3 = 5.51 1/s` on the
/// consistent model, above the 5 1/s of d3's yaw anti-damping at `r = 0`. With `tuned`'s
/// 1.23247 rad/s it was 4.47 1/s, and a yielded yaw on sensors ran off to a body yaw rate of
/// about 0.3 rad/s, its rotor pairs 50 rad/s apart and the height up to 1.8 m off. On `mocap`
/// sensors, the survival matrix's 15 subsets without d2 (`matrix --runs 20 --seed 1 --sensors
/// mocap`) tracked 87.7 % at 1.23247 and 98.0 % at 1.0 (97.3 % at 0.95); with the truth
/// (`matrix --runs 20 --seed 1`) 96.0 and 93.2 %, every subset completed in 95 % of its
/// flights or more at both.
pub const ROBUST_YAW_RATE_ERROR: f32 = 1.0;

/// `robust-id`'s time constant of both identifications ([`Options::back_emf_identification`],
/// [`Options::drag_identification`]), s: slow against the motor loop, so that the feed-forward
/// and the levels it moves follow the vehicle, not its transients; fast against a battery's
/// sag. `k` is within 3 % of the plant's after 5 s in every one of 200 mismatched flights
/// without disturbances (median 0.42 %, worst 0.95 %).
pub const ROBUST_ID_IDENTIFICATION_S: f32 = 1.0;

/// `robust-id`'s [`Options::yaw_desaturation`]: the share of the yaw torque level given up while
/// a motor voltage is at its top. Over the first 300 flights of `batch --runs 1000 --seed 1
/// --faults all --mismatch 0.2`, 0.3, 0.5 and 0.7 complete 95.0, 96.3 and 95.0 % (with
/// `robust`'s yaw-rate bound, before [`ROBUST_ID_MAX_YAW_RATE`]).
pub const ROBUST_ID_YAW_DESATURATION: f32 = 0.5;

/// `robust-id`'s [`Options::max_yaw_rate`], rad/s: the feedback part of the yaw-rate command
/// within this of the yaw reference's own rate. With the identifications and the
/// desaturation, a yaw captured again after a yield meets d3's anti-damping at the
/// reference's yaw rate, and at 0.5 rad/s the yaw-rate loop asked for torques that spread the
/// rotor pairs to their top (309 against 220 rad/s) until yaw yielded again, each time with
/// the position 0.5 to 0.8 m off. Over `batch --runs 200 --seed 1 --dist-scale d2=0 --sensors
/// mocap`, 0.2, 0.25, 0.3, 0.35, 0.4 and 0.5 rad/s track 179, 195, 194, 181, 173 and 179 of
/// the 200 (`robust`: 186), with the top motor speed of a controller fed an estimate lowered
/// by the estimate's margin (`firmware_sim::sim::controller_model`); 192, 197, 194, 185, 173
/// and 179 (`robust` 191) before it.
pub const ROBUST_ID_MAX_YAW_RATE: f32 = 0.25;

/// The bandwidths and authorities a design was built from.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DesignReport {
    /// Motor acceleration at full voltage from hover, `G_5 (u_top - u_5^0 - V_hover)`, rad/s^2.
    pub motor_slew: f32,
    /// `w_e^m - w_e,hover`, rad/s.
    pub motor_range: f32,
    /// Roll/pitch angular acceleration at the thrust cap, rad/s^2.
    pub roll_pitch_authority: f32,
    /// Yaw angular acceleration at the hover margin, rad/s^2.
    pub yaw_authority: f32,
    /// Stage bandwidths, 1/s: position `P_11`, attitude filter `1/epsilon_2`, angle `P_2`
    /// (roll), rate `P_3` (roll), propeller `P_4`, motor `P_5`.
    pub bandwidths: [f32; 6],
}

/// A design: gains, options, and what they were built from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Design {
    /// The gains.
    pub gains: Gains,
    /// The options.
    pub options: Options,
    /// The figures behind them.
    pub report: DesignReport,
}

/// Why a design could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum DesignError {
    /// A spec value is not finite and positive (or a reserve outside (0, 1]): its name.
    Spec(&'static str),
    /// The vehicle cannot hover inside the thrust reserve, or its motors cannot reach hover.
    NoHover,
}

impl core::fmt::Display for DesignError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DesignError::Spec(name) => write!(f, "design.{name} must be finite and positive"),
            DesignError::NoHover => {
                f.write_str("the vehicle cannot hover inside the thrust reserve and voltage range")
            }
        }
    }
}

impl core::error::Error for DesignError {}

impl DesignSpec {
    /// The ratios the `tuned` preset is built from (chosen on the paper's scenario with every
    /// Section VI disturbance, see the errata).
    pub const fn tuned() -> Self {
        Self {
            thrust_reserve: 0.7780593,
            vertical_priority: 1.404645,
            motor_headroom: 0.4693182,
            propeller_ratio: 10.0,
            rate_error: [2.028449, 1.23247],
            angle_ratio: [1.206803, 2.420965],
            angle_integral: 0.125059,
            attitude_filter_ratio: 1.784297,
            position_ratio: 4.211041,
            velocity_ratio: 0.7984144,
            velocity_filter_ratio: 1.27252,
            vertical_ratio: 1.0,
            position_integral: [0.01835647, 0.01743967],
            position_adaptation: 0.04791168,
            inner_integral: [0.3535823, 0.3471757],
            inner_filter_s: 0.01,
            estimated_inner_filter_s: 0.0175,
            yaw_yield: YawYield {
                after_s: 0.2113521,
                retry_s: 3.161271,
                capture_rad: 0.1433324,
                lost_rad: 0.27772,
                rate_lost: 2.081228,
                drift_lost: f32::MAX,
                with_thrust: true,
                thrust_hold_s: 0.0,
                reacquire_rate: 0.0,
                from_start: false,
            },
            reference_feedforward: None,
            prop_observer: None,
            force_observer: None,
            attitude_observer: None,
            max_yaw_rate: None,
            reference_shaping: None,
            dead_zone_inverse: false,
            back_emf_identification: None,
            drag_identification: None,
            yaw_desaturation: None,
        }
    }

    /// The ratios of the `robust` preset, on which the default [`DesignSpec::robust_id`] is
    /// built: [`DesignSpec::tuned`] with the roll/pitch rate loop
    /// sized for a rate error of 2.75 rad/s instead of 2.03 (every stage above it 1.36 times
    /// slower), the reference fed forward (1 rad/s) and the observer on the propeller speeds
    /// (20 1/s), and a motor-loop integral corner at 1.5 times its bandwidth (`K_5 = 15 1/s`
    /// instead of 3.5), so that an error of the nominal back-EMF constant is integrated out
    /// within a take-off, and the feedback part of the yaw-rate command held within 0.5 rad/s
    /// of the yaw reference's own rate, so that a yaw error never asks for a yaw torque that
    /// takes the thrust (the survival matrix's tracked fraction 51 -> 79 %), and a setpoint
    /// shaper for jumps of the reference ([`ROBUST_SHAPING`]), and the ESC dead zone inverted
    /// in the motor command ([`Options::dead_zone_inverse`]), so that a start at the hover
    /// point holds it. Two more for `d_2`, which moves the attitude with no body rotation: the
    /// attitude observer at [`ROBUST_ATTITUDE_OBSERVER`] on roll and pitch
    /// ([`Options::attitude_observer`]), and yaw let go at once when cancelling its estimate
    /// would ask the body for a yaw rate beyond [`ROBUST_DRIFT_LOST`] ([`YawYield::drift_lost`]):
    /// at a tilt, the roll and pitch rates that hold the angles against `d_2` call for a yaw
    /// rate through `G_2^-1`, and the yaw torque it takes is the thrust's (the errata, "An
    /// observer for d2, and yaw let go on its drift"). Chosen on
    /// distributions, not on the paper flight: the survival matrix, the d2-off batches with and
    /// without sensors, the mismatch batch (see the errata, "A softer rate loop survives the
    /// disturbances" and "The yaw error takes the thrust"). The rate loop of `tuned` asks for
    /// rate changes faster than the rotors slew.
    pub const fn robust() -> Self {
        let mut s = Self::tuned();
        s.rate_error[0] = 2.75;
        s.rate_error[1] = ROBUST_YAW_RATE_ERROR;
        s.inner_integral[1] = 1.5;
        s.reference_feedforward = Some(1.0);
        s.prop_observer = Some(20.0);
        s.max_yaw_rate = Some(0.5);
        s.reference_shaping = Some(ROBUST_SHAPING);
        s.dead_zone_inverse = true;
        s.attitude_observer = Some(ROBUST_ATTITUDE_OBSERVER);
        s.yaw_yield.drift_lost = ROBUST_DRIFT_LOST;
        s
    }

    /// The ratios of the `robust-id` preset, the harness's default and the one the MCU replay
    /// and the processor-in-the-loop image fly: [`DesignSpec::robust`], with the vehicle's own
    /// motor-level constants identified in flight and yaw last at the motors' real top.
    /// - The back-EMF constant `C_e` of (17) ([`Options::back_emf_identification`], time
    ///   constant [`ROBUST_ID_IDENTIFICATION_S`]), from the commanded voltages and the measured
    ///   motor speeds.
    /// - The drag factor `k` of (13) and (15) ([`Options::drag_identification`], the same time
    ///   constant), from the measured motor and propeller speeds.
    /// - While any motor voltage is at the top of the ESC range, the yaw torque level of
    ///   (34)-(36) gives up [`ROBUST_ID_YAW_DESATURATION`] of itself
    ///   ([`Options::yaw_desaturation`]).
    /// - The feedback part of the yaw-rate command held within [`ROBUST_ID_MAX_YAW_RATE`] of
    ///   the yaw reference's own rate ([`Options::max_yaw_rate`]; `robust` 0.5 rad/s).
    ///
    /// Proposition 1's levels then follow the vehicle's constants, as they follow the battery,
    /// and a weak motor or a sagged battery that reaches its top voltage inside them takes the
    /// yaw torque first. Chosen, as `robust` was, for its worst case over distributions (the
    /// project's errata, "The default: robust-id").
    pub const fn robust_id() -> Self {
        let mut s = Self::robust();
        s.back_emf_identification = Some(ROBUST_ID_IDENTIFICATION_S);
        s.drag_identification = Some(ROBUST_ID_IDENTIFICATION_S);
        s.yaw_desaturation = Some(ROBUST_ID_YAW_DESATURATION);
        s.max_yaw_rate = Some(ROBUST_ID_MAX_YAW_RATE);
        s
    }

    /// The spec for a controller fed a state estimate instead of the truth: the inner command
    /// filters take [`DesignSpec::estimated_inner_filter_s`].
    ///
    /// Each inner stage (rates, propellers, motors) follows the derivative of its command,
    /// which its command filter forms as `(x - x_f) / epsilon`. What the estimate carries of
    /// the sensors' noise therefore reaches the voltages amplified about as `1 / epsilon^2`
    /// over the two inner filters, while a slower filter costs the inner loops phase. Measured
    /// on the `mocap` sensor profile (`firmware-sim`, `tuned` gains otherwise):
    ///
    /// | epsilon | chatter, clean flight | x IAE vs `ideal` | 1000 batch flights complete |
    /// |---|---|---|---|
    /// | 10 ms | 0.64 V | +11 % | |
    /// | 15 ms | 0.22 V | +15.4 % | 100 % |
    /// | 17.5 ms | 0.15 V | +14 % | 100 % |
    /// | 20 ms | 0.11 V | +11 % | 99.8 % |
    /// | 25 ms | 0.06 V | +9 % | 98.8 % |
    /// | 35 ms | the clean flight is lost | | |
    ///
    /// (chatter as in the run JSON, the batch of `batch --runs 1000 --seed 1 --no-disturbances`).
    /// 17.5 ms is the one value in this table inside every bound of the sensor acceptance
    /// (0.3 V, +15 %, 100 %); the window is narrow, and a sensor set noisier than `mocap` gets
    /// more chatter, not a longer filter. With the truth there is no noise and 10 ms tracks
    /// tighter.
    pub fn for_estimate(mut self) -> Self {
        self.inner_filter_s = self.estimated_inner_filter_s;
        self
    }

    fn check(&self) -> Result<(), DesignError> {
        let named: [(&'static str, f32); 22] = [
            ("thrust_reserve", self.thrust_reserve),
            ("vertical_priority", self.vertical_priority),
            ("motor_headroom", self.motor_headroom),
            ("propeller_ratio", self.propeller_ratio),
            ("rate_error", self.rate_error[0]),
            ("rate_error", self.rate_error[1]),
            ("angle_ratio", self.angle_ratio[0]),
            ("angle_ratio", self.angle_ratio[1]),
            ("angle_integral", self.angle_integral),
            ("attitude_filter_ratio", self.attitude_filter_ratio),
            ("position_ratio", self.position_ratio),
            ("velocity_ratio", self.velocity_ratio),
            ("velocity_filter_ratio", self.velocity_filter_ratio),
            ("vertical_ratio", self.vertical_ratio),
            ("position_integral", self.position_integral[0]),
            ("position_integral", self.position_integral[1]),
            ("position_adaptation", self.position_adaptation),
            ("inner_integral", self.inner_integral[0]),
            ("inner_integral", self.inner_integral[1]),
            ("inner_filter_s", self.inner_filter_s),
            ("estimated_inner_filter_s", self.estimated_inner_filter_s),
            ("yaw_yield", self.yaw_yield.after_s),
        ];
        for (name, v) in named {
            if !(v.is_finite() && v > 0.0) {
                return Err(DesignError::Spec(name));
            }
        }
        if self.thrust_reserve > 1.0 {
            return Err(DesignError::Spec("thrust_reserve"));
        }
        Ok(())
    }
}

/// Design gains and options for `model` from `spec` (see the module documentation for each
/// rule). The result still goes through [`crate::Config::try_new`] like any other.
pub fn design(model: &NominalModel, spec: &DesignSpec) -> Result<Design, DesignError> {
    spec.check()?;
    let m = model;
    let t_max = m.thrust_max();
    let t_cap = spec.thrust_reserve * t_max;
    let t_hover = m.m * m.g;
    let hover = m.hover();
    // Motors: voltage headroom above hover over the speed range above hover.
    let u_top = m.u_max;
    let headroom_v = u_top - m.u_dead - hover.voltage;
    let motor_range = m.we_max - hover.we;
    if !(t_hover < t_cap && headroom_v > 0.0 && motor_range > 0.0) {
        return Err(DesignError::NoHover);
    }
    let motor_slew = m.g5() * headroom_v;
    let p5 = spec.motor_headroom * motor_slew / motor_range;
    let p4 = p5 / spec.propeller_ratio;
    // Rates: torque authority over the rate error absorbed linearly.
    let rp_authority = 0.5 * m.l * (t_max - t_cap) / m.inertia[0].fmax(m.inertia[1]);
    let yaw_authority = (m.k / m.b) * t_hover.fmin(t_max - t_hover) / m.inertia[2];
    let p3_rp = rp_authority / spec.rate_error[0];
    let p3_y = yaw_authority / spec.rate_error[1];
    // Angles, then the attitude command filter, then position.
    let p2_rp = p3_rp / spec.angle_ratio[0];
    let p2_y = p3_y / spec.angle_ratio[1];
    let k2 = spec.angle_integral * p2_rp;
    let attitude_bw = p2_rp / spec.attitude_filter_ratio;
    let p11 = attitude_bw / spec.position_ratio;
    let p12 = spec.velocity_ratio * p11;
    let velocity_filter_bw = spec.velocity_filter_ratio * p11;

    let mut g = Gains::paper();
    g.p11 = [p11, p11, spec.vertical_ratio * p11];
    g.p12 = [p12, p12, spec.vertical_ratio * p12];
    g.k11 = [spec.position_integral[0] * p11; 3];
    g.k12 = [spec.position_integral[1] * p11; 3];
    g.p2 = [p2_rp, p2_rp, p2_y];
    g.k2 = [k2; 3];
    g.p3 = [p3_rp, p3_rp, p3_y];
    g.p4 = [p4; 4];
    g.p5 = [p5; 4];
    g.k4 = [spec.inner_integral[0] * p4; 4];
    g.k5 = [spec.inner_integral[1] * p5; 4];
    g.filter_tc = [
        1.0 / velocity_filter_bw,
        1.0 / attitude_bw,
        spec.inner_filter_s,
        spec.inner_filter_s,
        spec.inner_filter_s,
    ];
    g.kappa_l = [0.05; 5];
    g.kappa_rho = [0.05; 3];
    g.kappa_l[0] = spec.position_adaptation;
    g.kappa_rho[0] = spec.position_adaptation;

    Ok(Design {
        gains: g,
        options: options_of(spec),
        report: DesignReport {
            motor_slew,
            motor_range,
            roll_pitch_authority: rp_authority,
            yaw_authority,
            bandwidths: [p11, attitude_bw, p2_rp, p3_rp, p4, p5],
        },
    })
}

/// The options every designed preset flies, with the choices of `spec`.
fn options_of(spec: &DesignSpec) -> Options {
    let mut o = Options::paper();
    o.priority = Priority::RollPitchFirst;
    o.thrust_reserve = spec.thrust_reserve;
    o.speed_guard = true;
    o.yaw_from_measurement = true;
    o.anti_windup = true;
    o.vertical_priority = Some(spec.vertical_priority);
    o.yaw_reference_direct = true;
    o.yaw_robust = false;
    o.yaw_yield = Some(spec.yaw_yield);
    o.reference_feedforward = spec.reference_feedforward;
    o.prop_observer = spec.prop_observer;
    o.force_observer = spec.force_observer;
    o.attitude_observer = spec.attitude_observer;
    o.max_yaw_rate = spec.max_yaw_rate;
    o.reference_shaping = spec.reference_shaping;
    o.dead_zone_inverse = spec.dead_zone_inverse;
    o.back_emf_identification = spec.back_emf_identification;
    o.drag_identification = spec.drag_identification;
    o.yaw_desaturation = spec.yaw_desaturation;
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tuned_spec_on_the_consistent_model() {
        let d = design(&NominalModel::consistent(), &DesignSpec::tuned()).unwrap();
        let r = d.report;
        // G_5 (13.8 - 0.2 - 8.511 V) from hover, over 314.16 - 227.43 rad/s.
        assert!((r.motor_slew - 349.4 * (13.8 - 8.511)).abs() < 5.0, "{r:?}");
        assert!((r.motor_range - 86.73).abs() < 0.1, "{r:?}");
        // Bandwidths fall from the motors outwards, the rate loop excepted: it is set by
        // torque authority, and the propeller loop corrects errors only (its command is fed
        // forward at 1/inner_filter_s).
        let [p11, att, p2, p3, p4, p5] = r.bandwidths;
        assert!(p11 < att && att < p2 && p2 < p3 && p4 < p5, "{r:?}");
        assert!(crate::config::Config::try_new(
            NominalModel::consistent(),
            d.gains,
            d.options,
            1e-3
        )
        .is_ok());
    }

    #[test]
    fn a_heavier_vehicle_gets_a_slower_yaw() {
        let mut heavy = NominalModel::consistent();
        heavy.m *= 1.3;
        let a = design(&NominalModel::consistent(), &DesignSpec::tuned()).unwrap();
        let b = design(&heavy, &DesignSpec::tuned()).unwrap();
        // Hover at 1.3 m g leaves less of T_max above hover for yaw (and the yaw angle loop
        // follows its rate loop).
        assert!(b.gains.p3[2] < a.gains.p3[2] && b.gains.p2[2] < a.gains.p2[2]);
        assert!(b.report.yaw_authority < 0.75 * a.report.yaw_authority);
        assert_eq!(
            a.gains.p3[0], b.gains.p3[0],
            "the cap, not the weight, bounds roll/pitch"
        );
    }

    #[test]
    fn the_vertical_ratio_scales_the_z_position_and_velocity_gains_alone() {
        let m = NominalModel::consistent();
        let a = design(&m, &DesignSpec::robust()).unwrap().gains;
        let mut s = DesignSpec::robust();
        s.vertical_ratio = 1.5;
        let b = design(&m, &s).unwrap().gains;
        assert_eq!(a.p11[2], a.p11[0], "1 in every preset");
        assert_eq!((b.p11[0], b.p11[1]), (a.p11[0], a.p11[1]));
        assert_eq!((b.p12[0], b.p12[1]), (a.p12[0], a.p12[1]));
        assert_eq!(b.p11[2], 1.5 * a.p11[2]);
        assert_eq!(b.p12[2], 1.5 * a.p12[2]);
        assert_eq!((b.k11, b.k12, b.filter_tc), (a.k11, a.k12, a.filter_tc));
        s.vertical_ratio = 0.0;
        assert_eq!(design(&m, &s), Err(DesignError::Spec("vertical_ratio")));
    }

    #[test]
    fn refuses_bad_specs_and_vehicles_that_cannot_hover() {
        let mut s = DesignSpec::tuned();
        s.rate_error[1] = f32::NAN;
        assert_eq!(
            design(&NominalModel::consistent(), &s),
            Err(DesignError::Spec("rate_error"))
        );
        let mut s = DesignSpec::tuned();
        s.thrust_reserve = 0.4; // 0.4 T_max < m g
        assert_eq!(
            design(&NominalModel::consistent(), &s),
            Err(DesignError::NoHover)
        );
    }
}

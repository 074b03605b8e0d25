//! Configuration apart from state: gains, options, the nominal model, validated once.

use crate::model::NominalModel;
use core::fmt;

/// The user-defined parameters of Section IV, one per symbol of the paper.
///
/// Units: `P`, `K` and `beta` are 1/s (each sliding or filter error decays at that rate);
/// `tanh_width` (`epsilon` of (69)) carries the unit of the surface it divides; the filter time
/// constants `epsilon_1 .. epsilon_5` of (66), (75), (91), (101), (108) are seconds; `gamma` is
/// 1/s; `kappa` is the adaptation gain of (70), (80), (93), (106), (113), 1/s per unit of
/// `s^T tanh(s / epsilon)`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Gains {
    /// `P_11` of (68), position surface.
    pub p11: [f32; 3],
    /// `P_12` of (69), velocity surface.
    pub p12: [f32; 3],
    /// `P_2` of (79), Euler-angle surface.
    pub p2: [f32; 3],
    /// `P_3` of (92), body-rate surface.
    pub p3: [f32; 3],
    /// `P_4` of (105), propeller-speed surface.
    pub p4: [f32; 4],
    /// `P_5` of (112), motor-speed surface.
    pub p5: [f32; 4],
    /// `K_11` of (67), integral gain of the position surface.
    pub k11: [f32; 3],
    /// `K_12` of (67), integral gain of the velocity surface.
    pub k12: [f32; 3],
    /// `K_2` of (78).
    pub k2: [f32; 3],
    /// `K_4` of (104).
    pub k4: [f32; 4],
    /// `K_5` of (111).
    pub k5: [f32; 4],
    /// `beta_2 .. beta_5` of (79), (92), (105), (112).
    pub beta: [f32; 4],
    /// `gamma_11, gamma_21, gamma_31, gamma_41, gamma_51`: leakage of `L_1 .. L_5`.
    pub gamma_l: [f32; 5],
    /// `gamma_12, gamma_32, gamma_42`: leakage of `rho_1, rho_3, rho_4`.
    pub gamma_rho: [f32; 3],
    /// `kappa_L1 .. kappa_L5`: adaptation gains of `L_1 .. L_5`.
    pub kappa_l: [f32; 5],
    /// `kappa_rho1, kappa_rho3, kappa_rho4`: adaptation gains of `rho_1, rho_3, rho_4`.
    pub kappa_rho: [f32; 3],
    /// `epsilon` of (69), (79), (92), (105), (112): the width of every `tanh(s / epsilon)`.
    pub tanh_width: f32,
    /// `epsilon_1 .. epsilon_5`: command-filter time constants, s.
    pub filter_tc: [f32; 5],
}

impl Gains {
    /// Section VI exactly as printed. On the consistent plant these diverge at about 15 s
    /// (saturation deadlock, an inverted time-scale separation with `P_2 = 100` above
    /// `P_4 = 1`, and yaw's first claim on the thrust margin; see the errata).
    pub const fn paper() -> Self {
        Self {
            p11: [10.0; 3],
            p12: [10.0; 3],
            p2: [100.0; 3],
            p3: [10.0; 3],
            p4: [1.0; 4],
            p5: [10.0; 4],
            k11: [0.01; 3],
            k12: [0.01; 3],
            k2: [0.01; 3],
            k4: [0.01; 4],
            k5: [0.01; 4],
            beta: [1.0; 4],
            gamma_l: [1.0; 5],
            gamma_rho: [2.0; 3],
            kappa_l: [1.0; 5],
            kappa_rho: [2.0; 3],
            tanh_width: 1.0,
            filter_tc: [0.01; 5],
        }
    }

    /// The known working starting point of the errata: `P_2 = diag(5, 5, 2)`,
    /// `P_11 = P_12 = I`, `epsilon_1 = 0.5`, every other gain as printed. Use with
    /// [`Options::baseline`] (thrust reserve 0.85, roll/pitch first).
    pub const fn baseline() -> Self {
        let mut g = Self::paper();
        g.p11 = [1.0; 3];
        g.p12 = [1.0; 3];
        g.p2 = [5.0, 5.0, 2.0];
        g.filter_tc[0] = 0.5;
        g
    }
}

/// Which torque axis claims the thrust margin first, eqs. (34)-(36).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Priority {
    /// As printed: `u_33^m` from `T_d` alone, roll and pitch get what the yaw demand leaves.
    YawFirst,
    /// Roll and pitch get `(l/2) min(T_d, T_max - T_d)`, yaw the remainder (errata).
    RollPitchFirst,
}

/// How the desired attitude is extracted from the position control, (73)-(74).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Extraction {
    /// (74) as printed: `theta_d` divides by `cos psi_d cos phi_d`, singular at
    /// `psi_d = +-pi/2` (reached by the paper's own yaw reference at t = 7.854 s). Arguments of
    /// `asin` are clamped to [-1, 1].
    Paper74,
    /// The nonsingular equivalent: `phi_d = asin((u11 sin psi_d - u12 cos psi_d) / |u_1d|)`,
    /// `theta_d = atan2(u11 cos psi_d + u12 sin psi_d, u13)`; identical to (74) wherever (74)
    /// is defined and `T_d` is unsaturated.
    Nonsingular,
}

/// The choices the paper leaves open.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Options {
    /// Saturation priority of (34)-(36).
    pub priority: Priority,
    /// `T_d <= thrust_reserve * T_max`, in (0, 1]. A reserve below 1 keeps torque authority
    /// at the top of the thrust range.
    pub thrust_reserve: f32,
    /// Attitude extraction.
    pub extraction: Extraction,
    /// The largest desired roll or pitch, rad, in (0, pi/2): Assumption 1 (21) asks for
    /// angles strictly inside (-pi/2, pi/2), and `G_2` of (9) is singular at `theta = pi/2`.
    pub max_tilt: f32,
    /// Enforce the motor-speed bound (28) `w_e <= w_e^m` on the command: the voltage may not
    /// exceed what holds `w_e^m` plus what closes the gap `w_e^m - w_e` within one tick,
    /// `v_5 <= u_5^0 + V_ss(w_e^m) + (w_e^m - w_e) / (G_5 dt)`. Proposition 1 asserts (28)
    /// but nothing in (108)-(113) enforces it: after a full-voltage climb the literal
    /// `mu_5` has wound up and the motor overshoots `w_e^m` by about 0.6 %.
    pub speed_guard: bool,
    /// Invert the ESC's dead zone in the command: send `v_5 + u_5^0`, so that the motor gets
    /// the `v_5` of (112) and (113)'s `mu_5` learns only what the ESC's saturation takes.
    /// The literal (112) treats `v_5` as the applied voltage; the ESC (18)-(19) subtracts
    /// `u_5^0` from it, and `mu_5`, which (109) subtracts from a speed, settles at `-u_5^0`:
    /// the motors track 0.2 rad/s low, and every stage above learns that offset in its
    /// integral. From the exact hover point the literal law starts 0.2 V low and the vehicle
    /// sags 2.4 cm over 3 s, then overshoots 1.5 cm, while the propeller integral catches up
    /// (the project's errata, "The ESC dead zone inverted").
    pub dead_zone_inverse: bool,
    /// Extract the attitude (74) with the measured yaw instead of `psi_d`: when yaw lags or
    /// yields, the thrust still points where the position loop asks.
    pub yaw_from_measurement: bool,
    /// Conditional integration: while a stage saturates, its integrals hold and its adaptive
    /// estimates `L_i`, `rho_i` may only decay (the printed laws wind up: `L_4`, `rho_4` climb
    /// past 190 and 290 with the propeller loop going bang-bang).
    pub anti_windup: bool,
    /// Let yaw yield when it cannot be held; `None` tracks yaw whatever it costs.
    pub yaw_yield: Option<YawYield>,
    /// Share the thrust cap in tiers after (51): first the vertical demand up to this multiple
    /// of `g`, then the horizontal demand, then the rest of the vertical demand, so that
    /// `m |u_1d|` never exceeds the cap. `None`: a saturated `T_d` scales every component alike
    /// (the direction of `u_1d` is kept), and a large lateral demand tilts the vehicle until it
    /// sinks, while a large climb demand leaves nothing against a lateral disturbance. The
    /// first tier never takes more than 95 % of the cap, so that the horizontal tier keeps at
    /// least `sqrt(1 - 0.95^2)` = 31 % of it even when this multiple of `g` reaches the cap
    /// (a lower battery, a heavier vehicle, a smaller thrust reserve).
    pub vertical_priority: Option<f32>,
    /// Limit on the feedback part of the yaw-rate command `psi'` inside (79), rad/s: the
    /// command stays within this much of the yaw command's own rate (`psi_d'`, or the
    /// derivative of its filter), so a reference that turns fast still passes. When the
    /// vehicle is tilted the inverse of (9) turns a yaw-rate command partly into a pitch or
    /// roll rate (by `sin phi`), and a large yaw error (a recapture after a yield) otherwise
    /// asks for a yaw rate whose torque takes the thrust the altitude needs.
    pub max_yaw_rate: Option<f32>,
    /// Use the reference's own yaw and yaw rate in the yaw row of (75)-(79) instead of filtering
    /// `psi_d`: the filter exists because `phi_d` and `theta_d` come out of (74) without
    /// derivatives, while `psi_d` is the reference itself. Filtering it costs a lag of
    /// `epsilon_2` (0.1 rad on the paper's yaw at `epsilon_2 = 0.3`).
    pub yaw_reference_direct: bool,
    /// Apply the robust and adaptive terms (`L_2`, `L_3 + rho_3`) to yaw as well. The estimates
    /// are shared by the three axes and learnt mostly on roll and pitch; yaw has a fifth of their
    /// torque authority, and the same term asks it for more than it can give.
    pub yaw_robust: bool,
    /// A disturbance observer on the propeller speeds (14), of this bandwidth, 1/s: it
    /// estimates `d_4` from the measured propeller speeds and the shaft torque (16) that the
    /// measured motor speeds apply, and (105) cancels the estimate, so that the adaptive terms
    /// handle only what it leaves. `None`: the paper's (105). It needs measured propeller
    /// speeds: on a propeller estimate integrated from the motor speeds through the nominal
    /// (14)-(16), `d_4` is invisible and the observer reads zero.
    pub prop_observer: Option<f32>,
    /// A disturbance observer on the velocity (4)-(7), of this bandwidth, 1/s: it estimates
    /// the acceleration the model does not explain (d1, and every error of the thrust, mass
    /// and drag the model has) from the measured velocity against the model's acceleration
    /// at the measured attitude and propeller speeds, and (69) cancels the estimate, so that
    /// the adaptive terms of (70) and the integrals of (67) handle only what it leaves.
    /// `None`: the paper's (69). On a state estimate the velocity is the accelerometer's,
    /// integrated and corrected by the pose fixes, so the observer reads the specific force
    /// against the thrust model, as INDI's outer loop does.
    pub force_observer: Option<f32>,
    /// A disturbance observer on the Euler angles (8)-(10), of this bandwidth, 1/s: it
    /// estimates the attitude rate that the body rates do not explain, `d_2` of (8), from the
    /// measured angles against `G_2` of (9) times the measured body rates, and (79) cancels the
    /// estimate on roll and pitch, so that the integral of (78) and the robust term of (80)
    /// handle only what it leaves (yaw's share is left to the yaw supervisor,
    /// [`YawYield::drift_lost`]). `None`: the paper's (79). On a vehicle the attitude is the
    /// body's rotation and there is no `d_2` (docs/ERRATA.md): fed an estimate integrated from
    /// the gyro, the observer reads what the estimator's fixes correct. `lambda dt` must stay
    /// below 1.
    pub attitude_observer: Option<f32>,
    /// Feed the reference forward past the command filters (66) and (75), with the attitude
    /// rate fed forward limited to this many rad/s. (66) then adds the reference acceleration
    /// `chi_11d''` to its derivative, so that it filters only the feedback part of (68),
    /// `chi_12d - chi_11d'`; (75) adds the rate of the attitude the reference alone asks for,
    /// (74) applied to `chi_11d'' + g e_3` and differentiated in closed form with the jerk
    /// `chi_11d'''` ([`crate::Reference::jerk`]). The filters exist to give the derivative of a
    /// virtual control that has none in closed form; the reference's derivatives are known, and
    /// filtering them lags a reference of frequency `w` by `atan(w epsilon)`. The limit bounds
    /// the lead the attitude loop is asked for. It is no guarantee: a reference whose attitude
    /// must turn faster than the rotors can slew is flown harder with the feed-forward than
    /// without, and can be lost where the paper's law only lags (the project's errata,
    /// "Tracking references of one's own"). `None`: the paper's (66) and (75).
    pub reference_feedforward: Option<f32>,
    /// Shape jumps of the position reference through a critically damped fourth-order
    /// reference model with its four poles at this many 1/s, ahead of the position stage: a
    /// step or a new setpoint reaches (63) as the step response of `w^4 / (s + w)^4`,
    /// continuous up to its jerk, with its velocity, acceleration and jerk fed to the loop like
    /// any trajectory's, instead of as a jump the loop answers with its overshoot. A jump is
    /// what neither the previous nor the present reference velocity explains of one period's
    /// motion, beyond 1e-4 m; a reference that moves as its own velocity says passes unchanged,
    /// bit for bit, and the first reference after a start or a reset is no jump. Disturbances
    /// meet the loop as without it. `None`: the paper's law, which sees every jump of
    /// `chi_11d` whole.
    pub reference_shaping: Option<f32>,
    /// Identify the back-EMF constant `C_e` of (17) in flight, with this time constant (s),
    /// from the applied voltages the loop commands and the motor speeds it is fed, and let the
    /// motor stage's feed-forward and every level of Proposition 1 follow it
    /// ([`crate::Bctt::set_back_emf_factor`], [`crate::emf`]). The top motor speed a supply
    /// holds is about `u / (C_e eta)`: a `C_e` believed high believes less thrust than the rotors
    /// give, and the thrust cap falls with the battery below what the vehicle needs. `None`:
    /// the nominal `C_e` throughout.
    pub back_emf_identification: Option<f32>,
    /// Identify the drag factor `k` of (13) and (15) in flight, with this time constant (s),
    /// from the measured propeller and motor speeds each step is fed, and let the propeller
    /// stage, the yaw allocation and every level of Proposition 1 follow it
    /// ([`crate::Bctt::set_drag_factor`], [`crate::drag`]). The top propeller speed a motor
    /// speed holds is about `w_e sqrt(n r / (eta k))`: a `k` believed high believes less
    /// thrust than the rotors give. It needs the propeller speed measured: on a propeller
    /// speed estimated through (14) with the nominal `k` it finds that `k` again. `None`: the
    /// nominal `k` throughout (or the one a caller hands [`crate::Bctt::set_drag_factor`]).
    pub drag_identification: Option<f32>,
    /// Yaw last against the motors' real top: while any motor's voltage is at the top of the
    /// ESC range, the yaw torque level of (34)-(36) gives up this share of itself, in (0, 1).
    /// The levels of Proposition 1 hold for the nominal motor; a weak motor, or a battery
    /// below what the nominal constants believe, reaches its top voltage inside them, and the
    /// yaw torque that splits the rotor pairs is then what the thrust and the roll and pitch
    /// torques go without. The share is given up within [`YAW_DESATURATION_ONSET_S`] and
    /// taken back over [`YAW_DESATURATION_RELEASE_S`] once no voltage is at the top. It reads
    /// the voltages the motor stage commands and the supply the levels follow, nothing else.
    /// `None`: the levels of (34)-(36) as they are.
    pub yaw_desaturation: Option<f32>,
    /// Lead the propellers' lag in the rate loop: the roll and pitch rates of (88)-(93) are
    /// taken `T` s ahead, `chi_3 + T J^-1 u_3(chi_4)`, with `u_3` the torque (13) of the
    /// measured propeller speeds `chi_4` (the angular acceleration they give). The propellers
    /// follow the motors through (14)-(16) with a lag (172 ms at hover on the consistent
    /// vehicle) that the rate loop's authority figure does not see, and a rate loop stiff
    /// enough for gusts otherwise overshoots its demand until the motors swing between their
    /// limits (the project's errata, "What holds the air, and what does not yet"). In (0, 1] s.
    /// `None`: the measured rates.
    pub rate_lead: Option<f32>,
}

/// [`Options::yaw_desaturation`]: the time, s, in which the whole yaw torque level would be
/// given up while a motor voltage is at its top. Fast against the roll and pitch rate loops
/// (`P_3` 7.7 1/s in `robust`), so that the share is given up before the roll and pitch lose
/// the torque they need. Over `batch --runs 300 --seed 1 --faults all --mismatch 0.2` with
/// `examples/yaw-desaturation.toml`, builds with 0.02, 0.05 and 0.1 s (and a release of 1 s)
/// completed 95.7, 94.3 and 95.0 %.
pub const YAW_DESATURATION_ONSET_S: f32 = 0.05;

/// [`Options::yaw_desaturation`]: the time, s, in which the whole yaw torque level is taken
/// back once no motor voltage is at its top. Slow, so that a rotor that has just left its top
/// is not sent straight back: the same batch completed 91.7, 94.3, 96.3 and 95.0 % at 0.5, 1,
/// 2 and 4 s.
pub const YAW_DESATURATION_RELEASE_S: f32 = 2.0;

/// When the yaw torque is saturated and the yaw error beyond `capture_rad` (or the error beyond
/// `lost_rad` whatever the torque) for `after_s` seconds, the controller stops tracking yaw
/// (no yaw feed-forward, no robust or adaptive yaw terms, body yaw rate held at zero) so that
/// roll, pitch and position keep their authority. It takes yaw back once it has yielded for
/// `retry_s` and the reference passes within `capture_rad` of the actual yaw, so tracking
/// resumes without a step; each retry that saturates again doubles the wait (up to 16 times
/// `retry_s`).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct YawYield {
    /// Continuous yaw-torque saturation (with the error beyond `capture_rad`) that triggers
    /// yielding, s.
    pub after_s: f32,
    /// Time yielded before yaw tracking is tried again, s.
    pub retry_s: f32,
    /// Yaw error below which tracking resumes, rad.
    pub capture_rad: f32,
    /// Yaw error that counts as losing yaw even while its torque is not saturated (the torque
    /// may be too slow rather than too small), rad.
    pub lost_rad: f32,
    /// Body yaw-rate demand, rad/s, beyond which yaw counts as lost: holding a heading against
    /// a yaw-rate disturbance can call for a spin the rate loop cannot hold (with d3 of
    /// Section VI, 2.5 sin(2 r), any `|r|` past pi is unstable whatever the torque).
    pub rate_lost: f32,
    /// The body yaw rate, rad/s, that cancelling the attitude observer's whole `d_2` would ask
    /// for (the third row of `G_2^-1` on the estimate, [`Options::attitude_observer`]), beyond
    /// which yaw counts as lost at once. `d_2` turns the angles with no rotation; holding them
    /// against it asks the body for rates, and at a tilt the roll and pitch share reaches the
    /// body yaw rate through `G_2^-1`, at a fifth of the roll and pitch torque authority.
    /// Yielded, the body yaw rate is held at zero and yaw's torque leaves the thrust alone.
    /// `f32::MAX`: never; without the observer the estimate is zero.
    pub drift_lost: f32,
    /// Yield while the thrust is at its cap (a climb that takes all the margin leaves yaw no
    /// torque), and take yaw back once the thrust has been below the cap for `thrust_hold_s`
    /// and the reference is within `capture_rad`, without the `retry_s` wait.
    pub with_thrust: bool,
    /// After a thrust yield, how long the thrust must stay below its cap before yaw is taken
    /// back at a capture, s (0: at once, every preset). A thrust leaving its cap is often the
    /// end of a climb at the cap, where the position loop is about to cut the thrust to brake
    /// it; a yaw taken back then spreads the rotors while the thrust is least, and the roll
    /// and pitch torques the braking needs go with them. The reference moves on while yaw
    /// waits, so a hold can miss the capture until the reference comes back round (the
    /// project's errata, "A faster position loop, and yaw taken back after the climb").
    pub thrust_hold_s: f32,
    /// After a thrust yield, take yaw back as soon as `thrust_hold_s` is over instead of
    /// waiting for a capture, through a reference yaw offset by the yaw error at that instant,
    /// the offset shrinking to zero at this rate, rad/s. A held thrust yield otherwise waits
    /// for the reference to come round to wherever yaw settled, which on a reference that
    /// turns can be half its period. With a rate, the hold counts only while `T_d` is at least
    /// half the cap (a thrust cut to brake a climb leaves yaw little torque), and the turn
    /// starts only within about 0.3 rad of level (the project's errata, "A faster position
    /// loop, and yaw taken back after the climb"). 0: wait for the capture (every preset).
    pub reacquire_rate: f32,
    /// Yaw last: start yielded, with the body yaw rate held at zero from the first step, and
    /// take yaw only at the first capture after `retry_s`.
    pub from_start: bool,
}

impl Options {
    /// As printed: yaw first, no thrust reserve, no speed guard; the nonsingular extraction
    /// (the default).
    pub const fn paper() -> Self {
        Self {
            priority: Priority::YawFirst,
            thrust_reserve: 1.0,
            extraction: Extraction::Nonsingular,
            max_tilt: DEFAULT_MAX_TILT,
            speed_guard: false,
            dead_zone_inverse: false,
            yaw_from_measurement: false,
            anti_windup: false,
            yaw_yield: None,
            vertical_priority: None,
            max_yaw_rate: None,
            yaw_reference_direct: false,
            yaw_robust: true,
            prop_observer: None,
            force_observer: None,
            attitude_observer: None,
            reference_feedforward: None,
            reference_shaping: None,
            back_emf_identification: None,
            drag_identification: None,
            yaw_desaturation: None,
            rate_lead: None,
        }
    }

    /// The errata's working starting point: roll/pitch first, `T_d <= 0.85 T_max`; with the
    /// speed guard.
    pub const fn baseline() -> Self {
        let mut o = Self::paper();
        o.priority = Priority::RollPitchFirst;
        o.thrust_reserve = 0.85;
        o.speed_guard = true;
        o
    }
}

impl Gains {
    /// Hand-tuned on the consistent plant for the paper flight with every Section VI
    /// disturbance at full size, to go with [`Options::yaw_last`]: the baseline with a faster,
    /// integrating angle loop (`P_2 = diag(10, 10, 5)`, `K_2 = 0.5`), a gentler yaw rate loop
    /// (`P_3 = diag(10, 10, 3)`), a slow attitude-command filter (`epsilon_2 = 0.3`: a step in
    /// `phi_d` no longer becomes a 10 rad/s rate demand) and adaptive gains `kappa = 0.05` (the
    /// printed ones wind up under saturation). Not the output of a design procedure.
    pub const fn yaw_last() -> Self {
        let mut g = Self::baseline();
        g.p2 = [10.0, 10.0, 5.0];
        g.k2 = [0.5; 3];
        g.p3 = [10.0, 10.0, 3.0];
        g.filter_tc = [0.5, 0.3, 0.01, 0.01, 0.01];
        g.kappa_l = [0.05; 5];
        g.kappa_rho = [0.05; 3];
        g
    }
}

impl Options {
    /// Yaw last, for the full-size disturbances: roll/pitch first with `T_d <= 0.8 T_max`,
    /// thrust shared vertical-first up to 1.1 g, attitude extracted with the measured yaw,
    /// conditional integration, yaw tracked against the reference itself without robust terms,
    /// and a yaw supervisor that starts yielded (body yaw rate held at zero while the initial
    /// transient settles), takes yaw at the first capture after 20 s and yields again when yaw
    /// is lost.
    pub const fn yaw_last() -> Self {
        let mut o = Self::baseline();
        o.thrust_reserve = 0.8;
        o.yaw_from_measurement = true;
        o.anti_windup = true;
        o.vertical_priority = Some(1.1);
        o.yaw_reference_direct = true;
        o.yaw_robust = false;
        o.yaw_yield = Some(YawYield {
            after_s: 0.5,
            retry_s: 20.0,
            capture_rad: 0.15,
            lost_rad: 0.4,
            rate_lost: f32::MAX,
            drift_lost: f32::MAX,
            with_thrust: false,
            thrust_hold_s: 0.0,
            reacquire_rate: 0.0,
            from_start: true,
        });
        o
    }
}

/// Default tilt limit: `pi/2 - 0.05` rad, so `cos theta_d >= 0.05`.
pub const DEFAULT_MAX_TILT: f32 = core::f32::consts::FRAC_PI_2 - 0.05;

/// What is wrong with a configuration value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ConfigErrorKind {
    /// NaN or infinite.
    NonFinite,
    /// Zero or negative where a positive value is required.
    NonPositive,
    /// Finite and positive, but outside its documented range.
    OutOfRange,
}

/// A refused configuration, naming the offending field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ConfigError {
    /// The field, e.g. `"gains.p2"` or `"model.ir"`.
    pub field: &'static str,
    /// The element of an array field, 0-based.
    pub index: Option<u8>,
    /// What is wrong.
    pub kind: ConfigErrorKind,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.kind {
            ConfigErrorKind::NonFinite => "is not finite",
            ConfigErrorKind::NonPositive => "must be positive",
            ConfigErrorKind::OutOfRange => "is out of range",
        };
        match self.index {
            Some(i) => write!(f, "{}[{}] {}", self.field, i, what),
            None => write!(f, "{} {}", self.field, what),
        }
    }
}

impl core::error::Error for ConfigError {}

fn positive(field: &'static str, index: Option<u8>, v: f32) -> Result<(), ConfigError> {
    let kind = if !v.is_finite() {
        ConfigErrorKind::NonFinite
    } else if v <= 0.0 {
        ConfigErrorKind::NonPositive
    } else {
        return Ok(());
    };
    Err(ConfigError { field, index, kind })
}

fn all_positive(field: &'static str, v: &[f32]) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        positive(field, Some(i as u8), *x)?;
    }
    Ok(())
}

/// Finite (else `NonFinite`) and at least zero (else `OutOfRange`).
fn non_negative(field: &'static str, v: f32) -> Result<(), ConfigError> {
    if !v.is_finite() {
        return Err(ConfigError {
            field,
            index: None,
            kind: ConfigErrorKind::NonFinite,
        });
    }
    if v < 0.0 {
        return Err(out_of_range(field));
    }
    Ok(())
}

fn out_of_range(field: &'static str) -> ConfigError {
    ConfigError {
        field,
        index: None,
        kind: ConfigErrorKind::OutOfRange,
    }
}

/// Every model value finite and positive; the dead zone in `[0, u_max)`.
fn check_model(m: &NominalModel) -> Result<(), ConfigError> {
    for (name, v) in [
        ("model.g", m.g),
        ("model.m", m.m),
        ("model.b", m.b),
        ("model.k", m.k),
        ("model.l", m.l),
        ("model.c", m.c),
        ("model.n", m.n),
        ("model.r", m.r),
        ("model.eta", m.eta),
        ("model.cm", m.cm),
        ("model.ce", m.ce),
        ("model.jm", m.jm),
        ("model.jr", m.jr),
        ("model.ra", m.ra),
        ("model.ir", m.ir),
        ("model.w_max", m.w_max),
        ("model.we_max", m.we_max),
        ("model.u_max", m.u_max),
    ] {
        positive(name, None, v)?;
    }
    all_positive("model.drag", &m.drag)?;
    all_positive("model.inertia", &m.inertia)?;
    non_negative("model.u_dead", m.u_dead)?;
    if m.u_dead >= m.u_max {
        return Err(out_of_range("model.u_dead"));
    }
    Ok(())
}

/// Every gain and time constant finite and positive.
fn check_gains(g: &Gains) -> Result<(), ConfigError> {
    all_positive("gains.p11", &g.p11)?;
    all_positive("gains.p12", &g.p12)?;
    all_positive("gains.p2", &g.p2)?;
    all_positive("gains.p3", &g.p3)?;
    all_positive("gains.p4", &g.p4)?;
    all_positive("gains.p5", &g.p5)?;
    all_positive("gains.k11", &g.k11)?;
    all_positive("gains.k12", &g.k12)?;
    all_positive("gains.k2", &g.k2)?;
    all_positive("gains.k4", &g.k4)?;
    all_positive("gains.k5", &g.k5)?;
    all_positive("gains.beta", &g.beta)?;
    all_positive("gains.gamma_l", &g.gamma_l)?;
    all_positive("gains.gamma_rho", &g.gamma_rho)?;
    all_positive("gains.kappa_l", &g.kappa_l)?;
    all_positive("gains.kappa_rho", &g.kappa_rho)?;
    positive("gains.tanh_width", None, g.tanh_width)?;
    all_positive("gains.filter_tc", &g.filter_tc)?;
    Ok(())
}

/// `thrust_reserve` in (0, 1], `max_tilt` in (0, pi/2), every optional limit positive.
fn check_options(options: &Options) -> Result<(), ConfigError> {
    positive("options.thrust_reserve", None, options.thrust_reserve)?;
    if options.thrust_reserve > 1.0 {
        return Err(out_of_range("options.thrust_reserve"));
    }
    positive("options.max_tilt", None, options.max_tilt)?;
    if options.max_tilt >= core::f32::consts::FRAC_PI_2 {
        return Err(out_of_range("options.max_tilt"));
    }
    if let Some(r) = options.max_yaw_rate {
        positive("options.max_yaw_rate", None, r)?;
    }
    if let Some(k) = options.vertical_priority {
        positive("options.vertical_priority", None, k)?;
    }
    if let Some(r) = options.reference_feedforward {
        positive("options.reference_feedforward", None, r)?;
    }
    if let Some(w) = options.reference_shaping {
        positive("options.reference_shaping", None, w)?;
    }
    if let Some(t) = options.back_emf_identification {
        positive("options.back_emf_identification", None, t)?;
    }
    if let Some(t) = options.drag_identification {
        positive("options.drag_identification", None, t)?;
    }
    if let Some(c) = options.yaw_desaturation {
        positive("options.yaw_desaturation", None, c)?;
        if c >= 1.0 {
            return Err(out_of_range("options.yaw_desaturation"));
        }
    }
    if let Some(l) = options.prop_observer {
        positive("options.prop_observer", None, l)?;
    }
    if let Some(t) = options.rate_lead {
        positive("options.rate_lead", None, t)?;
        if t > 1.0 {
            return Err(out_of_range("options.rate_lead"));
        }
    }
    if let Some(l) = options.force_observer {
        positive("options.force_observer", None, l)?;
    }
    if let Some(l) = options.attitude_observer {
        positive("options.attitude_observer", None, l)?;
    }
    if let Some(y) = options.yaw_yield {
        positive("options.yaw_yield.after_s", None, y.after_s)?;
        positive("options.yaw_yield.retry_s", None, y.retry_s)?;
        positive("options.yaw_yield.capture_rad", None, y.capture_rad)?;
        positive("options.yaw_yield.lost_rad", None, y.lost_rad)?;
        positive("options.yaw_yield.rate_lost", None, y.rate_lost)?;
        positive("options.yaw_yield.drift_lost", None, y.drift_lost)?;
        // Zero is allowed: the thrust yield is then taken back at once.
        non_negative("options.yaw_yield.thrust_hold_s", y.thrust_hold_s)?;
        // Zero is allowed: a thrust yield then waits for a capture.
        non_negative("options.yaw_yield.reacquire_rate", y.reacquire_rate)?;
    }
    Ok(())
}

/// A validated, immutable controller configuration. Built once; [`crate::Bctt::step`] never
/// validates it again.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Config {
    model: NominalModel,
    gains: Gains,
    options: Options,
    dt: f32,
}

impl Config {
    /// Validate and build. Every gain, time constant, model value, limit and `dt_s` (the
    /// control period, s) must be finite and positive; the dead zone may be zero but must be
    /// below `u_max`; `thrust_reserve` must lie in (0, 1] and `max_tilt` in (0, pi/2).
    pub fn try_new(
        model: NominalModel,
        gains: Gains,
        options: Options,
        dt_s: f32,
    ) -> Result<Self, ConfigError> {
        check_model(&model)?;
        check_gains(&gains)?;
        check_options(&options)?;
        positive("dt", None, dt_s)?;
        if options.attitude_observer.is_some_and(|l| l * dt_s >= 1.0) {
            // The observer's discrete update overshoots from lambda dt = 1 on.
            return Err(out_of_range("options.attitude_observer"));
        }
        Ok(Self {
            model,
            gains,
            options,
            dt: dt_s,
        })
    }

    /// This configuration on the model `model`, which is validated as [`Config::try_new`]
    /// validates it; the gains, options and period, validated already, are kept unchecked.
    /// What a rescale of the identified factors builds, inside a control period.
    pub fn with_model(&self, model: NominalModel) -> Result<Self, ConfigError> {
        check_model(&model)?;
        Ok(Self { model, ..*self })
    }

    /// The nominal model.
    pub fn model(&self) -> &NominalModel {
        &self.model
    }

    /// The gains.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The options.
    pub fn options(&self) -> &Options {
        &self.options
    }

    /// The control period, s.
    pub fn dt(&self) -> f32 {
        self.dt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_observer(lambda: f32, dt: f32) -> Result<Config, ConfigError> {
        let mut o = Options::baseline();
        o.attitude_observer = Some(lambda);
        Config::try_new(NominalModel::consistent(), Gains::baseline(), o, dt)
    }

    /// `with_model` builds what `try_new` builds on the same model, and refuses what it
    /// refuses, by the same field.
    #[test]
    fn with_model_validates_the_model_as_try_new_does() {
        let m = NominalModel::consistent();
        let cfg = Config::try_new(m, Gains::baseline(), Options::yaw_last(), 1e-3).unwrap();
        let moved = NominalModel {
            b: 1.1 * m.b,
            ce: 0.9 * m.ce,
            ..m
        };
        let full = Config::try_new(moved, Gains::baseline(), Options::yaw_last(), 1e-3);
        assert_eq!(cfg.with_model(moved), full);
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let moved = NominalModel { k: bad, ..m };
            let full = Config::try_new(moved, Gains::baseline(), Options::yaw_last(), 1e-3);
            assert!(full.is_err());
            assert_eq!(cfg.with_model(moved), full, "{bad}");
        }
    }

    #[test]
    fn a_thrust_hold_and_a_reacquire_rate_are_refused_when_negative_or_not_finite() {
        // The yaw supervisor of `yaw_last` with `set` applied, validated.
        let with = |set: &dyn Fn(&mut YawYield)| {
            let mut y = Options::yaw_last().yaw_yield.unwrap();
            set(&mut y);
            let mut o = Options::baseline();
            o.yaw_yield = Some(y);
            Config::try_new(NominalModel::consistent(), Gains::baseline(), o, 1e-3)
                .map(drop)
                .map_err(|e| (e.field, e.kind))
        };
        let with_hold = |h: f32| with(&|y| y.thrust_hold_s = h);
        let with_rate = |r: f32| with(&|y| y.reacquire_rate = r);
        for (f, field) in [
            (
                &with_hold as &dyn Fn(f32) -> _,
                "options.yaw_yield.thrust_hold_s",
            ),
            (&with_rate, "options.yaw_yield.reacquire_rate"),
        ] {
            assert_eq!(f(0.0), Ok(()), "{field}");
            assert_eq!(f(0.5), Ok(()), "{field}");
            assert_eq!(f(-0.1), Err((field, ConfigErrorKind::OutOfRange)));
            assert_eq!(f(f32::NAN), Err((field, ConfigErrorKind::NonFinite)));
            assert_eq!(f(f32::INFINITY), Err((field, ConfigErrorKind::NonFinite)));
        }
    }

    #[test]
    fn a_yaw_desaturation_outside_0_to_1_is_refused_with_its_field() {
        let with = |c: f32| {
            let mut o = Options::baseline();
            o.yaw_desaturation = Some(c);
            Config::try_new(NominalModel::consistent(), Gains::baseline(), o, 1e-3)
                .map(drop)
                .map_err(|e| (e.field, e.kind))
        };
        let field = "options.yaw_desaturation";
        assert_eq!(with(0.5), Ok(()));
        assert_eq!(with(0.99), Ok(()));
        assert_eq!(with(0.0), Err((field, ConfigErrorKind::NonPositive)));
        assert_eq!(with(-0.5), Err((field, ConfigErrorKind::NonPositive)));
        assert_eq!(with(1.0), Err((field, ConfigErrorKind::OutOfRange)));
        assert_eq!(with(f32::NAN), Err((field, ConfigErrorKind::NonFinite)));
        assert_eq!(
            with(f32::INFINITY),
            Err((field, ConfigErrorKind::NonFinite))
        );
    }

    #[test]
    fn the_attitude_observer_is_refused_where_its_update_would_overshoot() {
        assert!(with_observer(999.0, 1e-3).is_ok());
        let kind = |r: Result<Config, ConfigError>| r.map(drop).map_err(|e| (e.field, e.kind));
        let field = "options.attitude_observer";
        assert_eq!(
            kind(with_observer(1000.0, 1e-3)),
            Err((field, ConfigErrorKind::OutOfRange))
        );
        assert_eq!(
            kind(with_observer(20.0, 0.05)),
            Err((field, ConfigErrorKind::OutOfRange))
        );
        assert_eq!(
            kind(with_observer(-1.0, 1e-3)),
            Err((field, ConfigErrorKind::NonPositive))
        );
        assert_eq!(
            kind(with_observer(f32::NAN, 1e-3)),
            Err((field, ConfigErrorKind::NonFinite))
        );
    }
}

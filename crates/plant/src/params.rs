//! Plant parameters (Table I) and the limits derived from them.

use core::fmt;

/// 3000 rpm in rad/s: Table I's rated propeller and motor speed.
pub const RPM_3000: f64 = 3000.0 * 2.0 * core::f64::consts::PI / 60.0;

/// The physical parameters of the quadrotor, its propellers and BLDC motors (Table I).
///
/// Field names follow Table I. Units are SI; where Table I prints none they are given here.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Gravity, m/s^2.
    pub g: f64,
    /// Mass, kg.
    pub m: f64,
    /// Thrust factor `b` of (7), N s^2.
    pub b: f64,
    /// Arm length `l` of (13), m.
    pub l: f64,
    /// Linear propeller damping `c` of (15), N m s.
    pub c: f64,
    /// Motor load factor `n` of (16) and (20), N m s^2.
    pub n: f64,
    /// Drag (yaw-torque) factor `k` of (13) and (15), N m s^2.
    pub k: f64,
    /// Speed ratio `r` between motor and propeller (Table I's `r_s`), dimensionless.
    pub r: f64,
    /// Motor torque coefficient `C_m`, N m/A.
    pub cm: f64,
    /// Motor back-EMF coefficient `C_e`, V s/rad.
    pub ce: f64,
    /// Inertia `J_m` of the rotating element driven by the motor, kg m^2 (Table I prints the
    /// unit as N/(m/s)^2, a typo).
    pub jm: f64,
    /// Motor rotor inertia `J_r`, kg m^2 (same typo in Table I).
    pub jr: f64,
    /// Armature resistance `R_a`, ohm.
    pub ra: f64,
    /// Propeller rotor inertia `I_r` of (14), kg m^2.
    pub ir: f64,
    /// Translational drag `D_x`, N/(m/s)^2.
    pub dx: f64,
    /// Translational drag `D_y`, N/(m/s)^2.
    pub dy: f64,
    /// Translational drag `D_z`, N/(m/s)^2.
    pub dz: f64,
    /// Moment of inertia about body x, kg m^2.
    pub jx: f64,
    /// Moment of inertia about body y, kg m^2.
    pub jy: f64,
    /// Moment of inertia about body z, kg m^2.
    pub jz: f64,
    /// Transmission efficiency `eta`, dimensionless.
    pub eta: f64,
    /// Rated propeller speed `w^m`, rad/s.
    pub w_max: f64,
    /// Rated motor speed `w_e^m`, rad/s.
    pub we_max: f64,
    /// ESC dead zone `u_5^0` of (19), V.
    pub u5_dead: f64,
    /// ESC saturation `u_5^m` of (18), V.
    pub u5_max: f64,
    /// Whether `G_5` of (17) divides by the motor-side inertia `J_r r^2 + J_m eta` (the errata
    /// correction) or is `C_m / R_a` as printed.
    pub g5_includes_inertia: bool,
    /// Rotor drag (the H-force) `k_d`, N per (rad/s . m/s): each rotor pushes back on the
    /// air-relative velocity in the rotor plane with `-|w_i| k_d v_a,perp` (RotorPy
    /// `vehicles/multirotor.py`, Gazebo `gazebo_motor_model.cpp`). Flown only in the air
    /// model (a `--wind`); see [`ROTOR_DRAG`].
    pub rotor_drag: f64,
    /// The frame's parasitic drag `c_D` in body x, y, z, N/(m/s)^2: `-|v_a| c_D v_a` in body
    /// axes (RotorPy). Flown only in the air model; see [`BODY_DRAG`].
    pub body_drag: [f64; 3],
}

/// RotorPy's AscTec Hummingbird (`vehicles/hummingbird_params.py`): mass 0.5 kg, rotor drag
/// `k_d` 1.19e-4 N/(rad/s . m/s), thrust factor 5.57e-6 N s^2, so that it hovers at 469 rad/s
/// and its four rotors drag `4 . 469 . 1.19e-4 / 0.5` = 0.447 (m/s^2) per m/s of airspeed.
pub const HUMMINGBIRD_DRAG_PER_MASS: f64 = 4.0 * 469.2 * 1.19e-4 / 0.5;

/// `k_d` of this vehicle: the Hummingbird's rotor drag per unit mass at hover (0.447 1/s)
/// kept, at this vehicle's mass (0.65 kg) and hover speed (225.6 rad/s of the consistent set):
/// `0.447 . 0.65 / (4 . 225.6)` = 3.22e-4 N/(rad/s . m/s). A 5 m/s wind then pushes the hovering
/// vehicle with 2.2 m/s^2, in the range of the 4-6 m/s per 2 m/s^2 of rotor-drag vehicles.
pub const ROTOR_DRAG: f64 = 3.22e-4;

/// `c_D` of this vehicle: RotorPy's Hummingbird (0.5e-2, 0.5e-2, 1e-2 N/(m/s)^2) scaled by
/// frontal area, as mass to the power 2/3: `(0.65 / 0.5)^(2/3)` = 1.191.
pub const BODY_DRAG: [f64; 3] = [0.596e-2, 0.596e-2, 1.191e-2];

impl Params {
    /// Table I exactly as printed. It cannot fly: maximum thrust is 0.296 N against a weight of
    /// 6.37 N, and with `G_5 = C_m/R_a` the motor reaches 2.34 rad/s at full voltage. Kept so
    /// that the infeasibility is visible, not hidden.
    pub const fn paper_literal() -> Self {
        Self {
            g: 9.806,
            m: 0.65,
            b: 7.5e-7,
            l: 0.232,
            c: 1e-5,
            n: 1.5e-4,
            k: 3.13e-5,
            r: 1.0,
            cm: 0.08,
            ce: 0.0415,
            jm: 4e-4,
            jr: 6e-3,
            ra: 0.036,
            ir: 1e-3,
            dx: 1e-6,
            dy: 1e-6,
            dz: 1e-4,
            jx: 0.015,
            jy: 0.015,
            jz: 0.026,
            eta: 0.9,
            w_max: RPM_3000,
            we_max: RPM_3000,
            u5_dead: 0.2,
            u5_max: 14.0,
            g5_includes_inertia: false,
            rotor_drag: ROTOR_DRAG,
            body_drag: BODY_DRAG,
        }
    }

    /// Table I with the errata corrected (the default set):
    ///
    /// - `b = 3.13e-5`, `k = 7.5e-7`: the thrust and drag factors are swapped in Table I
    ///   relative to the OS4 quadrotor it is built on (whose `m` and `l` it shares);
    /// - `G_5 = C_m / (R_a (J_r r^2 + J_m eta))`: (20) divides `f_5` by the motor-side inertia,
    ///   so (17) is a torque balance only if `G_5` does too;
    /// - `n = eta (k + c / w^m)`: with `r = 1` the propeller then reaches `w^m` exactly when the
    ///   motor reaches `w_e^m` (the printed `n` gives 16 N m of propeller torque);
    /// - `I_r = 6e-5` kg m^2 (the OS4 rotor): with `1e-3` the propeller margin at hover is below
    ///   `I_r |d_4|max` and its time constant is 2.9 s.
    ///
    /// Thrust/weight 1.94; hover at `w` = 225.6 rad/s, `w_e` = 227.4 rad/s, 8.51 V applied.
    pub fn consistent() -> Self {
        let mut p = Self::paper_literal();
        p.b = 3.13e-5;
        p.k = 7.5e-7;
        p.n = p.eta * (p.k + p.c / p.w_max);
        p.ir = 6e-5;
        p.g5_includes_inertia = true;
        p
    }

    /// Motor-side inertia `J_r r^2 + J_m eta` of (20), kg m^2.
    pub fn motor_inertia(&self) -> f64 {
        self.jr * self.r * self.r + self.jm * self.eta
    }

    /// Input gain `G_5` of (17), rad/s^2 per V.
    pub fn g5(&self) -> f64 {
        if self.g5_includes_inertia {
            self.cm / (self.ra * self.motor_inertia())
        } else {
            self.cm / self.ra
        }
    }

    /// `f_5` of (20) for one motor, rad/s^2.
    #[inline]
    pub fn f5(&self, we: f64) -> f64 {
        -(self.cm * self.ce * self.eta / self.ra * we + self.n * self.r * we * we.abs())
            / self.motor_inertia()
    }

    /// Load torque `u_4 = (n r / eta) w_e^2` of (16) that a motor at `we` puts on its propeller,
    /// N m.
    #[inline]
    pub fn u4(&self, we: f64) -> f64 {
        self.n * self.r / self.eta * we * we.abs()
    }

    /// Propeller drag torque `k w^2 + c w` of (15), N m.
    #[inline]
    pub fn prop_drag(&self, w: f64) -> f64 {
        self.k * w * w.abs() + self.c * w
    }

    /// Steady motor speed at an applied voltage `u`, rad/s: the root of `f_5(w_e) + G_5 u = 0`.
    pub fn motor_steady_speed(&self, u_applied: f64) -> f64 {
        // (n r) we^2 + (Cm Ce eta / Ra) we - Jeq G5 u = 0
        let a = self.n * self.r;
        let b = self.cm * self.ce * self.eta / self.ra;
        let c = -self.motor_inertia() * self.g5() * u_applied;
        positive_root(a, b, c)
    }

    /// Applied voltage that holds a motor at `we`: `-f_5(w_e) / G_5`, V.
    pub fn motor_steady_voltage(&self, we: f64) -> f64 {
        -self.f5(we) / self.g5()
    }

    /// Steady propeller speed under a motor at `we`, rad/s: the root of `k w^2 + c w = u_4(w_e)`.
    pub fn prop_steady_speed(&self, we: f64) -> f64 {
        positive_root(self.k, self.c, -self.u4(we))
    }

    /// Motor speed that holds a propeller at `w`, rad/s: `u_4(w_e) = k w^2 + c w`.
    pub fn motor_speed_for_prop(&self, w: f64) -> f64 {
        libm::sqrt(self.prop_drag(w) * self.eta / (self.n * self.r))
    }

    /// Maximum thrust `4 b (w^m)^2`, N.
    pub fn thrust_max(&self) -> f64 {
        4.0 * self.b * self.w_max * self.w_max
    }

    /// Applied-voltage range of the ESC: `[0, u_5^m - u_5^0]` (the dead zone of (19) shifts the
    /// saturation of (18)), V.
    pub fn applied_voltage_max(&self) -> f64 {
        self.u5_max - self.u5_dead
    }

    /// [`Derived::wind_hold_max`], m/s (0 when the vehicle cannot hover; infinite without
    /// drag).
    fn wind_hold_max(&self, weight: f64, thrust_max: f64, hover_w: f64) -> f64 {
        if thrust_max <= weight {
            return 0.0;
        }
        let side = libm::sqrt(thrust_max * thrust_max - weight * weight);
        let lin = 4.0 * self.rotor_drag * hover_w;
        let quad = self.body_drag[0];
        if quad > 0.0 {
            positive_root(quad, lin, -side)
        } else if lin > 0.0 {
            side / lin
        } else {
            f64::INFINITY
        }
    }

    /// The limits derived from the physics.
    pub fn derived(&self) -> Derived {
        let weight = self.m * self.g;
        let thrust_max = self.thrust_max();
        let we_full = self.motor_steady_speed(self.applied_voltage_max());
        let w_full = self.prop_steady_speed(we_full);
        let hover_w = libm::sqrt(weight / (4.0 * self.b));
        let hover_we = self.motor_speed_for_prop(hover_w);
        let hover_voltage = self.motor_steady_voltage(hover_we);
        Derived {
            weight,
            thrust_max,
            thrust_to_weight: thrust_max / weight,
            we_at_full_voltage: we_full,
            w_at_full_voltage: w_full,
            voltage_at_we_max: self.motor_steady_voltage(self.we_max),
            hover_w,
            hover_we,
            hover_voltage,
            hover_nominal_voltage: hover_voltage + self.u5_dead,
            wind_hold_max: self.wind_hold_max(weight, thrust_max, hover_w),
        }
    }

    /// Whether the vehicle can fly, and with the Section VI disturbances at the given scales
    /// (`[d1, .., d5]`, 1 = the paper), whether each disturbance is within actuator authority.
    pub fn feasibility(&self, scales: [f64; 5]) -> Feasibility {
        let d = self.derived();
        let mut out = Feasibility::default();
        if d.thrust_max <= d.weight {
            out.push(Infeasible::CannotHover {
                thrust_max: d.thrust_max,
                weight: d.weight,
            });
        }
        let u_top = self.applied_voltage_max();
        if !(d.hover_voltage > 0.0 && d.hover_voltage < u_top) {
            out.push(Infeasible::HoverVoltageOutOfRange {
                required: d.hover_voltage,
                available: u_top,
            });
        }
        if d.we_at_full_voltage < self.we_max {
            out.push(Infeasible::RatedSpeedUnreachable {
                we_at_full_voltage: d.we_at_full_voltage,
                we_max: self.we_max,
            });
        }
        // d1: each axis up to 5 m/s^2; the worst case asks for
        // m |(d1x, d1y, g + d1z)| of thrust.
        let a1 = crate::disturbance::D1_AMPLITUDE * scales[0];
        let t1 = self.m * libm::sqrt(2.0 * a1 * a1 + (self.g + a1) * (self.g + a1));
        if t1 >= d.thrust_max {
            out.push(Infeasible::Disturbance {
                index: 1,
                required: t1,
                available: d.thrust_max,
            });
        }
        // d3: up to 2.5 rad/s^2 per axis; torque authority at hover, (34)-(36).
        let a3 = 0.5 * crate::disturbance::D23_AMPLITUDE * scales[2];
        let margin_t = d.weight.min(d.thrust_max - d.weight).max(0.0);
        let roll = 0.5 * self.l * margin_t;
        let yaw = self.k / self.b * margin_t;
        let need_roll = a3 * self.jx.max(self.jy);
        let need_yaw = a3 * self.jz;
        if need_roll >= roll {
            out.push(Infeasible::Disturbance {
                index: 3,
                required: need_roll,
                available: roll,
            });
        } else if need_yaw >= yaw {
            out.push(Infeasible::Disturbance {
                index: 3,
                required: need_yaw,
                available: yaw,
            });
        }
        // d4: |100 sin^2 cos| <= 100 * 2/(3 sqrt 3) rad/s^2 on each propeller, against the
        // torque margin of the propeller at hover.
        let a4 = crate::disturbance::D4_AMPLITUDE * scales[3] * D4_SHAPE_MAX;
        let need4 = self.ir * a4;
        let margin4 = self.u4(self.we_max) - self.prop_drag(d.hover_w);
        if need4 >= margin4 {
            out.push(Infeasible::Disturbance {
                index: 4,
                required: need4,
                available: margin4,
            });
        }
        // d5: 100 cos(0.01 w_e) rad/s^2; holding w_e^m against it needs extra volts.
        let a5 = crate::disturbance::D5_AMPLITUDE
            * scales[4]
            * -libm::cos(crate::disturbance::D5_FREQUENCY * self.we_max);
        let need5 = d.voltage_at_we_max + a5 / self.g5();
        if need5 >= u_top {
            out.push(Infeasible::Disturbance {
                index: 5,
                required: need5,
                available: u_top,
            });
        }
        out
    }
}

/// The maximum of `sin^2(x) cos(x)`: `2 / (3 sqrt 3)`.
pub const D4_SHAPE_MAX: f64 = 0.384_900_179_459_750_5;

/// The positive root of `a x^2 + b x + c = 0` for `a >= 0`, `b > 0`, `c <= 0`, computed without
/// cancellation.
fn positive_root(a: f64, b: f64, c: f64) -> f64 {
    let disc = libm::sqrt(b * b - 4.0 * a * c);
    // x = (-b + disc) / (2a) = -2c / (b + disc)
    -2.0 * c / (b + disc)
}

/// Limits computed from the physics of a parameter set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Derived {
    /// `m g`, N.
    pub weight: f64,
    /// `4 b (w^m)^2`, N.
    pub thrust_max: f64,
    /// `thrust_max / weight`.
    pub thrust_to_weight: f64,
    /// Steady motor speed with the ESC at full voltage, rad/s.
    pub we_at_full_voltage: f64,
    /// Steady propeller speed with the ESC at full voltage, rad/s.
    pub w_at_full_voltage: f64,
    /// Applied voltage that holds the motor at `w_e^m` (no disturbance), V.
    pub voltage_at_we_max: f64,
    /// Propeller speed at hover, rad/s.
    pub hover_w: f64,
    /// Motor speed at hover, rad/s.
    pub hover_we: f64,
    /// Applied armature voltage at hover, V.
    pub hover_voltage: f64,
    /// Nominal (ESC input) voltage at hover: applied plus the dead zone, V.
    pub hover_nominal_voltage: f64,
    /// The steadiest horizontal wind the vehicle can hold in the air model, m/s: where the
    /// drag at hover, `4 k_d w_h U + c_Dx U^2`, equals the horizontal thrust that is left,
    /// `sqrt(thrust_max^2 - weight^2)`. An estimate: it takes the hover rotor speeds and no
    /// tilt; a faster wind is flown and lost.
    pub wind_hold_max: f64,
}

/// One reason a parameter set cannot fly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Infeasible {
    /// Maximum thrust does not exceed the weight.
    CannotHover {
        /// `4 b (w^m)^2`, N.
        thrust_max: f64,
        /// `m g`, N.
        weight: f64,
    },
    /// The applied voltage that holds hover lies outside the ESC range.
    HoverVoltageOutOfRange {
        /// Applied volts hover needs.
        required: f64,
        /// `u_5^m - u_5^0`, V.
        available: f64,
    },
    /// The motor cannot reach its rated speed at full voltage.
    RatedSpeedUnreachable {
        /// Steady speed at full voltage, rad/s.
        we_at_full_voltage: f64,
        /// Rated speed, rad/s.
        we_max: f64,
    },
    /// A Section VI disturbance (at its configured scale) exceeds actuator authority.
    Disturbance {
        /// Which one, 1..=5.
        index: u8,
        /// What it needs (N, N m or V: thrust for d1, torque for d3 and d4, volts for d5).
        required: f64,
        /// What the actuators have in the same unit.
        available: f64,
    },
}

impl fmt::Display for Infeasible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::CannotHover { thrust_max, weight } => write!(
                f,
                "cannot hover: maximum thrust {thrust_max:.4} N is below the weight {weight:.4} N \
                 (thrust/weight {:.4})",
                thrust_max / weight
            ),
            Self::HoverVoltageOutOfRange {
                required,
                available,
            } => write!(
                f,
                "hover needs {required:.2} V applied, outside the ESC range [0, {available:.2}] V"
            ),
            Self::RatedSpeedUnreachable {
                we_at_full_voltage,
                we_max,
            } => write!(
                f,
                "the motor reaches {we_at_full_voltage:.2} rad/s at full voltage, below its \
                 rated {we_max:.2} rad/s"
            ),
            Self::Disturbance {
                index,
                required,
                available,
            } => {
                let unit = match index {
                    1 => "N",
                    5 => "V",
                    _ => "N m",
                };
                write!(
                    f,
                    "disturbance d{index} needs {required:.4} {unit}, beyond the {available:.4} \
                     {unit} the actuators have"
                )
            }
        }
    }
}

/// Up to this many reasons are kept.
pub const MAX_REASONS: usize = 8;

/// A feasibility verdict: feasible when it holds no reason.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Feasibility {
    reasons: [Option<Infeasible>; MAX_REASONS],
    len: usize,
}

impl Feasibility {
    fn push(&mut self, r: Infeasible) {
        if self.len < MAX_REASONS {
            self.reasons[self.len] = Some(r);
            self.len += 1;
        }
    }

    /// True when nothing stands in the way of flight.
    pub fn is_feasible(&self) -> bool {
        self.len == 0
    }

    /// The reasons, in the order checked.
    pub fn reasons(&self) -> impl Iterator<Item = &Infeasible> {
        self.reasons[..self.len].iter().flatten()
    }
}

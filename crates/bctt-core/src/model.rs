//! The controller's nominal model: its own belief about the vehicle, in `f32`.

use bctt_math::MinMax;

/// 3000 rpm in rad/s.
pub const RPM_3000: f32 = 314.159_27;

/// The nominal model the controller is built on (Table I names and SI units). It may differ
/// from the real vehicle; the adaptive compensators absorb the difference.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NominalModel {
    /// Gravity, m/s^2.
    pub g: f32,
    /// Mass, kg.
    pub m: f32,
    /// Thrust factor of (7), N s^2.
    pub b: f32,
    /// Drag (yaw-torque) factor of (13), (15), N m s^2.
    pub k: f32,
    /// Arm length, m.
    pub l: f32,
    /// Linear propeller damping of (15), N m s.
    pub c: f32,
    /// Motor load factor of (16), (20), N m s^2.
    pub n: f32,
    /// Motor-to-propeller speed ratio.
    pub r: f32,
    /// Transmission efficiency.
    pub eta: f32,
    /// Motor torque coefficient, N m/A.
    pub cm: f32,
    /// Back-EMF coefficient, V s/rad.
    pub ce: f32,
    /// Inertia of the element driven by the motor, kg m^2.
    pub jm: f32,
    /// Motor rotor inertia, kg m^2.
    pub jr: f32,
    /// Armature resistance, ohm.
    pub ra: f32,
    /// Propeller inertia `I_r`, kg m^2.
    pub ir: f32,
    /// Translational drag coefficients `[D_x, D_y, D_z]`, N/(m/s)^2.
    pub drag: [f32; 3],
    /// Body inertia `[J_x, J_y, J_z]`, kg m^2.
    pub inertia: [f32; 3],
    /// Rated propeller speed `w^m`, rad/s.
    pub w_max: f32,
    /// Rated motor speed `w_e^m`, rad/s.
    pub we_max: f32,
    /// ESC dead zone `u_5^0`, V.
    pub u_dead: f32,
    /// ESC saturation `u_5^m` (the top of the ESC input range), V.
    pub u_max: f32,
}

/// The hover operating point of a nominal model.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Hover {
    /// Propeller speed, rad/s.
    pub w: f32,
    /// Motor speed, rad/s.
    pub we: f32,
    /// Applied armature voltage, V.
    pub voltage: f32,
    /// ESC input (nominal) voltage: applied plus the dead zone, V.
    pub nominal_voltage: f32,
}

impl NominalModel {
    /// The consistent parameter set: Table I with the thrust and drag factors swapped back,
    /// `n = eta (k + c / w^m)`, `I_r = 6e-5` kg m^2, and `G_5` including the inertia (see the
    /// repository's errata). The same numbers as the plant's `Params::consistent()`, in f32.
    pub fn consistent() -> Self {
        let eta = 0.9;
        let k = 7.5e-7;
        let c = 1e-5;
        Self {
            g: 9.806,
            m: 0.65,
            b: 3.13e-5,
            k,
            l: 0.232,
            c,
            n: eta * (k + c / RPM_3000),
            r: 1.0,
            eta,
            cm: 0.08,
            ce: 0.0415,
            jm: 4e-4,
            jr: 6e-3,
            ra: 0.036,
            ir: 6e-5,
            drag: [1e-6, 1e-6, 1e-4],
            inertia: [0.015, 0.015, 0.026],
            w_max: RPM_3000,
            we_max: RPM_3000,
            u_dead: 0.2,
            u_max: 14.0,
        }
    }

    /// Motor-side inertia `J_r r^2 + J_m eta` of (20), kg m^2.
    #[inline]
    pub fn motor_inertia(&self) -> f32 {
        self.jr * self.r * self.r + self.jm * self.eta
    }

    /// `G_5 = C_m / (R_a (J_r r^2 + J_m eta))` of (17), with the inertia (errata), rad/s^2/V.
    #[inline]
    pub fn g5(&self) -> f32 {
        self.cm / (self.ra * self.motor_inertia())
    }

    /// Maximum thrust `4 b (w^m)^2` of (30), N.
    #[inline]
    pub fn thrust_max(&self) -> f32 {
        4.0 * self.b * self.w_max * self.w_max
    }

    /// Upper level of the propeller torque `u_4`, `n r (w_e^m)^2 / eta` of (31), N m.
    #[inline]
    pub fn u4_max(&self) -> f32 {
        self.n * self.r * self.we_max * self.we_max / self.eta
    }

    /// The steady hover operating point.
    pub fn hover(&self) -> Hover {
        let w = bctt_math::sqrt(self.m * self.g / (4.0 * self.b));
        let we = bctt_math::sqrt((self.k * w * w + self.c * w) * self.eta / (self.n * self.r));
        let voltage = self.ce * self.eta * we + self.ra * self.n * self.r * we * we / self.cm;
        Hover {
            w,
            we,
            voltage,
            nominal_voltage: voltage + self.u_dead,
        }
    }

    /// The applied voltage that holds a motor steady at `we` against the nominal load:
    /// `-f_5(w_e) / G_5 = C_e eta w_e + (R_a n r / C_m) w_e^2`, V.
    #[inline]
    pub fn steady_voltage(&self, we: f32) -> f32 {
        self.ce * self.eta * we + self.ra * self.n * self.r * we * we / self.cm
    }

    /// The motor speed that holds a propeller steady at `w`: `u_4(w_e) = k w^2 + c w`, rad/s.
    #[inline]
    pub fn motor_speed_for_prop(&self, w: f32) -> f32 {
        let load = (self.k * w * w + self.c * w).fmax(0.0);
        bctt_math::sqrt(load * self.eta / (self.n * self.r))
    }
}

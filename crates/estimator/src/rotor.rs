//! Propeller speeds from the motor speeds, through the propeller's dynamics (14)-(16):
//! `I_r w' = n r w_e |w_e| / eta - (k w |w| + c w)`, the shaft torque of the motor against the
//! propeller's drag. Propeller speed is not measured on a real vehicle; its time constant
//! `I_r / (2 k w + c)` (about 0.17 s at hover with the consistent parameters) is long against a
//! control period, so explicit Euler at the control rate is stable by a wide margin
//! (`dt / tau` about 0.006 at 1 kHz).

use bctt_math::MinMax;

/// The rotor constants the estimate needs (from the vehicle's nominal model).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RotorModel {
    /// Gear ratio `n`.
    pub n: f32,
    /// Load-torque coefficient `r` of (16), N m s^2.
    pub r: f32,
    /// Transmission efficiency `eta`.
    pub eta: f32,
    /// Drag factor `k`, N m s^2.
    pub k: f32,
    /// Viscous friction `c`, N m s.
    pub c: f32,
    /// Propeller inertia `I_r`, kg m^2.
    pub ir: f32,
}

impl RotorModel {
    /// The shaft torque at motor speed `we` (rad/s), N m.
    fn torque(&self, we: f32) -> f32 {
        self.n * self.r / self.eta * we * we.abs()
    }

    /// The propeller speed that the motor speed `we` holds in steady state, rad/s: the
    /// non-negative root of `k w^2 + c w = torque(we)`.
    pub fn steady(&self, we: f32) -> f32 {
        let t = self.torque(we).fmax(0.0);
        2.0 * t / (self.c + bctt_math::sqrt(self.c * self.c + 4.0 * self.k * t))
    }

    /// One explicit Euler step of `dt_s` from propeller speed `w` at motor speed `we`.
    pub fn step(&self, w: f32, we: f32, dt_s: f32) -> f32 {
        let drag = self.k * w * w.abs() + self.c * w;
        w + dt_s * (self.torque(we) - drag) / self.ir
    }

    /// [`RotorModel::step`] for each of the four propellers `prop` at its motor's speed.
    pub fn step_all(&self, prop: &mut [f32; 4], motor: [f32; 4], dt_s: f32) {
        for (w, we) in prop.iter_mut().zip(motor) {
            *w = self.step(*w, we, dt_s);
        }
    }
}

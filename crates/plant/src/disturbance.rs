//! Lumped unknowns `d_1 .. d_5` of (4), (8), (11), (14), (17).

use crate::State;
use nalgebra::{Vector3, Vector4};

/// Amplitude of d1 (Section VI), m/s^2.
pub const D1_AMPLITUDE: f64 = 5.0;
/// Amplitude of d2 and d3 (Section VI): `5 sin x cos x`, rad/s and rad/s^2.
pub const D23_AMPLITUDE: f64 = 5.0;
/// Amplitude of d4 (Section VI): `100 sin^2 x cos x`, rad/s^2.
pub const D4_AMPLITUDE: f64 = 100.0;
/// Amplitude of d5 (Section VI): `100 cos(0.01 x)`, rad/s^2.
pub const D5_AMPLITUDE: f64 = 100.0;
/// Frequency of d5's cosine, per rad/s.
pub const D5_FREQUENCY: f64 = 0.01;

/// The values of the five disturbances at one instant.
///
/// Units are those of the derivative each enters: d1 m/s^2 in (4), d2 rad/s in (8), d3 rad/s^2
/// in (11), d4 rad/s^2 in (14), d5 rad/s^2 in (17).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DisturbanceValue {
    /// Added to the acceleration, (4).
    pub d1: Vector3<f64>,
    /// Added to the Euler-angle rates, (8).
    pub d2: Vector3<f64>,
    /// Added to the body angular acceleration, (11).
    pub d3: Vector3<f64>,
    /// Added to the propeller acceleration, (14).
    pub d4: Vector4<f64>,
    /// Added to the motor acceleration, (17).
    pub d5: Vector4<f64>,
}

/// A disturbance model: the lumped unknowns as a function of time and state.
pub trait Disturbance {
    /// The disturbances at time `t_s` (s) and state `x`.
    fn eval(&self, t_s: f64, x: &State) -> DisturbanceValue;

    /// `d_1` alone (m/s^2), what an accelerometer feels of the disturbances
    /// ([`crate::Plant::specific_force`]): `eval(t_s, x).d1`, bit for bit. Models whose other
    /// terms cost override it.
    #[inline]
    fn d1(&self, t_s: f64, x: &State) -> Vector3<f64> {
        self.eval(t_s, x).d1
    }
}

/// No disturbance at all.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NoDisturbance;

impl Disturbance for NoDisturbance {
    #[inline]
    fn eval(&self, _t_s: f64, _x: &State) -> DisturbanceValue {
        DisturbanceValue::default()
    }
}

/// The disturbances of Section VI, each with its own scale (0 = off, 1 = the paper) and an
/// optional phase (0 = the paper) added to every sinusoid's argument:
///
/// - `d1 = 5 [sin(0.01 s + f1), cos(0.02 s + f1), sin(0.05 s + f1) cos(0.03 s + f1)]` with
///   `s = chi_11 . chi_12`;
/// - `d2 = 5 sin(chi_2 + f2) cos(chi_2 + f2)`, `d3 = 5 sin(chi_3 + f3) cos(chi_3 + f3)`
///   (elementwise);
/// - `d4 = 100 sin^2(chi_4 + f4) cos(chi_4 + f4)`; `d5 = 100 cos(0.01 chi_5 + f5)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperDisturbances {
    /// Scales of d1..d5.
    pub scale: [f64; 5],
    /// Phases `f1..f5`, rad.
    pub phase: [f64; 5],
}

impl PaperDisturbances {
    /// Every disturbance at the size of Section VI.
    pub const FULL: Self = Self::scaled([1.0; 5]);
    /// Every disturbance off.
    pub const OFF: Self = Self::scaled([0.0; 5]);

    /// The Section VI disturbances at the given scales, phases zero.
    pub const fn scaled(scale: [f64; 5]) -> Self {
        Self {
            scale,
            phase: [0.0; 5],
        }
    }
}

impl Default for PaperDisturbances {
    fn default() -> Self {
        Self::FULL
    }
}

impl Disturbance for PaperDisturbances {
    fn eval(&self, t_s: f64, x: &State) -> DisturbanceValue {
        let [_, k2, k3, k4, k5] = self.scale;
        let [_, f2, f3, f4, f5] = self.phase;
        let mut d = DisturbanceValue {
            d1: self.d1(t_s, x),
            ..DisturbanceValue::default()
        };
        // 5 sin x cos x = 2.5 sin 2x: one transcendental instead of two.
        if k2 != 0.0 {
            let a = 0.5 * k2 * D23_AMPLITUDE;
            d.d2 = x.euler.map(|v| a * libm::sin(2.0 * (v + f2)));
        }
        if k3 != 0.0 {
            let a = 0.5 * k3 * D23_AMPLITUDE;
            d.d3 = x.rates.map(|v| a * libm::sin(2.0 * (v + f3)));
        }
        if k4 != 0.0 {
            let a = k4 * D4_AMPLITUDE;
            d.d4 = x.prop.map(|v| {
                let (s, c) = libm::sincos(v + f4);
                a * s * s * c
            });
        }
        if k5 != 0.0 {
            let a = k5 * D5_AMPLITUDE;
            d.d5 = x.motor.map(|v| a * libm::cos(D5_FREQUENCY * v + f5));
        }
        d
    }

    #[inline]
    fn d1(&self, _t_s: f64, x: &State) -> Vector3<f64> {
        let (k1, f1) = (self.scale[0], self.phase[0]);
        if k1 == 0.0 {
            return Vector3::zeros();
        }
        let s = x.position.dot(&x.velocity);
        let a = k1 * D1_AMPLITUDE;
        Vector3::new(
            a * libm::sin(0.01 * s + f1),
            a * libm::cos(0.02 * s + f1),
            a * libm::sin(0.05 * s + f1) * libm::cos(0.03 * s + f1),
        )
    }
}

//! Position, velocity and the accelerometer's bias: a Kalman filter per axis on a delayed
//! horizon, the scheme of PX4's EKF2.
//!
//! State per axis `[p, v, b]`: position (m), velocity (m/s) and the bias of the earth-frame
//! acceleration input (m/s^2). With the input `a` (the rotated specific force minus gravity):
//! `p+ = p + v dt + (a - b) dt^2 / 2`, `v+ = v + (a - b) dt`, `b+ = b`. Process noise: the
//! input's white noise `sigma_a` (m/s^2 per sample) and a random walk of the bias,
//! `sigma_b` (m/s^2 per square-root second; a body-axis bias turns in the earth frame as the
//! vehicle yaws). Measurement: a pose fix's position, noise `sigma_p` (m). The three axes
//! share one covariance (same noise, same timing).
//!
//! A fix arrives `delay` ticks after the instant it describes. The filter itself runs at that
//! instant, the *delayed horizon*: every tick it is advanced with the input of `delay` ticks
//! back, kept in a ring of the last `D` inputs, and a fix is fused there. The present is
//! predicted from the horizon through the inputs since ([`Position::now`]).
//!
//! Each fix moves the present estimate by a step, and a step in the velocity the controller
//! feeds back is a step in thrust. The estimate handed out is therefore the present one minus
//! the last step, which decays linearly to nothing over `spread` ticks: the same correction,
//! spread out, as EKF2's output predictor does with its time constant.

use nalgebra::{Matrix3, Vector3};

type V3 = Vector3<f32>;

/// The filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Position<const D: usize> {
    /// Inputs of the last `D` ticks, the newest at `head`.
    inputs: [V3; D],
    head: usize,
    /// At the delayed horizon: position, velocity, bias and the shared covariance
    /// (upper triangle, `[pp, pv, pb, vv, vb, bb]`).
    p: V3,
    v: V3,
    b: V3,
    cov: [f32; 6],
    /// The present: position and velocity.
    now_p: V3,
    now_v: V3,
    /// The last fix's step of the present estimate, still to be spread, and the ticks left.
    step_p: V3,
    step_v: V3,
    left: u16,
}

/// The model's constants, kept in the estimator's configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Model {
    pub dt: f32,
    pub delay: usize,
    pub spread: u16,
    /// Per-tick process noise: input variance and bias random-walk variance.
    pub qa: f32,
    pub qb: f32,
}

fn sym(c: &[f32; 6]) -> Matrix3<f32> {
    Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5])
}

fn upper(m: &Matrix3<f32>) -> [f32; 6] {
    let h = |i: usize, j: usize| 0.5 * (m[(i, j)] + m[(j, i)]);
    [m[(0, 0)], h(0, 1), h(0, 2), m[(1, 1)], h(1, 2), m[(2, 2)]]
}

impl<const D: usize> Position<D> {
    /// At `p` (m) moving at `v` (m/s), with a position uncertainty of `sigma0` (m, and m/s
    /// for the velocity) and a bias uncertainty of `bias0` (m/s^2).
    pub fn new(p: V3, v: V3, sigma0: f32, bias0: f32) -> Self {
        let s2 = sigma0 * sigma0;
        Self {
            inputs: [V3::zeros(); D],
            head: 0,
            p,
            v,
            b: V3::zeros(),
            cov: [s2, 0.0, 0.0, s2, 0.0, bias0 * bias0],
            now_p: p,
            now_v: v,
            step_p: V3::zeros(),
            step_v: V3::zeros(),
            left: 0,
        }
    }

    /// Position and velocity handed out now (the present, with the last step spread).
    pub fn output(&self, m: &Model) -> (V3, V3) {
        let w = f32::from(self.left) / f32::from(m.spread.max(1));
        (self.now_p - self.step_p * w, self.now_v - self.step_v * w)
    }

    /// The bias estimate, earth frame, m/s^2.
    pub fn bias(&self) -> V3 {
        self.b
    }

    fn advance(p: &mut V3, v: &mut V3, a: V3, dt: f32) {
        *p += *v * dt + a * (0.5 * dt * dt);
        *v += a * dt;
    }

    /// One tick with the earth-frame acceleration `a` (m/s^2) measured at its start: the
    /// present becomes this tick's instant (through the previous tick's input), the horizon
    /// the instant `delay` ticks back, and `a` is kept for the next tick.
    pub fn propagate(&mut self, a: V3, m: &Model) {
        let dt = m.dt;
        let last = self.inputs[self.head];
        Self::advance(&mut self.now_p, &mut self.now_v, last - self.b, dt);
        let old = self.inputs[(self.head + D - m.delay) % D];
        Self::advance(&mut self.p, &mut self.v, old - self.b, dt);
        self.head = (self.head + 1) % D;
        self.inputs[self.head] = a;
        let h = 0.5 * dt * dt;
        let f = Matrix3::new(1.0, dt, -h, 0.0, 1.0, -dt, 0.0, 0.0, 1.0);
        let q = Matrix3::new(
            h * h * m.qa,
            h * dt * m.qa,
            0.0,
            h * dt * m.qa,
            dt * dt * m.qa,
            0.0,
            0.0,
            0.0,
            m.qb,
        );
        self.cov = upper(&(f * sym(&self.cov) * f.transpose() + q));
        self.left = self.left.saturating_sub(1);
    }

    /// Fuse a position `z` (m) measured `m.delay` ticks back, noise `sigma_p` (m); predict the
    /// present again and start spreading the step it makes.
    pub fn correct(&mut self, z: &V3, sigma_p: f32, m: &Model) {
        let c = sym(&self.cov);
        let k = c.column(0) / (c[(0, 0)] + sigma_p * sigma_p);
        let innov = z - self.p;
        self.p += innov * k[0];
        self.v += innov * k[1];
        self.b += innov * k[2];
        // P <- (I - K H) P with H = [1 0 0]: subtract K times P's first row.
        let kh = k * c.row(0);
        self.cov = upper(&(c - kh));
        let (before_p, before_v) = self.output(m);
        let (mut p, mut v) = (self.p, self.v);
        for j in (1..=m.delay).rev() {
            let a = self.inputs[(self.head + D - j) % D];
            Self::advance(&mut p, &mut v, a - self.b, m.dt);
        }
        self.now_p = p;
        self.now_v = v;
        self.step_p = p - before_p;
        self.step_v = v - before_v;
        self.left = m.spread;
    }
}

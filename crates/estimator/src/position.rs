//! Position, velocity, the accelerometer's bias and the attitude's tilt error: a Kalman filter
//! per axis on a delayed horizon, the scheme of PX4's EKF2.
//!
//! State per horizontal axis `[p, v, b, c]`: position (m), velocity (m/s), the bias of the
//! earth-frame acceleration input (m/s^2), and `c`, the error the attitude estimate's tilt
//! makes in that input (m/s^2). The vertical axis has `[p, v, b]` (a tilt error of a few
//! milliradians moves the vertical input by its square). With the input `a` (the specific
//! force rotated by the attitude estimate, minus gravity): `p+ = p + v dt + (a - b - c)
//! dt^2 / 2`, `v+ = v + (a - b - c) dt`, `b+ = b`, `c+ = c`. Process noise: the input's white
//! noise `sigma_a` (m/s^2 per sample), a random walk of the bias, `sigma_b` (m/s^2 per
//! square-root second; a body-axis bias turns in the earth frame as the vehicle yaws), and a
//! random walk of `c`, the gyro's noise turning the attitude. Measurements: a pose fix's
//! position, noise `sigma_p` (m), and the attitude filter's innovation at the same fix, which
//! measures `c` directly (the pose's attitude noise times the specific force).
//!
//! Why the tilt is a state: a tilt error `delta` of the attitude estimate is also an error of
//! the force the controller points, so the vehicle accelerates by `|f| delta` where the input
//! says it does not. The pose's attitude alone knows `delta` to its own noise at every
//! frequency (the attitude filter follows it below its gain); the position fixes know the
//! acceleration better below about 0.35 Hz (position noise differentiated twice), and there
//! the pose's attitude noise was the largest cause of a hovering vehicle's wander. Both are
//! fused here, and the estimate's attitude is the attitude filter's turned by the `c` found.
//! A constant `c` and a constant `b` look alike to the position fixes; the attitude's own
//! measurement of `c` tells them apart.
//!
//! A fix arrives `delay` ticks after the instant it describes. The filter itself runs at that
//! instant, the *delayed horizon*: every tick it is advanced with the input of `delay` ticks
//! back, kept in a ring of the last `D` inputs, and a fix is fused there. The present is
//! predicted from the horizon through the inputs since ([`Position::now`]).
//!
//! Each fix moves the present estimate by a step, and a step in the velocity the controller
//! feeds back is a step in thrust. The estimate handed out is therefore the present one minus
//! the last step, which decays linearly to nothing over `spread` ticks: the same correction,
//! spread out, as EKF2's output predictor does with its time constant. The tilt term's step
//! is spread with the attitude filter's.

use bctt_math::MinMax;
#[cfg(test)]
use nalgebra::SMatrix;
use nalgebra::{Matrix3, Matrix4, Vector2, Vector3, Vector4};

type V3 = Vector3<f32>;
type V2 = Vector2<f32>;

/// The filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Position<const D: usize> {
    /// Inputs of the last `D` ticks, the newest at `head`.
    inputs: [V3; D],
    head: usize,
    /// At the delayed horizon: position, velocity, bias, the tilt term (its z is 0), the
    /// covariance the two horizontal axes share (upper triangle of `[p, v, b, c]`) and the
    /// vertical axis's (upper triangle of `[p, v, b]`).
    p: V3,
    v: V3,
    b: V3,
    c: V3,
    cov_h: [f32; 10],
    cov_v: [f32; 6],
    /// The present: position and velocity.
    now_p: V3,
    now_v: V3,
    /// The last fix's step of the present estimate and of the tilt term, still to be spread,
    /// and the ticks left.
    step_p: V3,
    step_v: V3,
    step_c: V3,
    left: u16,
}

/// The model's constants, kept in the estimator's configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Model {
    pub dt: f32,
    pub delay: usize,
    pub spread: u16,
    /// Per-tick process noise: input variance, bias random-walk variance and tilt-term
    /// random-walk variance.
    pub qa: f32,
    pub qb: f32,
    pub qc: f32,
}

/// The attitude filter's view of one fix, for the tilt term (earth frame, m/s^2; x, y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Tilt {
    /// What the fix's attitude says `c` is.
    pub measured: V2,
    /// Its noise, m/s^2.
    pub sigma: f32,
    /// How much the attitude filter turned its estimate at this fix, as a change of `c`.
    pub shift: V2,
}

fn sym3(c: &[f32; 6]) -> Matrix3<f32> {
    Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5])
}

fn upper3(m: &Matrix3<f32>) -> [f32; 6] {
    let h = |i: usize, j: usize| 0.5 * (m[(i, j)] + m[(j, i)]);
    [m[(0, 0)], h(0, 1), h(0, 2), m[(1, 1)], h(1, 2), m[(2, 2)]]
}

fn sym4(c: &[f32; 10]) -> Matrix4<f32> {
    #[rustfmt::skip]
    let m = Matrix4::new(
        c[0], c[1], c[2], c[3],
        c[1], c[4], c[5], c[6],
        c[2], c[5], c[7], c[8],
        c[3], c[6], c[8], c[9],
    );
    m
}

fn upper4(m: &Matrix4<f32>) -> [f32; 10] {
    let h = |i: usize, j: usize| 0.5 * (m[(i, j)] + m[(j, i)]);
    [
        m[(0, 0)],
        h(0, 1),
        h(0, 2),
        h(0, 3),
        m[(1, 1)],
        h(1, 2),
        h(1, 3),
        m[(2, 2)],
        h(2, 3),
        m[(3, 3)],
    ]
}

/// The input's noise `(pp, pv, vv)` on position and velocity, and the bias's walk `qb`, added
/// to a predicted covariance whose first three states are `[p, v, b]`.
#[cfg(test)]
fn add_noise<const N: usize>(p: &mut SMatrix<f32, N, N>, (pp, pv, vv): (f32, f32, f32), qb: f32) {
    p[(0, 0)] += pp;
    p[(0, 1)] += pv;
    p[(1, 0)] += pv;
    p[(1, 1)] += vv;
    p[(2, 2)] += qb;
}

/// `F P F^T + Q` of the horizontal filter (position, velocity, bias, tilt term) on the upper
/// triangle `c` of `P`, for `F = [[1, dt, -h, -h], [0, 1, -dt, -dt], [0, 0, 1, 0], [0, 0, 0, 1]]`
/// (`h = dt^2 / 2`): the product's non-zero terms only, a quarter of the dense product's
/// operations, and symmetric by construction.
fn propagate4(
    c: &[f32; 10],
    dt: f32,
    h: f32,
    (qpp, qpv, qvv): (f32, f32, f32),
    qb: f32,
    qc: f32,
) -> [f32; 10] {
    let [p00, p01, p02, p03, p11, p12, p13, p22, p23, p33] = *c;
    // A = F P, the rows that F changes.
    let a00 = p00 + dt * p01 - h * p02 - h * p03;
    let a01 = p01 + dt * p11 - h * p12 - h * p13;
    let a02 = p02 + dt * p12 - h * p22 - h * p23;
    let a03 = p03 + dt * p13 - h * p23 - h * p33;
    let a11 = p11 - dt * p12 - dt * p13;
    let a12 = p12 - dt * p22 - dt * p23;
    let a13 = p13 - dt * p23 - dt * p33;
    [
        a00 + dt * a01 - h * a02 - h * a03 + qpp,
        a01 - dt * a02 - dt * a03 + qpv,
        a02,
        a03,
        a11 - dt * a12 - dt * a13 + qvv,
        a12,
        a13,
        p22 + qb,
        p23,
        p33 + qc,
    ]
}

/// `F P F^T + Q` of the vertical filter (position, velocity, bias) on the upper triangle `c`,
/// for `F = [[1, dt, -h], [0, 1, -dt], [0, 0, 1]]`, as [`propagate4`].
fn propagate3(
    c: &[f32; 6],
    dt: f32,
    h: f32,
    (qpp, qpv, qvv): (f32, f32, f32),
    qb: f32,
) -> [f32; 6] {
    let [p00, p01, p02, p11, p12, p22] = *c;
    let a00 = p00 + dt * p01 - h * p02;
    let a01 = p01 + dt * p11 - h * p12;
    let a02 = p02 + dt * p12 - h * p22;
    let a11 = p11 - dt * p12;
    let a12 = p12 - dt * p22;
    [
        a00 + dt * a01 - h * a02 + qpp,
        a01 - dt * a02 + qpv,
        a02,
        a11 - dt * a12 + qvv,
        a12,
        p22 + qb,
    ]
}

impl<const D: usize> Position<D> {
    /// At `p` (m) moving at `v` (m/s), with a position uncertainty of `sigma0` (m, and m/s
    /// for the velocity), a bias uncertainty of `bias0` (m/s^2) and a tilt-term uncertainty
    /// of `tilt0` (m/s^2).
    pub fn new(p: V3, v: V3, sigma0: f32, bias0: f32, tilt0: f32) -> Self {
        let s2 = sigma0 * sigma0;
        let b2 = bias0 * bias0;
        Self {
            inputs: [V3::zeros(); D],
            head: 0,
            p,
            v,
            b: V3::zeros(),
            c: V3::zeros(),
            cov_h: [s2, 0.0, 0.0, 0.0, s2, 0.0, 0.0, b2, 0.0, tilt0 * tilt0],
            cov_v: [s2, 0.0, 0.0, s2, 0.0, b2],
            now_p: p,
            now_v: v,
            step_p: V3::zeros(),
            step_v: V3::zeros(),
            step_c: V3::zeros(),
            left: 0,
        }
    }

    fn spread_left(&self, m: &Model) -> f32 {
        f32::from(self.left) / f32::from(m.spread.max(1))
    }

    /// Position and velocity handed out now (the present, with the last step spread).
    pub fn output(&self, m: &Model) -> (V3, V3) {
        let w = self.spread_left(m);
        (self.now_p - self.step_p * w, self.now_v - self.step_v * w)
    }

    /// The tilt term handed out now, earth frame, m/s^2 (its last step spread as the
    /// attitude filter spreads its own).
    pub fn tilt(&self, m: &Model) -> V3 {
        self.c - self.step_c * self.spread_left(m)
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
        let error = self.b + self.c;
        let last = self.inputs[self.head];
        Self::advance(&mut self.now_p, &mut self.now_v, last - error, dt);
        let old = self.inputs[(self.head + D - m.delay) % D];
        Self::advance(&mut self.p, &mut self.v, old - error, dt);
        self.head = (self.head + 1) % D;
        self.inputs[self.head] = a;
        let h = 0.5 * dt * dt;
        let (qpp, qpv, qvv) = (h * h * m.qa, h * dt * m.qa, dt * dt * m.qa);
        self.cov_h = propagate4(&self.cov_h, dt, h, (qpp, qpv, qvv), m.qb, m.qc);
        self.cov_v = propagate3(&self.cov_v, dt, h, (qpp, qpv, qvv), m.qb);
        self.left = self.left.saturating_sub(1);
    }

    /// Add the gain `k` (of `[p, v, b, c]`) times each horizontal axis's innovation, and
    /// `shift` to its tilt term.
    fn gain_h(&mut self, k: &Vector4<f32>, innov: V2, shift: V2) {
        for i in 0..2 {
            self.p[i] += innov[i] * k[0];
            self.v[i] += innov[i] * k[1];
            self.b[i] += innov[i] * k[2];
            self.c[i] += innov[i] * k[3] + shift[i];
        }
    }

    /// Fuse a position `z` (m) measured `m.delay` ticks back, noise `sigma_p` (m), and the
    /// attitude filter's `tilt` at the same fix; predict the present again and start
    /// spreading the step it makes.
    pub fn correct(&mut self, z: &V3, sigma_p: f32, tilt: &Tilt, m: &Model) {
        let (before_p, before_v) = self.output(m);
        let before_c = self.tilt(m);
        let r = sigma_p * sigma_p;
        // The horizontal axes: the position (H = [1 0 0 0]), then the tilt term
        // (H = [0 0 0 1]); P <- (I - K H) P subtracts K times the row H picks.
        let mut c4 = sym4(&self.cov_h);
        let k = c4.column(0) / (c4[(0, 0)] + r);
        let innov = V2::new(z[0] - self.p[0], z[1] - self.p[1]);
        self.gain_h(&k, innov, V2::zeros());
        c4 -= k * c4.row(0);
        // In free fall the tilt moves no force: `sigma` is zero, and so may the variance be
        // (no process noise configured); the floor keeps the gain finite (it is then zero).
        let k = c4.column(3) / (c4[(3, 3)] + tilt.sigma * tilt.sigma).fmax(f32::MIN_POSITIVE);
        self.gain_h(&k, tilt.measured - self.c.xy(), tilt.shift);
        c4 -= k * c4.row(3);
        self.cov_h = upper4(&c4);
        // The vertical axis: the position.
        let c3 = sym3(&self.cov_v);
        let k = c3.column(0) / (c3[(0, 0)] + r);
        let innov = z[2] - self.p[2];
        self.p[2] += innov * k[0];
        self.v[2] += innov * k[1];
        self.b[2] += innov * k[2];
        self.cov_v = upper3(&(c3 - k * c3.row(0)));
        let (mut p, mut v) = (self.p, self.v);
        let error = self.b + self.c;
        for j in (1..=m.delay).rev() {
            let a = self.inputs[(self.head + D - j) % D];
            Self::advance(&mut p, &mut v, a - error, m.dt);
        }
        self.now_p = p;
        self.now_v = v;
        self.step_p = p - before_p;
        self.step_v = v - before_v;
        self.step_c = self.c - before_c;
        self.left = m.spread;
    }
}

#[cfg(test)]
mod propagation {
    use super::*;

    /// The structured products against the dense `F P F^T + Q` they replace, on covariances
    /// of every scale the filter holds (f32 round-off of a few ulp of the largest term).
    #[test]
    fn the_structured_products_are_the_dense_ones() {
        let (dt, h) = (1e-3f32, 0.5e-6f32);
        let q = (1e-13f32, 2e-10f32, 3e-7f32);
        for scale in [1e-6f32, 1e-3, 1.0, 10.0] {
            let c4 =
                [4.0, 0.3, -0.2, 0.1, 3.0, 0.25, -0.15, 2.0, 0.05, 1.5].map(|v: f32| v * scale);
            #[rustfmt::skip]
            let f4 = Matrix4::new(
                1.0, dt, -h, -h,
                0.0, 1.0, -dt, -dt,
                0.0, 0.0, 1.0, 0.0,
                0.0, 0.0, 0.0, 1.0,
            );
            let mut dense = f4 * sym4(&c4) * f4.transpose();
            add_noise(&mut dense, q, 4e-9);
            dense[(3, 3)] += 5e-9;
            let want = upper4(&dense);
            let got = propagate4(&c4, dt, h, q, 4e-9, 5e-9);
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).abs() <= 4.0 * f32::EPSILON * 4.0 * scale,
                    "{got:?} {want:?}"
                );
            }
            let c3 = [4.0, 0.3, -0.2, 3.0, 0.25, 2.0].map(|v: f32| v * scale);
            let f3 = Matrix3::new(1.0, dt, -h, 0.0, 1.0, -dt, 0.0, 0.0, 1.0);
            let mut dense = f3 * sym3(&c3) * f3.transpose();
            add_noise(&mut dense, q, 4e-9);
            let want = upper3(&dense);
            let got = propagate3(&c3, dt, h, q, 4e-9);
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).abs() <= 4.0 * f32::EPSILON * 4.0 * scale,
                    "{got:?} {want:?}"
                );
            }
        }
    }
}

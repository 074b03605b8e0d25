//! Position and velocity: a Kalman filter per axis with the earth-frame acceleration as input
//! and a delayed position fix as measurement. State `[p, v]`, `p+ = p + v dt + a dt^2 / 2`,
//! `v+ = v + a dt`; process noise from the acceleration's white noise `sigma_a` (m/s^2 per
//! sample), measurement noise `sigma_p` (m). The three axes share one covariance (same noise,
//! same timing). A fix taken `ago` ticks back is fused into the state of that time, kept in a
//! ring of the last `D` ticks with its input, and the filter is run forward again to the present.

use nalgebra::{Matrix2, Vector2, Vector3};

type V3 = Vector3<f32>;

/// One tick of the horizon: the state after the tick, the input that produced it, and the
/// covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Slot {
    p: V3,
    v: V3,
    a: V3,
    cov: [f32; 3],
}

/// The filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Position<const D: usize> {
    ring: [Slot; D],
    head: usize,
    /// `F`, and the process noise `Q` per tick.
    f: Matrix2<f32>,
    q: Matrix2<f32>,
    dt: f32,
}

fn to_m(c: &[f32; 3]) -> Matrix2<f32> {
    Matrix2::new(c[0], c[1], c[1], c[2])
}

fn from_m(m: &Matrix2<f32>) -> [f32; 3] {
    [m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]]
}

impl<const D: usize> Position<D> {
    /// At `p` (m) at rest, with a position uncertainty of `sigma0` m and ticks of `dt` s.
    pub fn new(p: V3, sigma0: f32, sigma_a: f32, dt: f32) -> Self {
        let s = Slot {
            p,
            v: V3::zeros(),
            a: V3::zeros(),
            cov: [sigma0 * sigma0, 0.0, sigma0 * sigma0],
        };
        let (dt2, dt3, dt4) = (dt * dt, dt * dt * dt, dt * dt * dt * dt);
        let var = sigma_a * sigma_a;
        Self {
            ring: [s; D],
            head: 0,
            f: Matrix2::new(1.0, dt, 0.0, 1.0),
            q: Matrix2::new(dt4 / 4.0, dt3 / 2.0, dt3 / 2.0, dt2) * var,
            dt,
        }
    }

    /// Position and velocity now.
    pub fn now(&self) -> (V3, V3) {
        let s = &self.ring[self.head];
        (s.p, s.v)
    }

    fn advance(&self, s: &Slot, a: V3) -> Slot {
        let dt = self.dt;
        let cov = self.f * to_m(&s.cov) * self.f.transpose() + self.q;
        Slot {
            p: s.p + s.v * dt + a * (0.5 * dt * dt),
            v: s.v + a * dt,
            a,
            cov: from_m(&cov),
        }
    }

    /// One tick with the earth-frame acceleration `a` (m/s^2).
    pub fn propagate(&mut self, a: V3) {
        let next = self.advance(&self.ring[self.head], a);
        self.head = (self.head + 1) % D;
        self.ring[self.head] = next;
    }

    /// Fuse a position `z` (m) measured `ago` ticks back (`ago < D`) with noise `sigma_p` (m).
    pub fn correct(&mut self, z: &V3, ago: usize, sigma_p: f32) {
        let ago = ago.min(D - 1);
        let at = (self.head + D - ago) % D;
        let s = &mut self.ring[at];
        let c = to_m(&s.cov);
        let k = Vector2::new(c[(0, 0)], c[(1, 0)]) / (c[(0, 0)] + sigma_p * sigma_p);
        let innov = z - s.p;
        s.p += innov * k[0];
        s.v += innov * k[1];
        let ikh = Matrix2::new(1.0 - k[0], 0.0, -k[1], 1.0);
        s.cov = from_m(&(ikh * c));
        // Forward again to the present with the inputs kept.
        for j in 1..=ago {
            let (i, prev) = ((at + j) % D, (at + j + D - 1) % D);
            let a = self.ring[i].a;
            self.ring[i] = self.advance(&self.ring[prev], a);
        }
    }
}

//! Reference trajectories (Assumption 2: bounded, with bounded derivatives).

use crate::io::Reference;

/// A source of reference samples.
pub trait Trajectory {
    /// The reference at time `t_s`, s.
    fn sample(&self, t_s: f32) -> Reference;
}

/// The Section VI trajectory, with analytic derivatives:
/// `x_d = -2 sin(0.1 t)`, `y_d = cos(0.3 t)`, `z_d = 2 sin(0.2 t) + 3`,
/// `psi_d = (pi/2) sin(0.2 t)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PaperTrajectory;

impl Trajectory for PaperTrajectory {
    fn sample(&self, t: f32) -> Reference {
        let (s1, c1) = bctt_math::sincos(0.1 * t);
        let (s3, c3) = bctt_math::sincos(0.3 * t);
        let (s2, c2) = bctt_math::sincos(0.2 * t);
        let half_pi = core::f32::consts::FRAC_PI_2;
        Reference {
            position: [-2.0 * s1, c3, 2.0 * s2 + 3.0],
            velocity: [-0.2 * c1, -0.3 * s3, 0.4 * c2],
            acceleration: [0.02 * s1, -0.09 * c3, -0.08 * s2],
            jerk: [0.002 * c1, 0.027 * s3, -0.016 * c2],
            yaw: half_pi * s2,
            yaw_rate: half_pi * 0.2 * c2,
        }
    }
}

/// Hold a point at a fixed yaw.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Hover {
    /// Position to hold, m.
    pub position: [f32; 3],
    /// Yaw to hold, rad.
    pub yaw: f32,
}

impl Trajectory for Hover {
    fn sample(&self, _t_s: f32) -> Reference {
        Reference::hover(self.position, self.yaw)
    }
}

impl<T: Trajectory + ?Sized> Trajectory for &T {
    fn sample(&self, t_s: f32) -> Reference {
        (**self).sample(t_s)
    }
}

/// Why a trajectory was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum TrajectoryError {
    /// A NaN or infinite parameter, naming it.
    NonFinite(&'static str),
    /// A parameter that must be positive is not, naming it.
    NonPositive(&'static str),
    /// Waypoint `index` is not later than the one before it.
    NonIncreasingTime {
        /// The waypoint's index.
        index: usize,
    },
    /// More waypoints than the capacity `N`.
    TooManyWaypoints {
        /// The capacity.
        capacity: usize,
    },
    /// Fewer than two waypoints.
    TooFewWaypoints,
}

impl core::fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite(p) => write!(f, "`{p}` is not finite"),
            Self::NonPositive(p) => write!(f, "`{p}` must be positive"),
            Self::NonIncreasingTime { index } => {
                write!(f, "waypoint {index} is not later than the one before it")
            }
            Self::TooManyWaypoints { capacity } => {
                write!(f, "more than {capacity} waypoints")
            }
            Self::TooFewWaypoints => write!(f, "at least two waypoints are needed"),
        }
    }
}

impl core::error::Error for TrajectoryError {}

fn finite_all(name: &'static str, v: &[f32]) -> Result<(), TrajectoryError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(TrajectoryError::NonFinite(name))
    }
}

fn positive(name: &'static str, v: f32) -> Result<(), TrajectoryError> {
    finite_all(name, &[v])?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(TrajectoryError::NonPositive(name))
    }
}

/// A position step: hold `from` until `at_s`, then `to`. Velocity and acceleration are zero:
/// the reference jumps, and the BCTTC's setpoint shaper ([`crate::Options::reference_shaping`])
/// turns the jump into a smooth approach, or, without it, the loop meets it whole. A step at
/// `at_s = 0` is no jump: the first reference is `to`, and the vehicle starts away from it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Before the step, m.
    pub from: [f32; 3],
    /// After it, m.
    pub to: [f32; 3],
    /// When, s.
    pub at_s: f32,
    /// Yaw held, rad.
    pub yaw: f32,
}

impl Step {
    /// A step, checked: every value finite, `at_s` not negative.
    pub fn new(from: [f32; 3], to: [f32; 3], at_s: f32, yaw: f32) -> Result<Self, TrajectoryError> {
        finite_all("from", &from)?;
        finite_all("to", &to)?;
        finite_all("at_s", &[at_s])?;
        finite_all("yaw", &[yaw])?;
        if at_s < 0.0 {
            return Err(TrajectoryError::NonPositive("at_s"));
        }
        Ok(Self {
            from,
            to,
            at_s,
            yaw,
        })
    }
}

impl Trajectory for Step {
    fn sample(&self, t_s: f32) -> Reference {
        let p = if t_s < self.at_s { self.from } else { self.to };
        Reference::hover(p, self.yaw)
    }
}

/// A Lissajous figure: `p_i(t) = c_i + a_i sin(w_i t + phi_i)` on each axis, with its analytic
/// velocity and acceleration; yaw held. The figure-eight is one ([`Lissajous::figure_eight`]),
/// and a circle another ([`Lissajous::circle`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lissajous {
    /// Centre, m.
    pub center: [f32; 3],
    /// Amplitudes, m.
    pub amplitude: [f32; 3],
    /// Angular frequencies, rad/s.
    pub omega: [f32; 3],
    /// Phases, rad.
    pub phase: [f32; 3],
    /// Yaw held, rad.
    pub yaw: f32,
}

impl Lissajous {
    /// A figure, checked: every value finite, amplitudes and frequencies not negative.
    pub fn new(
        center: [f32; 3],
        amplitude: [f32; 3],
        omega: [f32; 3],
        phase: [f32; 3],
        yaw: f32,
    ) -> Result<Self, TrajectoryError> {
        finite_all("center", &center)?;
        finite_all("amplitude", &amplitude)?;
        finite_all("omega", &omega)?;
        finite_all("phase", &phase)?;
        finite_all("yaw", &[yaw])?;
        if amplitude.iter().chain(&omega).any(|v| *v < 0.0) {
            return Err(TrajectoryError::NonPositive("amplitude and omega"));
        }
        Ok(Self {
            center,
            amplitude,
            omega,
            phase,
            yaw,
        })
    }

    /// A horizontal figure-eight `width_m` across (x) and half as deep (y), flown at
    /// `peak_speed` m/s: `x = (w/2) sin(W t)`, `y = (w/4) sin(2 W t)`, whose speed peaks at the
    /// crossing, `|v| = (w/2) W sqrt(2)`, so `W = sqrt(2) v / w`. One lap takes `2 pi / W`.
    pub fn figure_eight(
        center: [f32; 3],
        width_m: f32,
        peak_speed: f32,
    ) -> Result<Self, TrajectoryError> {
        positive("width_m", width_m)?;
        positive("peak_speed", peak_speed)?;
        let w = core::f32::consts::SQRT_2 * peak_speed / width_m;
        Self::new(
            center,
            [0.5 * width_m, 0.25 * width_m, 0.0],
            [w, 2.0 * w, 0.0],
            [0.0; 3],
            0.0,
        )
    }

    /// A horizontal circle of `radius_m` flown at `speed` m/s, starting at `center + [r, 0, 0]`.
    pub fn circle(center: [f32; 3], radius_m: f32, speed: f32) -> Result<Self, TrajectoryError> {
        positive("radius_m", radius_m)?;
        positive("speed", speed)?;
        let w = speed / radius_m;
        let half_pi = core::f32::consts::FRAC_PI_2;
        Self::new(
            center,
            [radius_m, radius_m, 0.0],
            [w, w, 0.0],
            [half_pi, 0.0, 0.0],
            0.0,
        )
    }

    /// The time of one lap of the slowest axis that moves, s (infinite when nothing moves).
    pub fn period_s(&self) -> f32 {
        let w = (0..3)
            .filter(|&i| self.amplitude[i] > 0.0 && self.omega[i] > 0.0)
            .map(|i| self.omega[i])
            .fold(f32::INFINITY, f32::min);
        2.0 * core::f32::consts::PI / w
    }
}

impl Trajectory for Lissajous {
    fn sample(&self, t: f32) -> Reference {
        let mut r = Reference::hover(self.center, self.yaw);
        for i in 0..3 {
            let (a, w) = (self.amplitude[i], self.omega[i]);
            let (s, c) = bctt_math::sincos(w * t + self.phase[i]);
            r.position[i] += a * s;
            r.velocity[i] = a * w * c;
            r.acceleration[i] = -a * w * w * s;
            r.jerk[i] = -a * w * w * w * c;
        }
        r
    }
}

/// A waypoint: where to be, and when.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Waypoint {
    /// Time, s.
    pub t_s: f32,
    /// Position, m.
    pub position: [f32; 3],
    /// Yaw, rad.
    pub yaw: f32,
}

/// Piecewise polynomials through up to `N` waypoints, with continuous position, velocity,
/// acceleration and jerk: between two waypoints each axis (and yaw) is the septic of minimum
/// snap for the boundary values at both ends, with the velocity at an interior waypoint the
/// Catmull-Rom slope `(p_(i+1) - p_(i-1)) / (t_(i+1) - t_(i-1))`, zero velocity at the ends
/// and zero acceleration and jerk at every waypoint. (Minimum snap segment by segment, not the
/// global minimum-snap optimum, which needs a linear solve over all segments.) The jerk is
/// continuous because the attitude the reference asks for turns at a rate set by it (74):
/// a jerk that jumps at a waypoint asks the rate loop for a step of the body rate. Before the
/// first waypoint it holds the first, after the last the last.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoints<const N: usize> {
    points: [Waypoint; N],
    vel: [[f32; 4]; N],
    len: usize,
}

impl<const N: usize> Waypoints<N> {
    /// The polynomials through `points`, checked: two to `N` points, every value finite, times
    /// strictly increasing.
    pub fn new(points: &[Waypoint]) -> Result<Self, TrajectoryError> {
        if points.len() > N {
            return Err(TrajectoryError::TooManyWaypoints { capacity: N });
        }
        if points.len() < 2 {
            return Err(TrajectoryError::TooFewWaypoints);
        }
        for (i, p) in points.iter().enumerate() {
            finite_all("t_s", &[p.t_s])?;
            finite_all("position", &p.position)?;
            finite_all("yaw", &[p.yaw])?;
            if i > 0 && p.t_s <= points[i - 1].t_s {
                return Err(TrajectoryError::NonIncreasingTime { index: i });
            }
        }
        let mut w = Self {
            points: [Waypoint::default(); N],
            vel: [[0.0; 4]; N],
            len: points.len(),
        };
        w.points[..points.len()].copy_from_slice(points);
        for i in 1..points.len() - 1 {
            let (a, b) = (&points[i - 1], &points[i + 1]);
            let dt = b.t_s - a.t_s;
            for k in 0..3 {
                w.vel[i][k] = (b.position[k] - a.position[k]) / dt;
            }
            w.vel[i][3] = (b.yaw - a.yaw) / dt;
        }
        Ok(w)
    }

    /// The waypoints.
    pub fn points(&self) -> &[Waypoint] {
        &self.points[..self.len]
    }
}

/// `c_4 s^4 + c_5 s^5 + c_6 s^6 + c_7 s^7` and its first three derivatives in `s`.
fn quartic_to_septic(c: [f32; 4], s: f32) -> [f32; 4] {
    let [c4, c5, c6, c7] = c;
    let s2 = s * s;
    [
        s2 * s2 * (c4 + s * (c5 + s * (c6 + s * c7))),
        s2 * s * (4.0 * c4 + s * (5.0 * c5 + s * (6.0 * c6 + s * 7.0 * c7))),
        s2 * (12.0 * c4 + s * (20.0 * c5 + s * (30.0 * c6 + s * 42.0 * c7))),
        s * (24.0 * c4 + s * (60.0 * c5 + s * (120.0 * c6 + s * 210.0 * c7))),
    ]
}

/// Position, velocity, acceleration and jerk at `s` in [0, 1] of the septic from
/// `(p0, v0, 0, 0)` to `(p1, v1, 0, 0)` (position, velocity, acceleration, jerk) over a
/// segment of `h` s: the polynomial of minimum snap for those end values.
fn septic(p0: f32, v0: f32, p1: f32, v1: f32, h: f32, s: f32) -> [f32; 4] {
    // Hermite basis with zero end accelerations and jerks, in the normalized time s:
    // p = p0 + (p1 - p0) H(s) + h v0 G0(s) + h v1 G1(s).
    let hp = quartic_to_septic([35.0, -84.0, 70.0, -20.0], s);
    let mut g0 = quartic_to_septic([-20.0, 45.0, -36.0, 10.0], s);
    g0[0] += s;
    g0[1] += 1.0;
    let g1 = quartic_to_septic([-15.0, 39.0, -34.0, 10.0], s);
    // The n-th derivative in s, divided by h^n for the derivative in time.
    let d = |n: usize| (p1 - p0) * hp[n] + h * (v0 * g0[n] + v1 * g1[n]);
    [p0 + d(0), d(1) / h, d(2) / (h * h), d(3) / (h * h * h)]
}

impl<const N: usize> Trajectory for Waypoints<N> {
    fn sample(&self, t: f32) -> Reference {
        let pts = self.points();
        let last = pts.len() - 1;
        if t <= pts[0].t_s || t >= pts[last].t_s {
            let p = if t <= pts[0].t_s { &pts[0] } else { &pts[last] };
            return Reference::hover(p.position, p.yaw);
        }
        let i = pts
            .iter()
            .rposition(|p| p.t_s <= t)
            .unwrap_or(0)
            .min(last - 1);
        let (a, b) = (&pts[i], &pts[i + 1]);
        let h = b.t_s - a.t_s;
        let s = ((t - a.t_s) / h).clamp(0.0, 1.0);
        let mut r = Reference::default();
        for k in 0..3 {
            let [p, v, acc, jerk] = septic(
                a.position[k],
                self.vel[i][k],
                b.position[k],
                self.vel[i + 1][k],
                h,
                s,
            );
            r.position[k] = p;
            r.velocity[k] = v;
            r.acceleration[k] = acc;
            r.jerk[k] = jerk;
        }
        let [yaw, yaw_rate, _, _] = septic(a.yaw, self.vel[i][3], b.yaw, self.vel[i + 1][3], h, s);
        r.yaw = yaw;
        r.yaw_rate = yaw_rate;
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The derivatives against central differences of the position, velocity and
    /// acceleration, at `t`.
    fn derivatives_match(tr: &impl Trajectory, t: f32, tol: f32) {
        let h = 1e-3;
        let (a, b, c) = (tr.sample(t - h), tr.sample(t), tr.sample(t + h));
        for k in 0..3 {
            let v = (c.position[k] - a.position[k]) / (2.0 * h);
            let acc = (c.velocity[k] - a.velocity[k]) / (2.0 * h);
            let jerk = (c.acceleration[k] - a.acceleration[k]) / (2.0 * h);
            assert!(
                (jerk - b.jerk[k]).abs() < 100.0 * tol,
                "j{k} at {t}: {jerk} vs {}",
                b.jerk[k]
            );
            assert!(
                (v - b.velocity[k]).abs() < tol,
                "v{k} at {t}: {v} vs {}",
                b.velocity[k]
            );
            assert!(
                (acc - b.acceleration[k]).abs() < 10.0 * tol,
                "a{k} at {t}: {acc} vs {}",
                b.acceleration[k]
            );
        }
    }

    #[test]
    fn the_figure_eight_peaks_at_its_speed_and_is_as_wide_as_asked() {
        let f = Lissajous::figure_eight([0.0, 0.0, 1.0], 1.0, 1.0).unwrap();
        let n = 10_000;
        let (mut vmax, mut xmax) = (0.0f32, 0.0f32);
        for k in 0..n {
            let r = f.sample(f.period_s() * k as f32 / n as f32);
            vmax = vmax.max(libm::hypotf(r.velocity[0], r.velocity[1]));
            xmax = xmax.max(r.position[0].abs());
        }
        assert!(
            (vmax - 1.0).abs() < 1e-4 && (xmax - 0.5).abs() < 1e-4,
            "{vmax} {xmax}"
        );
        for t in [0.3, 1.7, 2.9] {
            derivatives_match(&f, t, 2e-3);
        }
    }

    #[test]
    fn the_paper_curve_has_the_derivatives_it_reports() {
        for t in [0.0, 7.9, 31.4, 88.0] {
            derivatives_match(&PaperTrajectory, t, 2e-3);
        }
    }

    #[test]
    fn a_circle_keeps_its_radius_and_speed() {
        let c = Lissajous::circle([1.0, 2.0, 3.0], 2.0, 0.5).unwrap();
        for t in [0.0, 1.0, 7.5] {
            let r = c.sample(t);
            let d = libm::hypotf(r.position[0] - 1.0, r.position[1] - 2.0);
            assert!(
                (d - 2.0).abs() < 1e-5
                    && (libm::hypotf(r.velocity[0], r.velocity[1]) - 0.5).abs() < 1e-5
            );
        }
        assert!((c.sample(0.0).position[0] - 3.0).abs() < 1e-6);
    }

    #[test]
    fn waypoints_pass_through_with_continuous_derivatives() {
        let wp = [
            Waypoint {
                t_s: 0.0,
                position: [0.0, 0.0, 1.0],
                yaw: 0.0,
            },
            Waypoint {
                t_s: 2.0,
                position: [1.0, 0.0, 1.5],
                yaw: 0.5,
            },
            Waypoint {
                t_s: 5.0,
                position: [1.0, 1.0, 1.0],
                yaw: 0.0,
            },
            Waypoint {
                t_s: 6.0,
                position: [0.0, 1.0, 1.2],
                yaw: -0.5,
            },
        ];
        let w: Waypoints<8> = Waypoints::new(&wp).unwrap();
        for p in &wp {
            let r = w.sample(p.t_s);
            for k in 0..3 {
                assert!((r.position[k] - p.position[k]).abs() < 1e-5);
            }
        }
        // Across a joint, velocity, acceleration and jerk do not jump: 1e-4 s either side of
        // it each moves by no more than its next derivative allows (the jerk, zero at the
        // joint on both sides, by less than 1e-2 m/s^3; the quintics' jumped by the full
        // jerk at the joint, some m/s^3).
        let (a, b) = (w.sample(2.0 - 1e-4), w.sample(2.0 + 1e-4));
        for k in 0..3 {
            assert!((a.velocity[k] - b.velocity[k]).abs() < 1e-3);
            assert!((a.acceleration[k] - b.acceleration[k]).abs() < 1e-2);
            assert!((a.jerk[k] - b.jerk[k]).abs() < 1e-2, "{a:?} {b:?}");
        }
        for t in [0.7, 3.3, 5.5] {
            derivatives_match(&w, t, 2e-3);
        }
        assert_eq!(w.sample(-1.0).position, wp[0].position);
        assert_eq!(w.sample(9.0).position, wp[3].position);
    }

    #[test]
    fn bad_trajectories_are_refused() {
        let p = |t_s| Waypoint {
            t_s,
            position: [0.0; 3],
            yaw: 0.0,
        };
        assert_eq!(
            Waypoints::<4>::new(&[p(0.0)]),
            Err(TrajectoryError::TooFewWaypoints)
        );
        assert_eq!(
            Waypoints::<4>::new(&[p(0.0), p(1.0), p(1.0)]),
            Err(TrajectoryError::NonIncreasingTime { index: 2 })
        );
        assert_eq!(
            Waypoints::<2>::new(&[p(0.0), p(1.0), p(2.0)]),
            Err(TrajectoryError::TooManyWaypoints { capacity: 2 })
        );
        assert_eq!(
            Waypoints::<4>::new(&[p(0.0), p(f32::NAN)]),
            Err(TrajectoryError::NonFinite("t_s"))
        );
        assert!(Lissajous::figure_eight([0.0; 3], 1.0, 0.0).is_err());
        assert!(Lissajous::circle([0.0; 3], f32::INFINITY, 1.0).is_err());
        assert!(Step::new([0.0; 3], [1.0, f32::NAN, 0.0], 1.0, 0.0).is_err());
    }
}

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
        let (s1, c1) = libm::sincosf(0.1 * t);
        let (s3, c3) = libm::sincosf(0.3 * t);
        let (s2, c2) = libm::sincosf(0.2 * t);
        let half_pi = core::f32::consts::FRAC_PI_2;
        Reference {
            position: [-2.0 * s1, c3, 2.0 * s2 + 3.0],
            velocity: [-0.2 * c1, -0.3 * s3, 0.4 * c2],
            acceleration: [0.02 * s1, -0.09 * c3, -0.08 * s2],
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

//! `PositionControl.cpp` of `mc_pos_control`: position P with velocity feed-forward, velocity
//! PID in acceleration units with D on the filtered measured velocity derivative, the
//! acceleration turned into a thrust vector with the tilt limit, vertical priority with a
//! horizontal margin, and PX4's anti-windup.
//!
//! PX4 works in NED (z down, thrust negative); here z is up, as the rest of the crate's, so
//! each vertical sign is flipped and thrust is positive up: PX4's `thr_sp(2) >= -thr_min`
//! reads `thrust_z <= thr_min` here.

use super::filter::Derivative;
use super::params::{Px4Params, G};
use super::Norms;
use bctt_math::MinMax;
use nalgebra::{Vector2, Vector3};

/// What the position stage needs of the parameters, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PositionGains {
    pub(crate) pos_p: Vector3<f32>,
    pub(crate) vel_p: Vector3<f32>,
    pub(crate) vel_i: Vector3<f32>,
    pub(crate) vel_d: Vector3<f32>,
    pub(crate) vel_max_xy: f32,
    pub(crate) vel_max_up: f32,
    pub(crate) vel_max_down: f32,
    /// rad.
    pub(crate) tilt_max: f32,
    pub(crate) thr_min: f32,
    pub(crate) thr_max: f32,
    pub(crate) thr_xy_margin: f32,
    pub(crate) hover: f32,
}

impl PositionGains {
    pub(crate) fn from_params(p: &Px4Params, hover: f32) -> Self {
        Self {
            pos_p: Vector3::new(p.mpc_xy_p, p.mpc_xy_p, p.mpc_z_p),
            vel_p: Vector3::new(p.mpc_xy_vel_p_acc, p.mpc_xy_vel_p_acc, p.mpc_z_vel_p_acc),
            vel_i: Vector3::new(p.mpc_xy_vel_i_acc, p.mpc_xy_vel_i_acc, p.mpc_z_vel_i_acc),
            vel_d: Vector3::new(p.mpc_xy_vel_d_acc, p.mpc_xy_vel_d_acc, p.mpc_z_vel_d_acc),
            vel_max_xy: p.mpc_xy_vel_max,
            vel_max_up: p.mpc_z_vel_max_up,
            vel_max_down: p.mpc_z_vel_max_dn,
            tilt_max: p.mpc_tiltmax_air.to_radians(),
            // PositionControl::setThrustLimits: a tiny least thrust to keep a direction.
            thr_min: p.mpc_thr_min.fmax(1e-3),
            thr_max: p.mpc_thr_max,
            thr_xy_margin: p.mpc_thr_xy_marg,
            hover,
        }
    }
}

/// The position stage's state: the velocity integral and the derivative filters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Position {
    pub(crate) gains: PositionGains,
    /// `_vel_int`, m/s^2.
    pub(crate) vel_int: Vector3<f32>,
    vel_dot: [Derivative; 3],
}

/// One update's setpoint: position and its velocity and acceleration feed-forward.
pub(crate) struct Setpoint {
    pub(crate) position: Vector3<f32>,
    pub(crate) velocity: Vector3<f32>,
    pub(crate) acceleration: Vector3<f32>,
}

/// PX4's `ControlMath::constrainXY`: `v0 + v1` limited to `max`, keeping `v0` (the position
/// term) first and spending what is left on `v1` (the feed-forward) along its own direction.
pub(crate) fn constrain_xy(v0: Vector2<f32>, v1: Vector2<f32>, max: f32) -> Vector2<f32> {
    let sum = v0 + v1;
    if sum.norm_f() <= max {
        return sum;
    }
    if v0.norm_f() >= max {
        return v0.normalized_f() * max;
    }
    if (v1 - v0).norm_f() < 1e-3 {
        return sum.normalized_f() * max;
    }
    if v0.norm_f() < 1e-3 {
        return v1.normalized_f() * max;
    }
    // The intersection of the circle of radius max with the line v0 + s u1, s >= 0.
    let u1 = v1.normalized_f();
    let m = u1.dot(&v0);
    let c = v0.dot(&v0) - max * max;
    let s = -m + bctt_math::sqrt(m * m - c);
    v0 + u1 * s
}

impl Position {
    pub(crate) fn new(gains: PositionGains, dt: f32, veld_lp_hz: f32) -> Self {
        Self {
            gains,
            vel_int: Vector3::zeros(),
            vel_dot: [Derivative::new(veld_lp_hz, dt); 3],
        }
    }

    /// The velocity setpoint of `_positionControl`, m/s.
    pub(crate) fn velocity_setpoint(&self, sp: &Setpoint, pos: &Vector3<f32>) -> Vector3<f32> {
        let g = &self.gains;
        let from_pos = (sp.position - pos).component_mul(&g.pos_p);
        let xy = constrain_xy(from_pos.xy(), sp.velocity.xy(), g.vel_max_xy);
        let z = (from_pos.z + sp.velocity.z).clamp(-g.vel_max_down, g.vel_max_up);
        Vector3::new(xy.x, xy.y, z)
    }

    /// One update of `_positionControl` and `_velocityControl`: the thrust vector, normalized
    /// (1 = the vehicle's full collective thrust), z up. `dt` in s.
    pub(crate) fn update(
        &mut self,
        sp: &Setpoint,
        pos: &Vector3<f32>,
        vel: &Vector3<f32>,
        dt: f32,
    ) -> Vector3<f32> {
        let g = self.gains;
        let vel_sp = self.velocity_setpoint(sp, pos);
        let vel_dot = Vector3::from_fn(|i, _| self.vel_dot[i].update(vel[i]));
        let mut vel_error = vel_sp - vel;
        let acc_sp = sp.acceleration + vel_error.component_mul(&g.vel_p) + self.vel_int
            - vel_dot.component_mul(&g.vel_d);
        let mut thr = acceleration_to_thrust(&acc_sp, &g);
        // Vertical anti-windup: stop integrating against a thrust limit.
        if (thr.z <= g.thr_min && vel_error.z <= 0.0) || (thr.z >= g.thr_max && vel_error.z >= 0.0)
        {
            vel_error.z = 0.0;
        }
        // Vertical priority, keeping a horizontal margin.
        let xy = thr.xy();
        let xy_norm = xy.norm_f();
        let allocated_xy = xy_norm.fmin(g.thr_xy_margin);
        let z_max =
            bctt_math::sqrt((g.thr_max * g.thr_max - allocated_xy * allocated_xy).fmax(0.0));
        thr.z = thr.z.fmin(z_max);
        let xy_max_sq = g.thr_max * g.thr_max - thr.z * thr.z;
        let xy_max = if xy_max_sq > 0.0 {
            bctt_math::sqrt(xy_max_sq)
        } else {
            0.0
        };
        if xy_norm > xy_max {
            let limited = xy / xy_norm * xy_max;
            thr.x = limited.x;
            thr.y = limited.y;
        }
        // Tracking anti-windup in xy (Rundqwist 1990), gain 2 / MPC_XY_VEL_P_ACC.
        let acc_xy_limited = thr.xy() * (G / g.hover);
        let arw = 2.0 / g.vel_p.x;
        let e_xy = vel_error.xy() - (acc_sp.xy() - acc_xy_limited) * arw;
        vel_error.x = e_xy.x;
        vel_error.y = e_xy.y;
        self.vel_int += vel_error.component_mul(&g.vel_i) * dt;
        // The vertical integral is limited to one g.
        self.vel_int.z = self.vel_int.z.clamp(-G, G);
        thr
    }
}

/// `_accelerationControl`: the thrust direction from the horizontal acceleration with standard
/// gravity, tilt-limited; its size from the vertical acceleration through the hover thrust,
/// projected on that direction, at least `thr_min`.
pub(crate) fn acceleration_to_thrust(acc_sp: &Vector3<f32>, g: &PositionGains) -> Vector3<f32> {
    let mut body_z = Vector3::new(acc_sp.x, acc_sp.y, G).normalized_f();
    limit_tilt(&mut body_z, g.tilt_max);
    let collective = g.hover * (1.0 + acc_sp.z / G) / body_z.z;
    body_z * collective.fmax(g.thr_min)
}

/// `ControlMath::limitTilt`: turn the unit vector `body_z` toward the vertical until it leans
/// at most `tilt_max` (rad).
pub(crate) fn limit_tilt(body_z: &mut Vector3<f32>, tilt_max: f32) {
    let dot = body_z.z.clamp(-1.0, 1.0);
    let angle = bctt_math::acos(dot);
    if angle <= tilt_max {
        return;
    }
    // The unit vector perpendicular to the vertical in the plane of the two.
    let rejection = Vector3::new(body_z.x, body_z.y, 0.0);
    let n = rejection.norm_f();
    if n < 1e-6 {
        *body_z = Vector3::z();
        return;
    }
    let (s, c) = bctt_math::sincos(tilt_max);
    *body_z = Vector3::z() * c + rejection / n * s;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::DT;

    fn gains() -> PositionGains {
        PositionGains::from_params(&Px4Params::px4_default(), 0.5)
    }

    fn hold(at: [f32; 3]) -> Setpoint {
        Setpoint {
            position: Vector3::from(at),
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
        }
    }

    /// At the setpoint and at rest the thrust is the hover thrust, straight up.
    #[test]
    fn at_rest_on_the_setpoint_it_asks_for_hover() {
        let mut p = Position::new(gains(), DT, 5.0);
        let at = Vector3::new(1.0, 2.0, 3.0);
        let thr = p.update(&hold([1.0, 2.0, 3.0]), &at, &Vector3::zeros(), DT);
        assert!((thr - Vector3::new(0.0, 0.0, 0.5)).norm() < 1e-6, "{thr}");
    }

    /// A 1 m error in x asks for `MPC_XY_P` m/s, and so `MPC_XY_VEL_P_ACC * 0.95` m/s^2: the
    /// thrust leans toward x by atan(1.71 / g) and its vertical part stays the hover thrust.
    #[test]
    fn a_position_error_leans_the_thrust_by_the_gains() {
        let mut p = Position::new(gains(), DT, 5.0);
        let thr = p.update(
            &hold([1.0, 0.0, 0.0]),
            &Vector3::zeros(),
            &Vector3::zeros(),
            DT,
        );
        let acc = 0.95 * 1.8;
        assert!((thr.x / thr.z - acc / G).abs() < 1e-6, "{thr}");
        assert!((thr.z - 0.5).abs() < 1e-6, "{thr}");
    }

    /// The tilt limit: a demand of 3 g sideways leans the thrust 45 deg, not 71.6.
    #[test]
    fn the_tilt_is_limited() {
        let g = gains();
        let acc = Vector3::new(3.0 * G, 0.0, 0.0);
        let thr = acceleration_to_thrust(&acc, &g);
        let tilt = bctt_math::atan2(thr.x, thr.z);
        assert!((tilt - core::f32::consts::FRAC_PI_4).abs() < 1e-5, "{tilt}");
        // Projected: hover / cos(45 deg).
        assert!((thr.norm() - 0.5 * core::f32::consts::SQRT_2).abs() < 1e-5);
    }

    /// Vertical priority: a climb demand that needs all the thrust keeps `MPC_THR_XY_MARG` of
    /// it for the horizontal, and the horizontal gets what is left of the circle.
    #[test]
    fn vertical_priority_keeps_the_horizontal_margin() {
        let mut p = Position::new(gains(), DT, 5.0);
        let sp = Setpoint {
            position: Vector3::new(5.0, 0.0, 0.0),
            velocity: Vector3::new(0.0, 0.0, 3.0),
            acceleration: Vector3::new(0.0, 0.0, 30.0),
        };
        let thr = p.update(&sp, &Vector3::zeros(), &Vector3::zeros(), DT);
        let z_max = bctt_math::sqrt(1.0 - 0.3 * 0.3);
        assert!((thr.z - z_max).abs() < 1e-6, "{thr}");
        assert!((thr.xy().norm() - 0.3).abs() < 1e-5, "{thr}");
    }

    /// The vertical integral stops when the thrust sits at its floor and the error asks for
    /// less; the horizontal integral is pulled back by the tracking anti-windup while the
    /// horizontal thrust is clipped.
    #[test]
    fn the_integrators_wind_no_further_against_the_limits() {
        let mut p = Position::new(gains(), DT, 5.0);
        // Far below the vehicle, falling faster than g demanded: thrust at MPC_THR_MIN.
        let sp = Setpoint {
            acceleration: Vector3::new(0.0, 0.0, -20.0),
            ..hold([0.0, 0.0, -50.0])
        };
        for _ in 0..100 {
            let thr = p.update(&sp, &Vector3::zeros(), &Vector3::zeros(), DT);
            assert!((thr.z - 0.12).abs() < 1e-6, "{thr}");
        }
        assert_eq!(p.vel_int.z, 0.0);
        // Far to the side with a climb that takes the whole thrust: the xy thrust is clipped to
        // the margin, and the anti-windup term (2 / P) (acc - acc_limited) exceeds the error,
        // so the integral runs the other way.
        let mut p = Position::new(gains(), DT, 5.0);
        let sp = Setpoint {
            position: Vector3::new(100.0, 0.0, 0.0),
            velocity: Vector3::new(0.0, 0.0, 3.0),
            acceleration: Vector3::new(0.0, 0.0, 30.0),
        };
        p.update(&sp, &Vector3::zeros(), &Vector3::zeros(), DT);
        assert!(p.vel_int.x < 0.0, "{}", p.vel_int);
    }

    /// constrainXY keeps the position's part and spends the rest on the feed-forward.
    #[test]
    fn constrain_xy_prefers_the_position_term() {
        let v = constrain_xy(Vector2::new(3.0, 0.0), Vector2::new(0.0, 10.0), 5.0);
        assert!((v - Vector2::new(3.0, 4.0)).norm() < 1e-5, "{v}");
        let v = constrain_xy(Vector2::new(8.0, 0.0), Vector2::new(0.0, 10.0), 5.0);
        assert!((v - Vector2::new(5.0, 0.0)).norm() < 1e-5, "{v}");
        let v = constrain_xy(Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0), 5.0);
        assert!((v - Vector2::new(1.0, 1.0)).norm() < 1e-6, "{v}");
    }
}

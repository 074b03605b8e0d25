//! The plant dynamics (4)-(20) and their fixed-step RK4 integration.

use crate::{Disturbance, Params, State};
use nalgebra::{Vector3, Vector4};

/// The landing gear's natural rate on the ground, rad/s ([`Plant::set_ground`]): a static
/// sink of 6.1 mm, and 40 m/s^2 at most for a landing at 0.5 m/s.
pub const GROUND_RATE: f64 = 40.0;

/// The quadrotor with its propellers, motors and disturbances.
///
/// Inputs are the *applied* armature voltages, after the ESC nonlinearity (18)-(19) (see
/// [`crate::esc::applied_voltage`]).
#[derive(Clone, Debug)]
pub struct Plant<D> {
    /// Physical parameters.
    pub params: Params,
    /// Disturbance model.
    pub disturbance: D,
    /// `G_5` of (17), cached.
    g5: f64,
    /// `1 / (J_r r^2 + J_m eta)` of (20), cached.
    inv_jeq: f64,
    /// Per-motor factor on the torque constant `C_m` (1 = as the parameters say): a motor that
    /// lost part of its magnetization has less torque per amp and less back-EMF.
    cm_factor: [f64; 4],
    /// Per-rotor factor on the thrust factor `b` and the reaction torque `k` of (7) and (13)
    /// (1 = as the parameters say): a chipped or bent propeller.
    prop_factor: [f64; 4],
    /// The centre of mass's offset from the rotors' centre in body x and y, m.
    com_offset: [f64; 2],
    /// The air's velocity at the vehicle, earth frame, m/s: `Some` flies the air model.
    wind: Option<Vector3<f64>>,
    /// The ground's height, m: `Some` flies the contact model ([`Plant::set_ground`]).
    ground: Option<f64>,
}

impl<D: Disturbance> Plant<D> {
    /// A plant with the given parameters and disturbance model.
    pub fn new(params: Params, disturbance: D) -> Self {
        Self {
            g5: params.g5(),
            inv_jeq: 1.0 / params.motor_inertia(),
            cm_factor: [1.0; 4],
            prop_factor: [1.0; 4],
            com_offset: [0.0; 2],
            wind: None,
            ground: None,
            params,
            disturbance,
        }
    }

    /// Scale motor `i`'s torque constant `C_m` by `factor` (0.7: a motor at 70 %); both its
    /// input gain `G_5` and its back-EMF term of (20) scale with it.
    pub fn set_motor_factor(&mut self, i: usize, factor: f64) {
        if let Some(f) = self.cm_factor.get_mut(i) {
            *f = factor;
        }
    }

    /// Scale rotor `i`'s thrust factor `b` and reaction torque `k` by `factor` (0.8: a
    /// propeller that lost a fifth of its lift). Its own drag in (15) is kept, so it turns at
    /// the speed it did: the ESC telemetry does not show the damage, the accelerometer and
    /// the attitude do.
    pub fn set_prop_factor(&mut self, i: usize, factor: f64) {
        if let Some(f) = self.prop_factor.get_mut(i) {
            *f = factor;
        }
    }

    /// Offset the centre of mass from the rotors' centre by `(x, y)` m in body axes: the
    /// thrust then has a lever about it, a torque of `(y T, -x T, 0)` N m.
    pub fn set_com_offset(&mut self, offset: [f64; 2]) {
        self.com_offset = offset;
    }

    /// Fly the air model with the air moving at `wind` m/s (earth frame) at the vehicle, or
    /// the paper's (5) with `None`. The air model adds rotor drag and the frame's drag on the
    /// air-relative velocity `v_a = v - wind` ([`Plant::air_force`]); a calm air model is
    /// `Some(0)`: the drag of still air, which (5) leaves out.
    pub fn set_wind(&mut self, wind: Option<Vector3<f64>>) {
        self.wind = wind;
    }

    /// Put a ground under the vehicle at height `z_m` (m, earth frame), or none (`None`, the
    /// paper's free flight). The contact is the landing gear as a spring and a damper
    /// (penalty contact, as Gazebo's and MuJoCo's soft contacts are): below the ground by a
    /// depth `d`, the ground pushes up with `m (w^2 d - 2 w z')` (never pulling), w =
    /// [`GROUND_RATE`] and critically damped, so a vehicle at rest sinks
    /// `g / w^2` = 6.1 mm and stays; one that lands at 0.5 m/s is stopped within some 50 ms
    /// at a peak of `2 w z'` = 40 m/s^2, which its accelerometer reads (the contact is a
    /// force like any other: [`Plant::specific_force`]). While it pushes, the gear also stops
    /// the vehicle sliding (`-2 w` times the horizontal velocity) and turning (`-2 w` times
    /// the body rates), and holds it level (`-w^2` times roll and pitch, on the rates).
    pub fn set_ground(&mut self, z_m: Option<f64>) {
        self.ground = z_m;
    }

    /// The ground's height, m, when there is one.
    pub fn ground(&self) -> Option<f64> {
        self.ground
    }

    /// The contact's acceleration on the vehicle, earth frame (m/s^2), and its angular
    /// acceleration on the body rates (rad/s^2); zeros off the ground.
    #[inline]
    fn contact(&self, x: &State) -> (Vector3<f64>, Vector3<f64>) {
        let zero = (Vector3::zeros(), Vector3::zeros());
        let Some(g) = self.ground else {
            return zero;
        };
        let depth = g - x.position[2];
        let w = GROUND_RATE;
        let push = w * w * depth - 2.0 * w * x.velocity[2];
        if depth <= 0.0 || push <= 0.0 {
            return zero;
        }
        let v = &x.velocity;
        let linear = Vector3::new(-2.0 * w * v[0], -2.0 * w * v[1], push);
        let (e, r) = (&x.euler, &x.rates);
        let angular = Vector3::new(
            -w * w * e[0] - 2.0 * w * r[0],
            -w * w * e[1] - 2.0 * w * r[1],
            -2.0 * w * r[2],
        );
        (linear, angular)
    }

    /// The air's velocity the plant flies in, earth frame, m/s (`None`: (5) as printed).
    pub fn wind(&self) -> Option<Vector3<f64>> {
        self.wind
    }

    /// The rotor squares `w |w|` each with its propeller factor.
    #[inline]
    fn squares(&self, prop: &Vector4<f64>) -> Vector4<f64> {
        Vector4::from_fn(|i, _| self.prop_factor[i] * (prop[i] * prop[i].abs()))
    }

    /// Total thrust `T = b sum w_i^2`, eq. (7), N. Written `w |w|` so that a propeller turning
    /// backwards pushes down; identical to (7) for the nonnegative speeds of Assumption 4.
    #[inline]
    pub fn thrust(&self, prop: &Vector4<f64>) -> f64 {
        self.params.b * self.squares(prop).iter().sum::<f64>()
    }

    /// Body torques `u_3` of (13), plus the thrust's lever about an offset centre of mass,
    /// N m.
    #[inline]
    pub fn torques(&self, prop: &Vector4<f64>) -> Vector3<f64> {
        let p = &self.params;
        let sq = self.squares(prop);
        let mut tau = Vector3::new(
            p.l * p.b * (-sq[1] + sq[3]),
            p.l * p.b * (-sq[0] + sq[2]),
            p.k * (-sq[0] + sq[1] - sq[2] + sq[3]),
        );
        if self.com_offset != [0.0; 2] {
            let t = p.b * sq.iter().sum::<f64>();
            tau[0] += self.com_offset[1] * t;
            tau[1] -= self.com_offset[0] * t;
        }
        tau
    }

    /// The air model's force per unit mass on the vehicle in state `x`, earth frame, m/s^2
    /// (zero without a wind): with `v_a = R^T (v - wind)` the air-relative velocity in body
    /// axes,
    ///
    /// - rotor drag `-k_d sum|w_i| (v_a - (v_a . e_3) e_3)`, in the rotor plane;
    /// - the frame's drag `-|v_a| c_D v_a`, elementwise;
    ///
    /// turned to earth axes by `R` and divided by `m`. The paper's `D_x, D_y, D_z` of (5)
    /// stay, on `v_a` ([`Plant::derivative`]).
    pub fn air_force(&self, x: &State) -> Vector3<f64> {
        match self.wind {
            Some(_) => self.air_force_in(x, &crate::frame::rotation(&x.euler)),
            None => Vector3::zeros(),
        }
    }

    /// [`Plant::air_force`] with the body-to-earth rotation `r` of `x` already at hand.
    fn air_force_in(&self, x: &State, r: &nalgebra::Matrix3<f64>) -> Vector3<f64> {
        let Some(wind) = self.wind else {
            return Vector3::zeros();
        };
        let p = &self.params;
        let va = r.transpose() * (x.velocity - wind);
        let speed = va.norm();
        let spin: f64 = x.prop.iter().map(|w| w.abs()).sum();
        let kd = p.rotor_drag * spin;
        let body = Vector3::new(
            -(kd + p.body_drag[0] * speed) * va[0],
            -(kd + p.body_drag[1] * speed) * va[1],
            -p.body_drag[2] * speed * va[2],
        );
        r * body / p.m
    }

    /// The velocity the paper's drag of (5) acts on: the air-relative one in the air model.
    #[inline]
    fn drag_velocity(&self, x: &State) -> Vector3<f64> {
        match self.wind {
            Some(w) => x.velocity - w,
            None => x.velocity,
        }
    }

    /// What an accelerometer at the centre of mass reads at `t_s` (s) in state `x`, body axes,
    /// m/s^2: `R^T (v' + g e_3)` of [`crate::sensors`], without the rest of the derivative.
    /// With `v'` from (4)-(7), `R^T (v' + g e_3) = (T / m) e_3 + R^T (f_drag + d_1)`: the
    /// thrust along the body z axis, drag and d1 turned into body axes.
    pub fn specific_force(&self, t_s: f64, x: &State) -> Vector3<f64> {
        let p = &self.params;
        let d1 = self.disturbance.d1(t_s, x);
        let v = self.drag_velocity(x);
        let drag = Vector3::new(
            -p.dx * v[0] * v[0].abs(),
            -p.dy * v[1] * v[1].abs(),
            -p.dz * v[2] * v[2].abs(),
        ) / p.m;
        let r = crate::frame::rotation(&x.euler);
        let outside = match self.wind {
            Some(_) => drag + self.air_force_in(x, &r) + d1,
            None => drag + d1,
        };
        let body = r.transpose() * outside;
        let free = body + Vector3::new(0.0, 0.0, self.thrust(&x.prop) / p.m);
        if self.ground.is_some() {
            return free + r.transpose() * self.contact(x).0;
        }
        free
    }

    /// The time derivative of the state at `t_s` (s) with applied voltages `u` (V).
    ///
    /// Corrections to the printed model, each from the project's errata:
    /// - (5): drag opposes motion and gravity is not divided by the mass:
    ///   `f_1 = -(1/m) [D_x x'|x'|, D_y y'|y'|, D_z z'|z'|] - [0, 0, g]`;
    /// - (17): `G_5 = C_m / (R_a (J_r r^2 + J_m eta))` when
    ///   [`Params::g5_includes_inertia`] is set;
    /// - squares of speeds are written `w |w|`, identical for `w >= 0`.
    pub fn derivative(&self, t_s: f64, x: &State, u: &Vector4<f64>) -> State {
        let p = &self.params;
        let d = self.disturbance.eval(t_s, x);

        // (4)-(7): position.
        let (sphi, cphi) = libm::sincos(x.euler[0]);
        let (sth, cth) = libm::sincos(x.euler[1]);
        let (spsi, cpsi) = libm::sincos(x.euler[2]);
        let t_over_m = self.thrust(&x.prop) / p.m;
        let v = self.drag_velocity(x);
        let inv_m = 1.0 / p.m;
        let mut f1 = Vector3::new(
            -inv_m * p.dx * v[0] * v[0].abs(),
            -inv_m * p.dy * v[1] * v[1].abs(),
            -inv_m * p.dz * v[2] * v[2].abs() - p.g,
        );
        if self.wind.is_some() {
            f1 += self.air_force(x);
        }
        let u1 = Vector3::new(
            cphi * sth * cpsi + sphi * spsi,
            cphi * sth * spsi - sphi * cpsi,
            cphi * cth,
        ) * t_over_m;
        let accel = f1 + u1 + d.d1;

        // (8)-(10): Euler angles, G_2 of (9).
        let (pr, qr, rr) = (x.rates[0], x.rates[1], x.rates[2]);
        let tth = sth / cth;
        let euler_dot = Vector3::new(
            pr + (sphi * qr + cphi * rr) * tth,
            cphi * qr - sphi * rr,
            (sphi * qr + cphi * rr) / cth,
        ) + d.d2;

        // (11)-(13): body rates.
        let tau = self.torques(&x.prop);
        let rates_dot = Vector3::new(
            (p.jy - p.jz) / p.jx * qr * rr + tau[0] / p.jx,
            (p.jz - p.jx) / p.jy * pr * rr + tau[1] / p.jy,
            (p.jx - p.jy) / p.jz * pr * qr + tau[2] / p.jz,
        ) + d.d3;

        // (14)-(16): propellers, driven by the motor load torque u_4.
        let inv_ir = 1.0 / p.ir;
        let prop_dot =
            Vector4::from_fn(|i, _| (p.u4(x.motor[i]) - p.prop_drag(x.prop[i])) * inv_ir + d.d4[i]);

        // (17)-(20): motors.
        let motor_dot = Vector4::from_fn(|i, _| {
            let we = x.motor[i];
            let kf = self.cm_factor[i];
            -(kf * p.cm * p.ce * p.eta / p.ra * we + p.n * p.r * we * we.abs()) * self.inv_jeq
                + kf * self.g5 * u[i]
                + d.d5[i]
        });

        let (accel, rates_dot) = if self.ground.is_some() {
            let (linear, angular) = self.contact(x);
            (accel + linear, rates_dot + angular)
        } else {
            (accel, rates_dot)
        };
        State {
            position: x.velocity,
            velocity: accel,
            euler: euler_dot,
            rates: rates_dot,
            prop: prop_dot,
            motor: motor_dot,
        }
    }

    /// One classical RK4 step of `h_s` seconds from `(t_s, x)` with the voltages `u` held.
    #[inline]
    pub fn rk4(&self, t_s: f64, x: &State, u: &Vector4<f64>, h_s: f64) -> State {
        let k1 = self.derivative(t_s, x, u);
        let k2 = self.derivative(t_s + 0.5 * h_s, &(*x + k1 * (0.5 * h_s)), u);
        let k3 = self.derivative(t_s + 0.5 * h_s, &(*x + k2 * (0.5 * h_s)), u);
        let k4 = self.derivative(t_s + h_s, &(*x + k3 * h_s), u);
        *x + (k1 + (k2 + k3) * 2.0 + k4) * (h_s / 6.0)
    }

    /// Advance one control tick of `dt_s` seconds in `substeps` equal RK4 steps, the applied
    /// voltages `u` (V) held over the whole tick (zero-order hold). `substeps` of 0 is taken
    /// as 1.
    pub fn step(&self, t_s: f64, x: &State, u: &Vector4<f64>, dt_s: f64, substeps: u32) -> State {
        let n = substeps.max(1);
        let h = dt_s / f64::from(n);
        let mut s = *x;
        for i in 0..n {
            s = self.rk4(t_s + f64::from(i) * h, &s, u, h);
        }
        s
    }
}

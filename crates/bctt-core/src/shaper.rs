//! Setpoint shaping ahead of stage A ([`Options::reference_shaping`]): a jump of the position
//! reference is followed through a reference model, so that (63) never sees it whole.
//!
//! The BCTTC's position loop is designed against the disturbances: its damping is set by the
//! command filter (66) and the gains of (67)-(68), and a jump of `chi_11d` (a step, a new
//! setpoint from a ground station) is answered by that loop alone, with its overshoot. The
//! shaper makes the controller two-degree-of-freedom: the reference the stages see is
//! `chi_11d + delta`, where the offset `delta` obeys the critically damped fourth-order model
//!
//! `delta'''' = -w^4 delta - 4 w^3 delta' - 6 w^2 delta'' - 4 w delta'''`,
//!
//! and a jump of the reference by `J` moves `delta` by `-J`. It is kept as the cascade of four
//! lags `z_1' = -w z_1`, `z_i' = w (z_(i-1) - z_i)`, `delta = z_4`, whose exact step over a
//! period is `e^(-w dt)` times a polynomial in `w dt` (the cascade's matrix is `-w I` plus a
//! nilpotent shift); at rest every `z_i` is `delta`, so a jump moves each by `-J`, and
//! `delta' = w (z_3 - z_4)`, `delta'' = w^2 (z_2 - 2 z_3 + z_4)`,
//! `delta''' = w^3 (z_1 - 3 z_2 + 3 z_3 - z_4)`. The shaped reference is then
//! continuous in position, velocity, acceleration and jerk, moves to the new setpoint through
//! four poles at `w`, and carries its own velocity, acceleration and jerk into (68), (69) and
//! the attitude rate fed forward ([`Options::reference_feedforward`]). Four poles, not three:
//! the attitude of (74) follows the acceleration and its rate the jerk, so a jerk that jumps
//! asks the rate loop for a step of the body rate that the rotors cannot slew (a third-order
//! model at 3 1/s saturates the pitch torque for 0.4 s on a 1 m step and loses 0.4 m of
//! height); with four, the body rate starts from zero and the torque stays finite. A
//! reference that moves as its own velocity says (every trajectory of [`crate::reference`])
//! has no jump: the offset stays zero and the reference passes unchanged, bit for bit. The
//! response to disturbances is the loop's own either way.
//!
//! A jump is the part of one period's motion of `chi_11d` that neither its previous nor its
//! present velocity explains. Per axis, with `a = p_k - p_(k-1) - v_(k-1) dt` and
//! `b = p_k - p_(k-1) - v_k dt`, it is the smaller of the two when they agree in sign, none
//! otherwise (the minmod of `a` and `b`), and it is taken when larger than [`JUMP_M`]. A smooth
//! reference leaves `a` and `b` of opposite signs (about `+-chi_11d'' dt^2 / 2`); a reference
//! whose velocity alone jumps (a track that starts or ends at rest) leaves one of them near
//! zero; rounding of an f32 position below 100 m is at most about 1e-5 m. The first reference
//! after a start is no jump: the vehicle's own start away from the reference is the loop's to
//! close, as in the paper.

use crate::config::Options;
use crate::io::Reference;
use crate::law::V3;

/// The least unexplained motion of the reference in one period taken as a jump, m.
pub const JUMP_M: f32 = 1e-4;

/// Below this in every lag (m) the offset is taken as gone, and the reference passes
/// unchanged again.
const IDLE: f32 = 1e-7;

/// The shaper's constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Consts {
    /// `[w, w^2, w^3]`: the lags' differences to the offset's derivatives.
    w: [f32; 3],
    /// `e^(-w dt)`.
    decay: f32,
    /// `e^(-w dt) (w dt)^n / n!` for n = 1, 2, 3: what each lag takes from the lags before it
    /// over a period.
    spill: [f32; 3],
    /// Control period, s.
    dt: f32,
}

impl Consts {
    /// The shaper of `o` for a period of `dt` s; `None` without it.
    pub fn new(o: &Options, dt: f32) -> Option<Self> {
        o.reference_shaping.map(|w| {
            let (h, decay) = (w * dt, libm::expf(-w * dt));
            Self {
                w: [w, w * w, w * w * w],
                decay,
                spill: [decay * h, decay * h * h / 2.0, decay * h * h * h / 6.0],
                dt,
            }
        })
    }
}

/// The shaper's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    /// The previous reference's position (m) and velocity (m/s), once there is one.
    last: [V3; 2],
    primed: bool,
    /// An offset is being shaped away.
    active: bool,
    /// The lags `z_1 .. z_4` on each axis, m.
    z: [V3; 4],
}

impl State {
    /// The sum of every value (see `position::State::sum`).
    pub fn sum(&self) -> f32 {
        self.z.iter().flatten().fold(0.0, |a, x| a + x)
    }
}

/// The minmod of `a` and `b`: the one nearer zero when they agree in sign, else zero.
#[inline(always)]
fn minmod(a: f32, b: f32) -> f32 {
    if a * b <= 0.0 {
        0.0
    } else if a.abs() < b.abs() {
        a
    } else {
        b
    }
}

/// One period: the reference the stages see when it differs from `r` (`None`: `r` itself),
/// and the next state.
#[inline(always)]
pub(crate) fn step_into(
    k: &Consts,
    s: &State,
    r: &Reference,
    next: &mut State,
) -> Option<Reference> {
    let (p, v) = (V3::from(r.position), V3::from(r.velocity));
    *next = State {
        last: [p, v],
        primed: true,
        ..*s
    };
    let moved = p - s.last[0];
    let (a, b) = (moved - s.last[1] * k.dt, moved - v * k.dt);
    // Most periods: both residuals far below the threshold on every axis.
    if s.primed && a.amax() > JUMP_M && b.amax() > JUMP_M {
        for i in 0..3 {
            let jump = minmod(a[i], b[i]);
            if jump.abs() > JUMP_M {
                next.z.iter_mut().for_each(|z| z[i] -= jump);
                next.active = true;
            }
        }
    }
    if !next.active {
        return None;
    }
    let [z1, z2, z3, z4] = next.z;
    let [w, w2, w3] = k.w;
    let shaped = |a: [f32; 3], d: V3| -> [f32; 3] { (V3::from(a) + d).into() };
    let out = Reference {
        position: shaped(r.position, z4),
        velocity: shaped(r.velocity, (z3 - z4) * w),
        acceleration: shaped(r.acceleration, (z2 - z3 * 2.0 + z4) * w2),
        jerk: shaped(r.jerk, (z1 - z2 * 3.0 + z3 * 3.0 - z4) * w3),
        ..*r
    };
    let (e, [h1, h2, h3]) = (k.decay, k.spill);
    next.z = [
        z1 * e,
        z2 * e + z1 * h1,
        z3 * e + z2 * h1 + z1 * h2,
        z4 * e + z3 * h1 + z2 * h2 + z1 * h3,
    ];
    if next.z.iter().all(|z| z.iter().all(|x| x.abs() < IDLE)) {
        next.z = [V3::zeros(); 4];
        next.active = false;
    }
    Some(out)
}

/// [`step_into`], returning the next state: the stage's tests call it.
#[cfg(test)]
pub(crate) fn step(k: &Consts, s: &State, r: &Reference) -> (Option<Reference>, State) {
    let mut next = *s;
    let out = step_into(k, s, r, &mut next);
    (out, next)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::DT;

    /// What the stages see, and the next state.
    fn seen(k: &Consts, s: &State, r: &Reference) -> (Reference, State) {
        let (out, next) = step(k, s, r);
        (out.unwrap_or(*r), next)
    }

    fn shaper(w: f32) -> Consts {
        let mut o = Options::paper();
        o.reference_shaping = Some(w);
        Consts::new(&o, DT).unwrap()
    }

    #[test]
    fn a_step_becomes_the_fourth_order_response() {
        // A 1 m step in x at w = 2 1/s: the shaped position is the step response of four
        // poles at w, 1 - e^(-wt) (1 + wt + (wt)^2 / 2 + (wt)^3 / 6), within 3e-5 m of it at
        // every tick (the discretisation is exact; f32 rounding of the offset over 20 000
        // periods, 1.1e-5 m at worst as measured), and reaches the setpoint.
        let (w, k) = (2.0, shaper(2.0));
        let mut s = State::default();
        let before = Reference::hover([0.0, 0.0, 1.0], 0.0);
        let after = Reference::hover([1.0, 0.0, 1.0], 0.0);
        let (out, next) = step(&k, &s, &before);
        assert_eq!(out, None);
        s = next;
        let mut worst = 0.0f32;
        for n in 0..20_000 {
            let (out, next) = seen(&k, &s, &after);
            let x = w * n as f32 * DT;
            let expect = 1.0 - libm::expf(-x) * (1.0 + x + 0.5 * x * x + x * x * x / 6.0);
            worst = worst.max((out.position[0] - expect).abs());
            assert_eq!(&out.position[1..], &after.position[1..]);
            assert!(out.velocity[0] >= 0.0, "{n}: {out:?}");
            s = next;
        }
        assert!(worst < 3e-5, "{worst}");
        // After 20 s (40 time constants) the offset is gone and the reference passes as is.
        assert_eq!(step(&k, &s, &after).0, None);
    }

    #[test]
    fn the_shaped_reference_is_continuous_and_its_derivatives_agree() {
        // Across the jump the shaped position, velocity and acceleration do not jump, and
        // each is the integral of the next within the discretisation (1e-4 relative).
        let k = shaper(3.0);
        let mut s = seen(&k, &State::default(), &Reference::hover([0.0; 3], 0.0)).1;
        let target = Reference::hover([0.0, -2.0, 0.5], 0.0);
        let mut prev = Reference::hover([0.0; 3], 0.0);
        for _ in 0..3000 {
            let (out, next) = seen(&k, &s, &target);
            for i in 0..3 {
                let dp = out.position[i] - prev.position[i];
                let dv = out.velocity[i] - prev.velocity[i];
                assert!((dp - 0.5 * (out.velocity[i] + prev.velocity[i]) * DT).abs() < 1e-6);
                assert!(
                    (dv - 0.5 * (out.acceleration[i] + prev.acceleration[i]) * DT).abs() < 1e-5
                );
                assert!((out.acceleration[i] - prev.acceleration[i]).abs() < 0.06);
            }
            prev = out;
            s = next;
        }
    }

    #[test]
    fn a_smooth_reference_passes_unchanged() {
        // A circle of 1 m at 1 rad/s: its velocity explains its motion, nothing is shaped.
        let k = shaper(2.0);
        let mut s = State::default();
        for n in 0..5000 {
            let t = n as f32 * DT;
            let (sn, cs) = bctt_math::sincos(t);
            let r = Reference {
                position: [cs, sn, 1.0],
                velocity: [-sn, cs, 0.0],
                acceleration: [-cs, -sn, 0.0],
                jerk: [sn, -cs, 0.0],
                ..Reference::default()
            };
            let (out, next) = step(&k, &s, &r);
            assert_eq!(out, None);
            s = next;
        }
        // A track that starts at rest and moves off at 0.5 m/s jumps in velocity, not in
        // position: nothing is shaped.
        let mut s = seen(&k, &State::default(), &Reference::hover([0.0; 3], 0.0)).1;
        for n in 1..100 {
            let mut r = Reference::hover([0.5 * n as f32 * DT, 0.0, 0.0], 0.0);
            r.velocity[0] = 0.5;
            let (out, next) = step(&k, &s, &r);
            assert_eq!(out, None);
            s = next;
        }
    }
}

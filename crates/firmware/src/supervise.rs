//! The arming machine ([`crate::arming`]) on a flight loop: what the firmware measures turned
//! into the machine's [`Health`], and its [`Command`]s carried out on the loop's reference
//! ([`Guided`]). The board and the harness run this same code; arming itself (which the board
//! does by restarting its estimator at the pose) is the caller's, on [`Period::arm`].
//!
//! - **Calibration.** The gyro reads the vehicle at rest below [`AT_REST_RADPS`] on every axis;
//!   [`CALIBRATION_S`] of that calibrates it (its bias is what it reads at rest).
//! - **Upright.** The tilt is the angle between the body's z axis and the specific force the
//!   accelerometer reads ([`tilt_from_accel`]), or the measured roll and pitch where the state
//!   is measured whole ([`tilt_from_euler`]).
//! - **Touchdown** needs neither height nor pose: while the reference sinks into the ground,
//!   a vehicle that stands on it stops ([`TOUCHDOWN_MPS`]) and its controller asks for less
//!   and less thrust. Below [`TOUCHDOWN_THRUST`] of the hover thrust at that speed for
//!   [`TOUCHDOWN_S`], it has landed. A descent at the land rate (0.5 m/s) never reads so, and
//!   the hover before it asks for the hover thrust.
//! - **The reference** ([`Guided`]): the route (the trajectory, or the board's hover point)
//!   flown on its own clock, which starts when the vehicle arms and stands still while a hold
//!   point replaces it: the pilot's hold mode (where the vehicle was when the mode was chosen,
//!   or [`TAKEOFF_M`] above where it stood when it armed in that mode), the receiver-loss hold
//!   (where the failsafe began) and the descents (the hold point sinking at the land rate,
//!   with the rate as feed-forward). When the hold ends the route resumes where it paused.

use crate::arming::{Arming, Command, Event, Health, Limits, Mode, Pilot, Refusal, State, Step};
use crate::{BatterySensor, FlightController, FlightLoop, StateSource};
use bctt_core::{Measurement, Reference, Trajectory};
use embedded_hal::pwm::SetDutyCycle;

/// The gyro reads the vehicle at rest below this rate on every axis, rad/s.
pub const AT_REST_RADPS: f32 = 0.1;
/// At rest this long calibrates the gyro, s.
pub const CALIBRATION_S: f32 = 0.5;
/// Touchdown: the vertical speed below this, m/s.
pub const TOUCHDOWN_MPS: f32 = 0.1;
/// Touchdown: the thrust demand below this fraction of the hover thrust.
pub const TOUCHDOWN_THRUST: f32 = 0.7;
/// Touchdown: both for this long, s.
pub const TOUCHDOWN_S: f32 = 0.2;
/// Armed in hold mode, the vehicle holds this far above where it stood, m.
pub const TAKEOFF_M: f32 = 1.0;

/// The angle between the body's z axis and the specific force `accel` (body frame, m/s^2),
/// rad: the tilt from upright of a vehicle at rest. Below 1 m/s^2 (free fall, or no
/// reading) there is no "up" to measure, and the tilt reads pi, which no check passes.
pub fn tilt_from_accel(accel: [f32; 3]) -> f32 {
    let [ax, ay, az] = accel;
    let g = bctt_math::sqrt(ax * ax + ay * ay + az * az);
    if g > 1.0 && g.is_finite() {
        bctt_math::acos((az / g).clamp(-1.0, 1.0))
    } else {
        core::f32::consts::PI
    }
}

/// The tilt from upright of roll `phi` and pitch `theta` (rad): `acos(cos phi cos theta)`.
pub fn tilt_from_euler(phi: f32, theta: f32) -> f32 {
    let c = bctt_math::cos(phi) * bctt_math::cos(theta);
    if c.is_finite() {
        bctt_math::acos(c.clamp(-1.0, 1.0))
    } else {
        core::f32::consts::PI
    }
}

/// A point held in place of the route, sinking at `sink_mps` (0: held).
#[derive(Clone, Copy, Debug, PartialEq)]
struct HoldPoint {
    position: [f32; 3],
    yaw: f32,
    sink_mps: f32,
}

/// The loop's reference: a route on its own clock, or a hold point in its place.
#[derive(Clone, Debug, PartialEq)]
pub struct Guided<T> {
    route: T,
    /// The loop's time at which the route's time is zero, s.
    start_s: f32,
    /// The loop's time at which the hold began, while one is held.
    held_at_s: f32,
    hold: Option<HoldPoint>,
}

impl<T> Guided<T> {
    /// The route, flown from the loop's time zero until [`Supervisor`] says otherwise.
    pub fn new(route: T) -> Self {
        Self {
            route,
            start_s: 0.0,
            held_at_s: 0.0,
            hold: None,
        }
    }

    /// The route.
    pub fn route(&self) -> &T {
        &self.route
    }

    /// The route, to be changed (the board moves its hover point to where it arms).
    pub fn route_mut(&mut self) -> &mut T {
        &mut self.route
    }

    /// The held point and yaw, while a hold replaces the route.
    pub fn held(&self) -> Option<([f32; 3], f32)> {
        self.hold.map(|h| (h.position, h.yaw))
    }

    /// Fly the route from its time zero at the loop's time `now_s`.
    fn start(&mut self, now_s: f32) {
        self.start_s = now_s;
        self.hold = None;
    }

    /// Hold `position` at `yaw` from `now_s`, the route's clock stopped.
    fn hold_at(&mut self, now_s: f32, position: [f32; 3], yaw: f32) {
        if self.hold.is_none() {
            self.held_at_s = now_s;
        }
        self.hold = Some(HoldPoint {
            position,
            yaw,
            sink_mps: 0.0,
        });
    }

    /// Back on the route at `now_s`, where it paused.
    fn release(&mut self, now_s: f32) {
        if self.hold.take().is_some() {
            self.start_s += now_s - self.held_at_s;
        }
    }
}

impl<T: Trajectory> Trajectory for Guided<T> {
    fn sample(&self, t_s: f32) -> Reference {
        match &self.hold {
            Some(h) => {
                let mut r = Reference::hover(h.position, h.yaw);
                r.velocity[2] = -h.sink_mps;
                r
            }
            None => self.route.sample(t_s - self.start_s),
        }
    }
}

/// What the firmware measured this period, for the machine's checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Readings {
    /// The gyro's rates, rad/s (`None`: no gyro answered).
    pub gyro: Option<[f32; 3]>,
    /// The tilt from upright, rad ([`tilt_from_accel`], [`tilt_from_euler`]).
    pub tilt_rad: f32,
    /// The first motor whose ESC gives no telemetry, if any.
    pub silent_motor: Option<u8>,
    /// The pose is fresh.
    pub pose: bool,
    /// The battery, V.
    pub battery_v: f32,
}

/// One period's outcome for the caller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Period {
    /// The machine's step.
    pub step: Step,
    /// The machine armed this period: the caller arms the loop ([`FlightLoop::arm`]).
    pub arm: bool,
    /// A pre-arm check that newly fails while disarmed, to be said once (the switch's
    /// cycling aside, which the pilot sees for himself).
    pub refusal: Option<Refusal>,
}

/// The arming machine with what it needs to keep between periods.
#[derive(Clone, Debug, PartialEq)]
pub struct Supervisor {
    machine: Arming,
    dt_s: f32,
    /// [`CALIBRATION_S`] and [`TOUCHDOWN_S`] in whole periods.
    calibration_periods: u32,
    touchdown_periods: u32,
    hover_thrust_n: f32,
    at_rest: u32,
    landed: u32,
    said: Option<Refusal>,
    mode: Mode,
}

impl Supervisor {
    /// The machine on `limits`, for a vehicle whose hover thrust is `hover_thrust_n` (N).
    pub fn new(limits: Limits, hover_thrust_n: f32) -> Self {
        let periods = |s: f32| {
            if limits.dt_s > 0.0 {
                libm::ceilf(s / limits.dt_s) as u32
            } else {
                1
            }
        };
        Self {
            machine: Arming::new(limits),
            dt_s: limits.dt_s,
            calibration_periods: periods(CALIBRATION_S),
            touchdown_periods: periods(TOUCHDOWN_S),
            hover_thrust_n,
            at_rest: 0,
            landed: 0,
            said: None,
            mode: Mode::Trajectory,
        }
    }

    /// The machine.
    pub fn machine(&self) -> &Arming {
        &self.machine
    }

    /// Count the gyro as calibrated: the vehicle stood at rest for [`CALIBRATION_S`] before
    /// the supervisor began (the harness's flights begin after the ESCs' start-up, over which
    /// the vehicle stood in its initial state).
    pub fn calibrated_before(mut self) -> Self {
        self.at_rest = self.calibration_periods;
        self
    }

    /// The machine's health from this period's `readings`.
    pub fn health(&mut self, r: &Readings) -> Health {
        let at_rest = r
            .gyro
            .is_some_and(|w| w.iter().all(|w| w.abs() < AT_REST_RADPS));
        self.at_rest = if at_rest {
            self.at_rest.saturating_add(1)
        } else {
            0
        };
        Health {
            gyro: r.gyro.is_some(),
            at_rest,
            calibrated: self.at_rest >= self.calibration_periods,
            silent_motor: r.silent_motor,
            pose: r.pose,
            tilt_rad: r.tilt_rad,
            battery_v: r.battery_v,
            touchdown: self.landed >= self.touchdown_periods,
        }
    }

    /// After a tick: the vertical speed the controller was fed (m/s) and the thrust it asked
    /// for (N), when it ran; for touchdown.
    pub fn flew(&mut self, vz_mps: f32, thrust_n: Option<f32>) {
        let low = thrust_n.is_some_and(|t| t < TOUCHDOWN_THRUST * self.hover_thrust_n);
        self.landed = if low && vz_mps.abs() < TOUCHDOWN_MPS {
            self.landed.saturating_add(1)
        } else {
            0
        };
    }

    /// One period: step the machine on the pilot's commands (`None`: the receiver lost) and
    /// `health`, and carry its command out on `fl`, with `at` the state the firmware last
    /// measured (where a hold begins). Disarming, the kill and the landings' end zero the
    /// throttle here, before the period's tick.
    pub fn period<C, E, S, B, T, const N: usize>(
        &mut self,
        fl: &mut FlightLoop<C, E, S, B, Guided<T>, N>,
        pilot: Option<Pilot>,
        health: &Health,
        at: &Measurement,
    ) -> Period
    where
        C: FlightController,
        E: SetDutyCycle,
        S: StateSource,
        B: BatterySensor,
        T: Trajectory,
    {
        let step = self.machine.step(pilot, health);
        let now = fl.reference_time();
        let here = at.position;
        let yaw = at.euler[2];
        let mut arm = false;
        let guided = fl.trajectory_mut();
        match step.command {
            Command::Off => {
                guided.hold = None;
                if fl.is_armed() {
                    fl.disarm();
                }
            }
            Command::Fly(mode) if step.event == Some(Event::Armed) => {
                arm = true;
                guided.start(now);
                if mode == Mode::Hold {
                    let above = [here[0], here[1], here[2] + TAKEOFF_M];
                    guided.hold_at(now, above, yaw);
                }
                self.mode = mode;
            }
            Command::Fly(mode) => {
                let back = step.event == Some(Event::Recovered);
                match mode {
                    Mode::Trajectory => guided.release(now),
                    Mode::Hold if self.mode != mode || back => guided.hold_at(now, here, yaw),
                    Mode::Hold => {}
                }
                self.mode = mode;
            }
            Command::Hold => {
                if step.event == Some(Event::ReceiverLost) {
                    guided.hold_at(now, here, yaw);
                }
            }
            Command::Land(rate) | Command::LevelDescend(rate) => {
                if guided.hold.is_none() || step.event.is_some() {
                    let (from, turned) = guided.held().unwrap_or((here, yaw));
                    guided.hold_at(now, from, turned);
                }
                if let Some(h) = guided.hold.as_mut() {
                    h.sink_mps = rate;
                    h.position[2] -= rate * self.dt_s;
                }
            }
        }
        if step.event.is_some() {
            self.landed = 0;
        }
        let refusal = (step.state == State::Disarmed)
            .then(|| self.machine.check(pilot.as_ref(), health))
            .flatten()
            .filter(|r| *r != Refusal::SwitchNotCycled);
        let new = (refusal != self.said).then_some(refusal).flatten();
        self.said = refusal;
        Period {
            step,
            arm,
            refusal: new,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bctt_core::reference::Hover;

    #[test]
    fn the_tilt_reads_from_either_sensor() {
        assert!(tilt_from_accel([0.0, 0.0, 9.81]).abs() < 1e-3);
        let t = tilt_from_accel([9.81 * 0.5, 0.0, 9.81 * 0.866_025_4]);
        assert!((t - core::f32::consts::FRAC_PI_6).abs() < 1e-3, "{t}");
        assert_eq!(tilt_from_accel([0.0; 3]), core::f32::consts::PI);
        assert_eq!(tilt_from_accel([f32::NAN; 3]), core::f32::consts::PI);
        let e = tilt_from_euler(0.3, 0.0);
        assert!((e - 0.3).abs() < 1e-3, "{e}");
    }

    #[test]
    fn a_held_route_resumes_where_it_paused() {
        struct Ramp;
        impl Trajectory for Ramp {
            fn sample(&self, t: f32) -> Reference {
                Reference::hover([t, 0.0, 1.0], 0.0)
            }
        }
        let mut g = Guided::new(Ramp);
        g.start(2.0);
        assert_eq!(g.sample(3.0).position[0], 1.0);
        g.hold_at(3.0, [5.0, 5.0, 5.0], 0.5);
        g.hold_at(3.5, [6.0, 6.0, 6.0], 0.5);
        assert_eq!(g.sample(4.0).position, [6.0, 6.0, 6.0]);
        g.release(4.0);
        // Held from 3 s to 4 s: the route is where it was at 3 s.
        assert_eq!(g.sample(4.0).position[0], 1.0);
        assert_eq!(g.sample(5.0).position[0], 2.0);
        let h = Guided::new(Hover {
            position: [1.0, 2.0, 3.0],
            yaw: 0.0,
        });
        assert_eq!(h.sample(7.0).position, [1.0, 2.0, 3.0]);
    }

    #[test]
    fn touchdown_needs_the_thrust_low_and_the_vehicle_still() {
        let mut s = Supervisor::new(Limits::new(0.001), 10.0);
        let r = Readings {
            gyro: Some([0.0; 3]),
            tilt_rad: 0.0,
            silent_motor: None,
            pose: true,
            battery_v: 16.0,
        };
        for _ in 0..1000 {
            // Descending at the land rate, or still at the hover thrust: not landed.
            s.flew(-0.5, Some(2.0));
            assert!(!s.health(&r).touchdown);
            s.flew(0.0, Some(7.5));
            assert!(!s.health(&r).touchdown);
            s.flew(0.0, Some(9.0));
            assert!(!s.health(&r).touchdown);
        }
        for i in 1..=200 {
            s.flew(0.02, Some(6.5));
            assert_eq!(s.health(&r).touchdown, i >= 200, "{i}");
        }
        // Not run (disarmed): not landed.
        s.flew(0.0, None);
        assert!(!s.health(&r).touchdown);
    }

    #[test]
    fn calibration_takes_half_a_second_at_rest() {
        let mut s = Supervisor::new(Limits::new(0.001), 10.0);
        let mut r = Readings {
            gyro: Some([0.0, 0.05, 0.0]),
            tilt_rad: 0.0,
            silent_motor: None,
            pose: true,
            battery_v: 16.0,
        };
        for i in 1..=500 {
            assert_eq!(s.health(&r).calibrated, i >= 500, "{i}");
        }
        r.gyro = Some([0.0, 0.2, 0.0]);
        let h = s.health(&r);
        assert!(!h.at_rest && !h.calibrated);
        r.gyro = None;
        assert!(!s.health(&r).gyro);
        let s = Supervisor::new(Limits::new(0.001), 10.0).calibrated_before();
        let mut s = s;
        r.gyro = Some([0.0; 3]);
        assert!(s.health(&r).calibrated);
    }
}

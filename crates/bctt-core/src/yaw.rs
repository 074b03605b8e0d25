//! The yaw supervisor of [`YawYield`]: when yaw cannot be held, let it go (the body yaw rate is
//! held at zero and yaw settles where the disturbances put it) and take it back at a capture.
//!
//! Yaw yields after `after_s` of being lost (its torque saturated with the error beyond
//! `capture_rad`, or the error beyond `lost_rad`), at once on a body yaw-rate demand beyond
//! `rate_lost` or on a `d_2` drift beyond `drift_lost`, and, with `with_thrust`, while the
//! thrust sits at its cap. A lost yaw is retried once the current wait is over and the
//! reference is within `capture_rad`; a retry that is lost again before it has held for eight
//! base waits doubles the wait (up to 16 base waits). A thrust yield is taken back at a
//! capture once the thrust has been off its cap for `thrust_hold_s`. With `reacquire_rate` it
//! needs no capture: it is taken back once the hold is over (the hold counting only while the
//! thrust is at least [`REACQUIRE_THRUST`] of the cap) and the vehicle is level
//! ([`REACQUIRE_LEVEL`]), through a reference yaw offset by the yaw error then, the offset
//! shrinking to zero at that rate ([`Supervisor::turn`]).
//!
//! The state is a [`Phase`]: tracking, or yielded for one [`Cause`]. A mix such as "yielded
//! for the thrust while tracking" cannot be represented.

use crate::config::YawYield;
use crate::io::Reference;
use bctt_math::MinMax;

/// `T_d` at or above this fraction of the cap counts as the thrust at its cap for the yaw
/// supervisor: the vertical-first sharing keeps `m |u_1d|` inside the cap, so the raw demand
/// alone does not show it.
pub(crate) const THRUST_AT_CAP: f32 = 0.999;

/// What the yaw channel is doing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum YawMode {
    /// Tracking `psi_d`.
    #[default]
    Tracking,
    /// Yielded: body yaw rate held at zero, yaw left to settle where the disturbances put it.
    Yielded,
}

/// Why yaw has yielded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Cause {
    /// The thrust is at its cap and yaw waits for it.
    Thrust,
    /// Yaw was lost: retried after the current wait.
    Lost,
}

/// The supervisor's phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Phase {
    /// Tracking yaw.
    Tracking {
        /// Time yaw has been losing without a break, s.
        losing_s: f32,
        /// After a retry of a lost yaw: the time tracked since, s.
        retry: Option<f32>,
    },
    /// Yielded.
    Yielded {
        /// Time yielded, s; for a thrust yield, the time since the thrust last sat at its cap.
        for_s: f32,
        /// Why.
        cause: Cause,
    },
}

/// The supervisor: its phase and the current wait before a retry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Supervisor {
    /// Tracking or yielded.
    pub phase: Phase,
    /// The current wait before a lost yaw is retried, s.
    retry_s: f32,
    /// The reference yaw's offset while a thrust yield is being taken back at
    /// [`YawYield::reacquire_rate`], rad: zero otherwise.
    offset: f32,
}

/// What the supervisor watches each step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Signals {
    /// The yaw torque saturated.
    pub yaw_saturated: bool,
    /// The thrust is at its cap ([`THRUST_AT_CAP`]).
    pub thrust_at_cap: bool,
    /// Yaw minus its reference, wrapped into [-pi, pi], rad.
    pub yaw_error: f32,
    /// The body yaw rate the Euler-angle stage asked for, rad/s.
    pub yaw_rate_demand: f32,
    /// The body yaw rate that cancelling the attitude observer's `d_2` would ask for, rad/s
    /// (zero without the observer).
    pub yaw_drift: f32,
    /// `cos(phi) cos(theta)` of the measured attitude.
    pub level: f32,
    /// `T_d` is below [`REACQUIRE_THRUST`] of the cap.
    pub thrust_low: bool,
}

/// With [`YawYield::reacquire_rate`], the thrust hold counts only while `T_d` is at or above
/// this fraction of the cap: a thrust cut to brake a climb leaves yaw little torque. With
/// `examples/fast-position.toml`, the mismatch batch on `mocap` (1000 flights) lost 5 without
/// it, 1 at 0.4, and none at 0.5 or 0.6.
pub(crate) const REACQUIRE_THRUST: f32 = 0.5;

/// A thrust yield is taken back at [`YawYield::reacquire_rate`] only while the vehicle is
/// within about 0.3 rad of level (`cos(phi) cos(theta)` at or above this). With the same
/// example, the d2-off batch on `mocap` (200 flights) completed 86.0 % without either
/// condition and 99.5 % at 0.939, 0.955 and 0.969 (about 0.35, 0.3 and 0.25 rad).
pub(crate) const REACQUIRE_LEVEL: f32 = 0.955;

const TRACKING: Phase = Phase::Tracking {
    losing_s: 0.0,
    retry: None,
};

impl Supervisor {
    /// At the start of a flight: yielded when `y` says yaw comes last, tracking otherwise.
    pub fn new(y: Option<&YawYield>) -> Self {
        let phase = match y {
            Some(y) if y.from_start => Phase::Yielded {
                for_s: 0.0,
                cause: Cause::Lost,
            },
            _ => TRACKING,
        };
        Self {
            phase,
            retry_s: y.map_or(0.0, |y| y.retry_s),
            offset: 0.0,
        }
    }

    /// A thrust yield is being taken back at [`YawYield::reacquire_rate`]: the reference yaw
    /// is offset ([`Supervisor::turn`]).
    pub fn turning(&self) -> bool {
        self.offset != 0.0
    }

    /// Turn the reference `r` the stages track while a thrust yield is being taken back
    /// ([`YawYield::reacquire_rate`]): its yaw offset by what is left of the yaw error at the
    /// retake, and the offset's own rate (`rate` rad/s towards zero, less in the last period)
    /// added to its yaw rate. Nothing when there is no offset.
    pub fn turn(&self, y: &YawYield, r: &mut Reference, dt: f32) {
        r.yaw += self.offset;
        r.yaw_rate -= self.offset_step(y, dt) / dt;
    }

    /// What the offset of [`Supervisor::turn`] shrinks by this period, rad: `reacquire_rate`
    /// periods towards zero, no more than is left, with the offset's sign.
    fn offset_step(&self, y: &YawYield, dt: f32) -> f32 {
        self.offset
            .abs()
            .fmin(y.reacquire_rate * dt)
            .copysign(self.offset)
    }

    /// Whether yaw has yielded.
    pub fn yielded(&self) -> bool {
        matches!(self.phase, Phase::Yielded { .. })
    }

    /// The mode of the current phase.
    pub fn mode(&self) -> YawMode {
        if self.yielded() {
            YawMode::Yielded
        } else {
            YawMode::Tracking
        }
    }

    /// One step of `dt` s. Returns true when tracking resumes this step (the caller restarts
    /// the yaw integral).
    pub fn update(&mut self, y: &YawYield, x: &Signals, dt: f32) -> bool {
        match self.phase {
            Phase::Yielded { for_s, cause } => {
                let braking = y.reacquire_rate > 0.0 && x.thrust_low;
                let for_s = match cause {
                    Cause::Thrust if x.thrust_at_cap || braking => 0.0,
                    _ => for_s + dt,
                };
                let waited = match cause {
                    Cause::Thrust => !x.thrust_at_cap && for_s >= y.thrust_hold_s,
                    Cause::Lost => for_s >= self.retry_s,
                };
                // A thrust yield taken back at a rate needs no capture: the reference starts
                // where yaw is and turns back to the reference at `reacquire_rate`.
                let reacquire =
                    cause == Cause::Thrust && y.reacquire_rate > 0.0 && x.level >= REACQUIRE_LEVEL;
                let resume = waited && (reacquire || x.yaw_error.abs() < y.capture_rad);
                if resume && reacquire {
                    self.offset = x.yaw_error;
                }
                self.phase = if resume {
                    Phase::Tracking {
                        losing_s: 0.0,
                        retry: (cause == Cause::Lost).then_some(0.0),
                    }
                } else {
                    Phase::Yielded { for_s, cause }
                };
                resume
            }
            Phase::Tracking { losing_s, retry } => {
                self.track(y, x, losing_s, retry, dt);
                false
            }
        }
    }

    fn track(&mut self, y: &YawYield, x: &Signals, losing_s: f32, retry: Option<f32>, dt: f32) {
        let mut retry = retry.map(|t| t + dt);
        self.offset -= self.offset_step(y, dt);
        // Yaw counts as lost while its torque saturates and its error is beyond capture: a
        // saturation that costs no heading (a full-thrust climb) is no reason to yield.
        let losing = (x.yaw_saturated && x.yaw_error.abs() >= y.capture_rad)
            || x.yaw_error.abs() >= y.lost_rad;
        let mut losing_s = if losing { losing_s + dt } else { 0.0 };
        // A demanded spin beyond `rate_lost`, or a d_2 drift beyond `drift_lost`, is lost at
        // once.
        if x.yaw_rate_demand.abs() >= y.rate_lost || x.yaw_drift.abs() >= y.drift_lost {
            losing_s = y.after_s;
        }
        if retry.is_some_and(|t| t >= 8.0 * y.retry_s) {
            // The retry has held: the wait is back to its base.
            retry = None;
            self.retry_s = y.retry_s;
        }
        self.phase = if y.with_thrust && x.thrust_at_cap && losing_s < y.after_s {
            // Yaw last: the thrust is at its cap, and yaw waits for it.
            Phase::Yielded {
                for_s: 0.0,
                cause: Cause::Thrust,
            }
        } else if losing_s >= y.after_s {
            // A retry that is lost again before it has held waits twice as long.
            if retry.is_some() {
                self.retry_s = (2.0 * self.retry_s).fmin(16.0 * y.retry_s);
            }
            Phase::Yielded {
                for_s: 0.0,
                cause: Cause::Lost,
            }
        } else {
            Phase::Tracking { losing_s, retry }
        };
        if self.yielded() {
            // Yielded, the stages hold yaw wherever it is: no offset is left to turn back.
            self.offset = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::DT;

    const Y: YawYield = YawYield {
        after_s: 0.05,
        retry_s: 0.2,
        capture_rad: 0.1,
        lost_rad: 0.3,
        rate_lost: 2.0,
        drift_lost: f32::MAX,
        with_thrust: true,
        thrust_hold_s: 0.0,
        reacquire_rate: 0.0,
        from_start: false,
    };

    fn signals(yaw_error: f32) -> Signals {
        Signals {
            yaw_saturated: false,
            thrust_at_cap: false,
            yaw_error,
            yaw_rate_demand: 0.0,
            yaw_drift: 0.0,
            level: 1.0,
            thrust_low: false,
        }
    }

    /// The reference turned by `s` ([`Supervisor::turn`]); `None` when it is not turning.
    fn turned(s: &Supervisor, y: &YawYield, r: &Reference) -> Option<Reference> {
        s.turning().then(|| {
            let mut t = *r;
            s.turn(y, &mut t, DT);
            t
        })
    }

    /// Steps until the mode changes (at most `n`); the number of steps taken.
    fn until_change(s: &mut Supervisor, x: &Signals, n: usize) -> Option<usize> {
        until_change_under(&Y, s, x, n)
    }

    /// [`until_change`] under the configuration `y`.
    fn until_change_under(
        y: &YawYield,
        s: &mut Supervisor,
        x: &Signals,
        n: usize,
    ) -> Option<usize> {
        let start = s.mode();
        (1..=n).find(|_| {
            s.update(y, x, DT);
            s.mode() != start
        })
    }

    #[test]
    fn starts_as_configured() {
        assert_eq!(Supervisor::new(None).mode(), YawMode::Tracking);
        assert_eq!(Supervisor::new(Some(&Y)).mode(), YawMode::Tracking);
        let last = YawYield {
            from_start: true,
            ..Y
        };
        assert_eq!(Supervisor::new(Some(&last)).mode(), YawMode::Yielded);
    }

    #[test]
    fn lost_yaw_yields_after_after_s_and_retries_at_a_capture() {
        let mut s = Supervisor::new(Some(&Y));
        // 50 ms beyond lost_rad, then yielded (float sums of 1 ms land on 50 or 51).
        let k = until_change(&mut s, &signals(0.5), 100).unwrap();
        assert!((50..=51).contains(&k), "{k}");
        assert_eq!(
            s.phase,
            Phase::Yielded {
                for_s: 0.0,
                cause: Cause::Lost
            }
        );
        // No retry before the 0.2 s wait, even at a capture; then at once.
        let k = until_change(&mut s, &signals(0.05), 1000).unwrap();
        assert!((199..=201).contains(&k), "{k}");
        assert!(matches!(s.phase, Phase::Tracking { retry: Some(_), .. }));
    }

    #[test]
    fn a_failed_retry_doubles_the_wait_and_a_held_one_resets_it() {
        let mut s = Supervisor::new(Some(&Y));
        until_change(&mut s, &signals(0.5), 100).unwrap();
        until_change(&mut s, &signals(0.0), 1000).unwrap();
        // Lost again at once: the wait doubles to 0.4 s.
        until_change(&mut s, &signals(0.5), 100).unwrap();
        assert!((s.retry_s - 0.4).abs() < 1e-6, "{}", s.retry_s);
        let k = until_change(&mut s, &signals(0.0), 1000).unwrap();
        assert!((399..=401).contains(&k), "{k}");
        // Held for eight base waits (1.6 s): back to 0.2 s.
        assert_eq!(until_change(&mut s, &signals(0.0), 1700), None);
        assert_eq!(s.retry_s, Y.retry_s);
        assert!(matches!(s.phase, Phase::Tracking { retry: None, .. }));
    }

    #[test]
    fn the_thrust_cap_yields_and_its_release_takes_yaw_back_at_once() {
        let mut s = Supervisor::new(Some(&Y));
        let mut x = signals(0.0);
        x.thrust_at_cap = true;
        assert!(!s.update(&Y, &x, DT));
        assert_eq!(
            s.phase,
            Phase::Yielded {
                for_s: 0.0,
                cause: Cause::Thrust
            }
        );
        x.thrust_at_cap = false;
        assert!(s.update(&Y, &x, DT), "resumes without the retry wait");
        assert!(matches!(s.phase, Phase::Tracking { retry: None, .. }));
    }

    #[test]
    fn a_thrust_hold_waits_for_the_thrust_to_stay_off_its_cap() {
        let y = YawYield {
            thrust_hold_s: 0.1,
            ..Y
        };
        let mut s = Supervisor::new(Some(&y));
        let mut x = signals(0.0);
        x.thrust_at_cap = true;
        s.update(&y, &x, DT);
        assert_eq!(s.mode(), YawMode::Yielded);
        // 50 ms off the cap, then back at it: the hold starts again from zero.
        x.thrust_at_cap = false;
        assert_eq!(until_change_under(&y, &mut s, &x, 50), None);
        x.thrust_at_cap = true;
        s.update(&y, &x, DT);
        x.thrust_at_cap = false;
        // 0.1 s off the cap from here, at a capture (float sums of 1 ms land on 100 or 101).
        let k = until_change_under(&y, &mut s, &x, 1000).unwrap();
        assert!((100..=101).contains(&k), "{k}");
        assert!(matches!(s.phase, Phase::Tracking { retry: None, .. }));
        // Off the cap beyond capture: the hold is over, yet yaw waits for the capture.
        let mut s = Supervisor::new(Some(&y));
        x.thrust_at_cap = true;
        s.update(&y, &x, DT);
        x.thrust_at_cap = false;
        x.yaw_error = 0.2;
        assert!(x.yaw_error > y.capture_rad);
        assert_eq!(until_change_under(&y, &mut s, &x, 500), None);
        x.yaw_error = 0.05;
        assert_eq!(until_change_under(&y, &mut s, &x, 2), Some(1));
    }

    #[test]
    fn a_reacquire_rate_takes_a_thrust_yield_back_without_a_capture_and_turns_back() {
        let y = YawYield {
            thrust_hold_s: 0.1,
            reacquire_rate: 0.5,
            ..Y
        };
        let r = Reference {
            yaw: 0.3,
            yaw_rate: 0.2,
            ..Reference::default()
        };
        let mut s = Supervisor::new(Some(&y));
        assert_eq!(turned(&s, &y, &r), None, "no offset while tracking");
        let mut x = signals(1.0);
        x.thrust_at_cap = true;
        s.update(&y, &x, DT);
        assert_eq!(s.mode(), YawMode::Yielded);
        assert_eq!(turned(&s, &y, &r), None, "none while yielded");
        // Off the cap, but braking (T_d below REACQUIRE_THRUST of the cap) or tilted beyond
        // REACQUIRE_LEVEL: the hold does not count, and yaw stays yielded.
        x.thrust_at_cap = false;
        x.thrust_low = true;
        assert_eq!(until_change_under(&y, &mut s, &x, 500), None);
        x.thrust_low = false;
        x.level = 0.9;
        assert_eq!(until_change_under(&y, &mut s, &x, 500), None);
        // Level again, 1 rad off, far beyond capture: taken back at once, the hold having run
        // while tilted. From a fresh yield, after the 0.1 s hold.
        x.level = 1.0;
        assert_eq!(until_change_under(&y, &mut s, &x, 1), Some(1));
        s = Supervisor::new(Some(&y));
        x.thrust_at_cap = true;
        s.update(&y, &x, DT);
        x.thrust_at_cap = false;
        let k = until_change_under(&y, &mut s, &x, 1000).unwrap();
        assert!((100..=101).contains(&k), "{k}");
        // The reference starts at the yaw and turns back at 0.5 rad/s, its rate included.
        let start = turned(&s, &y, &r).unwrap();
        assert_eq!(start.yaw, r.yaw + 1.0);
        assert!((start.yaw_rate - (0.2 - 0.5)).abs() < 1e-4, "{start:?}");
        assert_eq!(start.position, r.position);
        // Tracking the turned reference: after 1 s half of the offset is left (within the
        // f32 sum of 1000 steps of 5e-4 rad), and after 2 s none, the last step no larger
        // than what was left.
        x = signals(0.0);
        for _ in 0..1000 {
            s.update(&y, &x, DT);
        }
        let half = turned(&s, &y, &r).unwrap().yaw - r.yaw;
        assert!((half - 0.5).abs() < 1e-4, "{half}");
        let mut last = None;
        for _ in 0..1100 {
            if let Some(t) = turned(&s, &y, &r) {
                last = Some(t);
            }
            s.update(&y, &x, DT);
        }
        assert_eq!(turned(&s, &y, &r), None);
        let last = last.unwrap();
        assert!(last.yaw_rate <= r.yaw_rate && last.yaw_rate >= r.yaw_rate - 0.5 - 1e-4);
        // A yield while turning drops the offset.
        s.update(&y, &signals(1.0), DT);
        s.offset = 0.7;
        x.thrust_at_cap = true;
        s.update(&y, &x, DT);
        assert_eq!(s.mode(), YawMode::Yielded);
        assert_eq!(turned(&s, &y, &r), None);
    }

    #[test]
    fn a_reacquire_rate_leaves_a_lost_yaw_waiting_for_its_capture() {
        let y = YawYield {
            reacquire_rate: 0.5,
            ..Y
        };
        let mut s = Supervisor::new(Some(&y));
        until_change_under(&y, &mut s, &signals(0.5), 100).unwrap();
        assert_eq!(s.mode(), YawMode::Yielded);
        // Long past the retry wait, beyond capture: still yielded, and no offset.
        assert_eq!(until_change_under(&y, &mut s, &signals(0.5), 2000), None);
        assert_eq!(turned(&s, &y, &Reference::default()), None);
        assert_eq!(until_change_under(&y, &mut s, &signals(0.05), 2), Some(1));
    }

    #[test]
    fn a_spin_demand_beyond_rate_lost_yields_at_once() {
        let mut s = Supervisor::new(Some(&Y));
        let mut x = signals(0.0);
        x.yaw_rate_demand = 2.5;
        s.update(&Y, &x, DT);
        assert_eq!(s.mode(), YawMode::Yielded);
    }

    #[test]
    fn a_drift_beyond_drift_lost_yields_at_once() {
        let y = YawYield {
            drift_lost: 0.05,
            ..Y
        };
        let mut s = Supervisor::new(Some(&y));
        let mut x = signals(0.0);
        x.yaw_drift = 0.04;
        for _ in 0..1000 {
            s.update(&y, &x, DT);
            assert_eq!(s.mode(), YawMode::Tracking, "below drift_lost");
        }
        x.yaw_drift = -0.05;
        s.update(&y, &x, DT);
        assert_eq!(s.mode(), YawMode::Yielded);
    }

    #[test]
    fn a_saturated_torque_on_target_is_no_reason_to_yield() {
        let mut s = Supervisor::new(Some(&Y));
        let mut x = signals(0.05);
        x.yaw_saturated = true;
        assert_eq!(until_change(&mut s, &x, 2000), None);
    }
}

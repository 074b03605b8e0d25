//! Arming and failsafe: one state machine, stepped once a period, for the board and the harness
//! alike (Betaflight `fc/core.c`, `flight/failsafe.c`; PX4's commander).
//!
//! **Arming.** The pilot's arm switch must be seen off, then on. On that edge every pre-arm
//! check runs ([`Refusal`], each named): a gyro present, at rest and calibrated; telemetry from
//! all four ESCs; a fresh pose; the receiver linked; the throttle low; upright within 25 deg;
//! the battery above its minimum. A refused arm stays refused until the switch is cycled again.
//!
//! **In flight.** The kill switch cuts the motors in the period it is seen
//! ([`Command::Off`]). The arm switch off disarms.
//!
//! **Receiver lost** (no channels for 150 ms; the receiver's driver decides, `drivers::crsf`): the
//! vehicle holds its pose for [`Limits::hold_s`] (Betaflight's stage 1 is 1.5 s), then lands at
//! [`Limits::land_rate_mps`] and disarms on touchdown. Channels back for [`Limits::recover_s`]
//! (0.5 s of good frames, Betaflight's figure) give the pilot the vehicle back, in either stage.
//!
//! **Pose lost** (the estimator's pose timeout): the estimate of position drifts within a
//! second, so the vehicle cannot hold a place or land on one. It levels and descends at the land
//! rate on its dead-reckoned vertical speed, and disarms on touchdown; if no touchdown comes in
//! [`Limits::pose_descent_s`] (the time to come down from [`Limits::ceiling_m`] at the land
//! rate, with half again as margin), it cuts the motors, since a descent that long on
//! dead reckoning is no longer one the estimate can vouch for. A pose fresh again for
//! [`Limits::recover_s`] resumes the flight.
//!
//! Touchdown is an input: the caller decides it from what the firmware measures (the
//! harness and the board: the vertical speed near zero with the thrust demand below hover for a
//! while, or the accelerometer's impact).

use core::fmt;

/// A switch reads on above this many microseconds (Betaflight's upper mode range).
pub const SWITCH_ON_US: f32 = 1700.0;
/// A switch reads off below this many microseconds.
pub const SWITCH_OFF_US: f32 = 1300.0;

/// The flight the pilot's mode switch asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Mode {
    /// Hold the pose where it was when the mode was chosen.
    Hold,
    /// Fly the trajectory.
    Trajectory,
}

/// What the pilot commands, from the receiver's channels.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pilot {
    /// Throttle stick, 0 (low) to 1.
    pub throttle: f32,
    /// The arm switch on.
    pub arm: bool,
    /// The kill switch on.
    pub kill: bool,
    /// The mode switch.
    pub mode: Mode,
}

/// Which channel (0-based) carries what: throttle on 3 (AETR), arm on AUX1, mode on AUX2, kill
/// on AUX3, as Betaflight's defaults and most ExpressLRS set-ups have them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelMap {
    /// The throttle channel.
    pub throttle: usize,
    /// The arm switch.
    pub arm: usize,
    /// The mode switch (on: the trajectory; off: hold).
    pub mode: usize,
    /// The kill switch.
    pub kill: usize,
}

impl Default for ChannelMap {
    fn default() -> Self {
        Self {
            throttle: 2,
            arm: 4,
            mode: 5,
            kill: 6,
        }
    }
}

/// The pilot's commands from the 16 channels in microseconds. A switch between
/// [`SWITCH_OFF_US`] and [`SWITCH_ON_US`] (or a channel out of range) reads off, so that only a
/// switch clearly on arms, kills or flies the trajectory; a kill switch in between reads on,
/// the safe side for it.
pub fn pilot(us: &[f32; 16], map: &ChannelMap) -> Pilot {
    let at = |i: usize| us.get(i).copied().unwrap_or(f32::NAN);
    let on = |i: usize| at(i) > SWITCH_ON_US;
    let throttle = ((at(map.throttle) - 1000.0) / 1000.0).clamp(0.0, 1.0);
    Pilot {
        throttle: if throttle.is_finite() { throttle } else { 0.0 },
        arm: on(map.arm),
        // NaN or between the thresholds: on.
        kill: at(map.kill) >= SWITCH_OFF_US || at(map.kill).is_nan(),
        mode: if on(map.mode) {
            Mode::Trajectory
        } else {
            Mode::Hold
        },
    }
}

/// What the firmware measures this period, for the checks and the failsafe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Health {
    /// A gyro answered at boot.
    pub gyro: bool,
    /// The gyro reads the vehicle at rest.
    pub at_rest: bool,
    /// The gyro's bias has settled.
    pub calibrated: bool,
    /// The first motor whose ESC gives no telemetry, if any.
    pub silent_motor: Option<u8>,
    /// The pose is fresh (within the estimator's timeout).
    pub pose: bool,
    /// The tilt from upright, rad.
    pub tilt_rad: f32,
    /// The battery voltage, V.
    pub battery_v: f32,
    /// On the ground.
    pub touchdown: bool,
}

/// The figures the machine works to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// The period it is stepped at, s.
    pub dt_s: f32,
    /// The battery's minimum for arming, V.
    pub battery_min_v: f32,
    /// The largest tilt for arming, rad (25 deg).
    pub max_tilt_rad: f32,
    /// The throttle stick's largest "low", 0 to 1.
    pub throttle_low: f32,
    /// Receiver lost: hold the pose this long before landing, s.
    pub hold_s: f32,
    /// Good frames (or a fresh pose) for this long end a failsafe, s.
    pub recover_s: f32,
    /// The landing's descent rate, m/s.
    pub land_rate_mps: f32,
    /// The highest the vehicle flies, m: what the pose-loss descent allows for.
    pub ceiling_m: f32,
    /// Pose lost: the longest descent on dead reckoning before the motors are cut, s.
    pub pose_descent_s: f32,
}

impl Limits {
    /// Betaflight's and PX4's figures at a period of `dt_s`: a 3S minimum of 10.5 V, 25 deg,
    /// a throttle low below 5 %, 1.5 s of hold, 0.5 s to recover, landing at 0.5 m/s, a 3 m
    /// ceiling and so 9 s of descent on dead reckoning (6 s at 0.5 m/s, and half again).
    pub fn new(dt_s: f32) -> Self {
        let (ceiling_m, land_rate_mps) = (3.0, 0.5);
        Self {
            dt_s,
            battery_min_v: 10.5,
            max_tilt_rad: 25f32.to_radians(),
            throttle_low: 0.05,
            hold_s: 1.5,
            recover_s: 0.5,
            land_rate_mps,
            ceiling_m,
            pose_descent_s: 1.5 * ceiling_m / land_rate_mps,
        }
    }

    /// `s` seconds in whole periods, at least one.
    fn periods(&self, s: f32) -> u32 {
        if self.dt_s > 0.0 && self.dt_s.is_finite() {
            (libm::roundf(s / self.dt_s) as u32).max(1)
        } else {
            1
        }
    }
}

/// Why arming was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Refusal {
    /// The arm switch was on at boot or after a refusal: it must go off first.
    SwitchNotCycled,
    /// No gyro answered.
    NoGyro,
    /// The gyro reads the vehicle moving.
    Moving,
    /// The gyro's bias has not settled.
    NotCalibrated,
    /// A motor's ESC gives no telemetry.
    NoTelemetry(u8),
    /// No fresh pose.
    NoPose,
    /// The receiver is not linked.
    NoReceiver,
    /// The throttle stick is not low.
    ThrottleHigh,
    /// Tilted more than the limit.
    NotUpright,
    /// The battery is below its minimum.
    BatteryLow,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SwitchNotCycled => write!(f, "arming refused: turn the arm switch off first"),
            Self::NoGyro => write!(f, "arming refused: no gyro"),
            Self::Moving => write!(f, "arming refused: not at rest"),
            Self::NotCalibrated => write!(f, "arming refused: gyro not calibrated"),
            Self::NoTelemetry(m) => {
                write!(f, "arming refused: no telemetry from motor {}", m + 1)
            }
            Self::NoPose => write!(f, "arming refused: no pose"),
            Self::NoReceiver => write!(f, "arming refused: receiver not linked"),
            Self::ThrottleHigh => write!(f, "arming refused: throttle not low"),
            Self::NotUpright => write!(f, "arming refused: not upright"),
            Self::BatteryLow => write!(f, "arming refused: battery low"),
        }
    }
}

/// Where the machine is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum State {
    /// Motors off, waiting for the arm switch.
    Disarmed,
    /// Flying as the pilot asks.
    Armed,
    /// Receiver lost: holding the pose (stage 1).
    ReceiverHold,
    /// Receiver lost past the hold: landing (stage 2).
    ReceiverLand,
    /// Pose lost: level, descending on dead reckoning.
    PoseDescent,
    /// Cut by the kill switch or by the pose-loss limit; stays so until the arm switch is off.
    Cut,
}

impl State {
    /// Its name in one word, for logs.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Disarmed => "disarmed",
            Self::Armed => "armed",
            Self::ReceiverHold => "receiver-hold",
            Self::ReceiverLand => "receiver-land",
            Self::PoseDescent => "pose-descent",
            Self::Cut => "cut",
        }
    }
}

/// What the loop does this period.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Command {
    /// Motors off (zero throttle).
    Off,
    /// Fly: hold the pose or the trajectory.
    Fly(Mode),
    /// Hold the pose where the failsafe began.
    Hold,
    /// Land where the failsafe began, descending at this rate, m/s.
    Land(f32),
    /// Level and descend at this rate on dead reckoning, m/s.
    LevelDescend(f32),
}

/// What happened this period, in words for a ground station (MAVLink STATUSTEXT).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Event {
    /// Armed.
    Armed,
    /// Arming refused.
    Refused(Refusal),
    /// Disarmed by the switch.
    Disarmed,
    /// Cut by the kill switch.
    Killed,
    /// The receiver was lost.
    ReceiverLost,
    /// The hold ended; landing.
    Landing,
    /// Landed and disarmed.
    Landed,
    /// The pose was lost.
    PoseLost,
    /// The pose-loss descent ran out: motors cut.
    PoseCut,
    /// A failsafe ended; the pilot has the vehicle again.
    Recovered,
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Armed => write!(f, "armed"),
            Self::Refused(r) => write!(f, "{r}"),
            Self::Disarmed => write!(f, "disarmed"),
            Self::Killed => write!(f, "killed: motors cut"),
            Self::ReceiverLost => write!(f, "failsafe: receiver lost, holding"),
            Self::Landing => write!(f, "failsafe: receiver lost, landing"),
            Self::Landed => write!(f, "failsafe: landed, disarmed"),
            Self::PoseLost => write!(f, "failsafe: pose lost, levelling and descending"),
            Self::PoseCut => write!(f, "failsafe: pose lost too long, motors cut"),
            Self::Recovered => write!(f, "failsafe ended"),
        }
    }
}

/// How much an event matters, as a ground station ranks its messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// Armed, disarmed, a failsafe ended.
    Info,
    /// Arming refused.
    Warning,
    /// Killed, a failsafe, a cut.
    Critical,
}

impl Event {
    /// Its level (MAVLink's STATUSTEXT severity: info, warning, critical).
    pub fn level(&self) -> Level {
        match self {
            Self::Armed | Self::Disarmed | Self::Recovered => Level::Info,
            Self::Refused(_) => Level::Warning,
            _ => Level::Critical,
        }
    }
}

/// One period's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The state after the period.
    pub state: State,
    /// What the loop does.
    pub command: Command,
    /// What happened, if anything.
    pub event: Option<Event>,
}

/// The machine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arming {
    limits: Limits,
    state: State,
    /// The arm switch has been seen off since boot or the last attempt.
    switch_was_off: bool,
    /// Periods in the current failsafe, and of good input toward its end.
    in_failsafe: u32,
    good: u32,
    mode: Mode,
}

impl Arming {
    /// Disarmed, the arm switch not yet seen off.
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            state: State::Disarmed,
            switch_was_off: false,
            in_failsafe: 0,
            good: 0,
            mode: Mode::Hold,
        }
    }

    /// Where it is.
    pub fn state(&self) -> State {
        self.state
    }

    /// The first pre-arm check `pilot` and `health` fail, if any.
    pub fn check(&self, pilot: Option<&Pilot>, health: &Health) -> Option<Refusal> {
        let l = &self.limits;
        let Some(p) = pilot else {
            return Some(Refusal::NoReceiver);
        };
        let battery = health.battery_v >= l.battery_min_v;
        let upright = health.tilt_rad.abs() <= l.max_tilt_rad;
        [
            (!self.switch_was_off, Refusal::SwitchNotCycled),
            (!health.gyro, Refusal::NoGyro),
            (!health.at_rest, Refusal::Moving),
            (!health.calibrated, Refusal::NotCalibrated),
            (
                health.silent_motor.is_some(),
                Refusal::NoTelemetry(health.silent_motor.unwrap_or(0)),
            ),
            (!health.pose, Refusal::NoPose),
            (
                p.throttle > l.throttle_low || p.throttle.is_nan(),
                Refusal::ThrottleHigh,
            ),
            (!upright, Refusal::NotUpright),
            (!battery, Refusal::BatteryLow),
        ]
        .into_iter()
        .find_map(|(failed, r)| failed.then_some(r))
    }

    /// One period: the pilot's commands (`None` while the receiver is lost) and what the
    /// firmware measures.
    pub fn step(&mut self, pilot: Option<Pilot>, health: &Health) -> Step {
        let event = match self.state {
            State::Disarmed => self.disarmed(pilot, health),
            State::Cut => {
                if pilot.is_some_and(|p| !p.arm) {
                    self.to(State::Disarmed);
                    self.switch_was_off = true;
                }
                None
            }
            State::Armed => self.armed(pilot, health),
            State::ReceiverHold | State::ReceiverLand => self.receiver_failsafe(pilot, health),
            State::PoseDescent => self.pose_failsafe(pilot, health),
        };
        Step {
            state: self.state,
            command: self.command(),
            event,
        }
    }

    fn to(&mut self, s: State) {
        self.state = s;
        (self.in_failsafe, self.good) = (0, 0);
    }

    fn command(&self) -> Command {
        let rate = self.limits.land_rate_mps;
        match self.state {
            State::Disarmed | State::Cut => Command::Off,
            State::Armed => Command::Fly(self.mode),
            State::ReceiverHold => Command::Hold,
            State::ReceiverLand => Command::Land(rate),
            State::PoseDescent => Command::LevelDescend(rate),
        }
    }

    fn disarmed(&mut self, pilot: Option<Pilot>, health: &Health) -> Option<Event> {
        let p = pilot?;
        if !p.arm {
            self.switch_was_off = true;
            return None;
        }
        if !self.switch_was_off {
            return None;
        }
        let refusal = self.check(Some(&p), health);
        self.switch_was_off = false;
        match refusal {
            Some(r) => Some(Event::Refused(r)),
            None => {
                self.mode = p.mode;
                self.to(State::Armed);
                Some(Event::Armed)
            }
        }
    }

    /// Kill and disarm, which every armed state obeys while the receiver is heard.
    fn pilot_cuts(&mut self, p: &Pilot) -> Option<Event> {
        if p.kill {
            self.to(State::Cut);
            return Some(Event::Killed);
        }
        if !p.arm {
            self.to(State::Disarmed);
            self.switch_was_off = true;
            return Some(Event::Disarmed);
        }
        None
    }

    fn armed(&mut self, pilot: Option<Pilot>, health: &Health) -> Option<Event> {
        let Some(p) = pilot else {
            self.to(State::ReceiverHold);
            return Some(Event::ReceiverLost);
        };
        if let Some(e) = self.pilot_cuts(&p) {
            return Some(e);
        }
        if !health.pose {
            self.to(State::PoseDescent);
            return Some(Event::PoseLost);
        }
        self.mode = p.mode;
        None
    }

    fn receiver_failsafe(&mut self, pilot: Option<Pilot>, health: &Health) -> Option<Event> {
        self.in_failsafe = self.in_failsafe.saturating_add(1);
        if let Some(p) = pilot {
            if let Some(e) = self.pilot_cuts(&p) {
                return Some(e);
            }
            self.good += 1;
            if self.good >= self.limits.periods(self.limits.recover_s) {
                self.mode = p.mode;
                self.to(State::Armed);
                return Some(Event::Recovered);
            }
        } else {
            self.good = 0;
        }
        if self.state == State::ReceiverLand && health.touchdown {
            self.to(State::Disarmed);
            return Some(Event::Landed);
        }
        let hold = self.limits.periods(self.limits.hold_s);
        if self.state == State::ReceiverHold && self.in_failsafe >= hold {
            self.state = State::ReceiverLand;
            return Some(Event::Landing);
        }
        None
    }

    fn pose_failsafe(&mut self, pilot: Option<Pilot>, health: &Health) -> Option<Event> {
        self.in_failsafe = self.in_failsafe.saturating_add(1);
        if let Some(e) = pilot.as_ref().and_then(|p| self.pilot_cuts(p)) {
            return Some(e);
        }
        self.good = if health.pose { self.good + 1 } else { 0 };
        if self.good >= self.limits.periods(self.limits.recover_s) {
            self.to(State::Armed);
            return Some(Event::Recovered);
        }
        if health.touchdown {
            self.to(State::Disarmed);
            return Some(Event::Landed);
        }
        if self.in_failsafe >= self.limits.periods(self.limits.pose_descent_s) {
            self.to(State::Cut);
            return Some(Event::PoseCut);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f32 = 0.001;

    fn sticks(arm: bool) -> Pilot {
        Pilot {
            throttle: 0.0,
            arm,
            kill: false,
            mode: Mode::Trajectory,
        }
    }

    fn healthy() -> Health {
        Health {
            gyro: true,
            at_rest: true,
            calibrated: true,
            silent_motor: None,
            pose: true,
            tilt_rad: 0.05,
            battery_v: 12.4,
            touchdown: false,
        }
    }

    /// Boot, the switch off, then on: armed.
    fn armed() -> Arming {
        let mut a = Arming::new(Limits::new(DT));
        a.step(Some(sticks(false)), &healthy());
        assert_eq!(
            a.step(Some(sticks(true)), &healthy()).event,
            Some(Event::Armed)
        );
        a
    }

    #[test]
    fn the_channels_make_the_pilots_commands() {
        let mut us = [1500.0; 16];
        us[2] = 1000.0;
        us[4] = 2000.0;
        us[6] = 1000.0;
        let p = pilot(&us, &ChannelMap::default());
        assert_eq!(
            (p.throttle, p.arm, p.kill, p.mode),
            (0.0, true, false, Mode::Hold)
        );
        us[6] = 1500.0;
        assert!(
            pilot(&us, &ChannelMap::default()).kill,
            "a kill switch between reads on"
        );
        us[4] = 1500.0;
        assert!(
            !pilot(&us, &ChannelMap::default()).arm,
            "an arm switch between reads off"
        );
        let nan = pilot(&[f32::NAN; 16], &ChannelMap::default());
        assert_eq!((nan.throttle, nan.arm, nan.kill), (0.0, false, true));
    }

    #[test]
    fn a_switch_on_at_boot_must_be_cycled() {
        let mut a = Arming::new(Limits::new(DT));
        for _ in 0..10 {
            assert_eq!(a.step(Some(sticks(true)), &healthy()).command, Command::Off);
        }
        assert_eq!(a.state(), State::Disarmed);
        assert_eq!(
            a.check(Some(&sticks(true)), &healthy()),
            Some(Refusal::SwitchNotCycled)
        );
        a.step(Some(sticks(false)), &healthy());
        assert_eq!(
            a.step(Some(sticks(true)), &healthy()).event,
            Some(Event::Armed)
        );
    }

    /// Each check refuses by name, and the refusal holds until the switch is cycled.
    #[test]
    fn every_refusal_is_named() {
        type Spoil = fn(&mut Health, &mut Pilot);
        let cases: [(Spoil, Refusal); 8] = [
            (|h, _| h.gyro = false, Refusal::NoGyro),
            (|h, _| h.at_rest = false, Refusal::Moving),
            (|h, _| h.calibrated = false, Refusal::NotCalibrated),
            (|h, _| h.silent_motor = Some(2), Refusal::NoTelemetry(2)),
            (|h, _| h.pose = false, Refusal::NoPose),
            (|_, p| p.throttle = 0.3, Refusal::ThrottleHigh),
            (|h, _| h.tilt_rad = 0.5, Refusal::NotUpright),
            (|h, _| h.battery_v = 9.9, Refusal::BatteryLow),
        ];
        for (spoil, want) in cases {
            let mut a = Arming::new(Limits::new(DT));
            let (mut h, mut p) = (healthy(), sticks(true));
            spoil(&mut h, &mut p);
            a.step(Some(sticks(false)), &h);
            let s = a.step(Some(p), &h);
            assert_eq!(s.event, Some(Event::Refused(want)));
            assert_eq!((s.state, s.command), (State::Disarmed, Command::Off));
            // Fixed, but the switch still on: no arming until it is cycled.
            assert_eq!(a.step(Some(sticks(true)), &healthy()).event, None);
            a.step(Some(sticks(false)), &healthy());
            assert_eq!(
                a.step(Some(sticks(true)), &healthy()).event,
                Some(Event::Armed)
            );
        }
        let a = Arming::new(Limits::new(DT));
        assert_eq!(a.check(None, &healthy()), Some(Refusal::NoReceiver));
        assert_eq!(
            Event::Refused(Refusal::NoTelemetry(2)).to_string(),
            "arming refused: no telemetry from motor 3"
        );
    }

    #[test]
    fn arming_with_the_pose_missing_is_refused_then_accepted() {
        let mut a = Arming::new(Limits::new(DT));
        let no_pose = Health {
            pose: false,
            ..healthy()
        };
        a.step(Some(sticks(false)), &no_pose);
        let s = a.step(Some(sticks(true)), &no_pose);
        assert_eq!(s.event, Some(Event::Refused(Refusal::NoPose)));
        assert_eq!(s.event.unwrap().to_string(), "arming refused: no pose");
        a.step(Some(sticks(false)), &healthy());
        let s = a.step(Some(sticks(true)), &healthy());
        assert_eq!(
            (s.event, s.command),
            (Some(Event::Armed), Command::Fly(Mode::Trajectory))
        );
    }

    #[test]
    fn the_kill_switch_cuts_in_the_period_it_is_seen() {
        let mut a = armed();
        let kill = Pilot {
            kill: true,
            ..sticks(true)
        };
        let s = a.step(Some(kill), &healthy());
        assert_eq!((s.command, s.event), (Command::Off, Some(Event::Killed)));
        // Cut until the arm switch goes off; then arming works again.
        assert_eq!(a.step(Some(sticks(true)), &healthy()).command, Command::Off);
        a.step(Some(sticks(false)), &healthy());
        assert_eq!(
            a.step(Some(sticks(true)), &healthy()).event,
            Some(Event::Armed)
        );
    }

    /// Receiver lost: 1.5 s of hold, then landing, then disarmed on touchdown.
    #[test]
    fn a_lost_receiver_holds_then_lands_and_disarms() {
        let mut a = armed();
        let s = a.step(None, &healthy());
        assert_eq!(
            (s.command, s.event),
            (Command::Hold, Some(Event::ReceiverLost))
        );
        let mut landing_at = None;
        for k in 1..3000 {
            let s = a.step(None, &healthy());
            if s.event == Some(Event::Landing) {
                landing_at = Some(k);
                break;
            }
            assert_eq!(s.command, Command::Hold);
        }
        assert_eq!(landing_at, Some(1500), "1.5 s after the loss at 1 kHz");
        assert_eq!(a.step(None, &healthy()).command, Command::Land(0.5));
        let down = Health {
            touchdown: true,
            ..healthy()
        };
        let s = a.step(None, &down);
        assert_eq!(
            (s.state, s.command, s.event),
            (State::Disarmed, Command::Off, Some(Event::Landed))
        );
    }

    /// The receiver back within 1 s: after 0.5 s of good frames the pilot has it again.
    #[test]
    fn a_receiver_back_within_a_second_resumes() {
        let mut a = armed();
        for _ in 0..400 {
            a.step(None, &healthy());
        }
        for k in 0..500 {
            let s = a.step(Some(sticks(true)), &healthy());
            if k < 499 {
                assert_eq!(s.command, Command::Hold, "{k}");
            } else {
                assert_eq!(
                    (s.event, s.command),
                    (Some(Event::Recovered), Command::Fly(Mode::Trajectory))
                );
            }
        }
        // A flicker of frames does not end it: good frames must be consecutive.
        let mut a = armed();
        for k in 0..1000 {
            let p = (k % 100 != 0).then(|| sticks(true));
            let s = a.step(if k == 0 { None } else { p }, &healthy());
            assert_ne!(s.event, Some(Event::Recovered), "{k}");
        }
    }

    /// Pose lost: level and descend; disarm on touchdown, or cut when the descent runs out.
    #[test]
    fn a_lost_pose_descends_then_disarms_or_cuts() {
        let lost = Health {
            pose: false,
            ..healthy()
        };
        let mut a = armed();
        let s = a.step(Some(sticks(true)), &lost);
        assert_eq!(
            (s.command, s.event),
            (Command::LevelDescend(0.5), Some(Event::PoseLost))
        );
        for _ in 0..2000 {
            a.step(Some(sticks(true)), &lost);
        }
        let down = Health {
            touchdown: true,
            ..lost
        };
        assert_eq!(a.step(Some(sticks(true)), &down).event, Some(Event::Landed));

        let mut a = armed();
        let mut cut = None;
        for k in 0..20_000 {
            if a.step(Some(sticks(true)), &lost).event == Some(Event::PoseCut) {
                cut = Some(k);
                break;
            }
        }
        assert_eq!(
            cut,
            Some(9000),
            "9 s of descent: from 3 m at 0.5 m/s, and half again"
        );
        assert_eq!(a.step(Some(sticks(true)), &lost).command, Command::Off);

        // The pose back for 0.5 s resumes the flight.
        let mut a = armed();
        a.step(Some(sticks(true)), &lost);
        let mut resumed = false;
        for _ in 0..500 {
            resumed |= a.step(Some(sticks(true)), &healthy()).event == Some(Event::Recovered);
        }
        assert!(resumed && a.state() == State::Armed);
    }

    #[test]
    fn the_pilot_can_disarm_or_kill_in_a_failsafe() {
        let mut a = armed();
        let lost = Health {
            pose: false,
            ..healthy()
        };
        a.step(Some(sticks(true)), &lost);
        assert_eq!(
            a.step(Some(sticks(false)), &lost).event,
            Some(Event::Disarmed)
        );
    }
}

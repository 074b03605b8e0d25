//! Scripted pilots (`run --rc`) through the board's arming and failsafe machine
//! (`firmware::arming`, `firmware::supervise`), in process: a vehicle that starts disarmed on
//! the ground, its refusals, the kill switch, the receiver's and the pose's failsafes.

use firmware::arming::{Event, Refusal, State};
use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
use firmware_sim::observe::{Observer, Row};
use firmware_sim::rc::{RcRow, RcScript};
use firmware_sim::sim::{self, FlightResult, Outcome};
use firmware_sim::spec::FlightSpec;
use std::sync::Arc;

/// What each tick of a flight showed.
#[derive(Default)]
struct Seen {
    t: Vec<f64>,
    state: Vec<State>,
    events: Vec<(f64, Event)>,
    refusals: Vec<(f64, Refusal)>,
    volts: Vec<f64>,
    position: Vec<[f64; 3]>,
    reference: Vec<[f64; 3]>,
}

impl Observer for Seen {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        let a = r.arming.expect("in process, the machine is seen");
        self.t.push(r.t);
        self.state.push(a.state);
        if let Some(e) = a.event {
            self.events.push((r.t, e));
        }
        if let Some(f) = a.refusal {
            self.refusals.push((r.t, f));
        }
        self.volts.push(r.v.iter().sum());
        self.position
            .push([r.x.position[0], r.x.position[1], r.x.position[2]]);
        let p = r.reference.position;
        self.reference.push([p[0].into(), p[1].into(), p[2].into()]);
        Ok(())
    }
}

impl Seen {
    fn at(&self, t: f64) -> usize {
        self.t.partition_point(|x| *x < t - 1e-9)
    }
    fn when(&self, e: Event) -> Option<f64> {
        self.events.iter().find(|(_, x)| *x == e).map(|(t, _)| *t)
    }
}

/// A row of the script: the arm switch, the link, the rest centred and low.
fn row(t: f64, arm: bool, kill: bool, link: bool) -> RcRow {
    RcRow {
        t,
        roll: 0.0,
        pitch: 0.0,
        throttle: 0.0,
        yaw: 0.0,
        arm,
        kill,
        trajectory: true,
        link,
    }
}

/// `examples/rc-takeoff.toml` on mocap for `duration` s under `rows`.
fn spec(duration: f64, rows: Vec<RcRow>) -> FlightSpec {
    let a = FlightArgs {
        scenario: "../examples/rc-takeoff.toml".into(),
        pd_gains: "flying".into(),
        duration: Some(duration),
        sensors: Some("mocap".into()),
        ..FlightArgs::default()
    };
    let mut s = flight_spec(&a, ControllerKind::Bcttc).unwrap();
    s.rc = Some(Arc::new(RcScript::from_rows("test", rows)));
    s
}

fn fly(spec: &FlightSpec) -> (FlightResult, Seen) {
    let mut seen = Seen::default();
    let r = sim::fly(spec, &mut seen, &mut |_, _| {}).unwrap();
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.outcome);
    assert_eq!(
        r.metrics.violations.total(),
        0,
        "{:?}",
        r.metrics.violations
    );
    (r, seen)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Armed at 1 s, flying from then on: the rows before `rest`.
fn armed_at_1_s(rest: Vec<RcRow>) -> Vec<RcRow> {
    let mut v = vec![row(0.0, false, false, true), row(1.0, true, false, true)];
    v.extend(rest);
    v
}

#[test]
fn a_flight_starts_disarmed_on_the_ground_and_takes_off_when_armed() {
    let (_, seen) = fly(&spec(12.0, armed_at_1_s(vec![])));
    let armed = seen.when(Event::Armed).unwrap();
    assert!((armed - 1.0).abs() < 1e-9, "{armed}");
    // Disarmed: no voltage on any motor, standing on the gear (6.1 mm of sink).
    let before = seen.at(1.0);
    assert!(seen.volts[..before].iter().all(|v| *v == 0.0));
    assert!(
        seen.position[before - 1][2].abs() < 0.01,
        "{:?}",
        seen.position[before - 1]
    );
    // At rest 0.5 s from the start the gyro is calibrated: the refusals said before the arm
    // attempt were the calibration's and nothing after it.
    assert_eq!(seen.refusals, vec![(0.0, Refusal::NotCalibrated)]);
    // Armed, it flies its hover 1 m up.
    let end = seen.position.last().unwrap();
    assert!(distance(*end, [0.0, 0.0, 1.0]) < 0.1, "{end:?}");
}

#[test]
fn arming_is_refused_without_a_pose_then_accepted() {
    let mut rows = armed_at_1_s(vec![]);
    rows.push(row(2.5, false, false, true));
    rows.push(row(3.0, true, false, true));
    let mut s = spec(5.0, rows);
    s.faults.pose_lost = Some((0.0, 2.0));
    let (_, seen) = fly(&s);
    let refused: Vec<_> = seen
        .events
        .iter()
        .filter(|(_, e)| matches!(e, Event::Refused(_)))
        .collect();
    assert_eq!(refused, vec![&(1.0, Event::Refused(Refusal::NoPose))]);
    assert_eq!(
        Event::Refused(Refusal::NoPose).to_string(),
        "arming refused: no pose"
    );
    assert!((seen.when(Event::Armed).unwrap() - 3.0).abs() < 1e-9);
    // The pose back, the refusal said while disarmed clears.
    // (Calibrated at the 500th period at rest, 0.499 s.)
    assert_eq!(
        seen.refusals,
        vec![(0.0, Refusal::NotCalibrated), (0.499, Refusal::NoPose)]
    );
}

#[test]
fn the_kill_switch_cuts_the_motors_in_the_tick_it_is_seen() {
    let (_, seen) = fly(&spec(12.0, armed_at_1_s(vec![row(10.0, true, true, true)])));
    let k = seen.at(10.0);
    assert!(seen.volts[k - 1] > 0.0);
    assert_eq!(seen.volts[k], 0.0);
    assert_eq!(seen.state[k], State::Cut);
    assert_eq!(seen.when(Event::Killed), Some(10.0));
    assert!(seen.volts[k..].iter().all(|v| *v == 0.0));
    // It falls 1 m and lies on the ground.
    assert!(seen.position.last().unwrap()[2] < 0.0);
}

#[test]
fn receiver_lost_at_30_s_holds_then_lands_and_disarms() {
    let (_, seen) = fly(&spec(
        40.0,
        armed_at_1_s(vec![row(30.0, true, false, false)]),
    ));
    assert_eq!(seen.when(Event::ReceiverLost), Some(30.0));
    let landing = seen.when(Event::Landing).unwrap();
    assert!((landing - 31.5).abs() < 1e-9, "{landing}");
    // The hold: within 2 cm of where the vehicle was when the link went.
    let (from, to) = (seen.at(30.0), seen.at(31.5));
    let held = seen.position[from];
    assert!(seen.position[from..to]
        .iter()
        .all(|p| distance(*p, held) < 0.02));
    // Down at 0.5 m/s from 1 m and disarmed on touchdown within 3 s of it.
    let landed = seen.when(Event::Landed).unwrap();
    assert!(landed > 33.5 && landed < 36.5, "{landed}");
    let k = seen.at(landed);
    assert_eq!(seen.state[k], State::Disarmed);
    assert!(seen.volts[k..].iter().all(|v| *v == 0.0));
    let end = seen.position.last().unwrap();
    assert!(end[2].abs() < 0.01 && distance(*end, held) < 1.1, "{end:?}");
}

#[test]
fn receiver_back_within_1_s_resumes_the_flight() {
    let rows = armed_at_1_s(vec![
        row(30.0, true, false, false),
        row(30.8, true, false, true),
    ]);
    let (_, seen) = fly(&spec(36.0, rows));
    assert_eq!(seen.when(Event::ReceiverLost), Some(30.0));
    // 0.5 s of good frames from 30.8 s.
    let back = seen.when(Event::Recovered).unwrap();
    assert!((back - 31.3).abs() < 2e-3, "{back}");
    assert_eq!(seen.when(Event::Landing), None);
    let k = seen.at(back);
    assert!(seen.state[k..].iter().all(|s| *s == State::Armed));
    // Back on the route: from a second after the recovery, within 1 cm more of the route
    // than the vehicle was in the 10 s before the loss (its hold was where it stood, the
    // route a centimetre or two away, and the height converges slowly).
    let before = (seen.at(20.0)..seen.at(30.0))
        .map(|i| distance(seen.position[i], seen.reference[i]))
        .fold(0.0, f64::max);
    let k = seen.at(back + 1.0);
    for (p, r) in seen.position[k..].iter().zip(&seen.reference[k..]) {
        assert!(
            distance(*p, *r) < before + 0.01,
            "{p:?} {r:?} (before {before})"
        );
    }
}

#[test]
fn pose_lost_at_30_s_levels_descends_and_disarms_on_touchdown() {
    let mut s = spec(45.0, armed_at_1_s(vec![]));
    s.faults.pose_lost = Some((30.0, f64::INFINITY));
    let (_, seen) = fly(&s);
    // The estimator's timeout is 0.5 s after the last fix.
    let lost = seen.when(Event::PoseLost).unwrap();
    assert!(lost > 30.4 && lost < 30.6, "{lost}");
    // Down on dead reckoning, level (within 0.1 m of the loss point across), disarmed on
    // touchdown well before the 9 s cut.
    let landed = seen.when(Event::Landed).unwrap();
    assert!(landed < lost + 6.0, "{landed}");
    assert_eq!(seen.when(Event::PoseCut), None);
    let at_loss = seen.position[seen.at(lost)];
    let end = *seen.position.last().unwrap();
    let across = ((end[0] - at_loss[0]).powi(2) + (end[1] - at_loss[1]).powi(2)).sqrt();
    assert!(
        across < 0.1 && end[2].abs() < 0.01,
        "{end:?} from {at_loss:?}"
    );
    let k = seen.at(landed);
    assert!(seen.volts[k..].iter().all(|v| *v == 0.0));
}

#[test]
fn a_flight_without_a_script_starts_armed_at_t_0() {
    let a = FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        duration: Some(2.0),
        ..FlightArgs::default()
    };
    let s = flight_spec(&a, ControllerKind::Bcttc).unwrap();
    let mut seen = Seen::default();
    sim::fly(&s, &mut seen, &mut |_, _| {}).unwrap();
    assert!(seen.state.iter().all(|s| *s == State::Armed));
    // Armed before the first tick, said with it.
    assert_eq!(seen.events, vec![(0.0, Event::Armed)]);
    assert!(seen.refusals.is_empty());
    assert!(seen.volts[0] > 0.0);
}

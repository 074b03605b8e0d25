//! The wire: random bytes never panic the decoder, messages round-trip bit for bit, and the
//! firmware's side of the link keeps its fault policy (hold through gaps, latch zero throttle
//! after the link timeout).

use bctt_core::{Bctt, Measurement, NominalModel, PaperTrajectory};
use firmware::replay::{replay_config, KeptDuty, ReplayedBattery, ReplayedState, REPLAY_DT_S};
use firmware::wire::{
    self, Answer, Deframer, Inputs, Node, Samples, Status, ToFirmware, ToHost, WireError,
    LINK_TIMEOUT_S, MAX_FRAME,
};
use firmware::{Fault, FlightLoop, LinkFault};
use proptest::prelude::*;

type Loop = FlightLoop<Bctt, KeptDuty, ReplayedState, ReplayedBattery, PaperTrajectory, 4>;

struct NoDelay;
impl embedded_hal::delay::DelayNs for NoDelay {
    fn delay_ns(&mut self, _: u32) {}
}

/// The paper flight's firmware, armed at the start of the curve.
fn flight() -> (Loop, Node, Measurement) {
    let h = NominalModel::consistent().hover();
    let start = Measurement::at_rest([0.0, 0.0, 0.0], h.w, h.we);
    let cfg = replay_config().expect("the replay configuration is valid");
    // Built without the identification features (`cargo test -p firmware`), the loop refuses
    // `robust-id` (`Fault::Unbuilt`): the wire is tested on its gains with them off.
    let cfg = if cfg!(all(feature = "back-emf", feature = "drag-identification")) {
        cfg
    } else {
        let mut o = *cfg.options();
        (o.back_emf_identification, o.drag_identification) = (None, None);
        bctt_core::Config::try_new(*cfg.model(), *cfg.gains(), o, cfg.dt()).unwrap()
    };
    let mut fw = FlightLoop::new(
        Bctt::new(cfg, &start),
        [KeptDuty::default(); 4],
        ReplayedState::default(),
        ReplayedBattery(0.0),
        PaperTrajectory,
        REPLAY_DT_S,
    );
    fw.arm(&mut NoDelay, 0)
        .expect("kept duties cannot fail, and the image flies the configuration");
    (fw, Node::new(REPLAY_DT_S, false), start)
}

fn inputs(tick: u32, m: Measurement) -> Inputs {
    Inputs {
        tick,
        supply_v: 14.8,
        samples: Samples::State(m),
        skip: false,
        unanswered: 0,
    }
}

fn answer(reply: ToHost) -> Answer {
    match reply {
        ToHost::Answer(a) => a,
        other => panic!("expected an answer, got {other:?}"),
    }
}

/// The link timeout in periods at the replay's 1 kHz: 20.
fn timeout_ticks() -> u32 {
    (LINK_TIMEOUT_S / REPLAY_DT_S).ceil() as u32
}

#[test]
fn a_gap_is_flown_on_held_duties_and_counted() {
    let (mut fw, mut node, m) = flight();
    let first = answer(node.tick(&mut fw, &inputs(0, m)));
    assert_ne!(
        first.duties, [0; 4],
        "the hovering vehicle is commanded some throttle"
    );
    // Ticks 1..=3 never arrive.
    let a = answer(node.tick(&mut fw, &inputs(4, m)));
    assert_eq!(node.missed, 3);
    assert_eq!(fw.ticks(), 5);
    assert_eq!(fw.missed(), 3);
    assert_eq!(a.fault, None);
}

#[test]
fn a_silent_link_latches_zero_throttle_at_the_timeout_and_not_before() {
    let n = timeout_ticks();
    assert_eq!(n, 20);
    let (mut fw, mut node, m) = flight();
    answer(node.tick(&mut fw, &inputs(0, m)));
    // A gap one period short of the timeout is held.
    let a = answer(node.tick(&mut fw, &inputs(n, m)));
    assert_eq!(a.fault, None);
    // A gap of the timeout latches.
    let a = answer(node.tick(&mut fw, &inputs(2 * n + 1, m)));
    assert_eq!(a.fault, Some(Fault::Link(LinkFault::NoInputs)));
    assert_eq!(a.status, Status::Faulted);
    assert_eq!(a.duties, [0; 4]);
    assert!(fw.escs().iter().all(|e| e.0 == 0));
}

#[test]
fn a_board_timer_with_nothing_received_latches_after_the_timeout() {
    let (mut fw, mut node, m) = flight();
    answer(node.tick(&mut fw, &inputs(0, m)));
    for _ in 0..timeout_ticks() - 1 {
        node.silent_period(&mut fw);
    }
    assert_eq!(fw.fault(), None);
    node.silent_period(&mut fw);
    assert_eq!(fw.fault(), Some(Fault::Link(LinkFault::NoInputs)));
}

#[test]
fn answers_that_do_not_arrive_latch_once_the_simulator_reports_the_timeout() {
    let (mut fw, mut node, m) = flight();
    let mut i = inputs(0, m);
    i.unanswered = (timeout_ticks() - 1) as u16;
    assert_eq!(answer(node.tick(&mut fw, &i)).fault, None);
    i.tick = 1;
    i.unanswered += 1;
    let a = answer(node.tick(&mut fw, &i));
    assert_eq!(a.fault, Some(Fault::Link(LinkFault::Unheard)));
    assert_eq!(a.duties, [0; 4]);
}

#[test]
fn a_stale_tick_or_the_wrong_samples_are_refused_and_change_nothing() {
    let (mut fw, mut node, m) = flight();
    answer(node.tick(&mut fw, &inputs(0, m)));
    let before = (fw.ticks(), fw.escs().map(|e| e.0));
    assert_eq!(
        node.tick(&mut fw, &inputs(0, m)),
        ToHost::Rejected(WireError::Stale)
    );
    let mut other = inputs(1, m);
    other.samples = Samples::Sensors {
        imu: Default::default(),
        pose: None,
        telemetry: [0.0; 4],
    };
    assert_eq!(
        node.tick(&mut fw, &other),
        ToHost::Rejected(WireError::Samples)
    );
    assert_eq!((fw.ticks(), fw.escs().map(|e| e.0)), before);
    assert_eq!(node.rejected, 2);
    assert_eq!(fw.fault(), None);
}

#[test]
fn a_skipped_period_holds_the_duties() {
    let (mut fw, mut node, m) = flight();
    let a = answer(node.tick(&mut fw, &inputs(0, m)));
    let mut skip = inputs(1, m);
    skip.skip = true;
    let b = answer(node.tick(&mut fw, &skip));
    assert_eq!((a.status, b.status), (Status::Flying, Status::Missed));
    assert_eq!(b.duties, a.duties);
    assert_eq!(fw.missed(), 1);
    assert_eq!(node.missed, 0, "a jitter skip is not a link gap");
}

fn measurement() -> impl Strategy<Value = Measurement> {
    proptest::collection::vec(any::<u32>(), 20).prop_map(|w| {
        let f = |i: usize| f32::from_bits(w[i]);
        Measurement {
            position: [f(0), f(1), f(2)],
            velocity: [f(3), f(4), f(5)],
            euler: [f(6), f(7), f(8)],
            rates: [f(9), f(10), f(11)],
            prop: [f(12), f(13), f(14), f(15)],
            motor: [f(16), f(17), f(18), f(19)],
        }
    })
}

fn bits(m: &Measurement) -> Vec<u32> {
    m.position
        .iter()
        .chain(&m.velocity)
        .chain(&m.euler)
        .chain(&m.rates)
        .chain(&m.prop)
        .chain(&m.motor)
        .map(|v| v.to_bits())
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(10_000))]

    /// Any bytes at all: the decoder returns a message or a typed error, never panics, and
    /// stays ready for the next frame.
    #[test]
    fn random_bytes_never_panic_the_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..2 * MAX_FRAME)) {
        let mut to_fw = Deframer::default();
        let mut to_host = Deframer::default();
        for &b in &bytes {
            let _ = to_fw.push::<ToFirmware>(b);
            let _ = to_host.push::<ToHost>(b);
        }
        // After the garbage, a delimiter and a good frame decode.
        let good = ToHost::Ready { fingerprint: 7 };
        let mut out = [0u8; MAX_FRAME];
        let n = wire::encode(&good, &mut out).unwrap();
        let _ = to_host.push::<ToHost>(0);
        let mut last = None;
        for &b in &out[..n] {
            if let Some(r) = to_host.push::<ToHost>(b) {
                last = Some(r);
            }
        }
        prop_assert_eq!(last, Some(Ok(good)));
    }

    /// Every input frame round-trips bit for bit, NaNs and infinities included.
    #[test]
    fn inputs_round_trip(m in measurement(), tick in any::<u32>(), supply in any::<u32>(), unanswered in any::<u16>(), skip in any::<bool>()) {
        let msg = ToFirmware::Tick(Inputs {
            tick,
            supply_v: f32::from_bits(supply),
            samples: Samples::State(m),
            skip,
            unanswered,
        });
        let mut out = [0u8; MAX_FRAME];
        let n = wire::encode(&msg, &mut out).unwrap();
        prop_assert_eq!(out[n - 1], 0);
        prop_assert!(out[..n - 1].iter().all(|&b| b != 0));
        let got: ToFirmware = wire::decode(&mut out[..n - 1]).unwrap();
        let ToFirmware::Tick(i) = got else { panic!("not a tick") };
        let Samples::State(g) = i.samples else { panic!("not a state") };
        prop_assert_eq!(bits(&g), bits(&m));
        prop_assert_eq!((i.tick, i.supply_v.to_bits(), i.unanswered, i.skip), (tick, supply, unanswered, skip));
    }
}

//! The loop's sensor policy in a simulated flight: an IMU that is not ready for a few periods
//! is flown through on held commands; one silent past its limit latches the fault by name.

use firmware::sensor::{Error, ErrorKind, Sensor, StateSource};
use firmware::wire::{Answer, Inbox, Inputs, Node, Samples, ToHost, WireError};
use firmware::{FlightLoop, SensingError};
use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
use firmware_sim::hal::{SimBattery, SimClock, SimEsc, SimSource};
use firmware_sim::sim::{self, AnyController, Backend, Outcome};
use firmware_sim::spec::FlightSpec;

/// The simulated sensors, with the IMU not ready for `periods` periods from tick `from`.
struct Dropout {
    inner: SimSource,
    tick: u32,
    from: u32,
    periods: u32,
}

impl StateSource for Dropout {
    type Error = SensingError;
    fn read(&mut self) -> Result<bctt_core::Measurement, SensingError> {
        let t = self.tick;
        self.tick += 1;
        if (self.from..self.from + self.periods).contains(&t) {
            return Err(SensingError::Read {
                sensor: Sensor::Imu,
                kind: ErrorKind::NotReady,
            });
        }
        self.inner.read()
    }
    fn thrust_factor(&self) -> Option<f32> {
        self.inner.thrust_factor()
    }
    fn drag_factor(&self) -> Option<f32> {
        self.inner.drag_factor()
    }
}

impl Inbox for Dropout {
    fn deposit(&mut self, samples: &Samples) -> Result<(), WireError> {
        self.inner.deposit(samples)
    }
}

/// The firmware of `spec` on [`Dropout`] sensors, behind the same [`Node`] as the harness's.
struct Firmware {
    fw: FlightLoop<AnyController, SimEsc, Dropout, SimBattery, firmware_sim::spec::Traj, 64>,
    node: Node,
}

impl Backend for Firmware {
    fn exchange(&mut self, inputs: &Inputs) -> Result<Option<Answer>, firmware_sim::SimError> {
        match self.node.tick(&mut self.fw, inputs) {
            ToHost::Answer(a) => Ok(Some(a)),
            other => panic!("{other:?}"),
        }
    }
}

fn spec() -> FlightSpec {
    let a = FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        duration: Some(40.0),
        no_disturbances: true,
        sensors: Some("mocap".into()),
        ..FlightArgs::default()
    };
    flight_spec(&a, ControllerKind::Bcttc).unwrap()
}

/// Fly the paper flight on `mocap` for 40 s with the IMU not ready for `periods` periods
/// from 30 s; the result and the periods the firmware held.
fn fly_result(periods: u32) -> (sim::FlightResult, u32) {
    let spec = spec();
    let dt = 1.0 / spec.rate_hz;
    let source = Dropout {
        inner: sim::build_source(&spec, dt).unwrap(),
        tick: 0,
        from: 30_000,
        periods,
    };
    let mut fw = FlightLoop::new(
        sim::build_controller(&spec, dt as f32).unwrap(),
        [SimEsc::default(); 4],
        source,
        SimBattery {
            volts: spec.battery_v as f32,
        },
        spec.trajectory.clone(),
        dt as f32,
    );
    fw.arm(&mut SimClock::default(), spec.arm_ms).unwrap();
    let mut firmware = Firmware {
        fw,
        node: Node::new(dt as f32, true),
    };
    let r = sim::fly_with(&spec, &mut firmware, &mut (), &mut |_, _| {}).unwrap();
    (r, firmware.fw.held())
}

fn fly(periods: u32) -> (Outcome, u32) {
    let (r, held) = fly_result(periods);
    (r.outcome, held)
}

#[test]
fn an_imu_not_ready_for_three_periods_in_flight_is_flown_through() {
    let (outcome, held) = fly(3);
    assert_eq!(outcome, Outcome::Completed);
    assert_eq!(held, 3);
}

#[test]
fn an_imu_not_ready_past_its_limit_latches_the_named_fault() {
    let limit = (firmware::IMU_MISS_LIMIT_S * 1000.0).round() as u32;
    let (outcome, held) = fly(limit + 1);
    assert_eq!(held, limit, "the periods within the limit were held");
    match outcome {
        Outcome::Diverged { t_s, reason, .. } => {
            assert!(
                reason.contains("Sensor(SensorFault { sensor: Imu, kind: NotReady })"),
                "{reason}"
            );
            // Latched in the period after the limit: 30 s plus five periods.
            assert!((t_s - 30.005).abs() < 1.5e-3, "{t_s}");
        }
        o => panic!("{o:?}"),
    }
}

/// The wrapper is the only difference: with no dropout the flight is the harness's own, bit
/// for bit (the same IAE as `sim::fly`); with three periods held, the IAE of x, y and z moves
/// by at most 0.05 % and yaw's (0.06 rad s) by 0.23 % (measured): bounded at 0.5 %, about
/// twice the largest.
#[test]
fn without_a_dropout_the_flight_is_the_harness_flight() {
    let spec = spec();
    let plain = sim::fly(&spec, &mut (), &mut |_, _| {}).unwrap();
    let (same, held) = fly_result(0);
    assert_eq!(held, 0);
    assert_eq!(same.outcome, plain.outcome);
    assert_eq!(same.metrics.iae, plain.metrics.iae);
    let (dropped, _) = fly_result(3);
    for (a, b) in dropped.metrics.iae.iter().zip(plain.metrics.iae) {
        assert!((a / b - 1.0).abs() < 5e-3, "{a} {b}");
    }
    assert_eq!(SensingError::PoseLost.sensor(), Sensor::Pose);
}

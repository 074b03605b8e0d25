//! The loop on its own sensors: an IMU, a pose source and ESC telemetry through the estimator.
//! A vehicle at rest in hover, read by exact sensors; then each way a sensor fails.

use bctt_core::reference::Hover;
use bctt_core::{Bctt, Config, Gains, Measurement, NominalModel, Options};
use embedded_hal::pwm::{ErrorType, SetDutyCycle};
use firmware::estimator::{self, ImuSample, PoseFix, RotorModel};
use firmware::sensor::{ErrorKind, Sensor};
use firmware::{
    BatterySensor, Estimated, Fault, FlightLoop, Imu, MotorTelemetry, PoseSource, SensorFault,
};
use std::convert::Infallible;

struct Pwm(u16);
impl ErrorType for Pwm {
    type Error = Infallible;
}
impl SetDutyCycle for Pwm {
    fn max_duty_cycle(&self) -> u16 {
        1000
    }
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        self.0 = duty;
        Ok(())
    }
}

/// An IMU reading `sample`, or failing with a bus error.
struct TestImu {
    sample: ImuSample,
    fail: bool,
}
impl Imu for TestImu {
    type Error = ErrorKind;
    fn read(&mut self) -> Result<ImuSample, ErrorKind> {
        if self.fail {
            Err(ErrorKind::Bus)
        } else {
            Ok(self.sample)
        }
    }
}

/// A pose fix every `every` ticks (never when zero).
struct TestPose {
    fix: PoseFix,
    every: u32,
    tick: u32,
}
impl PoseSource for TestPose {
    type Error = Infallible;
    fn read(&mut self) -> Result<Option<PoseFix>, Infallible> {
        self.tick += 1;
        Ok((self.every > 0 && self.tick % self.every == 0).then_some(self.fix))
    }
}

struct TestTelemetry([f32; 4]);
impl MotorTelemetry for TestTelemetry {
    type Error = Infallible;
    fn read(&mut self) -> Result<[f32; 4], Infallible> {
        Ok(self.0)
    }
}

struct Battery;
impl BatterySensor for Battery {
    type Error = Infallible;
    fn voltage(&mut self) -> Result<f32, Infallible> {
        Ok(14.8)
    }
}

type Sensors = Estimated<TestImu, TestPose, TestTelemetry, 12>;
type Loop = FlightLoop<Bctt, Pwm, Sensors, Battery, Hover, 8>;

const AT: [f32; 3] = [0.0, 0.0, 1.0];

fn flight_loop(pose_every: u32) -> Loop {
    let model = NominalModel::consistent();
    let h = model.hover();
    let rotor = RotorModel {
        n: model.n,
        r: model.r,
        eta: model.eta,
        k: model.k,
        c: model.c,
        ir: model.ir,
    };
    let est = estimator::Estimator::new(
        estimator::Config::mocap(1e-3, model.g, rotor),
        &estimator::Start {
            position: AT,
            motor: [h.we; 4],
            ..Default::default()
        },
    )
    .unwrap();
    let imu = TestImu {
        sample: ImuSample {
            gyro: [0.0; 3],
            accel: [0.0, 0.0, model.g],
        },
        fail: false,
    };
    let pose = TestPose {
        fix: PoseFix {
            position: AT,
            euler: [0.0; 3],
        },
        every: pose_every,
        tick: 0,
    };
    let sensors = Estimated::new(imu, pose, TestTelemetry([h.we; 4]), est);
    let meas = Measurement::at_rest(AT, h.w, h.we);
    let cfg = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3).unwrap();
    let mut fl = FlightLoop::new(
        Bctt::new(cfg, &meas),
        [0, 1, 2, 3].map(|_| Pwm(7)),
        sensors,
        Battery,
        Hover {
            position: AT,
            yaw: 0.0,
        },
        1e-3,
    );
    struct NoDelay;
    impl embedded_hal::delay::DelayNs for NoDelay {
        fn delay_ns(&mut self, _: u32) {}
    }
    fl.arm(&mut NoDelay, 1).unwrap();
    fl
}

fn sensor_fault(sensor: Sensor, kind: ErrorKind) -> Option<Fault> {
    Some(Fault::Sensor(SensorFault { sensor, kind }))
}

#[test]
fn exact_sensors_at_hover_hold_hover() {
    let mut fl = flight_loop(10);
    for _ in 0..2000 {
        let rep = fl.tick();
        assert!(rep.fault.is_none(), "{rep:?}");
        let m = rep.measurement.unwrap();
        // The estimate of a vehicle at rest read by exact sensors stays on it: position to
        // 1e-4 m (f32 integration over 2 s), propellers at their hover speed to 0.5 rad/s (the
        // estimate integrates (14)-(16) from the telemetry; the controller's hover figure is its
        // own steady state of the same model).
        for (p, at) in m.position.iter().zip(AT) {
            assert!((p - at).abs() < 1e-4, "{m:?}");
        }
        let hw = NominalModel::consistent().hover().w;
        assert!(m.prop.iter().all(|w| (w - hw).abs() < 0.5), "{m:?}");
    }
    assert!(fl.escs().iter().all(|e| e.0 > 0));
}

#[test]
fn a_pose_fix_that_stops_latches_a_timeout_within_half_a_second() {
    let mut fl = flight_loop(0);
    let mut at = None;
    for k in 0..1000u32 {
        let rep = fl.tick();
        if rep.fault.is_some() {
            at = Some(k);
            assert_eq!(rep.fault, sensor_fault(Sensor::Pose, ErrorKind::Timeout));
            break;
        }
    }
    // Ticks 0..500 run on the IMU alone (0.5 s at 1 kHz); tick 500 latches.
    assert_eq!(at, Some(500));
    assert!(
        fl.escs().iter().all(|e| e.0 == 0),
        "zero throttle once latched"
    );
    let rep = fl.tick();
    assert!(rep.output.is_none() && rep.fault.is_some());
}

#[test]
fn a_repeated_imu_error_or_a_refused_sample_latches_zero_throttle() {
    let mut fl = flight_loop(10);
    assert!(fl.tick().fault.is_none());
    fl.sensors_mut().imu_mut().fail = true;
    // One bus error misses the period on the duties held; the second in a row latches.
    let held = fl.tick();
    assert!(held.fault.is_none(), "{held:?}");
    assert_eq!(held.held.map(|h| h.sensor), Some(Sensor::Imu));
    assert!(fl.escs().iter().all(|e| e.0 > 0), "held, not cut");
    assert_eq!(fl.tick().fault, sensor_fault(Sensor::Imu, ErrorKind::Bus));
    assert!(fl.escs().iter().all(|e| e.0 == 0));

    let mut fl = flight_loop(10);
    assert!(fl.tick().fault.is_none());
    let before = *fl.sensors_mut().estimator().last();
    fl.sensors_mut().imu_mut().sample.gyro[1] = f32::NAN;
    assert_eq!(
        fl.tick().fault,
        sensor_fault(Sensor::Imu, ErrorKind::Invalid)
    );
    assert_eq!(
        *fl.sensors_mut().estimator().last(),
        before,
        "the estimate is kept as it was"
    );
    assert!(fl.escs().iter().all(|e| e.0 == 0));
}

/// One fix, 5 cm off, arriving at tick `at` with the age the source gives (`None`: unknown).
struct OneFix {
    tick: u32,
    at: u32,
    age_s: Option<f32>,
}
impl PoseSource for OneFix {
    type Error = Infallible;
    fn read(&mut self) -> Result<Option<PoseFix>, Infallible> {
        self.tick += 1;
        Ok((self.tick == self.at).then_some(PoseFix {
            position: [0.05, 0.0, 1.0],
            euler: [0.0; 3],
        }))
    }
    fn age_s(&self) -> Option<f32> {
        self.age_s
    }
}

/// The estimate after 40 ticks at hover with [`OneFix`], and the fixes counted late.
fn one_fix(at: u32, age_s: Option<f32>) -> ([f32; 3], u32) {
    use firmware::StateSource;
    let model = NominalModel::consistent();
    let h = model.hover();
    let rotor = firmware::estimated::rotor_model(&model);
    let cfg = estimator::Config::mocap(1e-3, model.g, rotor);
    assert_eq!(cfg.pose_delay_ticks, 10, "the mocap horizon is 10 ms");
    let start = estimator::Start {
        position: AT,
        motor: [h.we; 4],
        ..Default::default()
    };
    let imu = TestImu {
        sample: ImuSample {
            gyro: [0.0; 3],
            accel: [0.0, 0.0, model.g],
        },
        fail: false,
    };
    let pose = OneFix { tick: 0, at, age_s };
    let est = estimator::Estimator::new(cfg, &start).unwrap();
    let mut s: Estimated<_, _, _, 12> = Estimated::new(imu, pose, TestTelemetry([h.we; 4]), est);
    let mut last = [0.0; 3];
    for _ in 0..40 {
        last = s.read().unwrap().position;
    }
    (last, s.late_fixes())
}

/// A fix whose age the link knows is fused at the instant it describes: one 3 ms old waits
/// the 7 ms to the estimator's 10 ms horizon, and the estimate is then the one of the same fix
/// arriving 7 ms later as old as the horizon, bit for bit; one 15 ms old is fused at once,
/// late, and counted.
#[test]
fn a_fix_of_known_age_is_fused_at_the_horizon() {
    let (held, late) = one_fix(5, Some(0.003));
    let (plain, _) = one_fix(12, None);
    assert_eq!((held, late), (plain, 0));
    // Not fused when it came: that estimate differs.
    assert_ne!(held, one_fix(5, None).0);
    let (old, late) = one_fix(5, Some(0.015));
    assert_eq!((old, late), (one_fix(5, None).0, 1));
    // As old as the horizon: at once, on time.
    assert_eq!(one_fix(5, Some(0.010)), (one_fix(5, None).0, 0));
}

//! The flight loop against mock hardware: arming, volts to duty, and every failure latching a
//! fault with zero throttle.

use bctt_core::reference::Hover;
use bctt_core::{Bctt, Config, Gains, Measurement, NominalModel, Options, Signal, StepError};
use embedded_hal::delay::DelayNs;
use embedded_hal::pwm::{ErrorKind, ErrorType, SetDutyCycle};
use firmware::sensor::ErrorKind as SensorErrorKind;
use firmware::{volts_to_duty, BatteryFault, BatterySensor, Fault, FlightLoop, StateSource};

#[derive(Debug)]
struct PwmError;
impl embedded_hal::pwm::Error for PwmError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Other
    }
}

/// A channel that records its duty and can be told to fail.
struct Pwm {
    duty: u16,
    fail: bool,
}
impl ErrorType for Pwm {
    type Error = PwmError;
}
impl SetDutyCycle for Pwm {
    fn max_duty_cycle(&self) -> u16 {
        1000
    }
    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), PwmError> {
        if self.fail {
            return Err(PwmError);
        }
        self.duty = duty;
        Ok(())
    }
}

/// A driver error of its own type, as a real driver has.
#[derive(Debug)]
struct BusError;
impl firmware::sensor::Error for BusError {
    fn kind(&self) -> SensorErrorKind {
        SensorErrorKind::Bus
    }
}

/// The state, or a bus error when `fail` is set.
struct Sensors(Measurement, bool);
impl StateSource for Sensors {
    type Error = BusError;
    fn read(&mut self) -> Result<Measurement, BusError> {
        if self.1 {
            return Err(BusError);
        }
        Ok(self.0)
    }
}

/// A voltage, or a timeout when it is `None`.
struct Battery(Option<f32>);
impl BatterySensor for Battery {
    type Error = SensorErrorKind;
    fn voltage(&mut self) -> Result<f32, SensorErrorKind> {
        self.0.ok_or(SensorErrorKind::Timeout)
    }
}

#[derive(Default)]
struct Clock(u64);
impl DelayNs for Clock {
    fn delay_ns(&mut self, ns: u32) {
        self.0 += u64::from(ns);
    }
}

type Loop = FlightLoop<Bctt, Pwm, Sensors, Battery, Hover, 8>;

fn flight_loop() -> Loop {
    flight_loop_failing(None)
}

/// A loop whose ESC `fail` (if any) refuses every write.
fn flight_loop_failing(fail: Option<usize>) -> Loop {
    let model = NominalModel::consistent();
    let h = model.hover();
    let meas = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
    let cfg = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3).unwrap();
    loop_of(Bctt::new(cfg, &meas), meas, fail)
}

/// A loop of `controller` holding a hover at 1 m, its sensors reading `meas` always, on a
/// full battery; its ESC `fail` (if any) refuses every write.
fn loop_of(controller: Bctt, meas: Measurement, fail: Option<usize>) -> Loop {
    let escs = [0, 1, 2, 3].map(|i| Pwm {
        duty: 7,
        fail: fail == Some(i),
    });
    FlightLoop::new(
        controller,
        escs,
        Sensors(meas, false),
        Battery(Some(14.8)),
        Hover {
            position: [0.0, 0.0, 1.0],
            yaw: 0.0,
        },
        1e-3,
    )
}

#[test]
fn nothing_flies_before_arming_and_arming_holds_zero_throttle() {
    let mut fl = flight_loop();
    let rep = fl.tick();
    assert!(rep.output.is_none());
    assert!(
        fl.escs().iter().all(|e| e.duty == 0),
        "disarmed ticks command zero"
    );
    let mut clock = Clock::default();
    fl.arm(&mut clock, 250).unwrap();
    assert_eq!(
        clock.0, 250_000_000,
        "250 ms of zero throttle through DelayNs"
    );
    assert!(fl.is_armed());
    let rep = fl.tick();
    let out = rep.output.expect("armed ticks fly");
    // Hover: about 8.5 V of a 14.8 V battery on a 1000-step timer.
    for (i, e) in fl.escs().iter().enumerate() {
        assert_eq!(e.duty, volts_to_duty(out.voltages[i], 14.8, 1000));
        assert!(
            (e.duty as f32 - 8.51 / 14.8 * 1000.0).abs() < 10.0,
            "{}",
            e.duty
        );
    }
    assert_eq!(fl.telemetry().len(), 1);
    assert_eq!(fl.telemetry().recent().unwrap().duties, rep.duties);
}

/// Disarmed in flight: zero on every ESC at once, no control after; armed again, with a
/// controller started at the measured state, it flies again.
#[test]
fn a_disarm_stops_every_esc_and_the_loop_arms_again() {
    let mut fl = flight_loop();
    fl.arm(&mut Clock::default(), 0).unwrap();
    assert!(fl.tick().output.is_some());
    assert!(fl.escs().iter().all(|e| e.duty > 0));
    fl.disarm();
    assert!(!fl.is_armed());
    assert!(fl.escs().iter().all(|e| e.duty == 0), "zero at once");
    assert!(fl.tick().output.is_none());
    assert!(fl.escs().iter().all(|e| e.duty == 0));
    let model = NominalModel::consistent();
    let h = model.hover();
    let meas = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
    let cfg = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3).unwrap();
    *fl.controller_mut() = Bctt::new(cfg, &meas);
    fl.arm(&mut Clock::default(), 0).unwrap();
    assert!(fl.tick().output.is_some());
    assert!(fl.escs().iter().all(|e| e.duty > 0));
}

#[test]
fn a_non_finite_sensor_latches_a_fault_and_zero_throttle() {
    let mut fl = flight_loop();
    fl.arm(&mut Clock::default(), 1).unwrap();
    fl.tick();
    fl.sensors_mut().0.rates[0] = f32::NAN;
    let rep = fl.tick();
    assert_eq!(
        rep.fault,
        Some(Fault::Controller(StepError::NonFinite(Signal::Rates)))
    );
    assert!(fl.escs().iter().all(|e| e.duty == 0));
    // Latched: a good reading does not clear it.
    fl.sensors_mut().0.rates[0] = 0.0;
    let rep = fl.tick();
    assert!(rep.output.is_none() && rep.fault.is_some());
    assert!(fl.escs().iter().all(|e| e.duty == 0));
}

#[test]
fn a_bad_battery_latches_a_fault_and_a_failing_esc_blocks_arming() {
    for bad in [f32::NAN, 0.0, -3.0, f32::INFINITY] {
        let mut fl = flight_loop();
        fl.arm(&mut Clock::default(), 1).unwrap();
        fl.battery_mut().0 = Some(bad);
        let fault = Some(Fault::Battery(BatteryFault::Invalid));
        assert_eq!(fl.tick().fault, fault, "battery {bad}");
    }
    // Above zero but at the dead zone: the controller refuses it, and the fault says so.
    let mut fl = flight_loop();
    fl.arm(&mut Clock::default(), 1).unwrap();
    fl.battery_mut().0 = Some(0.1);
    let refused = Fault::Battery(BatteryFault::Refused(StepError::OutOfDomain(
        Signal::Supply,
    )));
    assert_eq!(fl.tick().fault, Some(refused));
    // A loop whose third channel refuses writes cannot arm.
    let mut fl3 = flight_loop_failing(Some(2));
    assert_eq!(fl3.arm(&mut Clock::default(), 1), Err(Fault::Esc(2)));
    assert!(!fl3.is_armed());
}

#[test]
fn a_failing_driver_latches_its_error_kind_and_zero_throttle() {
    let mut fl = flight_loop();
    fl.arm(&mut Clock::default(), 1).unwrap();
    assert!(fl.tick().fault.is_none());
    fl.sensors_mut().1 = true;
    // One bus error misses the period on held duties; the second in a row latches.
    let once = fl.tick();
    assert!(once.fault.is_none() && once.held.is_some());
    let rep = fl.tick();
    assert_eq!(
        rep.fault,
        Some(Fault::Sensor(firmware::SensorFault {
            sensor: firmware::sensor::Sensor::State,
            kind: SensorErrorKind::Bus
        }))
    );
    assert!(rep.output.is_none() && fl.escs().iter().all(|e| e.duty == 0));
    // The battery's own error kind is kept the same way.
    let mut fl = flight_loop();
    fl.arm(&mut Clock::default(), 1).unwrap();
    fl.battery_mut().0 = None;
    let timeout = Fault::Battery(BatteryFault::Read(SensorErrorKind::Timeout));
    assert_eq!(fl.tick().fault, Some(timeout));
    assert!(fl.escs().iter().all(|e| e.duty == 0));
}

#[test]
fn volts_to_duty_rounds_and_clips() {
    assert_eq!(volts_to_duty(7.4, 14.8, 1000), 500);
    assert_eq!(
        volts_to_duty(20.0, 14.8, 1000),
        1000,
        "no more than the battery"
    );
    assert_eq!(volts_to_duty(-1.0, 14.8, 1000), 0);
    assert_eq!(volts_to_duty(f32::NAN, 14.8, 1000), 0);
    assert_eq!(volts_to_duty(14.8, 14.8, u16::MAX), u16::MAX);
}

#[test]
fn the_position_filter_passes_the_first_reading_and_lags_a_step() {
    let mut fl = flight_loop().with_position_filter(0.05);
    fl.arm(&mut Clock::default(), 1).unwrap();
    // The first reading passes through: nothing jumps at t = 0.
    let first = fl.tick().output.unwrap();
    let mut plain = flight_loop();
    plain.arm(&mut Clock::default(), 1).unwrap();
    assert_eq!(plain.tick().output.unwrap().voltages, first.voltages);
    // A 1 m step in the measured z: after one 1 ms tick the filter has moved 1 - e^(-1/50)
    // of it (0.0198 m), so the filtered loop commands exactly what the plain loop commands
    // when it is fed that much of the step, `z + 1 + a (z - (z + 1))` with a = e^(-1/50).
    let z = fl.sensors_mut().0.position[2];
    let a = libm::expf(-1e-3 / 0.05);
    fl.sensors_mut().0.position[2] = z + 1.0;
    plain.sensors_mut().0.position[2] = (z + 1.0) + a * (z - (z + 1.0));
    let moved = plain.sensors_mut().0.position[2] - z;
    assert!((moved - (1.0 - a)).abs() < 1e-6 && (moved - 0.0198).abs() < 1e-4);
    let filtered = fl.tick().output.unwrap();
    let fed = plain.tick().output.unwrap();
    assert_eq!(filtered, fed);
    // And the whole step, unfiltered, commands something else.
    let mut stepped = flight_loop();
    stepped.arm(&mut Clock::default(), 1).unwrap();
    stepped.tick();
    stepped.sensors_mut().0.position[2] = z + 1.0;
    assert_ne!(stepped.tick().output.unwrap().thrust, filtered.thrust);
}

/// Built with `drag-identification`, the loop hands each tick's measured motor and propeller
/// speeds to the controller's drag identification: propellers that the hover motor speeds
/// hold at the speed of a drag factor 15 % above the nominal move the factor there within
/// five time constants; without the option the loop leaves it at 1.
#[cfg(feature = "drag-identification")]
#[test]
fn the_loop_feeds_the_drag_identification_its_measured_speeds() {
    let model = NominalModel::consistent();
    let h = model.hover();
    let mut meas = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
    // k w^2 + c w = (n r / eta) w_e^2 on a drag factor 1.15 times the nominal.
    let k = 1.15 * model.k;
    let load = model.n * model.r / model.eta * h.we * h.we;
    meas.prop = [(-model.c + libm::sqrtf(model.c * model.c + 4.0 * k * load)) / (2.0 * k); 4];
    let factor_after = |options: Options| {
        let cfg = Config::try_new(model, Gains::baseline(), options, 1e-3).unwrap();
        let mut fl = loop_of(Bctt::new(cfg, &meas), meas, None);
        fl.arm(&mut Clock::default(), 0).unwrap();
        for _ in 0..2500 {
            assert!(fl.tick().output.is_some());
        }
        fl.controller().drag_factor()
    };
    let mut on = Options::baseline();
    on.drag_identification = Some(0.5);
    // Five time constants leave e^-5 = 0.7 % of the 15 % start, 0.1 % of the factor; the
    // rebuild step (THRUST_FACTOR_STEP, 0.2 %) comes on top.
    let f = factor_after(on);
    assert!((f - 1.15).abs() < 0.005, "{f}");
    assert_eq!(factor_after(Options::baseline()), 1.0);
}

/// A driver error naming its sensor, as [`firmware::Estimated`]'s do.
#[derive(Debug, Clone, Copy)]
struct Failed(firmware::sensor::Sensor, SensorErrorKind);
impl firmware::sensor::Error for Failed {
    fn kind(&self) -> SensorErrorKind {
        self.1
    }
    fn sensor(&self) -> firmware::sensor::Sensor {
        self.0
    }
}

/// The state, or the failure set for this read.
struct Flaky(Measurement, Option<Failed>);
impl StateSource for Flaky {
    type Error = Failed;
    fn read(&mut self) -> Result<Measurement, Failed> {
        match self.1 {
            Some(e) => Err(e),
            None => Ok(self.0),
        }
    }
}

type FlakyLoop = FlightLoop<Bctt, Pwm, Flaky, Battery, Hover, 8>;

/// An armed hovering loop on a [`Flaky`] source that has flown one good period.
fn flaky_loop() -> FlakyLoop {
    let model = NominalModel::consistent();
    let h = model.hover();
    let meas = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
    let cfg = Config::try_new(model, Gains::baseline(), Options::baseline(), 1e-3).unwrap();
    let mut fl = FlightLoop::new(
        Bctt::new(cfg, &meas),
        [0, 1, 2, 3].map(|_| Pwm {
            duty: 7,
            fail: false,
        }),
        Flaky(meas, None),
        Battery(Some(14.8)),
        Hover {
            position: [0.0, 0.0, 1.0],
            yaw: 0.0,
        },
        1e-3,
    );
    fl.arm(&mut Clock::default(), 0).unwrap();
    assert!(fl.tick().output.is_some());
    fl
}

/// `periods` periods failing with `e`, then one good one; the reports of the failing ones and
/// the good one's.
fn fail_for(
    fl: &mut FlakyLoop,
    e: Failed,
    periods: usize,
) -> (Vec<firmware::TickReport>, firmware::TickReport) {
    fl.sensors_mut().1 = Some(e);
    let reps = (0..periods).map(|_| fl.tick()).collect();
    fl.sensors_mut().1 = None;
    (reps, fl.tick())
}

use firmware::sensor::Sensor;
use firmware::{SensorFault, IMU_MISS_LIMIT_S, TELEMETRY_MISS_LIMIT_S};

/// The limit of `limit_s` at 1 kHz, in periods.
fn periods(limit_s: f32) -> usize {
    (limit_s / 1e-3).round() as usize
}

/// An IMU not ready for up to its limit (5 periods at 1 kHz) misses each period on the duties
/// held from the last one that ran, and the next good sample flies on; one period more
/// latches the fault, named, with zero throttle.
#[test]
fn an_imu_not_ready_within_its_limit_holds_the_commands_and_beyond_it_latches() {
    let imu = Failed(Sensor::Imu, SensorErrorKind::NotReady);
    let limit = periods(IMU_MISS_LIMIT_S);
    assert_eq!(limit, 5);
    for run in [1, 3, limit] {
        let mut fl = flaky_loop();
        let before = fl.escs().each_ref().map(|e| e.duty);
        assert!(before.iter().all(|&d| d > 0));
        let (held, next) = fail_for(&mut fl, imu, run);
        for rep in &held {
            assert_eq!(rep.fault, None, "run {run}");
            assert!(rep.output.is_none());
            assert_eq!(
                rep.held,
                Some(SensorFault {
                    sensor: Sensor::Imu,
                    kind: SensorErrorKind::NotReady
                })
            );
            assert_eq!(rep.duties, before, "the report carries the held duties");
        }
        assert_eq!(fl.held(), run as u32);
        assert!(next.output.is_some() && next.fault.is_none(), "run {run}");
    }
    let mut fl = flaky_loop();
    let (reps, after) = fail_for(&mut fl, imu, limit + 1);
    assert!(reps[..limit].iter().all(|r| r.fault.is_none()));
    let named = Some(firmware::Fault::Sensor(SensorFault {
        sensor: Sensor::Imu,
        kind: SensorErrorKind::NotReady,
    }));
    assert_eq!(reps[limit].fault, named);
    assert!(fl.escs().iter().all(|e| e.duty == 0));
    assert_eq!(
        after.fault, named,
        "latched: a good sample does not clear it"
    );
    assert!(after.output.is_none());
}

/// The counts are of consecutive periods: misses separated by a good sample never add up.
#[test]
fn only_consecutive_misses_count_toward_the_limit() {
    let imu = Failed(Sensor::Imu, SensorErrorKind::NotReady);
    let mut fl = flaky_loop();
    for _ in 0..10 {
        let (held, next) = fail_for(&mut fl, imu, periods(IMU_MISS_LIMIT_S));
        assert!(held.iter().all(|r| r.fault.is_none()));
        assert!(next.output.is_some());
    }
    assert_eq!(fl.held(), 50);
}

/// Telemetry has its own, longer limit (10 periods at 1 kHz).
#[test]
fn telemetry_not_ready_has_its_own_limit() {
    let tel = Failed(Sensor::Telemetry, SensorErrorKind::NotReady);
    let limit = periods(TELEMETRY_MISS_LIMIT_S);
    assert_eq!(limit, 10);
    let mut fl = flaky_loop();
    let (held, next) = fail_for(&mut fl, tel, limit);
    assert!(held.iter().all(|r| r.fault.is_none()) && next.output.is_some());
    let (reps, _) = fail_for(&mut fl, tel, limit + 1);
    assert!(reps[limit].fault.is_some() && reps[limit - 1].fault.is_none());
}

/// One bus error misses a period; a second in a row latches. An invalid sample latches at
/// once, and so does the pose source's own staleness (reported past its timeout).
#[test]
fn a_repeated_bus_error_an_invalid_sample_and_a_lost_pose_latch() {
    let bus = Failed(Sensor::Imu, SensorErrorKind::Bus);
    let mut fl = flaky_loop();
    let (once, next) = fail_for(&mut fl, bus, 1);
    assert!(once[0].fault.is_none() && once[0].held.is_some() && next.output.is_some());
    let (twice, _) = fail_for(&mut fl, bus, 2);
    assert!(twice[0].fault.is_none());
    assert_eq!(
        twice[1].fault,
        Some(firmware::Fault::Sensor(SensorFault {
            sensor: Sensor::Imu,
            kind: SensorErrorKind::Bus
        }))
    );
    for e in [
        Failed(Sensor::Imu, SensorErrorKind::Invalid),
        Failed(Sensor::Pose, SensorErrorKind::Timeout),
        Failed(Sensor::Telemetry, SensorErrorKind::Other),
    ] {
        let mut fl = flaky_loop();
        let (reps, _) = fail_for(&mut fl, e, 1);
        assert_eq!(
            reps[0].fault,
            Some(firmware::Fault::Sensor(SensorFault {
                sensor: e.0,
                kind: e.1
            })),
            "{e:?}"
        );
    }
}

/// The clock counts whole nanoseconds of the period: at tick 10^8 of a 1 kHz loop it reads
/// 100 000 s to the nanosecond (an f32 clock, `ticks as f32 * dt`, is 4.75 ms off there:
/// 1e-3 as an f32 is 1.0000000475e-3 s), and the reference is sampled at the f32 nearest it.
#[test]
fn the_clock_is_exact_to_the_nanosecond_at_a_hundred_million_ticks() {
    let mut fl = flaky_loop();
    assert_eq!(fl.period_ns(), 1_000_000);
    let rep = fl.tick();
    assert_eq!(rep.time_ns, 1_000_000);
    assert_eq!(rep.t_s, 1.0 * 1e-3_f32);
    for _ in 2..100_000_000u32 {
        fl.miss();
    }
    let rep = fl.tick();
    assert_eq!(fl.ticks(), 100_000_001);
    assert_eq!(rep.time_ns, 100_000_000_000_000);
    assert_eq!(rep.t_s, 100_000.0);
}

/// A configuration that identifies `C_e` or `k` after each command needs the image built with
/// `back-emf` or `drag-identification`: without the feature the loop refuses to arm, naming
/// it, and holds zero throttle; with it, it arms.
#[test]
fn a_configuration_the_image_cannot_fly_is_refused_at_arming() {
    use firmware::Feature;
    let model = NominalModel::consistent();
    let h = model.hover();
    let meas = Measurement::at_rest([0.0, 0.0, 1.0], h.w, h.we);
    let arm = |options: Options| {
        let cfg = Config::try_new(model, Gains::baseline(), options, 1e-3).unwrap();
        let mut fl = loop_of(Bctt::new(cfg, &meas), meas, None);
        let r = fl.arm(&mut Clock::default(), 1);
        let rep = fl.tick();
        (
            r,
            fl.is_armed(),
            rep.output.is_some(),
            fl.escs().each_ref().map(|e| e.duty),
        )
    };
    let mut emf = Options::baseline();
    emf.back_emf_identification = Some(1.0);
    let mut drag = Options::baseline();
    drag.drag_identification = Some(0.5);
    for (options, feature, built) in [
        (emf, Feature::BackEmf, cfg!(feature = "back-emf")),
        (
            drag,
            Feature::DragIdentification,
            cfg!(feature = "drag-identification"),
        ),
    ] {
        let (r, armed, flew, duties) = arm(options);
        if built {
            assert_eq!((r, armed, flew), (Ok(()), true, true), "{feature:?}");
        } else {
            assert_eq!(r, Err(firmware::Fault::Unbuilt(feature)));
            assert!(!armed && !flew);
            assert_eq!(duties, [0; 4], "disarmed ticks hold zero throttle");
        }
    }
    // A configuration without identifications arms in every build.
    assert_eq!(arm(Options::baseline()).0, Ok(()));
}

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
    // A 1 m step in the measured z: after one 1 ms tick the filter has moved 1 - e^(-1/50).
    fl.sensors_mut().0.position[2] += 1.0;
    plain.sensors_mut().0.position[2] += 1.0;
    let a = fl.tick().output.unwrap();
    let b = plain.tick().output.unwrap();
    assert!(
        a.thrust > b.thrust,
        "the filtered loop sees a smaller altitude excess"
    );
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

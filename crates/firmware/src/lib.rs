//! The flight-controller loop that runs the BCTTC (or the PD baseline) on a flight
//! controller: `no_std`, no allocation, generic over embedded-hal 1.0.
//!
//! One [`FlightLoop::tick`], called every `dt` by a timer interrupt (or by the simulator):
//!
//! 1. read the full state from a [`StateSource`] (on a flight controller, [`Estimated`]: an
//!    IMU, a late pose fix and ESC telemetry through the state estimator) and the supply voltage
//!    from a [`BatterySensor`] (their errors are bounded kinds, [`sensor::ErrorKind`], kept in
//!    the latched fault with the sensor's name), and sample the [`Trajectory`] at
//!    `t = ticks * dt` (no time is accumulated);
//! 2. hand the controller the thrust factor the state source identified, if it has one, and
//!    step it ([`FlightController`]), which returns four armature voltages already inside the
//!    ESC input range;
//! 3. convert volts to duty cycles with the measured supply voltage and write them through
//!    [`embedded_hal::pwm::SetDutyCycle`], one channel per ESC.
//!
//! A sensor sample not ready, or a single bus error, misses the period on the duties held from
//! the last one, within a limit per sensor ([`IMU_MISS_LIMIT_S`], [`TELEMETRY_MISS_LIMIT_S`],
//! [`BUS_ERROR_LIMIT`]). Any other error (a sensor past its limit, a sample that fails its
//! checks, a controller that refuses its input, a battery reading that fails or is not finite,
//! an ESC write that fails) latches a [`Fault`] and commands zero throttle from then on. The
//! loop must be armed first ([`FlightLoop::arm`]): zero throttle held for a set time through
//! [`embedded_hal::delay::DelayNs`], as ESCs require before they accept throttle; a controller
//! that needs a feature the image lacks is refused there ([`Fault::Unbuilt`]). The clock counts
//! whole periods in nanoseconds ([`TickReport::time_ns`]), exact for as long as it runs.
//! A fixed ring buffer ([`heapless::HistoryBuf`]) keeps the most recent telemetry frames.
//! [`wire`] carries a period's samples in and the loop's answer out, so that a simulator can
//! fly this loop in another process, in an emulator or on a board.
//! Nothing here knows the plant.
#![cfg_attr(not(any(test, feature = "std")), no_std)]

pub mod arming;
pub mod estimated;
mod fmt;
pub mod replay;
pub mod sensor;
pub mod supervise;
pub mod wire;

use bctt_core::{Bctt, Measurement, Pd, Px4, Reference, Saturation, StepError, Trajectory};
use embedded_hal::delay::DelayNs;
use embedded_hal::pwm::SetDutyCycle;
use heapless::HistoryBuf;
use serde::{Deserialize, Serialize};

pub use bctt_core;
pub use embedded_hal;
pub use estimated::{Estimated, SensingError};
pub use estimator;
pub use heapless;
pub use sensor::{BatterySensor, Imu, MotorTelemetry, PoseSource, SensorFault, StateSource};

/// What a controller hands the loop each tick.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ControlOutput {
    /// Armature voltage per motor, V, in `[0, u_5^m]`.
    pub voltages: [f32; 4],
    /// Desired total thrust, N.
    pub thrust: f32,
    /// The rotor squares the controller asked for, before any clamp, rad^2/s^2.
    pub rotor_squares: [f32; 4],
    /// Desired `[phi, theta, psi]`, rad.
    pub chi2d: [f32; 3],
    /// Desired propeller speeds, rad/s.
    pub chi4d: [f32; 4],
    /// Saturation flags (all clear for controllers without backpropagated constraints).
    pub saturation: Saturation,
    /// Yaw has yielded (BCTTC with `YawYield` only).
    pub yaw_yielded: bool,
}

/// A control law the loop can fly.
pub trait FlightController {
    /// One control period. On error the controller's state must be unchanged.
    fn control(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<ControlOutput, StepError>;

    /// The measured supply voltage, V, before each [`FlightController::control`]: limits that
    /// follow the battery are recomputed from it.
    fn set_supply(&mut self, volts: f32) -> Result<(), StepError>;

    /// The thrust factor the state source identified (specific force per unit of the nominal
    /// thrust), before each [`FlightController::control`] when it has one. Controllers
    /// without a thrust model ignore it.
    fn set_thrust_factor(&mut self, _factor: f32) -> Result<(), StepError> {
        Ok(())
    }

    /// The drag factor the state source identified (the vehicle's `k` over the nominal), before
    /// each [`FlightController::control`] when it has one. Controllers without a rotor model
    /// ignore it.
    fn set_drag_factor(&mut self, _factor: f32) -> Result<(), StepError> {
        Ok(())
    }

    /// After each [`FlightController::control`]: the measurement it was fed (its motor and
    /// propeller speeds, rad/s) and the voltages it commanded (V), for identifications that
    /// need them. Controllers without one ignore them.
    fn observe(&mut self, _meas: &Measurement, _voltages: &[f32; 4]) {}

    /// The drag factor the controller identifies itself in [`FlightController::observe`] (the
    /// vehicle's `k` over the nominal), when it does: reported in [`TickReport::drag_factor`].
    fn identified_drag_factor(&self) -> Option<f32> {
        None
    }

    /// The back-EMF factor the controller identifies itself in [`FlightController::observe`]
    /// (the vehicle's `C_e` over the nominal), when it does: reported in
    /// [`TickReport::back_emf_factor`].
    fn identified_back_emf_factor(&self) -> Option<f32> {
        None
    }
}

impl FlightController for Bctt {
    #[inline]
    fn set_supply(&mut self, volts: f32) -> Result<(), StepError> {
        self.set_supply_voltage(volts)
    }

    #[inline]
    fn set_thrust_factor(&mut self, factor: f32) -> Result<(), StepError> {
        Bctt::set_thrust_factor(self, factor)
    }

    #[inline]
    fn set_drag_factor(&mut self, factor: f32) -> Result<(), StepError> {
        Bctt::set_drag_factor(self, factor)
    }

    #[inline]
    fn observe(&mut self, meas: &Measurement, voltages: &[f32; 4]) {
        if self.identifies_back_emf() {
            self.identify_back_emf(&meas.motor, voltages);
        }
        if self.identifies_drag() {
            self.identify_drag(&meas.motor, &meas.prop);
        }
    }

    #[inline]
    fn identified_drag_factor(&self) -> Option<f32> {
        self.identifies_drag().then(|| self.drag_factor())
    }

    #[inline]
    fn identified_back_emf_factor(&self) -> Option<f32> {
        self.identifies_back_emf().then(|| self.back_emf_factor())
    }

    #[inline]
    fn control(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<ControlOutput, StepError> {
        let c = self.step(meas, reference)?;
        Ok(ControlOutput {
            voltages: c.voltages,
            thrust: c.t_d,
            rotor_squares: c.rotor_squares,
            chi2d: c.chi2d,
            chi4d: c.chi4d,
            saturation: c.saturation,
            yaw_yielded: c.yaw_mode == bctt_core::YawMode::Yielded,
        })
    }
}

impl FlightController for Pd {
    #[inline]
    fn set_supply(&mut self, volts: f32) -> Result<(), StepError> {
        self.set_supply_voltage(volts);
        Ok(())
    }

    #[inline]
    fn control(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<ControlOutput, StepError> {
        let c = self.step(meas, reference)?;
        Ok(ControlOutput {
            voltages: c.voltages,
            thrust: c.thrust,
            rotor_squares: c.rotor_squares,
            chi2d: c.chi2d,
            chi4d: c.propeller_speeds,
            saturation: Saturation::default(),
            yaw_yielded: false,
        })
    }
}

impl FlightController for Px4 {
    #[inline]
    fn set_supply(&mut self, volts: f32) -> Result<(), StepError> {
        self.set_supply_voltage(volts)
    }

    #[inline]
    fn control(
        &mut self,
        meas: &Measurement,
        reference: &Reference,
    ) -> Result<ControlOutput, StepError> {
        let c = self.step(meas, reference)?;
        Ok(ControlOutput {
            voltages: c.voltages,
            thrust: c.thrust,
            rotor_squares: self.rotor_squares(&c),
            chi2d: c.chi2d,
            chi4d: self.propeller_speeds(&c),
            saturation: Saturation::default(),
            yaw_yielded: false,
        })
    }
}

/// Why the loop stopped flying. Latched: once set, every tick commands zero throttle.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Fault {
    /// The controller refused its input (non-finite or out-of-domain measurement or reference).
    Controller(StepError),
    /// A sensor failed, stopped delivering, or was refused: which one, and the kind of failure.
    Sensor(SensorFault),
    /// The battery reading failed, was not a usable voltage, or was refused by the controller.
    Battery(BatteryFault),
    /// Writing a duty cycle failed; the index of the ESC.
    Esc(u8),
    /// The wire to the simulator or the sensors failed ([`wire`]'s fault policy).
    Link(LinkFault),
    /// The controller's configuration asks for something this image was built without:
    /// refused by [`FlightLoop::arm`], so that nothing is flown without it unnoticed.
    Unbuilt(Feature),
}

/// A build feature of this crate that a configuration may need.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Feature {
    /// `back-emf`: the BCTTC's identification of `C_e` of (17) after each command
    /// ([`bctt_core::Options::back_emf_identification`]).
    BackEmf,
    /// `drag-identification`: the BCTTC's identification of `k` of (13) and (15) from the
    /// measured rotor speeds ([`bctt_core::Options::drag_identification`]).
    DragIdentification,
}

/// The longest run of consecutive periods the IMU (or a full-state source) may be not ready
/// before the loop latches [`Fault::Sensor`], s. Each period it misses is flown on the
/// commands held from the last one that ran, as the wire does with a missed frame. Five
/// milliseconds at the strongest roll torque this class of vehicle has (about 48 rad/s^2 on
/// the consistent vehicle) add at most 0.24 rad/s and 0.6 mrad, which the rate loop takes back
/// in one of its time constants; a gyro sampling at 1 kHz or faster that misses five periods in
/// a row is failing, not jittering.
pub const IMU_MISS_LIMIT_S: f32 = 0.005;

/// The longest run of consecutive periods the ESC telemetry may be not ready before the loop
/// latches [`Fault::Sensor`], s: as [`IMU_MISS_LIMIT_S`], doubled, since a bidirectional DShot
/// reply is lost now and then on a healthy link and the motor speed moves with the motor's
/// time constant (tens of milliseconds), not the attitude's.
pub const TELEMETRY_MISS_LIMIT_S: f32 = 0.010;

/// Bus errors in consecutive periods that latch [`Fault::Sensor`]: one is a missed period on
/// held commands (a glitch on the wire); a second in a row is a failing bus.
pub const BUS_ERROR_LIMIT: u8 = 2;

/// Why the wire latched [`Fault::Link`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LinkFault {
    /// No valid frame for [`wire::LINK_TIMEOUT_S`].
    NoInputs,
    /// The other side has heard no answer for [`wire::LINK_TIMEOUT_S`].
    Unheard,
}

/// Why the battery reading latched [`Fault::Battery`].
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum BatteryFault {
    /// The sensor failed, with the kind of failure its driver reported.
    Read(sensor::ErrorKind),
    /// The reading was NaN, infinite, zero or negative.
    Invalid,
    /// The controller refused the supply (at or below the ESC dead zone, where no motor
    /// turns).
    Refused(StepError),
}

/// One telemetry frame, kept in the ring buffer.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Frame {
    /// Tick number.
    pub tick: u32,
    /// Commanded voltages, V.
    pub voltages: [f32; 4],
    /// Duty cycles written.
    pub duties: [u16; 4],
    /// Measured supply, V.
    pub battery_v: f32,
    /// Desired thrust, N.
    pub thrust: f32,
    /// Saturation flags.
    pub saturation: Saturation,
}

/// What one tick did, for the caller (a simulator logs it; firmware may ignore it).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TickReport {
    /// The time the reference was sampled at, s: `ticks * dt` in f32 ([`FlightLoop::tick`]).
    pub t_s: f32,
    /// Time of this tick, ns: `ticks` whole periods of [`FlightLoop::period_ns`], exact for as
    /// long as the tick counter runs (2^32 ticks: 49.7 days at 1 kHz, 6.2 days at 8 kHz).
    pub time_ns: u64,
    /// The sensor whose sample was not ready (or whose bus failed once), when this period was
    /// missed on the commands held from the last one that ran; within the sensor's limit
    /// ([`IMU_MISS_LIMIT_S`], [`TELEMETRY_MISS_LIMIT_S`], [`BUS_ERROR_LIMIT`]).
    pub held: Option<SensorFault>,
    /// The reference the controller tracked.
    pub reference: Reference,
    /// The controller output, when it ran.
    pub output: Option<ControlOutput>,
    /// The state the controller was fed (the estimate), when it ran.
    pub measurement: Option<Measurement>,
    /// The thrust factor the state source identified and the controller was given, when both
    /// happened.
    pub thrust_factor: Option<f32>,
    /// The drag factor, when it was identified: by the controller itself from the measured
    /// rotor speeds ([`FlightController::identified_drag_factor`], in images with the
    /// `drag-identification` feature), as it holds it after this period's
    /// [`FlightController::observe`]; or else by the state source, as it was given to the
    /// controller for this period.
    pub drag_factor: Option<f32>,
    /// The back-EMF factor, when the controller identified it itself from the commanded
    /// voltages and the measured motor speeds ([`FlightController::identified_back_emf_factor`],
    /// in images with the `back-emf` feature), as it holds it after this period's
    /// [`FlightController::observe`].
    pub back_emf_factor: Option<f32>,
    /// Duty cycles written (in a held period, those held).
    pub duties: [u16; 4],
    /// The latched fault, if any.
    pub fault: Option<Fault>,
}

/// What one period did: flew, or missed on held commands.
enum Period {
    Flew(ControlOutput, Measurement, [u16; 4], f32),
    Held(SensorFault),
}

/// One step of the position and velocity low-pass; the first reading (or one after a non-finite
/// state) passes through unchanged.
fn low_pass(a: f32, state: &mut [f32; 6], mut m: Measurement) -> Measurement {
    for (i, x) in m
        .position
        .iter_mut()
        .chain(m.velocity.iter_mut())
        .enumerate()
    {
        let prev = state[i];
        let y = if prev.is_finite() {
            *x + a * (prev - *x)
        } else {
            *x
        };
        state[i] = y;
        *x = y;
    }
    m
}

/// `volts / supply` as a duty cycle out of `max`, rounded to nearest, clipped to `[0, max]`.
/// A voltage above the supply gets full duty: the ESC cannot deliver more than the battery.
#[inline]
pub fn volts_to_duty(volts: f32, supply_v: f32, max: u16) -> u16 {
    let frac = (volts / supply_v).clamp(0.0, 1.0);
    // frac in [0, 1] (NaN clamps to NaN, and `as` maps NaN to 0).
    (frac * f32::from(max) + 0.5) as u16
}

/// `dt_s` in whole nanoseconds, saturating (a non-finite or negative period gives 0).
fn period_ns(dt_s: f32) -> u32 {
    // Every u32 is an f64 exactly; `as` saturates.
    libm::round(f64::from(dt_s) * 1e9) as u32
}

/// `limit_s` in whole periods of `dt_s`, at least one.
fn limit_ticks(limit_s: f32, dt_s: f32) -> u32 {
    (libm::roundf(limit_s / dt_s) as u32).max(1)
}

/// The flight loop. `N` telemetry frames are kept (4 KiB of loop fits about 64).
pub struct FlightLoop<C, E, S, B, T, const N: usize> {
    controller: C,
    escs: [E; 4],
    sensors: S,
    battery: B,
    trajectory: T,
    dt_s: f32,
    /// The period in whole nanoseconds: the clock [`TickReport::time_ns`] counts in.
    period_ns: u32,
    ticks: u32,
    missed: u32,
    /// Consecutive periods missed for a sensor not ready, and their limits in periods (IMU or
    /// full state, telemetry); consecutive bus errors; every period held so far.
    not_ready: u32,
    not_ready_limit: [u32; 2],
    bus_errors: u8,
    held: u32,
    /// The duty cycles last written, held through a missed period.
    duties: [u16; 4],
    /// Low-pass on position and velocity: `e^(-dt / tau)`, and the filtered values.
    pv_filter: Option<(f32, [f32; 6])>,
    armed: bool,
    fault: Option<Fault>,
    telemetry: HistoryBuf<Frame, N>,
}

impl<C, E, S, B, T, const N: usize> FlightLoop<C, E, S, B, T, N>
where
    C: FlightController,
    E: SetDutyCycle,
    S: StateSource,
    B: BatterySensor,
    T: Trajectory,
{
    /// A disarmed loop ticking every `dt_s` seconds (its clock counts whole nanoseconds of it,
    /// [`FlightLoop::period_ns`]).
    pub fn new(
        controller: C,
        escs: [E; 4],
        sensors: S,
        battery: B,
        trajectory: T,
        dt_s: f32,
    ) -> Self {
        Self {
            controller,
            escs,
            sensors,
            battery,
            trajectory,
            dt_s,
            period_ns: period_ns(dt_s),
            ticks: 0,
            missed: 0,
            not_ready: 0,
            not_ready_limit: [
                limit_ticks(IMU_MISS_LIMIT_S, dt_s),
                limit_ticks(TELEMETRY_MISS_LIMIT_S, dt_s),
            ],
            bus_errors: 0,
            held: 0,
            duties: [0; 4],
            pv_filter: None,
            armed: false,
            fault: None,
            telemetry: HistoryBuf::new(),
        }
    }

    /// Smooth the measured position and velocity with a first-order low-pass of time constant
    /// `tau_s` before the controller sees them (a minimal state estimator). The command filters
    /// of the BCTTC differentiate their inputs, so white position noise reaches the torques
    /// amplified by `1/epsilon` per stage; a few tens of milliseconds here remove most of it at
    /// a lag the position loop (bandwidth about 1 rad/s) does not notice. Non-positive or
    /// non-finite values turn the filter off.
    pub fn with_position_filter(mut self, tau_s: f32) -> Self {
        self.pv_filter = (tau_s.is_finite() && tau_s > 0.0)
            .then(|| (libm::expf(-self.dt_s / tau_s), [f32::NAN; 6]));
        self
    }

    /// Arm: command zero throttle on every ESC and hold it for `hold_ms` milliseconds, then
    /// accept ticks. A failed ESC write latches [`Fault::Esc`] and leaves the loop disarmed; a
    /// controller that needs an identification this image was built without is refused with
    /// [`Fault::Unbuilt`] naming the feature, and the loop stays disarmed.
    pub fn arm<D: DelayNs>(&mut self, delay: &mut D, hold_ms: u32) -> Result<(), Fault> {
        if let Some(f) = self.unbuilt() {
            fmt::error!("refused to arm: the image lacks {}", f);
            return Err(Fault::Unbuilt(f));
        }
        self.write_zero()?;
        delay.delay_ms(hold_ms);
        self.armed = true;
        fmt::info!("armed after {} ms of zero throttle", hold_ms);
        Ok(())
    }

    /// One control period. Never panics: a failure latches a fault and zero throttle; a
    /// sensor not ready (or a single bus error) within its limit misses the period on the
    /// commands held from the last one ([`TickReport::held`]).
    ///
    /// The reference is sampled at `ticks * dt` in f32 ([`TickReport::t_s`]): below 2^24 ticks
    /// (4.7 h at 1 kHz) the f32 product, which is exact in its operands and rounded once, and
    /// past that the f32 nearest the exact clock [`TickReport::time_ns`]. Nothing is
    /// accumulated. The f32 itself resolves a millisecond up to 16 384 s (4.5 h); a trajectory
    /// sampled later steps by 2 ms or more, since [`Trajectory::sample`] takes f32 seconds.
    /// The clock, [`TickReport::time_ns`], stays exact.
    pub fn tick(&mut self) -> TickReport {
        let t_s = self.reference_time();
        let reference = self.trajectory.sample(t_s);
        let mut report = TickReport {
            t_s,
            time_ns: self.time_ns(),
            held: None,
            reference,
            output: None,
            measurement: None,
            thrust_factor: None,
            drag_factor: None,
            back_emf_factor: None,
            duties: [0; 4],
            fault: self.fault,
        };
        if !self.armed || self.fault.is_some() {
            // A failing write while already faulted changes nothing we could act on.
            let _ = self.write_zero();
            self.ticks = self.ticks.wrapping_add(1);
            return report;
        }
        match self.run(&reference) {
            Ok(Period::Flew(out, meas, duties, battery_v)) => {
                report.output = Some(out);
                report.measurement = Some(meas);
                report.thrust_factor = self.sensors.thrust_factor();
                report.drag_factor = self.drag_factor();
                report.back_emf_factor = self.back_emf_factor();
                report.duties = duties;
                self.duties = duties;
                self.telemetry.write(Frame {
                    tick: self.ticks,
                    voltages: out.voltages,
                    duties,
                    battery_v,
                    thrust: out.thrust,
                    saturation: out.saturation,
                });
            }
            Ok(Period::Held(why)) => {
                self.held = self.held.saturating_add(1);
                report.held = Some(why);
                report.duties = self.duties;
            }
            Err(f) => {
                fmt::error!("fault latched at tick {}: {}", self.ticks, f);
                self.fault = Some(f);
                let _ = self.write_zero();
                report.fault = Some(f);
            }
        }
        self.ticks = self.ticks.wrapping_add(1);
        report
    }

    /// The reference's time for this tick, s ([`FlightLoop::tick`]).
    pub fn reference_time(&self) -> f32 {
        if self.ticks < 1 << 24 {
            // Both factors exact in f32 (the tick below 2^24), one rounding: the bits every
            // flight has been sampled at.
            self.ticks as f32 * self.dt_s
        } else {
            (self.time_ns() as f64 * 1e-9) as f32
        }
    }

    /// The sensor policy on a failed state read: a sample not ready, or a bus error, within
    /// its limit holds the period; beyond it, and any other failure, latches.
    fn sensor_failed(&mut self, fault: SensorFault) -> Result<Period, Fault> {
        use sensor::{ErrorKind, Sensor};
        let latch = Err(Fault::Sensor(fault));
        match (fault.sensor, fault.kind) {
            // The pose's staleness is its own limit, counted by the source
            // ([`estimated::POSE_TIMEOUT_S`]): reported, it is past it.
            (Sensor::Pose, _) => latch,
            (sensor, ErrorKind::NotReady | ErrorKind::Timeout) => {
                self.not_ready = self.not_ready.saturating_add(1);
                let limit = match sensor {
                    Sensor::Telemetry => self.not_ready_limit[1],
                    _ => self.not_ready_limit[0],
                };
                if self.not_ready > limit {
                    latch
                } else {
                    Ok(Period::Held(fault))
                }
            }
            (_, ErrorKind::Bus) => {
                self.bus_errors = self.bus_errors.saturating_add(1);
                if self.bus_errors >= BUS_ERROR_LIMIT {
                    latch
                } else {
                    Ok(Period::Held(fault))
                }
            }
            _ => latch,
        }
    }

    fn run(&mut self, reference: &Reference) -> Result<Period, Fault> {
        let mut meas = match self.sensors.read() {
            Ok(m) => m,
            Err(e) => {
                return self.sensor_failed(SensorFault {
                    sensor: sensor::Error::sensor(&e),
                    kind: sensor::Error::kind(&e),
                })
            }
        };
        (self.not_ready, self.bus_errors) = (0, 0);
        if let Some((a, f)) = &mut self.pv_filter {
            meas = low_pass(*a, f, meas);
        }
        let vb = self
            .battery
            .voltage()
            .map_err(|e| Fault::Battery(BatteryFault::Read(sensor::Error::kind(&e))))?;
        if !(vb.is_finite() && vb > 0.0) {
            return Err(Fault::Battery(BatteryFault::Invalid));
        }
        if let Some(f) = self.sensors.thrust_factor() {
            self.controller
                .set_thrust_factor(f)
                .map_err(Fault::Controller)?;
        }
        if let Some(f) = self.sensors.drag_factor() {
            self.controller
                .set_drag_factor(f)
                .map_err(Fault::Controller)?;
        }
        self.controller
            .set_supply(vb)
            .map_err(|e| Fault::Battery(BatteryFault::Refused(e)))?;
        let out = self
            .controller
            .control(&meas, reference)
            .map_err(Fault::Controller)?;
        // Identifications that run after the command, the BCTTC's of the back-EMF constant
        // and of the drag factor, are flown by images built with the `back-emf` or the
        // `drag-identification` feature only (the STM32F405 image has both): an image for a
        // controller without them stays without their code, and refuses to arm a controller
        // that asks for them ([`Fault::Unbuilt`]).
        #[cfg(any(feature = "back-emf", feature = "drag-identification"))]
        self.controller.observe(&meas, &out.voltages);
        let mut duties = [0u16; 4];
        for (i, esc) in self.escs.iter_mut().enumerate() {
            duties[i] = volts_to_duty(out.voltages[i], vb, esc.max_duty_cycle());
            esc.set_duty_cycle(duties[i])
                .map_err(|_| Fault::Esc(i as u8))?;
        }
        Ok(Period::Flew(out, meas, duties, vb))
    }

    /// The feature the controller's configuration needs that this image lacks, if any.
    fn unbuilt(&self) -> Option<Feature> {
        if !cfg!(feature = "back-emf") && self.controller.identified_back_emf_factor().is_some() {
            return Some(Feature::BackEmf);
        }
        if !cfg!(feature = "drag-identification")
            && self.controller.identified_drag_factor().is_some()
        {
            return Some(Feature::DragIdentification);
        }
        None
    }

    /// The drag factor for [`TickReport::drag_factor`]: the controller's own identification
    /// where the image flies it, or else the state source's.
    fn drag_factor(&self) -> Option<f32> {
        #[cfg(feature = "drag-identification")]
        if let Some(f) = self.controller.identified_drag_factor() {
            return Some(f);
        }
        self.sensors.drag_factor()
    }

    /// The back-EMF factor for [`TickReport::back_emf_factor`]: the controller's own
    /// identification where the image flies it.
    fn back_emf_factor(&self) -> Option<f32> {
        #[cfg(feature = "back-emf")]
        return self.controller.identified_back_emf_factor();
        #[cfg(not(feature = "back-emf"))]
        None
    }

    fn write_zero(&mut self) -> Result<(), Fault> {
        self.duties = [0; 4];
        for (i, esc) in self.escs.iter_mut().enumerate() {
            esc.set_duty_cycle_fully_off()
                .map_err(|_| Fault::Esc(i as u8))?;
        }
        Ok(())
    }

    /// Latch `fault` (unless one is latched already) and command zero throttle: for failures
    /// found outside the loop's own tick, such as the wire's.
    pub fn latch(&mut self, fault: Fault) {
        if self.fault.is_none() {
            fmt::error!("fault latched at tick {}: {}", self.ticks, fault);
            self.fault = Some(fault);
        }
        let _ = self.write_zero();
    }

    /// Record a control period that was missed (the timer fired while the previous tick was
    /// still running): the loop's clock, `ticks * dt`, stays on time and the ESCs keep their
    /// last duty.
    pub fn miss(&mut self) {
        self.ticks = self.ticks.wrapping_add(1);
        self.missed = self.missed.wrapping_add(1);
    }

    /// Periods missed so far.
    pub fn missed(&self) -> u32 {
        self.missed
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// Whether [`FlightLoop::arm`] has completed (and no [`FlightLoop::disarm`] since).
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// Disarm: zero throttle on every ESC at once, and no more control until
    /// [`FlightLoop::arm`] again (the arming machine's disarm, kill and landing,
    /// [`crate::arming`]). A latched fault stays latched.
    pub fn disarm(&mut self) {
        self.armed = false;
        let _ = self.write_zero();
    }

    /// Ticks run since construction.
    pub fn ticks(&self) -> u32 {
        self.ticks
    }

    /// The control period the clock counts, ns: `dt_s` to the nearest nanosecond.
    pub fn period_ns(&self) -> u32 {
        self.period_ns
    }

    /// The time of the next tick, ns: whole periods, no rounding ([`TickReport::time_ns`]).
    pub fn time_ns(&self) -> u64 {
        u64::from(self.ticks) * u64::from(self.period_ns)
    }

    /// Periods missed on held commands for a sensor not ready or a bus error, so far.
    pub fn held(&self) -> u32 {
        self.held
    }

    /// The control period, s.
    pub fn dt_s(&self) -> f32 {
        self.dt_s
    }

    /// The most recent telemetry frames.
    pub fn telemetry(&self) -> &HistoryBuf<Frame, N> {
        &self.telemetry
    }

    /// The controller.
    pub fn controller(&self) -> &C {
        &self.controller
    }

    /// The controller, to be replaced (a new one started at the measured state when the loop
    /// arms again, as flight stacks reset their controllers at arming).
    pub fn controller_mut(&mut self) -> &mut C {
        &mut self.controller
    }

    /// The ESC channels.
    pub fn escs(&self) -> &[E; 4] {
        &self.escs
    }

    /// The state source.
    pub fn sensors(&self) -> &S {
        &self.sensors
    }

    /// The reference the loop samples.
    pub fn trajectory(&self) -> &T {
        &self.trajectory
    }

    /// The state source (a simulator feeds it between ticks).
    pub fn sensors_mut(&mut self) -> &mut S {
        &mut self.sensors
    }

    /// The battery sensor.
    pub fn battery_mut(&mut self) -> &mut B {
        &mut self.battery
    }

    /// The reference source (a replay feeds it between ticks).
    pub fn trajectory_mut(&mut self) -> &mut T {
        &mut self.trajectory
    }
}

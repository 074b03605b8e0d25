//! The flight: one period per data-ready edge, the pilot and the pose through their links,
//! arming and failsafe by `firmware::arming`, telemetry out.
//!
//! Each period:
//! 1. the receiver's bytes into `drivers::crsf::Receiver`, the MAVLink bytes into the pose
//!    link (`drivers::mocap::PoseLink`), the ESCs' last replies into their telemetry;
//! 2. what the firmware measures and the pilot's channels step the arming machine through
//!    `firmware::supervise` (the harness runs the same): its command arms the loop (the
//!    estimator and a new controller started at the latest pose, the route's hover point 1 m
//!    above it), disarms it (zero throttle at once), or holds a point in the route's place
//!    (where the failsafe began; sinking at the land rate to land or descend);
//! 3. the loop's tick, the DShot frames, the telemetry due (`drivers::telemetry`), a
//!    STATUSTEXT for every event and every new refusal, and `TIMESYNC` (the answer to the
//!    motion-capture computer's request, and a request once a second), by which each fix is
//!    dated and fused at the instant it describes.
//!
//! While disarmed the loop does not run the estimator, so the gyro is read here for the
//! checks (at rest; the tilt from the accelerometer).
//!
//! Past the pose timeout (`firmware::estimated::POSE_TIMEOUT_S`, 0.5 s) the estimator runs on
//! the IMU and the motors alone (`Estimated::set_dead_reckoning`), and the machine's pose-loss
//! descent flies on that.

use crate::config::{controller_config, estimator_config, ARM_MS, POLE_PAIRS, RATE_HZ};
use crate::dshot::Port;
use crate::failsafe::halt;
use crate::links::Io;
use crate::parts::{publish, Bench, DataReady, Paced, Period, StopFrames};
use crate::report;
use bctt_core::reference::Hover;
use drivers::crsf::{self, Receiver};
use drivers::dshot::EscTelemetry;
use drivers::imu::SpiImu;
use drivers::mocap::PoseLink;
use drivers::telemetry::{MavSeverity, Snapshot, Status, Telemetry};
use firmware::arming::{self, ChannelMap, Event, Limits, State};
use firmware::sensor::{BatterySensor, ImuSample};
use firmware::supervise::{self, Guided, Readings, Supervisor};
use firmware::{Estimated, FlightLoop, Imu, MotorTelemetry};

/// Ticks of the estimator's delayed horizon: above the pose's 10 ticks of delay.
const HORIZON: usize = 12;
/// Bytes read from a link a period.
const PERIOD_BYTES: usize = 256;

type Sensors<S> = Estimated<Paced<S>, PoseLink, EscTelemetry, HORIZON>;
/// The flight loop of this image.
type Loop<S, B> =
    FlightLoop<bctt_core::Bctt, drivers::dshot::Channel<'static>, Sensors<S>, B, Guided<Hover>, 64>;

/// The flight loop on the sensors and the links, for good.
pub fn fly<S, R, B, L>(
    imu: SpiImu<S>,
    mut drdy: R,
    vbat: B,
    mut port: Port,
    mut period: Period,
    mut esc: EscTelemetry,
    mut io: L,
) -> !
where
    S: embedded_hal::spi::SpiDevice,
    R: DataReady,
    B: BatterySensor,
    L: Io,
{
    let Some(config) = controller_config() else {
        halt()
    };
    let start = estimator::Start {
        position: [0.0; 3],
        velocity: [0.0; 3],
        euler: [0.0; 3],
        motor: [0.0; 4],
    };
    let Ok(est) = estimator::Estimator::<HORIZON>::new(estimator_config(), &start) else {
        halt()
    };
    let dt = config.dt();
    let m0 = bctt_core::Measurement::at_rest([0.0; 3], 0.0, 0.0);
    let hold = Hover {
        position: [0.0, 0.0, 1.0],
        yaw: 0.0,
    };
    let paced = Paced {
        imu,
        ready: false,
        last: ImuSample::default(),
    };
    let pose = PoseLink::new(libm::roundf(0.5 / dt) as u32);
    let mut sensors: Sensors<S> = Estimated::new(paced, pose, EscTelemetry::new(POLE_PAIRS), est);
    sensors.set_dead_reckoning(true);
    let mut fl: Loop<S, B> = FlightLoop::new(
        bctt_core::Bctt::new(config, &m0),
        port.channels(),
        sensors,
        vbat,
        Guided::new(hold),
        dt,
    );
    // ESCs arm on two seconds of stop frames, before anything else.
    let mut feed = StopFrames {
        port: &mut port,
        period: &mut period,
        telemetry: &mut esc,
    };
    embedded_hal::delay::DelayNs::delay_ms(&mut feed, ARM_MS);
    let mut receiver = Receiver::new(dt);
    let hover_n = config.model().m * config.model().g;
    let mut supervisor = Supervisor::new(Limits::new(dt), hover_n);
    let mut telemetry = Telemetry::new();
    let mut buf = [0u8; PERIOD_BYTES];
    let mut periods = 0u32;
    let mut meter = report::Meter::default();
    period.watch();
    loop {
        // The data-ready edge, or one and a half periods without one.
        let mut ready = drdy.take();
        while !ready && !period.wrapped() {
            ready = drdy.take();
        }
        period.restart();
        periods = periods.wrapping_add(1);
        let t0 = meter.now();
        let n = io.receiver(&mut buf);
        receiver.period(&buf[..n]);
        let n = io.mavlink(&mut buf);
        let now_ns = fl.time_ns();
        fl.sensors_mut().pose_mut().period_at(&buf[..n], now_ns);
        let s = fl.sensors_mut();
        s.imu_mut().ready = ready;
        let t1 = meter.now();
        port.collect(s.telemetry_mut());
        io.replies(s.telemetry_mut());
        let t2 = meter.now();
        let readings = readings(&mut fl);
        let health = supervisor.health(&readings);
        let pilot = receiver
            .channels()
            .map(|c| arming::pilot(&c.map(crsf::channel_us), &ChannelMap::default()));
        let at = whereabouts(&mut fl);
        let p = supervisor.period(&mut fl, pilot, &health, &at);
        if p.arm {
            arm(&mut fl, config);
        }
        let t3 = meter.now();
        let rep = fl.tick();
        let t4 = meter.now();
        port.send();
        let t5 = meter.now();
        let vz = rep.measurement.map_or(0.0, |m| m.velocity[2]);
        supervisor.flew(vz, rep.output.map(|o| o.thrust));
        let mut out = |b: &[u8]| io.send(b);
        say(&mut telemetry, p.step.event, p.refusal, &mut out);
        let snap = snapshot(&fl, rep.measurement);
        let status = match (fl.fault(), supervisor.machine().state()) {
            (Some(_), _) => Status::Fault,
            (None, State::Disarmed | State::Cut) => Status::Standby,
            (None, State::Armed) => Status::Active,
            (None, _) => Status::Failsafe,
        };
        telemetry.period(periods, RATE_HZ, status, &snap, &mut out);
        // TIMESYNC: the answer to the peer's request, and a request of the board's own once
        // a second, which dates the fixes (`drivers::mocap::TimeSync`).
        let request = periods % RATE_HZ == 0;
        for m in fl
            .sensors_mut()
            .pose_mut()
            .timesync(request)
            .iter()
            .flatten()
        {
            telemetry.send(m, &mut out);
        }
        bench(&mut fl, &port);
        let t6 = meter.now();
        // The period's work besides the tick and the DShot exchange, and an armed tick.
        meter.add(0, &[(t0, t1), (t2, t3), (t5, t6)]);
        if fl.is_armed() {
            meter.add(1, &[(t3, t4)]);
        }
        report::flying(&fl, periods, supervisor.machine().state(), &meter);
    }
}

/// What the firmware measures, for the checks and the failsafe. While disarmed the loop reads
/// no sensor, so the gyro is read here.
fn readings<S: embedded_hal::spi::SpiDevice, B: BatterySensor>(fl: &mut Loop<S, B>) -> Readings {
    let armed = fl.is_armed();
    let s = fl.sensors_mut();
    if !armed {
        let p = s.imu_mut();
        if let Ok(x) = p.imu.read() {
            p.last = x;
        }
    }
    let imu = s.imu_mut().last;
    let silent = match s.telemetry_mut().read() {
        Ok(_) => None,
        Err(
            drivers::dshot::TelemetryError::NotYet(m) | drivers::dshot::TelemetryError::Lost(m),
        ) => Some(m),
    };
    let pose = !s.pose_mut().stale();
    // Armed, the tick has read the battery (its ADC conversion takes some 25 us): its
    // reading, kept in the telemetry ring, serves; disarmed, nothing else reads it.
    let battery_v = match fl.telemetry().recent().filter(|_| armed) {
        Some(f) => f.battery_v,
        None => fl.battery_mut().voltage().unwrap_or(0.0),
    };
    Readings {
        gyro: Some(imu.gyro),
        tilt_rad: supervise::tilt_from_accel(imu.accel),
        silent_motor: silent,
        pose,
        battery_v,
    }
}

/// Where the vehicle is: the estimate while armed, the latest pose while disarmed (the loop
/// has not run the estimator).
fn whereabouts<S: embedded_hal::spi::SpiDevice, B: BatterySensor>(
    fl: &mut Loop<S, B>,
) -> bctt_core::Measurement {
    let armed = fl.is_armed();
    let s = fl.sensors_mut();
    match s.pose_mut().latest().filter(|_| !armed) {
        Some(f) => bctt_core::Measurement {
            position: f.position,
            euler: f.euler,
            ..bctt_core::Measurement::default()
        },
        None => firmware::estimated::measurement(s.estimator().last()),
    }
}

/// Arm: the estimator and a controller started where the pose says the vehicle is (the
/// disarmed loop ran neither), the route's hover point 1 m above it.
fn arm<S: embedded_hal::spi::SpiDevice, B: BatterySensor>(
    fl: &mut Loop<S, B>,
    config: bctt_core::Config,
) {
    let s = fl.sensors_mut();
    if let Some(f) = s.pose_mut().latest() {
        let start = estimator::Start {
            position: f.position,
            velocity: [0.0; 3],
            euler: f.euler,
            motor: [0.0; 4],
        };
        if let Ok(e) = estimator::Estimator::new(estimator_config(), &start) {
            s.restart(e);
        }
    }
    let m = firmware::estimated::measurement(s.estimator().last());
    *fl.controller_mut() = bctt_core::Bctt::new(config, &m);
    let route = fl.trajectory_mut().route_mut();
    route.position = [
        m.position[0],
        m.position[1],
        m.position[2] + supervise::TAKEOFF_M,
    ];
    route.yaw = m.euler[2];
    let _ = fl.arm(&mut NoWait, 0);
}

/// STATUSTEXT of this period's event, and of a pre-arm check newly failing while disarmed.
fn say(
    telemetry: &mut Telemetry,
    event: Option<Event>,
    refusal: Option<arming::Refusal>,
    out: &mut impl FnMut(&[u8]),
) {
    use core::fmt::Write;
    let mut text: heapless::String<64> = heapless::String::new();
    if let Some(e) = event {
        let _ = write!(text, "{e}");
        let severity = drivers::telemetry::severity(e.level());
        telemetry.text(severity, &text, out);
        report::event(&text);
    }
    if let Some(r) = refusal {
        text.clear();
        let _ = write!(text, "{r}");
        telemetry.text(MavSeverity::MAV_SEVERITY_WARNING, &text, out);
        report::event(&text);
    }
}

fn snapshot<C, E, S, B, T>(
    fl: &FlightLoop<C, E, S, B, T, 64>,
    m: Option<bctt_core::Measurement>,
) -> Snapshot
where
    C: firmware::FlightController,
    E: embedded_hal::pwm::SetDutyCycle,
    S: firmware::sensor::StateSource,
    B: BatterySensor,
    T: bctt_core::Trajectory,
{
    let m = m.unwrap_or_default();
    Snapshot {
        time_ms: (fl.time_ns() / 1_000_000) as u32,
        battery_v: fl.telemetry().recent().map_or(0.0, |f| f.battery_v),
        euler: m.euler,
        rates: m.rates,
        position: m.position,
        velocity: m.velocity,
    }
}

fn bench<S: embedded_hal::spi::SpiDevice, B: BatterySensor>(fl: &mut Loop<S, B>, port: &Port) {
    let (ticks, armed, fault) = (fl.ticks(), fl.is_armed(), fl.fault().is_some());
    let s = fl.sensors_mut();
    let (imu, tel) = (s.imu_mut().last, *s.telemetry_mut());
    publish(Bench {
        gyro: imu.gyro,
        accel: imu.accel,
        motor: MotorTelemetry::read(&mut { tel }).unwrap_or_default(),
        corrupt: tel.corrupt(),
        stalls: port.stalls(),
        ticks,
        state: match (fault, armed) {
            (true, _) => 2,
            (false, true) => 1,
            (false, false) => 0,
        },
    });
}

/// No wait: the ESCs have had their stop frames.
struct NoWait;

impl embedded_hal::delay::DelayNs for NoWait {
    fn delay_ns(&mut self, _: u32) {}
}

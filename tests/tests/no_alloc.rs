//! No heap allocation anywhere on the control path: a counting global allocator watches the
//! controller steps, the PD steps and the firmware ticks of a real flight.
//!
//! A global allocator is an `unsafe impl`; it only forwards to `System` and counts.
#![allow(unsafe_code)]

use firmware_sim::cli::{flight_spec, ControllerKind, FlightArgs};
use firmware_sim::hal::{SimBattery, SimEsc, SimSensors, SimSource};
use firmware_sim::observe::{Observer, Row};
use firmware_sim::sim::{self, measure, AnyController};
use firmware_sim::spec::Traj;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static WATCHING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if WATCHING.with(|w| w.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn watched<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    WATCHING.with(|w| w.set(true));
    let out = f();
    WATCHING.with(|w| w.set(false));
    (out, ALLOCATIONS.load(Ordering::SeqCst) - before)
}

struct Record(Vec<Row>);
impl Observer for Record {
    fn row(&mut self, r: &Row) -> std::io::Result<()> {
        self.0.push(*r);
        Ok(())
    }
}

#[test]
fn the_counter_sees_an_allocation() {
    let (b, n) = watched(|| Box::new(std::hint::black_box(7u64)));
    assert_eq!(*b, 7);
    assert_eq!(n, 1);
}

#[test]
fn the_control_path_never_allocates() {
    let args = FlightArgs {
        scenario: "paper".into(),
        pd_gains: "flying".into(),
        // The designed preset, every disturbance at full size: its yaw supervisor yields and
        // takes yaw back within these 5 s.
        gains: Some("tuned".into()),
        duration: Some(5.0),
        ..FlightArgs::default()
    };
    let spec = flight_spec(&args, ControllerKind::Bcttc).unwrap();
    let mut rec = Record(Vec::new());
    sim::fly(&spec, &mut rec, &mut |_, _| {}).unwrap();
    let rows = rec.0;
    assert_eq!(rows.len(), 5000);
    let yielded = |r: &Row| r.output.is_some_and(|o| o.yaw_yielded);
    assert!(rows.iter().any(yielded) && !rows.iter().all(yielded));

    // The BCTTC and the PD, step by step over the recorded flight.
    let AnyController::Bctt(mut bctt) = sim::build_controller(&spec, 1e-3).unwrap() else {
        panic!()
    };
    let mut pd = bctt_core::Pd::new(spec.nominal, bctt_core::PdGains::flying());
    let meas: Vec<_> = rows.iter().map(|r| (measure(&r.x), r.reference)).collect();
    let (ok, n) = watched(|| {
        let mut ok = 0usize;
        for (m, r) in &meas {
            ok += usize::from(bctt.step(m, r).is_ok());
            ok += usize::from(pd.step(m, r).is_ok());
        }
        ok
    });
    assert_eq!(ok, 2 * meas.len());
    assert_eq!(
        n,
        0,
        "{n} allocations in {} controller steps",
        2 * meas.len()
    );

    // The firmware loop: arm, then tick against the recorded states.
    let AnyController::Bctt(ctrl) = sim::build_controller(&spec, 1e-3).unwrap() else {
        panic!()
    };
    let mut fw: firmware::FlightLoop<_, _, _, _, _, 64> = firmware::FlightLoop::new(
        *ctrl,
        [SimEsc::default(); 4],
        SimSensors {
            measurement: meas[0].0,
        },
        SimBattery { volts: 14.8 },
        Traj::Paper,
        1e-3,
    );
    let (faults, n) = watched(|| {
        let mut clock = firmware_sim::hal::SimClock::default();
        fw.arm(&mut clock, 100).unwrap();
        let mut faults = 0;
        for (m, _) in &meas {
            fw.sensors_mut().measurement = *m;
            faults += usize::from(fw.tick().fault.is_some());
        }
        faults
    });
    assert_eq!(faults, 0);
    assert_eq!(n, 0, "{n} allocations in {} firmware ticks", meas.len());

    // The loop on its own sensors: IMU, pose fix and telemetry through the estimator, the
    // samples drawn beforehand by the `mocap` sensor model from the recorded flight.
    let mocap = firmware_sim::sensors::SensorProfile::MOCAP;
    let mut model = firmware_sim::sensors::SensorModel::new(mocap, 1e-3, 1);
    let plant = plant::Plant::new(spec.params, plant::NoDisturbance);
    let samples: Vec<_> = rows
        .iter()
        .map(|r| model.sample(&r.x, plant.specific_force(r.t, &r.x)))
        .collect();
    let mocap_spec = firmware_sim::spec::FlightSpec {
        sensors: firmware_sim::sensors::Sensing::Modelled {
            name: "mocap".into(),
            profile: mocap,
        },
        ..spec.clone()
    };
    let SimSource::Estimated(source) = sim::build_source(&mocap_spec, 1e-3).unwrap() else {
        panic!()
    };
    let AnyController::Bctt(ctrl) = sim::build_controller(&mocap_spec, 1e-3).unwrap() else {
        panic!()
    };
    let mut fw: firmware::FlightLoop<_, _, _, _, _, 64> = firmware::FlightLoop::new(
        *ctrl,
        [SimEsc::default(); 4],
        *source,
        SimBattery { volts: 14.8 },
        Traj::Paper,
        1e-3,
    );
    let (faults, n) = watched(|| {
        let mut clock = firmware_sim::hal::SimClock::default();
        fw.arm(&mut clock, 100).unwrap();
        let mut faults = 0;
        for (imu, pose, tel) in &samples {
            let s = fw.sensors_mut();
            s.imu_mut().sample = *imu;
            s.pose_mut().fix = *pose;
            s.telemetry_mut().speeds = *tel;
            faults += usize::from(fw.tick().fault.is_some());
        }
        faults
    });
    assert_eq!(faults, 0);
    assert_eq!(
        n,
        0,
        "{n} allocations in {} estimated firmware ticks",
        samples.len()
    );
}

//! The replay image for QEMU's `netduinoplus2` (an STM32F405): the firmware path of the flashed
//! image, fed a recorded SIL flight instead of sensors.
//!
//! What differs from the flashed image, all behind the `qemu` feature: no clock tree is set up
//! (QEMU models no RCC, so a PLL never reports lock; the core runs at whatever QEMU emulates),
//! the ESC channels keep their duty in memory instead of driving TIM8, the measurements, supply
//! and references come from `replay.bin` (written by `bctt-replay record`) over semihosting,
//! and the results are printed over semihosting. The controller, the flight loop, the volts to
//! duty conversion and the arithmetic are those of the flashed image.
//!
//! Instruction counts: QEMU runs with `-icount shift=0`, one instruction per nanosecond of
//! virtual time, and SysTick counts the emulated core clock. A loop of known length (two
//! Thumb-2 instructions an iteration, `subs` and `bne`) calibrates SysTick counts per
//! instruction; each tick's count is the SysTick difference across it, divided by that.
//!
//! Printed, one `name value` a line: `ticks`, `hash` (the same FNV-1a as `bctt-replay hash`),
//! `systick_per_kinsn` (SysTick counts per 1000 instructions), `tick_instructions` and
//! `bctt_instructions` (mean per tick: the whole flight-loop tick, `FlightLoop::tick`, without
//! the replay's loading of the record and hashing of the outputs; and the controller's step
//! with the identifications that follow it, `FlightController::observe`), `step_instructions`
//! (the step alone, `FlightController::control`),
//! `tick_instructions_max` (the longest tick of the replay), `stack_bytes` (the high-water
//! mark).
//!
//! With `px4` the replay runs PX4's cascade on the same records (`bctt_instructions` is then its
//! step's count). With `sensors` it replays a sensor recording (`bctt-replay record-sensors`):
//! the IMU samples, pose fixes and ESC telemetry of a `mocap` flight, through the estimator
//! into the controller, the tick a real flight runs.
//!
//! The ESC channels are the memory cells of `failsafe::ESC_DUTY`; a panic or a hard fault stops
//! them and prints them (`failsafe.rs`).

use crate::count::{calibrate, elapsed};
use crate::failsafe::MemEsc;
use cortex_m::peripheral::{syst::SystClkSource, SYST};
use cortex_m_semihosting::{debug, hprintln, nr, syscall};
use firmware::replay::{Record, Replay, Tick, RECORD_BYTES};
use firmware::{ControlOutput, FlightController};

/// The controller replayed: the BCTTC, or with `px4` PX4's cascade.
#[cfg(not(feature = "px4"))]
type Controller = bctt_core::Bctt;
/// The controller replayed: the BCTTC, or with `px4` PX4's cascade.
#[cfg(feature = "px4")]
type Controller = bctt_core::Px4;

#[cfg(not(any(feature = "px4", feature = "sensors")))]
fn controller(first: &Record) -> Option<Controller> {
    firmware::replay::replay_controller(first)
}

#[cfg(all(feature = "sensors", not(feature = "px4")))]
fn controller(first: &Record) -> Option<Controller> {
    firmware::replay::replay_sensor_controller(first)
}

#[cfg(all(feature = "sensors", feature = "px4"))]
compile_error!("the sensor replay flies the BCTTC: `sensors` and `px4` do not go together");

/// One tick's record: the state, or with `sensors` what the sensors read.
#[cfg(not(feature = "sensors"))]
type Rec = Record;
/// One tick's record: the state, or with `sensors` what the sensors read.
#[cfg(feature = "sensors")]
type Rec = firmware::replay::SensorRecord;

/// Where the records go: the recorded state, or the sensors through the estimator started at
/// the recording's first record.
#[cfg(not(feature = "sensors"))]
fn source(_start: &Record) -> Option<<Rec as Tick>::Source> {
    Some(firmware::replay::ReplayedState::default())
}

#[cfg(feature = "sensors")]
fn source(start: &Record) -> Option<<Rec as Tick>::Source> {
    firmware::replay::replay_sensors(&start.measurement)
}

/// Whether the first record is the start only (a sensor recording) or also the first tick.
const START_ONLY: bool = cfg!(feature = "sensors");

#[cfg(feature = "px4")]
fn controller(_first: &Record) -> Option<Controller> {
    firmware::replay::replay_px4()
}

/// Records read per semihosting call.
const CHUNK: usize = 16;

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    crate::failsafe::report_and_exit(info)
}

/// The tick of the replay at which `panic-test` and `hardfault-test` fail.
#[cfg(any(feature = "panic-test", feature = "hardfault-test"))]
const FAIL_AT_TICK: u32 = 2000;

fn fail(what: &str) -> ! {
    hprintln!("error: {}", what);
    exit(debug::EXIT_FAILURE)
}

/// End the emulation with `status` (semihosting SYS_EXIT); waits if the host ignores it.
fn exit(status: debug::ExitStatus) -> ! {
    debug::exit(status);
    loop {
        cortex_m::asm::wfi();
    }
}

/// The controller, with the SysTick counts of its steps and of its steps with the
/// identifications after them.
struct Timed<C> {
    inner: C,
    counts: u64,
    step_counts: u64,
}

impl<C: FlightController> FlightController for Timed<C> {
    fn control(
        &mut self,
        meas: &bctt_core::Measurement,
        reference: &bctt_core::Reference,
    ) -> Result<ControlOutput, bctt_core::StepError> {
        let t0 = SYST::get_current();
        let out = self.inner.control(meas, reference);
        let counts = u64::from(elapsed(t0, SYST::get_current()));
        self.counts += counts;
        self.step_counts += counts;
        out
    }

    fn set_supply(&mut self, volts: f32) -> Result<(), bctt_core::StepError> {
        self.inner.set_supply(volts)
    }

    fn set_thrust_factor(&mut self, factor: f32) -> Result<(), bctt_core::StepError> {
        self.inner.set_thrust_factor(factor)
    }

    fn set_drag_factor(&mut self, factor: f32) -> Result<(), bctt_core::StepError> {
        self.inner.set_drag_factor(factor)
    }

    fn observe(&mut self, meas: &bctt_core::Measurement, voltages: &[f32; 4]) {
        let t0 = SYST::get_current();
        self.inner.observe(meas, voltages);
        self.counts += u64::from(elapsed(t0, SYST::get_current()));
    }

    fn identified_drag_factor(&self) -> Option<f32> {
        self.inner.identified_drag_factor()
    }

    fn identified_back_emf_factor(&self) -> Option<f32> {
        self.inner.identified_back_emf_factor()
    }
}

struct NoDelay;
impl embedded_hal::delay::DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

/// Read up to `buf.len()` bytes of the open file `fd`; the number read.
fn read(fd: usize, buf: &mut [u8]) -> usize {
    // SAFETY: SYS_READ writes at most `buf.len()` bytes into `buf` and returns how many it did
    // not read.
    let left = unsafe { syscall!(READ, fd, buf.as_mut_ptr(), buf.len()) };
    buf.len().saturating_sub(left)
}

pub fn run() -> ! {
    let Some(mut cp) = cortex_m::Peripherals::take() else {
        fail("peripherals taken")
    };
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(0x00FF_FFFF);
    cp.SYST.clear_current();
    cp.SYST.enable_counter();
    let per_kinsn = calibrate();
    if per_kinsn == 0 {
        fail("SysTick does not count");
    }

    let name = b"replay.bin\0";
    // SAFETY: a NUL-terminated name and its length without the NUL.
    let fd = unsafe { syscall!(OPEN, name.as_ptr(), nr::open::R_BINARY, name.len() - 1) };
    if fd == usize::MAX {
        fail("cannot open replay.bin");
    }
    let mut head = [0u8; RECORD_BYTES];
    if read(fd, &mut head) < RECORD_BYTES {
        fail("replay.bin holds no record");
    }
    let first = Record::decode(&head);
    let Some(bctt) = controller(&first) else {
        fail("controller configuration")
    };
    let Some(src) = source(&first) else {
        fail("estimator configuration")
    };
    let mut replay: Replay<Timed<Controller>, 64, MemEsc, <Rec as Tick>::Source> =
        Replay::with_source(
            Timed {
                inner: bctt,
                counts: 0,
                step_counts: 0,
            },
            core::array::from_fn(MemEsc),
            src,
            &mut NoDelay,
        );
    let mut tick_counts = 0u64;
    let mut tick_max = 0u32;
    let mut buf = [0u8; CHUNK * <Rec as Tick>::BYTES];
    let mut got = if START_ONLY {
        read(fd, &mut buf)
    } else {
        // The first record is also the first tick.
        buf[..RECORD_BYTES].copy_from_slice(&head);
        RECORD_BYTES + read(fd, &mut buf[RECORD_BYTES..])
    };
    let size = <Rec as Tick>::BYTES;
    while got >= size {
        for chunk in buf[..got - got % size].chunks_exact(size) {
            let Some(r) = Rec::decode_bytes(chunk) else {
                fail("record size")
            };
            #[cfg(feature = "panic-test")]
            if replay.ticks == FAIL_AT_TICK {
                panic!("forced at tick {} (panic-test)", FAIL_AT_TICK);
            }
            #[cfg(feature = "hardfault-test")]
            if replay.ticks == FAIL_AT_TICK {
                // An undefined instruction: a usage fault, escalated to a hard fault (the
                // configurable faults are off).
                cortex_m::asm::udf();
            }
            // The tick alone: loading the record and hashing the outputs are the replay's own
            // work, which a flight does not do.
            replay.load(&r);
            let t0 = SYST::get_current();
            let rep = replay.flight.tick();
            let counts = elapsed(t0, SYST::get_current());
            replay.record(&rep);
            tick_counts += u64::from(counts);
            tick_max = tick_max.max(counts);
        }
        got = read(fd, &mut buf);
    }
    // SAFETY: closes the file opened above.
    unsafe { syscall!(CLOSE, fd) };
    let ticks = u64::from(replay.ticks);
    let per_tick = |counts: u64| counts * 1000 / per_kinsn / ticks.max(1);
    hprintln!("ticks {}", ticks);
    hprintln!("hash 0x{:016x}", replay.hash.value());
    hprintln!("systick_per_kinsn {}", per_kinsn);
    hprintln!("tick_instructions {}", per_tick(tick_counts));
    hprintln!(
        "tick_instructions_max {}",
        u64::from(tick_max) * 1000 / per_kinsn
    );
    hprintln!(
        "bctt_instructions {}",
        per_tick(replay.flight.controller().counts)
    );
    hprintln!(
        "step_instructions {}",
        per_tick(replay.flight.controller().step_counts)
    );
    hprintln!("stack_bytes {}", crate::stack::high_water_bytes());
    exit(debug::EXIT_SUCCESS)
}

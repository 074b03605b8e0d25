//! What the flashed image tells of its boot. In QEMU (`qemu-boot`) it prints over semihosting,
//! one line a fact, and ends the emulation after [`HOLD_PERIODS`] periods of holding zero; on
//! a board the same facts are in the exported `BCTT_BENCH` and, with `defmt`, in the flight
//! loop's log.

use crate::dshot::Port;
use drivers::imu::{Chip, ImuError};

/// Periods of zero throttle the QEMU boot holds before it reports them and exits: one second.
#[cfg(feature = "qemu-boot")]
pub const HOLD_PERIODS: u32 = crate::config::RATE_HZ;

#[cfg(feature = "qemu-boot")]
use cortex_m_semihosting::{debug, hprintln};

/// The bus is up.
pub fn boot(setup_hz: u32) {
    #[cfg(feature = "qemu-boot")]
    hprintln!(
        "boot: SPI1 at {} Hz for the IMU's set-up; DShot600 on PC6-PC9",
        setup_hz
    );
    let _ = setup_hz;
}

/// No gyro: by name, with what the bus answered.
pub fn no_gyro(e: ImuError) {
    #[cfg(feature = "qemu-boot")]
    match e {
        ImuError::UnknownChip(who) => hprintln!(
            "gyro: none on SPI1: WHO_AM_I (0x75) answered 0x{:02x}, where an MPU6000 answers 0x68, \
             an ICM20602 0x12, an ICM20689 0x98, an MPU6500 0x70, an ICM42688P 0x47; \
             holding zero throttle",
            who
        ),
        ImuError::Bus => hprintln!("gyro: none on SPI1: the bus failed; holding zero throttle"),
        ImuError::Stuck => hprintln!("gyro: stuck on SPI1; holding zero throttle"),
    }
    let _ = e;
}

/// The gyro found, and the clock of its bursts.
pub fn gyro(chip: Chip, data_hz: u32) {
    #[cfg(feature = "qemu-boot")]
    hprintln!("gyro: {:?} on SPI1, bursts at {} Hz", chip, data_hz);
    let _ = (chip, data_hz);
}

/// Holding zero: in QEMU, after [`HOLD_PERIODS`] periods, the frames sent and the exchanges
/// given up, and `true` (the hold ends there).
pub fn holding(periods: u32, port: &Port) -> bool {
    #[cfg(feature = "qemu-boot")]
    if periods >= HOLD_PERIODS {
        let f = port.frames();
        let throttle = f.map(|w| w >> 5);
        hprintln!(
            "motors: {} periods held at zero throttle: frames 0x{:04x} 0x{:04x} 0x{:04x} 0x{:04x}, \
             throttle {} {} {} {} on M1-M4",
            periods, f[0], f[1], f[2], f[3], throttle[0], throttle[1], throttle[2], throttle[3]
        );
        hprintln!(
            "dshot: {} of {} exchanges stalled (QEMU models neither TIM8 nor DMA2)",
            port.stalls(),
            periods
        );
        return true;
    }
    let _ = (periods, port);
    false
}

/// Periods the QEMU flight on the memory gyro runs after its 2 s of stop frames (the script
/// of [`Script`]).
#[cfg(feature = "qemu-boot")]
pub const FLIGHT_PERIODS: u32 = 2500;

/// SysTick counts per 1000 instructions, from the calibration of [`costs`].
#[cfg(feature = "qemu-boot")]
static PER_KINSN: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(168);

/// Instruction counts of stretches of the QEMU flight: `[0]` the period's work besides the
/// loop's tick and the DShot exchange (the links, the receiver, the pose link, the checks, the
/// arming machine, STATUSTEXT and telemetry), `[1]` the tick of an armed loop. A no-op on a
/// board.
#[derive(Default)]
pub struct Meter {
    #[cfg(feature = "qemu-boot")]
    sum: [u64; 2],
    #[cfg(feature = "qemu-boot")]
    max: [u32; 2],
    #[cfg(feature = "qemu-boot")]
    n: [u32; 2],
}

impl Meter {
    /// SysTick now (0 on a board).
    pub fn now(&self) -> u32 {
        #[cfg(feature = "qemu-boot")]
        return cortex_m::peripheral::SYST::get_current();
        #[cfg(not(feature = "qemu-boot"))]
        0
    }

    /// One period's stretches of kind `k`, each from SysTick `t0` to `t1` (a down-counter with
    /// its current reload), summed.
    pub fn add(&mut self, k: usize, spans: &[(u32, u32)]) {
        #[cfg(feature = "qemu-boot")]
        if let (Some(s), Some(m), Some(n)) =
            (self.sum.get_mut(k), self.max.get_mut(k), self.n.get_mut(k))
        {
            let span = cortex_m::peripheral::SYST::get_reload() + 1;
            let per = PER_KINSN.load(core::sync::atomic::Ordering::Relaxed).max(1);
            let counts: u64 = spans
                .iter()
                .map(|&(t0, t1)| u64::from((t0 + span - t1) % span))
                .sum();
            let insn = (counts * 1000 / u64::from(per)) as u32;
            *s += u64::from(insn);
            *m = (*m).max(insn);
            *n += 1;
        }
        let _ = (k, spans);
    }
}

/// An event or a refusal, in words (what the STATUSTEXT says): over semihosting in QEMU.
pub fn event(text: &str) {
    #[cfg(feature = "qemu-boot")]
    hprintln!("event: {}", text);
    let _ = text;
}

/// The loop's state after each period: in QEMU, once [`FLIGHT_PERIODS`] have passed, the state,
/// the fault and the stack's high-water mark, then the exit.
pub fn flying<C, E, S, B, T, const N: usize>(
    fl: &firmware::FlightLoop<C, E, S, B, T, N>,
    periods: u32,
    state: firmware::arming::State,
    meter: &Meter,
) where
    C: firmware::FlightController,
    E: embedded_hal::pwm::SetDutyCycle,
    S: firmware::sensor::StateSource,
    B: firmware::sensor::BatterySensor,
    T: bctt_core::reference::Trajectory,
{
    #[cfg(feature = "qemu-boot")]
    if periods >= FLIGHT_PERIODS {
        hprintln!(
            "loop: {:?}, {} ticks, {} held, fault {:?}",
            state,
            fl.ticks(),
            fl.held(),
            fl.fault()
        );
        for (k, name) in ["period_work_instructions", "armed_tick_instructions"]
            .iter()
            .enumerate()
        {
            let mean = meter.sum[k] / u64::from(meter.n[k].max(1));
            hprintln!(
                "{} {} (longest {}, over {} periods)",
                name,
                mean,
                meter.max[k],
                meter.n[k]
            );
        }
        hprintln!("stack_bytes {}", crate::stack::high_water_bytes());
        debug::exit(debug::EXIT_SUCCESS);
    }
    let _ = (fl, periods, state, meter);
}

/// The links of the QEMU flight, scripted by period (QEMU's USARTs have nothing on them, and
/// it models no DMA for the ESCs' replies):
/// - to period 500 nothing: the receiver is not linked, and arming is refused by name;
/// - from 500 a CRSF frame every 4 ms (the arm switch off, throttle low), an ATT_POS_MOCAP
///   every 10 ms (at the origin, level) and a stopped motor's reply from each ESC every period;
/// - at 1000 the arm switch on: the checks pass and the loop arms;
/// - at 2000 the kill switch on: the motors are cut.
///
/// Telemetry is counted, its frames read back by the MAVLink parser of `drivers::mocap`'s
/// crate (`telemetry_frames`).
#[cfg(feature = "qemu-boot")]
#[derive(Default)]
pub struct Script {
    period: u32,
    sent: u32,
}

#[cfg(feature = "qemu-boot")]
impl crate::links::Io for Script {
    fn receiver(&mut self, buf: &mut [u8]) -> usize {
        self.period += 1;
        let p = self.period;
        if p < 500 || p % 4 != 0 {
            return 0;
        }
        let mut ch = [992u16; 16];
        ch[2] = 172;
        ch[4] = if p >= 1000 { 1811 } else { 172 };
        ch[6] = if p >= 2000 { 1811 } else { 172 };
        let f = drivers::crsf::channels_frame(&ch);
        buf[..f.len()].copy_from_slice(&f);
        f.len()
    }

    fn mavlink(&mut self, buf: &mut [u8]) -> usize {
        let p = self.period;
        if p < 500 || p % 10 != 0 {
            return 0;
        }
        let fix = firmware::sensor::PoseFix {
            position: [0.0; 3],
            euler: [0.0; 3],
        };
        let mut n = 0;
        drivers::mocap::encode_mocap(&fix, u64::from(p) * 1000, p as u8, &mut |b: &[u8]| {
            let m = b.len().min(buf.len() - n);
            buf[n..n + m].copy_from_slice(&b[..m]);
            n += m;
        });
        n
    }

    fn send(&mut self, bytes: &[u8]) {
        self.sent = self.sent.wrapping_add(bytes.len() as u32);
    }

    fn replies(&mut self, telemetry: &mut drivers::dshot::EscTelemetry) {
        use drivers::dshot::{encode_reply, reply_word, STOPPED};
        if self.period >= 500 {
            for m in 0..4 {
                telemetry.receive(m, Some(encode_reply(reply_word(STOPPED))));
            }
        }
    }
}

/// The drivers' work a period, in instructions (QEMU, `-icount shift=0`; `count.rs`): the
/// DShot frame words of four frames with the four replies decoded from a capture that holds
/// them, and one IMU burst scaled and rotated. Printed as `dshot_cpu_instructions` and
/// `imu_cpu_instructions`; the bus time the CPU waits on (the frame, the burst) is not in it.
#[cfg(feature = "qemu-boot")]
pub fn costs(syst: &mut cortex_m::peripheral::SYST) {
    use crate::count::{calibrate, elapsed};
    use cortex_m::peripheral::SYST;
    use drivers::bitbang;
    use drivers::dshot::{encode_reply, frame, reply_word, EscTelemetry, Throttle};
    use drivers::imu::{OutputRate, Rotation, SpiImu};
    use firmware::Imu;
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();
    let per_kinsn = calibrate().max(1);
    PER_KINSN.store(per_kinsn as u32, core::sync::atomic::Ordering::Relaxed);
    let rounds = 100u32;
    // Four replies on PC6-PC9, 40 to 70 samples after the frame, three samples a bit.
    let words = [0x3F47u16, 0x064D, 0xFFF0, reply_word(0x123)];
    let capture: [u16; crate::dshot::CAPTURE_SAMPLES] = core::array::from_fn(|k| {
        let mut port = 0xFFFFu16;
        for (m, w) in words.iter().enumerate() {
            let t = k as i32 - 40 - 10 * m as i32;
            if (0..63).contains(&t) && encode_reply(*w) >> (20 - t / 3) & 1 == 0 {
                port &= !(1 << crate::config::MOTOR_PINS[m]);
            }
        }
        port
    });
    // Made opaque here, so that its computation stays out of the timed stretch.
    let capture = core::hint::black_box(capture);
    let mut out = [0u32; bitbang::FRAME_WORDS];
    let mut tel = EscTelemetry::new(crate::config::POLE_PAIRS);
    let (mut a, mut b, mut c) = (0u64, 0u64, 0u64);
    for r in 0..rounds {
        let t0 = SYST::get_current();
        let t = Throttle::new(48 + r as u16).unwrap_or(Throttle::STOP);
        let frames = [frame(t, false, true); 4];
        bitbang::frame_words(&frames, &crate::config::MOTOR_PINS, &mut out);
        core::hint::black_box(&mut out);
        let t1 = SYST::get_current();
        let capture = core::hint::black_box(&capture);
        let raws = core::hint::black_box(bitbang::replies(capture, &crate::config::MOTOR_PINS));
        let t2 = SYST::get_current();
        for (m, raw) in raws.into_iter().enumerate() {
            tel.receive(m, raw);
        }
        let t3 = SYST::get_current();
        a += u64::from(elapsed(t0, t1));
        b += u64::from(elapsed(t1, t2));
        c += u64::from(elapsed(t2, t3));
    }
    let dshot = a + b + c;
    let per = |c: u64| c * 1000 / per_kinsn / u64::from(rounds);
    hprintln!("dshot_frame_instructions {}", per(a));
    hprintln!("dshot_capture_instructions {}", per(b));
    hprintln!("dshot_decode_instructions {}", per(c));
    let ok = firmware::MotorTelemetry::read(&mut tel).is_ok() && tel.corrupt() == 0;
    let mut imu = SpiImu::new(
        MemoryGyro::default(),
        &mut NoWait,
        OutputRate::Khz1,
        Rotation::Cw180,
    );
    let t0 = SYST::get_current();
    let mut read = 0;
    if let Ok(imu) = imu.as_mut() {
        for _ in 0..rounds {
            read += usize::from(core::hint::black_box(imu.read()).is_ok());
        }
    }
    let imu_counts = u64::from(elapsed(t0, SYST::get_current()));
    hprintln!("dshot_cpu_instructions {}", per(dshot));
    hprintln!("imu_cpu_instructions {}", per(imu_counts));
    if !ok || read != rounds as usize {
        hprintln!(
            "error: the cost run decoded {} and read {} of {}",
            ok,
            read,
            rounds
        );
        debug::exit(debug::EXIT_FAILURE);
    }
}

/// No wait (the cost run's set-up).
#[cfg(feature = "qemu-boot")]
struct NoWait;

#[cfg(feature = "qemu-boot")]
impl embedded_hal::delay::DelayNs for NoWait {
    fn delay_ns(&mut self, _: u32) {}
}

/// A gyro in memory for the QEMU flight: an ICM20602 at rest, level (+1 g on z, a few LSB of
/// noise so that no burst repeats), always ready.
#[cfg(feature = "qemu-boot")]
#[derive(Default)]
pub struct MemoryGyro(u8);

#[cfg(feature = "qemu-boot")]
impl embedded_hal::spi::ErrorType for MemoryGyro {
    type Error = embedded_hal::spi::ErrorKind;
}

#[cfg(feature = "qemu-boot")]
impl embedded_hal::spi::SpiDevice for MemoryGyro {
    fn transaction(
        &mut self,
        ops: &mut [embedded_hal::spi::Operation<'_, u8>],
    ) -> Result<(), Self::Error> {
        for op in ops {
            if let embedded_hal::spi::Operation::TransferInPlace(b) = op {
                if b.len() == 2 {
                    b[1] = 0x12;
                } else if b.len() == 15 {
                    self.0 = self.0.wrapping_add(1);
                    b[1..].fill(0);
                    // Accelerometer z: +2048 LSB (1 g), and the noise on gyro x.
                    b[5..7].copy_from_slice(&2048i16.to_be_bytes());
                    b[9..11].copy_from_slice(&i16::from(self.0 % 5).to_be_bytes());
                }
            }
        }
        Ok(())
    }
}

/// A 4S battery at full charge, 16.8 V (QEMU's ADC is not the board's divider).
#[cfg(feature = "qemu-boot")]
pub struct FixedSupply;

#[cfg(feature = "qemu-boot")]
impl firmware::sensor::BatterySensor for FixedSupply {
    type Error = core::convert::Infallible;
    fn voltage(&mut self) -> Result<f32, Self::Error> {
        Ok(16.8)
    }
}

//! The gyro and accelerometer over SPI (Betaflight `drivers/accgyro/`): one driver for the
//! MPU6000, ICM20602, MPU6500 and ICM20689 (one register map) and the ICM42688P, chosen by
//! WHO_AM_I, on any embedded-hal 1.0 [`SpiDevice`] (mode 3; the board sets the clock: 1 MHz
//! for an MPU6000's set-up, up to 20 MHz for its data, 8 MHz for an ICM20602, 24 MHz for an
//! ICM42688P).
//!
//! Set-up: +-2000 deg/s and +-16 g, the data-ready interrupt on INT (the board's EXTI line
//! paces the loop with it), an output rate of 1 kHz or 8 kHz. Each sample is one 14-byte
//! big-endian burst, scaled to SI (16.4 LSB per deg/s, 2048 LSB per g) and turned by the
//! board's mounting [`Rotation`] into the body axes of the firmware's [`firmware::Imu`]
//! (x forward, y left, z up: a level vehicle at rest reads +g on z).
//!
//! An unknown WHO_AM_I, a bus error and a stuck sensor (the same burst [`STUCK_BURSTS`] times
//! in a row: a sensor that died holding its last conversion) are typed errors, never a panic.
//! The crates of the field do not serve: `mpu6000` 0.3 is embedded-hal 0.2 and unmaintained
//! since 2022, `icm42688` 0.2 is I2C only.

use embedded_hal::delay::DelayNs;
use embedded_hal::spi::SpiDevice;
use firmware::sensor::{Error, ErrorKind, ImuSample, Sensor};

/// The WHO_AM_I register, in both register maps.
pub const WHO_AM_I: u8 = 0x75;
/// The read flag of a register address.
const READ: u8 = 0x80;
/// Gyro LSB per deg/s at +-2000 deg/s.
pub const GYRO_LSB_PER_DPS: f32 = 16.4;
/// Accelerometer LSB per g at +-16 g.
pub const ACCEL_LSB_PER_G: f32 = 2048.0;
/// Standard gravity, m/s^2, for the accelerometer's g.
const G: f32 = 9.80665;
/// The SPI clock every chip of the family takes for its set-up, Hz: the MPU6000 writes its
/// configuration registers at 1 MHz at most.
pub const SETUP_CLOCK_HZ: u32 = 1_000_000;
/// Identical bursts in a row that make a stuck sensor: 8 ms at 1 kHz, where a working
/// sensor's noise (a few LSB on every axis) makes even two in a row rare.
pub const STUCK_BURSTS: u8 = 8;

/// The chips on the Matek F405-STD and its clones, by WHO_AM_I.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Chip {
    /// 0x68.
    Mpu6000,
    /// 0x12 (the F405-STD's own).
    Icm20602,
    /// 0x98.
    Icm20689,
    /// 0x70.
    Mpu6500,
    /// 0x47.
    Icm42688p,
}

impl Chip {
    /// The chip of a WHO_AM_I answer.
    pub fn from_who_am_i(who: u8) -> Option<Self> {
        Some(match who {
            0x68 => Self::Mpu6000,
            0x12 => Self::Icm20602,
            0x98 => Self::Icm20689,
            0x70 => Self::Mpu6500,
            0x47 => Self::Icm42688p,
            _ => return None,
        })
    }

    /// The highest SPI clock the chip takes for its sample burst, Hz (BOARD.md: an MPU6000
    /// reads its sensor registers at 20 MHz, an ICM20602 at 8 MHz, an ICM42688P at 24 MHz).
    /// The MPU6500 and the ICM20689 are given the ICM20602's 8 MHz, the lower of the family's.
    pub fn data_clock_hz(self) -> u32 {
        match self {
            Self::Mpu6000 => 20_000_000,
            Self::Icm42688p => 24_000_000,
            _ => 8_000_000,
        }
    }

    /// The first register of the 14-byte sample burst.
    fn burst_register(self) -> u8 {
        match self {
            Self::Icm42688p => 0x1D,
            _ => 0x3B,
        }
    }
}

/// The sample rate the chip is set to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum OutputRate {
    /// 1 kHz (the MPU family's low-pass on, DLPF 1).
    Khz1,
    /// 8 kHz (the MPU family's low-pass off).
    Khz8,
}

/// How the chip is mounted on the board: what turns its axes into the body's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Rotation {
    /// As the body's.
    Cw0,
    /// 90 deg clockwise about z, seen from above.
    Cw90,
    /// 180 deg about z (the Matek F405-STD's, Betaflight's `CW180_DEG`).
    Cw180,
    /// 270 deg clockwise about z.
    Cw270,
}

impl Rotation {
    /// The chip's `[x, y, z]` in the body's axes.
    pub fn apply(self, [x, y, z]: [f32; 3]) -> [f32; 3] {
        match self {
            Self::Cw0 => [x, y, z],
            Self::Cw90 => [y, -x, z],
            Self::Cw180 => [-x, -y, z],
            Self::Cw270 => [-y, x, z],
        }
    }
}

/// Why the IMU gave no sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ImuError {
    /// The SPI transaction failed.
    Bus,
    /// WHO_AM_I answered a chip this driver does not know (0x00 or 0xFF: nothing on the bus).
    UnknownChip(u8),
    /// The same burst [`STUCK_BURSTS`] times in a row.
    Stuck,
}

impl Error for ImuError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Bus => ErrorKind::Bus,
            Self::UnknownChip(_) => ErrorKind::Other,
            Self::Stuck => ErrorKind::Invalid,
        }
    }

    fn sensor(&self) -> Sensor {
        Sensor::Imu
    }
}

/// The IMU on `S`.
pub struct SpiImu<S> {
    spi: S,
    chip: Chip,
    rotation: Rotation,
    last: [u8; 14],
    repeats: u8,
}

fn write<S: SpiDevice>(spi: &mut S, reg: u8, value: u8) -> Result<(), ImuError> {
    spi.write(&[reg, value]).map_err(|_| ImuError::Bus)
}

fn read_register<S: SpiDevice>(spi: &mut S, reg: u8) -> Result<u8, ImuError> {
    let mut buf = [reg | READ, 0];
    spi.transfer_in_place(&mut buf).map_err(|_| ImuError::Bus)?;
    Ok(buf[1])
}

impl<S: SpiDevice> SpiImu<S> {
    /// Identify the chip by WHO_AM_I and set it up (the register sequences of the module's
    /// docs, with their waits through `delay`).
    pub fn new<D: DelayNs>(
        mut spi: S,
        delay: &mut D,
        rate: OutputRate,
        rotation: Rotation,
    ) -> Result<Self, ImuError> {
        let who = read_register(&mut spi, WHO_AM_I)?;
        let chip = Chip::from_who_am_i(who).ok_or(ImuError::UnknownChip(who))?;
        match chip {
            Chip::Icm42688p => set_up_icm42688p(&mut spi, delay, rate)?,
            _ => set_up_mpu(&mut spi, delay, chip, rate)?,
        }
        Ok(Self {
            spi,
            chip,
            rotation,
            last: [0; 14],
            repeats: 0,
        })
    }

    /// The chip found.
    pub fn chip(&self) -> Chip {
        self.chip
    }

    /// The SPI device back.
    pub fn release(self) -> S {
        self.spi
    }

    /// The same chip, set up, on the device `f` makes of this one: for a board that runs the
    /// set-up at [`SETUP_CLOCK_HZ`] and the bursts at [`Chip::data_clock_hz`].
    pub fn map_bus<T: SpiDevice>(self, f: impl FnOnce(S) -> T) -> SpiImu<T> {
        SpiImu {
            spi: f(self.spi),
            chip: self.chip,
            rotation: self.rotation,
            last: self.last,
            repeats: self.repeats,
        }
    }
}

/// MPU6000 / ICM20602 / MPU6500 / ICM20689: reset, (MPU6000) signal paths reset, WHO_AM_I
/// again, clock from the gyro's PLL, I2C off, no divider, the full scales, the low-pass for
/// the rate, the interrupt cleared on any read, data ready on INT.
fn set_up_mpu<S: SpiDevice, D: DelayNs>(
    spi: &mut S,
    delay: &mut D,
    chip: Chip,
    rate: OutputRate,
) -> Result<(), ImuError> {
    write(spi, 0x6B, 0x80)?;
    delay.delay_ms(100);
    if chip == Chip::Mpu6000 {
        write(spi, 0x68, 0x07)?;
        delay.delay_ms(100);
    }
    let who = read_register(spi, WHO_AM_I)?;
    if Chip::from_who_am_i(who) != Some(chip) {
        return Err(ImuError::UnknownChip(who));
    }
    let clock = if chip == Chip::Icm20602 { 0x01 } else { 0x03 };
    let dlpf = match rate {
        OutputRate::Khz1 => 0x01,
        OutputRate::Khz8 => 0x00,
    };
    for (reg, value) in [
        (0x6B, clock),
        (0x6A, 0x10),
        (0x19, 0x00),
        (0x1B, 0x18),
        (0x1C, 0x18),
        (0x1A, dlpf),
        (0x37, 0x10),
        (0x38, 0x01),
    ] {
        write(spi, reg, value)?;
    }
    Ok(())
}

/// ICM42688P: soft reset, gyro and accelerometer in low-noise mode, the full scales with the
/// rate, data ready on INT1.
fn set_up_icm42688p<S: SpiDevice, D: DelayNs>(
    spi: &mut S,
    delay: &mut D,
    rate: OutputRate,
) -> Result<(), ImuError> {
    write(spi, 0x76, 0x00)?;
    write(spi, 0x11, 0x01)?;
    delay.delay_ms(1);
    write(spi, 0x4E, 0x0F)?;
    delay.delay_ms(1);
    let odr = match rate {
        OutputRate::Khz1 => 0x06,
        OutputRate::Khz8 => 0x03,
    };
    for (reg, value) in [(0x4F, odr), (0x50, odr), (0x14, 0x03), (0x65, 0x08)] {
        write(spi, reg, value)?;
    }
    Ok(())
}

impl<S: SpiDevice> firmware::Imu for SpiImu<S> {
    type Error = ImuError;

    /// One 14-byte burst, scaled and rotated into the body's axes.
    fn read(&mut self) -> Result<ImuSample, ImuError> {
        let mut buf = [0u8; 15];
        buf[0] = self.chip.burst_register() | READ;
        self.spi
            .transfer_in_place(&mut buf)
            .map_err(|_| ImuError::Bus)?;
        let mut burst = [0u8; 14];
        burst.copy_from_slice(&buf[1..]);
        if burst == self.last {
            self.repeats = self.repeats.saturating_add(1);
            if self.repeats + 1 >= STUCK_BURSTS {
                return Err(ImuError::Stuck);
            }
        } else {
            (self.last, self.repeats) = (burst, 0);
        }
        let word = |i: usize| f32::from(i16::from_be_bytes([burst[i], burst[i + 1]]));
        let three = |at: usize| [word(at), word(at + 2), word(at + 4)];
        // MPU family: accel, temperature, gyro. ICM42688P: temperature, accel, gyro.
        let (accel, gyro) = match self.chip {
            Chip::Icm42688p => (three(2), three(8)),
            _ => (three(0), three(8)),
        };
        let rad_per_lsb = core::f32::consts::PI / 180.0 / GYRO_LSB_PER_DPS;
        let ms2_per_lsb = G / ACCEL_LSB_PER_G;
        Ok(ImuSample {
            gyro: self.rotation.apply(gyro.map(|v| v * rad_per_lsb)),
            accel: self.rotation.apply(accel.map(|v| v * ms2_per_lsb)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal_mock::eh1::spi::{Mock, Transaction as T};
    use firmware::Imu;

    /// A delay that sums what it was asked to wait, ms.
    #[derive(Default)]
    struct Waits(Vec<u32>);
    impl DelayNs for Waits {
        fn delay_ns(&mut self, ns: u32) {
            self.0.push(ns / 1_000_000);
        }
    }

    fn w(reg: u8, value: u8) -> [T<u8>; 3] {
        [
            T::transaction_start(),
            T::write_vec(vec![reg, value]),
            T::transaction_end(),
        ]
    }

    fn r(reg: u8, answer: u8) -> [T<u8>; 3] {
        [
            T::transaction_start(),
            T::transfer_in_place(vec![reg | 0x80, 0], vec![0, answer]),
            T::transaction_end(),
        ]
    }

    fn burst(reg: u8, data: [u8; 14]) -> [T<u8>; 3] {
        let mut sent = vec![0u8; 15];
        sent[0] = reg | 0x80;
        let mut got = vec![0u8];
        got.extend_from_slice(&data);
        [
            T::transaction_start(),
            T::transfer_in_place(sent, got),
            T::transaction_end(),
        ]
    }

    /// The MPU family's set-up as BOARD.md orders it, for a chip answering `who`: WHO_AM_I,
    /// the reset, the MPU6000's signal-path reset, WHO_AM_I again, then the registers with the
    /// clock source `clock` and the low-pass `dlpf`.
    fn mpu_sequence(who: u8, clock: u8, dlpf: u8) -> Vec<T<u8>> {
        let mut ex: Vec<T<u8>> = Vec::new();
        ex.extend(r(0x75, who));
        ex.extend(w(0x6B, 0x80));
        if who == 0x68 {
            ex.extend(w(0x68, 0x07));
        }
        ex.extend(r(0x75, who));
        for (reg, v) in [
            (0x6B, clock),
            (0x6A, 0x10),
            (0x19, 0x00),
            (0x1B, 0x18),
            (0x1C, 0x18),
            (0x1A, dlpf),
            (0x37, 0x10),
            (0x38, 0x01),
        ] {
            ex.extend(w(reg, v));
        }
        ex
    }

    /// The MPU6000's set-up, every transaction in the datasheet's order (BOARD.md), and its
    /// waits: 100 ms after the reset and after the signal-path reset; 1 kHz, DLPF 1.
    #[test]
    fn an_mpu6000_is_set_up_in_the_datasheet_sequence() {
        let ex = mpu_sequence(0x68, 0x03, 0x01);
        let mut waits = Waits::default();
        let imu = SpiImu::new(
            Mock::new(&ex),
            &mut waits,
            OutputRate::Khz1,
            Rotation::Cw180,
        )
        .unwrap();
        assert_eq!(imu.chip(), Chip::Mpu6000);
        assert_eq!(waits.0, vec![100, 100]);
        imu.release().done();
    }

    /// The ICM20602 of the F405-STD: no signal-path reset, its clock 0x01, 8 kHz (DLPF off).
    #[test]
    fn an_icm20602_at_8_khz_differs_where_the_datasheet_does() {
        let ex = mpu_sequence(0x12, 0x01, 0x00);
        let mut waits = Waits::default();
        let imu = SpiImu::new(Mock::new(&ex), &mut waits, OutputRate::Khz8, Rotation::Cw0).unwrap();
        assert_eq!(imu.chip(), Chip::Icm20602);
        assert_eq!(waits.0, vec![100]);
        imu.release().done();
    }

    #[test]
    fn an_icm42688p_is_set_up_in_its_sequence() {
        let mut ex: Vec<T<u8>> = Vec::new();
        ex.extend(r(0x75, 0x47));
        for (reg, v) in [(0x76, 0x00), (0x11, 0x01), (0x4E, 0x0F)] {
            ex.extend(w(reg, v));
        }
        for (reg, v) in [(0x4F, 0x06), (0x50, 0x06), (0x14, 0x03), (0x65, 0x08)] {
            ex.extend(w(reg, v));
        }
        let mut waits = Waits::default();
        let imu = SpiImu::new(Mock::new(&ex), &mut waits, OutputRate::Khz1, Rotation::Cw0).unwrap();
        assert_eq!(imu.chip(), Chip::Icm42688p);
        assert_eq!(waits.0, vec![1, 1]);
        imu.release().done();
    }

    /// The set-up on one device, the bursts on the one `map_bus` makes (the board's faster
    /// clock): every set-up transaction on the first, the burst on the second.
    #[test]
    fn the_bursts_go_to_the_mapped_bus() {
        let setup = mpu_sequence(0x12, 0x01, 0x01);
        let mut data = [0u8; 14];
        data[4..6].copy_from_slice(&2048i16.to_be_bytes());
        let fast = burst(0x3B, data);
        let mut waits = Waits::default();
        let imu = SpiImu::new(
            Mock::new(&setup),
            &mut waits,
            OutputRate::Khz1,
            Rotation::Cw0,
        )
        .unwrap();
        let mut first = None;
        let mut imu = imu.map_bus(|slow| {
            first = Some(slow);
            Mock::new(&fast)
        });
        first.unwrap().done();
        assert!((imu.read().unwrap().accel[2] - 9.80665).abs() < 1e-4);
        imu.release().done();
        assert_eq!(Chip::Icm20602.data_clock_hz(), 8_000_000);
        assert!(Chip::Mpu6000.data_clock_hz() > SETUP_CLOCK_HZ);
    }

    /// Nothing on the bus reads 0x00 or 0xFF: refused by name, with the answer.
    #[test]
    fn an_unknown_who_am_i_is_refused() {
        for who in [0x00, 0xFF, 0x69] {
            let ex = r(0x75, who);
            let mut spi = Mock::new(&ex);
            let e = SpiImu::new(
                spi.clone(),
                &mut Waits::default(),
                OutputRate::Khz1,
                Rotation::Cw0,
            );
            assert_eq!(e.err(), Some(ImuError::UnknownChip(who)));
            spi.done();
        }
    }

    /// One burst of an MPU6000 mounted CW180, level at rest with a roll rate: +1 g on z
    /// (2048 LSB), 164 LSB (10 deg/s) on the chip's x, which is the body's -x; the same burst
    /// [`STUCK_BURSTS`] times in a row is a stuck sensor.
    #[test]
    fn a_burst_is_scaled_rotated_and_a_stuck_one_refused() {
        let mut data = [0u8; 14];
        data[4..6].copy_from_slice(&2048i16.to_be_bytes());
        data[6..8].copy_from_slice(&1234i16.to_be_bytes()); // temperature, unread
        data[8..10].copy_from_slice(&164i16.to_be_bytes());
        data[12..14].copy_from_slice(&(-82i16).to_be_bytes());
        let mut ex: Vec<T<u8>> = Vec::new();
        for _ in 0..STUCK_BURSTS {
            ex.extend(burst(0x3B, data));
        }
        let mut imu = SpiImu {
            spi: Mock::new(&ex),
            chip: Chip::Mpu6000,
            rotation: Rotation::Cw180,
            last: [0; 14],
            repeats: 0,
        };
        let s = imu.read().unwrap();
        assert!((s.accel[2] - 9.80665).abs() < 1e-4, "{s:?}");
        assert_eq!(s.accel[..2], [0.0, 0.0]);
        let ten_dps = 10.0f32.to_radians();
        assert!((s.gyro[0] + ten_dps).abs() < 1e-6, "{s:?}");
        assert!((s.gyro[2] + 0.5 * ten_dps).abs() < 1e-6, "{s:?}");
        for _ in 1..STUCK_BURSTS - 1 {
            assert!(imu.read().is_ok());
        }
        assert_eq!(imu.read(), Err(ImuError::Stuck));
        imu.release().done();
    }

    /// A bus that fails is a bus error, in the set-up and in a read.
    #[test]
    fn a_bus_error_is_typed() {
        struct Broken;
        impl embedded_hal::spi::ErrorType for Broken {
            type Error = embedded_hal::spi::ErrorKind;
        }
        impl SpiDevice for Broken {
            fn transaction(
                &mut self,
                _: &mut [embedded_hal::spi::Operation<'_, u8>],
            ) -> Result<(), Self::Error> {
                Err(embedded_hal::spi::ErrorKind::Other)
            }
        }
        let e = SpiImu::new(
            Broken,
            &mut Waits::default(),
            OutputRate::Khz1,
            Rotation::Cw0,
        );
        assert_eq!(e.err(), Some(ImuError::Bus));
        let mut imu = SpiImu {
            spi: Broken,
            chip: Chip::Icm20602,
            rotation: Rotation::Cw0,
            last: [0; 14],
            repeats: 0,
        };
        assert_eq!(imu.read(), Err(ImuError::Bus));
        assert_eq!(ImuError::Bus.kind(), ErrorKind::Bus);
        assert_eq!(ImuError::Stuck.sensor(), Sensor::Imu);
    }

    #[test]
    fn rotations_turn_the_axes() {
        let v = [1.0, 2.0, 3.0];
        assert_eq!(Rotation::Cw0.apply(v), [1.0, 2.0, 3.0]);
        assert_eq!(Rotation::Cw90.apply(v), [2.0, -1.0, 3.0]);
        assert_eq!(Rotation::Cw180.apply(v), [-1.0, -2.0, 3.0]);
        assert_eq!(Rotation::Cw270.apply(v), [-2.0, 1.0, 3.0]);
    }
}
